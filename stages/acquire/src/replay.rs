//! Replays recordings over UDP as jAER's AEUnicastOutput would send them.

use crate::listen::FormatArgs;
use anyhow::{Context, Result};
use evgest_formats::files::open_all;
use evgest_formats::pacing::{Packing, datagrams, due_after};
use evgest_formats::recording::concatenate;
use evgest_formats::sensor::RawDvs;
use evgest_formats::spif::{self, SpifEvent};
use evgest_pipeline::camera::SensorArgs;
use evgest_pipeline::runtime::Shutdown;
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// What the replayer sends.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SendFormat {
    /// jAER's AEUnicastOutput datagrams.
    Jaer,
    /// AEStream's `output udp` SPIF words, with timestamps.
    Spif,
}

#[derive(clap::Args, Clone, Debug)]
pub struct ReplayArgs {
    /// Recordings (.npy EDAT24 events, .aedat AEDAT 2.0, .aedat4 DV, .mcap with dvs_msgs events), played back to back as
    /// one stream.
    #[arg(required = true, value_name = "RECORDING")]
    pub recordings: Vec<PathBuf>,
    /// Where to send the datagrams.
    #[arg(long, default_value = "127.0.0.1:8991", value_name = "ADDR:PORT")]
    pub to: SocketAddr,
    /// Playback speed: 1 = real time, 2 = twice as fast, 0 = as fast as the socket takes.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Events per datagram (the paper's buffer: 1000; jAER's maximum: 7874).
    #[arg(long, default_value_t = 1000)]
    pub events_per_datagram: usize,
    /// A datagram is sent early when its events span more than this many µs.
    #[arg(long, default_value_t = 10_000, value_name = "US")]
    pub max_datagram_span_us: i64,
    /// Sensor time between the end of one recording and the start of the next, µs.
    #[arg(long, default_value_t = 0, value_name = "US")]
    pub gap_us: i64,
    /// Play the sequence again and again until stopped.
    #[arg(long = "loop")]
    pub repeat: bool,
    /// Added to every timestamp, µs: starts the stream anywhere on jAER's 32-bit clock
    /// (e.g. 2147000000 to cross the int32 sign, as a camera running for 35.8 minutes does).
    #[arg(
        long,
        default_value_t = 0,
        value_name = "US",
        allow_hyphen_values = true
    )]
    pub time_offset_us: i64,
    /// The first datagram's sequence number (jAER starts at 1 and wraps from 2³¹−1 to 0).
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub first_seq: u32,
    #[command(flatten)]
    pub camera: SensorArgs,
    /// What to send: jaer datagrams (jAER's AEUnicastOutput), or spif (AEStream's `output
    /// udp` words with timestamps), which carries any sensor size; a sensor larger than
    /// jAER's address words hold (an IMX636's 720 rows) needs spif.
    #[arg(long = "as", value_enum, default_value = "jaer", value_name = "FORMAT")]
    pub wire: SendFormat,
    #[command(flatten)]
    pub format: FormatArgs,
}

pub fn run(args: ReplayArgs) -> Result<()> {
    anyhow::ensure!(
        args.speed >= 0.0,
        "--speed {} must be 0 (unpaced) or positive",
        args.speed
    );
    let sensor = args.camera.sensor();
    if args.wire == SendFormat::Jaer && !sensor.fits_jaer_words() {
        anyhow::bail!(
            "a {sensor} ({}×{}) does not fit jAER's address words (at most {}×{}): replay with \
             --as spif, and start acquire with --format spif --sensor {sensor}",
            sensor.width(),
            sensor.height(),
            sensor.layout().max_size().0,
            sensor.layout().max_size().1
        );
    }
    let shutdown = Shutdown::install()?;
    let recordings = open_all(&args.recordings, sensor)?;
    let (events, segments) = concatenate(&recordings, args.gap_us);
    anyhow::ensure!(!events.is_empty(), "the recordings hold no events");
    let packing = Packing {
        events_per_datagram: args.events_per_datagram,
        max_span_us: args.max_datagram_span_us,
    };
    let cuts = datagrams(&events, packing);
    let cycle_us = events.last().unwrap().t - events[0].t + args.gap_us.max(1);
    let socket = UdpSocket::bind(if args.to.is_ipv4() {
        "127.0.0.1:0"
    } else {
        "[::1]:0"
    })
    .or_else(|_| UdpSocket::bind("0.0.0.0:0"))
    .context("opening a UDP socket to send from")?;
    let format = args.format.format();
    eprintln!(
        "evgest-acquire replay: {} recording(s), {} events, {:.2} s of sensor time, {} datagrams → {} at {}×",
        recordings.len(),
        events.len(),
        cycle_us as f64 / 1e6,
        cuts.len(),
        args.to,
        args.speed
    );
    for s in &segments {
        eprintln!(
            "  {} [{} µs, {} µs]",
            s.source.display(),
            s.t_start,
            s.t_end
        );
    }
    let t0 = events[0].t;
    let start = Instant::now();
    anyhow::ensure!(
        (1..=evgest_formats::jaer::MAX_EVENTS_PER_DATAGRAM).contains(&args.events_per_datagram),
        "--events-per-datagram {} must be 1..={} (jAER's largest datagram, 63 000 bytes)",
        args.events_per_datagram,
        evgest_formats::jaer::MAX_EVENTS_PER_DATAGRAM
    );
    anyhow::ensure!(
        args.first_seq <= i32::MAX as u32,
        "--first-seq {} is beyond jAER's numbers (0..=2147483647)",
        args.first_seq
    );
    let mut seq = args.first_seq;
    let mut words = Vec::with_capacity(packing.events_per_datagram);
    let mut buf = Vec::with_capacity(64 * 1024);
    let (mut sent, mut sent_events, mut send_errors) = (0u64, 0u64, 0u64);
    let mut round = 0i64;
    'outer: loop {
        let shift = round * cycle_us;
        for range in &cuts {
            if shutdown.requested() {
                break 'outer;
            }
            let chunk = &events[range.clone()];
            let last_t = chunk.last().unwrap().t + shift;
            if args.speed > 0.0 {
                let due = start + Duration::from_secs_f64(due_after(last_t, t0, args.speed));
                let now = Instant::now();
                if due > now {
                    std::thread::sleep(due - now);
                }
            }
            match args.wire {
                SendFormat::Jaer => {
                    words.clear();
                    words.extend(chunk.iter().map(|e| {
                        let addr = sensor.encode_address(RawDvs {
                            raw_x: e.raw_x,
                            raw_y: e.raw_y,
                            on: e.on,
                        });
                        // jAER timestamps are int32 µs and wrap; the receiver unwraps them.
                        (addr, (e.t + shift + args.time_offset_us) as i32)
                    }));
                    format.encode(seq, &words, &mut buf);
                }
                SendFormat::Spif => {
                    buf.clear();
                    for e in chunk {
                        // SPIF holds image coordinates, as libcaer gives them.
                        let (x, y) = sensor.to_image(e.raw_x, e.raw_y).unwrap_or_default();
                        let t = (e.t + shift + args.time_offset_us) as u32;
                        spif::encode(
                            &SpifEvent {
                                x,
                                y,
                                on: e.on,
                                t: Some(t),
                            },
                            &mut buf,
                        );
                    }
                }
            }
            match socket.send_to(&buf, args.to) {
                Ok(_) => {
                    sent += 1;
                    sent_events += chunk.len() as u64;
                }
                Err(_) => send_errors += 1,
            }
            // jAER's int32 sequence number wraps from 2³¹−1 to 0.
            seq = if seq >= i32::MAX as u32 { 0 } else { seq + 1 };
        }
        round += 1;
        if !args.repeat {
            break;
        }
    }
    eprintln!(
        "evgest-acquire replay: sent {sent} datagrams, {sent_events} events in {:.2} s ({send_errors} send errors)",
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
