//! The one `main` of every stage process: parse the command line with the cell file, run
//! the stage's own checks at `--check-config`, run the command, and turn the outcome into
//! the exit status. A stage's binary is a single call, `stage_main::<Cli>()`; its library
//! implements [`StageMain`] and never exits the process itself.
//!
//! Exit statuses: 0 for a run that ended well, for `--help`, `--version` and a passing
//! `--check-config`; 2 with `BINARY: error: ...` (and the causes) on stderr for a command
//! line, a cell file, a check or a run that failed. clap's own messages are printed as clap
//! prints them.

use crate::cell::{self, ParseError, Parsed};
use evgest_wire::StageName;
use std::process::ExitCode;

/// A stage's command line, what it checks and what it runs.
pub trait StageMain: clap::Parser {
    /// The stage: its cell-file section and its executable's name.
    const STAGE: StageName;

    /// The stage's own checks of its settings at `--check-config` (a model that must load,
    /// a robot config that must be valid), beyond what parsing them checked.
    fn check(&self) -> anyhow::Result<()> {
        Ok(())
    }

    /// Runs the command the line asked for, until it ends or the stage is stopped.
    fn run(self) -> anyhow::Result<()>;
}

/// Parses, checks or runs `C` with the process's arguments; the exit status of its `main`.
pub fn stage_main<C: StageMain>() -> ExitCode {
    let binary = C::STAGE.binary();
    let argv = std::env::args_os().collect();
    match cell::try_parse_from::<C>(C::STAGE, argv, &cell::common_options()) {
        Ok(Parsed::Run(cli)) => exit_code(binary, cli.run()),
        Ok(Parsed::Check(cli, report)) => match cli.check() {
            Ok(()) => {
                print!("{report}");
                ExitCode::SUCCESS
            }
            Err(e) => failed(binary, e),
        },
        Err(ParseError::Clap(e)) => {
            // --help and --version are "errors" that print to stdout and exit 0.
            let _ = e.print();
            ExitCode::from(u8::try_from(e.exit_code()).unwrap_or(2))
        }
        Err(ParseError::Cell(e)) => failed(binary, e.into()),
    }
}

/// The exit status of a run: 0, or 2 with the error (and its causes) on stderr.
fn exit_code(binary: &str, result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => failed(binary, e),
    }
}

fn failed(binary: &str, e: anyhow::Error) -> ExitCode {
    eprintln!("{binary}: error: {e:#}");
    ExitCode::from(2)
}
