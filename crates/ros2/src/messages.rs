//! The messages evgest publishes, as serde structs in the field order of their ROS
//! definitions, and their encoding: CDR (XCDR1) little-endian behind the 4-byte
//! encapsulation header `00 01 00 00`, as Fast-CDR writes it for rmw_zenoh; alignment counts
//! from the byte after the header. The serialisation itself is the `cdr-encoding` crate's.

use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// From nanoseconds (UNIX time, or any clock that starts at 0); negative times are
    /// floored to whole seconds with a positive nanosecond part, as ROS keeps them.
    pub fn from_ns(ns: i64) -> Time {
        Time {
            sec: ns
                .div_euclid(1_000_000_000)
                .clamp(i32::MIN as i64, i32::MAX as i64) as i32,
            nanosec: ns.rem_euclid(1_000_000_000) as u32,
        }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `vision_msgs/msg/ObjectHypothesis`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ObjectHypothesis {
    pub class_id: String,
    pub score: f64,
}

/// `vision_msgs/msg/Classification`: one hypothesis per class.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Classification {
    pub header: Header,
    pub results: Vec<ObjectHypothesis>,
}

/// `dvs_msgs/msg/Event`: image coordinates, sensor time, polarity (true = ON).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct DvsEvent {
    pub x: u16,
    pub y: u16,
    pub ts: Time,
    pub polarity: bool,
}

/// `dvs_msgs/msg/EventArray`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EventArray {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub events: Vec<DvsEvent>,
}

/// `std_msgs/msg/String`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StringMsg {
    pub data: String,
}

/// The encapsulation header of little-endian plain CDR.
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// A message that could not be encoded or decoded, with the reason.
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    #[error("CDR encoding failed: {0}")]
    Encode(String),
    #[error("not little-endian plain CDR (encapsulation {0:02x?}, want 00 01 00 00)")]
    Encapsulation(Vec<u8>),
    #[error("CDR decoding failed: {0}")]
    Decode(String),
}

/// Header + CDR body.
pub fn encode<T: Serialize>(msg: &T) -> Result<Vec<u8>, CdrError> {
    let body = cdr_encoding::to_vec::<T, byteorder::LittleEndian>(msg)
        .map_err(|e| CdrError::Encode(e.to_string()))?;
    let mut out = Vec::with_capacity(4 + body.len());
    out.extend_from_slice(&CDR_LE);
    out.extend_from_slice(&body);
    Ok(out)
}

/// The reverse of [`encode`] (for recordings and tests).
pub fn decode<T: for<'de> Deserialize<'de>>(bytes: &[u8]) -> Result<T, CdrError> {
    if bytes.len() < 4 || bytes[..4] != CDR_LE {
        return Err(CdrError::Encapsulation(
            bytes[..bytes.len().min(4)].to_vec(),
        ));
    }
    cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(&bytes[4..])
        .map(|(v, _)| v)
        .map_err(|e| CdrError::Decode(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_classification_is_laid_out_as_fast_cdr_lays_it_out() {
        let c = Classification {
            header: Header {
                stamp: Time { sec: 1, nanosec: 2 },
                frame_id: "cam".into(),
            },
            results: vec![ObjectHypothesis {
                class_id: "cat".into(),
                score: 0.5,
            }],
        };
        let b = encode(&c).unwrap();
        #[rustfmt::skip]
        let want = [
            0, 1, 0, 0,
            1, 0, 0, 0,  2, 0, 0, 0,
            4, 0, 0, 0, b'c', b'a', b'm', 0,
            1, 0, 0, 0,
            4, 0, 0, 0, b'c', b'a', b't', 0,
            0, 0, 0, 0, // pads the f64 to 8 bytes after the header
            0, 0, 0, 0, 0, 0, 0xe0, 0x3f,
        ];
        assert_eq!(b, want);
        assert_eq!(decode::<Classification>(&b).unwrap(), c);
        assert!(matches!(
            decode::<Classification>(&[0, 0, 0, 0]),
            Err(CdrError::Encapsulation(_))
        ));
    }

    #[test]
    fn an_event_array_round_trips_with_16_bytes_an_event() {
        let a = EventArray {
            header: Header::default(),
            height: 180,
            width: 240,
            events: vec![
                DvsEvent {
                    x: 1,
                    y: 2,
                    ts: Time::from_ns(5_000),
                    polarity: true,
                },
                DvsEvent {
                    x: 239,
                    y: 179,
                    ts: Time::from_ns(6_000),
                    polarity: false,
                },
            ],
        };
        let b = encode(&a).unwrap();
        assert_eq!(decode::<EventArray>(&b).unwrap(), a);
        let one = encode(&EventArray {
            events: vec![a.events[0]],
            ..a.clone()
        })
        .unwrap();
        assert_eq!(b.len() - one.len(), 16);
    }

    #[test]
    fn times_keep_a_positive_nanosecond_part() {
        assert_eq!(
            Time::from_ns(1_500_000_000),
            Time {
                sec: 1,
                nanosec: 500_000_000
            }
        );
        assert_eq!(
            Time::from_ns(-1),
            Time {
                sec: -1,
                nanosec: 999_999_999
            }
        );
    }
}
