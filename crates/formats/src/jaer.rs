//! The jAER UDP datagram codec (jAER's `AEUnicastOutput` / `AEUnicastInput`).
//!
//! A datagram is an optional big-endian `int32` sequence number (the first datagram is 1),
//! then events of 8 bytes: an `int32` raw address and an `int32` timestamp in µs. jAER's
//! options change the layout: the sequence number can be off, the timestamp can come first,
//! and "swap bytes" makes every word little-endian. [`DatagramFormat`] holds those options.

use thiserror::Error;

/// The jAER default UDP port.
pub const DEFAULT_PORT: u16 = 8991;
/// The largest datagram jAER sends: 63 000 bytes.
pub const MAX_DATAGRAM_BYTES: usize = 63_000;
/// Bytes per event: address + timestamp.
pub const EVENT_BYTES: usize = 8;
/// The most events that fit a datagram with its sequence number: 7874.
pub const MAX_EVENTS_PER_DATAGRAM: usize = (MAX_DATAGRAM_BYTES - 4) / EVENT_BYTES;

/// jAER's unicast options that change the bytes on the wire.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DatagramFormat {
    /// A 4-byte sequence number starts each datagram (jAER's default: on).
    pub sequence_number: bool,
    /// Address before timestamp (jAER's default); false = timestamp first.
    pub address_first: bool,
    /// Little-endian words ("swap bytes"); jAER's default is big-endian.
    pub swap_bytes: bool,
}

impl Default for DatagramFormat {
    fn default() -> Self {
        DatagramFormat {
            sequence_number: true,
            address_first: true,
            swap_bytes: false,
        }
    }
}

/// Why a datagram could not be decoded. The whole datagram is then dropped and counted.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum DatagramError {
    /// The datagram has no bytes.
    #[error("empty datagram")]
    Empty,
    /// The format expects a sequence number, but the datagram is shorter than 4 bytes.
    #[error("datagram of {len} bytes is too short for its 4-byte sequence number")]
    NoSequenceNumber {
        /// The datagram's length in bytes (1–3).
        len: usize,
    },
    /// Larger than [`MAX_DATAGRAM_BYTES`]: jAER never sends such a datagram.
    #[error(
        "datagram of {len} bytes is larger than jAER ever sends ({MAX_DATAGRAM_BYTES} bytes); \
         it is not from jAER's AEUnicastOutput"
    )]
    Oversize {
        /// The datagram's length in bytes.
        len: usize,
    },
    /// The bytes after the sequence number (if any) are not a whole number of 8-byte
    /// events: usually the sender's jAER format options differ from the receiver's.
    #[error(
        "datagram of {len} bytes is not a whole number of 8-byte events after the header \
         ({trailing} bytes left over); check the sender's jAER format options"
    )]
    PartialEvent {
        /// The datagram's length in bytes.
        len: usize,
        /// The bytes left over after the whole events (1–7).
        trailing: usize,
    },
}

/// A decoded datagram: its sequence number and its event words, still raw.
#[derive(Debug, Clone, Copy)]
pub struct Datagram<'a> {
    /// The sequence number, or `None` when the format sends none.
    pub sequence: Option<u32>,
    body: &'a [u8],
    format: DatagramFormat,
}

impl DatagramFormat {
    fn word(self, b: &[u8]) -> u32 {
        let b = [b[0], b[1], b[2], b[3]];
        if self.swap_bytes {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        }
    }

    fn put(self, w: u32, out: &mut Vec<u8>) {
        if self.swap_bytes {
            out.extend_from_slice(&w.to_le_bytes())
        } else {
            out.extend_from_slice(&w.to_be_bytes())
        }
    }

    fn header_len(self) -> usize {
        if self.sequence_number { 4 } else { 0 }
    }

    /// Splits a datagram into sequence number and event words.
    pub fn decode(self, buf: &[u8]) -> Result<Datagram<'_>, DatagramError> {
        if buf.is_empty() {
            return Err(DatagramError::Empty);
        }
        if buf.len() > MAX_DATAGRAM_BYTES {
            return Err(DatagramError::Oversize { len: buf.len() });
        }
        let header = self.header_len();
        if buf.len() < header {
            return Err(DatagramError::NoSequenceNumber { len: buf.len() });
        }
        let body = &buf[header..];
        let trailing = body.len() % EVENT_BYTES;
        if trailing != 0 {
            return Err(DatagramError::PartialEvent {
                len: buf.len(),
                trailing,
            });
        }
        let sequence = self.sequence_number.then(|| self.word(&buf[..4]));
        Ok(Datagram {
            sequence,
            body,
            format: self,
        })
    }

    /// Writes one datagram: `events` are `(address, timestamp)` pairs; at most
    /// [`MAX_EVENTS_PER_DATAGRAM`] of them fit in what jAER sends.
    pub fn encode(self, sequence: u32, events: &[(u32, i32)], out: &mut Vec<u8>) {
        out.clear();
        if self.sequence_number {
            self.put(sequence, out);
        }
        for &(addr, ts) in events {
            let (a, b) = if self.address_first {
                (addr, ts as u32)
            } else {
                (ts as u32, addr)
            };
            self.put(a, out);
            self.put(b, out);
        }
    }
}

impl<'a> Datagram<'a> {
    /// Number of events in the datagram.
    pub fn len(&self) -> usize {
        self.body.len() / EVENT_BYTES
    }

    /// True when the datagram holds no events (a header alone is legal).
    pub fn is_empty(&self) -> bool {
        self.body.is_empty()
    }

    /// The events' bytes (after the sequence number), whole events only.
    pub fn body(&self) -> &'a [u8] {
        self.body
    }

    /// How the words are laid out.
    pub fn format(&self) -> DatagramFormat {
        self.format
    }

    /// The `(address, timestamp)` pairs in order; timestamps in µs.
    pub fn events(&self) -> impl Iterator<Item = (u32, i32)> + 'a {
        let f = self.format;
        self.body.chunks_exact(EVENT_BYTES).map(move |c| {
            let (a, b) = (f.word(&c[..4]), f.word(&c[4..]));
            if f.address_first {
                (a, b as i32)
            } else {
                (b, a as i32)
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decodes_a_hand_written_datagram() {
        // seq 1, then address 0x00401800, timestamp 1000, big-endian.
        let bytes = [0, 0, 0, 1, 0x00, 0x40, 0x18, 0x00, 0, 0, 0x03, 0xE8];
        let d = DatagramFormat::default().decode(&bytes).unwrap();
        assert_eq!(d.sequence, Some(1));
        assert_eq!(d.events().collect::<Vec<_>>(), vec![(0x0040_1800, 1000)]);
    }

    #[test]
    fn round_trip_every_format() {
        let events = vec![
            (0x1234_5678u32, -5i32),
            (0, 0),
            (u32::MAX, i32::MAX),
            (42, i32::MIN),
        ];
        for sequence_number in [true, false] {
            for address_first in [true, false] {
                for swap_bytes in [true, false] {
                    let f = DatagramFormat {
                        sequence_number,
                        address_first,
                        swap_bytes,
                    };
                    let mut buf = Vec::new();
                    f.encode(77, &events, &mut buf);
                    assert_eq!(buf.len(), f.header_len() + 8 * events.len());
                    let d = f.decode(&buf).unwrap();
                    assert_eq!(d.sequence, sequence_number.then_some(77));
                    assert_eq!(d.events().collect::<Vec<_>>(), events, "{f:?}");
                }
            }
        }
    }

    #[test]
    fn swap_bytes_is_little_endian() {
        let f = DatagramFormat {
            swap_bytes: true,
            ..Default::default()
        };
        let mut buf = Vec::new();
        f.encode(1, &[(2, 3)], &mut buf);
        assert_eq!(buf, [1, 0, 0, 0, 2, 0, 0, 0, 3, 0, 0, 0]);
    }

    #[test]
    fn malformed_datagrams_are_errors() {
        let f = DatagramFormat::default();
        assert_eq!(f.decode(&[]).unwrap_err(), DatagramError::Empty);
        assert_eq!(
            f.decode(&[0, 1]).unwrap_err(),
            DatagramError::NoSequenceNumber { len: 2 }
        );
        let err = f.decode(&[0, 0, 0, 1, 9, 9, 9]).unwrap_err();
        assert_eq!(
            err,
            DatagramError::PartialEvent {
                len: 7,
                trailing: 3
            }
        );
        assert!(err.to_string().contains("jAER format options"));
        // A header alone is a legal, empty datagram.
        assert!(f.decode(&[0, 0, 0, 2]).unwrap().is_empty());
        // The largest is 63 000 bytes; 7875 events (63 004 bytes) are not jAER's.
        let mut full = Vec::new();
        f.encode(3, &vec![(0, 0); MAX_EVENTS_PER_DATAGRAM], &mut full);
        assert_eq!(f.decode(&full).unwrap().len(), MAX_EVENTS_PER_DATAGRAM);
        f.encode(3, &vec![(0, 0); MAX_EVENTS_PER_DATAGRAM + 1], &mut full);
        assert_eq!(
            f.decode(&full).unwrap_err(),
            DatagramError::Oversize { len: 63_004 }
        );
    }

    #[test]
    fn max_events_fill_63000_bytes() {
        assert_eq!(MAX_EVENTS_PER_DATAGRAM, 7874);
        const { assert!(4 + MAX_EVENTS_PER_DATAGRAM * 8 <= MAX_DATAGRAM_BYTES) };
    }
}
