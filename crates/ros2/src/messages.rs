//! The messages evgest publishes, as serde structs in the field order of their ROS
//! definitions, and their encoding: CDR (XCDR1) little-endian behind the 4-byte
//! encapsulation header `00 01 00 00`, as Fast-CDR writes it for rmw_zenoh; alignment counts
//! from the byte after the header. The serialisation itself is the `cdr-encoding` crate's.

use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds since the clock's 0 (for wall-clock times, the UNIX epoch); may be
    /// negative.
    pub sec: i32,
    /// Nanoseconds added to `sec`, in `[0, 1e9)`.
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
    /// The time the data belongs to.
    pub stamp: Time,
    /// The coordinate frame the data is associated with (a TF frame name).
    pub frame_id: String,
}

/// `vision_msgs/msg/ObjectHypothesis`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ObjectHypothesis {
    /// The class's ID (evgest puts the class name).
    pub class_id: String,
    /// The class's probability or confidence, by convention in `[0, 1]`.
    pub score: f64,
}

/// `vision_msgs/msg/Classification`: one hypothesis per class.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Classification {
    /// The time stamp and frame of the data classified.
    pub header: Header,
    /// Class probabilities; ROS allows a subset of the classes, evgest gives every class
    /// in the model's order.
    pub results: Vec<ObjectHypothesis>,
}

/// `dvs_msgs/msg/Event`: image coordinates, sensor time, polarity (true = ON).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct DvsEvent {
    /// Pixel column, 0 at the left.
    pub x: u16,
    /// Pixel row, 0 at the top.
    pub y: u16,
    /// When the event happened.
    pub ts: Time,
    /// `true` = ON (brightness went up), `false` = OFF.
    pub polarity: bool,
}

/// `dvs_msgs/msg/EventArray`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EventArray {
    /// The time stamp and the camera's frame.
    pub header: Header,
    /// Image height, pixels.
    pub height: u32,
    /// Image width, pixels.
    pub width: u32,
    /// The batch's events, each with its own time.
    pub events: Vec<DvsEvent>,
}

/// `event_camera_msgs/msg/EventPacket`: events packed in `encoding` (`evt3`, `mono`,
/// `libcaer`, `libcaer_cmp`). Encoded by hand ([`EventPacket::encode`],
/// [`EventPacket::decode`]), so the packed bytes are copied once, not one by one.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EventPacket {
    /// The time stamp and the camera's frame.
    pub header: Header,
    /// Image height (rows), pixels.
    pub height: u32,
    /// Image width (columns), pixels.
    pub width: u32,
    /// The packet's sequence number, to detect lost packets.
    pub seq: u64,
    /// The time, ns, that the events' decoded times are added to; how depends on
    /// `encoding` (`evt3` does not use it).
    pub time_base: u64,
    /// The encoding scheme of `events`.
    pub encoding: String,
    /// The packed data is big-endian (the sender machine's order).
    pub is_bigendian: bool,
    /// The packed events, in `encoding`.
    pub events: Vec<u8>,
}

/// The largest packet [`EventPacket::decode`] takes (a metavision_driver packet holds a
/// few hundred kilobytes; 64 MiB is far beyond any).
pub const MAX_EVENT_PACKET_BYTES: usize = 64 << 20;

/// Little-endian plain CDR written with alignment counted from the body's start.
struct CdrWriter(Vec<u8>);

impl CdrWriter {
    fn align(&mut self, n: usize) {
        let body = self.0.len() - CDR_LE.len();
        self.0.resize(self.0.len() + (n - body % n) % n, 0);
    }
    fn u32(&mut self, v: u32) {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.align(8);
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.0.extend_from_slice(s.as_bytes());
        self.0.push(0);
    }
}

/// The reverse, every read checked against the bytes there are.
struct CdrReader<'a> {
    body: &'a [u8],
    pos: usize,
}

impl<'a> CdrReader<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], CdrError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.body.len());
        let end = end.ok_or_else(|| {
            CdrError::Decode(format!(
                "{what}: needs {n} bytes at {}, the message has {}",
                self.pos,
                self.body.len()
            ))
        })?;
        let bytes = &self.body[self.pos..end];
        self.pos = end;
        Ok(bytes)
    }
    fn align(&mut self, n: usize) {
        self.pos += (n - self.pos % n) % n;
    }
    fn u32(&mut self, what: &str) -> Result<u32, CdrError> {
        self.align(4);
        Ok(u32::from_le_bytes(self.take(4, what)?.try_into().unwrap()))
    }
    fn i32(&mut self, what: &str) -> Result<i32, CdrError> {
        Ok(self.u32(what)? as i32)
    }
    fn u64(&mut self, what: &str) -> Result<u64, CdrError> {
        self.align(8);
        Ok(u64::from_le_bytes(self.take(8, what)?.try_into().unwrap()))
    }
    fn string(&mut self, what: &str) -> Result<String, CdrError> {
        let n = self.u32(what)? as usize;
        let bytes = self.take(n, what)?;
        let text = bytes.strip_suffix(&[0]).unwrap_or(bytes);
        String::from_utf8(text.to_vec()).map_err(|_| CdrError::Decode(format!("{what}: not UTF-8")))
    }
}

impl EventPacket {
    /// Header + CDR body, as rmw_zenoh sends it.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter(Vec::with_capacity(
            64 + self.encoding.len() + self.events.len(),
        ));
        w.0.extend_from_slice(&CDR_LE);
        w.u32(self.header.stamp.sec as u32);
        w.u32(self.header.stamp.nanosec);
        w.string(&self.header.frame_id);
        w.u32(self.height);
        w.u32(self.width);
        w.u64(self.seq);
        w.u64(self.time_base);
        w.string(&self.encoding);
        w.0.push(self.is_bigendian as u8);
        w.u32(self.events.len() as u32);
        w.0.extend_from_slice(&self.events);
        w.0
    }

    /// Reads one (untrusted: every length checked, at most [`MAX_EVENT_PACKET_BYTES`]).
    pub fn decode(bytes: &[u8]) -> Result<EventPacket, CdrError> {
        let (packet, events) = EventPacket::decode_borrowed(bytes)?;
        Ok(EventPacket {
            events: events.to_vec(),
            ..packet
        })
    }

    /// Reads one as [`EventPacket::decode`] does, but lends its packed events from `bytes`
    /// rather than copying them (the returned packet's `events` is empty): a live
    /// subscriber's way, where a copy of megabytes a packet is most of what it costs.
    pub fn decode_borrowed(bytes: &[u8]) -> Result<(EventPacket, &[u8]), CdrError> {
        if bytes.len() < 4 || bytes[..4] != CDR_LE {
            return Err(CdrError::Encapsulation(
                bytes[..bytes.len().min(4)].to_vec(),
            ));
        }
        if bytes.len() > MAX_EVENT_PACKET_BYTES {
            return Err(CdrError::Decode(format!(
                "{} bytes: larger than an event packet can be ({MAX_EVENT_PACKET_BYTES})",
                bytes.len()
            )));
        }
        let mut r = CdrReader {
            body: &bytes[4..],
            pos: 0,
        };
        let header = Header {
            stamp: Time {
                sec: r.i32("header.stamp.sec")?,
                nanosec: r.u32("header.stamp.nanosec")?,
            },
            frame_id: r.string("header.frame_id")?,
        };
        let height = r.u32("height")?;
        let width = r.u32("width")?;
        let seq = r.u64("seq")?;
        let time_base = r.u64("time_base")?;
        let encoding = r.string("encoding")?;
        let is_bigendian = r.take(1, "is_bigendian")?[0] != 0;
        let n = r.u32("events")? as usize;
        let events = r.take(n, "events")?;
        let packet = EventPacket {
            header,
            height,
            width,
            seq,
            time_base,
            encoding,
            is_bigendian,
            events: Vec::new(),
        };
        Ok((packet, events))
    }
}

/// `std_msgs/msg/String`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StringMsg {
    /// The text (in the bridge's messages, one JSON payload).
    pub data: String,
}

/// The encapsulation header of little-endian plain CDR.
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// A message that could not be encoded or decoded, with the reason.
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    /// The serialiser refused the message; its reason.
    #[error("CDR encoding failed: {0}")]
    Encode(String),
    /// The bytes do not start with [`CDR_LE`]: their first bytes (up to 4).
    #[error("not little-endian plain CDR (encapsulation {0:02x?}, want 00 01 00 00)")]
    Encapsulation(Vec<u8>),
    /// The body is not the message (too short, a string not UTF-8, a packet too large);
    /// the reason.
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
    /// The same message through serde and the `cdr-encoding` crate, as a reference.
    #[derive(serde::Serialize)]
    struct SerdePacket {
        header: super::Header,
        height: u32,
        width: u32,
        seq: u64,
        time_base: u64,
        encoding: String,
        is_bigendian: bool,
        events: Vec<u8>,
    }

    #[test]
    fn event_packets_encode_as_cdr_encoding_does_and_decode_back() {
        for (frame_id, encoding, n) in [
            ("", "evt3", 0),
            ("cam", "mono", 5),
            ("event_camera", "evt3", 1001),
        ] {
            let p = super::EventPacket {
                header: super::Header {
                    stamp: super::Time {
                        sec: -3,
                        nanosec: 7,
                    },
                    frame_id: frame_id.into(),
                },
                height: 720,
                width: 1280,
                seq: u64::MAX - 1,
                time_base: 123_456_789,
                encoding: encoding.into(),
                is_bigendian: false,
                events: (0..n).map(|i| i as u8).collect(),
            };
            let reference = super::encode(&SerdePacket {
                header: p.header.clone(),
                height: p.height,
                width: p.width,
                seq: p.seq,
                time_base: p.time_base,
                encoding: p.encoding.clone(),
                is_bigendian: p.is_bigendian,
                events: p.events.clone(),
            })
            .unwrap();
            assert_eq!(p.encode(), reference, "{frame_id} {encoding} {n}");
            assert_eq!(super::EventPacket::decode(&reference).unwrap(), p);
            for cut in 0..reference.len() {
                assert!(
                    super::EventPacket::decode(&reference[..cut]).is_err(),
                    "cut at {cut}"
                );
            }
        }
    }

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
