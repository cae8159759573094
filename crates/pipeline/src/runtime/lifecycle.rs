//! The parts of a stage's life that face the operating system: signals, systemd's readiness,
//! watchdog and stopping notifications, and the common command-line options.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Set by SIGINT or SIGTERM: the main loop finishes its cycle and returns. A second signal
/// while the first is being handled ends the process at once (exit code 130).
#[derive(Clone)]
pub struct Shutdown(Arc<AtomicBool>);

impl Shutdown {
    /// Installs the SIGINT and SIGTERM handlers; the flag they set starts clear.
    pub fn install() -> std::io::Result<Shutdown> {
        let flag = Arc::new(AtomicBool::new(false));
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            // Order matters: the conditional exit sees the flag set by an earlier signal.
            signal_hook::flag::register_conditional_shutdown(sig, 130, Arc::clone(&flag))?;
            signal_hook::flag::register(sig, Arc::clone(&flag))?;
        }
        Ok(Shutdown(flag))
    }

    /// Whether a signal, or [`Shutdown::request`], asked the loop to stop.
    pub fn requested(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    /// Ask the loop to stop from inside the process (end of a replay, fatal input).
    pub fn request(&self) {
        self.0.store(true, Ordering::Relaxed)
    }
}

/// Says the stage is ready once its services are open: a line on stderr (tests and
/// scripts wait for it) and, under systemd (`Type=notify`), `READY=1` with a status text.
pub fn announce_ready(stage: &str, detail: &str) {
    eprintln!("{stage}: ready ({detail})");
    let _ = sd_notify::notify(&[
        sd_notify::NotifyState::Ready,
        sd_notify::NotifyState::Status(detail),
    ]);
}

/// Tells systemd the stage is stopping (no effect outside systemd).
pub fn announce_stopping() {
    let _ = sd_notify::notify(&[sd_notify::NotifyState::Stopping]);
}

/// The systemd watchdog: when the unit sets `WatchdogSec=`, the main loop calls
/// [`Watchdog::tick`] every cycle and a heartbeat goes out at half the period, so a loop
/// that gets stuck stops the heartbeats and systemd restarts the stage.
pub struct Watchdog {
    every: Option<std::time::Duration>,
    last: std::time::Instant,
}

impl Watchdog {
    /// The watchdog systemd's environment asks for; without one, ticks do nothing.
    pub fn from_env() -> Watchdog {
        Watchdog {
            every: sd_notify::watchdog_enabled().map(|d| d / 2),
            last: std::time::Instant::now(),
        }
    }

    /// The longest a loop may wait for input between two ticks: half the heartbeat
    /// interval under a watchdog, `wait` otherwise.
    pub fn max_wait(&self, wait: std::time::Duration) -> std::time::Duration {
        self.every.map_or(wait, |every| wait.min(every / 2))
    }

    /// Sends a heartbeat when one is due (every half of `WatchdogSec=`); otherwise nothing.
    #[inline]
    pub fn tick(&mut self) {
        if let Some(every) = self.every
            && self.last.elapsed() >= every
        {
            self.last = std::time::Instant::now();
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Watchdog]);
        }
    }
}

// The common command-line options of the stages (a plain comment: clap would take a doc
// comment of a flattened struct for the stage's own description).
#[derive(clap::Args, Clone, Debug)]
#[allow(missing_docs)]
pub struct IpcArgs {
    /// Prefix of the shared-memory service names; pipelines with different prefixes on one
    /// host never see each other.
    #[arg(long, default_value = crate::ipc::DEFAULT_PREFIX, value_name = "NAME")]
    pub ipc_prefix: String,
    /// How often the stage publishes its statistics, in ms.
    #[arg(long, default_value_t = 1000, value_name = "MS")]
    pub stats_interval_ms: u64,
    /// The folder of iceoryx2's node and service files; every process of a pipeline must
    /// name the same [default: /tmp/iceoryx2/; the units and `evgest up` use /run/evgest/iceoryx2].
    #[arg(long, env = crate::ipc::IPC_ROOT_ENV, value_name = "DIR")]
    pub ipc_root: Option<std::path::PathBuf>,
}

impl IpcArgs {
    /// The stream names under `--ipc-prefix`.
    pub fn names(&self) -> crate::ipc::Names {
        crate::ipc::Names::new(&self.ipc_prefix)
    }
    /// `--stats-interval-ms` as a duration, at least 10 ms.
    pub fn stats_interval(&self) -> std::time::Duration {
        std::time::Duration::from_millis(self.stats_interval_ms.max(10))
    }
}
