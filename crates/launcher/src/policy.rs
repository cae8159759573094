//! When a stage is restarted and when it is given up on: the same numbers as the systemd
//! units (`Restart=on-failure`, `RestartSec=`, `StartLimitBurst=` starts within
//! `StartLimitIntervalSec=`, `WatchdogSec=`, `TimeoutStopSec=`), so a cell behaves the same
//! under `evgest up` as under systemd. A test reads the unit files and compares.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// The supervision numbers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Policy {
    /// How long after a failure the stage is started again (`RestartSec=`).
    pub restart_after: Duration,
    /// At most this many starts ... (`StartLimitBurst=`)
    pub start_limit_burst: usize,
    /// ... within this long (`StartLimitIntervalSec=`); one more and it is given up on.
    pub start_limit_interval: Duration,
    /// A ready stage that sends no heartbeat for this long is killed (`WatchdogSec=`).
    pub watchdog: Duration,
    /// How long a stage may take to stop before it is killed (`TimeoutStopSec=`).
    pub stop_timeout: Duration,
    /// How long a stage may take to become ready (`TimeoutStartSec=`).
    pub start_timeout: Duration,
}

/// The units' policy.
pub const UNITS: Policy = Policy {
    restart_after: Duration::from_secs(2),
    start_limit_burst: 5,
    start_limit_interval: Duration::from_secs(60),
    watchdog: Duration::from_secs(5),
    stop_timeout: Duration::from_secs(10),
    start_timeout: Duration::from_secs(90),
};

/// The start limit of one stage: the times of its recent starts.
#[derive(Debug, Default)]
pub struct StartLimit {
    starts: VecDeque<Instant>,
}

impl StartLimit {
    /// Records a start at `now` if the limit allows one; `false` = give up.
    pub fn try_start(&mut self, now: Instant, policy: &Policy) -> bool {
        while self
            .starts
            .front()
            .is_some_and(|t| now.duration_since(*t) >= policy.start_limit_interval)
        {
            self.starts.pop_front();
        }
        if self.starts.len() >= policy.start_limit_burst {
            return false;
        }
        self.starts.push_back(now);
        true
    }

    /// Starts within the interval so far.
    pub fn recent(&self) -> usize {
        self.starts.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn five_starts_a_minute_then_it_gives_up() {
        let t0 = Instant::now();
        let mut limit = StartLimit::default();
        for i in 0..5 {
            assert!(
                limit.try_start(t0 + Duration::from_secs(i * 2), &UNITS),
                "start {i}"
            );
        }
        assert!(!limit.try_start(t0 + Duration::from_secs(10), &UNITS));
        // A minute after the first start, one start is allowed again.
        assert!(limit.try_start(t0 + Duration::from_secs(60), &UNITS));
        assert!(!limit.try_start(t0 + Duration::from_secs(61), &UNITS));
        assert_eq!(limit.recent(), 5);
    }

    /// The units' shared drop-in carries the same numbers as [`UNITS`], and no stage unit
    /// sets its own.
    #[test]
    fn the_units_say_the_same() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/systemd");
        let shared = std::fs::read_to_string(dir.join("evgest-.service.d/evgest.conf")).unwrap();
        let value = |key: &str| {
            shared
                .lines()
                .find_map(|l| l.strip_prefix(&format!("{key}=")))
                .unwrap_or_else(|| panic!("the drop-in has no {key}="))
                .trim_end_matches('s')
                .parse::<u64>()
                .unwrap()
        };
        assert_eq!(value("RestartSec"), UNITS.restart_after.as_secs());
        assert_eq!(value("StartLimitBurst") as usize, UNITS.start_limit_burst);
        assert_eq!(
            value("StartLimitIntervalSec"),
            UNITS.start_limit_interval.as_secs()
        );
        assert_eq!(value("WatchdogSec"), UNITS.watchdog.as_secs());
        assert_eq!(value("TimeoutStopSec"), UNITS.stop_timeout.as_secs());
        assert_eq!(value("TimeoutStartSec"), UNITS.start_timeout.as_secs());
        assert!(shared.contains("\nRestart=on-failure\n"));
        let mut services = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "service") {
                services += 1;
                let text = std::fs::read_to_string(&path).unwrap();
                for key in ["Restart", "StartLimit", "Watchdog", "Timeout"] {
                    assert!(
                        !text.contains(&format!("\n{key}")),
                        "{}: {key}",
                        path.display()
                    );
                }
            }
        }
        assert_eq!(services, 5);
    }
}
