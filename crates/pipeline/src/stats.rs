//! Per-stage statistics: named counters and step timings, summarised once per interval.
//!
//! A stage declares its counters and its timed steps once each, with [`declare_stats!`](crate::declare_stats):
//! one declaration gives the index (the enum), the name other processes see, and whether
//! the counter is a drop ([`is_drop`], the one rule the monitor, the JSON report, the
//! Prometheus metrics and the tests share). Every stage also has the `cycle` timing, added
//! here. Recording a timing is a push into a preallocated vector; the summary (sort,
//! percentiles) happens once per interval, off the per-event path.
//!
//! ```
//! use evgest_pipeline::declare_stats;
//! use evgest_pipeline::stats::StatsRecorder;
//! use evgest_wire::StageId;
//!
//! declare_stats! {
//!     /// What the stage counts.
//!     enum Count { Batches = "batches", Late = "drop_late_events" }
//! }
//! declare_stats! {
//!     enum Step { Decode = "decode" }
//! }
//! let mut stats = StatsRecorder::new::<Count, Step>(
//!     StageId::FRAMER, "framer", (Count::Batches, Count::Batches),
//!     std::time::Duration::from_secs(1),
//! );
//! stats.add(Count::Late, 2);
//! assert!(Count::Late.is_drop() && !Count::Batches.is_drop());
//! let sample = stats.snapshot(0, 0);
//! assert_eq!(sample.counter("drop_late_events"), Some(2));
//! assert_eq!(sample.timings()[1].name.as_str(), "cycle");
//! ```

use evgest_wire::{
    Counter, MAX_COUNTERS, MAX_TIMINGS, Name, StageId, StageStats, Timing, TraceRecord, now_ns,
};
use std::time::{Duration, Instant};

/// Samples kept per timing and interval; beyond that only count and max are exact.
const MAX_SAMPLES: usize = 1 << 16;

/// Counters whose name starts with this count data lost; every other counter is not a loss.
pub const DROP_PREFIX: &str = "drop_";

/// Whether a counter, by its name, counts data lost (the rule every process applies to the
/// stats it receives).
pub fn is_drop(counter: &str) -> bool {
    counter.starts_with(DROP_PREFIX)
}

/// The timing every stage has: one processing cycle, from waking to the end of its work.
pub const CYCLE_TIMING: &str = "cycle";

/// A list of counters or timed steps declared with [`declare_stats!`](crate::declare_stats): the enum's value is
/// the index, `NAMES` holds the names in the same order.
pub trait StatList: Copy + Into<usize> + 'static {
    /// The entries' names, in the order of their indices (wire order).
    const NAMES: &'static [&'static str];
}

/// Declares a stage's counters (or timed steps) once: an enum whose discriminant is the
/// index into [`StatsRecorder`], the names in wire order, and whether each counter is a
/// drop. See the [module example](self).
#[macro_export]
macro_rules! declare_stats {
    (
        $(#[$meta:meta])*
        $vis:vis enum $list:ident {
            $($(#[$entry_meta:meta])* $entry:ident = $name:literal),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq)]
        #[repr(usize)]
        $vis enum $list {
            $($(#[$entry_meta])* $entry),+
        }

        impl $crate::stats::StatList for $list {
            const NAMES: &'static [&'static str] = &[$($name),+];
        }

        #[allow(dead_code)]
        impl $list {
            /// Every entry, in wire order.
            pub const ALL: &'static [$list] = &[$($list::$entry),+];

            /// The name other processes see (monitor, JSON, Prometheus).
            pub fn name(self) -> &'static str {
                <$list as $crate::stats::StatList>::NAMES[self as usize]
            }

            /// Whether this counter counts data lost ([`$crate::stats::is_drop`]).
            pub fn is_drop(self) -> bool {
                $crate::stats::is_drop(self.name())
            }
        }

        impl From<$list> for usize {
            fn from(entry: $list) -> usize {
                entry as usize
            }
        }
    };
}

/// Collects one stage's counters and timings and turns them into [`StageStats`].
#[derive(Debug)]
pub struct StatsRecorder {
    stage: StageId,
    instance: Name,
    seq: u64,
    interval: Duration,
    last: Instant,
    counter_names: Vec<&'static str>,
    counters: Vec<u64>,
    timing_names: Vec<&'static str>,
    samples: Vec<Vec<f32>>,
    counts: Vec<u64>,
    maxima: Vec<f32>,
    rate_from: (usize, usize),
    last_rate_values: (u64, u64),
    /// Step time accumulated in the current cycle (for the trace), µs.
    cycle_us: [f32; MAX_TIMINGS],
    cycles: u64,
}

impl StatsRecorder {
    /// A recorder of the counters `C` and the timed steps `T` (plus [`CYCLE_TIMING`]);
    /// `rate_from` names the counters whose growth gives the input and output rates.
    pub fn new<C: StatList, T: StatList>(
        stage: StageId,
        instance: &str,
        rate_from: (C, C),
        interval: Duration,
    ) -> Self {
        let mut timings = T::NAMES.to_vec();
        timings.push(CYCLE_TIMING);
        Self::with_names(
            stage,
            instance,
            C::NAMES,
            &timings,
            (rate_from.0.into(), rate_from.1.into()),
            interval,
        )
    }

    /// A recorder of counters and timings by name; `timings` ends with [`CYCLE_TIMING`]
    /// ([`StatsRecorder::time_cycle`] records into the last one).
    fn with_names(
        stage: StageId,
        instance: &str,
        counters: &[&'static str],
        timings: &[&'static str],
        rate_from: (usize, usize),
        interval: Duration,
    ) -> Self {
        assert!(counters.len() <= MAX_COUNTERS && timings.len() <= MAX_TIMINGS);
        StatsRecorder {
            stage,
            instance: Name::new(instance),
            seq: 0,
            interval,
            last: Instant::now(),
            counter_names: counters.to_vec(),
            counters: vec![0; counters.len()],
            timing_names: timings.to_vec(),
            samples: timings.iter().map(|_| Vec::with_capacity(1024)).collect(),
            counts: vec![0; timings.len()],
            maxima: vec![0.0; timings.len()],
            rate_from,
            last_rate_values: (0, 0),
            cycle_us: [0.0; MAX_TIMINGS],
            cycles: 0,
        }
    }

    /// Renames the instance (a classifier that reloaded another model).
    pub fn set_instance(&mut self, instance: &str) {
        self.instance = Name::new(instance);
    }

    /// Adds `n` to a counter.
    #[inline]
    pub fn add(&mut self, counter: impl Into<usize>, n: u64) {
        self.counters[counter.into()] += n;
    }

    /// Raises a counter to `total` (a count kept elsewhere, such as the kernel's or a
    /// codec's); a smaller total changes nothing.
    #[inline]
    pub fn catch_up(&mut self, counter: impl Into<usize>, total: u64) {
        let c = &mut self.counters[counter.into()];
        *c = (*c).max(total);
    }

    /// Takes back part of a count that turned out wrong (a "lost" datagram that arrived late).
    #[inline]
    pub fn sub(&mut self, counter: impl Into<usize>, n: u64) {
        let c = &mut self.counters[counter.into()];
        *c = c.saturating_sub(n);
    }

    /// A counter's value now.
    pub fn get(&self, counter: impl Into<usize>) -> u64 {
        self.counters[counter.into()]
    }

    /// Records one processing cycle ([`CYCLE_TIMING`], the last timing).
    #[inline]
    pub fn time_cycle(&mut self, d: Duration) {
        self.time(self.timing_names.len() - 1, d);
    }

    /// Records one duration of step `timing`.
    #[inline]
    pub fn time(&mut self, timing: impl Into<usize>, d: Duration) {
        let timing = timing.into();
        let us = d.as_secs_f32() * 1e6;
        self.counts[timing] += 1;
        if us > self.maxima[timing] {
            self.maxima[timing] = us;
        }
        self.cycle_us[timing] += us;
        let s = &mut self.samples[timing];
        if s.len() < MAX_SAMPLES {
            s.push(us);
        }
    }

    /// Ends a processing cycle nobody traces: only the accumulator starts over.
    pub fn reset_cycle(&mut self) {
        self.cycles += 1;
        self.cycle_us = [0.0; MAX_TIMINGS];
    }

    /// Ends a processing cycle: the per-step times of the cycle as a trace record, and a
    /// fresh accumulator for the next one.
    pub fn end_cycle(&mut self, backlog: u32, lag_us: i64) -> TraceRecord {
        self.cycles += 1;
        let mut step_names = [Name::default(); MAX_TIMINGS];
        for (slot, n) in step_names.iter_mut().zip(&self.timing_names) {
            *slot = Name::new(n);
        }
        let record = TraceRecord {
            stage: self.stage,
            pid: std::process::id(),
            instance: self.instance,
            cycle: self.cycles,
            wall_ns: now_ns(),
            backlog,
            n_steps: self.timing_names.len() as u32,
            lag_us,
            steps_us: self.cycle_us,
            step_names,
        };
        self.cycle_us = [0.0; MAX_TIMINGS];
        record
    }

    /// Is an interval over?
    pub fn due(&self) -> bool {
        self.last.elapsed() >= self.interval
    }

    /// Summarises the interval and starts the next one.
    pub fn snapshot(&mut self, backlog: u32, lag_us: i64) -> StageStats {
        let elapsed = self.last.elapsed().as_secs_f64().max(1e-9);
        self.last = Instant::now();
        let (i, o) = (
            self.counters[self.rate_from.0],
            self.counters[self.rate_from.1],
        );
        let rate_in = (i - self.last_rate_values.0) as f64 / elapsed;
        let rate_out = (o - self.last_rate_values.1) as f64 / elapsed;
        self.last_rate_values = (i, o);
        let mut counters = [Counter::default(); MAX_COUNTERS];
        for (k, (n, v)) in self.counter_names.iter().zip(&self.counters).enumerate() {
            counters[k] = Counter {
                name: Name::new(n),
                value: *v,
            };
        }
        let mut timings = [Timing::default(); MAX_TIMINGS];
        for (k, slot) in timings.iter_mut().enumerate().take(self.timing_names.len()) {
            *slot = summarise(
                self.timing_names[k],
                &mut self.samples[k],
                self.counts[k],
                self.maxima[k],
            );
            self.samples[k].clear();
            self.counts[k] = 0;
            self.maxima[k] = 0.0;
        }
        self.seq += 1;
        StageStats {
            stage: self.stage,
            pid: std::process::id(),
            instance: self.instance,
            seq: self.seq,
            produced_ns: now_ns(),
            interval_ms: (elapsed * 1e3) as u32,
            backlog,
            lag_us,
            rate_in: rate_in as f32,
            rate_out: rate_out as f32,
            n_counters: self.counter_names.len() as u32,
            n_timings: self.timing_names.len() as u32,
            counters,
            timings,
        }
    }
}

/// p50, p99, max and mean of one interval's samples.
pub fn summarise(name: &str, samples: &mut [f32], count: u64, max: f32) -> Timing {
    if samples.is_empty() {
        return Timing {
            name: Name::new(name),
            ..Default::default()
        };
    }
    samples.sort_unstable_by(f32::total_cmp);
    let n = samples.len();
    let pct = |p: f64| samples[(((p * n as f64).ceil() as usize).max(1) - 1).min(n - 1)];
    Timing {
        name: Name::new(name),
        count,
        p50_us: pct(0.50),
        p99_us: pct(0.99),
        max_us: max,
        mean_us: samples.iter().sum::<f32>() / n as f32,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_by_hand() {
        let mut s: Vec<f32> = (1..=100).rev().map(|v| v as f32).collect();
        let t = summarise("x", &mut s, 100, 100.0);
        assert_eq!(
            (t.p50_us, t.p99_us, t.max_us, t.mean_us),
            (50.0, 99.0, 100.0, 50.5)
        );
        assert_eq!(summarise("e", &mut [], 0, 0.0).count, 0);
    }

    #[test]
    fn snapshot_carries_counters_and_resets_timings() {
        let mut r = StatsRecorder::with_names(
            StageId::FRAMER,
            "f",
            &["in", "out"],
            &["step"],
            (0, 1),
            Duration::ZERO,
        );
        r.add(0usize, 10);
        r.add(1usize, 2);
        r.time(0usize, Duration::from_micros(7));
        let s = r.snapshot(3, 42);
        assert_eq!(s.counter("in"), Some(10));
        assert_eq!(s.counter("out"), Some(2));
        assert_eq!(s.timings()[0].count, 1);
        assert!((s.timings()[0].p50_us - 7.0).abs() < 0.01);
        assert_eq!((s.backlog, s.lag_us, s.seq), (3, 42, 1));
        assert_eq!(r.snapshot(0, 0).timings()[0].count, 0);
        // A cycle sums its steps: 7 µs so far, then 3 + 4 in the next cycle.
        assert_eq!(r.end_cycle(0, 0).steps().next(), Some(("step", 7.0)));
        r.time(0usize, Duration::from_micros(3));
        r.time(0usize, Duration::from_micros(4));
        let t = r.end_cycle(2, 5);
        assert_eq!(t.steps().collect::<Vec<_>>(), vec![("step", 7.0)]);
        assert_eq!((t.cycle, t.backlog), (2, 2));
        assert_eq!(r.end_cycle(0, 0).steps().next(), Some(("step", 0.0)));
    }
}
