//! `evgest-monitor`: watches every stage: a live terminal view, JSON lines, a per-cycle
//! trace, Prometheus metrics and a summary; `evgest-monitor plot` draws recorded traces.

mod bench;
mod metrics;
mod plot;
mod state;
mod trace_csv;
mod tui;

use anyhow::Result;
use clap::{Parser, Subcommand};
use evgest_pipeline::ipc;
use evgest_pipeline::report::{classification_json, stats_json};
use evgest_pipeline::runtime::{Cycle, IpcArgs, Stage, StageRuntime};
use evgest_pipeline::stats::StatsRecorder;
use evgest_pipeline::wire::{Classification, Frame, StageStats, TraceRecord};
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
    evgest_pipeline::runtime::exit_code("evgest-monitor", result)
}

/// What the monitor reads: stats and classifications always, the trace when something
/// records or serves it (stages send it only then), frames for the terminal view.
struct Inputs {
    stats: ipc::Receiver<StageStats, ()>,
    classes: ipc::Receiver<Classification, ()>,
    trace: Option<ipc::Receiver<TraceRecord, ()>>,
    frames: Option<ipc::Receiver<Frame, ()>>,
}

struct Monitor {
    args: WatchArgs,
    view: View,
    state: Arc<Mutex<state::State>>,
    recorder: Option<trace_csv::Recorder>,
    started: Instant,
    last_plain: Instant,
    quit: bool,
}

impl Stage for Monitor {
    type Inputs = Inputs;
    type Error = anyhow::Error;
    const INTERVAL: Option<Duration> = Some(Duration::from_millis(250));

    fn wake_on(inputs: &Inputs) -> Vec<&ipc::Listener> {
        vec![&inputs.stats.listener, &inputs.classes.listener]
    }

    fn cycle(&mut self, inputs: &Inputs) -> Result<Cycle> {
        let mut st = self.state.lock().unwrap();
        let stdout = std::io::stdout();
        let mut out = stdout.lock();
        let json = matches!(self.view, View::Json);
        while let Some(s) = inputs.stats.receive()? {
            if json {
                writeln!(out, "{}", stats_json(s.payload()))?;
            }
            st.stats(*s.payload());
        }
        while let Some(c) = inputs.classes.receive()? {
            if json {
                writeln!(out, "{}", classification_json(c.payload()))?;
            }
            st.classification(*c.payload());
        }
        if let Some(trace) = &inputs.trace {
            while let Some(r) = trace.receive()? {
                st.trace(r.payload());
                if let Some(rec) = self.recorder.as_mut() {
                    rec.record(r.payload())?;
                }
            }
        }
        if let Some(frames) = &inputs.frames {
            let mut newest = None;
            while let Some(f) = frames.receive()? {
                newest = Some(f);
            }
            if let Some(f) = newest {
                st.frame(f.payload());
            }
        }
        st.prune();
        out.flush()?;
        drop(out);
        match &mut self.view {
            View::Tui(t) => self.quit = t.draw(&st)?,
            View::Plain if self.last_plain.elapsed() >= Duration::from_secs(1) => {
                self.last_plain = Instant::now();
                println!("{}", st.status_line());
            }
            _ => {}
        }
        Ok(Cycle::default())
    }

    fn stats(&mut self) -> Option<&mut StatsRecorder> {
        None
    }

    fn finished(&self) -> bool {
        self.quit
            || self
                .args
                .duration_s
                .is_some_and(|d| self.started.elapsed().as_secs_f64() >= d)
    }

    fn stop(&mut self) -> Result<String> {
        if let View::Tui(t) = std::mem::replace(&mut self.view, View::Quiet) {
            t.stop()?;
        }
        if let Some(rec) = self.recorder.as_mut() {
            rec.flush()?;
            eprintln!(
                "evgest-monitor: recorded {} trace rows to {}",
                rec.rows,
                self.args.record.as_ref().unwrap().display()
            );
        }
        let elapsed = self.started.elapsed();
        eprintln!("{}", self.state.lock().unwrap().summary(elapsed));
        Ok(format!("watched for {:.1} s", elapsed.as_secs_f64()))
    }
}

fn watch(args: WatchArgs) -> Result<()> {
    let mut rt = StageRuntime::open_silent("evgest-monitor", &args.ipc)?;
    let (node, names) = (rt.node(), rt.names());
    let view = if args.json {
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
    let inputs = Inputs {
        stats: ipc::stats_receiver(node, names)?,
        classes: ipc::classifications_receiver(node, names)?,
        trace: if args.record.is_some() || args.prometheus.is_some() {
            Some(ipc::trace_receiver(node, names)?)
        } else {
            None
        },
        frames: if matches!(view, View::Tui(_)) {
            Some(ipc::frames_receiver(node, names)?)
        } else {
            None
        },
    };
    let recorder = args
        .record
        .as_deref()
        .map(trace_csv::Recorder::create)
        .transpose()?;
    let state = Arc::new(Mutex::new(state::State::default()));
    if let Some(addr) = args.prometheus {
        metrics::serve(addr, Arc::clone(&state))?;
    }
    let ready = format!("watching {}/*", args.ipc.ipc_prefix);
    let mut monitor = Monitor {
        args,
        view,
        state,
        recorder,
        started: Instant::now(),
        last_plain: Instant::now(),
        quit: false,
    };
    rt.run(&mut monitor, &inputs, &ready)
}
