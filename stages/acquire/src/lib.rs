//! `evgest-acquire`: jAER or AEStream (SPIF) UDP datagrams, DV's TCP event output or ROS 2
//! event packets → event batches on `evgest/events`;
//! `evgest-acquire replay`: plays recordings over UDP exactly as jAER would send them;
//! `evgest-acquire record`: writes the live event stream to AEDAT 2.0 files;
//! `evgest-acquire takes` / `session` / `labels`: labelled recording at the bench.

#![deny(missing_docs)]

mod dv;
mod kernel_drops;
mod labelled;
mod listen;
mod loadgen;
mod record;
mod replay;
mod ros2_in;

use clap::{Parser, Subcommand};
use evgest_pipeline::runtime::StageMain;
use evgest_wire::StageName;

#[derive(Parser)]
#[command(
    name = "evgest-acquire",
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
    listen: listen::ListenArgs,
    #[command(flatten)]
    _cell: evgest_pipeline::cell::CellArgs,
}

#[derive(Subcommand)]
enum Command {
    /// Play .npy / .aedat / .aedat4 / .mcap recordings over UDP in jAER's format, paced by their timestamps.
    Replay(replay::ReplayArgs),
    /// Send a synthetic jAER stream at a chosen event rate (uniform or bursty).
    Loadgen(loadgen::LoadArgs),
    /// Write the live event stream (any input) to AEDAT 2.0 files, while the pipeline runs.
    Record(record::RecordArgs),
    /// Record takes of one gesture (key press or UDP command, countdown) into DIR/<class>/ (EDAT24's layout).
    Takes(labelled::TakesArgs),
    /// Record a continuous session, labelled live with a key per class; writes events, labels and clips.
    Session(labelled::SessionArgs),
    /// Check a session's labels (a picture over the event rate) and cut its clips again after correcting them.
    Labels(labelled::LabelsArgs),
}

impl StageMain for Cli {
    const STAGE: StageName = StageName::Acquire;

    fn check(&self) -> anyhow::Result<()> {
        match &self.command {
            None => self.listen.check(),
            Some(_) => Ok(()),
        }
    }

    fn run(self) -> anyhow::Result<()> {
        match self.command {
            Some(Command::Replay(args)) => replay::run(args),
            Some(Command::Loadgen(args)) => loadgen::run(args),
            Some(Command::Record(args)) => record::run(args),
            Some(Command::Takes(args)) => labelled::run_takes(args),
            Some(Command::Session(args)) => labelled::run_session(args),
            Some(Command::Labels(args)) => labelled::run_labels(args),
            None => {
                self.listen.check()?;
                match self.listen.format {
                    listen::WireFormat::Dv => dv::run(self.listen),
                    listen::WireFormat::Ros2 => ros2_in::run(self.listen),
                    listen::WireFormat::Jaer | listen::WireFormat::Spif => listen::run(self.listen),
                }
            }
        }
    }
}
