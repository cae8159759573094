//! Events from an MCAP recording: the `event_camera_msgs/msg/EventPacket` messages (CDR,
//! `ros2msg` schema; any encoding [`crate::event_packet`] reads) of its event channel, as
//! `evgest-monitor --record FILE.mcap --record-events` writes them (topic `/evgest/events`,
//! `mono` packets) and as `ros2 bag record -s mcap` keeps what libcaer_driver and
//! metavision_driver publish; or the `dvs_msgs/msg/EventArray` messages of older evgest
//! recordings and of the ROS 1 driver (rpg_dvs_ros). The events are in image coordinates, so each
//! goes back to raw address fields through [`Sensor::to_raw`]; the sensor the arrays name must
//! be the one given, and a recording holds at most [`crate::aedat4::MAX_EVENTS`] events.
//! Other channels are ignored; with several event channels, `/evgest/events`
//! is read, else the only one. Compressed chunks are refused with the way out.

use crate::event::Event;
use crate::event_packet::{Encoding, PacketDecoder};
use crate::recording::{RawEvent, Recording, RecordingError};
use crate::sensor::Sensor;
use evgest_ros2::messages::{EventArray, EventPacket, decode};
use evgest_ros2::types::{DVS_EVENT_ARRAY, EVENT_PACKET};
use std::collections::HashMap;
use std::path::Path;

/// The topic evgest records events on.
pub const EVENTS_TOPIC: &str = "/evgest/events";

/// The event message a channel carries, if it carries one.
#[derive(Clone, Copy, PartialEq, Eq)]
enum EventMessage {
    Packet,
    Array,
}

fn event_channel(c: &mcap::Channel) -> Option<EventMessage> {
    let s = c.schema.as_ref().filter(|s| s.encoding == "ros2msg")?;
    if c.message_encoding != "cdr" {
        return None;
    }
    if s.name == EVENT_PACKET.name {
        Some(EventMessage::Packet)
    } else if s.name == DVS_EVENT_ARRAY.name {
        Some(EventMessage::Array)
    } else {
        None
    }
}

/// One message's events (image coordinates) and the sensor size it names.
struct Batch {
    topic: String,
    width: u32,
    height: u32,
    events: Vec<Event>,
}

/// Reads the events of an MCAP file.
pub fn read(path: &Path, sensor: Sensor) -> Result<Recording, RecordingError> {
    let bytes = std::fs::read(path).map_err(|source| RecordingError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    read_bytes(&bytes, path, sensor)
}

/// [`read`] on the file's bytes (`path` names it in errors).
pub fn read_bytes(bytes: &[u8], path: &Path, sensor: Sensor) -> Result<Recording, RecordingError> {
    let bad = |msg: String| RecordingError::format(path, msg);
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(bad("not an MCAP file (no MCAP magic at the start)".into()));
    }
    check_lengths(bytes).map_err(|e| bad(format!("not a valid MCAP file: {e}")))?;
    let stream =
        mcap::MessageStream::new(bytes).map_err(|e| bad(format!("not an MCAP file ({e})")))?;
    let mut topics: Vec<String> = Vec::new();
    let mut batches: Vec<Batch> = Vec::new();
    let mut decoders: HashMap<String, PacketDecoder> = HashMap::new();
    let mut held = 0usize;
    for (i, m) in stream.enumerate() {
        let m = m.map_err(|e| {
            let hint = if e.to_string().contains("ompression") {
                "; evgest reads uncompressed MCAP: `mcap convert --compression none IN OUT` \
                 (the mcap CLI) writes one"
            } else {
                ""
            };
            bad(format!("MCAP record {i} cannot be read ({e}){hint}"))
        })?;
        let Some(kind) = event_channel(&m.channel) else {
            continue;
        };
        let topic = m.channel.topic.clone();
        if !topics.contains(&topic) {
            topics.push(topic.clone());
        }
        let batch = match kind {
            EventMessage::Array => {
                let a = decode::<EventArray>(&m.data).map_err(|e| {
                    bad(format!(
                        "message {i} on {topic} is not a dvs_msgs/msg/EventArray ({e})"
                    ))
                })?;
                let events = a
                    .events
                    .iter()
                    .map(|e| {
                        let t = e.ts.sec as i64 * 1_000_000 + (e.ts.nanosec / 1000) as i64;
                        Event::new(t, e.x, e.y, e.polarity)
                    })
                    .collect();
                Batch {
                    topic,
                    width: a.width,
                    height: a.height,
                    events,
                }
            }
            EventMessage::Packet => {
                let p = EventPacket::decode(&m.data).map_err(|e| {
                    bad(format!(
                        "message {i} on {topic} is not an EventPacket ({e})"
                    ))
                })?;
                let encoding = Encoding::from_name(&p.encoding).ok_or_else(|| {
                    bad(format!(
                        "message {i} on {topic} has encoding '{}'; evgest reads evt3, mono, \
                         libcaer and libcaer_cmp",
                        p.encoding
                    ))
                })?;
                let packet_sensor = u16::try_from(p.width)
                    .ok()
                    .zip(u16::try_from(p.height).ok())
                    .and_then(|(w, h)| Sensor::of_size(w, h).ok())
                    .ok_or_else(|| {
                        bad(format!(
                            "message {i} on {topic} names a {}×{} sensor",
                            p.width, p.height
                        ))
                    })?;
                let decoder = decoders
                    .entry(topic.clone())
                    .or_insert_with(|| PacketDecoder::new(encoding, packet_sensor));
                if decoder.encoding() != encoding || decoder.sensor() != packet_sensor {
                    *decoder = PacketDecoder::new(encoding, packet_sensor);
                }
                let mut events = Vec::new();
                decoder.decode(p.time_base, &p.events, &mut events);
                Batch {
                    topic,
                    width: p.width,
                    height: p.height,
                    events,
                }
            }
        };
        held += batch.events.len();
        if held > crate::aedat4::MAX_EVENTS {
            return Err(bad(format!(
                "more than {} events; split the recording (`mcap filter --start/--end`)",
                crate::aedat4::MAX_EVENTS
            )));
        }
        batches.push(batch);
    }
    let topic = match topics.as_slice() {
        [] => {
            return Err(bad(
                "no event channel (event_camera_msgs/msg/EventPacket or dvs_msgs/msg/EventArray, \
                 CDR); record one with evgest-monitor --record FILE.mcap --record-events"
                    .to_string(),
            ));
        }
        [only] => only.clone(),
        several if several.iter().any(|t| t == EVENTS_TOPIC) => EVENTS_TOPIC.to_string(),
        several => {
            return Err(bad(format!(
                "several event channels ({}) and none is {EVENTS_TOPIC}; keep one with \
                 `mcap filter -y TOPIC`",
                several.join(", ")
            )));
        }
    };
    let mut events = Vec::new();
    for b in batches.iter().filter(|b| b.topic == topic) {
        if (b.width, b.height) != (sensor.width() as u32, sensor.height() as u32) {
            return Err(bad(format!(
                "{} holds a {}×{} sensor's events, not the {}'s {}×{}; pass the right --sensor",
                b.topic,
                b.width,
                b.height,
                sensor,
                sensor.width(),
                sensor.height()
            )));
        }
        for e in &b.events {
            if e.x >= sensor.width() || e.y >= sensor.height() {
                return Err(bad(format!(
                    "an event at x={} y={} lies outside the {}'s pixels",
                    e.x, e.y, sensor
                )));
            }
            let (raw_x, raw_y) = sensor.to_raw(e.x, e.y);
            events.push(RawEvent {
                t: e.t,
                raw_x,
                raw_y,
                on: e.on != 0,
            });
        }
    }
    Ok(Recording {
        sensor,
        events,
        source: path.to_path_buf(),
        skipped_words: 0,
    })
}

/// A reader of little-endian fields that never reads past its bytes.
struct Fields<'a>(&'a [u8]);

impl<'a> Fields<'a> {
    fn take(&mut self, n: u64, what: &str) -> Result<&'a [u8], String> {
        if n > self.0.len() as u64 {
            return Err(format!(
                "{what} claims {n} bytes where {} are left",
                self.0.len()
            ));
        }
        let (head, rest) = self.0.split_at(n as usize);
        self.0 = rest;
        Ok(head)
    }
    fn u32(&mut self, what: &str) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.take(4, what)?.try_into().unwrap()))
    }
    fn u64(&mut self, what: &str) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8, what)?.try_into().unwrap()))
    }
    fn skip(&mut self, n: u64, what: &str) -> Result<(), String> {
        self.take(n, what).map(|_| ())
    }
    fn string(&mut self, what: &str) -> Result<&'a [u8], String> {
        let n = self.u32(what)?;
        self.take(n as u64, what)
    }
    /// A map or array of fixed-size entries, read as the `mcap` crate reads it: entries
    /// until the declared byte length is reached or passed (a length that is not a multiple
    /// of the entry's size reads one entry more).
    fn entries(&mut self, entry: u64, what: &str) -> Result<(), String> {
        let n = self.u32(what)? as u64;
        self.skip(n.div_ceil(entry) * entry, what)
    }
    /// A map of strings, read the same way.
    fn string_map(&mut self, what: &str) -> Result<(), String> {
        let n = self.u32(what)? as usize;
        let start = self.0.len();
        while start - self.0.len() < n {
            self.string(what)?;
            self.string(what)?;
        }
        Ok(())
    }
}

/// Checks every length an MCAP record declares (strings, maps, data) against the bytes
/// there are, before the `mcap` crate parses them: it reserves a string's declared length
/// first, so one hostile length field would ask for up to 4 GiB (found by fuzzing). Walks
/// the records, and the records inside uncompressed chunks.
fn check_lengths(bytes: &[u8]) -> Result<(), String> {
    let body = bytes.get(mcap::MAGIC.len()..).unwrap_or_default();
    check_records(body, 0)
}

fn check_records(bytes: &[u8], depth: u32) -> Result<(), String> {
    let mut r = Fields(bytes);
    while r.0.len() >= 9 {
        let op = r.take(1, "a record's opcode")?[0];
        let len = r.u64("a record")?;
        let mut f = Fields(r.take(len, &format!("record 0x{op:02x}"))?);
        let what = &format!("a field of record 0x{op:02x}");
        match op {
            0x01 => {
                f.string(what)?;
                f.string(what)?;
            }
            0x03 => {
                f.skip(2, what)?;
                f.string(what)?;
                f.string(what)?;
                f.string(what)?;
            }
            0x04 => {
                f.skip(4, what)?;
                f.string(what)?;
                f.string(what)?;
                f.string_map(what)?;
            }
            0x06 => {
                f.skip(16, what)?;
                let uncompressed = f.u64(what)?;
                f.skip(4, what)?;
                let compression = f.string(what)?;
                let n = f.u64(what)?;
                let records = f.take(n, what)?;
                if compression.is_empty() {
                    // The reader takes an uncompressed chunk's records by its uncompressed
                    // size; both sizes must agree for this walk to see what it reads.
                    if uncompressed != n {
                        return Err(format!(
                            "an uncompressed chunk holds {n} bytes of records but declares \
                             {uncompressed}"
                        ));
                    }
                    if depth == 0 {
                        check_records(records, depth + 1)?;
                    }
                }
            }
            0x07 => {
                f.skip(2, what)?;
                f.entries(16, what)?;
            }
            0x08 => {
                f.skip(32, what)?;
                f.entries(10, what)?;
                f.skip(8, what)?;
                f.string(what)?;
            }
            0x09 => {
                f.skip(16, what)?;
                f.string(what)?;
                f.string(what)?;
                let n = f.u64(what)?;
                f.skip(n, what)?;
            }
            0x0A => {
                f.skip(40, what)?;
                f.string(what)?;
                f.string(what)?;
            }
            0x0B => {
                // Counts (u64, u16, 4 × u32) and the message time range (2 × u64).
                f.skip(42, what)?;
                f.entries(10, what)?;
            }
            0x0C => {
                f.string(what)?;
                f.string_map(what)?;
            }
            0x0D => {
                f.skip(16, what)?;
                f.string(what)?;
            }
            // The rest (footer, message, data end, ...) hold no lengths of their own; a footer
            // is not trusted to be the end (the reader would go on past a false one).
            _ => {}
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use evgest_ros2::messages::{DvsEvent, Header, Time, encode};
    use std::collections::BTreeMap;

    /// An MCAP file with one event channel of `schema`'s messages (already CDR) and an
    /// unrelated JSON channel beside it, written by the mcap crate.
    fn mcap_file(schema: &evgest_ros2::types::MessageType, messages: &[Vec<u8>]) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        {
            let mut w = mcap::WriteOptions::new()
                .compression(None)
                .create(&mut out)
                .unwrap();
            let schema = w
                .add_schema(
                    schema.name,
                    "ros2msg",
                    schema.ros2msg_definition().as_bytes(),
                )
                .unwrap();
            let events = w
                .add_channel(schema, EVENTS_TOPIC, "cdr", &BTreeMap::new())
                .unwrap();
            let other = w
                .add_channel(0, "/other", "json", &BTreeMap::new())
                .unwrap();
            for (i, m) in messages.iter().enumerate() {
                let header = mcap::records::MessageHeader {
                    channel_id: events,
                    sequence: i as u32,
                    log_time: i as u64,
                    publish_time: i as u64,
                };
                w.write_to_known_channel(&header, m).unwrap();
                let header = mcap::records::MessageHeader {
                    channel_id: other,
                    ..header
                };
                w.write_to_known_channel(&header, b"{}").unwrap();
            }
            w.finish().unwrap();
        }
        out.into_inner()
    }

    /// A file of `dvs_msgs/msg/EventArray` messages.
    fn file(arrays: &[EventArray]) -> Vec<u8> {
        let cdr: Vec<Vec<u8>> = arrays.iter().map(|a| encode(a).unwrap()).collect();
        mcap_file(&DVS_EVENT_ARRAY, &cdr)
    }

    /// A file of `event_camera_msgs/msg/EventPacket` messages.
    fn packet_file(packets: &[EventPacket]) -> Vec<u8> {
        let cdr: Vec<Vec<u8>> = packets.iter().map(EventPacket::encode).collect();
        mcap_file(&EVENT_PACKET, &cdr)
    }

    #[test]
    fn event_packets_of_every_written_encoding_come_back() {
        use crate::event_packet::PacketEncoder;
        let events: Vec<Event> = (0..5000)
            .map(|i| {
                Event::new(
                    7_000 + i * 311,
                    (i % 240) as u16,
                    (i * 7 % 180) as u16,
                    i % 2 == 0,
                )
            })
            .collect();
        for encoding in [Encoding::Evt3, Encoding::Mono] {
            let mut enc = PacketEncoder::default();
            let packets: Vec<EventPacket> = events
                .chunks(700)
                .enumerate()
                .map(|(seq, chunk)| {
                    let mut payload = Vec::new();
                    let time_base = enc.encode(encoding, chunk, &mut payload);
                    EventPacket {
                        header: Header::default(),
                        height: 180,
                        width: 240,
                        seq: seq as u64,
                        time_base,
                        encoding: encoding.name().into(),
                        is_bigendian: false,
                        events: payload,
                    }
                })
                .collect();
            let r = read_bytes(
                &packet_file(&packets),
                Path::new("p.mcap"),
                Sensor::DAVIS240C,
            )
            .unwrap();
            let back: Vec<Event> = r
                .events
                .iter()
                .map(|e| {
                    let (x, y) = Sensor::DAVIS240C.to_image(e.raw_x, e.raw_y).unwrap();
                    Event::new(e.t, x, y, e.on)
                })
                .collect();
            assert_eq!(back, events, "{encoding:?}");
        }
        let mut bad = EventPacket {
            width: 240,
            height: 180,
            encoding: "bayer".into(),
            ..EventPacket::default()
        };
        let e = read_bytes(
            &packet_file(&[bad.clone()]),
            Path::new("p.mcap"),
            Sensor::DAVIS240C,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("encoding 'bayer'"), "{e}");
        bad.encoding = "mono".into();
        let e = read_bytes(&packet_file(&[bad]), Path::new("p.mcap"), Sensor::DAVIS346)
            .unwrap_err()
            .to_string();
        assert!(e.contains("pass the right --sensor"), "{e}");
    }

    fn array(events: &[(u16, u16, i64, bool)]) -> EventArray {
        EventArray {
            header: Header::default(),
            height: 180,
            width: 240,
            events: events
                .iter()
                .map(|&(x, y, t, p)| DvsEvent {
                    x,
                    y,
                    ts: Time::from_ns(t * 1000),
                    polarity: p,
                })
                .collect(),
        }
    }

    #[test]
    fn events_come_back_in_raw_fields_in_order() {
        let bytes = file(&[
            array(&[(0, 5, 10, true)]),
            array(&[(239, 0, 1_000_000, false)]),
        ]);
        let r = read_bytes(&bytes, Path::new("s.mcap"), Sensor::DAVIS240C).unwrap();
        let s = Sensor::DAVIS240C;
        assert_eq!(r.events.len(), 2);
        assert_eq!(r.events[0].t, 10);
        assert_eq!(
            s.to_image(r.events[0].raw_x, r.events[0].raw_y),
            Some((0, 5))
        );
        assert!(r.events[0].on && !r.events[1].on);
        assert_eq!(r.events[1].t, 1_000_000);
        assert_eq!(
            s.to_image(r.events[1].raw_x, r.events[1].raw_y),
            Some((239, 0))
        );
    }

    /// Files written by the official `mcap_ros2` Python writer (0.6.0): two arrays of three
    /// events on `/dvs/events`, uncompressed and zstd-compressed (`tests/fixtures/mcap/`).
    #[test]
    fn files_of_the_official_ros2_writer_read_and_compressed_ones_are_refused() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/mcap");
        let s = Sensor::DAVIS240C;
        let r = read(&dir.join("mcap-ros2-writer.mcap"), s).unwrap();
        let image: Vec<_> = r
            .events
            .iter()
            .map(|e| (s.to_image(e.raw_x, e.raw_y).unwrap(), e.t, e.on))
            .collect();
        assert_eq!(image.len(), 6);
        assert_eq!(image[0], ((3, 4), 0, false));
        assert_eq!(image[1], ((4, 4), 1, true));
        assert_eq!(image[5], ((5, 4), 5, false));
        let e = read(&dir.join("mcap-ros2-writer-zstd.mcap"), s)
            .unwrap_err()
            .to_string();
        assert!(e.contains("mcap convert --compression none"), "{e}");
    }

    #[test]
    fn a_length_that_claims_more_than_the_file_is_refused_before_parsing() {
        let mut bytes = file(&[array(&[(0, 0, 1, true)])]);
        // The first record after the magic is the header: opcode, u64 length, then the
        // profile string's u32 length.
        assert_eq!(bytes[8], 0x01);
        bytes[17..21].copy_from_slice(&0x7000_0000u32.to_le_bytes());
        let e = read_bytes(&bytes, Path::new("s.mcap"), Sensor::DAVIS240C)
            .unwrap_err()
            .to_string();
        assert!(e.contains("claims 1879048192 bytes"), "{e}");
    }

    #[test]
    fn wrong_files_are_refused_with_the_way_out() {
        let p = Path::new("s.mcap");
        let e = read_bytes(b"not mcap", p, Sensor::DAVIS240C)
            .unwrap_err()
            .to_string();
        assert!(e.contains("not an MCAP file"), "{e}");
        let e = read_bytes(&file(&[]), p, Sensor::DAVIS240C)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--record-events"), "{e}");
        let e = read_bytes(&file(&[array(&[(0, 0, 1, true)])]), p, Sensor::DAVIS346)
            .unwrap_err()
            .to_string();
        assert!(e.contains("240×180") && e.contains("--sensor"), "{e}");
    }
}
