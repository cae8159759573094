//! `evgest-classifier offline`: classify a recording, or recordings back to back, through
//! the same framing and model code as the live pipeline, against ground truth, far faster
//! than real time. Writes a per-window CSV, prints accuracy per class and the confusion
//! matrix, and draws the prediction/ground-truth timeline (the paper's Fig. 6).

use crate::network::{Network, argmax};
use anyhow::{Context, Result, bail};
use evgest::pipeline::frame_events;
use evgest::plot::{Span, timeline_png};
use evgest::recording::{Segment, concatenate, open_all};
use evgest::sensor::Sensor;
use evgest::window::{SlidingWindow, WindowSpec};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(clap::Args, Clone, Debug)]
pub struct OfflineArgs {
    /// Recordings (.npy or .aedat), classified as one stream, back to back.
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
    #[arg(long, default_value = "davis240c")]
    pub sensor: Sensor,
}

/// A labelled stretch of sensor time.
#[derive(Clone, Debug, PartialEq)]
pub struct Truth {
    pub class: usize,
    pub t_start: i64,
    pub t_end: i64,
}

/// The class whose stretch overlaps `[t0, t1)` most, if any does.
pub fn truth_of(truth: &[Truth], t0: i64, t1: i64) -> Option<usize> {
    truth
        .iter()
        .map(|s| (s.class, s.t_end.min(t1) - s.t_start.max(t0)))
        .filter(|(_, overlap)| *overlap > 0)
        .max_by_key(|(_, overlap)| *overlap)
        .map(|(c, _)| c)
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

/// Parses `label, start_us, end_us` lines (blank lines and `#` comments skipped).
pub fn parse_labels(text: &str, classes: &[String], path: &Path) -> Result<Vec<Truth>> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let at = || format!("{}:{}", path.display(), n + 1);
        if f.len() != 3 {
            bail!("{}: expected 'label, start_us, end_us', got '{line}'", at());
        }
        let num = |s: &str| {
            s.parse::<i64>()
                .with_context(|| format!("{}: '{s}' is not a time in µs", at()))
        };
        let (t_start, t_end) = (num(f[1])?, num(f[2])?);
        if t_end <= t_start {
            bail!("{}: the end {t_end} is not after the start {t_start}", at());
        }
        out.push(Truth {
            class: class_index(classes, f[0], &at())?,
            t_start,
            t_end,
        });
    }
    Ok(out)
}

pub fn run(args: OfflineArgs) -> Result<()> {
    let started = Instant::now();
    let mut net = Network::load(&args.model).map_err(anyhow::Error::msg)?;
    let classes = net.card.classes.clone();
    let spec = WindowSpec {
        length: net.card.window,
        stride: args.stride,
    };
    spec.validate().map_err(anyhow::Error::msg)?;
    let recordings = open_all(&args.recordings, args.sensor)?;
    let (events, segments) = concatenate(&recordings, 0);
    let truth = match &args.labels {
        Some(p) => parse_labels(
            &std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
            &classes,
            p,
        )?,
        None => truth_from_segments(&segments, &classes)?,
    };
    let frames = frame_events(&events, args.sensor, net.card.tbr, net.card.channel_order);
    let mut window: SlidingWindow<usize> = SlidingWindow::new(spec);
    let n = classes.len();
    let mut confusion = vec![vec![0u64; n]; n];
    let mut csv =
        String::from("window_start_us,window_end_us,first_frame,last_frame,predicted,truth");
    for c in &classes {
        let _ = write!(csv, ",p_{c}");
    }
    csv.push('\n');
    let (mut predicted_spans, mut truth_spans) = (Vec::new(), Vec::new());
    let t_origin = frames.spans.first().map(|s| s.0).unwrap_or(0);
    let secs = |t: i64| (t - t_origin) as f64 / 1e6;
    let mut inference = std::time::Duration::ZERO;
    for i in 0..frames.len() {
        if !window.push(i as u64, i).0 {
            continue;
        }
        let (first, last) = window.span().unwrap();
        let t0 = Instant::now();
        let probs = net
            .classify(window.frames().map(|&f| frames.frame(f)), false)
            .map_err(anyhow::Error::msg)?;
        inference += t0.elapsed();
        let pred = argmax(&probs);
        let (t_start, t_end) = (
            frames.spans[first as usize].0,
            frames.spans[last as usize].1,
        );
        let gt = truth_of(&truth, t_start, t_end);
        if let Some(g) = gt {
            confusion[g][pred] += 1;
        }
        let _ = write!(
            csv,
            "{t_start},{t_end},{first},{last},{},{}",
            classes[pred],
            gt.map(|g| classes[g].as_str()).unwrap_or("")
        );
        for p in &probs {
            let _ = write!(csv, ",{p:.6}");
        }
        csv.push('\n');
        // On the timeline a window's label is drawn over its newest `stride` frames.
        let newest = frames.spans[(last as usize + 1).saturating_sub(spec.stride)].0;
        predicted_spans.push(Span {
            t_start: secs(newest),
            t_end: secs(t_end),
            class: pred,
        });
    }
    for t in &truth {
        truth_spans.push(Span {
            t_start: secs(t.t_start),
            t_end: secs(t.t_end),
            class: t.class,
        });
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    std::fs::write(args.out.join("windows.csv"), &csv)?;
    let t_max = frames.spans.last().map(|s| secs(s.1)).unwrap_or(0.0);
    timeline_png(
        &args.out.join("timeline.png"),
        &format!(
            "{}: prediction vs ground truth (stride {})",
            net.card.name, spec.stride
        ),
        &classes,
        &[
            ("prediction", predicted_spans),
            ("ground truth", truth_spans),
        ],
        0.0,
        t_max,
    )?;
    let wall = started.elapsed().as_secs_f64();
    let sensor_s = (events.last().map(|e| e.t).unwrap_or(0)
        - events.first().map(|e| e.t).unwrap_or(0)) as f64
        / 1e6;
    let summary = summarise(&classes, &confusion);
    let windows_n: u64 = confusion.iter().flatten().sum();
    println!("{}", summary.text);
    println!(
        "{} frames, {} labelled windows; {:.2} s of recording classified in {:.2} s ({:.1}× real time; network {:.1} ms per window)",
        frames.len(),
        windows_n,
        sensor_s,
        wall,
        sensor_s / wall,
        inference.as_secs_f64() * 1e3 / windows_n.max(1) as f64
    );
    if !net.card.trained {
        println!(
            "note: model '{}' is UNTRAINED; these numbers mean nothing",
            net.card.name
        );
    }
    let json = serde_json::json!({
        "model": net.card.name, "trained": net.card.trained, "stride": spec.stride, "classes": classes,
        "confusion": confusion, "accuracy": summary.accuracy, "per_class_recall": summary.recall,
        "frames": frames.len(), "windows": windows_n, "recording_s": sensor_s, "wall_s": wall,
        "realtime_factor": sensor_s / wall,
        "recordings": args.recordings,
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

/// Accuracy, per-class recall and a printable confusion matrix.
pub struct Summary {
    pub accuracy: f64,
    pub recall: Vec<Option<f64>>,
    pub text: String,
}

pub fn summarise(classes: &[String], confusion: &[Vec<u64>]) -> Summary {
    let total: u64 = confusion.iter().flatten().sum();
    let correct: u64 = (0..classes.len()).map(|i| confusion[i][i]).sum();
    let accuracy = if total == 0 {
        0.0
    } else {
        correct as f64 / total as f64
    };
    let recall: Vec<Option<f64>> = confusion
        .iter()
        .enumerate()
        .map(|(i, row)| {
            let n: u64 = row.iter().sum();
            (n > 0).then(|| row[i] as f64 / n as f64)
        })
        .collect();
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
    fn truth_is_the_largest_overlap() {
        let t = vec![
            Truth {
                class: 0,
                t_start: 0,
                t_end: 100,
            },
            Truth {
                class: 1,
                t_start: 100,
                t_end: 300,
            },
        ];
        assert_eq!(truth_of(&t, 50, 140), Some(0));
        assert_eq!(truth_of(&t, 60, 200), Some(1));
        assert_eq!(truth_of(&t, 400, 500), None);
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
