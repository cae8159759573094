//! The payloads of ROS 2 `event_camera_msgs/msg/EventPacket` messages, in the encodings of
//! `event_camera_codecs` (what libcaer_driver and metavision_driver publish), to events with
//! µs time, and back.
//!
//! - `evt3` (metavision_driver): Prophesee EVT 3.0 words ([`crate::prophesee`]); the time is
//!   the sensor's own, carried across packets by the decoder's state (time high, row,
//!   vector base), so one decoder serves a stream; `time_base` is unused (0).
//! - `mono`: 8-byte little-endian words, `dt` ns in bits 0–31, x in 32–47, y in 48–62,
//!   polarity in 63; an event's time is `time_base + dt` ns.
//! - `libcaer` (libcaer_driver): libcaer's 8-byte polarity events: a little-endian u32 with
//!   polarity in bit 1, y in bits 2–16, x in bits 17–31, then an int32 µs timestamp of 31
//!   bits; the time is `time_base` ns plus the timestamp's µs, plus 2³¹ µs each time the
//!   timestamp falls back within the packet (the driver puts the overflow in `time_base`).
//! - `libcaer_cmp` (libcaer_driver's default): 16-bit little-endian tokens, the code in bits
//!   12–15: `TIME_HIGH` (0) and `TIME_LOW` (1) set bits 12–23 and 0–11 of a µs offset from
//!   `time_base`, `ADDR_X` (2) sets the column, `ADDR_Y` (3) is one event at a row with its
//!   polarity (bit 11), `VECT_BASE_Y` (4) sets a row and polarity and `VECT_8` (5) is a mask
//!   of events at the next 8 rows; the offset starts at 0 in every packet. The time is
//!   `time_base + 1000 × offset` ns. (`event_camera_codecs` 2.0.0 multiplies its ns time
//!   base by 1000 again on this path; its own unit tests expect the formula used here.)
//!
//! Layouts as `event_camera_codecs` 2.0.0 reads them; a packet never makes a decoder panic
//! or allocate beyond the events it holds; events outside the packet's geometry are counted.

use crate::event::Event;
use crate::prophesee::{Decoder, Evt3Encoder, EvtVersion};
use crate::sensor::Sensor;

/// An encoding evgest reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    /// `evt3`: Prophesee EVT 3.0 words (metavision_driver).
    Evt3,
    /// `mono`: 8-byte words, each an event `dt` ns after the packet's time base.
    Mono,
    /// `libcaer`: libcaer's 8-byte polarity events (libcaer_driver).
    Libcaer,
    /// `libcaer_cmp`: libcaer_driver's 16-bit tokens, its default encoding.
    LibcaerCmp,
}

impl Encoding {
    /// Every encoding evgest reads.
    pub const ALL: [Encoding; 4] = [
        Encoding::Evt3,
        Encoding::Mono,
        Encoding::Libcaer,
        Encoding::LibcaerCmp,
    ];

    /// The name in `EventPacket::encoding`.
    pub fn name(self) -> &'static str {
        match self {
            Encoding::Evt3 => "evt3",
            Encoding::Mono => "mono",
            Encoding::Libcaer => "libcaer",
            Encoding::LibcaerCmp => "libcaer_cmp",
        }
    }

    /// The encoding an `EventPacket::encoding` names, or `None` for one evgest does not read.
    pub fn from_name(name: &str) -> Option<Encoding> {
        Encoding::ALL.into_iter().find(|e| e.name() == name)
    }
}

/// What one packet held besides its events.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PacketCounts {
    /// Events outside the packet's geometry (counted, not framed).
    pub outside: u64,
    /// Trigger events and words evgest does not use (counted).
    pub other: u64,
    /// EVT 3.0 events whose time or address the stream had not given yet.
    pub no_state: u64,
    /// Bytes at the end that were not a whole word (dropped).
    pub partial_bytes: u64,
}

/// Decodes the packets of one stream (one topic, one encoding, one geometry).
#[derive(Debug)]
pub struct PacketDecoder {
    encoding: Encoding,
    sensor: Sensor,
    evt3: Decoder,
}

impl PacketDecoder {
    /// A decoder for one stream's packets in `encoding` from a camera of `sensor`'s size;
    /// an `evt3` stream starts with no time or address known yet.
    pub fn new(encoding: Encoding, sensor: Sensor) -> PacketDecoder {
        PacketDecoder {
            encoding,
            sensor,
            evt3: Decoder::new(EvtVersion::Evt3, sensor),
        }
    }

    /// The encoding it decodes.
    pub fn encoding(&self) -> Encoding {
        self.encoding
    }

    /// The geometry events are checked against.
    pub fn sensor(&self) -> Sensor {
        self.sensor
    }

    /// Appends the events of one packet to `out` (time in µs).
    pub fn decode(
        &mut self,
        time_base_ns: u64,
        payload: &[u8],
        out: &mut Vec<Event>,
    ) -> PacketCounts {
        let mut c = PacketCounts::default();
        let sensor = self.sensor;
        // Every word is at most one event in the 8-byte encodings.
        out.reserve(payload.len() / 8);
        let mut push = |t_us: i64, x: u16, y: u16, on: bool, c: &mut PacketCounts| match sensor
            .camera_image(x, y)
        {
            Some((x, y)) => out.push(Event::new(t_us, x, y, on)),
            None => c.outside += 1,
        };
        match self.encoding {
            Encoding::Evt3 => {
                let before = self.evt3.counts;
                self.evt3.decode(payload, out);
                let after = self.evt3.counts;
                c.outside = after.outside - before.outside;
                c.other =
                    (after.triggers - before.triggers) + (after.other_words - before.other_words);
                c.no_state = (after.before_time - before.before_time)
                    + (after.without_address - before.without_address);
                // A packet ends on a word; a cut word would join the next packet's bytes.
                c.partial_bytes = self.evt3.pending_bytes() as u64;
                self.evt3.discard_pending();
            }
            Encoding::Mono => {
                let (words, rest) = payload.as_chunks::<8>();
                c.partial_bytes = rest.len() as u64;
                for w in words {
                    let w = u64::from_le_bytes(*w);
                    let t_ns = time_base_ns.wrapping_add(w & 0xFFFF_FFFF);
                    let (x, y) = (((w >> 32) & 0xFFFF) as u16, ((w >> 48) & 0x7FFF) as u16);
                    push((t_ns / 1000) as i64, x, y, w >> 63 != 0, &mut c);
                }
            }
            Encoding::Libcaer => {
                let (words, rest) = payload.as_chunks::<8>();
                c.partial_bytes = rest.len() as u64;
                let mut high_ns = time_base_ns;
                let mut last: Option<i32> = None;
                for w in words {
                    let data = u32::from_le_bytes([w[0], w[1], w[2], w[3]]);
                    let ts = i32::from_le_bytes([w[4], w[5], w[6], w[7]]);
                    if last.is_some_and(|l| ts < l) {
                        high_ns = high_ns.wrapping_add((1u64 << 31) * 1000);
                    }
                    last = Some(ts);
                    let t_ns = high_ns.wrapping_add((ts as i64 * 1000) as u64);
                    let (x, y) = (
                        ((data >> 17) & 0x7FFF) as u16,
                        ((data >> 2) & 0x7FFF) as u16,
                    );
                    push((t_ns / 1000) as i64, x, y, data & 2 != 0, &mut c);
                }
            }
            Encoding::LibcaerCmp => {
                let (words, rest) = payload.as_chunks::<2>();
                c.partial_bytes = rest.len() as u64;
                let (mut offset, mut x, mut base_y, mut on) = (0u64, 0u16, 0u16, false);
                for w in words {
                    let w = u16::from_le_bytes(*w);
                    let payload = w & 0x0FFF;
                    let t = || (time_base_ns.wrapping_add(offset * 1000) / 1000) as i64;
                    match w >> 12 {
                        0 => offset = (offset & 0xFFF) | ((payload as u64) << 12),
                        1 => offset = (offset & !0xFFF) | payload as u64,
                        2 => x = payload & 0x7FF,
                        3 => push(t(), x, payload & 0x7FF, payload & 0x800 != 0, &mut c),
                        4 => {
                            base_y = payload & 0x7FF;
                            on = payload & 0x800 != 0;
                        }
                        5 => {
                            let mut m = payload & 0xFF;
                            while m != 0 {
                                let i = m.trailing_zeros() as u16;
                                push(t(), x, base_y.saturating_add(i), on, &mut c);
                                m &= m - 1;
                            }
                            base_y = base_y.saturating_add(8);
                        }
                        _ => c.other += 1,
                    }
                }
            }
        }
        c
    }
}

/// Packs events (image coordinates, µs, in time order) into the payload of one packet.
#[derive(Debug, Default)]
pub struct PacketEncoder {
    evt3: Evt3Encoder,
}

impl PacketEncoder {
    /// The payload and `time_base` (ns) of a packet of `events` in `encoding` (`evt3`: the
    /// encoder's state goes on across packets, as a sensor's stream does; `mono`: the time
    /// base is the first event's time, each `dt` at most 2³² ns, about 4.3 s, after it).
    pub fn encode(&mut self, encoding: Encoding, events: &[Event], out: &mut Vec<u8>) -> u64 {
        match encoding {
            Encoding::Evt3 => {
                self.evt3.encode(events, out);
                0
            }
            Encoding::Mono => {
                let base_ns = events.first().map_or(0, |e| e.t.max(0) as u64 * 1000);
                out.reserve(events.len() * 8);
                for e in events {
                    let dt = (e.t.max(0) as u64 * 1000)
                        .saturating_sub(base_ns)
                        .min(u32::MAX as u64);
                    let w = dt
                        | (e.x as u64) << 32
                        | ((e.y as u64) & 0x7FFF) << 48
                        | ((e.on != 0) as u64) << 63;
                    out.extend_from_slice(&w.to_le_bytes());
                }
                base_ns
            }
            Encoding::Libcaer | Encoding::LibcaerCmp => {
                unreachable!("evgest writes evt3 and mono packets")
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn events(n: i64, sensor: Sensor) -> Vec<Event> {
        (0..n)
            .map(|i| {
                Event::new(
                    1_000 + i * 777,
                    (i * 13 % sensor.width() as i64) as u16,
                    (i * 7 % sensor.height() as i64) as u16,
                    i % 3 == 0,
                )
            })
            .collect()
    }

    #[test]
    fn evt3_and_mono_packets_round_trip_across_packets() {
        let sensor = Sensor::IMX636;
        let all = events(30_000, sensor);
        for encoding in [Encoding::Evt3, Encoding::Mono] {
            let (mut enc, mut dec) = (
                PacketEncoder::default(),
                PacketDecoder::new(encoding, sensor),
            );
            let mut got = vec![];
            for chunk in all.chunks(1000) {
                let mut payload = vec![];
                let base = enc.encode(encoding, chunk, &mut payload);
                let c = dec.decode(base, &payload, &mut got);
                assert_eq!(c, PacketCounts::default(), "{encoding:?}");
            }
            assert_eq!(got, all, "{encoding:?}");
        }
    }

    #[test]
    fn libcaer_words_by_hand_with_a_rollover_inside_the_packet() {
        // x = 100, y = 50, ON; then x = 3, y = 4, OFF after the 31-bit timestamp wrapped.
        let mut payload = vec![];
        for (x, y, on, ts) in [(100u32, 50u32, true, 0x7FFF_FFF0i32), (3, 4, false, 5)] {
            let data = (x << 17) | (y << 2) | ((on as u32) << 1) | 1;
            payload.extend_from_slice(&data.to_le_bytes());
            payload.extend_from_slice(&ts.to_le_bytes());
        }
        let mut out = vec![];
        let c = PacketDecoder::new(Encoding::Libcaer, Sensor::DAVIS346).decode(
            1_000_000_000,
            &payload,
            &mut out,
        );
        assert_eq!(c, PacketCounts::default());
        let base_us = 1_000_000;
        assert_eq!(
            out.iter()
                .map(|e| (e.t, e.x, e.y, e.on))
                .collect::<Vec<_>>(),
            vec![
                (base_us + 0x7FFF_FFF0, 100, 50, 1),
                (base_us + (1 << 31) + 5, 3, 4, 0)
            ]
        );
    }

    #[test]
    fn libcaer_cmp_tokens_by_hand() {
        // x = 10; a single event at y = 3 (ON) at offset 0; then offset 0x1005 µs, a vector
        // at rows 16..24 with bits 0 and 2 (OFF); a token of an unknown code.
        let tokens: [u16; 8] = [
            0x2000 | 10,
            0x3000 | 0x800 | 3,
            0x0001,
            0x1005,
            0x4000 | 16,
            0x5005,
            0x6000,
            0x2000 | 400,
        ];
        let payload: Vec<u8> = tokens.iter().flat_map(|t| t.to_le_bytes()).collect();
        let mut out = vec![];
        let c = PacketDecoder::new(Encoding::LibcaerCmp, Sensor::DAVIS346)
            .decode(2_000_000, &payload, &mut out);
        assert_eq!(
            out.iter()
                .map(|e| (e.t, e.x, e.y, e.on))
                .collect::<Vec<_>>(),
            vec![
                (2_000, 10, 3, 1),
                (2_000 + 0x1005, 10, 16, 0),
                (2_000 + 0x1005, 10, 18, 0)
            ]
        );
        assert_eq!(c.other, 1);
    }

    #[test]
    fn outside_partial_and_hostile_packets_are_counted() {
        let mut out = vec![];
        // mono: an event at x = 2000 on a 346×260 sensor, and 3 stray bytes.
        let w: u64 = 5 | (2000u64 << 32);
        let mut payload = w.to_le_bytes().to_vec();
        payload.extend_from_slice(&[1, 2, 3]);
        let c = PacketDecoder::new(Encoding::Mono, Sensor::DAVIS346).decode(0, &payload, &mut out);
        assert_eq!((c.outside, c.partial_bytes, out.len()), (1, 3, 0));
        // Any bytes, any encoding: no panic, no more events than words.
        let junk: Vec<u8> = (0..4096u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8)
            .collect();
        for e in Encoding::ALL {
            let mut out = vec![];
            PacketDecoder::new(e, Sensor::IMX636).decode(u64::MAX, &junk, &mut out);
            assert!(out.len() <= junk.len() * 6, "{e:?}");
        }
        assert_eq!(
            Encoding::from_name("libcaer_cmp"),
            Some(Encoding::LibcaerCmp)
        );
        assert_eq!(Encoding::from_name("bayer"), None);
    }
}
