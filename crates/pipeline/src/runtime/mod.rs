//! The stage runtime: everything a stage process does the same way, so that a stage's own
//! code holds only what it does with a sample.
//!
//! [`StageRuntime::open`] installs the signal handlers, creates the iceoryx2 node and the
//! stats and trace outputs. [`StageRuntime::run`] then owns the loop of a stage that wakes on
//! shared-memory input ([`Stage`]): a WaitSet on the stage's inputs (and an interval, if the
//! stage asks for one), the systemd watchdog, one [`Stage::cycle`] per wake, the cycle
//! timing, the trace record and the stats at their interval, dead-node cleanup
//! ([`ipc::sweep_dead_nodes`], at the stats interval), and on SIGINT/SIGTERM the stopping
//! notification, [`Stage::stop`], a last stats sample with the final counts and the summary
//! line. acquire, which waits on a UDP socket instead, drives the same runtime by hand:
//! [`StageRuntime::running`], [`StageRuntime::end_cycle`], [`StageRuntime::stats_if_due`],
//! [`StageRuntime::stop`].
//!
//! A stage can be driven without a process around it: a test opens its inputs, sends
//! samples and calls [`Stage::cycle`] itself, or runs the whole loop in a thread
//! until [`Stage::finished`] says so.
//!
//! ```no_run
//! use evgest_pipeline::ipc::{self, Receiver};
//! use evgest_pipeline::runtime::{Cycle, IpcArgs, Stage, StageRuntime};
//! use evgest_pipeline::stats::StatsRecorder;
//! use evgest_wire::{Classification, StageId};
//! use evgest_pipeline::declare_stats;
//!
//! declare_stats! { enum Count { Received = "classifications" } }
//! declare_stats! { enum Step { Read = "read_queue" } }
//!
//! struct Printer { stats: StatsRecorder }
//!
//! impl Stage for Printer {
//!     type Inputs = Receiver<Classification, ()>;
//!     type Error = evgest_pipeline::runtime::RuntimeError;
//!     fn wake_on(inputs: &Self::Inputs) -> Vec<&ipc::Listener> { vec![&inputs.listener] }
//!     fn cycle(&mut self, inputs: &Self::Inputs) -> Result<Cycle, Self::Error> {
//!         let mut cycle = Cycle::default();
//!         while let Some(c) = inputs.receive()? {
//!             println!("{}", c.label_name());
//!             self.stats.add(Count::Received, 1);
//!             cycle.backlog += 1;
//!         }
//!         Ok(cycle)
//!     }
//!     fn stats(&mut self) -> Option<&mut StatsRecorder> { Some(&mut self.stats) }
//!     fn stop(&mut self) -> Result<String, Self::Error> {
//!         Ok(format!("{} classifications", self.stats.get(Count::Received)))
//!     }
//! }
//!
//! # fn main() -> Result<(), evgest_pipeline::runtime::RuntimeError> {
//! let args = IpcArgs { ipc_prefix: "evgest".into(), stats_interval_ms: 1000, ipc_root: None };
//! let mut rt = StageRuntime::open("evgest-printer", &args)?;
//! let inputs = ipc::classifications_receiver(rt.node(), rt.names())?;
//! let stats = StatsRecorder::new::<Count, Step>(
//!     StageId::BRIDGE, "printer", (Count::Received, Count::Received), args.stats_interval(),
//! );
//! rt.run(&mut Printer { stats }, &inputs, "printing classifications")
//! # }
//! ```

mod lifecycle;

pub use lifecycle::{IpcArgs, Shutdown, Watchdog, announce_ready, announce_stopping};
mod shell;
pub use shell::{StageMain, stage_main};

use crate::ipc::{self, IpcError, Names, StageOutputs};

/// Says that dead nodes were swept, if any were.
fn say_swept(removed: usize) {
    if removed > 0 {
        eprintln!(
            "evgest: removed {removed} dead iceoryx2 node(s) (a stage or tool that was killed); \
             their queues no longer count as undelivered"
        );
    }
}
use crate::stats::StatsRecorder;
use evgest_wire::now_ns;
use iceoryx2::node::Node;
use iceoryx2::prelude::CallbackProgression;
use std::time::{Duration, Instant};

/// What the runtime could not do; every variant keeps its cause.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// The SIGINT and SIGTERM handlers could not be installed.
    #[error("installing the SIGINT/SIGTERM handlers")]
    Signals(#[source] std::io::Error),
    /// A shared-memory step failed: the node, a service, a port or the WaitSet.
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// What one cycle of a stage handled.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Cycle {
    /// Samples read this cycle (0: the stage woke on its interval or a timeout).
    pub backlog: u32,
    /// How far the stage's newest output is behind the data it came from, µs (see [`lag_us`]).
    pub lag_us: i64,
}

/// A stage that wakes on shared-memory input: what it does with its samples. The runtime
/// ([`StageRuntime::run`]) does everything else.
pub trait Stage {
    /// The receivers the stage reads; kept apart from the stage so the WaitSet can hold
    /// them while the stage changes.
    type Inputs;
    /// The stage's error; the runtime's own errors convert into it.
    type Error: From<RuntimeError>;
    /// How often the loop wakes without input (the framer's idle beat, the classifier's
    /// reload check); `None`: only on input, or after [`Stage::max_wait`].
    const INTERVAL: Option<Duration> = None;

    /// The listeners whose notifications wake the stage.
    fn wake_on(inputs: &Self::Inputs) -> Vec<&ipc::Listener>;
    /// Reads what is queued and works on it; called once per wake.
    fn cycle(&mut self, inputs: &Self::Inputs) -> Result<Cycle, Self::Error>;
    /// The stage's stats; `None` for a stage that publishes none (the monitor).
    fn stats(&mut self) -> Option<&mut StatsRecorder>;
    /// The longest the loop waits for input before a cycle runs anyway.
    fn max_wait(&self) -> Duration {
        Duration::from_millis(100)
    }
    /// Whether the stage is done by itself (a recording's duration, a monitor's quit key).
    fn finished(&self) -> bool {
        false
    }
    /// Ends the stage's work (a last status, a file closed); returns the summary line.
    fn stop(&mut self) -> Result<String, Self::Error>;
}

/// Every stage [`StageRuntime::run`] runs is woken by another stage's notification. Under
/// Linux's default policy the kernel runs a woken task at once where it can, preempting the
/// stage that notified it in the middle of its publish: on 2 cores the framer's publish step
/// waited for the classifier's inference (p99 2.6 ms a second; acquire's for the framer,
/// 185 µs). `SCHED_BATCH` keeps the stage's share of the CPU and its priority but never
/// preempts on wake-up, so the woken stage starts when the notifier's cycle ends (p99
/// 47 µs and 49 µs; PERFORMANCE.md). It needs no privilege; where the kernel refuses it,
/// the stage says so once and runs as before. acquire, which waits on a socket, keeps the
/// default: nothing it consumes comes from another stage.
pub fn yield_on_wake_up(binary: &str) {
    #[cfg(target_os = "linux")]
    {
        let param = libc::sched_param { sched_priority: 0 };
        // SAFETY: a plain system call on the calling thread with a valid parameter.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_BATCH, &param) } != 0 {
            eprintln!(
                "{binary}: warning: could not switch to SCHED_BATCH ({}); a stage woken by \
                 this one's input may preempt it mid-publish",
                std::io::Error::last_os_error()
            );
        }
    }
}

/// How far behind wall-clock `now` a sample that arrived at `since_ns` is, µs; 0 before
/// any sample arrived (`since_ns` = 0).
pub fn lag_us(since_ns: u64) -> i64 {
    if since_ns == 0 {
        0
    } else {
        now_ns().saturating_sub(since_ns) as i64 / 1000
    }
}

/// One stage process's node, outputs, signals and watchdog.
pub struct StageRuntime {
    binary: &'static str,
    shutdown: Shutdown,
    names: Names,
    node: Node<ipc::Service>,
    outputs: Option<StageOutputs>,
    watchdog: Watchdog,
}

impl StageRuntime {
    /// A stage that publishes stats and trace: signals handled, node created (dead nodes
    /// cleaned first), outputs open. `binary` names the node and prefixes what it says.
    pub fn open(binary: &'static str, args: &IpcArgs) -> Result<StageRuntime, RuntimeError> {
        let mut rt = Self::open_silent(binary, args)?;
        rt.outputs = Some(StageOutputs::open(&rt.node, &rt.names)?);
        Ok(rt)
    }

    /// A process that only watches (the monitor): no stats or trace of its own.
    pub fn open_silent(binary: &'static str, args: &IpcArgs) -> Result<StageRuntime, RuntimeError> {
        let shutdown = Shutdown::install().map_err(RuntimeError::Signals)?;
        let names = args.names();
        if let Some(root) = &args.ipc_root {
            ipc::set_root(root);
        }
        let node = ipc::node(binary)?;
        Ok(StageRuntime {
            binary,
            shutdown,
            names,
            node,
            outputs: None,
            watchdog: Watchdog::from_env(),
        })
    }

    /// The process's iceoryx2 node, to open the stage's streams on.
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// The stream names under the stage's `--ipc-prefix`.
    pub fn names(&self) -> &Names {
        &self.names
    }

    /// Says the stage is ready (stderr and systemd).
    pub fn ready(&self, detail: &str) {
        announce_ready(self.binary, detail);
    }

    /// Feeds the watchdog; false once a stop was asked for.
    #[inline]
    pub fn running(&mut self) -> bool {
        self.watchdog.tick();
        !self.shutdown.requested()
    }

    /// The longest a loop may wait for input: `wait`, or less under a watchdog.
    pub fn max_wait(&self, wait: Duration) -> Duration {
        self.watchdog.max_wait(wait)
    }

    /// Ends a cycle that did work, started at `started`: its time, its trace record (when
    /// a recorder listens) and the stats when due.
    pub fn end_cycle(&self, stats: &mut StatsRecorder, cycle: Cycle, started: Instant) {
        if let Some(outputs) = &self.outputs {
            stats.time_cycle(started.elapsed());
            say_swept(outputs.cycle(stats, cycle.backlog, cycle.lag_us));
        }
    }

    /// The stats when due, after a wake that found nothing to do.
    pub fn stats_if_due(&self, stats: &mut StatsRecorder, lag_us: i64) {
        if let Some(outputs) = &self.outputs {
            say_swept(outputs.stats_if_due(stats, 0, lag_us));
        }
    }

    /// Stops a stage that runs its own loop: the stopping notification, then a last stats
    /// sample with the final counts and `BINARY: stopping: SUMMARY` on stderr.
    pub fn stop(&self, stats: Option<&mut StatsRecorder>, summary: &str) {
        announce_stopping();
        self.finish(stats, summary);
    }

    /// A last stats sample with the final counts, and `BINARY: stopping: SUMMARY` on stderr.
    fn finish(&self, stats: Option<&mut StatsRecorder>, summary: &str) {
        if let (Some(outputs), Some(stats)) = (&self.outputs, stats) {
            outputs.stats.send_value(stats.snapshot(0, 0));
        }
        eprintln!("{}: stopping: {summary}", self.binary);
    }

    /// Runs a stage until SIGINT/SIGTERM or until it is [finished](Stage::finished): ready,
    /// then one cycle per wake, then stop. A cycle's error ends the loop; the stage is
    /// stopped all the same and the first error is returned.
    pub fn run<S: Stage>(
        &mut self,
        stage: &mut S,
        inputs: &S::Inputs,
        ready: &str,
    ) -> Result<(), S::Error> {
        yield_on_wake_up(self.binary);
        let waitset = ipc::waitset().map_err(RuntimeError::from)?;
        let wake_on = S::wake_on(inputs);
        let mut guards = Vec::new();
        for &listener in &wake_on {
            guards.push(
                waitset
                    .attach_notification(listener)
                    .map_err(|e| RuntimeError::from(IpcError::Attach(e)))?,
            );
        }
        let _interval = match S::INTERVAL {
            Some(every) => Some(
                waitset
                    .attach_interval(every)
                    .map_err(|e| RuntimeError::from(IpcError::Attach(e)))?,
            ),
            None => None,
        };
        self.ready(ready);
        let result = self.cycles(stage, inputs, &waitset, &wake_on);
        // STOPPING goes out before the stage's own last words (the bridge's last status).
        announce_stopping();
        let summary = stage.stop();
        let line = match &summary {
            Ok(line) => line.as_str(),
            Err(_) => "could not stop cleanly (see the error)",
        };
        self.finish(stage.stats(), line);
        result.and(summary.map(drop))
    }

    fn cycles<S: Stage>(
        &mut self,
        stage: &mut S,
        inputs: &S::Inputs,
        waitset: &iceoryx2::waitset::WaitSet<ipc::Service>,
        wake_on: &[&ipc::Listener],
    ) -> Result<(), S::Error> {
        while self.running() && !stage.finished() {
            waitset
                .wait_and_process_once_with_timeout(
                    |_| CallbackProgression::Continue,
                    self.max_wait(stage.max_wait()),
                )
                .map_err(|e| RuntimeError::from(IpcError::Wait(e)))?;
            for listener in wake_on {
                ipc::clear_wakeups(listener);
            }
            let started = Instant::now();
            let cycle = stage.cycle(inputs)?;
            match stage.stats() {
                Some(stats) if cycle.backlog > 0 => self.end_cycle(stats, cycle, started),
                Some(stats) => self.stats_if_due(stats, cycle.lag_us),
                None => {}
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use evgest_wire::{StageId, StageStats};

    crate::declare_stats! { enum Count { Received = "samples", Missing = "drop_missing" } }
    crate::declare_stats! { enum Step { Read = "read_queue" } }

    /// Reads stats samples (any stream would do) until it has seen `until` of them.
    struct Reader {
        stats: StatsRecorder,
        until: u64,
        stopped: bool,
    }

    impl Stage for Reader {
        type Inputs = ipc::Receiver<StageStats, ()>;
        type Error = RuntimeError;

        fn wake_on(inputs: &Self::Inputs) -> Vec<&ipc::Listener> {
            vec![&inputs.listener]
        }

        fn cycle(&mut self, inputs: &Self::Inputs) -> Result<Cycle, RuntimeError> {
            let mut cycle = Cycle::default();
            while let Some(sample) = inputs.receive()? {
                self.stats.time(Step::Read, Duration::from_micros(1));
                self.stats.add(Count::Received, 1);
                cycle.backlog += 1;
                cycle.lag_us = lag_us(sample.payload().produced_ns);
            }
            Ok(cycle)
        }

        fn stats(&mut self) -> Option<&mut StatsRecorder> {
            Some(&mut self.stats)
        }

        fn finished(&self) -> bool {
            self.stats.get(Count::Received) >= self.until
        }

        fn stop(&mut self) -> Result<String, RuntimeError> {
            self.stopped = true;
            Ok(format!("{} samples", self.stats.get(Count::Received)))
        }
    }

    fn sample(seq: u64) -> StageStats {
        let mut s = StatsRecorder::new::<Count, Step>(
            StageId::FRAMER,
            "upstream",
            (Count::Received, Count::Received),
            Duration::ZERO,
        );
        s.add(Count::Received, seq);
        s.snapshot(0, 0)
    }

    #[test]
    fn a_stage_runs_in_process_until_finished_and_stops_with_its_final_counts() {
        let prefix = format!("evgest-runtime-test-{}", std::process::id());
        let args = IpcArgs {
            ipc_prefix: prefix.clone(),
            stats_interval_ms: 10,
            ipc_root: None,
        };
        let mut rt = StageRuntime::open("evgest-runtime-test", &args).unwrap();
        // The stage's input comes from another prefix than its own stats.
        let upstream = Names::new(&format!("{prefix}-upstream"));
        let inputs = ipc::stats_receiver(rt.node(), &upstream).unwrap();
        let send = ipc::stats_sender(rt.node(), &upstream).unwrap();
        let own_stats = ipc::stats_receiver(rt.node(), rt.names()).unwrap();
        let mut reader = Reader {
            stats: StatsRecorder::new::<Count, Step>(
                StageId::FRAMER,
                "reader",
                (Count::Received, Count::Received),
                args.stats_interval(),
            ),
            until: 5,
            stopped: false,
        };

        // Driven by hand: one cycle reads what is queued.
        for k in 0..2 {
            assert_eq!(send.send_value(sample(k)), 0);
        }
        let cycle = reader.cycle(&inputs).unwrap();
        assert_eq!(cycle.backlog, 2);

        // Driven by the runtime: it wakes on the input and stops when the stage is done.
        for k in 2..5 {
            send.send_value(sample(k));
        }
        rt.run(&mut reader, &inputs, "reading").unwrap();
        assert!(reader.stopped);
        let mut last = None;
        while let Some(s) = own_stats.receive().unwrap() {
            last = Some(*s.payload());
        }
        let last = last.expect("the final stats sample");
        assert_eq!(last.counter("samples"), Some(5));
        assert_eq!(last.counter("drop_missing"), Some(0));
        let names: Vec<&str> = last.timings().iter().map(|t| t.name.as_str()).collect();
        assert_eq!(names, ["read_queue", "cycle"]);
        assert!(Count::Missing.is_drop() && !Count::Received.is_drop());
    }
}
