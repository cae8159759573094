//! `evgest-framer dataset`: a folder of recordings → training windows as `.npy` + manifest,
//! framed by the same pipeline as the live framer (a training frame is a live frame).

use crate::FrameArgs;
use anyhow::{Context, Result, bail};
use evgest_formats::npy::F32Writer;
use evgest_formats::recording::{RawEvent, Recording};
use evgest_formats::sensor::Sensor;
use evgest_frames::accumulate::Accumulation;
use evgest_frames::colormap::ChannelOrder;
use evgest_frames::fit::Fit;
use evgest_frames::frame_events_fitted;
use evgest_frames::model_input::empty_frame;
use evgest_frames::tbr::TbrParams;
use evgest_model::training::augment::{Augment, AugmentRanges};
use evgest_model::training::corpus::Corpus;
use evgest_model::training::{
    Short, Split, WindowAt, subset, test_count, time_cut, window_frames, windows,
};
use evgest_pipeline::camera::SensorArgs;
use evgest_wire::{FRAME_SIDE, FRAME_VALUES};
use indicatif::{ProgressBar, ProgressStyle};
use ndarray::Array1;
use ndarray_npy::write_npy;
use rand::RngExt;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Clone, Debug)]
pub struct DatasetArgs {
    /// Folder with one sub-folder per class holding `<name>_events.npy`, `<name>.raw`, `<name>.aedat`
    /// (jAER, or `evgest-acquire record`) or `<name>.aedat4` (iniVation DV) recordings
    /// (EDAT24's layout).
    #[arg(value_name = "ROOT")]
    pub root: PathBuf,
    /// Output folder: train_x.npy, train_y.npy, test_x.npy, test_y.npy, manifest.json.
    #[arg(long, value_name = "DIR", required_unless_present = "list")]
    pub out: Option<PathBuf>,
    /// Print the recordings found (one `class<TAB>path` line each, in the order they are
    /// used) and exit: what a leave-one-recording-out loop iterates over.
    #[arg(long)]
    pub list: bool,
    /// Classes in label order (default: the sub-folders, sorted).
    #[arg(long, value_delimiter = ',')]
    pub classes: Vec<String>,
    #[arg(long, value_enum, default_value_t = Split::Time)]
    pub split: Split,
    /// `--split recording`: the recordings held out as test, whole (a file name, or a
    /// part of the path; repeat for more). One fold of leave-one-recording-out.
    #[arg(long, value_name = "NAME")]
    pub hold_out: Vec<String>,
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
    /// What augmented copies vary: `cell` (what changes between robot cells: shift ±20 px,
    /// mirror, scale ±20 %, roll ±10°, speed 0.7–1.4×, drop-out, noise, hot pixels) or
    /// `legacy` (shift ±12 px, time 0.8–1.25×, drop-out, noise: the first default model's).
    #[arg(long, value_enum, default_value_t = Ranges::Cell)]
    pub augment_ranges: Ranges,
    /// Largest spatial shift of an augmented copy, pixels [default: the ranges' own].
    #[arg(long)]
    pub max_shift_px: Option<i32>,
    /// Training windows that straddle two actions (the end of one training sequence, then
    /// the start of one of another class), labelled by the share of frames of each: the
    /// model learns to be unsure at a change instead of calling a third action. Written as
    /// `train_p.npy` (the target probabilities of every training window).
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub transitions: usize,
    /// Share of the augmented copies cut to a random 0.5–1.4 s stretch (then padded like a
    /// short recording): every class is then seen in windows partly empty, so empty frames
    /// do not mean "the class whose recording is short".
    #[arg(long, default_value_t = 0.0, value_name = "SHARE")]
    pub crop_share: f64,
    /// The share of augmented copies partly occluded (a hand, an arm, a tool or a second
    /// person over 20–50 % of each side of the scene, for 30–100 % of the copy; its edges
    /// fire as it comes and goes).
    #[arg(long, default_value_t = 0.0, value_name = "SHARE")]
    pub occlude_share: f64,
    /// Keep the same number of windows of every class (a seeded random subset).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub balance: bool,
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    #[command(flatten)]
    pub camera: SensorArgs,
    #[command(flatten)]
    pub frame: FrameArgs,
}

/// The augmentation ranges to draw copies from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Ranges {
    Cell,
    Legacy,
}

impl Ranges {
    pub fn ranges(self) -> AugmentRanges {
        match self {
            Ranges::Cell => AugmentRanges::default(),
            Ranges::Legacy => AugmentRanges::legacy(),
        }
    }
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

impl Part {
    fn frame(&self, i: usize) -> &[f32] {
        &self.frames[i * FRAME_VALUES..(i + 1) * FRAME_VALUES]
    }
}

/// Where a window's frames come from.
#[derive(Clone, Copy)]
enum Take {
    /// A window of one part.
    Window { part: usize, at: WindowAt },
    /// The last `from_a` frames of part `a`, then the first frames of part `b`.
    Transition { a: usize, b: usize, from_a: usize },
}

/// A chosen window: its label (the majority class), and where its frames come from.
struct Chosen {
    class: usize,
    take: Take,
}

/// Cuts events to a random stretch of 0.5–1.4 s (all of them when shorter).
fn crop(events: &mut Vec<RawEvent>, rng: &mut ChaCha8Rng) {
    let (Some(a), Some(b)) = (events.first(), events.last()) else {
        return;
    };
    let (t0, span) = (a.t, b.t - a.t);
    let length = rng.random_range(500_000..=1_400_000i64);
    if span <= length {
        return;
    }
    let start = t0 + rng.random_range(0..=span - length);
    events.retain(|e| e.t >= start && e.t < start + length);
}

fn is_held_out(source: &str, hold_out: &[String]) -> bool {
    hold_out.iter().any(|h| source.contains(h.as_str()))
}

/// How every recording of the set is framed, derived once from the options.
struct Framing {
    sensor: Sensor,
    fit: Fit,
    tbr: TbrParams,
    accumulation: Accumulation,
    order: ChannelOrder,
}

/// The windows of a set as they are written: chosen per side (train, test), and for the
/// training side the soft labels (a one-hot row per window, shares for a transition).
struct ChosenSet {
    sides: [Vec<Chosen>; 2],
    soft: Vec<Vec<f32>>,
}

/// Frames every recording of a corpus, takes windows from them, balances and splits them,
/// and writes `{train,test}_{x,y}.npy` (and `train_p.npy` with transitions) and a manifest.
/// The random draws come in one order from `--seed`, so a set can be made again exactly.
pub fn run(args: DatasetArgs) -> Result<()> {
    let framing = Framing {
        sensor: args.camera.sensor(),
        fit: args.frame.fit(args.camera.sensor())?,
        tbr: args.frame.tbr()?,
        accumulation: args.frame.accumulation()?,
        order: args.frame.channel_order,
    };
    if !(0.0..=1.0).contains(&args.crop_share) {
        bail!("--crop-share {}: give a share from 0 to 1", args.crop_share);
    }
    if !(0.0..=1.0).contains(&args.occlude_share) {
        bail!(
            "--occlude-share {}: give a share from 0 to 1",
            args.occlude_share
        );
    }
    let corpus = Corpus::find(&args.root, &args.classes)?;
    if args.list {
        for s in &corpus.sources {
            println!("{}\t{}", corpus.classes[s.class], s.path.display());
        }
        return Ok(());
    }
    let out = args
        .out
        .clone()
        .expect("clap requires --out without --list");
    check_split(&args, &corpus)?;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let mut ranges = args.augment_ranges.ranges();
    if let Some(px) = args.max_shift_px {
        ranges.max_shift_px = px;
    }
    ranges.occlude_probability = args.occlude_share;
    let (parts, skipped_short) = frame_parts(&args, &corpus, &framing, &ranges, &mut rng)?;
    let n_classes = corpus.classes.len();
    let mut chosen = ChosenSet {
        sides: choose_windows(&args, &parts, n_classes, &mut rng),
        soft: Vec::new(),
    };
    chosen.soft = chosen.sides[0]
        .iter()
        .map(|w| {
            (0..n_classes)
                .map(|c| (c == w.class) as u8 as f32)
                .collect()
        })
        .collect();
    add_transitions(&args, &parts, n_classes, &mut chosen, &mut rng)?;
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let (grid_w, grid_h) = framing.fit.output_size();
    let empty = empty_frame(grid_w, grid_h, framing.order);
    for (side, name) in [(0, "train"), (1, "test")] {
        write_side(&out, name, &chosen.sides[side], &parts, args.window, &empty)?;
    }
    if args.transitions > 0 {
        let soft = std::mem::take(&mut chosen.soft);
        let p = ndarray::Array2::from_shape_vec(
            (soft.len(), n_classes),
            soft.into_iter().flatten().collect(),
        )?;
        write_npy(out.join("train_p.npy"), &p)?;
    }
    let manifest = manifest(&args, &corpus.classes, &framing, &ranges, &parts, &chosen);
    std::fs::write(
        out.join("manifest.json"),
        serde_json::to_string_pretty(&manifest)?,
    )?;
    eprintln!(
        "evgest-framer dataset: {} recordings of {n_classes} classes → {}",
        corpus.sources.len(),
        out.display()
    );
    for (c, name) in corpus.classes.iter().enumerate() {
        eprintln!(
            "  {name:>8}: {} train, {} test windows",
            chosen.count(0, c),
            chosen.count(1, c)
        );
    }
    if args.transitions > 0 {
        eprintln!(
            "  {} of the training windows straddle two actions (train_p.npy)",
            args.transitions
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

impl ChosenSet {
    /// The windows of class `c` on `side` (0 train, 1 test).
    fn count(&self, side: usize, c: usize) -> usize {
        self.sides[side].iter().filter(|w| w.class == c).count()
    }
}

/// Refuses a split and hold-out that do not go together, or a hold-out that names no
/// recording of the corpus.
fn check_split(args: &DatasetArgs, corpus: &Corpus) -> Result<()> {
    match (args.split, args.hold_out.is_empty()) {
        (Split::Recording, true) => bail!(
            "--split recording needs --hold-out NAME: the recording(s) to keep out of training"
        ),
        (Split::Time | Split::Windows, false) => {
            bail!("--hold-out works with --split recording only")
        }
        _ => {}
    }
    for h in &args.hold_out {
        if !corpus
            .sources
            .iter()
            .any(|s| is_held_out(&s.path.display().to_string(), std::slice::from_ref(h)))
        {
            bail!(
                "--hold-out {h}: no recording under {} has that in its path",
                args.root.display()
            );
        }
    }
    Ok(())
}

/// Frames each recording, split into its training and test parts (by time, or a held-out
/// recording), and `--augment` augmented copies of its training part; with the windows of
/// each. Also how many sequences were too short for a window.
fn frame_parts(
    args: &DatasetArgs,
    corpus: &Corpus,
    framing: &Framing,
    ranges: &AugmentRanges,
    rng: &mut ChaCha8Rng,
) -> Result<(Vec<Part>, usize)> {
    let bar = ProgressBar::new(corpus.sources.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{prefix:>8} [{bar:30}] {pos}/{len} recordings {msg}")?
            .progress_chars("=> "),
    );
    bar.set_prefix("framing");
    let mut parts: Vec<Part> = Vec::new();
    let mut skipped_short = 0;
    for src in &corpus.sources {
        let (class, path) = (&src.class, &src.path);
        bar.set_message(path.file_name().unwrap().to_string_lossy().into_owned());
        let rec = Recording::open(path, framing.sensor)?;
        let events = rec.events;
        let source = path.display().to_string();
        let (train_ev, test_ev): (Vec<RawEvent>, Vec<RawEvent>) =
            match (args.split, events.first(), events.last()) {
                (Split::Time, Some(a), Some(b)) => {
                    let cut = time_cut(a.t, b.t, args.test_fraction);
                    events.iter().partition(|e| e.t < cut)
                }
                (Split::Recording, _, _) if is_held_out(&source, &args.hold_out) => {
                    (vec![], events)
                }
                _ => (events, vec![]),
            };
        let mut add =
            |events: &[RawEvent], test: bool, variant: Option<Augment>, parts: &mut Vec<Part>| {
                let f = frame_events_fitted(
                    events,
                    framing.sensor,
                    framing.fit,
                    framing.tbr,
                    framing.accumulation,
                    framing.order,
                );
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
        if !train_ev.is_empty() {
            add(&train_ev, false, None, &mut parts);
        }
        if !test_ev.is_empty() {
            add(&test_ev, true, None, &mut parts);
        }
        if !train_ev.is_empty() {
            for _ in 0..args.augment {
                let a = Augment::draw(ranges, rng);
                let mut augmented = a.apply(&train_ev, framing.sensor, rng);
                if rng.random::<f64>() < args.crop_share {
                    crop(&mut augmented, rng);
                }
                add(&augmented, false, Some(a), &mut parts);
            }
        }
        bar.inc(1);
    }
    bar.finish_with_message("done");
    Ok((parts, skipped_short))
}

/// The windows of each side (0 train, 1 test), per class: with `--balance` as many of each
/// class as the rarest has; `--split windows` draws the test windows from the same pool.
fn choose_windows(
    args: &DatasetArgs,
    parts: &[Part],
    n_classes: usize,
    rng: &mut ChaCha8Rng,
) -> [Vec<Chosen>; 2] {
    // Every window as (part, start), per class and side.
    let mut pools: Vec<[Vec<(usize, WindowAt)>; 2]> =
        (0..n_classes).map(|_| [vec![], vec![]]).collect();
    for (i, p) in parts.iter().enumerate() {
        for &w in &p.windows {
            pools[p.class][p.test as usize].push((i, w));
        }
    }
    let mut chosen: [Vec<Chosen>; 2] = [vec![], vec![]];
    let window_of = |class, (part, at): (usize, WindowAt)| Chosen {
        class,
        take: Take::Window { part, at },
    };
    match args.split {
        Split::Time | Split::Recording => {
            for side in 0..2 {
                let min = pools.iter().map(|p| p[side].len()).min().unwrap_or(0);
                for (class, pool) in pools.iter().enumerate() {
                    // A held-out fold may hold some classes only: its test side is not balanced.
                    let k = if args.balance && (side == 0 || args.split == Split::Time) {
                        min
                    } else {
                        pool[side].len()
                    };
                    for j in subset(pool[side].len(), k, rng) {
                        chosen[side].push(window_of(class, pool[side][j]));
                    }
                }
            }
        }
        Split::Windows => {
            let min = pools.iter().map(|p| p[0].len()).min().unwrap_or(0);
            for (class, pool) in pools.iter().enumerate() {
                let k = if args.balance { min } else { pool[0].len() };
                let picked = subset(pool[0].len(), k, rng);
                let n_test = test_count(picked.len(), args.test_fraction);
                let test: Vec<usize> = subset(picked.len(), n_test, rng);
                for (j, &w) in picked.iter().enumerate() {
                    let side = test.binary_search(&j).is_ok() as usize;
                    chosen[side].push(window_of(class, pool[0][w]));
                }
            }
        }
    }
    chosen
}

/// `--transitions` training windows that straddle two actions: the end of a training part
/// of one class then the start of one of another, labelled with the share of each.
fn add_transitions(
    args: &DatasetArgs,
    parts: &[Part],
    n_classes: usize,
    chosen: &mut ChosenSet,
    rng: &mut ChaCha8Rng,
) -> Result<()> {
    if args.transitions == 0 {
        return Ok(());
    }
    // Training parts (clean and augmented) with frames, per class.
    let train_parts: Vec<Vec<usize>> = (0..n_classes)
        .map(|c| {
            (0..parts.len())
                .filter(|&i| parts[i].class == c && !parts[i].test && parts[i].n_frames > 0)
                .collect()
        })
        .collect();
    let usable: Vec<usize> = (0..n_classes)
        .filter(|&c| !train_parts[c].is_empty())
        .collect();
    if usable.len() < 2 {
        bail!("--transitions needs training data of at least two classes");
    }
    for _ in 0..args.transitions {
        let ca = usable[rng.random_range(0..usable.len())];
        let cb = loop {
            let c = usable[rng.random_range(0..usable.len())];
            if c != ca {
                break c;
            }
        };
        let a = train_parts[ca][rng.random_range(0..train_parts[ca].len())];
        let b = train_parts[cb][rng.random_range(0..train_parts[cb].len())];
        let from_a = rng.random_range(1..args.window);
        let share = from_a as f32 / args.window as f32;
        let mut p = vec![0.0f32; n_classes];
        p[ca] = share;
        p[cb] = 1.0 - share;
        chosen.sides[0].push(Chosen {
            class: if share > 0.5 { ca } else { cb },
            take: Take::Transition { a, b, from_a },
        });
        chosen.soft.push(p);
    }
    Ok(())
}

/// Writes one side's windows (`NAME_x.npy`, streamed, and `NAME_y.npy`); a window that runs
/// past its part's frames is filled with the empty frame.
fn write_side(
    out: &Path,
    name: &str,
    ws: &[Chosen],
    parts: &[Part],
    window: usize,
    empty: &[f32],
) -> Result<()> {
    let path = out.join(format!("{name}_x.npy"));
    let file =
        std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
    let mut x = F32Writer::new(
        BufWriter::with_capacity(1 << 20, file),
        &[ws.len(), window, FRAME_SIDE, FRAME_SIDE, 3],
    )?;
    let mut y = Vec::with_capacity(ws.len());
    for w in ws {
        match w.take {
            Take::Window { part, at } => {
                let p = &parts[part];
                for f in window_frames(at, p.n_frames, window) {
                    x.write(f.map_or(empty, |i| p.frame(i)))?;
                }
            }
            Take::Transition { a, b, from_a } => {
                let (a, b) = (&parts[a], &parts[b]);
                // Empty frames before A when A is shorter than its share, after B likewise.
                for i in 0..from_a {
                    let back = from_a - i;
                    let f = (back <= a.n_frames).then(|| a.frame(a.n_frames - back));
                    x.write(f.unwrap_or(empty))?;
                }
                for i in 0..window - from_a {
                    let f = (i < b.n_frames).then(|| b.frame(i));
                    x.write(f.unwrap_or(empty))?;
                }
            }
        }
        x.end_row();
        y.push(w.class as i64);
    }
    x.finish()
        .with_context(|| format!("writing {}", path.display()))?;
    write_npy(out.join(format!("{name}_y.npy")), &Array1::from_vec(y))?;
    Ok(())
}

/// The set's `manifest.json`: how it was made (every option that shapes it), its counts
/// per class and side, and every part it was taken from.
fn manifest(
    args: &DatasetArgs,
    classes: &[String],
    framing: &Framing,
    ranges: &AugmentRanges,
    parts: &[Part],
    chosen: &ChosenSet,
) -> serde_json::Value {
    let (grid_w, grid_h) = framing.fit.output_size();
    serde_json::json!({
        "schema": "evgest-dataset/1",
        "classes": classes,
        "window": args.window,
        "step": args.step,
        "stride": args.step,
        "channel_order": framing.order,
        "tbr": framing.tbr,
        "accumulation": framing.accumulation,
        "sensor": framing.sensor.name(),
        "geometry": {"width": grid_w, "height": grid_h},
        "seed": args.seed,
        "split": args.split,
        "hold_out": args.hold_out,
        "test_fraction": args.test_fraction,
        "short": args.short,
        "balance": args.balance,
        "augment": {"copies": args.augment, "ranges": ranges},
        "transitions": args.transitions,
        "crop_share": args.crop_share,
        "counts": classes.iter().enumerate().map(|(c, name)| (name.clone(), serde_json::json!({"train": chosen.count(0, c), "test": chosen.count(1, c)}))).collect::<serde_json::Map<_, _>>(),
        "sources": parts.iter().map(|p| serde_json::json!({
            "source": p.source, "class": classes[p.class], "test": p.test, "augment": p.variant,
            "frames": p.n_frames, "windows": p.windows.len(),
        })).collect::<Vec<_>>(),
    })
}
