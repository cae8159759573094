//! `evgest-framer dataset`: a folder of recordings → training windows as `.npy` + manifest,
//! framed by the same pipeline as the live framer (a training frame is a live frame).

use crate::FrameArgs;
use anyhow::{Context, Result, bail};
use evgest_formats::recording::{RawEvent, Recording};
use evgest_formats::sensor::Sensor;
use evgest_frames::frame_events_with;
use evgest_frames::model_input::FrameProcessor;
use evgest_pipeline::training::augment::{Augment, AugmentRanges};
use evgest_pipeline::training::{
    Short, Split, WindowAt, subset, test_count, time_cut, window_frames, windows,
};
use evgest_pipeline::wire::{FRAME_SIDE, FRAME_VALUES};
use indicatif::{ProgressBar, ProgressStyle};
use ndarray::{Array1, Array5};
use ndarray_npy::write_npy;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Clone, Debug)]
pub struct DatasetArgs {
    /// Folder with one sub-folder per class holding `<name>_events.npy`, `<name>.aedat`
    /// (jAER, or `evgest-acquire record`) or `<name>.aedat4` (iniVation DV) recordings
    /// (EDAT24's layout).
    #[arg(value_name = "ROOT")]
    pub root: PathBuf,
    /// Output folder: train_x.npy, train_y.npy, test_x.npy, test_y.npy, manifest.json.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Classes in label order (default: the sub-folders, sorted).
    #[arg(long, value_delimiter = ',')]
    pub classes: Vec<String>,
    #[arg(long, value_enum, default_value_t = Split::Time)]
    pub split: Split,
    /// Share of each recording (split time) or of each class's windows (split windows) for test.
    #[arg(long, default_value_t = 0.3)]
    pub test_fraction: f64,
    /// Frames in a window.
    #[arg(long, default_value_t = 15)]
    pub window: usize,
    /// Frames between window starts (1 = 93 % overlap at 15).
    #[arg(long, default_value_t = 1)]
    pub step: usize,
    /// Sequences shorter than one window: pad with empty frames, or skip.
    #[arg(long, value_enum, default_value_t = Short::Pad)]
    pub short: Short,
    /// Augmented copies of every training recording (0 = none); test data is never augmented.
    #[arg(long, default_value_t = 0)]
    pub augment: usize,
    /// Largest spatial shift of an augmented copy, pixels.
    #[arg(long, default_value_t = 12)]
    pub max_shift_px: i32,
    /// Keep the same number of windows of every class (a seeded random subset).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub balance: bool,
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    #[arg(long, default_value = "davis240c")]
    pub sensor: Sensor,
    #[command(flatten)]
    pub frame: FrameArgs,
}

/// The frames of one sequence and the windows taken from it.
struct Part {
    class: usize,
    test: bool,
    source: String,
    variant: Option<Augment>,
    frames: Vec<f32>,
    n_frames: usize,
    windows: Vec<WindowAt>,
}

fn find_recordings(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut found: Vec<PathBuf> = Vec::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let p = entry?.path();
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if name.ends_with("_events.npy") || name.ends_with(".aedat4") {
            found.push(p);
        } else if name.ends_with(".aedat") {
            // EDAT24 ships both forms of a recording; use the .npy when it is there.
            let stem = name.trim_end_matches(".aedat");
            if !dir.join(format!("{stem}_events.npy")).exists() {
                found.push(p);
            }
        }
    }
    found.sort();
    Ok(found)
}

pub fn run(args: DatasetArgs) -> Result<()> {
    let tbr = args.frame.tbr()?;
    let accumulation = args.frame.accumulation()?;
    let order = args.frame.channel_order;
    let mut classes = args.classes.clone();
    if classes.is_empty() {
        for e in std::fs::read_dir(&args.root)
            .with_context(|| format!("reading {}", args.root.display()))?
        {
            let p = e?.path();
            if p.is_dir() {
                classes.push(p.file_name().unwrap().to_string_lossy().into_owned());
            }
        }
        classes.sort();
    }
    if classes.is_empty() {
        bail!(
            "{}: no class folders; expected ROOT/<class>/<name>_events.npy",
            args.root.display()
        );
    }
    let mut sources = Vec::new();
    for (k, c) in classes.iter().enumerate() {
        let recs = find_recordings(&args.root.join(c))?;
        if recs.is_empty() {
            bail!(
                "{}: no recordings for class '{c}'",
                args.root.join(c).display()
            );
        }
        sources.extend(recs.into_iter().map(|p| (k, p)));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let ranges = AugmentRanges {
        max_shift_px: args.max_shift_px,
        ..Default::default()
    };
    let empty = {
        let mut p = FrameProcessor::new(args.sensor.width(), args.sensor.height(), order);
        let mut v = vec![0.0; FRAME_VALUES];
        p.process(
            &vec![0; args.sensor.width() as usize * args.sensor.height() as usize],
            &mut v,
        );
        v
    };
    let bar = ProgressBar::new(sources.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{prefix:>8} [{bar:30}] {pos}/{len} recordings {msg}")?
            .progress_chars("=> "),
    );
    bar.set_prefix("framing");
    let mut parts: Vec<Part> = Vec::new();
    let mut skipped_short = 0;
    for (class, path) in &sources {
        bar.set_message(path.file_name().unwrap().to_string_lossy().into_owned());
        let rec = Recording::open(path, args.sensor)?;
        let events = rec.events;
        let source = path.display().to_string();
        let (train_ev, test_ev): (Vec<RawEvent>, Vec<RawEvent>) =
            match (args.split, events.first(), events.last()) {
                (Split::Time, Some(a), Some(b)) => {
                    let cut = time_cut(a.t, b.t, args.test_fraction);
                    events.iter().partition(|e| e.t < cut)
                }
                _ => (events, vec![]),
            };
        let mut add =
            |events: &[RawEvent], test: bool, variant: Option<Augment>, parts: &mut Vec<Part>| {
                let f = frame_events_with(events, args.sensor, tbr, accumulation, order);
                let ws = windows(f.len(), args.window, args.step, args.short);
                if ws.is_empty() && !f.is_empty() {
                    skipped_short += 1;
                }
                parts.push(Part {
                    class: *class,
                    test,
                    source: source.clone(),
                    variant,
                    n_frames: f.len(),
                    frames: f.values,
                    windows: ws,
                });
            };
        add(&train_ev, false, None, &mut parts);
        if !test_ev.is_empty() {
            add(&test_ev, true, None, &mut parts);
        }
        for _ in 0..args.augment {
            let a = Augment::draw(&ranges, &mut rng);
            let augmented = a.apply(&train_ev, args.sensor, &mut rng);
            add(&augmented, false, Some(a), &mut parts);
        }
        bar.inc(1);
    }
    bar.finish_with_message("done");

    // Every window as (part, start), per class and side.
    let n_classes = classes.len();
    let mut pools: Vec<[Vec<(usize, WindowAt)>; 2]> =
        (0..n_classes).map(|_| [vec![], vec![]]).collect();
    for (i, p) in parts.iter().enumerate() {
        for &w in &p.windows {
            pools[p.class][p.test as usize].push((i, w));
        }
    }
    let mut chosen: [Vec<(usize, usize, WindowAt)>; 2] = [vec![], vec![]];
    match args.split {
        Split::Time => {
            for side in 0..2 {
                let min = pools.iter().map(|p| p[side].len()).min().unwrap_or(0);
                for (class, pool) in pools.iter().enumerate() {
                    let k = if args.balance { min } else { pool[side].len() };
                    for j in subset(pool[side].len(), k, &mut rng) {
                        let (part, start) = pool[side][j];
                        chosen[side].push((class, part, start));
                    }
                }
            }
        }
        Split::Windows => {
            let min = pools.iter().map(|p| p[0].len()).min().unwrap_or(0);
            for (class, pool) in pools.iter().enumerate() {
                let k = if args.balance { min } else { pool[0].len() };
                let picked = subset(pool[0].len(), k, &mut rng);
                let n_test = test_count(picked.len(), args.test_fraction);
                let test: Vec<usize> = subset(picked.len(), n_test, &mut rng);
                for (j, &w) in picked.iter().enumerate() {
                    let side = test.binary_search(&j).is_ok() as usize;
                    let (part, start) = pool[0][w];
                    chosen[side].push((class, part, start));
                }
            }
        }
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    for (side, name) in [(0, "train"), (1, "test")] {
        let ws = &chosen[side];
        let mut x = Vec::with_capacity(ws.len() * args.window * FRAME_VALUES);
        let mut y = Vec::with_capacity(ws.len());
        for &(class, part, at) in ws {
            let p = &parts[part];
            for f in window_frames(at, p.n_frames, args.window) {
                match f {
                    Some(i) => {
                        x.extend_from_slice(&p.frames[i * FRAME_VALUES..(i + 1) * FRAME_VALUES])
                    }
                    None => x.extend_from_slice(&empty),
                }
            }
            y.push(class as i64);
        }
        let x = Array5::from_shape_vec((ws.len(), args.window, FRAME_SIDE, FRAME_SIDE, 3), x)?;
        write_npy(args.out.join(format!("{name}_x.npy")), &x)
            .with_context(|| format!("writing {name}_x.npy"))?;
        write_npy(args.out.join(format!("{name}_y.npy")), &Array1::from_vec(y))?;
    }
    let count = |side: usize, c: usize| chosen[side].iter().filter(|w| w.0 == c).count();
    let manifest = serde_json::json!({
        "schema": "evgest-dataset/1",
        "classes": classes,
        "window": args.window,
        "step": args.step,
        "stride": args.step,
        "channel_order": order,
        "tbr": tbr,
        "accumulation": accumulation,
        "sensor": args.sensor.name(),
        "seed": args.seed,
        "split": args.split,
        "test_fraction": args.test_fraction,
        "short": args.short,
        "balance": args.balance,
        "augment": {"copies": args.augment, "ranges": ranges},
        "counts": classes.iter().enumerate().map(|(c, name)| (name.clone(), serde_json::json!({"train": count(0, c), "test": count(1, c)}))).collect::<serde_json::Map<_, _>>(),
        "sources": parts.iter().map(|p| serde_json::json!({
            "source": p.source, "class": classes[p.class], "test": p.test, "augment": p.variant,
            "frames": p.n_frames, "windows": p.windows.len(),
        })).collect::<Vec<_>>(),
    });
    std::fs::write(
        args.out.join("manifest.json"),
        serde_json::to_string_pretty(&manifest)?,
    )?;
    eprintln!(
        "evgest-framer dataset: {} recordings of {n_classes} classes → {}",
        sources.len(),
        args.out.display()
    );
    for (c, name) in classes.iter().enumerate() {
        eprintln!(
            "  {name:>8}: {} train, {} test windows",
            count(0, c),
            count(1, c)
        );
    }
    if skipped_short > 0 {
        eprintln!(
            "  {skipped_short} sequences shorter than {} frames were skipped (--short skip)",
            args.window
        );
    }
    Ok(())
}
