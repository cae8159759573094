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
//! stream itself (jAER's format can); see docs/STAGES.md, "AEStream / SPIF input".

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
    /// Polarity (bit 15): true = ON.
    pub on: bool,
    /// The sender's µs timestamp, if it sent one.
    pub t: Option<u32>,
}

/// Why a datagram could not be decoded; the whole datagram is then dropped and counted.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum SpifError {
    /// The datagram has no bytes.
    #[error("empty datagram")]
    Empty,
    /// The length is not a multiple of 4: not SPIF words (perhaps a jAER sender).
    #[error(
        "SPIF datagram of {len} bytes is not a whole number of 4-byte words; is the sender \
         AEStream's `output udp` (or jAER: then use --format jaer)?"
    )]
    PartialWord {
        /// The datagram's length in bytes.
        len: usize,
    },
    /// The last word is an event with bit 31 clear, but no timestamp word follows it.
    #[error(
        "SPIF datagram ends with an event whose timestamp word is missing (bit 31 clear on \
         the last word); the sender cut the datagram short"
    )]
    MissingTimestamp,
}

/// The fields of an event word (`t` left `None`: when bit 31 is clear the caller reads
/// the next word). The datagram loop is [`crate::decode::decode_spif`], in one pass.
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

    fn word(bytes: &[u8]) -> u32 {
        u32::from_le_bytes(bytes.try_into().unwrap())
    }

    #[test]
    fn words_by_hand() {
        // A word AEStream sent for the DV test recording: x 215, ON, y 164, no timestamp.
        let w = 0x80d7_80a4;
        assert_ne!(w & NO_TIMESTAMP_BIT, 0);
        let e = event_of(w);
        assert_eq!((e.x, e.y, e.on, e.t), (215, 164, true, None));
        // An OFF event.
        let e = event_of(0x8032_00eb);
        assert_eq!((e.x, e.y, e.on), (50, 235, false));
    }

    #[test]
    fn encode_writes_what_event_of_reads() {
        for ev in [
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
        ] {
            let mut buf = Vec::new();
            encode(&ev, &mut buf);
            let w = word(&buf[..4]);
            assert_eq!(buf.len(), if ev.t.is_some() { 8 } else { 4 });
            assert_eq!(w & NO_TIMESTAMP_BIT == 0, ev.t.is_some());
            let t = ev.t.map(|_| word(&buf[4..8]));
            assert_eq!(SpifEvent { t, ..event_of(w) }, ev);
        }
    }
}
