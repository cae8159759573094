//! What every stage binary does the same way: stop on signals, say it is ready, log.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Set by SIGINT or SIGTERM: the main loop finishes its cycle and returns. A second signal
/// while the first is being handled ends the process at once (exit code 130).
#[derive(Clone)]
pub struct Shutdown(Arc<AtomicBool>);

impl Shutdown {
    pub fn install() -> std::io::Result<Shutdown> {
        let flag = Arc::new(AtomicBool::new(false));
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            // Order matters: the conditional exit sees the flag set by an earlier signal.
            signal_hook::flag::register_conditional_shutdown(sig, 130, Arc::clone(&flag))?;
            signal_hook::flag::register(sig, Arc::clone(&flag))?;
        }
        Ok(Shutdown(flag))
    }

    pub fn requested(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    /// Ask the loop to stop from inside the process (end of a replay, fatal input).
    pub fn request(&self) {
        self.0.store(true, Ordering::Relaxed)
    }
}

/// The line a stage prints on stderr once its services are open; supervisors and tests
/// wait for it.
pub fn announce_ready(stage: &str, detail: &str) {
    eprintln!("{stage}: ready ({detail})");
}

/// Common command-line options of the stages.
#[derive(clap::Args, Clone, Debug)]
pub struct IpcArgs {
    /// Prefix of the shared-memory service names; pipelines with different prefixes on one
    /// host never see each other.
    #[arg(long, default_value = crate::ipc::DEFAULT_PREFIX, value_name = "NAME")]
    pub ipc_prefix: String,
    /// How often the stage publishes its statistics, in ms.
    #[arg(long, default_value_t = 1000, value_name = "MS")]
    pub stats_interval_ms: u64,
}

impl IpcArgs {
    pub fn names(&self) -> crate::ipc::Names {
        crate::ipc::Names::new(&self.ipc_prefix)
    }
    pub fn stats_interval(&self) -> std::time::Duration {
        std::time::Duration::from_millis(self.stats_interval_ms.max(10))
    }
}
