//! The SPIF event format AEStream sends over UDP (`aestream ... output udp HOST PORT`).
//!
//! A datagram has no header: just 32-bit words in host byte order (little-endian on the
//! x86 and ARM machines AEStream runs on). An event word holds bit 31 = *no timestamp*,
//! x = bits 30–16, polarity = bit 15 (1 = ON), y = bits 14–0. With AEStream's
//! `--include-timestamp true`, bit 31 is clear and the next word is the event's time in µs
//! (32 bits, wrapping); without it bit 31 is set and the event takes the time it arrived.
//! The decoder reads the flag of every event, so both kinds of sender work on one port.
//! Coordinates are libcaer's image coordinates (column from the left, row from the top):
//! see [`crate::sensor::Sensor::camera_image`].
//!
//! SPIF datagrams carry no sequence number, so losses on the way cannot be counted from the
//! stream itself (jAER's format can); see the README.

use thiserror::Error;

/// AEStream's default UDP port.
pub const DEFAULT_PORT: u16 = 3333;
/// Bit 31 of an event word: set when no timestamp word follows.
pub const NO_TIMESTAMP_BIT: u32 = 1 << 31;
const X_SHIFT: u32 = 16;
const COORD_MASK: u32 = 0x7FFF;
const POLARITY_BIT: u32 = 1 << 15;

/// One decoded SPIF event.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SpifEvent {
    /// Column, from the left.
    pub x: u16,
    /// Row, from the top.
    pub y: u16,
    pub on: bool,
    /// The sender's µs timestamp, if it sent one.
    pub t: Option<u32>,
}

/// Why a datagram could not be decoded; the whole datagram is then dropped and counted.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum SpifError {
    #[error("empty datagram")]
    Empty,
    #[error(
        "SPIF datagram of {len} bytes is not a whole number of 4-byte words; is the sender \
         AEStream's `output udp` (or jAER: then use --format jaer)?"
    )]
    PartialWord { len: usize },
    #[error(
        "SPIF datagram ends with an event whose timestamp word is missing (bit 31 clear on \
         the last word); the sender cut the datagram short"
    )]
    MissingTimestamp,
}

/// Checks a datagram's length and end, then iterates over its events.
pub fn decode(buf: &[u8]) -> Result<Events<'_>, SpifError> {
    if buf.is_empty() {
        return Err(SpifError::Empty);
    }
    if !buf.len().is_multiple_of(4) {
        return Err(SpifError::PartialWord { len: buf.len() });
    }
    // Only the last event can lack its timestamp word; find it by walking the flags.
    let words = buf.len() / 4;
    let mut i = 0;
    while i < words {
        i += if word(buf, i) & NO_TIMESTAMP_BIT != 0 {
            1
        } else {
            2
        };
    }
    if i > words {
        return Err(SpifError::MissingTimestamp);
    }
    Ok(Events { buf, word: 0 })
}

#[inline(always)]
fn word(buf: &[u8], i: usize) -> u32 {
    u32::from_le_bytes(buf[4 * i..4 * i + 4].try_into().unwrap())
}

/// The events of a checked datagram.
pub struct Events<'a> {
    buf: &'a [u8],
    word: usize,
}

impl Iterator for Events<'_> {
    type Item = SpifEvent;

    #[inline]
    fn next(&mut self) -> Option<SpifEvent> {
        if 4 * self.word >= self.buf.len() {
            return None;
        }
        let w = word(self.buf, self.word);
        let t = if w & NO_TIMESTAMP_BIT != 0 {
            self.word += 1;
            None
        } else {
            self.word += 2;
            Some(word(self.buf, self.word - 1))
        };
        Some(SpifEvent { t, ..event_of(w) })
    }
}

/// The fields of an event word (`t` left `None`: the caller reads the next word).
#[inline(always)]
pub fn event_of(w: u32) -> SpifEvent {
    SpifEvent {
        x: ((w >> X_SHIFT) & COORD_MASK) as u16,
        y: (w & COORD_MASK) as u16,
        on: w & POLARITY_BIT != 0,
        t: None,
    }
}

/// Appends the words of `ev` as AEStream writes them (for tests and load generation).
pub fn encode(ev: &SpifEvent, out: &mut Vec<u8>) {
    let w = ((ev.x as u32 & COORD_MASK) << X_SHIFT)
        | (ev.y as u32 & COORD_MASK)
        | if ev.on { POLARITY_BIT } else { 0 }
        | if ev.t.is_none() { NO_TIMESTAMP_BIT } else { 0 };
    out.extend_from_slice(&w.to_le_bytes());
    if let Some(t) = ev.t {
        out.extend_from_slice(&t.to_le_bytes());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_by_hand() {
        // A word AEStream sent for the DV test recording: x 215, ON, y 164, no timestamp.
        let d = decode(&0x80d7_80a4u32.to_le_bytes())
            .unwrap()
            .collect::<Vec<_>>();
        assert_eq!(
            d,
            vec![SpifEvent {
                x: 215,
                y: 164,
                on: true,
                t: None
            }]
        );
        // The same event with its timestamp word (bit 31 clear), then an OFF event.
        let mut buf = Vec::new();
        buf.extend_from_slice(&0x00d7_80a4u32.to_le_bytes());
        buf.extend_from_slice(&0xe0e3_99a4u32.to_le_bytes());
        buf.extend_from_slice(&0x8032_00ebu32.to_le_bytes());
        let d = decode(&buf).unwrap().collect::<Vec<_>>();
        assert_eq!(d[0].t, Some(0xe0e3_99a4));
        assert_eq!((d[1].x, d[1].y, d[1].on, d[1].t), (50, 235, false, None));
    }

    #[test]
    fn encode_decode_round_trip() {
        let evs = [
            SpifEvent {
                x: 0,
                y: 0,
                on: false,
                t: Some(u32::MAX),
            },
            SpifEvent {
                x: 32767,
                y: 32767,
                on: true,
                t: None,
            },
            SpifEvent {
                x: 345,
                y: 259,
                on: true,
                t: Some(7),
            },
        ];
        let mut buf = Vec::new();
        evs.iter().for_each(|e| encode(e, &mut buf));
        assert_eq!(decode(&buf).unwrap().collect::<Vec<_>>(), evs);
    }

    #[test]
    fn bad_datagrams_are_refused_with_a_reason() {
        assert_eq!(decode(&[]).err(), Some(SpifError::Empty));
        assert_eq!(
            decode(&[1, 2, 3]).err(),
            Some(SpifError::PartialWord { len: 3 })
        );
        // An event that announces a timestamp, then nothing.
        let e = decode(&0x00d7_80a4u32.to_le_bytes()).err().unwrap();
        assert_eq!(e, SpifError::MissingTimestamp);
        assert!(e.to_string().contains("timestamp word is missing"));
    }
}
