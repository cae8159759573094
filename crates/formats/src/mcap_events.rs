//! Events from an MCAP recording: the `dvs_msgs/msg/EventArray` messages (CDR, `ros2msg`
//! schema) of its event channel, as `evgest-monitor --record FILE.mcap --record-events`
//! writes them (topic `/evgest/events`) and as ROS 2 event-camera drivers (rpg_dvs_ros)
//! record them with `ros2 bag record -s mcap`. The events are in image coordinates, so each
//! goes back to raw address fields through [`Sensor::to_raw`]; the sensor the arrays name must
//! be the one given, and a recording holds at most [`crate::aedat4::MAX_EVENTS`] events.
//! Other channels are ignored; with several event channels, `/evgest/events`
//! is read, else the only one. Compressed chunks are refused with the way out.

use crate::recording::{RawEvent, Recording, RecordingError};
use crate::sensor::Sensor;
use evgest_ros2::messages::{EventArray, decode};
use evgest_ros2::types::DVS_EVENT_ARRAY;
use std::path::Path;

/// The topic evgest records events on.
pub const EVENTS_TOPIC: &str = "/evgest/events";

fn is_event_channel(c: &mcap::Channel) -> bool {
    c.message_encoding == "cdr"
        && c.schema
            .as_ref()
            .is_some_and(|s| s.name == DVS_EVENT_ARRAY.name && s.encoding == "ros2msg")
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
    let stream =
        mcap::MessageStream::new(bytes).map_err(|e| bad(format!("not an MCAP file ({e})")))?;
    let mut topics: Vec<String> = Vec::new();
    let mut arrays: Vec<(String, EventArray)> = Vec::new();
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
        if !is_event_channel(&m.channel) {
            continue;
        }
        let topic = m.channel.topic.clone();
        if !topics.contains(&topic) {
            topics.push(topic.clone());
        }
        let a = decode::<EventArray>(&m.data).map_err(|e| {
            bad(format!(
                "message {i} on {topic} is not a dvs_msgs/msg/EventArray ({e})"
            ))
        })?;
        arrays.push((topic, a));
    }
    let topic = match topics.as_slice() {
        [] => {
            return Err(bad(format!(
                "no event channel (dvs_msgs/msg/EventArray, CDR); record one with \
                 evgest-monitor --record FILE.mcap --record-events"
            )));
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
    for (t, a) in arrays.iter().filter(|(t, _)| *t == topic) {
        if (a.width, a.height) != (sensor.width() as u32, sensor.height() as u32) {
            return Err(bad(format!(
                "{t} holds a {}×{} sensor's events, not the {}'s {}×{}; pass the right --sensor",
                a.width,
                a.height,
                sensor,
                sensor.width(),
                sensor.height()
            )));
        }
        if events.len() + a.events.len() > crate::aedat4::MAX_EVENTS {
            return Err(bad(format!(
                "more than {} events; split the recording (`mcap filter --start/--end`)",
                crate::aedat4::MAX_EVENTS
            )));
        }
        for e in &a.events {
            if e.x >= sensor.width() || e.y >= sensor.height() {
                return Err(bad(format!(
                    "an event at x={} y={} lies outside the {}'s pixels",
                    e.x, e.y, sensor
                )));
            }
            let (raw_x, raw_y) = sensor.to_raw(e.x, e.y);
            let t = e.ts.sec as i64 * 1_000_000 + (e.ts.nanosec / 1000) as i64;
            events.push(RawEvent {
                t,
                raw_x,
                raw_y,
                on: e.polarity,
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

#[cfg(test)]
mod tests {
    use super::*;
    use evgest_ros2::messages::{DvsEvent, Header, Time, encode};
    use std::collections::BTreeMap;

    /// An MCAP file with one event channel (and an unrelated one), written by the mcap crate.
    fn file(arrays: &[EventArray]) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        {
            let mut w = mcap::WriteOptions::new()
                .compression(None)
                .create(&mut out)
                .unwrap();
            let schema = w
                .add_schema(
                    DVS_EVENT_ARRAY.name,
                    "ros2msg",
                    DVS_EVENT_ARRAY.ros2msg_definition().as_bytes(),
                )
                .unwrap();
            let events = w
                .add_channel(schema, EVENTS_TOPIC, "cdr", &BTreeMap::new())
                .unwrap();
            let other = w
                .add_channel(0, "/other", "json", &BTreeMap::new())
                .unwrap();
            for (i, a) in arrays.iter().enumerate() {
                let header = mcap::records::MessageHeader {
                    channel_id: events,
                    sequence: i as u32,
                    log_time: i as u64,
                    publish_time: i as u64,
                };
                w.write_to_known_channel(&header, &encode(a).unwrap())
                    .unwrap();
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
        let r = read_bytes(&bytes, Path::new("s.mcap"), Sensor::Davis240c).unwrap();
        let s = Sensor::Davis240c;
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

    #[test]
    fn wrong_files_are_refused_with_the_way_out() {
        let p = Path::new("s.mcap");
        let e = read_bytes(b"not mcap", p, Sensor::Davis240c)
            .unwrap_err()
            .to_string();
        assert!(e.contains("not an MCAP file"), "{e}");
        let e = read_bytes(&file(&[]), p, Sensor::Davis240c)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--record-events"), "{e}");
        let e = read_bytes(&file(&[array(&[(0, 0, 1, true)])]), p, Sensor::Davis346)
            .unwrap_err()
            .to_string();
        assert!(e.contains("240×180") && e.contains("--sensor"), "{e}");
    }
}
