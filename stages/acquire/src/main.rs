//! `evgest-acquire`: jAER or AEStream (SPIF) UDP datagrams → event batches on `evgest/events`;
//! `evgest-acquire replay`: plays recordings over UDP exactly as jAER would send them;
//! `evgest-acquire record`: writes the live event stream to AEDAT 2.0 files.

mod kernel_drops;
mod listen;
mod loadgen;
mod record;
mod replay;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "evgest-acquire",
    version,
    about,
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    listen: listen::ListenArgs,
}

#[derive(Subcommand)]
enum Command {
    /// Play .npy / .aedat / .aedat4 / .mcap recordings over UDP in jAER's format, paced by their timestamps.
    Replay(replay::ReplayArgs),
    /// Send a synthetic jAER stream at a chosen event rate (uniform or bursty).
    Loadgen(loadgen::LoadArgs),
    /// Write the live event stream (any input) to AEDAT 2.0 files, while the pipeline runs.
    Record(record::RecordArgs),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Some(Command::Replay(args)) => replay::run(args),
        Some(Command::Loadgen(args)) => loadgen::run(args),
        Some(Command::Record(args)) => record::run(args),
        None => listen::run(cli.listen),
    };
    evgest_pipeline::runtime::exit_code("evgest-acquire", result)
}
