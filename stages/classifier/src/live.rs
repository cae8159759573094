//! The live classifier: fills a window from the frames service (its history gives a new
//! classifier a full window at once), classifies every `stride` frames, publishes.
//!
//! Frames that do not fit the model (another TBR period or bin count, another
//! accumulation) are dropped and counted, and the classifier says once which framer options
//! its model needs: a framer restarted with other settings never stops it. SIGHUP loads the
//! model file again on a worker thread (the loop, and its watchdog, go on meanwhile); the new
//! model replaces the old one only if it fits the frames being received.

use crate::network::{Network, argmax};
use anyhow::Result;
use evgest_frames::colormap::ChannelOrder;
use evgest_pipeline::ipc;
use evgest_pipeline::process::{IpcArgs, Shutdown, Watchdog, announce_ready, announce_stopping};
use evgest_pipeline::stats::StatsRecorder;
use evgest_pipeline::window::{SlidingWindow, WindowSpec};
use evgest_pipeline::wire::{
    Classification, FRAME_VALUES, Frame, FrameHeader, MAX_CLASSES, Name, StageId, now_ns,
};
use iceoryx2::prelude::CallbackProgression;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// What to do when frames arrive faster than the network classifies them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum WhenBehind {
    /// Classify only the newest window that is due and full; the skipped ones are counted.
    Skip,
    /// Classify every window in order; the backlog grows (bounded by the frames queue).
    Queue,
}

/// The model used when none is named: the default model trained on the bundled recordings.
pub const DEFAULT_MODEL: &str = "models/evgest-default/evgest-default.onnx";

#[derive(clap::Args, Clone, Debug)]
pub struct LiveArgs {
    /// The ONNX model; its sidecar JSON (same name, .json) must sit next to it.
    #[arg(long, default_value = DEFAULT_MODEL, value_name = "PATH")]
    pub model: PathBuf,
    /// New frames per classification; default: the sidecar's (2 = a classification every 200 ms).
    #[arg(long)]
    pub stride: Option<usize>,
    #[arg(long, value_enum, default_value_t = WhenBehind::Skip)]
    pub when_behind: WhenBehind,
    #[command(flatten)]
    pub ipc: IpcArgs,
}

const FRAMES: usize = 0;
const CLASSIFIED: usize = 1;
const SKIPPED: usize = 2;
const GAPS: usize = 3;
const UNDELIVERED: usize = 4;
const RELOADS: usize = 5;
const RELOAD_FAILURES: usize = 6;
const ACCUMULATION_MISMATCH: usize = 7;
const TBR_MISMATCH: usize = 8;
const SEGMENT_RESTARTS: usize = 9;
const COUNTERS: [&str; 10] = [
    "frames",
    "classifications",
    "drop_skipped_windows",
    "frame_gaps",
    "drop_ipc_undelivered",
    "reloads",
    "reload_failures",
    "drop_accumulation_mismatch",
    "drop_tbr_mismatch",
    "segment_restarts",
];
const T_READ: usize = 0;
const T_CLASSIFY: usize = 1;
const T_CYCLE: usize = 2;
const TIMINGS: [&str; 3] = ["read_queue", "classification", "cycle"];

/// A frame kept in the window: its header and values.
struct Held {
    header: FrameHeader,
    values: Box<[f32]>,
}

/// Why a frame does not fit a model: the counter it is dropped under and what to do.
struct Misfit {
    counter: usize,
    why: String,
}

/// Whether a frame was made as the model's training frames were: the accumulation, and
/// the TBR bins and period (the period only matters to time accumulation).
fn misfit(net: &Network, h: &FrameHeader) -> Option<Misfit> {
    let card = &net.card;
    let want = card.accumulation;
    let got = h.accumulation();
    if got != Some(want) {
        let got = got.map_or_else(
            || format!("an unknown accumulation (tag {})", h.accumulation),
            |a| a.describe(),
        );
        return Some(Misfit {
            counter: ACCUMULATION_MISMATCH,
            why: format!(
                "the frames are accumulated by {got}, but model '{}' was trained on frames \
                 accumulated by {}; start the framer with {} (or load a model trained on these \
                 frames)",
                card.name,
                want.describe(),
                want.cli_args()
            ),
        });
    }
    let tbr = card.tbr;
    let period_differs = want.is_time() && h.tbr_period_us != tbr.period_us;
    if period_differs || h.tbr_bins != tbr.bins {
        return Some(Misfit {
            counter: TBR_MISMATCH,
            why: format!(
                "the frames are TBR T = {} µs, N = {}, but model '{}' was trained on T = {} µs, \
                 N = {}; start the framer with --period-us {} --bins {} (or load a model trained \
                 on these frames)",
                h.tbr_period_us,
                h.tbr_bins,
                card.name,
                tbr.period_us,
                tbr.bins,
                tbr.period_us,
                tbr.bins
            ),
        });
    }
    None
}

/// A model with everything derived from its sidecar; replaced as a whole on reload.
struct Loaded {
    net: Network,
    spec: WindowSpec,
    class_names: [Name; MAX_CLASSES],
    model_name: Name,
}

impl Loaded {
    /// Loads and validates the model (including a test run) before anything uses it.
    fn load(args: &LiveArgs) -> Result<Loaded> {
        let net = Network::load(&args.model).map_err(anyhow::Error::msg)?;
        let spec = WindowSpec {
            length: net.card.window,
            stride: args.stride.unwrap_or(net.card.stride),
        };
        spec.validate().map_err(anyhow::Error::msg)?;
        if !net.card.trained {
            eprintln!(
                "evgest-classifier: warning: model '{}' is UNTRAINED (random weights, for tests); its labels mean nothing",
                net.card.name
            );
        }
        let mut class_names = [Name::default(); MAX_CLASSES];
        for (i, c) in net.card.classes.iter().enumerate() {
            class_names[i] = Name::new(c);
        }
        let model_name = Name::new(&net.card.name);
        Ok(Loaded {
            net,
            spec,
            class_names,
            model_name,
        })
    }

    fn describe(&self) -> String {
        format!(
            "model '{}' ({:?}, {} classes), window {}, stride {} ({:.0} % overlap), {} frames",
            self.net.card.name,
            self.net.layout,
            self.net.card.classes.len(),
            self.spec.length,
            self.spec.stride,
            self.spec.overlap() * 100.0,
            self.net.card.accumulation.describe()
        )
    }
}

pub fn run(args: LiveArgs) -> Result<()> {
    let mut model = Loaded::load(&args)?;
    let shutdown = Shutdown::install()?;
    // SIGHUP: load the model file again; keep the running model if the new one fails.
    let reload = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGHUP, Arc::clone(&reload))?;
    let names = args.ipc.names();
    let node = ipc::node("evgest-classifier").map_err(anyhow::Error::msg)?;
    let frames = ipc::frames_receiver(&node, &names).map_err(anyhow::Error::msg)?;
    let out = ipc::classifications_sender(&node, &names).map_err(anyhow::Error::msg)?;
    let outputs = ipc::StageOutputs::open(&node, &names).map_err(anyhow::Error::msg)?;
    let mut stats = StatsRecorder::new(
        StageId::CLASSIFIER,
        &model.net.card.name,
        &COUNTERS,
        &TIMINGS,
        (FRAMES, CLASSIFIED),
        args.ipc.stats_interval(),
    );
    let waitset = ipc::waitset().map_err(anyhow::Error::msg)?;
    let on_frames = waitset
        .attach_notification(&frames.listener)
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let _tick = waitset
        .attach_interval(Duration::from_millis(100))
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let mut window: SlidingWindow<Held> = SlidingWindow::new(model.spec);
    let mut spare: Vec<Box<[f32]>> = Vec::new();
    let mut pending: Vec<Held> = Vec::new();
    let mut seq = 0u64;
    let mut last_recv_ns = 0u64;
    // Each kind of misfit is said once per model.
    let mut warned = [false; COUNTERS.len()];
    // The newest frame seen: a reloaded model must fit it before it replaces the old one.
    let mut last_header: Option<FrameHeader> = None;
    // One loader thread for the classifier's life: with a new thread for each load, the
    // allocator kept an arena per thread (a classifier grew by 32 MB over its reloads in the
    // chaos soak; with one thread, 15 reloads plateau at +12 MB).
    let (load_tx, load_rx) = std::sync::mpsc::channel::<LiveArgs>();
    let (loaded_tx, loaded_rx) = std::sync::mpsc::channel::<Result<Loaded>>();
    std::thread::Builder::new()
        .name("model-loader".into())
        .spawn(move || {
            for args in load_rx {
                if loaded_tx.send(Loaded::load(&args)).is_err() {
                    break;
                }
            }
        })?;
    let mut loading = false;
    announce_ready(
        "evgest-classifier",
        &format!(
            "{}, {} → {}",
            model.describe(),
            names.frames(),
            names.classifications()
        ),
    );
    let mut watchdog = Watchdog::from_env();
    while !shutdown.requested() {
        watchdog.tick();
        // A SIGHUP during a load waits for it to finish.
        if !loading && reload.swap(false, Ordering::Relaxed) {
            loading = load_tx.send(args.clone()).is_ok();
        }
        let loaded = if loading {
            match loaded_rx.try_recv() {
                Ok(result) => Some(result),
                Err(std::sync::mpsc::TryRecvError::Empty) => None,
                Err(std::sync::mpsc::TryRecvError::Disconnected) => {
                    Some(Err(anyhow::anyhow!("the model loader thread ended")))
                }
            }
        } else {
            None
        };
        if let Some(loaded) = loaded {
            loading = false;
            let fits = |new: &Loaded| match last_header.as_ref().and_then(|h| misfit(&new.net, h)) {
                Some(m) => Err(anyhow::anyhow!(
                    "it does not fit the frames being received: {}",
                    m.why
                )),
                None => Ok(()),
            };
            match loaded.and_then(|new| fits(&new).map(|()| new)) {
                Ok(new) => {
                    eprintln!("evgest-classifier: reloaded {}", new.describe());
                    if new.spec != model.spec {
                        window = SlidingWindow::new(new.spec);
                    }
                    stats.set_instance(&new.net.card.name);
                    model = new;
                    warned = [false; COUNTERS.len()];
                    stats.add(RELOADS, 1);
                }
                Err(e) => {
                    eprintln!(
                        "evgest-classifier: reload failed, keeping model '{}': {e:#}",
                        model.net.card.name
                    );
                    stats.add(RELOAD_FAILURES, 1);
                }
            }
        }
        let mut woke = false;
        waitset
            .wait_and_process_once_with_timeout(
                |id| {
                    woke |= id.has_event_from(&on_frames);
                    CallbackProgression::Continue
                },
                watchdog.max_wait(Duration::from_millis(100)),
            )
            .map_err(|e| anyhow::anyhow!("waiting for frames: {e:?}"))?;
        if woke {
            frames.clear_wakeups();
        }
        let cycle = Instant::now();
        // Read everything waiting: the backlog tells whether we keep up.
        loop {
            let t0 = Instant::now();
            let Some(sample) = frames
                .subscriber
                .receive()
                .map_err(|e| anyhow::anyhow!("receiving frames: {e:?}"))?
            else {
                break;
            };
            let f: &Frame = sample.payload();
            last_header = Some(f.header);
            if let Some(m) = misfit(&model.net, &f.header) {
                stats.add(m.counter, 1);
                if !std::mem::replace(&mut warned[m.counter], true) {
                    eprintln!(
                        "evgest-classifier: dropping frames: {}; counted as {}",
                        m.why, COUNTERS[m.counter]
                    );
                }
                continue;
            }
            let mut values = spare
                .pop()
                .unwrap_or_else(|| vec![0.0; FRAME_VALUES].into_boxed_slice());
            values.copy_from_slice(&f.values);
            pending.push(Held {
                header: f.header,
                values,
            });
            stats.time(T_READ, t0.elapsed());
        }
        let backlog = pending.len() as u32;
        stats.add(FRAMES, pending.len() as u64);
        let spec = model.spec;
        // With `skip`, only the newest window of this batch that is due and full is classified.
        let last_due = if args.when_behind == WhenBehind::Skip {
            window.last_due_of(pending.iter().map(|h| (h.header.segment, h.header.index)))
        } else {
            None
        };
        for (i, held) in pending.drain(..).enumerate() {
            let (segment, index) = (held.header.segment, held.header.index);
            let (gaps_before, segments_before) = (window.gaps(), window.segments());
            let (due, recycled) = window.push_in(segment, index, held);
            if let Some(v) = recycled {
                spare.push(v.values);
            }
            stats.add(GAPS, window.gaps() - gaps_before);
            stats.add(SEGMENT_RESTARTS, window.segments() - segments_before);
            if !due {
                continue;
            }
            if matches!(last_due, Some(j) if j != i) {
                stats.add(SKIPPED, 1);
                continue;
            }
            let swap = ChannelOrder::from_tag(window.frames().last().unwrap().header.channel_order)
                .is_some_and(|o| o != model.net.card.channel_order);
            let t0 = Instant::now();
            let probs = model
                .net
                .classify(window.frames().map(|h| &h.values[..]), swap)
                .map_err(anyhow::Error::msg)?;
            let inference = t0.elapsed();
            stats.time(T_CLASSIFY, inference);
            let first = window.frames().next().unwrap().header;
            let last = window.frames().last().unwrap().header;
            // One segment: its frames follow each other in one time base.
            debug_assert!(first.t_start <= last.t_end);
            let mut probabilities = [0.0f32; MAX_CLASSES];
            probabilities[..probs.len()].copy_from_slice(&probs);
            let now = now_ns();
            let since = if last.input_recv_ns > 0 {
                last.input_recv_ns
            } else {
                last.produced_ns
            };
            last_recv_ns = since;
            let c = Classification {
                first_frame: first.index,
                last_frame: last.index,
                t_start: first.t_start,
                t_end: last.t_end,
                n_classes: probs.len() as u32,
                label: argmax(&probs) as u32,
                probabilities,
                class_names: model.class_names,
                model: model.model_name,
                inference_us: inference.as_micros() as u32,
                stride: spec.stride as u32,
                segment: last.segment,
                _reserved: 0,
                latency_us: now.saturating_sub(since) / 1000,
                produced_ns: now,
                seq,
            };
            seq += 1;
            stats.add(UNDELIVERED, out.send_value(c) as u64);
            stats.add(CLASSIFIED, 1);
        }
        let lag = if last_recv_ns == 0 {
            0
        } else {
            now_ns().saturating_sub(last_recv_ns) as i64 / 1000
        };
        if backlog > 0 {
            stats.time(T_CYCLE, cycle.elapsed());
            outputs.cycle(&mut stats, backlog, lag);
        } else {
            outputs.stats_if_due(&mut stats, backlog, lag);
        }
    }
    announce_stopping();
    eprintln!(
        "evgest-classifier: stopping: {} frames, {} classifications, {} skipped",
        stats.get(FRAMES),
        stats.get(CLASSIFIED),
        stats.get(SKIPPED)
    );
    Ok(())
}
