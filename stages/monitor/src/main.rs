//! `evgest-monitor`: watches every stage: a live terminal view, JSON lines, a per-cycle
//! trace, Prometheus metrics and a summary; `evgest-monitor plot` draws recorded traces.

mod bench;
mod metrics;
mod plot;
mod record;
mod state;
mod tui;

use anyhow::Result;
use clap::{Parser, Subcommand};
use evgest_pipeline::ipc;
use evgest_pipeline::process::{IpcArgs, Shutdown, Watchdog, announce_ready, announce_stopping};
use evgest_pipeline::report::{classification_json, stats_json};
use iceoryx2::prelude::CallbackProgression;
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(
    name = "evgest-monitor",
    version,
    about,
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    watch: WatchArgs,
}

#[derive(Subcommand)]
enum Command {
    /// Draw the paper's Figs. 8 and 9 from traces recorded with --record.
    Plot(plot::PlotArgs),
    /// End-to-end benchmark: start the stages, feed them, report throughput, latency, CPU, memory.
    Bench(bench::BenchArgs),
}

#[derive(clap::Args, Clone, Debug)]
struct WatchArgs {
    /// Write one JSON object per line (every stats sample and classification) to stdout.
    #[arg(long)]
    json: bool,
    /// Print a plain text status line per second instead of the terminal view.
    #[arg(long)]
    plain: bool,
    /// Record every processing cycle of every stage to this CSV file (for `plot`).
    #[arg(long, value_name = "TRACE.csv")]
    record: Option<PathBuf>,
    /// Serve Prometheus metrics at http://ADDR/metrics (e.g. 127.0.0.1:9898).
    #[arg(long, value_name = "ADDR")]
    prometheus: Option<std::net::SocketAddr>,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long, value_name = "S")]
    duration_s: Option<f64>,
    #[command(flatten)]
    ipc: IpcArgs,
}

enum View {
    Json,
    Plain,
    Quiet,
    Tui(Box<tui::Tui>),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Some(Command::Plot(args)) => plot::run(args),
        Some(Command::Bench(args)) => bench::run(args),
        None => watch(cli.watch),
    };
    evgest_pipeline::process::exit_code("evgest-monitor", result)
}

fn watch(args: WatchArgs) -> Result<()> {
    let shutdown = Shutdown::install()?;
    let names = args.ipc.names();
    let node = ipc::node("evgest-monitor").map_err(anyhow::Error::msg)?;
    let stats = ipc::stats_receiver(&node, &names).map_err(anyhow::Error::msg)?;
    let classes = ipc::classifications_receiver(&node, &names).map_err(anyhow::Error::msg)?;
    let mut view = if args.json {
        View::Json
    } else if args.plain {
        View::Plain
    } else if !std::io::stdout().is_terminal() {
        if args.record.is_some() || args.prometheus.is_some() {
            View::Quiet
        } else {
            View::Plain
        }
    } else {
        View::Tui(Box::new(tui::Tui::start()?))
    };
    // The trace is only subscribed to when something uses it: stages send it only then.
    let trace = if args.record.is_some() || args.prometheus.is_some() {
        Some(ipc::trace_receiver(&node, &names).map_err(anyhow::Error::msg)?)
    } else {
        None
    };
    let frames = if matches!(view, View::Tui(_)) {
        Some(ipc::frames_receiver(&node, &names).map_err(anyhow::Error::msg)?)
    } else {
        None
    };
    let waitset = ipc::waitset().map_err(anyhow::Error::msg)?;
    let _on_stats = waitset
        .attach_notification(&stats.listener)
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let _on_classes = waitset
        .attach_notification(&classes.listener)
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let _tick = waitset
        .attach_interval(Duration::from_millis(250))
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let mut recorder = args
        .record
        .as_deref()
        .map(record::Recorder::create)
        .transpose()?;
    let state = Arc::new(Mutex::new(state::State::default()));
    if let Some(addr) = args.prometheus {
        metrics::serve(addr, Arc::clone(&state))?;
    }
    announce_ready(
        "evgest-monitor",
        &format!("watching {}/*", args.ipc.ipc_prefix),
    );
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
                watchdog.max_wait(Duration::from_millis(100)),
            )
            .map_err(|e| anyhow::anyhow!("waiting: {e:?}"))?;
        stats.clear_wakeups();
        classes.clear_wakeups();
        let mut st = state.lock().unwrap();
        let mut out = stdout.lock();
        while let Some(s) = stats
            .subscriber
            .receive()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?
        {
            if let View::Json = view {
                writeln!(out, "{}", stats_json(s.payload()))?;
            }
            st.stats(*s.payload());
        }
        while let Some(c) = classes
            .subscriber
            .receive()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?
        {
            if let View::Json = view {
                writeln!(out, "{}", classification_json(c.payload()))?;
            }
            st.classification(*c.payload());
        }
        if let Some(trace) = &trace {
            while let Some(r) = trace
                .subscriber
                .receive()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?
            {
                st.trace(r.payload());
                if let Some(rec) = recorder.as_mut() {
                    rec.record(r.payload())?;
                }
            }
        }
        if let Some(frames) = &frames {
            let mut newest = None;
            while let Some(f) = frames
                .subscriber
                .receive()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?
            {
                newest = Some(f);
            }
            if let Some(f) = newest {
                st.frame(f.payload());
            }
        }
        st.prune();
        out.flush()?;
        drop(out);
        match &mut view {
            View::Tui(t) => {
                let quit = t.draw(&st)?;
                if quit {
                    break;
                }
            }
            View::Plain if last_plain.elapsed() >= Duration::from_secs(1) => {
                last_plain = Instant::now();
                println!("{}", st.status_line());
            }
            _ => {}
        }
    }
    if let View::Tui(t) = view {
        t.stop()?;
    }
    announce_stopping();
    if let Some(rec) = recorder.as_mut() {
        rec.flush()?;
        eprintln!(
            "evgest-monitor: recorded {} trace rows to {}",
            rec.rows,
            args.record.as_ref().unwrap().display()
        );
    }
    eprintln!("{}", state.lock().unwrap().summary(started.elapsed()));
    Ok(())
}
