//! Prophesee's EVT 2.0 and EVT 3.0 event words, and the `.raw` files that hold them.
//!
//! A `.raw` file starts with ASCII header lines that begin with `%` (`% evt 3.0`,
//! `% format EVT3;width=1280;height=720`, `% geometry 1280x720`, …). Prophesee's own files
//! end the header with `% end`; files written by other tools (faery) do not, so a header
//! line is a `%` followed by printable ASCII up to a line feed, and the first line that is
//! not one begins the data. Then come little-endian words:
//!
//! - **EVT 2.0**: 32-bit words, the type in bits 31–28. `CD_OFF` (0) and `CD_ON` (1) hold
//!   the 6 low bits of the time (27–22), x (21–11) and y (10–0); `EVT_TIME_HIGH` (8) holds
//!   the time's 28 high bits; `EXT_TRIGGER` (10) an external trigger; `OTHERS` (14) and
//!   `CONTINUED` (15) carry data evgest does not use.
//! - **EVT 3.0**: 16-bit words, the type in bits 15–12, vectorised: `EVT_ADDR_Y` (0) sets
//!   the row, `EVT_ADDR_X` (2) is one event at a column with its polarity (bit 11),
//!   `VECT_BASE_X` (3) sets a column and polarity, `VECT_12` (4) and `VECT_8` (5) are masks
//!   of events at the next 12 or 8 columns; the time is 24 bits, `EVT_TIME_HIGH` (8) its
//!   12 high bits (which also clears the low ones) and `EVT_TIME_LOW` (6) its 12 low bits;
//!   `EXT_TRIGGER` (10), `OTHERS` (14), `CONTINUED_4` (7) and `CONTINUED_12` (15) as above.
//!
//! The time high part wraps (EVT 3.0: every 2²⁴ µs, 16.8 s; EVT 2.0: every 2³⁴ µs). A
//! sensor steps its time high by one, so it wraps by falling its whole range; faery steps
//! it by up to a quarter of the range across a quiet stretch, so its wraps fall by three
//! quarters. A time high that falls by more than half its range is a wrap, which reads both
//! (faery 0.7.1's own reader and the `evt3` package disagree with each other on faery's
//! wraps; within 16.8 s, where nothing wraps, all three agree), and the decoder's time goes
//! on growing; a smaller fall is taken as it is. [`Decoder`] keeps its state between calls, so a
//! stream cut into packets anywhere on a word boundary decodes as the whole would (ROS 2
//! event packets carry EVT 3.0 this way). Events before the first time high, events of a
//! vector before its base, and events outside the sensor are dropped and counted; trigger
//! events are counted, never framed; no input makes it panic or allocate more than the
//! events it returns (the fuzz target `prophesee` checks this).

use crate::event::Event;
use crate::recording::{Malformed, RawEvent, Recording, RecordingError};
use crate::sensor::Sensor;
use std::hint::select_unpredictable;
use std::io::Read;
use std::path::Path;

/// The word formats of a `.raw` file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EvtVersion {
    /// EVT 2.0: 32-bit words.
    Evt2,
    /// EVT 3.0: 16-bit vectorised words.
    Evt3,
}

impl EvtVersion {
    /// Bytes per word.
    pub fn word_bytes(self) -> usize {
        match self {
            EvtVersion::Evt2 => 4,
            EvtVersion::Evt3 => 2,
        }
    }

    /// The name Prophesee's headers and ROS 2's event packets use (`evt2`, `evt3`).
    pub fn name(self) -> &'static str {
        match self {
            EvtVersion::Evt2 => "evt2",
            EvtVersion::Evt3 => "evt3",
        }
    }
}

/// What a `.raw` file's header says.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RawHeader {
    /// The word format, from `% evt` or `% format`.
    pub version: EvtVersion,
    /// `(width, height)` from `% geometry` or `% format`, if the header gives one.
    pub size: Option<(u16, u16)>,
    /// Where the words begin.
    pub data_start: usize,
    /// Whether it ended with `% end` (Prophesee's own files) rather than at the first
    /// line that is not a header line (faery's).
    pub end_marker: bool,
    /// `% t0 N`: µs that faery took off every timestamp (its `zero_t0`), added back.
    pub t0: u64,
}

/// The longest header evgest reads: Prophesee's run to a few hundred bytes.
pub const MAX_HEADER_BYTES: usize = 64 * 1024;

/// Reads a `.raw` file's header.
pub fn parse_header(bytes: &[u8]) -> Result<RawHeader, Malformed> {
    let mut pos = 0;
    let mut version = None;
    let mut geometry = None;
    let mut format_size = None;
    let mut end_marker = false;
    let mut t0 = 0;
    while pos < bytes.len() && bytes[pos] == b'%' {
        let len = match header_line_len(&bytes[pos..]) {
            Line::Text(len) if pos + len <= MAX_HEADER_BYTES => len,
            Line::Text(_) | Line::TooLong => {
                return Err(Malformed(format!(
                    "the header runs past {MAX_HEADER_BYTES} bytes; this is not a Prophesee \
                     .raw file"
                )));
            }
            Line::Binary => break, // a '%' that begins binary data, not a line
        };
        let line = std::str::from_utf8(&bytes[pos + 1..pos + len - 1])
            .expect("header lines are ASCII")
            .trim();
        pos += len;
        if line == "end" {
            end_marker = true;
            break;
        }
        let (key, value) = line.split_once(' ').unwrap_or((line, ""));
        match key {
            "evt" => {
                version = Some(match value.trim() {
                    "2.0" => EvtVersion::Evt2,
                    "3.0" => EvtVersion::Evt3,
                    other => return Err(unsupported_version(other)),
                })
            }
            "format" => {
                let mut fields = value.trim().split(';');
                let name = fields.next().unwrap_or("");
                let v = match name {
                    "EVT2" => EvtVersion::Evt2,
                    "EVT3" => EvtVersion::Evt3,
                    other => return Err(unsupported_version(other)),
                };
                if version.is_some_and(|known| known != v) {
                    return Err(Malformed(format!(
                        "the header names two event formats (`% evt` and `% format {name}`)"
                    )));
                }
                version = Some(v);
                let (mut w, mut h) = (None, None);
                for field in fields {
                    match field.split_once('=') {
                        Some(("width", n)) => w = Some(parse_side(n, "width")?),
                        Some(("height", n)) => h = Some(parse_side(n, "height")?),
                        _ => {}
                    }
                }
                if let (Some(w), Some(h)) = (w, h) {
                    format_size = Some((w, h));
                }
            }
            "t0" => {
                t0 = value
                    .trim()
                    .parse::<u64>()
                    .ok()
                    .filter(|&t| t < 1 << 53)
                    .ok_or_else(|| Malformed(format!("`% t0 {value}` is not a time in µs")))?;
            }
            "geometry" => {
                let (w, h) = value.trim().split_once('x').ok_or_else(|| {
                    Malformed(format!("`% geometry {value}` is not WIDTHxHEIGHT"))
                })?;
                geometry = Some((parse_side(w, "width")?, parse_side(h, "height")?));
            }
            _ => {}
        }
    }
    let version = version.ok_or_else(|| {
        Malformed(
            "no `% evt 2.0|3.0` or `% format EVT2|EVT3` header line: this is not a Prophesee \
             EVT 2.0 or 3.0 .raw file (EVT 2.1 and older formats: convert with Metavision's \
             metavision_file_to_raw or faery)"
                .into(),
        )
    })?;
    if let (Some(g), Some(f)) = (geometry, format_size)
        && g != f
    {
        return Err(Malformed(format!(
            "the header gives two sizes: `% geometry {}x{}` and `% format …;width={};height={}`",
            g.0, g.1, f.0, f.1
        )));
    }
    Ok(RawHeader {
        version,
        size: geometry.or(format_size),
        data_start: pos,
        end_marker,
        t0,
    })
}

/// What begins with a `%`.
enum Line {
    /// A header line of this length (with its `\n`).
    Text(usize),
    /// Printable text with no line feed within [`MAX_HEADER_BYTES`].
    TooLong,
    /// Not a line: binary data that begins with the byte `%`.
    Binary,
}

/// Whether `bytes` begins with a header line: a `%` then printable ASCII (a `\r` before the
/// `\n` allowed).
fn header_line_len(bytes: &[u8]) -> Line {
    let limit = bytes.len().min(MAX_HEADER_BYTES + 1);
    for (i, &b) in bytes[..limit].iter().enumerate().skip(1) {
        match b {
            b'\n' => return Line::Text(i + 1),
            b'\r' | b'\t' | 0x20..=0x7E => {}
            _ => return Line::Binary,
        }
    }
    if limit > MAX_HEADER_BYTES {
        Line::TooLong
    } else {
        Line::Binary
    }
}

fn parse_side(n: &str, what: &str) -> Result<u16, Malformed> {
    n.trim()
        .parse::<u16>()
        .ok()
        .filter(|&v| (1..=crate::sensor::MAX_SIDE).contains(&v))
        .ok_or_else(|| {
            Malformed(format!(
                "the header's {what} `{n}` is not 1..={} pixels",
                crate::sensor::MAX_SIDE
            ))
        })
}

fn unsupported_version(v: &str) -> Malformed {
    Malformed(format!(
        "event format `{v}`: evgest reads EVT 2.0 and EVT 3.0 (convert others with \
         Metavision's metavision_file_to_raw or faery)"
    ))
}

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
fn event_tail(word: u16, row16: u64) -> u64 {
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
const UNSET: u16 = u16::MAX;

/// The EVT 3.0 decoder's state while a loop runs.
struct Evt3State {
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
const EVT3_HIGH_RANGE: u64 = 1 << 12;
const EVT2_HIGH_RANGE: u64 = 1 << 28;

/// Each 11-bit EVT 3.0 row address's width: the sensor's, or 0 for a row outside it.
type RowWidths = [u16; 1 << 11];

/// How many of `words` are single events (`EVT_ADDR_X`: 2 in the high nibble of the
/// little-endian word's second byte), counted in 16-bit lanes a block at a time (so the
/// loop is vectorised: counted into 64 bits a word, it took a tenth of acquire's time).
fn evt3_event_words(words: &[[u8; 2]]) -> u64 {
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
struct FastRun {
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

/// The events of a `.raw` file: its header, its events in image coordinates, what was
/// passed over.
#[derive(Clone, Debug)]
pub struct RawFile {
    /// What the file's header said.
    pub header: RawHeader,
    /// The sensor it was read as (the header's size, where it gives one, is the same).
    pub sensor: Sensor,
    /// The events in file order, in image coordinates, µs time with the header's `t0`
    /// added.
    pub events: Vec<Event>,
    /// What the decoder framed, passed over and counted.
    pub counts: DecodeCounts,
}

/// Bytes read from a file at a time.
const CHUNK_BYTES: usize = 1 << 20;

/// Why a `.raw` stream could not be read.
#[derive(Debug, thiserror::Error)]
pub enum RawError {
    /// The bytes are not a `.raw` file evgest reads (header, a cut word, too many events):
    /// the message says what.
    #[error(transparent)]
    Malformed(#[from] Malformed),
    /// Reading the input failed.
    #[error("cannot read it")]
    Io(#[from] std::io::Error),
}

/// Decodes a whole `.raw` file held in memory (see [`parse_reader`]).
pub fn parse_file(bytes: &[u8], sensor: Sensor) -> Result<RawFile, Malformed> {
    parse_reader(bytes, sensor, bytes.len()).map_err(|e| match e {
        RawError::Malformed(m) => m,
        RawError::Io(e) => Malformed(e.to_string()),
    })
}

/// Decodes a `.raw` file from `input`, a chunk at a time, so memory holds its events and
/// one chunk, never the file: at most [`crate::aedat4::MAX_EVENTS`] events, else an error.
/// When the header names a size, `sensor` must have it; when it names none, `sensor`'s is
/// taken. `size_hint` (the file's length, 0 if unknown) lets the events be reserved at once
/// (a word per event, at most the cap) rather than grown and copied.
pub fn parse_reader(
    mut input: impl std::io::Read,
    sensor: Sensor,
    size_hint: usize,
) -> Result<RawFile, RawError> {
    let mut first = Vec::with_capacity(CHUNK_BYTES);
    (&mut input)
        .take((MAX_HEADER_BYTES + CHUNK_BYTES) as u64)
        .read_to_end(&mut first)?;
    let header = parse_header(&first)?;
    let recorded = match header.size {
        Some((w, h)) => Sensor::of_size(w, h).map_err(|e| Malformed(e.to_string()))?,
        None => sensor,
    };
    crate::recording::check_recorded_size(recorded, sensor)?;
    let mut decoder = Decoder::new(header.version, sensor).with_time_offset(header.t0 as i64);
    let words = size_hint.saturating_sub(header.data_start) / header.version.word_bytes();
    let mut events = crate::huge::with_capacity(words.min(crate::aedat4::MAX_EVENTS));
    let too_many = || {
        Malformed(format!(
            "more than {} events: too long to hold in memory; cut the recording into \
             shorter files (faery, or Metavision's metavision_file_cutter)",
            crate::aedat4::MAX_EVENTS
        ))
    };
    decoder.decode(&first[header.data_start..], &mut events);
    let mut chunk = vec![0u8; CHUNK_BYTES];
    loop {
        if events.len() > crate::aedat4::MAX_EVENTS {
            return Err(too_many().into());
        }
        let n = match input.read(&mut chunk) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e.into()),
        };
        decoder.decode(&chunk[..n], &mut events);
    }
    if decoder.pending_bytes() > 0 {
        return Err(Malformed(format!(
            "truncated: the file ends {} byte(s) into a {}-byte word; the recording was cut \
             off (copy it again)",
            decoder.pending_bytes(),
            header.version.word_bytes()
        ))
        .into());
    }
    Ok(RawFile {
        header,
        sensor,
        events,
        counts: decoder.counts,
    })
}

/// Reads a `.raw` recording as a [`Recording`] (raw fields, as every reader gives).
pub fn read(path: &Path, sensor: Sensor) -> Result<Recording, RecordingError> {
    let io = |source| RecordingError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let size = file.metadata().map_or(0, |m| m.len() as usize);
    let file = match parse_reader(std::io::BufReader::new(file), sensor, size) {
        Ok(f) => f,
        Err(RawError::Io(e)) => return Err(io(e)),
        Err(RawError::Malformed(m)) => return Err(RecordingError::format(path, m)),
    };
    let events = file
        .events
        .iter()
        .map(|e| {
            let (raw_x, raw_y) = sensor.to_raw(e.x, e.y);
            RawEvent {
                t: e.t,
                raw_x,
                raw_y,
                on: e.on != 0,
            }
        })
        .collect();
    let c = file.counts;
    Ok(Recording {
        sensor,
        events,
        source: path.to_path_buf(),
        skipped_words: c.triggers + c.other_words + c.dropped(),
    })
}

/// Writes events as EVT 3.0 words, keeping the time high, time low and row between calls,
/// so a stream encoded in pieces is one valid stream (an `EVT_ADDR_Y` word where the row
/// changes, an `EVT_ADDR_X` per event, time words where the time changes; no vectors).
/// Events must come in time order and inside the sensor.
#[derive(Clone, Debug, Default)]
pub struct Evt3Encoder {
    high: Option<u64>,
    low: Option<u64>,
    y: Option<u16>,
}

impl Evt3Encoder {
    /// Appends the words of `events` to `out`.
    pub fn encode(&mut self, events: &[Event], out: &mut Vec<u8>) {
        let put = |w: u16, out: &mut Vec<u8>| out.extend_from_slice(&w.to_le_bytes());
        out.reserve(events.len() * 2 + 8);
        for e in events {
            let t = e.t.max(0) as u64;
            // Step the time high at most a quarter of its range at a time, so a decoder
            // that sees it fall by more than half its range knows it for a wrap.
            let target = t >> 12;
            while self.high != Some(target) {
                let next = match self.high {
                    Some(last) if last < target => (last + EVT3_HIGH_RANGE / 4).min(target),
                    _ => target,
                };
                put(0x8000 | (next & 0xFFF) as u16, out);
                self.high = Some(next);
                self.low = None;
            }
            let l = t & 0xFFF;
            if self.low != Some(l) {
                put(0x6000 | l as u16, out);
                self.low = Some(l);
            }
            if self.y != Some(e.y) {
                put(e.y & 0x7FF, out);
                self.y = Some(e.y);
            }
            put(
                0x2000 | if e.on != 0 { 0x800 } else { 0 } | (e.x & 0x7FF),
                out,
            );
        }
    }
}

/// Writes events as EVT 3.0 words (see [`Evt3Encoder`]); a stateless call, for tests.
pub fn encode_evt3(events: &[Event], out: &mut Vec<u8>) {
    Evt3Encoder::default().encode(events, out)
}

/// The header evgest writes: what Metavision, faery and the `evt3` package read.
pub fn raw_header(sensor: Sensor, comments: &[String]) -> String {
    let (w, h) = (sensor.width(), sensor.height());
    let mut header = String::from("% evt 3.0\n");
    header.push_str(&format!("% format EVT3;width={w};height={h}\n"));
    header.push_str(&format!("% geometry {w}x{h}\n"));
    for c in comments {
        // A comment is one printable line.
        let line: String = c
            .chars()
            .map(|ch| {
                if ch.is_ascii_graphic() || ch == ' ' {
                    ch
                } else {
                    '?'
                }
            })
            .collect();
        header.push_str(&format!("% evgest {line}\n"));
    }
    header.push_str("% end\n");
    header
}

/// An EVT 3.0 `.raw` file being written, in raw fields as every reader gives them.
pub struct RawWriter<W: std::io::Write> {
    out: std::io::BufWriter<W>,
    sensor: Sensor,
    encoder: Evt3Encoder,
    words: Vec<u8>,
    image: Vec<Event>,
    written: u64,
}

impl<W: std::io::Write> RawWriter<W> {
    /// Writes the header.
    pub fn new(out: W, sensor: Sensor, comments: &[String]) -> std::io::Result<RawWriter<W>> {
        let mut out = std::io::BufWriter::new(out);
        std::io::Write::write_all(&mut out, raw_header(sensor, comments).as_bytes())?;
        Ok(RawWriter {
            out,
            sensor,
            encoder: Evt3Encoder::default(),
            words: Vec::new(),
            image: Vec::new(),
            written: 0,
        })
    }

    /// Appends events (raw fields of the writer's sensor, in time order; negative times
    /// are written as 0).
    pub fn events(&mut self, events: &[RawEvent]) -> std::io::Result<()> {
        self.image.clear();
        self.image.extend(events.iter().filter_map(|e| {
            self.sensor
                .to_image(e.raw_x, e.raw_y)
                .map(|(x, y)| Event::new(e.t, x, y, e.on))
        }));
        self.words.clear();
        self.encoder.encode(&self.image, &mut self.words);
        std::io::Write::write_all(&mut self.out, &self.words)?;
        self.written += self.image.len() as u64;
        Ok(())
    }

    /// Events written so far (events outside the sensor are dropped, not counted).
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Flushes and returns the output.
    pub fn finish(self) -> std::io::Result<W> {
        self.out.into_inner().map_err(|e| e.into_error())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn evt3_file(header: &str, words: &[u16]) -> Vec<u8> {
        let mut b = header.as_bytes().to_vec();
        for w in words {
            b.extend_from_slice(&w.to_le_bytes());
        }
        b
    }

    #[test]
    fn headers_with_and_without_end() {
        let faery =
            "% evt 3.0\n% format EVT3;width=1280;height=720\n% geometry 1280x720\n% t0 5000000\n";
        let h = parse_header(&evt3_file(faery, &[0x8000])).unwrap();
        assert_eq!(h.t0, 5_000_000);
        assert_eq!(h.version, EvtVersion::Evt3);
        assert_eq!(h.size, Some((1280, 720)));
        assert_eq!(h.data_start, faery.len());
        assert!(!h.end_marker);
        // Prophesee's own: `% end`, then data that may begin with a '%' byte (0x25).
        let own =
            "% camera_integrator_name Prophesee\r\n% evt 2.0\r\n% geometry 640x480\r\n% end\n";
        let mut b = own.as_bytes().to_vec();
        b.extend_from_slice(b"%\n\x00\x80");
        let h = parse_header(&b).unwrap();
        assert_eq!(
            (h.version, h.size, h.data_start, h.end_marker),
            (EvtVersion::Evt2, Some((640, 480)), own.len(), true)
        );
        // Without `% end`, a '%' byte that begins binary data is data.
        let mut b = "% evt 3.0\n".as_bytes().to_vec();
        b.extend_from_slice(&[0x25, 0x00, 0x01, 0x28]);
        assert_eq!(parse_header(&b).unwrap().data_start, 10);
    }

    #[test]
    fn header_refusals_say_what_is_wrong() {
        let e = parse_header(b"% evt 2.1\n").unwrap_err().0;
        assert!(e.contains("EVT 2.0 and EVT 3.0"), "{e}");
        let e = parse_header(b"% geometry 1x1\n").unwrap_err().0;
        assert!(e.contains("no `% evt"), "{e}");
        let e =
            parse_header(b"% evt 3.0\n% geometry 640x480\n% format EVT3;width=1280;height=720\n")
                .unwrap_err()
                .0;
        assert!(e.contains("two sizes"), "{e}");
        let e = parse_header(b"% evt 3.0\n% geometry 99999x1\n")
            .unwrap_err()
            .0;
        assert!(e.contains("1..=2048"), "{e}");
        let e = parse_header(b"% evt 3.0\n% format EVT2\n").unwrap_err().0;
        assert!(e.contains("two event formats"), "{e}");
        let mut long = b"% evt 3.0\n% ".to_vec();
        long.extend(std::iter::repeat_n(b'a', MAX_HEADER_BYTES));
        long.push(b'\n');
        assert!(parse_header(&long).unwrap_err().0.contains("past"));
    }

    /// The words faery 0.7.1 wrote for six events (read off its output with xxd).
    #[test]
    fn evt3_words_by_hand() {
        let words = [
            0x8000, 0x0000, 0x2801, 0x6005, 0x2002, 0x2803, 0x8011, 0x6170, 0x02CF, 0x2864, 0x8411,
            0x8811, 0x8C11, 0x8000, 0x6054, 0x0003, 0x24FF, 0x6055, 0x2805,
        ];
        let mut d = Decoder::new(EvtVersion::Evt3, Sensor::IMX636);
        let mut out = vec![];
        let bytes: Vec<u8> = words.iter().flat_map(|w: &u16| w.to_le_bytes()).collect();
        d.decode(&bytes, &mut out);
        let got: Vec<_> = out.iter().map(|e| (e.t, e.x, e.y, e.on)).collect();
        assert_eq!(
            got,
            vec![
                (0, 1, 0, 1),
                (5, 2, 0, 0),
                (5, 3, 0, 1),
                (70_000, 100, 719, 1),
                (16_777_300, 1279, 3, 0),
                (16_777_301, 5, 3, 1),
            ]
        );
        assert_eq!(d.counts.time_wraps, 1);
    }

    #[test]
    fn evt3_vectors_and_missing_state() {
        let mut d = Decoder::new(EvtVersion::Evt3, Sensor::GENX320);
        let mut out = vec![];
        // An event before any time high, a vector before its base, then a base at x=310
        // with a 12-mask of bits 0, 3 and 11 (x = 310, 313, 321: the last is outside), then
        // an 8-mask continuing at 322 (outside), and a trigger.
        let words: [u16; 9] = [
            0x0005,
            0x2001,
            0x8000,
            0x4001,
            0x3000 | 0x800 | 310,
            0x4809,
            0x5001,
            0xA001,
            0xE000,
        ];
        let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        d.decode(&bytes, &mut out);
        assert_eq!(
            out.iter().map(|e| (e.x, e.y, e.on)).collect::<Vec<_>>(),
            vec![(310, 5, 1), (313, 5, 1)]
        );
        assert_eq!(d.counts.before_time, 1);
        assert_eq!(d.counts.without_address, 1);
        assert_eq!(d.counts.outside, 2);
        assert_eq!(d.counts.triggers, 1);
        assert_eq!(d.counts.other_words, 1);
    }

    /// The words faery 0.7.1 wrote in EVT 2.0 for the same six events.
    #[test]
    fn evt2_words_by_hand() {
        let words: [u32; 2] = [0x8000_0000, 0x1000_0800];
        let mut d = Decoder::new(EvtVersion::Evt2, Sensor::IMX636);
        let mut out = vec![];
        let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        d.decode(&bytes, &mut out);
        let mut more = vec![];
        // OFF at t = 5, x = 2, y = 0; then time high 1 → t = 64 + 7, ON at (1279, 719).
        for w in [
            0x0140_1000u32,
            0x8000_0001,
            0x11C0_0000 | (1279 << 11) | 719,
            0xA000_0001,
        ] {
            more.extend_from_slice(&w.to_le_bytes());
        }
        d.decode(&more, &mut out);
        assert_eq!(
            out.iter()
                .map(|e| (e.t, e.x, e.y, e.on))
                .collect::<Vec<_>>(),
            vec![(0, 1, 0, 1), (5, 2, 0, 0), (71, 1279, 719, 1)]
        );
        assert_eq!(d.counts.triggers, 1);
    }

    /// EVT 3.0 decoded word by word, the plainest way: what the fast loop must equal.
    fn reference_evt3(words: &[u16], sensor: Sensor) -> (Vec<Event>, DecodeCounts) {
        let (mut y, mut base, mut on, mut high, mut wraps, mut low) =
            (None::<u16>, None::<u16>, false, None::<u64>, 0u64, 0u64);
        let (mut out, mut c) = (Vec::new(), DecodeCounts::default());
        let mut emit = |t: Option<i64>, x: u16, y: u16, on: bool, c: &mut DecodeCounts| match t {
            None => c.before_time += 1,
            Some(t) if x < sensor.width() && y < sensor.height() => {
                c.events += 1;
                out.push(Event::new(t, x, y, on))
            }
            Some(_) => c.outside += 1,
        };
        for &w in words {
            let p = w & 0xFFF;
            let t = high.map(|h: u64| (((wraps * EVT3_HIGH_RANGE + h) << 12) | low) as i64);
            match w >> 12 {
                0 => y = Some(p & 0x7FF),
                2 => match y {
                    Some(y) => emit(t, p & 0x7FF, y, p & 0x800 != 0, &mut c),
                    None => c.without_address += 1,
                },
                3 => {
                    base = Some(p & 0x7FF);
                    on = p & 0x800 != 0;
                }
                k @ (4 | 5) => {
                    let (span, mask) = if k == 4 { (12, p) } else { (8, p & 0xFF) };
                    match (base, y) {
                        (Some(b), Some(y)) => {
                            for i in 0..span {
                                if mask & (1 << i) != 0 {
                                    emit(t, b.saturating_add(i), y, on, &mut c);
                                }
                            }
                            base = Some(b.saturating_add(span));
                        }
                        _ => c.without_address += mask.count_ones() as u64,
                    }
                }
                6 => low = p as u64,
                8 => {
                    if high.is_some_and(|last| {
                        (p as u64) < last && last - p as u64 > EVT3_HIGH_RANGE / 2
                    }) {
                        wraps += 1;
                        c.time_wraps += 1;
                    }
                    high = Some(p as u64);
                    low = 0;
                }
                0xA => c.triggers += 1,
                _ => c.other_words += 1,
            }
        }
        (out, c)
    }

    #[test]
    fn fast_path_equals_the_reference() {
        // Random words, weighted towards the stream's usual ones, on a small sensor so that
        // outside events are common too; and every word type alone.
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for round in 0..200 {
            let words: Vec<u16> = (0..2000)
                .map(|_| {
                    let r = next();
                    let ty = [0u16, 2, 2, 2, 6, 6, 3, 4, 5, 8, 0xA, 0xE, 1][(r % 13) as usize];
                    let limit = if round % 2 == 0 { 0x1000 } else { 700 };
                    (ty << 12) | (((r >> 8) as u16 & 0x0FFF) % limit)
                })
                .collect();
            let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
            let sensor = Sensor::custom(640, 480).unwrap();
            let mut d = Decoder::new(EvtVersion::Evt3, sensor);
            let mut out = vec![];
            for chunk in bytes.chunks(1 + round * 37 % 900) {
                d.decode(chunk, &mut out);
            }
            let (want, counts) = reference_evt3(&words, sensor);
            assert_eq!(out, want, "round {round}");
            assert_eq!(d.counts, counts, "round {round}");
        }
    }

    #[test]
    fn packets_cut_anywhere_decode_as_the_whole() {
        let events: Vec<Event> = (0..500)
            .map(|i| {
                Event::new(
                    i * 37_001,
                    (i * 7 % 1280) as u16,
                    (i * 13 % 720) as u16,
                    i % 3 == 0,
                )
            })
            .collect();
        let mut bytes = vec![];
        encode_evt3(&events, &mut bytes);
        for cut in [1, 3, 7, 64, 999] {
            let mut d = Decoder::new(EvtVersion::Evt3, Sensor::IMX636);
            let mut out = vec![];
            for chunk in bytes.chunks(cut) {
                d.decode(chunk, &mut out);
            }
            assert_eq!(out, events, "packets of {cut} bytes");
            assert!(d.counts.time_wraps > 0);
        }
    }

    #[test]
    fn a_written_file_reads_back() {
        let events: Vec<RawEvent> = (0..3000)
            .map(|i| {
                let (raw_x, raw_y) =
                    Sensor::IMX636.to_raw((i * 11 % 1280) as u16, (i * 5 % 720) as u16);
                RawEvent {
                    t: i * 9_000,
                    raw_x,
                    raw_y,
                    on: i % 2 == 0,
                }
            })
            .collect();
        let mut w = RawWriter::new(Vec::new(), Sensor::IMX636, &["a\ncomment".into()]).unwrap();
        w.events(&events[..1000]).unwrap();
        w.events(&events[1000..]).unwrap();
        assert_eq!(w.written(), 3000);
        let bytes = w.finish().unwrap();
        let file = parse_file(&bytes, Sensor::IMX636).unwrap();
        assert!(file.header.end_marker);
        assert_eq!(file.events.len(), 3000);
        for (a, b) in file.events.iter().zip(&events) {
            assert_eq!(
                (a.t, Sensor::IMX636.to_raw(a.x, a.y), a.on != 0),
                (b.t, (b.raw_x, b.raw_y), b.on)
            );
        }
        // 27 s of sensor time: the time high wrapped once and was read as one.
        assert_eq!(file.counts.time_wraps, 1);
    }

    #[test]
    fn files_truncated_or_mismatched_are_refused() {
        let mut b = evt3_file("% evt 3.0\n% geometry 320x320\n", &[0x8000, 0x0001, 0x2002]);
        let f = parse_file(&b, Sensor::GENX320).unwrap();
        assert_eq!(f.events.len(), 1);
        let e = parse_file(&b, Sensor::DAVIS240C).unwrap_err().0;
        assert!(e.contains("pass --sensor genx320"), "{e}");
        b.push(0x00);
        let e = parse_file(&b, Sensor::GENX320).unwrap_err().0;
        assert!(e.contains("truncated"), "{e}");
        // No size in the header: the sensor given is taken.
        let b = evt3_file("% evt 3.0\n", &[0x8000, 0x0001, 0x2002]);
        assert_eq!(
            parse_file(&b, Sensor::DAVIS240C).unwrap().sensor,
            Sensor::DAVIS240C
        );
    }
}
