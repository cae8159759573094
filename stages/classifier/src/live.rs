//! The live classifier: fills a window from the frames service (its history gives a new
//! classifier a full window at once), classifies every `stride` frames, publishes.
//!
//! Frames that do not fit the model (another TBR period or bin count, another
//! accumulation) are dropped and counted, and the classifier says once which framer options
//! its model needs: a framer restarted with other settings never stops it. SIGHUP loads the
//! model file again on a worker thread (the loop, and its watchdog, go on meanwhile); the new
//! model replaces the old one only if it fits the frames being received.

use crate::network::{InferenceMode, Network, argmax};
use crate::stream::WindowKey;
use anyhow::{Context, Result};
use evgest_frames::colormap::ChannelOrder;
use evgest_model::frame_fit::MisfitKind;
use evgest_model::window::{SlidingWindow, WindowSpec};
use evgest_pipeline::ipc;
use evgest_pipeline::runtime::{Cycle, IpcArgs, Stage, StageRuntime, lag_us};
use evgest_pipeline::stats::StatsRecorder;
use evgest_wire::{
    Classification, FRAME_VALUES, Frame, FrameHeader, MAX_CLASSES, Name, StageId, now_ns,
};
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
    /// How a window is computed: `auto` reuses the previous windows' work when the model
    /// has streaming parts (checked against the full window at load), else the full window;
    /// `incremental` refuses a model without usable parts; `full` always runs the whole
    /// window (the reference).
    #[arg(long, value_enum, default_value_t = InferenceMode::Auto)]
    pub inference: InferenceMode,
    /// Every N-th incremental window is computed whole as well, after its result is out, and
    /// compared; a difference beyond 1e-4 is counted, said, and the classifier runs full
    /// windows from then on. 0: never.
    #[arg(long, default_value_t = crate::network::DEFAULT_AUDIT_EVERY, value_name = "N")]
    pub audit_every: u64,
    #[command(flatten)]
    pub ipc: IpcArgs,
}

evgest_pipeline::declare_stats! {
    /// The classifier's counters, in wire order.
    enum Count {
        Frames = "frames",
        Classified = "classifications",
        Skipped = "drop_skipped_windows",
        Gaps = "frame_gaps",
        Undelivered = "drop_ipc_undelivered",
        Reloads = "reloads",
        ReloadFailures = "reload_failures",
        AccumulationMismatch = "drop_accumulation_mismatch",
        TbrMismatch = "drop_tbr_mismatch",
        SegmentRestarts = "segment_restarts",
        StreamComputed = "stream_steps_computed",
        StreamReused = "stream_steps_reused",
        StreamAudits = "stream_audits",
        StreamAuditMismatches = "stream_audit_mismatches",
        OtherGeometry = "frames_other_geometry",
    }
}

evgest_pipeline::declare_stats! {
    /// The classifier's timed steps (and `cycle`).
    enum Step {
        Read = "read_queue",
        Classify = "classification",
        Audit = "stream_audit",
    }
}

/// A frame kept in the window: its header and values.
struct Held {
    header: FrameHeader,
    values: Box<[f32]>,
}

/// The counter a frame that does not fit the model is dropped under.
fn misfit_counter(kind: MisfitKind) -> Count {
    match kind {
        MisfitKind::Accumulation => Count::AccumulationMismatch,
        MisfitKind::Tbr => Count::TbrMismatch,
    }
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
        let mut net = Network::load_as(&args.model, args.inference)?;
        net.set_audit_every(args.audit_every);
        let spec = WindowSpec {
            length: net.card.window,
            stride: args.stride.unwrap_or(net.card.stride),
        };
        spec.validate().context("--stride")?;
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
            "model '{}' ({:?}, {} classes), window {}, stride {} ({:.0} % overlap), {} frames, \
             inference {}",
            self.net.card.name,
            self.net.layout,
            self.net.card.classes.len(),
            self.spec.length,
            self.spec.stride,
            self.spec.overlap() * 100.0,
            self.net.card.accumulation.describe(),
            self.net.inference
        )
    }
}

/// The model loader: one thread for the classifier's life. With a new thread for each
/// load, the allocator kept an arena per thread (a classifier grew by 32 MB over its reloads
/// in the chaos soak; with one thread, 15 reloads plateau at +12 MB).
struct Loader {
    /// SIGHUP: load the model file again; the running model stays if the new one fails.
    requested: Arc<AtomicBool>,
    load: std::sync::mpsc::Sender<LiveArgs>,
    loaded: std::sync::mpsc::Receiver<Result<Loaded>>,
    loading: bool,
}

impl Loader {
    fn start() -> Result<Loader> {
        let requested = Arc::new(AtomicBool::new(false));
        signal_hook::flag::register(signal_hook::consts::SIGHUP, Arc::clone(&requested))
            .context("installing the SIGHUP (reload) handler")?;
        let (load, load_rx) = std::sync::mpsc::channel::<LiveArgs>();
        let (loaded_tx, loaded) = std::sync::mpsc::channel::<Result<Loaded>>();
        std::thread::Builder::new()
            .name("model-loader".into())
            .spawn(move || {
                for args in load_rx {
                    if loaded_tx.send(Loaded::load(&args)).is_err() {
                        break;
                    }
                }
            })
            .context("starting the model loader thread")?;
        Ok(Loader {
            requested,
            load,
            loaded,
            loading: false,
        })
    }

    /// Starts a load when a SIGHUP came (one during a load waits for it to finish), and
    /// returns a finished load.
    fn poll(&mut self, args: &LiveArgs) -> Option<Result<Loaded>> {
        if !self.loading && self.requested.swap(false, Ordering::Relaxed) {
            self.loading = self.load.send(args.clone()).is_ok();
        }
        if !self.loading {
            return None;
        }
        let done = match self.loaded.try_recv() {
            Ok(result) => result,
            Err(std::sync::mpsc::TryRecvError::Empty) => return None,
            Err(std::sync::mpsc::TryRecvError::Disconnected) => {
                Err(anyhow::anyhow!("the model loader thread ended"))
            }
        };
        self.loading = false;
        Some(done)
    }
}

struct Classifier {
    args: LiveArgs,
    model: Loaded,
    loader: Loader,
    window: SlidingWindow<Held>,
    /// Frame buffers of frames that left the window, for the next ones.
    spare: Vec<Box<[f32]>>,
    /// The frames read this cycle, before they enter the window.
    pending: Vec<Held>,
    seq: u64,
    /// When the data of the newest classification arrived (wall clock, ns).
    last_recv_ns: u64,
    /// Each kind of misfit is said once per model.
    warned: [bool; Count::ALL.len()],
    /// The newest frame seen: a reloaded model must fit it before it replaces the old one.
    last_header: Option<FrameHeader>,
    stats: StatsRecorder,
    out: ipc::Sender<Classification, ()>,
}

impl Classifier {
    /// Puts a finished reload in place, if the new model fits the frames being received.
    fn reload(&mut self, loaded: Result<Loaded>) {
        let fits = |new: &Loaded| match self
            .last_header
            .as_ref()
            .and_then(|h| new.net.card.misfit(h))
        {
            Some(m) => Err(anyhow::anyhow!(
                "it does not fit the frames being received: {}",
                m.why
            )),
            None => Ok(()),
        };
        match loaded.and_then(|new| fits(&new).map(|()| new)) {
            Ok(new) => {
                eprintln!("evgest-classifier: reloaded {}", new.describe());
                if new.spec != self.model.spec {
                    self.window = SlidingWindow::new(new.spec);
                }
                self.stats.set_instance(&new.net.card.name);
                self.model = new;
                self.warned = [false; Count::ALL.len()];
                self.stats.add(Count::Reloads, 1);
            }
            Err(e) => {
                eprintln!(
                    "evgest-classifier: reload failed, keeping model '{}': {e:#}",
                    self.model.net.card.name
                );
                self.stats.add(Count::ReloadFailures, 1);
            }
        }
    }

    /// Takes a frame that fits the model into `pending` (true); drops and counts one that
    /// does not (false).
    fn read(&mut self, f: &Frame) -> bool {
        self.last_header = Some(f.header);
        if let Some(m) = self.model.net.card.misfit(&f.header) {
            let counter = misfit_counter(m.kind);
            self.stats.add(counter, 1);
            if !std::mem::replace(&mut self.warned[counter as usize], true) {
                eprintln!(
                    "evgest-classifier: dropping frames: {}; counted as {}",
                    m.why,
                    counter.name()
                );
            }
            return false;
        }
        if let Some(why) = self.model.net.card.geometry_note(&f.header) {
            self.stats.add(Count::OtherGeometry, 1);
            if !std::mem::replace(&mut self.warned[Count::OtherGeometry as usize], true) {
                eprintln!(
                    "evgest-classifier: warning: {why}; counted as {}",
                    Count::OtherGeometry.name()
                );
            }
        }
        let mut values = self
            .spare
            .pop()
            .unwrap_or_else(|| vec![0.0; FRAME_VALUES].into_boxed_slice());
        values.copy_from_slice(&f.values);
        self.pending.push(Held {
            header: f.header,
            values,
        });
        true
    }

    /// Classifies the window that is full, and publishes the result.
    fn classify(&mut self) -> Result<()> {
        let model = &mut self.model;
        let swap =
            ChannelOrder::from_tag(self.window.frames().last().unwrap().header.channel_order)
                .is_some_and(|o| o != model.net.card.channel_order);
        let frames: Vec<&[f32]> = self.window.frames().map(|h| &h.values[..]).collect();
        let key = self.window.span().map(|(first, _)| WindowKey {
            run: self.window.run(),
            first,
        });
        let steps_before = model.net.stream_steps();
        let t0 = Instant::now();
        let probs = model
            .net
            .classify_window(key, &frames, swap)
            .context("classifying a window")?;
        let inference = t0.elapsed();
        let steps = model.net.stream_steps();
        self.stats
            .add(Count::StreamComputed, steps.0 - steps_before.0);
        self.stats
            .add(Count::StreamReused, steps.1 - steps_before.1);
        self.stats.time(Step::Classify, inference);
        let first = self.window.frames().next().unwrap().header;
        let last = self.window.frames().last().unwrap().header;
        // One segment: its frames follow each other in one time base.
        debug_assert!(first.t_start <= last.t_end);
        let mut probabilities = [0.0f32; MAX_CLASSES];
        probabilities[..probs.len()].copy_from_slice(&probs);
        let now = now_ns();
        // From the window's end in sensor time, mapped to the wall clock by the framer (an
        // idle frame is measured from its end, not from its last event); else from the
        // newest batch's arrival, else from the frame's publication.
        let since = [last.end_wall_ns, last.input_recv_ns, last.produced_ns]
            .into_iter()
            .find(|t| *t > 0)
            .unwrap_or(now);
        // The stage's lag stays what it was: since its newest input arrived.
        self.last_recv_ns = if last.input_recv_ns > 0 {
            last.input_recv_ns
        } else {
            last.produced_ns
        };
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
            stride: model.spec.stride as u32,
            segment: last.segment,
            _reserved: 0,
            latency_us: now.saturating_sub(since) / 1000,
            produced_ns: now,
            seq: self.seq,
        };
        self.seq += 1;
        self.stats
            .add(Count::Undelivered, self.out.send_value(c) as u64);
        self.stats.add(Count::Classified, 1);
        // The audit runs after the result is out, so it costs no latency.
        if model.net.audit_due() {
            let t0 = Instant::now();
            let audit = model.net.audit(&frames, swap, &probs);
            self.stats.time(Step::Audit, t0.elapsed());
            self.stats.add(Count::StreamAudits, 1);
            if let Err(why) = audit {
                self.stats.add(Count::StreamAuditMismatches, 1);
                eprintln!(
                    "evgest-classifier: {why}; model '{}' computes full windows from now on \
                     (counted as stream_audit_mismatches; a reload starts incremental again)",
                    model.net.card.name
                );
            }
        }
        Ok(())
    }
}

impl Stage for Classifier {
    type Inputs = ipc::Receiver<Frame, ()>;
    type Error = anyhow::Error;
    /// Wakes without frames too, to put a reloaded model in place.
    const INTERVAL: Option<Duration> = Some(Duration::from_millis(100));

    fn wake_on(frames: &Self::Inputs) -> Vec<&ipc::Listener> {
        vec![&frames.listener]
    }

    fn cycle(&mut self, frames: &Self::Inputs) -> Result<Cycle> {
        if let Some(loaded) = self.loader.poll(&self.args) {
            self.reload(loaded);
        }
        // Read everything waiting: the backlog tells whether we keep up.
        loop {
            let t0 = Instant::now();
            let Some(sample) = frames.receive()? else {
                break;
            };
            if self.read(sample.payload()) {
                self.stats.time(Step::Read, t0.elapsed());
            }
        }
        let backlog = self.pending.len() as u32;
        self.stats.add(Count::Frames, self.pending.len() as u64);
        // With `skip`, only the newest window of this batch that is due and full is classified.
        let last_due = if self.args.when_behind == WhenBehind::Skip {
            self.window.last_due_of(
                self.pending
                    .iter()
                    .map(|h| (h.header.segment, h.header.index)),
            )
        } else {
            None
        };
        let mut pending = std::mem::take(&mut self.pending);
        for (i, held) in pending.drain(..).enumerate() {
            let (segment, index) = (held.header.segment, held.header.index);
            let (gaps_before, segments_before) = (self.window.gaps(), self.window.segments());
            let (due, recycled) = self.window.push_in(segment, index, held);
            if let Some(v) = recycled {
                self.spare.push(v.values);
            }
            self.stats
                .add(Count::Gaps, self.window.gaps() - gaps_before);
            self.stats.add(
                Count::SegmentRestarts,
                self.window.segments() - segments_before,
            );
            if !due {
                continue;
            }
            if matches!(last_due, Some(j) if j != i) {
                self.stats.add(Count::Skipped, 1);
                continue;
            }
            self.classify()?;
        }
        self.pending = pending;
        Ok(Cycle {
            backlog,
            lag_us: lag_us(self.last_recv_ns),
        })
    }

    fn stats(&mut self) -> Option<&mut StatsRecorder> {
        Some(&mut self.stats)
    }

    fn stop(&mut self) -> Result<String> {
        Ok(format!(
            "{} frames, {} classifications, {} skipped",
            self.stats.get(Count::Frames),
            self.stats.get(Count::Classified),
            self.stats.get(Count::Skipped)
        ))
    }
}

/// Loads the model as the stage would (the sidecar, the stride): `--check-config`.
pub fn check(args: &LiveArgs) -> Result<()> {
    Loaded::load(args).map(|_| ())
}

pub fn run(args: LiveArgs) -> Result<()> {
    let model = Loaded::load(&args)?;
    let mut rt = StageRuntime::open("evgest-classifier", &args.ipc)?;
    let loader = Loader::start()?;
    let names = rt.names().clone();
    let frames = ipc::frames_receiver(rt.node(), &names)?;
    let out = ipc::classifications_sender(rt.node(), &names)?;
    let stats = StatsRecorder::new::<Count, Step>(
        StageId::CLASSIFIER,
        &model.net.card.name,
        (Count::Frames, Count::Classified),
        args.ipc.stats_interval(),
    );
    let ready = format!(
        "{}, {} → {}",
        model.describe(),
        names.frames(),
        names.classifications()
    );
    let mut classifier = Classifier {
        window: SlidingWindow::new(model.spec),
        model,
        loader,
        args,
        spare: Vec::new(),
        pending: Vec::new(),
        seq: 0,
        last_recv_ns: 0,
        warned: [false; Count::ALL.len()],
        last_header: None,
        stats,
        out,
    };
    rt.run(&mut classifier, &frames, &ready)
}
