//! Sensor time: unwrapping 32-bit µs timestamps (jAER's `int32`, SPIF's `uint32`) into a
//! 64-bit time with epochs, and the live stream's clock that no single datagram can move.
//!
//! jAER timestamps are `int32` µs: they wrap every 2³² µs (about 71.6 minutes), and a camera
//! reset makes them jump back. [`TimeUnwrapper`] follows the wrap and starts a new *epoch* on
//! a jump that cannot be ordinary: backwards by more than `max_backward_us` (reordering on a
//! network is far smaller) or forwards by more than `max_forward_us`. It suits a file, whose
//! events are trusted to be in order.
//!
//! A live stream is not trusted: [`StreamClock`] believes a step between events only when it
//! is small (at most [`MAX_STEP_US`] forward, `max_backward_us` back). Any other step — a
//! camera reset, a quiet scene, or a poisoned timestamp — is held until the next event
//! confirms it (that event follows the held one closely); an event nothing confirms is an
//! *outlier*, dropped and counted. Within one datagram time may advance at most
//! [`MAX_DATAGRAM_SPAN_US`] (and one small step) past where the stream was, and at most one
//! discontinuity is taken, so one datagram can move
//! the stream by a bounded amount whatever it holds. SPIF streams also keep one *time base*:
//! events with their own timestamps and events stamped on arrival are never mixed in one
//! epoch ([`TimeBase`]).

use crate::event::Event;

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
    /// An unwrapper that starts a new epoch on a step of more than `max_backward_us` back or
    /// `max_forward_us` forward (µs); the first timestamp gives the first time.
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

/// The largest forward step between consecutive events believed without confirmation, µs:
/// a DAVIS sees thousands of noise events a second even in a still scene, so a longer
/// silence is rare, and the event after it only waits for the next one to be confirmed.
pub const MAX_STEP_US: i64 = 100_000;
/// The most sensor time one datagram may take the stream forward (beyond one small step),
/// µs: jAER sends a datagram per USB packet of a few ms, AEStream per 32–128 events.
pub const MAX_DATAGRAM_SPAN_US: i64 = 1_000_000;
/// Datagrams in a row of the other time base that make a SPIF stream switch to it.
pub const BASE_SWITCH_AFTER: u32 = 3;

/// Where a SPIF event's time comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TimeBase {
    /// The sensor's own timestamp word.
    Sensor,
    /// The datagram's arrival on acquire's wall clock (no timestamp word).
    Arrival,
}

/// Where and how an event is, before its time is placed: the event is built only where
/// it is pushed (built on the stack and passed in whole, its narrow stores and the push's
/// 16-byte load stalled store forwarding: decoding ran 2–3× slower).
#[derive(Clone, Copy, Debug)]
pub struct Pixel {
    /// Column in image coordinates, 0 at the left.
    pub x: u16,
    /// Row in image coordinates, 0 at the top.
    pub y: u16,
    /// Polarity: true = ON.
    pub on: bool,
}

impl Pixel {
    #[inline(always)]
    fn at(self, t: i64) -> Event {
        Event::new(t, self.x, self.y, self.on)
    }
}

/// An event held until the next one says whether its jump is genuine.
#[derive(Clone, Copy, Debug)]
struct Held {
    raw: u32,
    start: i64,
    event: Event,
}

/// The time of one live stream (see the module docs): places events, holds jumps until they
/// are confirmed, drops outliers.
#[derive(Clone, Debug)]
pub struct StreamClock {
    /// The raw time of the last event taken, valid once `anchored`.
    last_raw: u32,
    anchored: bool,
    t: i64,
    epoch: u32,
    max_backward_us: i64,
    max_forward_us: i64,
    held: Option<Held>,
    /// This datagram: the latest time it may reach, and whether it took a jump.
    span_end: i64,
    jumped: bool,
    /// The next placed event opens an epoch (the time base changed).
    new_epoch_pending: bool,
    base: Option<TimeBase>,
    other_base_run: u32,
    datagram_bases: (bool, bool),
    outliers: u64,
    mixed_base: u64,
    confirmed_jumps: u64,
}

impl Default for StreamClock {
    fn default() -> Self {
        StreamClock {
            last_raw: 0,
            anchored: false,
            t: 0,
            epoch: 0,
            max_backward_us: DEFAULT_MAX_BACKWARD_US,
            max_forward_us: DEFAULT_MAX_FORWARD_US,
            held: None,
            span_end: i64::MAX,
            jumped: false,
            new_epoch_pending: false,
            base: None,
            other_base_run: 0,
            datagram_bases: (false, false),
            outliers: 0,
            mixed_base: 0,
            confirmed_jumps: 0,
        }
    }
}

impl StreamClock {
    /// The current epoch; it starts at 0 and grows by one on every reset.
    pub fn epoch(&self) -> u32 {
        self.epoch
    }

    /// Events dropped because nothing confirmed their jump, or beyond a datagram's span.
    pub fn outliers(&self) -> u64 {
        self.outliers
    }

    /// SPIF events dropped because their time base is not the stream's.
    pub fn mixed_base(&self) -> u64 {
        self.mixed_base
    }

    /// Jumps (resets, quiet gaps) that the next event confirmed.
    pub fn confirmed_jumps(&self) -> u64 {
        self.confirmed_jumps
    }

    /// Call before the events of each datagram: the span and jump limits are per datagram.
    /// A datagram may take the stream at most [`MAX_DATAGRAM_SPAN_US`] (plus one small
    /// step) beyond where it was; one that starts the stream, or takes a jump, from there.
    pub fn begin_datagram(&mut self) {
        self.span_end = if self.anchored {
            self.t + MAX_STEP_US + MAX_DATAGRAM_SPAN_US
        } else {
            i64::MAX
        };
        self.jumped = false;
        self.datagram_bases = (false, false);
    }

    /// SPIF: call after the events of each datagram; a run of datagrams of the other base
    /// switches the stream to it (from the next datagram, in a new epoch).
    pub fn end_datagram(&mut self) {
        match self.datagram_bases {
            (false, true) => self.other_base_run += 1,
            (true, _) => self.other_base_run = 0,
            (false, false) => {}
        }
        if self.other_base_run >= BASE_SWITCH_AFTER {
            self.base = self.base.map(|b| match b {
                TimeBase::Sensor => TimeBase::Arrival,
                TimeBase::Arrival => TimeBase::Sensor,
            });
            self.other_base_run = 0;
            // An event still waiting for its confirmation never gets it: an outlier.
            self.outliers += self.held.take().is_some() as u64;
            self.anchored = false;
            self.new_epoch_pending = true;
        }
    }

    /// Whether an event of time base `base` belongs to the stream (the first event sets
    /// the base); one that does not is counted and must be dropped.
    #[inline(always)]
    pub fn accepts_base(&mut self, base: TimeBase) -> bool {
        let own = *self.base.get_or_insert(base) == base;
        if own {
            self.datagram_bases.0 = true;
        } else {
            self.datagram_bases.1 = true;
            self.mixed_base += 1;
        }
        own
    }

    /// Places a jAER event (`int32` timestamp) into `out`, with its time set.
    #[inline(always)]
    pub fn place(&mut self, raw: i32, px: Pixel, out: &mut Vec<Event>, epochs: &mut Vec<usize>) {
        self.place_raw(raw as u32, raw as i64, px, out, epochs)
    }

    /// Places a SPIF event with an unsigned 32-bit timestamp.
    #[inline(always)]
    pub fn place_u32(
        &mut self,
        raw: u32,
        px: Pixel,
        out: &mut Vec<Event>,
        epochs: &mut Vec<usize>,
    ) {
        self.place_raw(raw, raw as i64, px, out, epochs)
    }

    /// Places an event stamped on arrival (`t` on acquire's clock): no unwrapping.
    #[inline(always)]
    pub fn place_arrival(
        &mut self,
        t: i64,
        px: Pixel,
        out: &mut Vec<Event>,
        epochs: &mut Vec<usize>,
    ) {
        if std::mem::take(&mut self.new_epoch_pending) {
            self.open_epoch(out, epochs);
        }
        out.push(px.at(t));
    }

    #[inline(always)]
    fn small(&self, delta: i64) -> bool {
        // One comparison: -max_backward..=MAX_STEP shifted to 0..=max_backward+MAX_STEP.
        (delta.wrapping_add(self.max_backward_us) as u64)
            <= (self.max_backward_us + MAX_STEP_US) as u64
    }

    #[inline(always)]
    fn within_span(&self, t: i64) -> bool {
        t <= self.span_end
    }

    #[inline(always)]
    fn place_raw(
        &mut self,
        raw: u32,
        start: i64,
        px: Pixel,
        out: &mut Vec<Event>,
        epochs: &mut Vec<usize>,
    ) {
        if let Some(t) = self.step_u32(raw) {
            out.push(px.at(t));
            return;
        }
        self.place_slow(raw, start, px.at(0), out, epochs)
    }

    /// The common case of [`StreamClock::place`] alone: when `raw` is a small step from the
    /// last timestamp (nothing held, within the datagram's span), takes it and returns its
    /// time; otherwise changes nothing and returns `None` (then `place` decides).
    #[inline(always)]
    pub fn step(&mut self, raw: i32) -> Option<i64> {
        self.step_u32(raw as u32)
    }

    #[inline(always)]
    fn step_u32(&mut self, raw: u32) -> Option<i64> {
        if self.anchored && self.held.is_none() {
            let delta = raw.wrapping_sub(self.last_raw) as i32 as i64;
            let t = self.t + delta;
            if self.small(delta) && self.within_span(t) {
                self.last_raw = raw;
                self.t = t;
                return Some(t);
            }
        }
        None
    }

    fn open_epoch(&mut self, out: &[Event], epochs: &mut Vec<usize>) {
        self.epoch += 1;
        epochs.push(out.len());
    }

    /// Takes `raw` as the stream's time `t` and pushes the event.
    fn take(&mut self, raw: u32, t: i64, mut event: Event, out: &mut Vec<Event>) {
        self.last_raw = raw;
        self.anchored = true;
        self.t = t;
        event.t = t;
        out.push(event);
    }

    #[cold]
    fn place_slow(
        &mut self,
        raw: u32,
        start: i64,
        event: Event,
        out: &mut Vec<Event>,
        epochs: &mut Vec<usize>,
    ) {
        if !self.anchored {
            // The first event of the stream (or of a new time base) anchors it.
            if std::mem::take(&mut self.new_epoch_pending) {
                self.open_epoch(out, epochs);
            }
            self.span_end = start.saturating_add(MAX_DATAGRAM_SPAN_US);
            return self.take(raw, start, event, out);
        }
        let last = self.last_raw;
        let from_last = raw.wrapping_sub(last) as i32 as i64;
        if let Some(held) = self.held.take() {
            let from_held = raw.wrapping_sub(held.raw) as i32 as i64;
            if self.small(from_held) {
                // Confirmed: the held jump is genuine. A forward step within a quiet scene's
                // reach stays in the epoch; anything else is a reset.
                let jump = held.raw.wrapping_sub(last) as i32 as i64;
                let t_held = if jump > 0 && jump <= self.max_forward_us {
                    self.t + jump
                } else {
                    self.open_epoch(out, epochs);
                    held.start
                };
                self.confirmed_jumps += 1;
                self.span_end = t_held.saturating_add(MAX_DATAGRAM_SPAN_US);
                self.take(held.raw, t_held, held.event, out);
                return self.take(raw, t_held + from_held, event, out);
            }
            self.outliers += 1;
        }
        let t = self.t + from_last;
        if self.small(from_last) {
            if self.within_span(t) {
                return self.take(raw, t, event, out);
            }
            self.outliers += 1;
            return;
        }
        if self.jumped {
            // One discontinuity per datagram: a second one is not believed.
            self.outliers += 1;
            return;
        }
        self.jumped = true;
        self.held = Some(Held { raw, start, event });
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

    /// Places `(raw, x)` events, one datagram per inner slice; returns (t, x) and epoch starts.
    fn place(
        clock: &mut StreamClock,
        datagrams: &[&[(i32, u16)]],
    ) -> (Vec<(i64, u16)>, Vec<usize>) {
        let (mut out, mut epochs) = (Vec::new(), Vec::new());
        for d in datagrams {
            clock.begin_datagram();
            for &(raw, x) in d.iter() {
                clock.place(raw, Pixel { x, y: 0, on: true }, &mut out, &mut epochs);
            }
        }
        (out.iter().map(|e| (e.t, e.x)).collect(), epochs)
    }

    #[test]
    fn the_stream_clock_follows_ordinary_time_and_the_wrap() {
        let mut c = StreamClock::default();
        let (got, epochs) = place(
            &mut c,
            &[
                &[(i32::MAX - 10, 0), (i32::MIN + 5, 1)],
                &[(i32::MIN + 500, 2), (i32::MIN + 400, 3)],
            ],
        );
        let base = i32::MAX as i64 - 10;
        assert_eq!(
            got,
            vec![(base, 0), (base + 16, 1), (base + 511, 2), (base + 411, 3)]
        );
        assert!(epochs.is_empty());
        assert_eq!(c.outliers(), 0);
    }

    #[test]
    fn one_poisoned_timestamp_is_an_outlier() {
        let mut c = StreamClock::default();
        // 59 s forward, then the genuine stream: the poisoned event is dropped.
        let (got, epochs) = place(
            &mut c,
            &[
                &[(1000, 0), (1000 + 59_000_000, 1), (1100, 2)],
                &[(1200, 3)],
            ],
        );
        assert_eq!(got, vec![(1000, 0), (1100, 2), (1200, 3)]);
        assert!(epochs.is_empty());
        assert_eq!(c.outliers(), 1);
        // The fault of issue 08: 30 events, each 59 s after the one before.
        let flood: Vec<(i32, u16)> = (1..=30).map(|k| (1200 + k * 59_000_000, 9)).collect();
        let (got, _) = place(&mut c, &[&flood, &[(1300, 4)]]);
        assert_eq!(got, vec![(1300, 4)], "nothing of the flood is believed");
        assert_eq!(c.epoch(), 0);
    }

    #[test]
    fn a_confirmed_jump_is_a_reset_or_a_quiet_gap() {
        let mut c = StreamClock::default();
        // A camera reset: back to 20 µs, confirmed by the next event.
        let (got, epochs) = place(&mut c, &[&[(5_000_000, 0), (20, 1)], &[(30, 2)]]);
        assert_eq!(got, vec![(5_000_000, 0), (20, 1), (30, 2)]);
        assert_eq!((epochs, c.epoch(), c.confirmed_jumps()), (vec![1], 1, 1));
        // A quiet scene: 5 s without events, then events again: same epoch, time goes on.
        let (got, epochs) = place(&mut c, &[&[(5_000_030, 3)], &[(5_000_040, 4)]]);
        assert_eq!(got, vec![(5_000_030, 3), (5_000_040, 4)]);
        assert!(epochs.is_empty());
        // A jump beyond a minute is a reset too.
        let (got, epochs) = place(&mut c, &[&[(70_000_000, 5), (70_000_001, 6)]]);
        assert_eq!(got, vec![(70_000_000, 5), (70_000_001, 6)]);
        assert_eq!(epochs, vec![0]);
    }

    #[test]
    fn one_datagram_moves_time_a_bounded_amount() {
        let mut c = StreamClock::default();
        place(&mut c, &[&[(0, 0)]]);
        // Steps of 0.9 s: each needs a confirmation that never comes.
        // (They wrap past 2^31 µs, as jAER's int32 timestamps do.)
        let steps: Vec<(i32, u16)> = (1..=7874)
            .map(|k: i32| (k.wrapping_mul(900_000), 1))
            .collect();
        let (got, epochs) = place(&mut c, &[&steps]);
        assert!(got.is_empty() && epochs.is_empty(), "{got:?}");
        assert_eq!(c.outliers(), 7874);
        // Small steps of 50 ms for 50 s: one datagram goes a second (and a small step) past
        // where the stream was, then one jump (here 150 ms, from the last event taken to
        // the next one believed) and another second.
        let steps: Vec<(i32, u16)> = (1..=1000).map(|k| (k * 50_000, 2)).collect();
        let (got, _) = place(&mut c, &[&steps]);
        let span = got.last().unwrap().0 - got[0].0;
        assert!(
            span <= 2 * MAX_DATAGRAM_SPAN_US + MAX_STEP_US + 150_000,
            "{span} µs"
        );
        // Back-and-forth jumps, each confirmed: only the first discontinuity is taken.
        let mut c = StreamClock::default();
        let mut zigzag = vec![(0, 0)];
        for k in 1..50 {
            let t = if k % 2 == 0 { 10 } else { 30_000_000 };
            zigzag.push((t + k, 1));
            zigzag.push((t + k + 1, 2));
        }
        let (_, epochs) = place(&mut c, &[&zigzag]);
        assert!(epochs.len() <= 1, "{epochs:?}");
        assert_eq!(c.confirmed_jumps(), 1);
    }

    #[test]
    fn spif_time_bases_never_mix() {
        let mut c = StreamClock::default();
        let (mut out, mut epochs) = (Vec::new(), Vec::new());
        let datagram = |c: &mut StreamClock,
                        base: TimeBase,
                        t: i64,
                        out: &mut Vec<Event>,
                        epochs: &mut Vec<usize>| {
            c.begin_datagram();
            if c.accepts_base(base) {
                match base {
                    TimeBase::Sensor => c.place_u32(
                        t as u32,
                        Pixel {
                            x: 0,
                            y: 0,
                            on: true,
                        },
                        out,
                        epochs,
                    ),
                    TimeBase::Arrival => c.place_arrival(
                        t,
                        Pixel {
                            x: 1,
                            y: 0,
                            on: true,
                        },
                        out,
                        epochs,
                    ),
                }
            }
            c.end_datagram();
        };
        datagram(&mut c, TimeBase::Sensor, 100, &mut out, &mut epochs);
        // A datagram without timestamps in a timed stream: dropped, counted.
        datagram(
            &mut c,
            TimeBase::Arrival,
            1_700_000_000_000_000,
            &mut out,
            &mut epochs,
        );
        datagram(&mut c, TimeBase::Sensor, 200, &mut out, &mut epochs);
        assert_eq!(out.iter().map(|e| e.t).collect::<Vec<_>>(), vec![100, 200]);
        assert_eq!(c.mixed_base(), 1);
        // Three in a row: the sender switched; the new base starts a new epoch.
        for k in 0..4 {
            datagram(
                &mut c,
                TimeBase::Arrival,
                1_700_000_000_000_000 + k,
                &mut out,
                &mut epochs,
            );
        }
        assert_eq!(out.len(), 3);
        assert_eq!(out[2].t, 1_700_000_000_000_003);
        assert_eq!(epochs, vec![2]);
        assert_eq!(c.epoch(), 1);
    }
}
