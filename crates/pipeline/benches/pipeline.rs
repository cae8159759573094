//! Micro-benchmarks of the per-event and per-frame work of acquire and framer, and of the
//! classifier's window bookkeeping, on the bundled real recording.
//!
//! `cargo bench -p evgest-pipeline --bench pipeline`; `EVGEST_BENCH_QUICK=1` for a short run (CI).
//! Results and how to read them: docs/PERFORMANCE.md.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use evgest_formats::decode::{Skipped, decode_events, decode_spif};
use evgest_formats::jaer::{DatagramFormat, MAX_EVENTS_PER_DATAGRAM};
use evgest_formats::recording::{RawEvent, Recording};
use evgest_formats::sensor::{AddressKind, RawDvs, Sensor};
use evgest_formats::time::StreamClock;
use evgest_frames::colormap::{self, ChannelOrder};
use evgest_frames::model_input::{FrameProcessor, normalize_by_max};
use evgest_frames::resize::Resizer;
use evgest_frames::tbr::{GreyFrame, TbrFramer, TbrParams};
use evgest_frames::{OfflineFrames, frame_events, image_event};
use evgest_model::window::{SlidingWindow, WindowSpec};
use evgest_wire::{Event, FRAME_CHANNELS, FRAME_SIDE, FRAME_VALUES};
use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

const SENSOR: Sensor = Sensor::DAVIS240C;
const RECORDING: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../data/edat24/place/place_example_events.npy"
);
/// Window length and stride of the default model.
const WINDOW: WindowSpec = WindowSpec {
    length: 15,
    stride: 2,
};

/// `EVGEST_BENCH_QUICK=1`: 10 samples in 1 s per benchmark, for CI; otherwise criterion's
/// defaults (100 samples, 5 s).
fn config() -> Criterion {
    let c = Criterion::default();
    if std::env::var_os("EVGEST_BENCH_QUICK").is_some_and(|v| v == "1") {
        c.sample_size(10)
            .measurement_time(Duration::from_secs(1))
            .warm_up_time(Duration::from_millis(300))
            .nresamples(10_000)
    } else {
        c
    }
}

fn recording() -> Recording {
    Recording::open(Path::new(RECORDING), SENSOR).expect("the bundled place recording")
}

// ---------------------------------------------------------------------------------------
// 1. acquire: one jAER datagram → image events

/// The per-datagram work of `Acquire::datagram` in `stages/acquire/src/listen.rs`, without the
/// sequence check and the publish: the library's `decode_events`, which acquire calls.
fn decode_datagram(
    sensor: Sensor,
    format: DatagramFormat,
    buf: &[u8],
    time: &mut StreamClock,
    events: &mut Vec<Event>,
    epochs: &mut Vec<usize>,
) -> Skipped {
    let datagram = format.decode(buf).expect("a well-formed datagram");
    events.clear();
    epochs.clear();
    decode_events(&datagram, sensor, time, events, epochs)
}

/// A datagram of the recording's first `n` events, as jAER (and the replayer) sends it.
fn datagram_of(events: &[RawEvent], n: usize) -> Vec<u8> {
    let words: Vec<(u32, i32)> = events[..n]
        .iter()
        .map(|e| {
            let addr = SENSOR.encode_address(RawDvs {
                raw_x: e.raw_x,
                raw_y: e.raw_y,
                on: e.on,
            });
            (addr, e.t as i32)
        })
        .collect();
    let mut buf = Vec::new();
    DatagramFormat::default().encode(1, &words, &mut buf);
    buf
}

fn datagram_decode(c: &mut Criterion) {
    let rec = recording();
    // Run-time values, as in acquire (from its command line), so nothing is specialised.
    let sensor = black_box(SENSOR);
    let format = black_box(DatagramFormat::default());
    let mut g = c.benchmark_group("datagram_decode");
    for n in [1000, MAX_EVENTS_PER_DATAGRAM] {
        let buf = datagram_of(&rec.events, n);
        g.throughput(Throughput::Elements(n as u64));
        // Everything acquire does per event.
        let mut events = Vec::with_capacity(MAX_EVENTS_PER_DATAGRAM);
        let mut epochs = Vec::new();
        let skipped = decode_datagram(
            sensor,
            format,
            &buf,
            &mut StreamClock::default(),
            &mut events,
            &mut epochs,
        );
        assert_eq!(events.len(), n, "every event decoded");
        assert_eq!(skipped, Skipped::default());
        g.bench_with_input(BenchmarkId::new("full", n), &buf, |b, buf| {
            b.iter(|| {
                // A fresh unwrapper: the same datagram again would be a camera reset.
                let mut time = StreamClock::default();
                black_box(decode_datagram(
                    sensor,
                    format,
                    black_box(buf),
                    &mut time,
                    &mut events,
                    &mut epochs,
                ));
                black_box(&events);
            })
        });
        // The same without the time unwrapping and the append: words, address, coordinates.
        g.bench_with_input(BenchmarkId::new("address_only", n), &buf, |b, buf| {
            b.iter(|| {
                let d = format.decode(black_box(buf)).unwrap();
                d.events().fold(0u64, |acc, (addr, ts)| {
                    let xy = match sensor.decode_address(addr) {
                        AddressKind::Dvs(d) => {
                            sensor.to_image(d.raw_x, d.raw_y).map_or(0, |(x, y)| {
                                (x as u64) << 16 | y as u64 | (d.on as u64) << 32
                            })
                        }
                        _ => 1,
                    };
                    acc.wrapping_add(xy ^ ts as u64)
                })
            })
        });
        // Only the byte decoding of the words, for comparison.
        g.bench_with_input(BenchmarkId::new("words_only", n), &buf, |b, buf| {
            b.iter(|| {
                let d = format.decode(black_box(buf)).unwrap();
                d.events()
                    .fold(0u64, |acc, (a, t)| acc.wrapping_add(a as u64 ^ t as u64))
            })
        });
    }
    g.finish();
}

/// AEStream's datagrams of the DV test recording, captured (tests/data/aestream), joined
/// into SPIF batches of about `n` events as acquire gathers them.
fn spif_batch(n: usize) -> Vec<u8> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/data/aestream/dv-test-data.with-timestamps.udp"
    );
    let bytes = std::fs::read(path).expect("the captured AEStream datagrams");
    let mut out = Vec::new();
    for d in evgest_formats::capture::datagrams(&bytes).expect("a whole capture file") {
        if out.len() >= n * 8 {
            break;
        }
        out.extend_from_slice(d);
    }
    out
}

fn spif_decode(c: &mut Criterion) {
    let sensor = black_box(Sensor::DAVIS346);
    let mut g = c.benchmark_group("spif_decode");
    for n in [1024, MAX_EVENTS_PER_DATAGRAM] {
        // Whole datagrams, so the batch holds n events or a few more.
        let buf = spif_batch(n);
        let count = buf.len() / 8;
        g.throughput(Throughput::Elements(count as u64));
        let mut events = Vec::with_capacity(2 * MAX_EVENTS_PER_DATAGRAM);
        let mut epochs = Vec::new();
        let d = decode_spif(
            &buf,
            sensor,
            0,
            &mut StreamClock::default(),
            &mut events,
            &mut epochs,
        )
        .unwrap();
        assert_eq!((events.len(), d.outside), (count, 0), "every event decoded");
        g.bench_with_input(BenchmarkId::new("timestamped", count), &buf, |b, buf| {
            b.iter(|| {
                events.clear();
                let mut time = StreamClock::default();
                black_box(decode_spif(
                    black_box(buf),
                    sensor,
                    0,
                    &mut time,
                    &mut events,
                    &mut epochs,
                ))
                .unwrap();
                black_box(&events);
            })
        });
    }
    g.finish();
}

// ---------------------------------------------------------------------------------------
// 2. framer: TBR accumulation

fn tbr_accumulation(c: &mut Criterion) {
    let rec = recording();
    let events: Vec<Event> = rec
        .events
        .iter()
        .filter_map(|e| image_event(SENSOR, e))
        .collect();
    let mut framer = TbrFramer::new(TbrParams::default(), SENSOR.width(), SENSOR.height());
    let mut g = c.benchmark_group("tbr_accumulation");
    g.throughput(Throughput::Elements(events.len() as u64));
    // The whole recording in batches of 1000 events (one replayed datagram each), as the
    // live framer receives it; every completed frame is emitted (and cleared).
    g.bench_function(BenchmarkId::new("push", events.len()), |b| {
        b.iter(|| {
            let mut frames = 0u32;
            let mut emit = |g: &GreyFrame| {
                black_box(g.pixels);
                frames += 1;
            };
            for batch in black_box(&events).chunks(1000) {
                framer.push(batch, &mut emit);
            }
            framer.finish(&mut emit);
            frames
        })
    });
    g.finish();
}

// ---------------------------------------------------------------------------------------
// 3. framer: Jet + resize + normalise of one frame

/// The recording framed as the framer does it.
fn offline_frames(rec: &Recording) -> OfflineFrames {
    frame_events(&rec.events, SENSOR, TbrParams::default(), ChannelOrder::Bgr)
}

fn frame_processing(c: &mut Criterion) {
    let rec = recording();
    let frames = offline_frames(&rec);
    let (w, h) = (SENSOR.width() as usize, SENSOR.height() as usize);
    // The busiest frame of the recording (the cost does not depend on the content).
    let busiest = (0..frames.len())
        .max_by_key(|&i| frames.spans[i].2)
        .unwrap();
    let grey = &frames.tbr[busiest * w * h..(busiest + 1) * w * h];

    let mut g = c.benchmark_group("frame_processing");
    let mut processor = FrameProcessor::new(w as u16, h as u16, ChannelOrder::Bgr);
    let mut out = vec![0.0f32; FRAME_VALUES];
    processor.process(grey, &mut out);
    assert_eq!(&out[..], frames.frame(busiest), "the live path's frame");
    g.bench_function("process", |b| {
        b.iter(|| processor.process(black_box(grey), &mut out))
    });

    let lut = colormap::jet(ChannelOrder::Bgr);
    let mut coloured = vec![0u8; w * h * FRAME_CHANNELS];
    colormap::apply(&lut, grey, &mut coloured);
    g.bench_function("jet", |b| {
        b.iter(|| colormap::apply(&lut, black_box(grey), &mut coloured))
    });

    let mut resizer = Resizer::new(w, h, FRAME_SIDE, FRAME_SIDE, FRAME_CHANNELS);
    let mut small = vec![0u8; FRAME_VALUES];
    resizer.resize(&coloured, &mut small);
    assert_eq!(
        small,
        processor.last_resized(),
        "the steps make the same frame"
    );
    g.bench_function("resize", |b| {
        b.iter(|| resizer.resize(black_box(&coloured), &mut small))
    });

    g.bench_function("normalize", |b| {
        b.iter(|| normalize_by_max(black_box(&small), &mut out))
    });
    g.finish();
}

// ---------------------------------------------------------------------------------------
// 4. classifier: window bookkeeping and the model input

/// The element-by-element copy `Network::classify` (stages/classifier/src/network.rs) makes, NDHWC,
/// no channel swap; reproduced here because the classifier is a binary crate.
fn fill_per_element<'a>(frames: impl Iterator<Item = &'a [f32]>, ncdhw: bool, input: &mut [f32]) {
    let n = WINDOW.length;
    let plane = FRAME_SIDE * FRAME_SIDE;
    for (d, frame) in frames.enumerate().take(n) {
        for p in 0..plane {
            for c in 0..FRAME_CHANNELS {
                let src = frame[p * FRAME_CHANNELS + c];
                let dst = if ncdhw {
                    c * n * plane + d * plane + p
                } else {
                    d * FRAME_VALUES + p * FRAME_CHANNELS + c
                };
                input[dst] = src;
            }
        }
    }
}

/// The frames a classifier holds: the window and the buffers it recycles.
struct Held {
    window: SlidingWindow<Box<[f32]>>,
    spare: Vec<Box<[f32]>>,
    next: u64,
}

impl Held {
    /// One frame arriving, as stages/classifier/src/live.rs takes it: a recycled buffer (or a new
    /// one), a copy of the frame's values out of the sample, a push into the window, the
    /// evicted buffer back to the spares. Returns whether a window is due.
    fn push(&mut self, src: &[f32]) -> bool {
        let mut values = self
            .spare
            .pop()
            .unwrap_or_else(|| vec![0.0; FRAME_VALUES].into_boxed_slice());
        values.copy_from_slice(src);
        let (due, recycled) = self.window.push(self.next, values);
        if let Some(v) = recycled {
            self.spare.push(v);
        }
        self.next += 1;
        due
    }
}

fn window_assembly(c: &mut Criterion) {
    let rec = recording();
    let frames = offline_frames(&rec);
    let sources: Vec<&[f32]> = (0..frames.len()).map(|i| frames.frame(i)).collect();
    let mut held = Held {
        window: SlidingWindow::new(WINDOW),
        spare: Vec::new(),
        next: 0,
    };
    // A full window, and from then on no allocation.
    for i in 0..=WINDOW.length {
        held.push(sources[i % sources.len()]);
    }
    assert!(
        held.window.is_full() && held.spare.len() == 1,
        "buffers are recycled"
    );

    let mut g = c.benchmark_group("window_assembly");
    g.throughput(Throughput::Bytes((FRAME_VALUES * 4) as u64));
    g.bench_function("push_recycle", |b| {
        b.iter(|| {
            let src = sources[held.next as usize % sources.len()];
            held.push(black_box(src))
        })
    });

    // The model input of one window: 15 frames into one contiguous NDHWC tensor.
    let window = &held.window;
    let contiguous = |input: &mut [f32]| {
        for (dst, f) in input.chunks_exact_mut(FRAME_VALUES).zip(window.frames()) {
            dst.copy_from_slice(black_box(f));
        }
    };
    let mut input = vec![0.0f32; WINDOW.length * FRAME_VALUES];
    let mut check = vec![0.0f32; WINDOW.length * FRAME_VALUES];
    contiguous(&mut input);
    fill_per_element(window.frames().map(|f| &f[..]), false, &mut check);
    assert_eq!(input, check, "both copies give the same tensor");

    g.throughput(Throughput::Bytes((WINDOW.length * FRAME_VALUES * 4) as u64));
    g.bench_function("ndhwc_copy", |b| b.iter(|| contiguous(&mut input)));
    g.bench_function("ndhwc_per_element", |b| {
        b.iter(|| {
            fill_per_element(
                window.frames().map(|f| &f[..]),
                black_box(false),
                &mut input,
            )
        })
    });
    g.finish();
}

/// Where the EVT 3.0 bench file is written, for the peers to decode the same bytes
/// (`bench/peers/peers.py`).
fn evt3_bench_file() -> std::path::PathBuf {
    std::env::var_os("EVGEST_EVT3_BENCH_FILE")
        .map(Into::into)
        .unwrap_or_else(|| std::env::temp_dir().join("evgest-evt3-bench.raw"))
}

/// A whole EVT 3.0 `.raw` file decoded, from disk: the bench recording as an IMX636 (1280×720) would
/// record the scene (16 events per DAVIS event), written by evgest's writer, to events.
fn evt3_decode(c: &mut Criterion) {
    use evgest_formats::prophesee::{RawWriter, parse_file, parse_reader};
    let rec = recording();
    let hd = evgest_model::training::resample::to_geometry(&rec.events, SENSOR, Sensor::IMX636, 1);
    let mut w = RawWriter::new(Vec::new(), Sensor::IMX636, &[]).unwrap();
    w.events(&hd).unwrap();
    let bytes = w.finish().unwrap();
    std::fs::write(evt3_bench_file(), &bytes).unwrap();
    let sensor = black_box(Sensor::IMX636);
    assert_eq!(parse_file(&bytes, sensor).unwrap().events.len(), hd.len());
    let mut g = c.benchmark_group("evt3_decode");
    g.throughput(Throughput::Elements(hd.len() as u64));
    // From the file on disk to its events, as the peers are timed (`bench/peers/peers.py`).
    let path = evt3_bench_file();
    g.bench_with_input(BenchmarkId::new("file", hd.len()), &path, |b, path| {
        b.iter(|| {
            let file = std::fs::File::open(path).unwrap();
            let size = file.metadata().unwrap().len() as usize;
            let raw = parse_reader(file, sensor, size).unwrap();
            black_box(raw.events.len())
        })
    });
    // The words alone, into a buffer that holds them already: the decoder's own cost.
    let start = evgest_formats::prophesee::parse_header(&bytes)
        .unwrap()
        .data_start;
    let mut out = Vec::with_capacity(hd.len());
    g.bench_with_input(
        BenchmarkId::new("words", hd.len()),
        &bytes[start..],
        |b, words| {
            b.iter(|| {
                out.clear();
                let mut d = evgest_formats::prophesee::Decoder::new(
                    evgest_formats::prophesee::EvtVersion::Evt3,
                    sensor,
                );
                d.decode(black_box(words), &mut out);
                black_box(out.len())
            })
        },
    );
    // The same words as a live stream takes them: 64 KiB packets, each packet's events
    // handed on (and the buffer reused) before the next, as acquire publishes a batch.
    let mut packet_events = Vec::with_capacity(1 << 16);
    g.bench_with_input(
        BenchmarkId::new("packets", hd.len()),
        &bytes[start..],
        |b, words| {
            b.iter(|| {
                let mut d = evgest_formats::prophesee::Decoder::new(
                    evgest_formats::prophesee::EvtVersion::Evt3,
                    sensor,
                );
                let mut n = 0;
                for packet in black_box(words).chunks(1 << 16) {
                    packet_events.clear();
                    d.decode(packet, &mut packet_events);
                    n += packet_events.len();
                }
                black_box(n)
            })
        },
    );
    g.finish();
}

criterion_group! {
    name = benches;
    config = config();
    targets = datagram_decode, spif_decode, tbr_accumulation, frame_processing, window_assembly,
        evt3_decode
}
criterion_main!(benches);
