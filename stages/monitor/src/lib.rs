//! `evgest-monitor`: watches every stage: a live terminal view, JSON lines, a per-cycle
//! trace, Prometheus metrics and a summary; `evgest-monitor plot` draws recorded traces.

#![deny(missing_docs)]

mod bench;
mod channels;
mod histogram;
mod metrics;
mod plot;
mod sinks;
mod state;
mod trace_csv;
mod tui;
mod watch;
mod web_gate;

use clap::{Parser, Subcommand};
use evgest_pipeline::runtime::StageMain;
use evgest_wire::StageName;

#[derive(Parser)]
#[command(
    name = "evgest-monitor",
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
    watch: watch::WatchArgs,
    #[command(flatten)]
    _cell: evgest_pipeline::cell::CellArgs,
}

#[derive(Subcommand)]
enum Command {
    /// Draw the paper's Figs. 8 and 9 from traces recorded with --record.
    Plot(plot::PlotArgs),
    /// End-to-end benchmark: start the stages, feed them, report throughput, latency, CPU, memory.
    Bench(bench::BenchArgs),
}

impl StageMain for Cli {
    const STAGE: StageName = StageName::Monitor;

    fn run(self) -> anyhow::Result<()> {
        match self.command {
            Some(Command::Plot(args)) => plot::run(args),
            Some(Command::Bench(args)) => bench::run(args),
            None => watch::run(self.watch),
        }
    }
}
