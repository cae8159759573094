//! The step-time and latency histograms the monitor keeps: cumulative, in Prometheus'
//! sense, over fixed buckets from 10 µs to 1 s, so the exposition ([`crate::metrics`]) writes
//! them as they are.

/// Histogram bucket bounds in seconds: 10 µs to 1 s.
pub const BUCKETS: [f64; 16] = [
    1e-5, 2.5e-5, 5e-5, 1e-4, 2.5e-4, 5e-4, 1e-3, 2.5e-3, 5e-3, 1e-2, 2.5e-2, 5e-2, 0.1, 0.25, 0.5,
    1.0,
];

/// A cumulative histogram in Prometheus' sense.
#[derive(Clone, Debug, Default)]
pub struct Histogram {
    /// Observations at or below each of [`BUCKETS`], in order.
    pub counts: [u64; BUCKETS.len()],
    /// All observations.
    pub count: u64,
    /// Their sum, s.
    pub sum: f64,
}

impl Histogram {
    /// Counts one observation of `seconds`.
    pub fn observe(&mut self, seconds: f64) {
        for (c, b) in self.counts.iter_mut().zip(BUCKETS) {
            if seconds <= b {
                *c += 1;
            }
        }
        self.count += 1;
        self.sum += seconds;
    }
}
