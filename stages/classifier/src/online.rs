//! `evgest-classifier online`: how a robot would live with a model, measured on continuous
//! streams instead of pre-cut clips. The held-out parts of the recordings (what
//! `evgest-framer dataset --split time` kept out of training: each recording's last
//! `--test-fraction`) are cut into pieces and played back to back in many seeded orders:
//! an action, often an idle stretch, another action; some played twice in a row (a
//! repeated action), some cut short (a partial one). Each stream is framed and classified
//! as the live pipeline does, at the live stride, and its windows validated as the bridge
//! would; `evgest_robot::online` scores the episodes (onset-to-decision latency, missed
//! actions, false triggers and flicker per minute, uncertain time), the raw windows, and
//! the calibration of the window probabilities (expected calibration error, a reliability
//! diagram).
//!
//! Calibration is fitted on a split of its own: the first `--calibration-share` of every
//! held-out part makes the calibration streams, the rest the evaluation streams, so a
//! temperature is never judged on the windows it was fitted on, and no figure comes from
//! training data. Every model is measured as its sidecar says (its temperature, if it has
//! one) and, with `--calibrate`, with the temperature fitted here; `--write-calibration`
//! stores that temperature in each model's sidecar. The streams' events, labels, pieces and
//! seed are written out, so a run can be repeated (or a stream replayed live).

use crate::network::{Network, argmax};
use crate::offline::{classify_all, live_windows, worker_threads};
use crate::robustness::model_frames;
use anyhow::{Context, Result, bail};
use evgest_formats::labels::{self, Labelled};
use evgest_formats::npy::write_events;
use evgest_formats::recording::{RawEvent, Recording};
use evgest_formats::sensor::Sensor;
use evgest_model::calibration::{self, fit_temperature};
use evgest_model::training::corpus::Corpus;
use evgest_model::training::time_cut;
use evgest_model::window::WindowSpec;
use evgest_pipeline::camera::SensorArgs;
use evgest_plot::{Span, line_chart_png, timeline_png};
use evgest_robot::config::Config;
use evgest_robot::evaluate::{Decision, Truth, truth_at};
use evgest_robot::online::{OnlineSummary, ReliabilityBin, Tally, calibration_error};
use evgest_robot::validate::{ValidationConfig, Validator};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The targets of a decision a robot can trust, on held-out continuous streams.
pub const TARGETS: Targets = Targets {
    raw_accuracy: 0.90,
    false_triggers_per_min: 1.0,
    onset_p95_ms: 1500.0,
    ece: 0.05,
};

/// What "good enough to act on" means, in [`OnlineSummary`]'s terms.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Targets {
    /// Raw window accuracy, at least.
    pub raw_accuracy: f64,
    /// False triggers per minute, at most.
    pub false_triggers_per_min: f64,
    /// Onset-to-decision latency's 95th percentile, ms, at most.
    pub onset_p95_ms: f64,
    /// Expected calibration error, at most.
    pub ece: f64,
}

#[derive(clap::Args, Clone, Debug)]
pub struct OnlineArgs {
    /// Recordings, one sub-folder per class (the folder the models were trained from).
    #[arg(value_name = "ROOT")]
    pub root: PathBuf,
    /// A model to measure (repeat to compare models side by side, in one run).
    #[arg(long = "model", value_name = "PATH", default_value = crate::live::DEFAULT_MODEL)]
    pub models: Vec<PathBuf>,
    /// Evaluation streams to make.
    #[arg(long, default_value_t = 20)]
    pub streams: usize,
    /// Actions (and idle stretches) in each stream.
    #[arg(long, default_value_t = 12)]
    pub episodes: usize,
    /// A piece shorter than this is played again (a repeated action) until its episode
    /// lasts this long, ms; held-out parts are short, a window is 1.5 s.
    #[arg(long, default_value_t = 1500)]
    pub min_episode_ms: u64,
    /// The stride the windows are classified at (the live default is 2).
    #[arg(long, default_value_t = 2)]
    pub stride: usize,
    /// The share of each recording held out of training, at its end (as the dataset
    /// builder's --test-fraction).
    #[arg(long, default_value_t = 0.3)]
    pub test_fraction: f64,
    /// The first share of each held-out part that makes the calibration streams; the rest
    /// makes the evaluation streams.
    #[arg(long, default_value_t = 0.5)]
    pub calibration_share: f64,
    /// Fit a temperature per model on the calibration streams and measure with it too.
    #[arg(long)]
    pub calibrate: bool,
    /// With --calibrate: store the fitted temperature in each model's sidecar.
    #[arg(long, requires = "calibrate")]
    pub write_calibration: bool,
    /// The robot config whose [validation] the decisions go through (default: the
    /// bridge's defaults, smoothing 3, min_confidence 0.6, min_dwell_ms 100).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Seed of the streams (stream k uses seed + k).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Writes online.json, online.md, the streams and the plots here.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    #[command(flatten)]
    pub camera: SensorArgs,
}

/// A stretch of one recording's held-out part.
#[derive(Clone, Debug, serde::Serialize)]
struct Piece {
    source: String,
    class: usize,
    /// Its events, in the recording's time.
    #[serde(skip)]
    events: Vec<RawEvent>,
}

/// Pieces by class index.
type PerClass = Vec<Vec<Piece>>;

/// A continuous stream: its events on one timeline, what happens when, and the pieces it
/// was made of.
struct Stream {
    events: Vec<RawEvent>,
    truth: Vec<Truth>,
    /// (source, class, first µs, last µs in the source's time, times played).
    made_of: Vec<serde_json::Value>,
}

/// The held-out part of every recording, cut in two at `share` of its time: the pieces of
/// the calibration streams and those of the evaluation streams, per class.
fn held_out_pieces(
    corpus: &Corpus,
    sensor: Sensor,
    test_fraction: f64,
    share: f64,
) -> Result<(PerClass, PerClass)> {
    let n = corpus.classes.len();
    let (mut calibration, mut evaluation) = (vec![vec![]; n], vec![vec![]; n]);
    for src in &corpus.sources {
        let rec = Recording::open(&src.path, sensor)?;
        let (Some(a), Some(b)) = (rec.events.first(), rec.events.last()) else {
            continue;
        };
        let cut = time_cut(a.t, b.t, test_fraction);
        let held: Vec<RawEvent> = rec.events.iter().filter(|e| e.t >= cut).copied().collect();
        let split = cut + ((b.t - cut) as f64 * share) as i64;
        let piece = |events: Vec<RawEvent>| Piece {
            source: src.path.display().to_string(),
            class: src.class,
            events,
        };
        let (cal, eval): (Vec<RawEvent>, Vec<RawEvent>) = held.iter().partition(|e| e.t < split);
        if !cal.is_empty() {
            calibration[src.class].push(piece(cal));
        }
        if !eval.is_empty() {
            evaluation[src.class].push(piece(eval));
        }
    }
    Ok((calibration, evaluation))
}

/// One stream of `episodes` actions from `pieces` (per class), drawn with `seed`: after an
/// action an idle stretch four times in ten (`idle` is that class's index), else another
/// action; three in ten cut to a random 50–100 % of their piece; a piece played again
/// until its episode lasts `min_episode_us`, and a quarter of them once more (repeated
/// actions).
fn make_stream(
    pieces: &[Vec<Piece>],
    idle: Option<usize>,
    episodes: usize,
    min_episode_us: i64,
    seed: u64,
) -> Stream {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let usable: Vec<usize> = (0..pieces.len())
        .filter(|&c| !pieces[c].is_empty())
        .collect();
    let mut stream = Stream {
        events: Vec::new(),
        truth: Vec::new(),
        made_of: Vec::new(),
    };
    let mut cursor = 0i64;
    let mut previous: Option<usize> = None;
    if usable.is_empty() {
        return stream;
    }
    for _ in 0..episodes {
        let idle_next = idle.is_some_and(|i| usable.contains(&i))
            && previous.is_some_and(|p| Some(p) != idle)
            && rng.random::<f64>() < 0.4;
        let class = if idle_next {
            idle.unwrap()
        } else {
            let others: Vec<usize> = usable
                .iter()
                .copied()
                .filter(|&c| Some(c) != previous && Some(c) != idle)
                .collect();
            let from = if others.is_empty() { &usable } else { &others };
            from[rng.random_range(0..from.len())]
        };
        previous = Some(class);
        let piece = &pieces[class][rng.random_range(0..pieces[class].len())];
        let (t0, t1) = (piece.events[0].t, piece.events[piece.events.len() - 1].t);
        let (mut from, mut to) = (t0, t1);
        if rng.random::<f64>() < 0.3 && t1 > t0 {
            let keep = ((t1 - t0) as f64 * rng.random_range(0.5..1.0)) as i64;
            from = t0 + rng.random_range(0..=(t1 - t0 - keep));
            to = from + keep;
        }
        let once = to - from + 1;
        let times = (min_episode_us.max(1) + once - 1) / once + (rng.random::<f64>() < 0.25) as i64;
        for _ in 0..times {
            let start = cursor;
            for e in piece.events.iter().filter(|e| e.t >= from && e.t <= to) {
                stream.events.push(RawEvent {
                    t: e.t - from + start,
                    ..*e
                });
            }
            cursor = start + (to - from) + 1;
            stream.truth.push(Truth {
                class,
                t_start: start,
                t_end: cursor,
            });
        }
        stream.made_of.push(serde_json::json!({
            "source": piece.source, "class": class, "from_us": from, "to_us": to, "times": times,
        }));
    }
    stream
}

/// A model's windows over one stream: their ends and their probabilities as the network
/// gives them (no temperature).
struct Classified {
    ends: Vec<i64>,
    probs: Vec<Vec<f32>>,
}

fn classify_stream(
    net: &mut Network,
    stream: &Stream,
    sensor: Sensor,
    stride: usize,
) -> Result<Classified> {
    let frames = model_frames(&net.card, &stream.events, sensor)?;
    let spec = WindowSpec {
        length: net.card.window,
        stride,
    };
    spec.validate().context("--stride")?;
    let windows = live_windows(&frames, spec);
    let saved = net.temperature();
    net.set_temperature(1.0);
    let result = classify_all(net, &windows, &frames, worker_threads(None, windows.len()));
    net.set_temperature(saved);
    Ok(Classified {
        ends: windows
            .iter()
            .map(|w| frames.spans[*w.last().unwrap()].1)
            .collect(),
        probs: result?.probs,
    })
}

/// The probabilities at temperature `t`.
fn at_temperature(probs: &[Vec<f32>], t: f32) -> Vec<Vec<f32>> {
    probs
        .iter()
        .map(|p| {
            let mut q = p.clone();
            calibration::apply_to_probabilities(t, &mut q);
            q
        })
        .collect()
}

/// One model at one temperature over every evaluation stream.
#[derive(Clone, Debug, serde::Serialize)]
struct Measured {
    model: String,
    temperature: f32,
    /// Where the temperature came from: `none`, `sidecar`, `fitted`.
    calibration: &'static str,
    summary: OnlineSummary,
    ece: f64,
    /// Per tenth of confidence: the windows in it, their mean confidence and accuracy.
    reliability: Vec<Option<ReliabilityBin>>,
}

fn measure(
    classified: &[Classified],
    streams: &[Stream],
    t: f32,
    validation: &ValidationConfig,
    grace_us: i64,
) -> Measurement {
    let mut tally = Tally::default();
    let mut predictions = Vec::new();
    let mut decisions = Vec::new();
    for (c, s) in classified.iter().zip(streams) {
        let probs = at_temperature(&c.probs, t);
        let mut validator = Validator::new(validation.clone());
        let (mut raw, mut validated) = (Vec::new(), Vec::new());
        for (&t_end, p) in c.ends.iter().zip(&probs) {
            let top = argmax(p);
            raw.push(Decision {
                t: t_end,
                label: Some(top),
            });
            validated.push(Decision {
                t: t_end,
                label: validator.push(t_end, p).state.action(),
            });
            if let Some(gt) = truth_at(&s.truth, t_end) {
                predictions.push((p[top] as f64, top == gt));
            }
        }
        tally.add(&Tally::of_stream(&raw, &validated, &s.truth, grace_us));
        decisions.push((raw, validated));
    }
    let (ece, reliability) = calibration_error(&predictions, 10);
    Measurement {
        tally,
        ece,
        reliability,
        decisions,
    }
}

/// What [`measure`] found: the counts, the calibration, and each stream's raw and
/// validated decisions.
struct Measurement {
    tally: Tally,
    ece: f64,
    reliability: Vec<Option<ReliabilityBin>>,
    decisions: Vec<(Vec<Decision>, Vec<Decision>)>,
}

/// Makes the streams, measures every model on them, writes the report.
pub fn run(args: OnlineArgs) -> Result<()> {
    if !(0.0..1.0).contains(&args.calibration_share) {
        bail!(
            "--calibration-share {}: give a share from 0 to below 1",
            args.calibration_share
        );
    }
    if args.streams == 0 || args.episodes < 2 {
        bail!("--streams must be at least 1 and --episodes at least 2 (the first is not scored)");
    }
    let sensor = args.camera.sensor();
    let corpus = Corpus::find(&args.root, &[])?;
    let classes = corpus.classes.clone();
    let idle = classes.iter().position(|c| c == "idle");
    let min_us = args.min_episode_ms as i64 * 1000;
    let (cal_pieces, eval_pieces) =
        held_out_pieces(&corpus, sensor, args.test_fraction, args.calibration_share)?;
    let eval: Vec<Stream> = (0..args.streams)
        .map(|k| {
            make_stream(
                &eval_pieces,
                idle,
                args.episodes,
                min_us,
                args.seed + k as u64,
            )
        })
        .collect();
    let cal: Vec<Stream> = if args.calibrate {
        (0..args.streams)
            .map(|k| {
                make_stream(
                    &cal_pieces,
                    idle,
                    args.episodes,
                    min_us,
                    args.seed + 1_000_000 + k as u64,
                )
            })
            .collect()
    } else {
        Vec::new()
    };
    if eval.iter().all(|s| s.events.is_empty()) {
        bail!(
            "the held-out parts of {} hold no events to stream (--test-fraction {}, \
             --calibration-share {})",
            args.root.display(),
            args.test_fraction,
            args.calibration_share
        );
    }
    if args.calibrate && cal.iter().all(|s| s.events.is_empty()) {
        bail!("--calibrate: the calibration share of the held-out parts holds no events");
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    write_streams(&args, &classes, &eval)?;
    let validation = match &args.config {
        Some(p) => Config::from_path(p)?.validation.unwrap_or_default(),
        None => ValidationConfig::default(),
    };
    let mut rows: Vec<Measured> = Vec::new();
    for path in &args.models {
        let mut net = Network::load(path)?;
        if net.card.classes != classes {
            bail!(
                "model '{}' classifies {:?}, but {} holds {:?}",
                net.card.name,
                net.card.classes,
                args.root.display(),
                classes
            );
        }
        let grace_us = net.card.window as i64 * net.card.tbr.period_us;
        let classified: Vec<Classified> = eval
            .iter()
            .map(|s| classify_stream(&mut net, s, sensor, args.stride))
            .collect::<Result<_>>()?;
        let mut variants: Vec<(f32, &'static str)> = vec![(1.0, "none")];
        if net.card.calibration.is_some() {
            variants.push((net.card.temperature(), "sidecar"));
        }
        if args.calibrate {
            let mut fit_on = Vec::new();
            for s in &cal {
                let c = classify_stream(&mut net, s, sensor, args.stride)?;
                for (t_end, p) in c.ends.iter().zip(c.probs) {
                    if let Some(gt) = truth_at(&s.truth, *t_end) {
                        fit_on.push((p, gt));
                    }
                }
            }
            let t = fit_temperature(&fit_on).context("no labelled calibration windows")?;
            variants.push((t, "fitted"));
            if args.write_calibration {
                write_calibration(path, t, &args, fit_on.len())?;
            }
        }
        for (k, (t, how)) in variants.into_iter().enumerate() {
            let m = measure(&classified, &eval, t, &validation, grace_us);
            if k == 0 {
                plot_stream(
                    &args.out,
                    &net.card.name,
                    &classes,
                    &eval[0],
                    &m.decisions[0],
                )?;
            }
            rows.push(Measured {
                model: net.card.name.clone(),
                temperature: t,
                calibration: how,
                summary: m.tally.summary(),
                ece: m.ece,
                reliability: m.reliability,
            });
        }
    }
    let md = markdown(&rows);
    print!("{md}");
    std::fs::write(args.out.join("online.md"), &md)?;
    plot_reliability(&args.out, &rows)?;
    let json = serde_json::json!({
        "schema": "evgest-online/1",
        "classes": classes,
        "recordings": args.root,
        "streams": args.streams, "episodes": args.episodes, "stride": args.stride,
        "test_fraction": args.test_fraction, "calibration_share": args.calibration_share,
        "seed": args.seed, "validation": validation, "targets": TARGETS,
        "results": rows,
    });
    std::fs::write(
        args.out.join("online.json"),
        serde_json::to_string_pretty(&json)?,
    )?;
    eprintln!(
        "evgest-classifier online: wrote online.md, online.json, reliability.png, the streams \
         and their labels to {}",
        args.out.display()
    );
    Ok(())
}

/// Each evaluation stream as EDAT24 events and labels (`offline --labels` reads them, and
/// `acquire replay` plays them), and what every stream was made of, with the seed.
fn write_streams(args: &OnlineArgs, classes: &[String], streams: &[Stream]) -> Result<()> {
    let mut made = Vec::new();
    for (k, s) in streams.iter().enumerate() {
        write_events(&args.out.join(format!("stream-{k}_events.npy")), &s.events)?;
        let labelled: Vec<Labelled> = s
            .truth
            .iter()
            .map(|t| Labelled {
                label: classes[t.class].clone(),
                t_start: t.t_start,
                t_end: t.t_end,
            })
            .collect();
        std::fs::write(
            args.out.join(format!("stream-{k}.labels.csv")),
            labels::write(
                &labelled,
                &format!("evgest-classifier online, seed {}", args.seed + k as u64),
            ),
        )?;
        made.push(serde_json::json!({"seed": args.seed + k as u64, "pieces": s.made_of}));
    }
    std::fs::write(
        args.out.join("streams.json"),
        serde_json::to_string_pretty(&serde_json::json!({
            "recordings": args.root, "test_fraction": args.test_fraction,
            "calibration_share": args.calibration_share, "streams": made,
        }))?,
    )?;
    Ok(())
}

/// Stores temperature `t` in the sidecar of `model`, keeping everything else in it.
fn write_calibration(model: &Path, t: f32, args: &OnlineArgs, windows: usize) -> Result<()> {
    let path = evgest_model::sidecar::sidecar_path(model);
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut json: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    json["calibration"] = serde_json::json!({
        "temperature": t,
        "fitted_on": format!(
            "evgest-classifier online --calibrate: {windows} windows of {} calibration streams \
             (the first {:.0} % of each held-out part of {}), seed {}",
            args.streams, args.calibration_share * 100.0, args.root.display(), args.seed + 1_000_000
        ),
    });
    std::fs::write(&path, serde_json::to_string_pretty(&json)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    eprintln!(
        "evgest-classifier online: wrote temperature {t:.3} to {}",
        path.display()
    );
    Ok(())
}

/// The report's table: per model and temperature, the four target figures and the rest.
fn markdown(rows: &[Measured]) -> String {
    let ms = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.0} ms", v));
    let pct = |x: f64| format!("{:.0} %", x * 100.0);
    let mut t = format!(
        "| model | temperature | raw window accuracy (≥ {}) | false triggers / min (≤ {}) | onset p50 | onset p95 (≤ {} ms) | ECE (≤ {}) | missed | uncertain | flicker / min |\n\
         |---|---|---:|---:|---:|---:|---:|---:|---:|---:|\n",
        pct(TARGETS.raw_accuracy),
        TARGETS.false_triggers_per_min,
        TARGETS.onset_p95_ms,
        TARGETS.ece
    );
    for r in rows {
        let s = &r.summary;
        let _ = writeln!(
            t,
            "| {} | {:.2} ({}) | {} ({} windows) | {:.1} | {} | {} | {:.3} | {} of {} | {} | {:.1} |",
            r.model,
            r.temperature,
            r.calibration,
            pct(s.raw_accuracy),
            s.windows,
            s.false_triggers_per_min,
            ms(s.onset_p50_ms),
            ms(s.onset_p95_ms),
            r.ece,
            s.missed,
            s.episodes,
            pct(s.uncertain_share),
            s.flicker_per_min,
        );
    }
    if let Some(s) = rows.first().map(|r| &r.summary) {
        let _ = writeln!(
            t,
            "\n{:.1} minutes of held-out streams per model.",
            s.minutes
        );
    }
    t
}

/// The first stream over time: its labels, the raw windows and the validated decisions.
fn plot_stream(
    out: &Path,
    model: &str,
    classes: &[String],
    stream: &Stream,
    (raw, validated): &(Vec<Decision>, Vec<Decision>),
) -> Result<()> {
    let secs = |t: i64| t as f64 / 1e6;
    let spans = |ds: &[Decision]| -> Vec<Span> {
        ds.windows(2)
            .map(|w| Span {
                t_start: secs(w[0].t),
                t_end: secs(w[1].t),
                // Uncertain is drawn as one more class after the model's.
                class: w[0].label.unwrap_or(classes.len()),
            })
            .collect()
    };
    let truth: Vec<Span> = stream
        .truth
        .iter()
        .map(|t| Span {
            t_start: secs(t.t_start),
            t_end: secs(t.t_end),
            class: t.class,
        })
        .collect();
    let t_max = stream.truth.last().map_or(0.0, |t| secs(t.t_end));
    let mut legend = classes.to_vec();
    legend.push(evgest_robot::validate::UNCERTAIN.to_string());
    timeline_png(
        &out.join(format!("stream-0-{model}.png")),
        &format!("{model}: stream 0, labels, raw and validated output"),
        &legend,
        &[
            ("labels", truth),
            ("raw", spans(raw)),
            ("validated", spans(validated)),
        ],
        0.0,
        t_max,
    )?;
    Ok(())
}

/// Accuracy against confidence, per model and temperature, with the diagonal a calibrated
/// model follows.
fn plot_reliability(out: &Path, rows: &[Measured]) -> Result<()> {
    let mut series: Vec<(String, Vec<(f64, f64)>)> =
        vec![("calibrated".to_string(), vec![(0.0, 0.0), (1.0, 1.0)])];
    for r in rows {
        let points: Vec<(f64, f64)> = r
            .reliability
            .iter()
            .flatten()
            .map(|b| (b.confidence, b.accuracy))
            .collect();
        series.push((format!("{} T={:.2}", r.model, r.temperature), points));
    }
    let refs: Vec<(&str, Vec<(f64, f64)>)> = series
        .iter()
        .map(|(n, p)| (n.as_str(), p.clone()))
        .collect();
    line_chart_png(
        &out.join("reliability.png"),
        "reliability: accuracy against confidence, held-out stream windows",
        "confidence (top probability)",
        "accuracy",
        &refs,
        &[],
    )?;
    Ok(())
}
