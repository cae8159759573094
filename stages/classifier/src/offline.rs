//! `evgest-classifier offline`: classify a recording, or recordings back to back, through
//! the same framing and model code as the live pipeline, against ground truth, far faster
//! than real time. Writes a per-window CSV, prints accuracy per class and the confusion
//! matrix, and draws the prediction/ground-truth timeline (the paper's Fig. 6).

use crate::network::{InferenceMode, Network, argmax};
use crate::stream::WindowKey;
use anyhow::{Context, Result, bail};
use evgest_formats::files::open_all;
use evgest_formats::recording::{RawEvent, Recording, Segment, concatenate};
use evgest_frames::{OfflineFrames, frame_events_fitted};
use evgest_model::training::augment::Augment;
use evgest_model::window::{SlidingWindow, WindowSpec};
use evgest_pipeline::camera::{FitArgs, SensorArgs};
use evgest_plot::{Span, timeline_png};
use evgest_robot::config::Config;
use evgest_robot::evaluate::{Decision, Truth, score, truth_at, truth_of};
use evgest_robot::plan::PlanTracker;
use evgest_robot::validate::Validator;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(clap::Args, Clone, Debug)]
pub struct OfflineArgs {
    /// Recordings (.npy, .aedat, .aedat4, .raw or .mcap with events), classified as one stream, back to back.
    #[arg(required = true, value_name = "RECORDING")]
    pub recordings: Vec<PathBuf>,
    #[arg(long, default_value = crate::live::DEFAULT_MODEL, value_name = "PATH")]
    pub model: PathBuf,
    /// New frames per classification (1 = every window, 93 % overlap).
    #[arg(long, default_value_t = 1)]
    pub stride: usize,
    /// Ground truth of a continuous recording: lines `label, start_us, end_us` in the
    /// recording's timestamps. Without it, each recording's class is its folder's name
    /// (EDAT24's layout `<class>/<name>_events.npy`).
    #[arg(long, value_name = "CSV")]
    pub labels: Option<PathBuf>,
    /// Output folder for windows.csv, summary.json and timeline.png.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    #[command(flatten)]
    pub camera: SensorArgs,
    /// How the camera is fitted to the model (auto: to the `geometry` its sidecar names).
    #[command(flatten)]
    pub fit: FitArgs,
    /// Robot-side config (`[validation]`, `plan`): also run the validator and the plan
    /// tracker, write validated.csv and compare raw and validated streams.
    #[arg(long, value_name = "TOML")]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    pub degrade: DegradeArgs,
    /// A window whose top probability is below this is counted as uncertain in the
    /// boundary figures (windows that straddle two labelled stretches).
    #[arg(long, default_value_t = 0.6, value_name = "P")]
    pub uncertain_below: f32,
    /// Threads, each classifying one contiguous share of the windows [default: the
    /// machine's cores]; the output is the same whatever the number.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u16).range(1..))]
    pub threads: Option<u16>,
    /// How a window is computed (as the live classifier's `--inference`): `auto` reuses the
    /// previous windows' work when the model has streaming parts, `full` runs every window
    /// whole (the reference).
    #[arg(long, value_enum, default_value_t = InferenceMode::Auto)]
    pub inference: InferenceMode,
    /// As the live classifier's `--audit-every`: every N-th incremental window of each
    /// thread is computed whole as well and compared (0: never).
    #[arg(long, default_value_t = crate::network::DEFAULT_AUDIT_EVERY, value_name = "N")]
    pub audit_every: u64,
}

/// Windows inside one labelled stretch against windows across a boundary between two:
/// the paper's main failure is a boundary window called as a third action.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Boundaries {
    pub inside_windows: u64,
    pub inside_correct: u64,
    pub boundary_windows: u64,
    /// Boundary windows called (top probability ≥ the threshold) as a class none of the
    /// stretches it overlaps has.
    pub boundary_wrong: u64,
    /// Boundary windows below the threshold.
    pub boundary_uncertain: u64,
    pub threshold: f32,
}

impl Boundaries {
    /// Counts one window spanning `[t0, t1)`.
    pub fn push(&mut self, truth: &[Truth], t0: i64, t1: i64, probs: &[f32]) {
        let pred = argmax(probs);
        let overlapped: Vec<&Truth> = truth
            .iter()
            .filter(|s| s.t_end.min(t1) > s.t_start.max(t0))
            .collect();
        match overlapped.as_slice() {
            [] => {}
            [s] if s.t_start <= t0 && t1 <= s.t_end => {
                self.inside_windows += 1;
                self.inside_correct += (s.class == pred) as u64;
            }
            _ => {
                self.boundary_windows += 1;
                if probs[pred] < self.threshold {
                    self.boundary_uncertain += 1;
                } else if overlapped.iter().all(|s| s.class != pred) {
                    self.boundary_wrong += 1;
                }
            }
        }
    }

    fn share(a: u64, b: u64) -> f64 {
        a as f64 / b.max(1) as f64
    }

    pub fn text(&self) -> String {
        format!(
            "inside one action: {:.1} % of {} windows right; across a boundary: {} windows, {:.1} % \
             called as a third action, {:.1} % uncertain (top probability < {})",
            Self::share(self.inside_correct, self.inside_windows) * 100.0,
            self.inside_windows,
            self.boundary_windows,
            Self::share(self.boundary_wrong, self.boundary_windows) * 100.0,
            Self::share(self.boundary_uncertain, self.boundary_windows) * 100.0,
            self.threshold
        )
    }
}

/// A harder test than the clean recordings: events dropped and noise added (a less
/// sensitive bias, a noisier sensor), drawn from a seed so a run can be repeated.
#[derive(clap::Args, Clone, Debug)]
pub struct DegradeArgs {
    /// Fraction of events dropped, 0..1.
    #[arg(long, default_value_t = 0.0, value_name = "FRACTION")]
    pub degrade_dropout: f64,
    /// Uniform noise events added per pixel per second.
    #[arg(long, default_value_t = 0.0, value_name = "RATE")]
    pub degrade_noise: f64,
    #[arg(long, default_value_t = 1, value_name = "SEED")]
    pub degrade_seed: u64,
}

impl DegradeArgs {
    fn apply(&self, recordings: &mut [Recording]) -> Result<()> {
        if !(0.0..=1.0).contains(&self.degrade_dropout) || self.degrade_noise < 0.0 {
            bail!("--degrade-dropout takes 0..1 and --degrade-noise a rate ≥ 0");
        }
        if self.degrade_dropout == 0.0 && self.degrade_noise == 0.0 {
            return Ok(());
        }
        let a = Augment::degradation(self.degrade_dropout, self.degrade_noise);
        for (i, r) in recordings.iter_mut().enumerate() {
            r.events = a.apply_seeded(&r.events, r.sensor, self.degrade_seed + i as u64);
        }
        Ok(())
    }
}

fn class_index(classes: &[String], name: &str, what: &str) -> Result<usize> {
    classes
        .iter()
        .position(|c| c.eq_ignore_ascii_case(name.trim()))
        .with_context(|| {
            format!(
                "{what}: '{}' is not one of the model's classes {classes:?}",
                name.trim()
            )
        })
}

fn truth_from_segments(segments: &[Segment], classes: &[String]) -> Result<Vec<Truth>> {
    segments
        .iter()
        .map(|s| {
            let folder = s
                .source
                .parent()
                .and_then(|p| p.file_name())
                .and_then(|n| n.to_str())
                .unwrap_or("");
            let class = class_index(
                classes,
                folder,
                &format!(
                    "{} (class from its folder name; or pass --labels)",
                    s.source.display()
                ),
            )?;
            Ok(Truth {
                class,
                t_start: s.t_start,
                t_end: s.t_end + 1,
            })
        })
        .collect()
}

/// Parses `label, start_us, end_us` lines ([`evgest_formats::labels`]) into classes of the model.
pub fn parse_labels(text: &str, classes: &[String], path: &Path) -> Result<Vec<Truth>> {
    let labelled = evgest_formats::labels::parse(text)
        .map_err(|e| anyhow::anyhow!("{}:{}: {}", path.display(), e.line, e.why))?;
    labelled
        .into_iter()
        .map(|l| {
            Ok(Truth {
                class: class_index(classes, &l.label, &path.display().to_string())?,
                t_start: l.t_start,
                t_end: l.t_end,
            })
        })
        .collect()
}

/// Classifies the recordings (every window, on every core), scores them against the
/// ground truth and, with a robot config, validates them as the bridge would; then writes
/// `windows.csv`, `summary.json`, `timeline.png` (and `validated.csv`) and prints the
/// summary.
pub fn run(args: OfflineArgs) -> Result<()> {
    let started = Instant::now();
    let input = Input::prepare(&args)?;
    let windows = live_windows(&input.frames, input.spec);
    let threads = worker_threads(args.threads.map(usize::from), windows.len());
    let t0 = Instant::now();
    let mut classified = classify_all(&input.net, &windows, &input.frames, threads)?;
    let inference = t0.elapsed();
    let mut eval = Evaluation::new(&args, &input)?;
    for (held, probs) in windows.iter().zip(std::mem::take(&mut classified.probs)) {
        eval.window(&input, held, &probs);
    }
    let timing = Timing {
        wall_s: started.elapsed().as_secs_f64(),
        inference_s: inference.as_secs_f64(),
        threads,
        windows: windows.len(),
    };
    write_report(&args, &input, eval, &classified, &timing)
}

/// What is classified: the model, its window at the asked stride, the robot config, and
/// the recordings framed as the model's training frames were, with their ground truth.
struct Input {
    net: Network,
    classes: Vec<String>,
    spec: WindowSpec,
    config: Config,
    /// Why the config's validation was tuned for another stride, if it was.
    stride_mismatch: Option<String>,
    events: Vec<RawEvent>,
    frames: OfflineFrames,
    truth: Vec<Truth>,
}

impl Input {
    fn prepare(args: &OfflineArgs) -> Result<Input> {
        let mut net = Network::load_as(&args.model, args.inference)?;
        net.set_audit_every(args.audit_every);
        eprintln!("evgest-classifier: inference {}", net.inference);
        let classes = net.card.classes.clone();
        let spec = WindowSpec {
            length: net.card.window,
            stride: args.stride,
        };
        spec.validate().context("--stride")?;
        let config = match &args.config {
            Some(p) => Config::from_path(p)?,
            None => Config::default(),
        };
        if let Some(plan) = &config.plan {
            plan.check_classes(&classes)?;
        }
        // Evaluating a config at another stride than it was tuned for is allowed (that is
        // how one compares), but said, and recorded in the summary.
        let stride_mismatch = config
            .validation
            .as_ref()
            .and_then(|v| v.stride_mismatch(spec.stride as u32));
        if let Some(why) = &stride_mismatch {
            eprintln!("evgest-classifier: warning: {why}");
        }
        if !(0.0..=1.0).contains(&args.uncertain_below) {
            bail!(
                "--uncertain-below {}: give a probability 0..1",
                args.uncertain_below
            );
        }
        let sensor = args.camera.sensor();
        let fit = args.fit.fit(sensor, net.card.geometry().size())?;
        if !fit.is_identity() {
            eprintln!("evgest-classifier offline: TBR on {}", fit.describe());
        }
        let mut recordings = open_all(&args.recordings, sensor)?;
        args.degrade.apply(&mut recordings)?;
        let (events, segments) = concatenate(&recordings, 0);
        let truth = match &args.labels {
            Some(p) => parse_labels(
                &std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
                &classes,
                p,
            )?,
            None => truth_from_segments(&segments, &classes)?,
        };
        // Framed the way the model's sidecar says (time, count or area), as its training
        // frames were.
        let frames = frame_events_fitted(
            &events,
            sensor,
            fit,
            net.card.tbr,
            net.card.accumulation,
            net.card.channel_order,
        );
        Ok(Input {
            net,
            classes,
            spec,
            config,
            stride_mismatch,
            events,
            frames,
            truth,
        })
    }

    /// Seconds from the first frame's start.
    fn secs(&self, t: i64) -> f64 {
        let t_origin = self.frames.spans.first().map(|s| s.0).unwrap_or(0);
        (t - t_origin) as f64 / 1e6
    }
}

/// Every window of `frames` at `spec`, as the positions of its frames in `frames` (frame
/// indices until a skipped gap), in the order the live classifier would take them.
pub(crate) fn live_windows(frames: &OfflineFrames, spec: WindowSpec) -> Vec<Vec<usize>> {
    let mut window: SlidingWindow<usize> = SlidingWindow::new(spec);
    let mut windows = Vec::new();
    for i in 0..frames.len() {
        let (segment, index) = frames.positions[i];
        if window.push_in(segment, index, i).0 {
            windows.push(window.frames().copied().collect());
        }
    }
    windows
}

/// The workers [`classify_all`] runs on: `asked`, else one per core; no more than windows.
pub(crate) fn worker_threads(asked: Option<usize>, windows: usize) -> usize {
    asked
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .clamp(1, windows.max(1))
}

/// How long the run took: all of it, and the network's share.
struct Timing {
    wall_s: f64,
    inference_s: f64,
    threads: usize,
    windows: usize,
}

/// The scores and rows of the windows so far: the confusion matrix, the boundary windows,
/// the raw and validated decisions, the CSV rows and the timeline's spans.
struct Evaluation {
    validator: Option<Validator>,
    tracker: Option<PlanTracker>,
    boundaries: Boundaries,
    confusion: Vec<Vec<u64>>,
    csv: String,
    validated_csv: String,
    raw_stream: Vec<Decision>,
    validated_stream: Vec<Decision>,
    predicted_spans: Vec<Span>,
    validated_spans: Vec<Span>,
}

impl Evaluation {
    fn new(args: &OfflineArgs, input: &Input) -> Result<Evaluation> {
        let mut csv =
            String::from("window_start_us,window_end_us,first_frame,last_frame,predicted,truth");
        for c in &input.classes {
            let _ = write!(csv, ",p_{c}");
        }
        csv.push('\n');
        let n = input.classes.len();
        Ok(Evaluation {
            validator: input.config.validation.clone().map(Validator::new),
            tracker: input.config.plan.clone().map(PlanTracker::new),
            boundaries: Boundaries {
                threshold: args.uncertain_below,
                ..Boundaries::default()
            },
            confusion: vec![vec![0u64; n]; n],
            csv,
            validated_csv: String::from(
                "window_end_us,truth_now,raw,raw_p,validated,confidence,plan_step,expected_next,progress\n",
            ),
            raw_stream: Vec::new(),
            validated_stream: Vec::new(),
            predicted_spans: Vec::new(),
            validated_spans: Vec::new(),
        })
    }

    /// Scores one window (frame positions `held`, probabilities `probs`), in order.
    fn window(&mut self, input: &Input, held: &[usize], probs: &[f32]) {
        let (classes, frames, truth) = (&input.classes, &input.frames, &input.truth);
        let (first, last) = (held[0] as u64, *held.last().unwrap() as u64);
        let pred = argmax(probs);
        let (t_start, t_end) = (
            frames.spans[first as usize].0,
            frames.spans[last as usize].1,
        );
        let gt = truth_of(truth, t_start, t_end);
        self.boundaries.push(truth, t_start, t_end, probs);
        self.raw_stream.push(Decision {
            t: t_end,
            label: Some(pred),
        });
        if let Some(v) = self.validator.as_mut() {
            let out = v.push(t_end, probs);
            self.validated_stream.push(Decision {
                t: t_end,
                label: out.state.action(),
            });
            let name = out.state.name(classes);
            let progress = match self.tracker.as_mut() {
                Some(tr) if out.changed => tr.observe(name).to_string(),
                _ => String::new(),
            };
            let position = self.tracker.as_ref().map(|t| t.position());
            let _ = writeln!(
                self.validated_csv,
                "{t_end},{},{},{:.4},{name},{:.4},{},{},{progress}",
                truth_at(truth, t_end).map_or("", |g| classes[g].as_str()),
                classes[pred],
                probs[pred],
                out.confidence,
                position
                    .as_ref()
                    .and_then(|p| p.step.clone())
                    .unwrap_or_default(),
                position
                    .as_ref()
                    .and_then(|p| p.expected_next.clone())
                    .unwrap_or_default(),
            );
        }
        if let Some(g) = gt {
            self.confusion[g][pred] += 1;
        }
        let _ = write!(
            self.csv,
            "{t_start},{t_end},{first},{last},{},{}",
            classes[pred],
            gt.map(|g| classes[g].as_str()).unwrap_or("")
        );
        for p in probs {
            let _ = write!(self.csv, ",{p:.6}");
        }
        self.csv.push('\n');
        // On the timeline a window's label is drawn over its newest `stride` frames.
        let newest = frames.spans[(last as usize + 1).saturating_sub(input.spec.stride)].0;
        self.predicted_spans.push(Span {
            t_start: input.secs(newest),
            t_end: input.secs(t_end),
            class: pred,
        });
        if let Some(d) = self.validated_stream.last() {
            self.validated_spans.push(Span {
                t_start: input.secs(newest),
                t_end: input.secs(t_end),
                // Uncertain is drawn as one more class after the model's.
                class: d.label.unwrap_or(classes.len()),
            });
        }
    }
}

/// Writes the CSVs, the timeline and `summary.json`, and prints the summary.
fn write_report(
    args: &OfflineArgs,
    input: &Input,
    eval: Evaluation,
    classified: &Classified,
    timing: &Timing,
) -> Result<()> {
    let (net, classes, frames) = (&input.net, &input.classes, &input.frames);
    let truth_spans: Vec<Span> = input
        .truth
        .iter()
        .map(|t| Span {
            t_start: input.secs(t.t_start),
            t_end: input.secs(t.t_end),
            class: t.class,
        })
        .collect();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    std::fs::write(args.out.join("windows.csv"), &eval.csv)?;
    let t_max = frames.spans.last().map(|s| input.secs(s.1)).unwrap_or(0.0);
    let mut rows = vec![("prediction", eval.predicted_spans)];
    let mut legend = classes.clone();
    if eval.validator.is_some() {
        rows.push(("validated", eval.validated_spans));
        legend.push(evgest_robot::validate::UNCERTAIN.to_string());
    }
    rows.push(("ground truth", truth_spans));
    timeline_png(
        &args.out.join("timeline.png"),
        &format!(
            "{}: prediction vs ground truth (stride {})",
            net.card.name, input.spec.stride
        ),
        &legend,
        &rows,
        0.0,
        t_max,
    )?;
    let events = &input.events;
    let wall = timing.wall_s;
    let sensor_s = (events.last().map(|e| e.t).unwrap_or(0)
        - events.first().map(|e| e.t).unwrap_or(0)) as f64
        / 1e6;
    let confusion = &eval.confusion;
    let boundaries = &eval.boundaries;
    let summary = summarise(classes, confusion);
    let windows_n: u64 = confusion.iter().flatten().sum();
    println!("{}", summary.text);
    println!(
        "{} frames, {} labelled windows; {:.2} s of recording classified in {:.2} s ({:.1}× real time; \
         network {:.1} ms per window on each of {} threads)",
        frames.len(),
        windows_n,
        sensor_s,
        wall,
        sensor_s / wall,
        timing.inference_s * 1e3 * timing.threads as f64 / timing.windows.max(1) as f64,
        timing.threads
    );
    println!("{}", boundaries.text());
    if !net.card.trained {
        println!(
            "note: model '{}' is UNTRAINED; these numbers mean nothing",
            net.card.name
        );
    }
    let validation = eval.validator.as_ref().map(|v| {
        let (raw, val) = (
            score(&eval.raw_stream, &input.truth),
            score(&eval.validated_stream, &input.truth),
        );
        println!("{}", validation_table(&raw, &val));
        serde_json::json!({
            "config": v.config(), "raw": raw, "validated": val,
            "added_delay_ms_mean": val.delay_ms_mean - raw.delay_ms_mean,
            "stride_mismatch": input.stride_mismatch,
            "plan": eval.tracker.as_ref().map(|t| serde_json::json!({
                "name": t.plan().name, "final": t.position(),
            })),
        })
    });
    if eval.validator.is_some() {
        std::fs::write(args.out.join("validated.csv"), &eval.validated_csv)?;
    }
    let json = serde_json::json!({
        "model": net.card.name, "trained": net.card.trained, "stride": input.spec.stride, "classes": classes,
        "confusion": confusion, "accuracy": summary.accuracy, "per_class_recall": summary.recall,
        "frames": frames.len(), "windows": windows_n, "recording_s": sensor_s, "wall_s": wall,
        "realtime_factor": sensor_s / wall, "threads": timing.threads,
        "inference": net.inference.to_string(),
        "stream_audits": {"done": classified.audits, "mismatches": classified.audit_failures},
        "boundaries": boundaries,
        "inside_accuracy": Boundaries::share(boundaries.inside_correct, boundaries.inside_windows),
        "boundary_wrong_share": Boundaries::share(boundaries.boundary_wrong, boundaries.boundary_windows),
        "recordings": args.recordings, "validation": validation,
        "degrade": {"dropout": args.degrade.degrade_dropout, "noise": args.degrade.degrade_noise,
                    "seed": args.degrade.degrade_seed},
    });
    std::fs::write(
        args.out.join("summary.json"),
        serde_json::to_string_pretty(&json)?,
    )?;
    eprintln!(
        "evgest-classifier offline: wrote windows.csv, summary.json and timeline.png to {}",
        args.out.display()
    );
    Ok(())
}

fn validation_table(
    raw: &evgest_robot::evaluate::Score,
    val: &evgest_robot::evaluate::Score,
) -> String {
    let mut t = String::from("judged at each window's end   raw       validated\n");
    let mut row = |name: &str, a: String, b: String| {
        let _ = writeln!(t, "{name:<29} {a:<9} {b}");
    };
    let pct = |x: f64| format!("{:.1} %", x * 100.0);
    row("accuracy (decided)", pct(raw.accuracy), pct(val.accuracy));
    row(
        "coverage (not uncertain)",
        pct(raw.coverage),
        pct(val.coverage),
    );
    row(
        "wrong decisions",
        (raw.decided - raw.correct).to_string(),
        (val.decided - val.correct).to_string(),
    );
    row(
        "wrong episodes (flicker)",
        raw.wrong_episodes.to_string(),
        val.wrong_episodes.to_string(),
    );
    row(
        "changes followed",
        format!("{}/{}", raw.transitions_followed, raw.transitions),
        format!("{}/{}", val.transitions_followed, val.transitions),
    );
    row(
        "delay mean (ms)",
        format!("{:.0}", raw.delay_ms_mean),
        format!("{:.0}", val.delay_ms_mean),
    );
    row(
        "delay max (ms)",
        format!("{:.0}", raw.delay_ms_max),
        format!("{:.0}", val.delay_ms_max),
    );
    t
}

/// Accuracy, per-class recall and a printable confusion matrix.
pub struct Summary {
    pub accuracy: f64,
    pub recall: Vec<Option<f64>>,
    pub text: String,
}

/// Recall of each class (rows: truth); `None` for a class with no window.
/// The probabilities of every window, in order, computed by `threads` (≥ 1) workers that share
/// the optimised model (each with its own input buffer and kept steps), each taking one
/// contiguous share of the windows, so that incremental inference reuses work within it.
/// A step is computed the same way whether it is new or kept, so the result does not depend
/// on `threads`.
/// Each worker audits its incremental windows as the live classifier does
/// ([`Network::audit`]); a window whose audit fails gets the full window's result, and the
/// worker computes full windows from then on.
pub fn classify_all(
    net: &Network,
    windows: &[Vec<usize>],
    frames: &OfflineFrames,
    threads: usize,
) -> Result<Classified> {
    type Part = Result<Classified>;
    let share = windows.len().div_ceil(threads.max(1)).max(1);
    let results: Vec<Part> = std::thread::scope(|scope| {
        let workers: Vec<_> = windows
            .chunks(share)
            .map(|part| {
                let mut worker = net.worker();
                scope.spawn(move || {
                    let mut out = Vec::with_capacity(part.len());
                    for held in part {
                        let picked: Vec<&[f32]> = held.iter().map(|&f| frames.frame(f)).collect();
                        let mut probs = worker
                            .classify_window(window_key(held), &picked, false)
                            .context("classifying a window")?;
                        if worker.audit_due()
                            && let Err(why) = worker.audit(&picked, false, &probs)
                        {
                            eprintln!("evgest-classifier: {why}; full windows from now on");
                            probs = worker
                                .classify_window(None, &picked, false)
                                .context("classifying a window")?;
                        }
                        out.push(probs);
                    }
                    let audits = worker.audits();
                    Ok(Classified {
                        probs: out,
                        audits: audits.done,
                        audit_failures: audits.mismatches,
                    })
                })
            })
            .collect();
        workers
            .into_iter()
            .map(|w| w.join().expect("a classifying thread panicked"))
            .collect()
    });
    let mut all = Classified {
        probs: Vec::with_capacity(windows.len()),
        audits: 0,
        audit_failures: 0,
    };
    for part in results {
        let part = part?;
        all.probs.extend(part.probs);
        all.audits += part.audits;
        all.audit_failures += part.audit_failures;
    }
    Ok(all)
}

/// Every window's probabilities, in order, and the audits run and failed.
pub struct Classified {
    pub probs: Vec<Vec<f32>>,
    pub audits: u64,
    pub audit_failures: u64,
}

/// A window of frame positions is one run when its positions follow each other: a position
/// names one frame for the whole evaluation, so windows may share steps by position.
fn window_key(held: &[usize]) -> Option<WindowKey> {
    let first = *held.first()?;
    let consecutive = held.iter().enumerate().all(|(i, &p)| p == first + i);
    consecutive.then_some(WindowKey {
        run: 0,
        first: first as u64,
    })
}

pub fn per_class_recall(confusion: &[Vec<u64>]) -> Vec<Option<f64>> {
    confusion
        .iter()
        .enumerate()
        .map(|(i, row)| {
            let n: u64 = row.iter().sum();
            (n > 0).then(|| row[i] as f64 / n as f64)
        })
        .collect()
}

pub fn summarise(classes: &[String], confusion: &[Vec<u64>]) -> Summary {
    let total: u64 = confusion.iter().flatten().sum();
    let correct: u64 = (0..classes.len()).map(|i| confusion[i][i]).sum();
    let accuracy = if total == 0 {
        0.0
    } else {
        correct as f64 / total as f64
    };
    let recall = per_class_recall(confusion);
    let mut text = format!(
        "accuracy {:.1} % ({correct}/{total} windows)\n",
        accuracy * 100.0
    );
    let _ = write!(text, "{:>10} |", "truth\\pred");
    for c in classes {
        let _ = write!(text, "{c:>8}");
    }
    let _ = writeln!(text, " | recall");
    for (i, row) in confusion.iter().enumerate() {
        let _ = write!(text, "{:>10} |", classes[i]);
        for v in row {
            let _ = write!(text, "{v:>8}");
        }
        match recall[i] {
            Some(r) => {
                let _ = writeln!(text, " | {:.1} %", r * 100.0);
            }
            None => {
                let _ = writeln!(text, " | -");
            }
        }
    }
    Summary {
        accuracy,
        recall,
        text,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn classes() -> Vec<String> {
        ["idle", "pick"].iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn boundary_windows_are_counted_apart_from_inside_ones() {
        let truth = vec![
            Truth {
                class: 0,
                t_start: 0,
                t_end: 100,
            },
            Truth {
                class: 1,
                t_start: 100,
                t_end: 200,
            },
        ];
        let mut b = Boundaries {
            threshold: 0.6,
            ..Boundaries::default()
        };
        b.push(&truth, 0, 90, &[0.9, 0.1, 0.0]); // inside, right
        b.push(&truth, 110, 200, &[0.9, 0.1, 0.0]); // inside, wrong
        b.push(&truth, 50, 150, &[0.1, 0.2, 0.7]); // across, a third action
        b.push(&truth, 50, 150, &[0.3, 0.7, 0.0]); // across, one of the two
        b.push(&truth, 50, 150, &[0.2, 0.3, 0.5]); // across, unsure
        b.push(&truth, 300, 400, &[1.0, 0.0, 0.0]); // unlabelled: not counted
        assert_eq!((b.inside_windows, b.inside_correct), (2, 1));
        assert_eq!(
            (b.boundary_windows, b.boundary_wrong, b.boundary_uncertain),
            (3, 1, 1)
        );
        assert!(
            b.text().contains("33.3 % called as a third action"),
            "{}",
            b.text()
        );
    }

    #[test]
    fn labels_csv_parses_and_refuses_bad_lines() {
        let p = Path::new("l.csv");
        let t = parse_labels("# c\nidle, 0, 10\n\nPICK,10,20\n", &classes(), p).unwrap();
        assert_eq!(
            t[1],
            Truth {
                class: 1,
                t_start: 10,
                t_end: 20
            }
        );
        assert!(
            parse_labels("screw, 0, 1", &classes(), p)
                .unwrap_err()
                .to_string()
                .contains("not one of")
        );
        assert!(
            parse_labels("idle, 5, 1", &classes(), p)
                .unwrap_err()
                .to_string()
                .contains("not after")
        );
        assert!(
            parse_labels("idle, x, 1", &classes(), p)
                .unwrap_err()
                .to_string()
                .contains("l.csv:1")
        );
    }

    #[test]
    fn confusion_summary_by_hand() {
        let s = summarise(&classes(), &[vec![3, 1], vec![0, 0]]);
        assert_eq!(s.accuracy, 0.75);
        assert_eq!(s.recall, vec![Some(0.75), None]);
        assert!(s.text.contains("75.0 %"));
    }
}
