//! `evgest`: run a cell without systemd. `evgest up CELL.toml` starts its stages and
//! supervises them; `evgest status CELL` and `evgest down CELL` talk to it.

mod certs;
mod control;
mod policy;
mod up;

use anyhow::{Result, bail};
use clap::{Parser, Subcommand};
use control::Request;
use std::path::Path;
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(name = "evgest", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Start a cell's stages from its cell file and supervise them until Ctrl-C, SIGTERM or `evgest down`.
    Up(up::UpArgs),
    /// Make a cell's TLS certificates: its authority, its bridge's, one per robot controller.
    Certs(certs::CertsArgs),
    /// Each stage of a running cell: state, pid, restarts.
    Status {
        /// The cell (its name, or its cell file).
        cell: String,
        /// Wait up to this many seconds until every stage is running (exit 1 if not).
        #[arg(long, value_name = "S")]
        wait: Option<f64>,
        #[command(flatten)]
        run: up::RunDir,
    },
    /// Stop a running cell; returns once every stage has stopped.
    Down {
        /// The cell (its name, or its cell file).
        cell: String,
        #[command(flatten)]
        run: up::RunDir,
    },
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Up(args) => up::run(args),
        Command::Certs(args) => certs::run(args).map(|()| 0),
        Command::Status { cell, wait, run } => status(&cell, wait, &run),
        Command::Down { cell, run } => {
            let name = up::cell_name(Path::new(&cell));
            control::ask(
                &run.cell(&name),
                &name,
                Request::Down,
                Duration::from_secs(120),
            )
            .map(|answer| {
                print!("{answer}");
                0
            })
        }
    };
    match result {
        Ok(code) => std::process::ExitCode::from(code),
        Err(e) => {
            eprintln!("evgest: error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

fn status(cell: &str, wait: Option<f64>, run: &up::RunDir) -> Result<u8> {
    let name = up::cell_name(Path::new(cell));
    let dir = run.cell(&name);
    let until = Instant::now() + Duration::from_secs_f64(wait.unwrap_or(0.0).max(0.0));
    loop {
        let answer = control::ask(&dir, &name, Request::Status, Duration::from_secs(5));
        let all_running = answer.as_ref().is_ok_and(|a| {
            a.lines()
                .skip(1)
                .all(|l| l.split_whitespace().nth(1) == Some("running"))
        });
        if wait.is_none() || all_running || Instant::now() >= until {
            let answer = match answer {
                Ok(a) => a,
                Err(e) if wait.is_some() => bail!("{e:#}"),
                Err(e) => return Err(e),
            };
            print!("{answer}");
            return Ok(if wait.is_some() && !all_running { 1 } else { 0 });
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}
