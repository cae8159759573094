//! The monitor's service mode (`evgest-monitor` with no subcommand): it reads every stage's
//! stats, the classifications and, when something shows, records or serves them, the
//! trace, frames, robot messages and events; and shows them in the terminal view, as JSON
//! lines or plain status lines, records them (MCAP or the trace CSV), serves them
//! (Foxglove, Prometheus) and prints a summary at the end.

use crate::{channels, metrics, sinks, state, trace_csv, tui, web_gate};
use anyhow::Result;

use evgest_pipeline::gaps::SequenceGaps;
use evgest_pipeline::ipc;
use evgest_pipeline::report::{classification_json, stats_json};
use evgest_pipeline::runtime::{Cycle, IpcArgs, Stage, StageRuntime};
use evgest_pipeline::stats::StatsRecorder;
use evgest_wire::{
    BatchHeader, Classification, Event, Frame, RobotHeader, StageId, StageStats, TraceRecord,
};
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

#[derive(clap::Args, Clone, Debug)]
pub(crate) struct WatchArgs {
    /// Write one JSON object per line (every stats sample and classification) to stdout.
    #[arg(long)]
    json: bool,
    /// Print a plain text status line per second instead of the terminal view.
    #[arg(long)]
    plain: bool,
    /// Record to this file: `*.mcap` records the session for Foxglove (TBR images, model
    /// frames, classifications, robot messages, stats); any other name records every
    /// processing cycle of every stage as CSV (for `plot`).
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
    /// With --record FILE.mcap: record every event too (event_camera_msgs/msg/EventPacket, mono), so the file
    /// plays back through `evgest-acquire replay` and `evgest-classifier offline`.
    #[arg(long, requires = "record")]
    record_events: bool,
    /// Serve the session live over the Foxglove WebSocket protocol (e.g. 127.0.0.1:8765).
    #[arg(long, value_name = "ADDR")]
    foxglove: Option<std::net::SocketAddr>,
    /// Serve Prometheus metrics at http://ADDR/metrics (e.g. 127.0.0.1:9898); beyond
    /// loopback only with --prometheus-web-config (https).
    #[arg(long, value_name = "ADDR")]
    prometheus: Option<std::net::SocketAddr>,
    /// TLS and basic auth for --prometheus: a Prometheus exporter web configuration
    /// (tls_server_config, basic_auth_users with bcrypt hashes).
    #[arg(long, value_name = "FILE", requires = "prometheus")]
    prometheus_web_config: Option<PathBuf>,
    /// TLS and authentication for --foxglove (wss://), in the same format: client
    /// certificates (client_auth_type RequireAndVerifyClientCert) for the Foxglove app, or
    /// basic_auth_users for scripted clients.
    #[arg(long, value_name = "FILE", requires = "foxglove")]
    foxglove_web_config: Option<PathBuf>,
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

/// What the monitor reads: stats and classifications always, the trace when something
/// records or serves it (stages send it only then), frames for the terminal view.
struct Inputs {
    stats: ipc::Receiver<StageStats, ()>,
    classes: ipc::Receiver<Classification, ()>,
    trace: Option<ipc::Receiver<TraceRecord, ()>>,
    frames: Option<ipc::Receiver<Frame, ()>>,
    robot: Option<ipc::Receiver<[u8], RobotHeader>>,
    events: Option<ipc::Receiver<[Event], BatchHeader>>,
}

evgest_pipeline::declare_stats! {
    /// The monitor's counters (sent only while it records MCAP or serves Foxglove).
    enum Count {
        Frames = "frames",
        Classifications = "classifications",
        Recorded = "recorded",
        /// Messages not recorded because writing the MCAP file failed.
        DropRecordWrite = "drop_record_write",
        /// Frames the monitor's queue lost (it fell behind the framer); frames only.
        DropFrames = "drop_frames_queue",
        /// Event batches the monitor's queue lost (`--record-events`).
        DropEvents = "drop_events_queue",
        ClientsConnected = "foxglove_clients_connected",
        ClientsDisconnected = "foxglove_clients_disconnected",
    }
}

evgest_pipeline::declare_stats! {
    /// The monitor's timed steps.
    enum Step {
        Log = "log",
    }
}

struct Monitor {
    args: WatchArgs,
    view: View,
    state: Arc<Mutex<state::State>>,
    recorder: Option<trace_csv::Recorder>,
    /// The pipeline's IPC prefix: the recorded classifications' `cell`.
    cell: String,
    mcap: Option<sinks::Recording>,
    live: Option<sinks::LiveView>,
    counts: Option<StatsRecorder>,
    frames: SequenceGaps,
    batches: SequenceGaps,
    started: Instant,
    last_plain: Instant,
    quit: bool,
}

impl Monitor {
    /// Recording MCAP or serving Foxglove (else no message is made for them).
    fn sinks_on(&self) -> bool {
        self.mcap.is_some() || self.live.is_some()
    }

    fn count(&mut self, c: Count, n: u64) {
        if let Some(counts) = &mut self.counts {
            counts.add(c, n);
        }
    }

    /// Logs one message to every sink; counts what the recording kept or lost. `None` (a
    /// message that could not be encoded, or a frame without a TBR image) logs nothing.
    fn each_sink(&mut self, message: Option<channels::Message>) {
        let Some(m) = message else { return };
        let t0 = Instant::now();
        let mut any = false;
        if let Some(rec) = &mut self.mcap {
            let kept = match &mut rec.channels {
                Some(c) => {
                    c.log(&m);
                    Count::Recorded
                }
                None => Count::DropRecordWrite,
            };
            if let Some(s) = &mut self.counts {
                s.add(kept, 1);
            }
            any = true;
        }
        if let Some(live) = &mut self.live {
            live.channels.log(&m);
            any = true;
        }
        if any && let Some(s) = &mut self.counts {
            s.time(Step::Log, t0.elapsed());
        }
    }
}

impl Stage for Monitor {
    type Inputs = Inputs;
    type Error = anyhow::Error;
    const INTERVAL: Option<Duration> = Some(Duration::from_millis(250));

    fn wake_on(inputs: &Inputs) -> Vec<&ipc::Listener> {
        vec![&inputs.stats.listener, &inputs.classes.listener]
    }

    fn cycle(&mut self, inputs: &Inputs) -> Result<Cycle> {
        let state = Arc::clone(&self.state);
        let mut st = state.lock().unwrap();
        let stdout = std::io::stdout();
        let mut out = stdout.lock();
        let json = matches!(self.view, View::Json);
        while let Some(s) = inputs.stats.receive()? {
            if json {
                writeln!(out, "{}", stats_json(s.payload()))?;
            }
            if self.sinks_on() {
                self.each_sink(Some(channels::stats(s.payload())));
            }
            st.stats(*s.payload());
        }
        while let Some(c) = inputs.classes.receive()? {
            if json {
                writeln!(out, "{}", classification_json(c.payload()))?;
            }
            self.count(Count::Classifications, 1);
            if self.sinks_on() {
                self.each_sink(channels::classification(&self.cell, c.payload()));
            }
            st.classification(*c.payload());
        }
        if let Some(events) = &inputs.events {
            while let Some(b) = events.receive()? {
                let missed = self.batches.push(b.user_header().batch_seq);
                self.count(Count::DropEvents, missed);
                self.each_sink(channels::events(b.user_header(), b.payload()));
            }
        }
        if let Some(robot) = &inputs.robot {
            while let Some(m) = robot.receive()? {
                let message = channels::Message::Robot(m.user_header(), m.payload());
                self.each_sink(Some(message));
            }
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
                let missed = self.frames.push(f.payload().header.index);
                self.count(Count::DropFrames, missed);
                self.count(Count::Frames, 1);
                if self.sinks_on() {
                    self.each_sink(channels::tbr_image(f.payload()));
                    self.each_sink(Some(channels::model_image(f.payload())));
                }
                newest = Some(f);
            }
            if let Some(f) = newest {
                st.frame(f.payload());
            }
        }
        if let Some(msg) = self.mcap.as_mut().and_then(sinks::Recording::failed) {
            eprintln!("evgest-monitor: {msg}");
        }
        if let (Some(live), Some(counts)) = (&self.live, &mut self.counts) {
            let (connected, disconnected) = live.clients.take();
            counts.add(Count::ClientsConnected, connected);
            counts.add(Count::ClientsDisconnected, disconnected);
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
        self.counts.as_mut()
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
        if let Some(live) = self.live.as_mut() {
            live.stop();
        }
        if let Some(rec) = self.mcap.as_mut() {
            rec.close()?;
            let counts = self.counts.as_ref();
            eprintln!(
                "evgest-monitor: recorded {} messages to {} ({} not recorded: writing failed)",
                counts.map_or(0, |c| c.get(Count::Recorded)),
                rec.path.display(),
                counts.map_or(0, |c| c.get(Count::DropRecordWrite)),
            );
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

/// `--record FILE.mcap` records MCAP; any other name, the CSV trace.
fn is_mcap(path: &std::path::Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
}

pub(crate) fn run(args: WatchArgs) -> Result<()> {
    if args.record_events && !args.record.as_ref().is_some_and(|p| is_mcap(p)) {
        anyhow::bail!(
            "--record-events records into an MCAP file: name one ending in .mcap with --record"
        );
    }
    // Recording or serving, the monitor is a stage of its own: its counts (what it recorded,
    // what it lost, its viewers) go out as stats like every stage's.
    let sinks_on = args.foxglove.is_some() || args.record.as_ref().is_some_and(|p| is_mcap(p));
    let mut rt = if sinks_on {
        StageRuntime::open("evgest-monitor", &args.ipc)?
    } else {
        StageRuntime::open_silent("evgest-monitor", &args.ipc)?
    };
    let (node, names) = (rt.node(), rt.names());
    let view = if args.json {
        View::Json
    } else if args.plain {
        View::Plain
    } else if !std::io::stdout().is_terminal() {
        if args.record.is_some() || args.prometheus.is_some() || args.foxglove.is_some() {
            View::Quiet
        } else {
            View::Plain
        }
    } else {
        View::Tui(Box::new(tui::Tui::start()?))
    };
    let mcap_path = args.record.clone().filter(|p| {
        p.extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
    });
    let csv_path = args.record.clone().filter(|_| mcap_path.is_none());
    let sinks_on = mcap_path.is_some() || args.foxglove.is_some();
    let inputs = Inputs {
        stats: ipc::stats_receiver(node, names)?,
        classes: ipc::classifications_receiver(node, names)?,
        trace: if csv_path.is_some() || args.prometheus.is_some() {
            Some(ipc::trace_receiver(node, names)?)
        } else {
            None
        },
        frames: if matches!(view, View::Tui(_)) || sinks_on {
            Some(ipc::frames_receiver(node, names)?)
        } else {
            None
        },
        robot: if sinks_on {
            Some(ipc::robot_receiver(node, names)?)
        } else {
            None
        },
        events: if args.record_events {
            Some(ipc::events_receiver(node, names)?)
        } else {
            None
        },
    };
    let recorder = csv_path
        .as_deref()
        .map(trace_csv::Recorder::create)
        .transpose()?;
    let cell = args.ipc.ipc_prefix.clone();
    let mcap = mcap_path
        .as_deref()
        .map(|p| sinks::Recording::create(p, args.record_events))
        .transpose()?;
    let read_web = |p: &Option<PathBuf>| p.as_deref().map(web_gate::WebConfig::read).transpose();
    let (prometheus_web, foxglove_web) = (
        read_web(&args.prometheus_web_config)?,
        read_web(&args.foxglove_web_config)?,
    );
    if let Some(addr) = args.prometheus {
        web_gate::check_exposure(
            "Prometheus metrics",
            addr,
            prometheus_web.as_ref(),
            "--prometheus-web-config",
        )?;
    }
    if let Some(addr) = args.foxglove {
        web_gate::check_exposure(
            "the Foxglove live view",
            addr,
            foxglove_web.as_ref(),
            "--foxglove-web-config",
        )?;
    }
    let live = args
        .foxglove
        .map(|addr| sinks::LiveView::start(addr, foxglove_web))
        .transpose()?;
    let counts = sinks_on.then(|| {
        StatsRecorder::new::<Count, Step>(
            StageId::MONITOR,
            &cell,
            (Count::Frames, Count::Recorded),
            args.ipc.stats_interval(),
        )
    });
    let state = Arc::new(Mutex::new(state::State::default()));
    let mut metrics_url = None;
    if let Some(addr) = args.prometheus {
        let served = web_gate::serve(addr, prometheus_web, |on| {
            metrics::serve(on, Arc::clone(&state))
        })?;
        let scheme = if served.tls { "https" } else { "http" };
        metrics_url = Some(format!("{scheme}://{}/metrics", served.addr));
    }
    let mut ready = format!("watching {}/*", args.ipc.ipc_prefix);
    if let Some(p) = &mcap_path {
        ready.push_str(&format!(", recording MCAP to {}", p.display()));
    }
    if let Some(live) = &live {
        ready.push_str(&format!(", Foxglove live view on {}", live.url));
    }
    if let Some(url) = &metrics_url {
        ready.push_str(&format!(", Prometheus metrics on {url}"));
    }
    let mut monitor = Monitor {
        args,
        view,
        state,
        recorder,
        cell,
        mcap,
        live,
        counts,
        frames: SequenceGaps::default(),
        batches: SequenceGaps::default(),
        started: Instant::now(),
        last_plain: Instant::now(),
        quit: false,
    };
    rt.run(&mut monitor, &inputs, &ready)
}
