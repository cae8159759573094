//! `evgest-monitor`: watches every stage: a live terminal view, JSON lines, a summary.

mod state;
mod tui;

use anyhow::Result;
use clap::Parser;
use evgest::ipc;
use evgest::process::{IpcArgs, Shutdown, Watchdog, announce_stopping};
use evgest::report::{classification_json, stats_json};
use iceoryx2::prelude::CallbackProgression;
use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

#[derive(Parser, Clone, Debug)]
#[command(name = "evgest-monitor", version, about)]
struct Args {
    /// Write one JSON object per line (every stats sample and classification) to stdout.
    #[arg(long)]
    json: bool,
    /// Print a plain text status line per second instead of the terminal view.
    #[arg(long)]
    plain: bool,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long, value_name = "S")]
    duration_s: Option<f64>,
    #[command(flatten)]
    ipc: IpcArgs,
}

enum View {
    Json,
    Plain,
    Tui(tui::Tui),
}

fn main() -> std::process::ExitCode {
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("evgest-monitor: error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

fn run(args: Args) -> Result<()> {
    let shutdown = Shutdown::install()?;
    let names = args.ipc.names();
    let node = ipc::node("evgest-monitor").map_err(anyhow::Error::msg)?;
    let stats = ipc::stats_receiver(&node, &names).map_err(anyhow::Error::msg)?;
    let classes = ipc::classifications_receiver(&node, &names).map_err(anyhow::Error::msg)?;
    let waitset = ipc::waitset().map_err(anyhow::Error::msg)?;
    let _a = waitset
        .attach_notification(&stats.listener)
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let _b = waitset
        .attach_notification(&classes.listener)
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let _tick = waitset
        .attach_interval(Duration::from_millis(250))
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let mut view = if args.json {
        View::Json
    } else if args.plain || !std::io::stdout().is_terminal() {
        View::Plain
    } else {
        View::Tui(tui::Tui::start()?)
    };
    evgest::process::announce_ready(
        "evgest-monitor",
        &format!("watching {}/*", args.ipc.ipc_prefix),
    );
    let mut state = state::State::default();
    let started = Instant::now();
    let mut last_plain = Instant::now();
    let stdout = std::io::stdout();
    let mut watchdog = Watchdog::from_env();
    while !shutdown.requested() {
        watchdog.tick();
        if args
            .duration_s
            .is_some_and(|d| started.elapsed().as_secs_f64() >= d)
        {
            break;
        }
        waitset
            .wait_and_process_once_with_timeout(
                |_| CallbackProgression::Continue,
                Duration::from_millis(250),
            )
            .map_err(|e| anyhow::anyhow!("waiting: {e:?}"))?;
        stats.clear_wakeups();
        classes.clear_wakeups();
        let mut out = stdout.lock();
        while let Some(s) = stats
            .subscriber
            .receive()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?
        {
            if let View::Json = view {
                writeln!(out, "{}", stats_json(s.payload()))?;
            }
            state.stats(*s.payload());
        }
        while let Some(c) = classes
            .subscriber
            .receive()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?
        {
            if let View::Json = view {
                writeln!(out, "{}", classification_json(c.payload()))?;
            }
            state.classification(*c.payload());
        }
        out.flush()?;
        drop(out);
        match &mut view {
            View::Tui(t) => {
                let quit = t.draw(&state)?;
                if quit {
                    break;
                }
            }
            View::Plain if last_plain.elapsed() >= Duration::from_secs(1) => {
                last_plain = Instant::now();
                println!("{}", state.status_line());
            }
            _ => {}
        }
    }
    if let View::Tui(t) = view {
        t.stop()?;
    }
    announce_stopping();
    eprintln!("{}", state.summary(started.elapsed()));
    Ok(())
}
