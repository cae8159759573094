//! `evgest-classifier`: sliding windows of frames → a 3D CNN (tract-onnx) → classifications;
//! `evgest-classifier offline`: the same on a recording, against ground truth.

mod live;
mod network;
mod offline;
mod robustness;
mod stream;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "evgest-classifier",
    version,
    about,
    args_conflicts_with_subcommands = true
)]
struct Cli {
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
    /// Accuracy of models (side by side) on held-out recordings under perturbations:
    /// the scene mirrored, shifted, scaled, rolled; faster, slower; events lost, noise, hot pixels.
    Robustness(robustness::RobustnessArgs),
}

fn main() -> std::process::ExitCode {
    let cli = evgest_pipeline::cell::parse_args::<Cli>(
        evgest_wire::StageName::Classifier,
        |cli: &Cli| match &cli.command {
            None => live::check(&cli.live).map_err(|e| format!("{e:#}")),
            Some(_) => Ok(()),
        },
    );
    let result = match cli.command {
        Some(Command::Offline(args)) => offline::run(args),
        Some(Command::Robustness(args)) => robustness::run(args),
        None => live::run(cli.live),
    };
    evgest_pipeline::runtime::exit_code("evgest-classifier", result)
}
