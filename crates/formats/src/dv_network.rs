//! DV's network stream: what iniVation DV's TCP output and dv-processing's `NetworkWriter`
//! send to a client. AEDAT 4.0 framing without the file's first line: a size-prefixed
//! `Ioheader` flatbuffer (the packets' compression and the XML description of the stream:
//! its type `EVTS` and the camera's `sizeX`/`sizeY`), then packets, each an int32 LE stream
//! id, an int32 LE byte size and a (compressed) size-prefixed flatbuffer, as in a file
//! ([`crate::aedat4`]).
//!
//! [`NetworkStream`] takes the bytes as TCP delivers them, in any pieces. The framing is
//! trusted no further than it can be checked: a header larger than [`MAX_HEADER_BYTES`], a
//! packet larger than [`crate::aedat4::MAX_PACKET_BYTES`], a stream id the description does
//! not list, or a damaged header are [`Broken`]: the connection cannot be followed any
//! more, and the client reconnects. A packet whose framing is right but whose content is
//! damaged (a bad flatbuffer, an event outside the sensor) is dropped and counted; packets
//! of other streams (frames, IMU, triggers) are skipped and counted. Memory holds at most
//! one packet.

use crate::aedat4::{
    Compression, MAX_PACKET_BYTES, event_stream, parse_ioheader, read_event_packet,
};
use crate::event::Event;
use crate::recording::{Malformed, RawEvent};
use crate::sensor::Sensor;

/// The largest header accepted (DV's describe a stream in about a kilobyte).
pub const MAX_HEADER_BYTES: usize = 1 << 20;

/// dv-processing's and DV's usual TCP port for an event output.
pub const DEFAULT_PORT: u16 = 7777;

/// The stream cannot be followed any further: the message says why.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct Broken(pub String);

/// What the header said.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StreamInfo {
    /// The camera the event stream's `sizeX`/`sizeY` describe.
    pub sensor: Sensor,
    /// How every packet of the stream is compressed.
    pub compression: Compression,
    /// The id of the event stream's packets.
    pub events_id: i32,
}

/// Packets seen, by what became of them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PacketCounts {
    /// Event packets read whole, their events delivered.
    pub event_packets: u64,
    /// Packets of the description's other streams (frames, IMU, triggers).
    pub skipped_packets: u64,
    /// Event packets whose content was damaged, dropped whole.
    pub damaged_packets: u64,
}

/// A DV network stream being read.
#[derive(Debug, Default)]
pub struct NetworkStream {
    info: Option<StreamInfo>,
    known_ids: Vec<i32>,
    buf: Vec<u8>,
    raw: Vec<RawEvent>,
    /// The packets seen since the stream began, by what became of them.
    pub counts: PacketCounts,
    /// The last damaged packet's reason, for a message.
    pub last_damage: Option<String>,
}

impl NetworkStream {
    /// A stream before its first byte: it waits for the header.
    pub fn new() -> NetworkStream {
        NetworkStream::default()
    }

    /// The header, once it has arrived.
    pub fn info(&self) -> Option<&StreamInfo> {
        self.info.as_ref()
    }

    /// Bytes received but not yet a whole header or packet.
    pub fn pending_bytes(&self) -> usize {
        self.buf.len()
    }

    /// Takes the next bytes of the connection; events in image coordinates go to `out`.
    pub fn feed(&mut self, bytes: &[u8], out: &mut Vec<Event>) -> Result<(), Broken> {
        self.buf.extend_from_slice(bytes);
        let mut pos = 0;
        loop {
            let rest = &self.buf[pos..];
            if rest.len() < 4 {
                break;
            }
            let Some(info) = self.info.clone() else {
                let size = u32::from_le_bytes(rest[..4].try_into().unwrap()) as usize;
                if size > MAX_HEADER_BYTES {
                    return Err(Broken(format!(
                        "the stream's header claims {size} bytes (at most {MAX_HEADER_BYTES}): \
                         is this a DV event output (dv-processing NetworkWriter)?"
                    )));
                }
                if rest.len() < 4 + size {
                    break;
                }
                let (compression, streams, _) = parse_ioheader(&rest[..4 + size])
                    .map_err(|Malformed(m)| Broken(format!("the stream's header: {m}")))?;
                let (events_id, sensor) = event_stream(&streams)
                    .map_err(|Malformed(m)| Broken(format!("the stream's header: {m}")))?;
                self.known_ids = streams.iter().map(|s| s.id).collect();
                self.info = Some(StreamInfo {
                    sensor,
                    compression,
                    events_id,
                });
                pos += 4 + size;
                continue;
            };
            if rest.len() < 8 {
                break;
            }
            let id = i32::from_le_bytes(rest[..4].try_into().unwrap());
            let size = i32::from_le_bytes(rest[4..8].try_into().unwrap());
            if size < 0 || size as usize > MAX_PACKET_BYTES {
                return Err(Broken(format!(
                    "a packet claims {size} bytes (0..={MAX_PACKET_BYTES}): the stream is \
                     damaged or out of step"
                )));
            }
            if !self.known_ids.contains(&id) {
                return Err(Broken(format!(
                    "a packet of stream {id}, which the header does not list ({:?}): the \
                     stream is damaged or out of step",
                    self.known_ids
                )));
            }
            let size = size as usize;
            if rest.len() < 8 + size {
                break;
            }
            let body = &rest[8..8 + size];
            if id == info.events_id {
                self.raw.clear();
                let index = self.counts.event_packets + self.counts.damaged_packets;
                match read_event_packet(body, info.compression, index, info.sensor, &mut self.raw) {
                    Ok(()) => {
                        self.counts.event_packets += 1;
                        out.extend(self.raw.iter().filter_map(|e| {
                            let (x, y) = info.sensor.to_image(e.raw_x, e.raw_y)?;
                            Some(Event::new(e.t, x, y, e.on))
                        }));
                    }
                    Err(Malformed(m)) => {
                        self.counts.damaged_packets += 1;
                        self.last_damage = Some(m);
                    }
                }
            } else {
                self.counts.skipped_packets += 1;
            }
            pos += 8 + size;
        }
        self.buf.drain(..pos);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What dv-processing 2.0.4's NetworkWriter sent for a 640×480 event stream and one
    /// packet of five events (t = 1000.., x = 10.., y = 20, ON), captured with a socket.
    fn captured() -> Vec<u8> {
        let xml = r#"<dv version="2.0">
    <node name="outInfo" path="/outInfo/">
        <node name="0" path="/outInfo/0/">
            <attr key="compression" type="string">NONE</attr>
            <attr key="typeIdentifier" type="string">EVTS</attr>
            <node name="info" path="/outInfo/0/info/">
                <attr key="sizeX" type="int">640</attr>
                <attr key="sizeY" type="int">480</attr>
            </node>
        </node>
    </node>
</dv>
"#;
        crate::aedat4::tests_support::network_bytes(
            xml,
            &[(
                0,
                (0..5)
                    .map(|i| (1000 + i, 10 + i as i16, 20, true))
                    .collect(),
            )],
        )
    }

    #[test]
    fn a_stream_in_any_pieces_gives_its_events() {
        let bytes = captured();
        for cut in [1, 3, 8, 100, bytes.len()] {
            let mut s = NetworkStream::new();
            let mut out = vec![];
            for piece in bytes.chunks(cut) {
                s.feed(piece, &mut out).unwrap();
            }
            assert_eq!(s.info().unwrap().sensor, Sensor::DVXPLORER);
            assert_eq!(
                out.iter()
                    .map(|e| (e.t, e.x, e.y, e.on))
                    .collect::<Vec<_>>(),
                (0..5)
                    .map(|i| (1000 + i, 10 + i as u16, 20, 1))
                    .collect::<Vec<_>>()
            );
            assert_eq!(s.counts.event_packets, 1);
            assert_eq!(s.pending_bytes(), 0);
        }
    }

    #[test]
    fn broken_framing_is_said_and_damaged_packets_counted() {
        let bytes = captured();
        let header_len = 4 + u32::from_le_bytes(bytes[..4].try_into().unwrap()) as usize;
        // A packet of a stream the header does not list.
        let mut b = bytes.clone();
        b[header_len] = 9;
        let e = NetworkStream::new().feed(&b, &mut vec![]).unwrap_err();
        assert!(e.0.contains("stream 9"), "{e}");
        // A huge size.
        let mut b = bytes.clone();
        b[header_len + 7] = 0x7F;
        let e = NetworkStream::new().feed(&b, &mut vec![]).unwrap_err();
        assert!(e.0.contains("claims"), "{e}");
        // Not a DV stream at all.
        let e = NetworkStream::new()
            .feed(b"GET / HTTP/1.1\r\n\r\n", &mut vec![])
            .unwrap_err();
        assert!(e.0.contains("header"), "{e}");
        // Damaged content inside right framing: dropped, counted, the stream goes on.
        let mut b = bytes.clone();
        b[header_len + 8 + 8] ^= 0xFF; // the packet's flatbuffer identifier
        b.extend_from_slice(&bytes[header_len..]);
        let mut s = NetworkStream::new();
        let mut out = vec![];
        s.feed(&b, &mut out).unwrap();
        assert_eq!(
            (s.counts.damaged_packets, s.counts.event_packets, out.len()),
            (1, 1, 5)
        );
        assert!(s.last_damage.unwrap().contains("EVTS"));
    }
}
