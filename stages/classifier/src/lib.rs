//! `evgest-classifier`: sliding windows of frames → a 3D CNN (tract-onnx) → classifications;
//! `evgest-classifier offline`: the same on a recording, against ground truth.

#![deny(missing_docs)]

mod live;
mod network;
mod offline;
mod online;
mod robustness;
mod stream;

pub use network::{Inference, Network};
pub use stream::WindowKey;

use clap::{Parser, Subcommand};
use evgest_pipeline::runtime::StageMain;
use evgest_wire::StageName;

#[derive(Parser)]
#[command(
    name = "evgest-classifier",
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
    /// Classify recordings offline (stride 1 by default) against ground truth.
    Offline(offline::OfflineArgs),
    /// Models (side by side) on continuous held-out streams as a robot lives them:
    /// onset-to-decision time, false triggers per minute, calibration (and a temperature).
    Online(online::OnlineArgs),
    /// Accuracy of models (side by side) on held-out recordings under perturbations:
    /// the scene mirrored, shifted, scaled, rolled; faster, slower; events lost, noise, hot pixels.
    Robustness(robustness::RobustnessArgs),
}

impl StageMain for Cli {
    const STAGE: StageName = StageName::Classifier;

    fn check(&self) -> anyhow::Result<()> {
        match &self.command {
            None => live::check(&self.live),
            Some(_) => Ok(()),
        }
    }

    fn run(self) -> anyhow::Result<()> {
        match self.command {
            Some(Command::Offline(args)) => offline::run(args),
            Some(Command::Online(args)) => online::run(args),
            Some(Command::Robustness(args)) => robustness::run(args),
            None => live::run(self.live),
        }
    }
}
