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

mod decoder;
mod file;
mod header;
#[cfg(test)]
mod tests;
mod writer;

pub use decoder::{DecodeCounts, Decoder};
pub use file::{RawError, RawFile, parse_file, parse_reader, read};
pub use header::{EvtVersion, MAX_HEADER_BYTES, RawHeader, parse_header};
pub use writer::{Evt3Encoder, RawWriter, encode_evt3, raw_header};
