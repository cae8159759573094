//! How long the framer waits past a frame's end for late events before its idle beat closes
//! the frame anyway, following how late the stream's batches actually come.
//!
//! A batch's *lateness* is how long after its first event's time, mapped to the wall clock
//! the way the idle beat maps it (the previous batch's arrival plus the sensor time since its
//! newest event at the stream's pace), the batch arrived: a sender that packs 10 ms of events
//! into a datagram makes its batches up to 10 ms late, a stalled acquire makes them as late
//! as the stall. An event that comes later than the grace after its frame's end finds its
//! frame closed and is dropped (`drop_late_events`), so in `auto` the grace is the largest
//! lateness of the last 10 to 20 s times 1.25 plus 1 ms, at least 2 ms and at most the
//! ceiling (`--late-grace-ms`). Until the stream's lateness has been measured for one whole
//! bucket (10 s from its first batch with a known pace), and in `fixed`, it is the ceiling:
//! the largest lateness of a few seconds says little about a busy machine, and a grace
//! learnt from it dropped genuine events right after restarts. Only a frame the idle beat
//! closes waits for it: one whose end a newer event passes is closed by that event.
//! A larger lateness raises the grace at once; it falls back only when the bucket that saw it
//! has aged out.

use std::time::{Duration, Instant};

/// Whether the grace follows the stream or stays at the ceiling.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum GraceMode {
    /// The largest recent lateness × 1.25 + 1 ms, within 2 ms and the ceiling.
    #[default]
    Auto,
    /// Always the ceiling.
    Fixed,
}

/// The smallest grace `auto` gives.
pub const MIN_GRACE: Duration = Duration::from_millis(2);
/// What `auto` adds to the largest recent lateness: a quarter of it and 1 ms.
pub const MARGIN_FACTOR: f64 = 1.25;
/// The fixed part of that margin, added after [`MARGIN_FACTOR`]: 1 ms.
pub const MARGIN: Duration = Duration::from_millis(1);
/// How long one bucket of largest lateness lasts; the grace remembers one to two of them,
/// and stays at the ceiling until the first is whole.
pub const BUCKET: Duration = Duration::from_secs(10);

/// The grace and what it follows.
#[derive(Clone, Debug)]
pub struct LateGrace {
    mode: GraceMode,
    ceiling: Duration,
    /// The previous batch: its arrival and newest event (µs).
    previous: Option<(Instant, i64)>,
    /// Largest lateness (µs) of the current bucket and of the one before.
    current: u64,
    before: u64,
    bucket_since: Option<Instant>,
    /// Whether the stream's lateness has been measured for one whole bucket.
    learnt: bool,
}

impl LateGrace {
    /// A grace of `mode` under `ceiling` (`--late-grace-ms`), at the ceiling until it has
    /// measured a whole [`BUCKET`].
    pub fn new(mode: GraceMode, ceiling: Duration) -> LateGrace {
        LateGrace {
            mode,
            ceiling,
            previous: None,
            current: 0,
            before: 0,
            bucket_since: None,
            learnt: false,
        }
    }

    /// A new stream (another acquire run, epoch or camera): its pace and lateness are
    /// measured anew, the ceiling meanwhile (one bucket).
    pub fn reset(&mut self) {
        *self = LateGrace::new(self.mode, self.ceiling);
    }

    /// Takes in a batch that arrived at `arrival` with events from `first` to `newest` (µs),
    /// the stream passing `rate` sensor µs per wall µs (`None`: not known yet). Returns the
    /// batch's lateness.
    pub fn observe(
        &mut self,
        arrival: Instant,
        first: i64,
        newest: i64,
        rate: Option<f64>,
    ) -> Option<Duration> {
        let previous = self.previous.replace((arrival, newest));
        let (rate, (was_at, was_t)) = (rate.filter(|r| *r > 0.0)?, previous?);
        let waited_us = arrival.saturating_duration_since(was_at).as_secs_f64() * 1e6;
        let expected_us = first.saturating_sub(was_t) as f64 / rate;
        let late_us = (waited_us - expected_us).clamp(0.0, self.ceiling.as_secs_f64() * 1e6) as u64;
        let since = *self.bucket_since.get_or_insert(arrival);
        if arrival.saturating_duration_since(since) >= BUCKET {
            // A bucket older than two is forgotten.
            let aged = arrival.saturating_duration_since(since) >= 2 * BUCKET;
            self.before = if aged { 0 } else { self.current };
            self.current = 0;
            self.bucket_since = Some(arrival);
            self.learnt = true;
        }
        self.current = self.current.max(late_us);
        Some(Duration::from_micros(late_us))
    }

    /// The grace now.
    pub fn grace(&self) -> Duration {
        if self.mode == GraceMode::Fixed || !self.learnt {
            return self.ceiling;
        }
        let largest = Duration::from_micros(self.current.max(self.before));
        (largest.mul_f64(MARGIN_FACTOR) + MARGIN).clamp(MIN_GRACE.min(self.ceiling), self.ceiling)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CEILING: Duration = Duration::from_millis(50);

    /// Batches every `every` ms, each holding the events of the `every` ms before its send.
    fn feed(
        g: &mut LateGrace,
        start: Instant,
        from_ms: u64,
        to_ms: u64,
        every: u64,
        extra: impl Fn(u64) -> u64,
    ) {
        let mut at = from_ms;
        while at < to_ms {
            at += every;
            let arrival = start + Duration::from_millis(at + extra(at));
            let (first, newest) = (((at - every) * 1000) as i64, (at * 1000) as i64);
            g.observe(arrival, first, newest, Some(1.0));
        }
    }

    #[test]
    fn follows_the_packing_of_the_stream() {
        let start = Instant::now();
        let mut g = LateGrace::new(GraceMode::Auto, CEILING);
        // Nothing measured yet: the ceiling.
        assert_eq!(g.grace(), CEILING);
        // Measured, but for less than a bucket: still the ceiling.
        feed(&mut g, start, 0, 9_000, 10, |_| 0);
        assert_eq!(g.grace(), CEILING);
        feed(&mut g, start, 9_000, 11_000, 10, |_| 0);
        // 10 ms datagrams: 10 ms late, a quarter more plus 1 ms.
        assert_eq!(g.grace(), Duration::from_micros(13_500));
        // 1 ms datagrams from now on: after two buckets the grace follows them down.
        feed(&mut g, start, 11_000, 35_000, 1, |_| 0);
        assert_eq!(g.grace(), Duration::from_micros(2250));
        // A stall of 45 ms raises it at once, up to the ceiling at most.
        feed(&mut g, start, 35_000, 35_100, 1, |at| {
            u64::from(at >= 35_050) * 45
        });
        assert_eq!(g.grace(), CEILING);
        // Fixed: always the ceiling.
        let mut f = LateGrace::new(GraceMode::Fixed, CEILING);
        feed(&mut f, start, 0, 1000, 1, |_| 0);
        assert_eq!(f.grace(), CEILING);
    }

    #[test]
    fn a_quiet_stretch_is_not_lateness_and_a_new_stream_starts_over() {
        let start = Instant::now();
        let mut g = LateGrace::new(GraceMode::Auto, CEILING);
        feed(&mut g, start, 0, 11_000, 1, |_| 0);
        // No events for 2 s, then the stream goes on: nothing was late.
        let late = g.observe(
            start + Duration::from_millis(13_000),
            13_000_000,
            13_001_000,
            Some(1.0),
        );
        assert_eq!(late, Some(Duration::ZERO));
        assert_eq!(g.grace(), Duration::from_micros(2250));
        // At half speed a batch of 1 ms of sensor time spans 2 ms of wall time.
        let mut half = LateGrace::new(GraceMode::Auto, CEILING);
        for k in 1..6_000u64 {
            let arrival = start + Duration::from_millis(2 * k);
            half.observe(
                arrival,
                ((k - 1) * 1000) as i64,
                (k * 1000) as i64,
                Some(0.5),
            );
        }
        assert_eq!(half.grace(), Duration::from_micros(3500));
        g.reset();
        assert_eq!(g.grace(), CEILING);
        // Without a known pace nothing is measured.
        assert_eq!(g.observe(start, 0, 10, None), None);
        assert_eq!(g.grace(), CEILING);
    }
}
