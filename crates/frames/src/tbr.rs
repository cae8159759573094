//! Temporal Binary Representation (TBR): N binary bins per frame period packed into one byte.
//!
//! A frame covers `[t_start, t_start + T)` of sensor time, cut into N bins of `T/N`. A pixel's
//! bit i is 1 when it saw any event in bin i; the most recent bin is the most significant bit,
//! so with the defaults (T = 100 ms, N = 8) a pixel's value is 0..=255. Polarity is ignored.
//! Frames are anchored at the first event of a stream (epoch): frame k covers
//! `[t0 + k·T, t0 + (k+1)·T)`. Time is sensor time only, so any replay speed, and the offline
//! path, give bit-identical frames.
//!
//! A gap in sensor time longer than [`MAX_GAP_FRAMES`] periods (a quiet scene, a jump that
//! acquire confirmed, a file with a wild timestamp) is not filled with empty frames: the
//! frame being built is emitted, the gap's frames are passed over (their indices skipped,
//! counted in [`TbrFramer::skipped_frames`]) and a new *segment* starts on the same grid. So
//! no input makes the framer emit or allocate more than `MAX_GAP_FRAMES` frames per event.
//! Every frame carries its segment: windows never mix frames of two segments.
//!
//! That is the default, time accumulation. [`TbrFramer::with_accumulation`] cuts bins by
//! event count or by area event count instead ([`crate::accumulate`]); the packing into a
//! byte is the same.

use crate::accumulate::{Accumulation, Slicer};
use evgest_formats::event::Event;
use serde::{Deserialize, Serialize};

/// TBR parameters that cannot make frames; the message names the wrong one.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidTbr(pub String);

/// The most frames one step of sensor time closes; a longer gap is skipped (see the module).
pub const MAX_GAP_FRAMES: i64 = 20;

/// Frame period and number of bins.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TbrParams {
    /// Frame period T in µs (default 100 000).
    pub period_us: i64,
    /// Bins per frame N, 1..=8 (default 8).
    pub bins: u32,
}

impl Default for TbrParams {
    fn default() -> Self {
        TbrParams {
            period_us: 100_000,
            bins: 8,
        }
    }
}

impl TbrParams {
    /// Refuses impossible parameters with a message that says which one is wrong.
    pub fn validate(&self) -> Result<(), InvalidTbr> {
        if !(1..=8).contains(&self.bins) {
            return Err(InvalidTbr(format!(
                "TBR bins = {}: must be 1..=8 (one byte per pixel)",
                self.bins
            )));
        }
        if self.period_us < self.bins as i64 {
            return Err(InvalidTbr(format!(
                "TBR period = {} µs: must be at least one µs per bin ({} bins)",
                self.period_us, self.bins
            )));
        }
        Ok(())
    }

    /// The bin of an event `dt` µs after the frame start (`0 <= dt < period`).
    #[inline]
    pub fn bin(&self, dt: i64) -> u32 {
        ((dt * self.bins as i64) / self.period_us) as u32
    }
}

/// A finished TBR frame, borrowed from the framer until the next call.
#[derive(Debug)]
pub struct GreyFrame<'a> {
    /// Index of the frame since the framer started (it keeps growing across epochs).
    pub index: u64,
    /// Sensor time covered: `[t_start, t_end)` µs.
    pub t_start: i64,
    /// The µs just after the frame: `t_start + T` for time frames, the last event's
    /// `t + 1` for count and area frames.
    pub t_end: i64,
    /// Events that fell into the frame.
    pub event_count: u32,
    /// Grows by one at every new stream or epoch ([`TbrFramer::finish`]) and every skipped
    /// gap: frames of one segment follow each other without a break.
    pub segment: u32,
    /// Image columns, pixels.
    pub width: u16,
    /// Image rows, pixels.
    pub height: u16,
    /// Row-major grey image, 0..=255.
    pub pixels: &'a [u8],
}

/// Builds TBR frames from a stream of events in image coordinates.
#[derive(Debug)]
pub struct TbrFramer {
    params: TbrParams,
    accumulation: Accumulation,
    /// Count or area: where each event's bin is (`None` for time accumulation).
    slicer: Option<Slicer>,
    width: u16,
    height: u16,
    /// Start of the current frame, once the first event anchored the stream (time), or the
    /// first event time of the frame being built (count, area).
    t_start: Option<i64>,
    /// Count, area: the latest event time of the frame being built.
    t_last: i64,
    /// Count, area: the latest event time of the last frame; older events are late.
    t_floor: Option<i64>,
    index: u64,
    segment: u32,
    skipped_frames: u64,
    bits: Vec<u8>,
    event_count: u32,
    late_events: u64,
    outside_events: u64,
    unfinished_frames: u64,
}

impl TbrFramer {
    /// Time accumulation: frames of `params.period_us`.
    pub fn new(params: TbrParams, width: u16, height: u16) -> Self {
        Self::with_accumulation(params, Accumulation::Time, width, height)
    }

    /// Bins cut as `accumulation` says (validate it with [`Accumulation::validate`] first:
    /// invalid parameters panic here).
    pub fn with_accumulation(
        params: TbrParams,
        accumulation: Accumulation,
        width: u16,
        height: u16,
    ) -> Self {
        if let Err(e) = accumulation.validate(params.bins) {
            panic!("TbrFramer: {e}");
        }
        TbrFramer {
            params,
            accumulation,
            slicer: Slicer::new(accumulation, params.bins, width, height),
            width,
            height,
            t_start: None,
            t_last: 0,
            t_floor: None,
            index: 0,
            segment: 0,
            skipped_frames: 0,
            bits: vec![0; width as usize * height as usize],
            event_count: 0,
            late_events: 0,
            outside_events: 0,
            unfinished_frames: 0,
        }
    }

    /// The frame period and bin count it frames with.
    pub fn params(&self) -> TbrParams {
        self.params
    }

    /// How its bins end.
    pub fn accumulation(&self) -> Accumulation {
        self.accumulation
    }

    /// Count, area: unfinished frames dropped at the end of a stream (see [`Self::finish`]).
    pub fn unfinished_frames(&self) -> u64 {
        self.unfinished_frames
    }

    /// Frames of gaps longer than [`MAX_GAP_FRAMES`] that were passed over, not emitted.
    pub fn skipped_frames(&self) -> u64 {
        self.skipped_frames
    }

    /// The segment the next frame belongs to.
    pub fn segment(&self) -> u32 {
        self.segment
    }

    /// Events older than the frame being built (they arrived after their frame was closed).
    pub fn late_events(&self) -> u64 {
        self.late_events
    }

    /// Events whose coordinates lie outside the image.
    pub fn outside_events(&self) -> u64 {
        self.outside_events
    }

    /// End of the frame being built, if the stream is anchored. Always `None` for count and
    /// area accumulation: their frames end with events, never with time.
    pub fn current_end(&self) -> Option<i64> {
        if self.slicer.is_some() {
            return None;
        }
        self.t_start.map(|s| s + self.params.period_us)
    }

    /// Adds events; every frame that they complete is passed to `emit`, in order.
    pub fn push(&mut self, events: &[Event], emit: &mut dyn FnMut(&GreyFrame)) {
        if let Some(mut slicer) = self.slicer.take() {
            self.push_sliced(&mut slicer, events, emit);
            self.slicer = Some(slicer);
            return;
        }
        for e in events {
            let start = *self.t_start.get_or_insert(e.t);
            if e.t < start {
                self.late_events += 1;
                continue;
            }
            if e.t >= start + self.params.period_us {
                self.close_until(e.t, emit);
            }
            let start = self.t_start.unwrap();
            if e.x >= self.width || e.y >= self.height {
                self.outside_events += 1;
                continue;
            }
            let bin = self.params.bin(e.t - start);
            self.bits[e.y as usize * self.width as usize + e.x as usize] |= 1 << bin;
            self.event_count += 1;
        }
    }

    /// Count and area accumulation: each event's bin comes from the slicer, in arrival
    /// order; the event that completes the last bin ends the frame.
    fn push_sliced(
        &mut self,
        slicer: &mut Slicer,
        events: &[Event],
        emit: &mut dyn FnMut(&GreyFrame),
    ) {
        for e in events {
            if self.t_floor.is_some_and(|f| e.t < f) {
                self.late_events += 1;
                continue;
            }
            if e.x >= self.width || e.y >= self.height {
                self.outside_events += 1;
                continue;
            }
            let (bin, done) = slicer.next(e.x, e.y);
            match self.t_start {
                None => {
                    self.t_start = Some(e.t);
                    self.t_last = e.t;
                }
                Some(s) => {
                    self.t_start = Some(s.min(e.t));
                    self.t_last = self.t_last.max(e.t);
                }
            }
            self.bits[e.y as usize * self.width as usize + e.x as usize] |= 1 << bin;
            self.event_count += 1;
            if done {
                let t_start = self.t_start.take().expect("an event started the frame");
                self.emit_span(t_start, self.t_last + 1, emit);
                self.t_floor = Some(self.t_last);
            }
        }
    }

    /// Emits every frame that ends at or before `t` (empty ones too): the sensor time has
    /// passed them, so no event of theirs can still come. Past [`MAX_GAP_FRAMES`] of them,
    /// only the frame being built is emitted and the rest are skipped (a new segment).
    pub fn close_until(&mut self, t: i64, emit: &mut dyn FnMut(&GreyFrame)) {
        let (Some(end), Some(start)) = (self.current_end(), self.t_start) else {
            return;
        };
        if end > t {
            return;
        }
        let period = self.params.period_us;
        let frames = (t - start) / period;
        if frames > MAX_GAP_FRAMES {
            self.emit_current(emit);
            let skipped = frames - 1;
            self.index += skipped as u64;
            self.skipped_frames += skipped as u64;
            self.segment += 1;
            self.t_start = Some(start + frames * period);
            return;
        }
        for k in 1..=frames {
            self.emit_current(emit);
            self.t_start = Some(start + k * period);
        }
    }

    /// Emits the frame being built if it holds events, and forgets the anchor: the next
    /// event starts a new stream (a new epoch, or the end of a recording).
    ///
    /// Count and area: an unfinished frame is dropped (and counted in
    /// [`Self::unfinished_frames`]), since it holds fewer bins than a full one; so a live
    /// stream, which never ends, and the same stream framed offline give the same frames.
    pub fn finish(&mut self, emit: &mut dyn FnMut(&GreyFrame)) {
        if let Some(slicer) = self.slicer.as_mut() {
            if self.event_count > 0 {
                self.unfinished_frames += 1;
                self.event_count = 0;
                self.bits.fill(0);
            }
            slicer.reset();
            self.t_start = None;
            self.t_floor = None;
            self.segment += 1;
            return;
        }
        if self.t_start.is_some() && self.event_count > 0 {
            self.emit_current(emit);
        }
        self.t_start = None;
        self.segment += 1;
    }

    fn emit_current(&mut self, emit: &mut dyn FnMut(&GreyFrame)) {
        let t_start = self.t_start.expect("anchored");
        self.emit_span(t_start, t_start + self.params.period_us, emit);
    }

    fn emit_span(&mut self, t_start: i64, t_end: i64, emit: &mut dyn FnMut(&GreyFrame)) {
        let full = (1u32 << self.params.bins) - 1;
        if full != 255 {
            for p in &mut self.bits {
                *p = ((*p as u32 * 255 + full / 2) / full) as u8;
            }
        }
        emit(&GreyFrame {
            index: self.index,
            t_start,
            t_end,
            event_count: self.event_count,
            segment: self.segment,
            width: self.width,
            height: self.height,
            pixels: &self.bits,
        });
        self.index += 1;
        self.event_count = 0;
        self.bits.fill(0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn ev(t: i64, x: u16, y: u16) -> Event {
        Event::new(t, x, y, t % 2 == 0)
    }

    fn collect(f: &mut TbrFramer, events: &[Event], finish: bool) -> Vec<(u64, i64, u32, Vec<u8>)> {
        let mut out = Vec::new();
        let mut emit =
            |g: &GreyFrame| out.push((g.index, g.t_start, g.event_count, g.pixels.to_vec()));
        f.push(events, &mut emit);
        if finish {
            f.finish(&mut emit);
        }
        out
    }

    #[test]
    fn hand_computed_bits() {
        // 4x1 image, T = 100 ms, N = 8 (bins of 12.5 ms), anchored at t = 1000.
        let mut f = TbrFramer::new(TbrParams::default(), 4, 1);
        let events = [
            ev(1000, 0, 0),           // bin 0 → bit 0 → 1
            ev(1000 + 12_499, 0, 0),  // still bin 0
            ev(1000 + 12_500, 1, 0),  // bin 1 → 2
            ev(1000 + 99_999, 2, 0),  // bin 7 (most recent) → 128
            ev(1000 + 50_000, 2, 0),  // bin 4 → 16, so pixel 2 = 144
            ev(1000 + 100_000, 3, 0), // next frame
        ];
        let frames = collect(&mut f, &events, true);
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[0], (0, 1000, 5, vec![1, 2, 144, 0]));
        assert_eq!(frames[1], (1, 101_000, 1, vec![0, 0, 0, 1]));
    }

    #[test]
    fn gaps_give_empty_frames_and_late_events_are_counted() {
        let mut f = TbrFramer::new(TbrParams::default(), 2, 1);
        let frames = collect(
            &mut f,
            &[ev(0, 0, 0), ev(350_000, 1, 0), ev(10, 0, 0)],
            false,
        );
        assert_eq!(
            frames.iter().map(|f| f.2).collect::<Vec<_>>(),
            vec![1, 0, 0]
        );
        assert_eq!(f.late_events(), 1);
        let mut n = 0;
        f.close_until(399_999, &mut |_| n += 1);
        assert_eq!(n, 0);
        f.close_until(400_000, &mut |_| n += 1);
        assert_eq!(n, 1);
    }

    #[test]
    fn fewer_bins_scale_to_the_byte() {
        let p = TbrParams {
            period_us: 100,
            bins: 2,
        };
        let mut f = TbrFramer::new(p, 3, 1);
        let frames = collect(
            &mut f,
            &[ev(0, 0, 0), ev(60, 1, 0), ev(10, 2, 0), ev(70, 2, 0)],
            true,
        );
        // bits 1, 2, 3 of a full 3 → 85, 170, 255
        assert_eq!(frames[0].3, vec![85, 170, 255]);
    }

    #[test]
    fn params_are_validated() {
        assert!(
            TbrParams {
                period_us: 100_000,
                bins: 9
            }
            .validate()
            .unwrap_err()
            .0
            .contains("bins")
        );
        assert!(
            TbrParams {
                period_us: 4,
                bins: 8
            }
            .validate()
            .is_err()
        );
        assert!(TbrParams::default().validate().is_ok());
    }

    /// An independent TBR, written from the definition only, used as the test oracle.
    fn oracle(events: &[Event], w: usize, period: i64, bins: i64) -> Vec<Vec<u8>> {
        let t0 = events[0].t;
        let last = events.iter().map(|e| e.t).max().unwrap();
        let n_frames = ((last - t0) / period + 1) as usize;
        let mut seen: HashMap<(usize, usize, i64), bool> = HashMap::new();
        for e in events {
            let k = ((e.t - t0) as f64 / period as f64).floor() as usize;
            let within = (e.t - t0) as f64 - (k as f64) * period as f64;
            let bin = (within / (period as f64 / bins as f64)).floor() as i64;
            seen.insert((k, e.y as usize * w + e.x as usize, bin), true);
        }
        (0..n_frames)
            .map(|k| {
                (0..w * 3)
                    .map(|px| {
                        (0..bins)
                            .filter(|b| seen.contains_key(&(k, px, *b)))
                            .map(|b| 2u32.pow(b as u32))
                            .sum::<u32>() as u8
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn count_frames_by_hand() {
        // E = 4, N = 2: bins of two events; the 4th event ends the frame.
        let p = TbrParams {
            period_us: 100_000,
            bins: 2,
        };
        let acc = Accumulation::Count {
            events_per_frame: 4,
        };
        let mut f = TbrFramer::with_accumulation(p, acc, 3, 1);
        let events = [
            ev(10, 0, 0),        // bin 0 → 1 of 3 → 85
            ev(20, 9, 0),        // outside: not counted
            ev(30, 1, 0),        // bin 0
            ev(5_000_000, 1, 0), // bin 1: pixel 1 = 3 → 255 (time does not matter)
            ev(5_000_001, 2, 0), // bin 1 → 170; ends frame 0
            ev(5_000_001, 2, 0), // frame 1, bin 0
            ev(40, 0, 0),        // older than frame 0's last event: late
        ];
        let frames = collect(&mut f, &events, false);
        assert_eq!(frames, vec![(0, 10, 4, vec![85, 255, 170])]);
        assert_eq!((f.late_events(), f.outside_events()), (1, 1));
        // No clock: the idle beat cannot close (or invent) a count frame.
        assert_eq!(f.current_end(), None);
        let mut n = 0;
        f.close_until(i64::MAX, &mut |_| n += 1);
        assert_eq!(n, 0);
        // The end of the stream drops the unfinished frame 1.
        f.finish(&mut |_| n += 1);
        assert_eq!((n, f.unfinished_frames()), (0, 1));
        let again = collect(&mut f, &[ev(1, 0, 0); 4], false);
        assert_eq!(again.len(), 1, "a new stream starts from zero: {again:?}");
        assert_eq!((again[0].0, again[0].1, again[0].2), (1, 1, 4));
    }

    #[test]
    fn count_frame_span_is_first_to_just_past_last_event() {
        let acc = Accumulation::Count {
            events_per_frame: 8,
        };
        let mut f = TbrFramer::with_accumulation(TbrParams::default(), acc, 2, 1);
        let events: Vec<Event> = (0..16).map(|i| ev(100 + i * 7, 0, 0)).collect();
        let mut spans = Vec::new();
        f.push(&events, &mut |g| {
            spans.push((g.t_start, g.t_end, g.pixels[0]))
        });
        assert_eq!(spans, vec![(100, 150, 255), (156, 206, 255)]);
    }

    #[test]
    fn area_frames_end_when_a_block_fills_n_times() {
        // 4×2 sensor, 2 px blocks (two blocks), K = 2, N = 2.
        let p = TbrParams {
            period_us: 100_000,
            bins: 2,
        };
        let acc = Accumulation::Area {
            area_px: 2,
            area_events: 2,
        };
        let mut f = TbrFramer::with_accumulation(p, acc, 4, 2);
        let events = [
            ev(1, 0, 0), // left block 1, bin 0
            ev(2, 2, 0), // right block 1
            ev(3, 3, 1), // right block 2 → bin 0 ends
            ev(4, 0, 1), // bin 1, left 1
            ev(5, 1, 1), // left 2 → bin 1 ends, frame ends
        ];
        let frames = collect(&mut f, &events, true);
        // bin 0 → 85, bin 1 → 170 (two bins scale to the byte)
        assert_eq!(frames, vec![(0, 1, 5, vec![85, 0, 85, 0, 170, 170, 0, 85])]);
    }

    /// Count slicing written from its definition: chunks of E in-sensor events, the bin by
    /// the event's index in its chunk.
    fn count_oracle(events: &[Event], w: usize, h: usize, e: usize, bins: usize) -> Vec<Vec<u8>> {
        let inside: Vec<&Event> = events
            .iter()
            .filter(|x| (x.x as usize) < w && (x.y as usize) < h)
            .collect();
        inside
            .chunks_exact(e)
            .map(|chunk| {
                let mut img = vec![0u8; w * h];
                for (j, x) in chunk.iter().enumerate() {
                    img[x.y as usize * w + x.x as usize] |= 1 << (j * bins / e);
                }
                img
            })
            .collect()
    }

    #[test]
    fn count_matches_its_oracle_on_pseudo_random_events() {
        let (w, h) = (7u16, 3u16);
        let mut state = 99u64;
        let mut rnd = |m: u64| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) % m
        };
        let mut t = 0i64;
        let events: Vec<Event> = (0..5000)
            .map(|_| {
                t += rnd(50) as i64;
                ev(t, rnd(w as u64 + 1) as u16, rnd(h as u64) as u16)
            })
            .collect();
        for e in [8, 13, 100, 777] {
            let acc = Accumulation::Count {
                events_per_frame: e,
            };
            let mut f = TbrFramer::with_accumulation(TbrParams::default(), acc, w, h);
            let got: Vec<Vec<u8>> = collect(&mut f, &events, true)
                .into_iter()
                .map(|f| f.3)
                .collect();
            assert_eq!(got, count_oracle(&events, 7, 3, e as usize, 8), "E = {e}");
        }
    }

    #[test]
    fn time_accumulation_is_the_plain_framer() {
        // The same oracle as below, through the explicit time variant.
        let events: Vec<Event> = (0..3000)
            .map(|i| ev(1_000 + i * 97, (i % 7) as u16, (i % 3) as u16))
            .collect();
        let mut f = TbrFramer::with_accumulation(TbrParams::default(), Accumulation::Time, 7, 3);
        let got: Vec<Vec<u8>> = collect(&mut f, &events, true)
            .into_iter()
            .map(|f| f.3)
            .collect();
        assert_eq!(got, oracle(&events, 7, 100_000, 8));
    }

    #[test]
    fn matches_the_oracle_on_pseudo_random_events() {
        let (w, h) = (7u16, 3u16);
        let mut state = 12345u64;
        let mut rnd = |m: u64| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) % m
        };
        let mut t = 5_000i64;
        let mut events = Vec::new();
        for _ in 0..5000 {
            t += rnd(300) as i64;
            events.push(ev(t, rnd(w as u64) as u16, rnd(h as u64) as u16));
        }
        let mut f = TbrFramer::new(TbrParams::default(), w, h);
        let got: Vec<Vec<u8>> = collect(&mut f, &events, true)
            .into_iter()
            .map(|f| f.3)
            .collect();
        assert_eq!(got, oracle(&events, w as usize, 100_000, 8));
    }

    #[test]
    fn a_long_gap_is_skipped_not_filled() {
        let mut f = TbrFramer::new(TbrParams::default(), 2, 1);
        let mut frames = Vec::new();
        // 10^12 µs (11.6 days) after the first event: two frames, not ten million.
        f.push(&[ev(0, 0, 0), ev(1_000_000_000_000, 1, 0)], &mut |g| {
            frames.push((g.index, g.t_start, g.event_count, g.segment))
        });
        f.finish(&mut |g| frames.push((g.index, g.t_start, g.event_count, g.segment)));
        let skipped = 1_000_000_000_000 / 100_000 - 1;
        assert_eq!(
            frames,
            vec![(0, 0, 1, 0), (skipped + 1, 1_000_000_000_000, 1, 1)]
        );
        assert_eq!(f.skipped_frames(), skipped);
        // A gap of MAX_GAP_FRAMES periods is still filled, on the same grid.
        let mut f = TbrFramer::new(TbrParams::default(), 2, 1);
        let mut n = 0;
        f.push(
            &[ev(0, 0, 0), ev(MAX_GAP_FRAMES * 100_000 + 5, 1, 0)],
            &mut |g| {
                assert_eq!(g.segment, 0);
                n += 1
            },
        );
        assert_eq!((n, f.skipped_frames()), (MAX_GAP_FRAMES, 0));
        // The idle beat is bounded the same way.
        let mut n = 0;
        f.close_until(i64::MAX / 2, &mut |_| n += 1);
        assert_eq!((n, f.segment()), (1, 1));
    }
}
