//! The EVT 2.0 and EVT 3.0 word decoder: state kept between calls (time high and low, row,
//! vector base), so a stream cut anywhere on a word boundary decodes as the whole; what it
//! passes over, counted by reason. EVT 3.0's runs of plain event words take a fast path
//! whose state stays in registers.

use super::header::EvtVersion;
use crate::event::Event;
use crate::sensor::Sensor;
use std::hint::select_unpredictable;

/// What a decoder passed over, by reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DecodeCounts {
    /// Events decoded into the sensor's pixels.
    pub events: u64,
    /// External trigger events (counted, never framed).
    pub triggers: u64,
    /// Events at a pixel outside the sensor.
    pub outside: u64,
    /// Events before the stream's first time high (their time is unknown).
    pub before_time: u64,
    /// EVT 3.0 events whose row or vector base was never set.
    pub without_address: u64,
    /// Words evgest does not use (`OTHERS`, `CONTINUED`) or of a type the format does not
    /// define.
    pub other_words: u64,
    /// Times the time high part wrapped.
    pub time_wraps: u64,
}

impl DecodeCounts {
    /// Events and triggers passed over.
    pub fn dropped(&self) -> u64 {
        self.outside + self.before_time + self.without_address
    }
}

/// An EVT 3.0 event word and a row as `Event`'s bytes 8–15 on a little-endian machine
/// (`#[repr(C)]`: x in 8–9, y in 10–11, polarity in 12, the padding zero): `row16` is the
/// row shifted into place, x and polarity come from the word's bits 0–10 and 11.
#[inline(always)]
pub(super) fn event_tail(word: u16, row16: u64) -> u64 {
    (word & 0x7FF) as u64 | row16 | ((word & 0x800) as u64) << 21
}

/// Writes one event in two 8-byte stores (the struct's fields one by one took five): its
/// time, then its [`event_tail`].
///
/// # Safety
/// `slot` must be valid for writing one `Event`.
#[inline(always)]
unsafe fn write_event(slot: *mut Event, t: i64, tail: u64) {
    #[cfg(target_endian = "little")]
    {
        let words = slot.cast::<u64>();
        // SAFETY: `Event` is 16 bytes, aligned to 8, with `t` first (checked by the
        // layout assertions below); the caller gives a writable slot.
        unsafe {
            words.write(t as u64);
            words.add(1).write(tail);
        }
    }
    #[cfg(not(target_endian = "little"))]
    // SAFETY: as the caller promises.
    unsafe {
        slot.write(Event::new(
            t,
            tail as u16,
            (tail >> 16) as u16,
            (tail >> 32) & 1 != 0,
        ))
    };
}

const _: () = {
    assert!(std::mem::size_of::<Event>() == 16 && std::mem::align_of::<Event>() == 8);
    assert!(std::mem::offset_of!(Event, t) == 0 && std::mem::offset_of!(Event, x) == 8);
    assert!(std::mem::offset_of!(Event, y) == 10 && std::mem::offset_of!(Event, on) == 12);
};

/// "Not set yet" for the EVT 3.0 row and vector base (real ones have 11 bits).
pub(super) const UNSET: u16 = u16::MAX;

/// The EVT 3.0 decoder's state while a loop runs.
pub(super) struct Evt3State {
    y: u16,
    base: u16,
    base_on: bool,
    high: Option<u64>,
    wraps: u64,
    low: u64,
    /// The current time, µs (meaningless while `high` is `None`).
    t: i64,
}

impl Evt3State {
    #[inline(always)]
    fn retime(&mut self, offset: i64) {
        self.t = self.high.map_or(0, |h| {
            (((self.wraps * EVT3_HIGH_RANGE + h) << 12) | self.low) as i64 + offset
        });
    }
}

/// Time high units that make EVT 3.0's (12 bits) and EVT 2.0's (28 bits) wrap.
pub(super) const EVT3_HIGH_RANGE: u64 = 1 << 12;
pub(super) const EVT2_HIGH_RANGE: u64 = 1 << 28;

/// Each 11-bit EVT 3.0 row address's width: the sensor's, or 0 for a row outside it.
pub(super) type RowWidths = [u16; 1 << 11];

/// How many of `words` are single events (`EVT_ADDR_X`: 2 in the high nibble of the
/// little-endian word's second byte), counted in 16-bit lanes a block at a time (so the
/// loop is vectorised: counted into 64 bits a word, it took a tenth of acquire's time).
pub(super) fn evt3_event_words(words: &[[u8; 2]]) -> u64 {
    words
        .chunks(u16::MAX as usize)
        .map(|block| {
            block
                .iter()
                .fold(0u16, |n, w| n + (w[1] >> 4 == 0x2) as u16) as u64
        })
        .sum()
}

/// The state [`evt3_fast_run`] carries from word to word.
#[derive(Clone, Copy)]
pub(super) struct FastRun {
    /// The next word.
    i: usize,
    /// Events in the output.
    len: usize,
    /// The time, µs.
    t: i64,
    /// The row, shifted to where an event's bytes hold it ([`event_tail`]).
    row16: u64,
    /// The row's width: the sensor's, or 0 for a row outside it.
    row: u16,
}

/// The EVT 3.0 words a stream is mostly made of, from `run.i` on, until a word of another
/// kind (or the end): rows (type 0) and events (type 2) without data-dependent branches,
/// and time lows (type 6, one word in 30 in a busy scene), which leave the loop and come
/// back. Each word writes a candidate event at `out.add(run.len)`, kept (`len` grown)
/// only when it is an event inside the row, and the row inside the sensor. Its own
/// function so that its state lives in registers (inside the caller's loop, the count and
/// the row's width were kept on the stack).
///
/// # Safety
/// `out` must be valid for writing `words.len() - run.i` events after `run.len`.
#[inline(never)]
unsafe fn evt3_fast_run(
    words: &[[u8; 2]],
    out: *mut Event,
    t_high: i64,
    row_widths: &RowWidths,
    run: FastRun,
) -> FastRun {
    let FastRun {
        mut i,
        mut len,
        mut t,
        mut row16,
        mut row,
    } = run;
    while let Some(w) = words.get(i) {
        let w = u16::from_le_bytes(*w);
        if w & 0xD000 != 0 {
            if w >> 12 == 0x6 {
                t = t_high + (w & 0x0FFF) as i64;
                i += 1;
                continue;
            }
            break;
        }
        let v = w & 0x7FF;
        // Selects, not branches: whether a row or an event comes next is as good as
        // random in a busy scene (LLVM made `if`s of these a branch that missed on a
        // quarter of the words).
        let is_row = w & 0x2000 == 0;
        row16 = select_unpredictable(is_row, (v as u64) << 16, row16);
        let v_width = row_widths[v as usize];
        row = select_unpredictable(is_row, v_width, row);
        // An event word less its type is its x (its polarity bit cleared); a row less an
        // event's type wraps far above any width.
        let keep = (w & 0xF7FF).wrapping_sub(0x2000) < row;
        // SAFETY: one slot per word from `run.i` on, as the caller promises; `len` grows by
        // at most one per word.
        unsafe { write_event(out.add(len), t, event_tail(w, row16)) };
        len += keep as usize;
        i += 1;
    }
    FastRun {
        i,
        len,
        t,
        row16,
        row,
    }
}

/// A streaming EVT 2.0 / 3.0 decoder: feed it words in any packets, get events in image
/// coordinates with µs time that never wraps.
#[derive(Clone, Debug)]
pub struct Decoder {
    version: EvtVersion,
    sensor: Sensor,
    /// Time high in its own units, once one was seen, and how many times it wrapped.
    time_high: Option<u64>,
    wraps: u64,
    /// EVT 3.0: the time's low 12 bits, the row, the vector base and its polarity.
    time_low: u64,
    y: Option<u16>,
    base_x: Option<u16>,
    base_on: bool,
    /// Added to every time (a file's `% t0`).
    offset: i64,
    /// EVT 3.0: each 11-bit row address's width, the sensor's or 0 outside it.
    row_widths: std::sync::Arc<RowWidths>,
    /// Bytes of a word cut at a packet's end, kept for the next packet.
    partial: [u8; 4],
    partial_len: usize,
    /// What the decoder framed, passed over and counted since it was made; kept across
    /// [`Decoder::reset`].
    pub counts: DecodeCounts,
}

impl Decoder {
    /// A decoder of `version` words from a camera of `sensor`'s size. It knows no time yet:
    /// events before the first time high are dropped and counted.
    pub fn new(version: EvtVersion, sensor: Sensor) -> Decoder {
        Decoder {
            version,
            sensor,
            time_high: None,
            wraps: 0,
            time_low: 0,
            y: None,
            base_x: None,
            base_on: false,
            offset: 0,
            row_widths: std::sync::Arc::new(std::array::from_fn(|y| {
                if y < sensor.height() as usize {
                    sensor.width()
                } else {
                    0
                }
            })),
            partial: [0; 4],
            partial_len: 0,
            counts: DecodeCounts::default(),
        }
    }

    /// Adds `offset` µs to every time it decodes.
    pub fn with_time_offset(self, offset: i64) -> Decoder {
        Decoder { offset, ..self }
    }

    /// The word format it decodes.
    pub fn version(&self) -> EvtVersion {
        self.version
    }

    /// Forgets the stream (time, row, vector base, a partial word); counts stay.
    pub fn reset(&mut self) {
        *self = Decoder {
            counts: self.counts,
            offset: self.offset,
            ..Decoder::new(self.version, self.sensor)
        };
    }

    /// Drops the bytes of a cut word (a packet format whose packets end on words).
    pub fn discard_pending(&mut self) {
        self.partial_len = 0;
    }

    /// Bytes of a word still waiting for the rest of it.
    pub fn pending_bytes(&self) -> usize {
        self.partial_len
    }

    /// Decodes `bytes` and appends the events to `out`. A word cut at the end waits for
    /// the next call.
    pub fn decode(&mut self, mut bytes: &[u8], out: &mut Vec<Event>) {
        let n = self.version.word_bytes();
        if self.partial_len > 0 {
            let take = (n - self.partial_len).min(bytes.len());
            self.partial[self.partial_len..self.partial_len + take].copy_from_slice(&bytes[..take]);
            self.partial_len += take;
            bytes = &bytes[take..];
            if self.partial_len < n {
                return;
            }
            let word = self.partial;
            self.partial_len = 0;
            self.decode_words(&word[..n], out);
        }
        let whole = bytes.len() / n * n;
        self.decode_words(&bytes[..whole], out);
        let rest = &bytes[whole..];
        self.partial[..rest.len()].copy_from_slice(rest);
        self.partial_len = rest.len();
    }

    fn decode_words(&mut self, bytes: &[u8], out: &mut Vec<Event>) {
        match self.version {
            EvtVersion::Evt2 => {
                let (words, _) = bytes.as_chunks::<4>();
                out.reserve(words.len());
                for w in words {
                    self.evt2(u32::from_le_bytes(*w), out);
                }
            }
            EvtVersion::Evt3 => {
                let (words, _) = bytes.as_chunks::<2>();
                self.evt3_words(words, out);
            }
        }
    }

    /// The EVT 3.0 loop. The words a stream is mostly made of (`EVT_ADDR_Y`, `EVT_ADDR_X`,
    /// `EVT_TIME_LOW`) go through [`evt3_fast_run`] once the stream has given a time and a
    /// row; every other word takes the general path ([`Decoder::evt3_general`]). The state
    /// lives in locals and is written back at the end; the result equals word-by-word
    /// decoding (`fast_path_equals_the_reference` below). On the bench file (IMX636, 3.5 M
    /// events): 117 M events/s with a branch per word, 131 M without, 320 M with the
    /// selects LLVM kept as branches made selects and the run in a function of its own.
    fn evt3_words(&mut self, words: &[[u8; 2]], out: &mut Vec<Event>) {
        let mut st = Evt3State {
            y: self.y.unwrap_or(UNSET),
            base: self.base_x.unwrap_or(UNSET),
            base_on: self.base_on,
            high: self.time_high,
            wraps: self.wraps,
            low: self.time_low,
            t: 0,
        };
        st.retime(self.offset);
        // The hot state as plain locals (a struct whose address the general path takes
        // would live in memory, and the row's store-to-load chain cost 5 cycles a word).
        // The time low is not one of them: it is always `t - t_high`.
        let (mut y, mut t) = (st.y, st.t);
        let high_part = |st: &Evt3State| st.t - st.low as i64;
        let mut t_high = high_part(&st);
        let rows = &*self.row_widths;
        let mut c = self.counts;
        // What the general path took of the events and event words (the rest of those
        // words took the fast path, whose events outside the sensor are counted from them).
        let (mut general_x, mut general_events) = (0u64, 0usize);
        let before = out.len();
        out.reserve(words.len());
        let (mut len, mut cap, mut ptr) = (out.len(), out.capacity(), out.as_mut_ptr());
        let n = words.len();
        let mut i = 0;
        while i < n {
            // The fast path needs a known time and row: until the stream has given both
            // (its first words), every word takes the general path.
            if st.high.is_some() && y != UNSET {
                let run = FastRun {
                    i,
                    len,
                    t,
                    row16: (y as u64) << 16,
                    row: rows[y as usize & 0x7FF],
                };
                debug_assert!(cap - len >= n - i);
                // SAFETY: `cap - len >= n - i`: the capacity was reserved for one event per
                // word still to come (the general path reserves its own).
                let run = unsafe { evt3_fast_run(words, ptr, t_high, rows, run) };
                (i, len, t, y) = (run.i, run.len, run.t, (run.row16 >> 16) as u16);
                if i == n {
                    break;
                }
            }
            let w = u16::from_le_bytes(words[i]);
            // SAFETY: the first `len` slots are written events.
            unsafe { out.set_len(len) };
            (st.y, st.t, st.low) = (y, t, (t - t_high) as u64);
            general_x += (w >> 12 == 0x2) as u64;
            self.evt3_general(&mut st, w >> 12, w & 0x0FFF, &mut c, out);
            general_events += out.len() - len;
            (y, t, t_high) = (st.y, st.t, high_part(&st));
            i += 1;
            out.reserve(n - i);
            (len, cap, ptr) = (out.len(), out.capacity(), out.as_mut_ptr());
        }
        let _ = cap;
        // SAFETY: as above.
        unsafe { out.set_len(len) };
        let events = out.len() - before;
        c.events += events as u64;
        let x_words = evt3_event_words(words);
        c.outside += x_words - general_x - (events - general_events) as u64;
        self.counts = c;
        (st.y, st.low) = (y, (t - t_high) as u64);
        self.y = (st.y != UNSET).then_some(st.y);
        self.base_x = (st.base != UNSET).then_some(st.base);
        self.base_on = st.base_on;
        self.time_high = st.high;
        self.wraps = st.wraps;
        self.time_low = st.low;
    }

    /// Any EVT 3.0 word, one at a time: every word but a row, a single event or a time
    /// low, and those too until the stream has given a time and a row.
    #[cold]
    fn evt3_general(
        &self,
        s: &mut Evt3State,
        ty: u16,
        p: u16,
        c: &mut DecodeCounts,
        out: &mut Vec<Event>,
    ) {
        let (width, height) = (self.sensor.width(), self.sensor.height());
        match ty {
            0x0 => s.y = p & 0x7FF,
            0x2 => {
                let x = p & 0x7FF;
                if s.y == UNSET {
                    c.without_address += 1;
                } else if s.high.is_none() {
                    c.before_time += 1;
                } else if x < width && s.y < height {
                    out.push(Event::new(s.t, x, s.y, p & 0x800 != 0));
                } else {
                    c.outside += 1;
                }
            }
            0x6 => {
                s.low = p as u64;
                s.retime(self.offset);
            }
            0x3 => {
                s.base = p & 0x7FF;
                s.base_on = p & 0x800 != 0;
            }
            0x4 | 0x5 => {
                let (span, mut m) = if ty == 0x4 { (12, p) } else { (8, p & 0xFF) };
                if s.base == UNSET || s.y == UNSET {
                    c.without_address += m.count_ones() as u64;
                    return;
                }
                if s.high.is_none() {
                    c.before_time += m.count_ones() as u64;
                } else {
                    out.reserve(12);
                    while m != 0 {
                        let x = s.base.saturating_add(m.trailing_zeros() as u16);
                        if x < width && s.y < height {
                            out.push(Event::new(s.t, x, s.y, s.base_on));
                        } else {
                            c.outside += 1;
                        }
                        m &= m - 1;
                    }
                }
                s.base = s.base.saturating_add(span).min(UNSET - 1);
            }
            0x8 => {
                let h = p as u64;
                if let Some(last) = s.high
                    && h < last
                    && last - h > EVT3_HIGH_RANGE / 2
                {
                    s.wraps += 1;
                    c.time_wraps += 1;
                }
                s.high = Some(h);
                s.low = 0;
                s.retime(self.offset);
            }
            0xA => c.triggers += 1,
            _ => c.other_words += 1,
        }
    }

    /// Moves the time high to `high` (in its units), counting a wrap.
    #[inline]
    fn set_time_high(&mut self, high: u64, range: u64) {
        if let Some(last) = self.time_high
            && high < last
            && last - high > range / 2
        {
            self.wraps += 1;
            self.counts.time_wraps += 1;
        }
        self.time_high = Some(high);
    }

    #[inline]
    fn emit(&mut self, t: Option<i64>, x: u16, y: u16, on: bool, out: &mut Vec<Event>) {
        let Some(t) = t else {
            self.counts.before_time += 1;
            return;
        };
        match self.sensor.camera_image(x, y) {
            Some((x, y)) => {
                self.counts.events += 1;
                out.push(Event::new(t + self.offset, x, y, on));
            }
            None => self.counts.outside += 1,
        }
    }

    #[inline]
    fn evt2(&mut self, w: u32, out: &mut Vec<Event>) {
        let t = |d: &Decoder| {
            d.time_high.map(|h| {
                (((d.wraps * EVT2_HIGH_RANGE + h) << 6) | ((w >> 22) & 0x3F) as u64) as i64
            })
        };
        match w >> 28 {
            kind @ (0x0 | 0x1) => {
                let (x, y) = (((w >> 11) & 0x7FF) as u16, (w & 0x7FF) as u16);
                self.emit(t(self), x, y, kind == 1, out);
            }
            0x8 => self.set_time_high((w & 0x0FFF_FFFF) as u64, EVT2_HIGH_RANGE),
            0xA => self.counts.triggers += 1,
            _ => self.counts.other_words += 1,
        }
    }
}
