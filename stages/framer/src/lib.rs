//! `evgest-framer`: event batches → TBR frames → 64×64×3 model frames on `evgest/frames`;
//! `evgest-framer offline`: the same frames from a recording, written as `.npy`.

#![deny(missing_docs)]

mod dataset;
mod live;
mod offline;
mod synthesize;

use anyhow::Context;
use clap::{Parser, Subcommand};
use evgest_formats::sensor::Sensor;
use evgest_frames::accumulate::{Accumulation, Mode};
use evgest_frames::colormap::ChannelOrder;
use evgest_frames::fit::Fit;
use evgest_frames::tbr::TbrParams;
use evgest_pipeline::camera::FitArgs;
use evgest_pipeline::runtime::StageMain;
use evgest_wire::MAX_TBR_PIXELS;
use evgest_wire::StageName;

#[derive(Parser)]
#[command(
    name = "evgest-framer",
    version,
    about,
    args_conflicts_with_subcommands = true
)]
// A plain comment: clap would show a doc comment as the stage's --help text.
#[allow(missing_docs)]
pub struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    live: live::LiveArgs,
    #[command(flatten)]
    _cell: evgest_pipeline::cell::CellArgs,
}

#[derive(Subcommand)]
enum Command {
    /// Frame recordings offline through the same code path and write them as .npy.
    Offline(offline::OfflineArgs),
    /// Build training windows (.npy + manifest) from a folder of recordings, one sub-folder per class.
    Dataset(dataset::DatasetArgs),
    /// Write a SYNTHETIC corpus of augmented copies of real recordings (scale tests, a staged other cell).
    Synthesize(synthesize::SynthesizeArgs),
}

/// How frames are made; shared by the live framer, `offline` and `dataset`.
#[derive(clap::Args, Clone, Debug)]
pub(crate) struct FrameArgs {
    /// TBR frame period T, µs (time accumulation only) [default: 100000].
    #[arg(long, value_name = "US")]
    pub period_us: Option<i64>,
    /// TBR bins per frame N (1..=8: one bit each of a byte per pixel).
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u32).range(1..=8))]
    pub bins: u32,
    /// Where TBR bins end: time (bins of T/N, the default and what the shipped model
    /// expects), count (frames of --events-per-frame events) or area (a bin ends when a
    /// block of --area-px × --area-px pixels has received --area-events events).
    #[arg(long, value_enum, default_value_t = Mode::Time, value_name = "MODE")]
    pub accumulate: Mode,
    /// Count: events per frame [default: 5000].
    #[arg(long, value_name = "EVENTS")]
    pub events_per_frame: Option<u32>,
    /// Area: side of a square block, pixels [default: 20].
    #[arg(long, value_name = "PX")]
    pub area_px: Option<u16>,
    /// Area: events one block must receive to end a bin [default: 100].
    #[arg(long, value_name = "EVENTS")]
    pub area_events: Option<u32>,
    /// Channel order of the Jet frames (OpenCV's, and the paper's, is BGR).
    #[arg(long, default_value = "BGR", value_name = "RGB|BGR")]
    pub channel_order: ChannelOrder,
    #[command(flatten)]
    pub fit: FitArgs,
    /// The TBR grid of the model the frames are for, which `--roi auto` and `--downscale
    /// auto` fit the camera to: WIDTHxHEIGHT or a sensor preset (the model's sidecar names
    /// it as `geometry`; the default model's is 240x180).
    #[arg(long, default_value = "240x180", value_name = "WxH")]
    pub model_geometry: Sensor,
}

impl FrameArgs {
    pub(crate) fn tbr(&self) -> anyhow::Result<TbrParams> {
        let p = TbrParams {
            period_us: self.period_us.unwrap_or(TbrParams::default().period_us),
            bins: self.bins,
        };
        p.validate()?;
        Ok(p)
    }

    /// How a `sensor` is fitted to the model, refused when the grid it gives is larger
    /// than a frame carries.
    pub(crate) fn fit(&self, sensor: Sensor) -> anyhow::Result<Fit> {
        let model = (self.model_geometry.width(), self.model_geometry.height());
        let fit = self.fit.fit(sensor, model)?;
        let (w, h) = fit.output_size();
        if w as usize * h as usize > MAX_TBR_PIXELS {
            anyhow::bail!(
                "the {sensor} fitted as {} gives a {w}×{h} TBR grid, larger than a frame \
                 carries ({MAX_TBR_PIXELS} pixels): pass a larger --downscale or a smaller --roi",
                fit.describe()
            );
        }
        Ok(fit)
    }

    /// The accumulation, checked against the number of bins.
    pub(crate) fn accumulation(&self) -> anyhow::Result<Accumulation> {
        if self.accumulate != Mode::Time && self.period_us.is_some() {
            anyhow::bail!(
                "--period-us sets time frames; --accumulate {} frames end by events: \
                 remove --period-us",
                self.accumulate
            );
        }
        let a = Accumulation::from_parts(
            self.accumulate,
            self.events_per_frame,
            self.area_px,
            self.area_events,
        )?;
        a.validate(self.bins)
            .with_context(|| format!("--accumulate {}", self.accumulate))?;
        Ok(a)
    }
}

impl StageMain for Cli {
    const STAGE: StageName = StageName::Framer;

    fn check(&self) -> anyhow::Result<()> {
        match &self.command {
            None => self
                .live
                .frame
                .tbr()
                .and(self.live.frame.accumulation())
                .map(|_| ()),
            Some(_) => Ok(()),
        }
    }

    fn run(self) -> anyhow::Result<()> {
        match self.command {
            Some(Command::Offline(args)) => offline::run(args),
            Some(Command::Dataset(args)) => dataset::run(args),
            Some(Command::Synthesize(args)) => synthesize::run(args),
            None => live::run(self.live),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;
    use evgest_frames::accumulate::{
        DEFAULT_AREA_EVENTS, DEFAULT_AREA_PX, DEFAULT_EVENTS_PER_FRAME,
    };

    #[test]
    fn every_subcommand_takes_the_same_accumulation_options() {
        for prefix in [
            &[][..],
            &["offline", "r.npy", "--out", "o"][..],
            &["dataset", "d", "--out", "o"][..],
        ] {
            let args = [
                &["evgest-framer"][..],
                prefix,
                &["--accumulate", "area", "--area-events", "7"],
            ]
            .concat();
            let cli = Cli::try_parse_from(&args).unwrap();
            let frame = match cli.command {
                Some(Command::Offline(a)) => a.frame,
                Some(Command::Dataset(a)) => a.frame,
                Some(Command::Synthesize(_)) => unreachable!("not parsed above"),
                None => cli.live.frame,
            };
            assert_eq!(
                frame.accumulation().unwrap(),
                Accumulation::Area {
                    area_px: DEFAULT_AREA_PX,
                    area_events: 7
                }
            );
        }
    }

    #[test]
    fn a_period_with_count_or_area_is_refused() {
        let cli = Cli::try_parse_from([
            "evgest-framer",
            "--accumulate",
            "count",
            "--period-us",
            "50000",
        ])
        .unwrap();
        let e = cli.live.frame.accumulation().unwrap_err().to_string();
        assert!(e.contains("remove --period-us"), "{e}");
        let cli = Cli::try_parse_from(["evgest-framer", "--period-us", "50000"]).unwrap();
        assert_eq!(cli.live.frame.tbr().unwrap().period_us, 50_000);
        assert!(cli.live.frame.accumulation().is_ok());
    }

    #[test]
    fn the_help_shows_the_library_defaults() {
        let help = Cli::command().render_long_help().to_string();
        for d in [
            DEFAULT_EVENTS_PER_FRAME,
            DEFAULT_AREA_PX as u32,
            DEFAULT_AREA_EVENTS,
        ] {
            assert!(
                help.contains(&format!("[default: {d}]")),
                "{d} missing in:\n{help}"
            );
        }
    }
}
