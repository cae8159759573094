//! `evgest-classifier robustness`: how well models hold up when the scene is not the
//! training scene. Each perturbation (the scene mirrored, shifted, scaled or rolled; the
//! gesture faster or slower; events lost; noise; hot pixels) is applied to the events of
//! the recordings' held-out parts, which are then framed and classified exactly as live
//! frames are; every model sees the same perturbed events.
//!
//! The held-out part of a recording is what `evgest-framer dataset --split time` kept out
//! of training (its last `--test-fraction`), cut by the same rule, and windowed the same
//! way (step 1, short parts padded with empty frames), so the `clean` row is the trainer's
//! test set, unbalanced. `--part all` tests whole recordings a model never saw.

use crate::network::{Network, argmax};
use anyhow::{Context, Result, bail};
use evgest_formats::recording::{RawEvent, Recording};
use evgest_formats::sensor::Sensor;
use evgest_frames::fit::{Downscale, Fit, RoiChoice};
use evgest_frames::model_input::empty_frame;
use evgest_frames::{OfflineFrames, frame_events_fitted};
use evgest_model::sidecar::Sidecar;
use evgest_model::training::augment::{Augment, DEFAULT_PERTURBATIONS};
use evgest_model::training::corpus::Corpus;
use evgest_model::training::resample::to_geometry;
use evgest_model::training::{Short, time_cut, window_frames, windows};
use evgest_pipeline::camera::SensorArgs;
use std::fmt::Write as _;
use std::path::PathBuf;

#[derive(clap::Args, Clone, Debug)]
pub struct RobustnessArgs {
    /// Recordings, one sub-folder per class (the folder the models were trained from).
    #[arg(value_name = "ROOT")]
    pub root: PathBuf,
    /// A model to test (repeat to compare models side by side).
    #[arg(long = "model", value_name = "PATH", default_value = crate::live::DEFAULT_MODEL)]
    pub models: Vec<PathBuf>,
    /// A perturbation: `clean`, or terms joined by `+` (mirror, shift=PX, shift-y=PX,
    /// scale=F, rotate=DEG, speed=F, dropout=P, noise=RATE, hot=N). Repeat for more
    /// [default: each change between cells alone, then all together].
    #[arg(long = "perturb", value_name = "SPEC")]
    pub perturbations: Vec<String>,
    /// Which events are tested: `test`, the last --test-fraction of each recording (held
    /// out by the dataset builder's time split); `all`, whole recordings.
    #[arg(long, value_enum, default_value_t = Part::Test)]
    pub part: Part,
    #[arg(long, default_value_t = 0.3)]
    pub test_fraction: f64,
    /// Seed of the random parts (drop-out, noise, hot pixels); each recording adds its index.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Writes robustness.json and robustness.md here.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    #[command(flatten)]
    pub camera: SensorArgs,
    /// Also test the recordings as another camera would have recorded the same scene:
    /// their events mapped to its geometry (`evgest_model::training::resample`: sub-pixel
    /// jitter, event density scaled with the pixels), then fitted to each model as the
    /// framer's `--roi auto --downscale auto` would. A row `camera=NAME` each; repeat.
    #[arg(long = "as-camera", value_name = "SENSOR")]
    pub as_cameras: Vec<Sensor>,
}

/// What a row of the table does to the held-out events.
#[derive(Clone, Debug)]
enum Row {
    Perturb(Augment),
    Camera(Sensor),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Part {
    Test,
    All,
}

/// One model under one perturbation.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Cell {
    pub windows: u64,
    pub accuracy: f64,
    /// Recall per class (`None`: no window of that class).
    pub recall: Vec<Option<f64>>,
    /// Mean of the recalls that exist.
    pub macro_recall: f64,
    pub confusion: Vec<Vec<u64>>,
}

impl Cell {
    fn from_confusion(confusion: Vec<Vec<u64>>) -> Cell {
        let windows: u64 = confusion.iter().flatten().sum();
        let correct: u64 = (0..confusion.len()).map(|i| confusion[i][i]).sum();
        let recall = crate::offline::per_class_recall(&confusion);
        let known: Vec<f64> = recall.iter().flatten().copied().collect();
        Cell {
            windows,
            accuracy: correct as f64 / windows.max(1) as f64,
            macro_recall: known.iter().sum::<f64>() / known.len().max(1) as f64,
            recall,
            confusion,
        }
    }
}

/// `events` of `sensor` framed as `card`'s training frames were, the camera fitted to its
/// grid as the framer's `--roi auto --downscale auto` would.
pub(crate) fn model_frames(
    card: &Sidecar,
    events: &[RawEvent],
    sensor: Sensor,
) -> Result<OfflineFrames> {
    let size = (sensor.width(), sensor.height());
    let fit = Fit::resolve(
        size,
        RoiChoice::Auto,
        Downscale::Auto,
        card.geometry().size(),
    )?;
    Ok(frame_events_fitted(
        events,
        sensor,
        fit,
        card.tbr,
        card.accumulation,
        card.channel_order,
    ))
}

/// The frames of one (perturbed) part, and the windows over it.
fn classify_part(
    net: &mut Network,
    events: &[RawEvent],
    sensor: Sensor,
    empty: &[f32],
    confusion: &mut [Vec<u64>],
    class: usize,
) -> Result<()> {
    let window = net.card.window;
    let frames = model_frames(&net.card, events, sensor)?;
    for at in windows(frames.len(), window, 1, Short::Pad) {
        let ids: Vec<Option<usize>> = window_frames(at, frames.len(), window).collect();
        let probs = net
            .classify(
                ids.iter().map(|f| f.map_or(empty, |i| frames.frame(i))),
                false,
            )
            .context("classifying a window")?;
        confusion[class][argmax(&probs)] += 1;
    }
    Ok(())
}

/// The table: a row per perturbation, per model its accuracy and recall per class.
pub fn markdown(
    classes: &[String],
    models: &[String],
    specs: &[String],
    cells: &[Vec<Cell>],
) -> String {
    let mut t = String::from("| perturbation |");
    for m in models {
        let _ = write!(t, " {m}: accuracy | recall {} |", classes.join(" / "));
    }
    t.push_str("\n|---|");
    for _ in models {
        t.push_str("---:|---|");
    }
    t.push('\n');
    let pct = |x: f64| format!("{:.0} %", x * 100.0);
    for (spec, row) in specs.iter().zip(cells) {
        let _ = write!(t, "| `{spec}` |");
        for c in row {
            let recall: Vec<String> = c.recall.iter().map(|r| r.map_or("-".into(), pct)).collect();
            let _ = write!(
                t,
                " {} ({} windows) | {} |",
                pct(c.accuracy),
                c.windows,
                recall.join(" / ")
            );
        }
        t.push('\n');
    }
    t
}

pub fn run(args: RobustnessArgs) -> Result<()> {
    if !(0.0..1.0).contains(&args.test_fraction) || args.test_fraction == 0.0 {
        bail!(
            "--test-fraction {}: give a share above 0 and below 1",
            args.test_fraction
        );
    }
    let mut specs: Vec<String> = if args.perturbations.is_empty() {
        DEFAULT_PERTURBATIONS
            .iter()
            .map(|s| s.to_string())
            .collect()
    } else {
        args.perturbations.clone()
    };
    let mut rows: Vec<Row> = specs
        .iter()
        .map(|s| s.parse::<Augment>().map(Row::Perturb))
        .collect::<Result<_, _>>()?;
    for camera in &args.as_cameras {
        specs.push(format!("camera={camera}"));
        rows.push(Row::Camera(*camera));
    }
    let mut nets = Vec::new();
    for m in &args.models {
        nets.push(Network::load(m).with_context(|| format!("loading {}", m.display()))?);
    }
    let classes = nets[0].card.classes.clone();
    for (n, m) in nets.iter().zip(&args.models) {
        if n.card.classes != classes {
            bail!(
                "{} has classes {:?}, {} has {:?}: models compared side by side must share them",
                m.display(),
                n.card.classes,
                args.models[0].display(),
                classes
            );
        }
    }
    let corpus = Corpus::find(&args.root, &classes)?;
    let mut parts = Vec::new();
    for s in &corpus.sources {
        let rec = Recording::open(&s.path, args.camera.sensor())?;
        let events = match (args.part, rec.events.first(), rec.events.last()) {
            (Part::Test, Some(a), Some(b)) => {
                let cut = time_cut(a.t, b.t, args.test_fraction);
                rec.events.iter().filter(|e| e.t >= cut).copied().collect()
            }
            _ => rec.events,
        };
        parts.push((s.class, events));
    }
    // Padding in each model's own channel order (an empty TBR image is the same frame
    // whatever its size).
    let (w, h) = (args.camera.sensor().width(), args.camera.sensor().height());
    let empties: Vec<Vec<f32>> = nets
        .iter()
        .map(|n| empty_frame(w, h, n.card.channel_order))
        .collect();
    let source = args.camera.sensor();
    // Two models of one name (an old and a new default) are told apart by their folder.
    let names: Vec<String> = nets
        .iter()
        .zip(&args.models)
        .map(|(n, path)| {
            let same = nets.iter().filter(|m| m.card.name == n.card.name).count();
            let folder = path
                .parent()
                .and_then(|p| p.file_name())
                .unwrap_or_default();
            match same {
                1 => n.card.name.clone(),
                _ => format!("{} ({})", n.card.name, folder.to_string_lossy()),
            }
        })
        .collect();
    let mut cells: Vec<Vec<Cell>> = Vec::new();
    for (spec, how) in specs.iter().zip(&rows) {
        let (sensor, perturbed): (Sensor, Vec<(usize, Vec<RawEvent>)>) = match how {
            Row::Perturb(a) => (
                source,
                parts
                    .iter()
                    .enumerate()
                    .map(|(i, (class, ev))| {
                        (*class, a.apply_seeded(ev, source, args.seed + i as u64))
                    })
                    .collect(),
            ),
            Row::Camera(camera) => (
                *camera,
                parts
                    .iter()
                    .enumerate()
                    .map(|(i, (class, ev))| {
                        (
                            *class,
                            to_geometry(ev, source, *camera, args.seed + i as u64),
                        )
                    })
                    .collect(),
            ),
        };
        let mut row = Vec::new();
        for (net, empty) in nets.iter_mut().zip(&empties) {
            let mut confusion = vec![vec![0u64; classes.len()]; classes.len()];
            for (class, ev) in &perturbed {
                classify_part(net, ev, sensor, empty, &mut confusion, *class)?;
            }
            row.push(Cell::from_confusion(confusion));
        }
        eprintln!(
            "  {spec}: {}",
            row.iter()
                .zip(&names)
                .map(|(c, n)| format!("{n} {:.1} %", c.accuracy * 100.0))
                .collect::<Vec<_>>()
                .join(", ")
        );
        cells.push(row);
    }
    let table = markdown(&classes, &names, &specs, &cells);
    println!("{table}");
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    std::fs::write(args.out.join("robustness.md"), &table)?;
    let json = serde_json::json!({
        "root": args.root, "part": format!("{:?}", args.part).to_lowercase(),
        "test_fraction": args.test_fraction, "seed": args.seed, "classes": classes,
        "models": args.models.iter().zip(&names).map(|(p, n)| serde_json::json!({"path": p, "name": n})).collect::<Vec<_>>(),
        "rows": specs.iter().zip(&rows).zip(&cells).map(|((s, how), row)| match how {
            Row::Perturb(a) => serde_json::json!({"perturbation": s, "augment": a, "models": row}),
            Row::Camera(c) => serde_json::json!({"perturbation": s, "camera": c, "models": row}),
        }).collect::<Vec<_>>(),
    });
    std::fs::write(
        args.out.join("robustness.json"),
        serde_json::to_string_pretty(&json)?,
    )?;
    eprintln!(
        "evgest-classifier robustness: wrote robustness.md and robustness.json to {}",
        args.out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_count_recall_per_class_and_skip_absent_classes() {
        let c = Cell::from_confusion(vec![vec![3, 1, 0], vec![0, 0, 0], vec![2, 0, 2]]);
        assert_eq!(c.windows, 8);
        assert!((c.accuracy - 5.0 / 8.0).abs() < 1e-12);
        assert_eq!(c.recall, vec![Some(0.75), None, Some(0.5)]);
        assert!((c.macro_recall - 0.625).abs() < 1e-12);
        let classes: Vec<String> = ["a", "b", "c"].map(String::from).to_vec();
        let t = markdown(&classes, &["m".into()], &["clean".into()], &[vec![c]]);
        assert!(
            t.contains("| `clean` | 62 % (8 windows) | 75 % / - / 50 % |"),
            "{t}"
        );
    }
}
