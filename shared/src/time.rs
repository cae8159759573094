//! Unwrapping 32-bit µs timestamps (jAER's `int32`, SPIF's `uint32`) into a 64-bit sensor
//! time with epochs.
//!
//! jAER timestamps are `int32` µs: they wrap every 2³² µs (about 71.6 minutes), and a camera
//! reset makes them jump back. The unwrapper follows the wrap and starts a new *epoch* on
//! a jump that cannot be ordinary: backwards by more than `max_backward_us` (reordering on a
//! network is far smaller) or forwards by more than `max_forward_us`.

/// Default: a backward jump beyond one 100 ms frame period is a reset, not reordering.
pub const DEFAULT_MAX_BACKWARD_US: i64 = 100_000;
/// Default: a forward jump beyond 60 s is a reset (or garbage), not a quiet scene.
pub const DEFAULT_MAX_FORWARD_US: i64 = 60_000_000;

/// Follows one stream of raw timestamps.
#[derive(Clone, Debug)]
pub struct TimeUnwrapper {
    last_raw: Option<u32>,
    t: i64,
    epoch: u32,
    max_backward_us: i64,
    max_forward_us: i64,
}

impl Default for TimeUnwrapper {
    fn default() -> Self {
        TimeUnwrapper::new(DEFAULT_MAX_BACKWARD_US, DEFAULT_MAX_FORWARD_US)
    }
}

impl TimeUnwrapper {
    pub fn new(max_backward_us: i64, max_forward_us: i64) -> Self {
        TimeUnwrapper {
            last_raw: None,
            t: 0,
            epoch: 0,
            max_backward_us,
            max_forward_us,
        }
    }

    /// The current epoch; it starts at 0 and grows by one on every reset.
    pub fn epoch(&self) -> u32 {
        self.epoch
    }

    /// The 64-bit time of a jAER `int32` timestamp, and whether it opened a new epoch.
    #[inline]
    pub fn unwrap(&mut self, raw: i32) -> (i64, bool) {
        self.step(raw as u32, raw as i64)
    }

    /// The same for an unsigned 32-bit timestamp (SPIF): a new epoch starts at `raw` ≥ 0.
    #[inline]
    pub fn unwrap_u32(&mut self, raw: u32) -> (i64, bool) {
        self.step(raw, raw as i64)
    }

    #[inline]
    fn step(&mut self, raw: u32, start: i64) -> (i64, bool) {
        let Some(last) = self.last_raw else {
            self.last_raw = Some(raw);
            self.t = start;
            return (self.t, false);
        };
        self.last_raw = Some(raw);
        // The difference modulo 2³², read as signed: wraps are followed in either type.
        let delta = raw.wrapping_sub(last) as i32 as i64;
        if delta < -self.max_backward_us || delta > self.max_forward_us {
            self.epoch += 1;
            self.t = start;
            (self.t, true)
        } else {
            self.t += delta;
            (self.t, false)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn follows_the_wrap() {
        let mut u = TimeUnwrapper::default();
        assert_eq!(u.unwrap(i32::MAX - 10), (i32::MAX as i64 - 10, false));
        assert_eq!(u.unwrap(i32::MIN + 5), (i32::MAX as i64 + 6, false));
        assert_eq!(u.unwrap(i32::MIN + 10), (i32::MAX as i64 + 11, false));
        assert_eq!(u.epoch(), 0);
    }

    #[test]
    fn unsigned_timestamps_follow_their_wrap() {
        let mut u = TimeUnwrapper::default();
        assert_eq!(u.unwrap_u32(u32::MAX - 10), (u32::MAX as i64 - 10, false));
        assert_eq!(u.unwrap_u32(5), (u32::MAX as i64 + 6, false));
        // A reset starts the new epoch at the raw value, never negative.
        assert_eq!(u.unwrap_u32(0xF000_0000), (0xF000_0000, true));
    }

    #[test]
    fn small_reordering_stays_in_the_epoch() {
        let mut u = TimeUnwrapper::default();
        u.unwrap(1_000_000);
        assert_eq!(u.unwrap(999_000), (999_000, false));
        assert_eq!(u.unwrap(1_001_000), (1_001_000, false));
    }

    #[test]
    fn camera_reset_opens_an_epoch() {
        let mut u = TimeUnwrapper::default();
        u.unwrap(5_000_000);
        assert_eq!(u.unwrap(20), (20, true));
        assert_eq!(u.epoch(), 1);
        assert_eq!(u.unwrap(30), (30, false));
        // A jump forward far beyond a quiet scene is a reset too.
        assert_eq!(u.unwrap(30 + 61_000_000), (61_000_030, true));
        assert_eq!(u.epoch(), 2);
    }
}
