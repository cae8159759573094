//! `evgest-framer synthesize`: a synthetic corpus made of augmented copies of real
//! recordings, in EDAT24's layout: to prove the dataset builder and the trainer at the full
//! EDAT24's size (400 recordings) where only four real ones are at hand, and to stage
//! "another cell" (a base perturbation such as a mirrored, moved camera, plus a small
//! variation per take) for the fine-tuning measurements.
//!
//! It is never data: every file is named `synthetic_<n>_events.npy`, and the folder gets a
//! `SYNTHETIC.md` that says what it was made from and how.

use crate::dataset::Ranges;
use anyhow::{Context, Result, bail};
use evgest_formats::npy;
use evgest_formats::recording::{RawEvent, Recording};
use evgest_model::training::augment::Augment;
use evgest_model::training::bench::take_paths;
use evgest_model::training::corpus::Corpus;
use evgest_model::training::time_cut;
use evgest_pipeline::camera::SensorArgs;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

#[derive(clap::Args, Clone, Debug)]
pub struct SynthesizeArgs {
    /// The real recordings, one sub-folder per class.
    #[arg(value_name = "ROOT")]
    pub root: PathBuf,
    /// The synthetic corpus to write (must not exist).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Recordings to make per class (the full EDAT24 has 100).
    #[arg(long, default_value_t = 100)]
    pub per_class: usize,
    /// Applied to every copy first (e.g. `mirror+shift=15+scale=0.85`: another cell).
    #[arg(long, default_value = "clean", value_name = "SPEC")]
    pub base: String,
    /// Then a random variation per copy: `cell` (the training ranges), `legacy` (smaller),
    /// or `none`.
    #[arg(long, default_value = "cell", value_parser = ["cell", "legacy", "none"])]
    pub vary: String,
    /// Copy only the training part of each recording (the first 1 − --test-fraction, as
    /// `dataset --split time` cuts it), so that the held-out parts stay unseen: takes of
    /// another cell to fine-tune on, tested on the held-out parts under the same base.
    #[arg(long)]
    pub train_part_only: bool,
    #[arg(long, default_value_t = 0.3)]
    pub test_fraction: f64,
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    #[command(flatten)]
    pub camera: SensorArgs,
}

pub fn run(args: SynthesizeArgs) -> Result<()> {
    if args.out.exists() {
        bail!(
            "{} exists: a synthetic corpus is written into a new folder",
            args.out.display()
        );
    }
    let base: Augment = args.base.parse()?;
    let ranges = match args.vary.as_str() {
        "cell" => Some(Ranges::Cell.ranges()),
        "legacy" => Some(Ranges::Legacy.ranges()),
        _ => None,
    };
    let corpus = Corpus::find(&args.root, &[])?;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let recordings: Vec<(usize, Vec<RawEvent>)> = corpus
        .sources
        .iter()
        .map(|s| {
            let mut events = Recording::open(&s.path, args.camera.sensor())?.events;
            if args.train_part_only
                && let (Some(a), Some(b)) = (events.first(), events.last())
            {
                let cut = time_cut(a.t, b.t, args.test_fraction);
                events.retain(|e| e.t < cut);
            }
            Ok((s.class, events))
        })
        .collect::<Result<_>>()?;
    let mut written = 0usize;
    for (class, name) in corpus.classes.iter().enumerate() {
        let dir = args.out.join(name);
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let own: Vec<&Vec<RawEvent>> = recordings
            .iter()
            .filter(|(c, _)| *c == class)
            .map(|(_, e)| e)
            .collect();
        for n in 0..args.per_class {
            let events = base.apply(own[n % own.len()], args.camera.sensor(), &mut rng);
            let events = match &ranges {
                Some(r) => {
                    Augment::draw(r, &mut rng).apply(&events, args.camera.sensor(), &mut rng)
                }
                None => events,
            };
            let (npy_path, labels_path) = take_paths(&dir, "synthetic", n as u32 + 1);
            npy::write_events(&npy_path, &events)
                .with_context(|| format!("writing {}", npy_path.display()))?;
            let span = events
                .first()
                .zip(events.last())
                .map_or((0, 0), |(a, b)| (a.t, b.t));
            std::fs::write(
                &labels_path,
                evgest_formats::labels::edat24_line(span.0, span.1),
            )?;
            written += 1;
        }
    }
    std::fs::write(
        args.out.join("SYNTHETIC.md"),
        format!(
            "# SYNTHETIC: not data\n\nEvery recording here is an augmented copy of a real \
             recording under {}, made by `evgest-framer synthesize` (base perturbation `{}`, \
             variation `{}`, seed {}, {} per class{}). It exists to test the tools at scale or to \
             stage another cell; never ship or publish it as data. The real recordings' licence \
             and attribution apply to it (SOURCE-README.md).\n",
            args.root.display(),
            args.base,
            args.vary,
            args.seed,
            args.per_class,
            if args.train_part_only {
                format!(
                    ", from the first {:.0} % of each recording only",
                    100.0 * (1.0 - args.test_fraction)
                )
            } else {
                String::new()
            }
        ),
    )?;
    // The real recordings' licence travels with anything made from them.
    let readme = args.root.join("README.md");
    if readme.exists() {
        std::fs::copy(&readme, args.out.join("SOURCE-README.md"))
            .with_context(|| format!("copying {}", readme.display()))?;
    }
    eprintln!(
        "evgest-framer synthesize: {written} SYNTHETIC recordings ({} classes) → {}",
        corpus.classes.len(),
        args.out.display()
    );
    Ok(())
}
