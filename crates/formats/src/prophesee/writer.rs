//! Writing EVT 3.0: an encoder that keeps its state between calls, and a `.raw` header and
//! writer as Prophesee's tools read them.

use super::decoder::EVT3_HIGH_RANGE;
use crate::event::Event;
use crate::recording::RawEvent;
use crate::sensor::Sensor;

/// Writes events as EVT 3.0 words, keeping the time high, time low and row between calls,
/// so a stream encoded in pieces is one valid stream (an `EVT_ADDR_Y` word where the row
/// changes, an `EVT_ADDR_X` per event, time words where the time changes; no vectors).
/// Events must come in time order and inside the sensor.
#[derive(Clone, Debug, Default)]
pub struct Evt3Encoder {
    high: Option<u64>,
    low: Option<u64>,
    y: Option<u16>,
}

impl Evt3Encoder {
    /// Appends the words of `events` to `out`.
    pub fn encode(&mut self, events: &[Event], out: &mut Vec<u8>) {
        let put = |w: u16, out: &mut Vec<u8>| out.extend_from_slice(&w.to_le_bytes());
        out.reserve(events.len() * 2 + 8);
        for e in events {
            let t = e.t.max(0) as u64;
            // Step the time high at most a quarter of its range at a time, so a decoder
            // that sees it fall by more than half its range knows it for a wrap.
            let target = t >> 12;
            while self.high != Some(target) {
                let next = match self.high {
                    Some(last) if last < target => (last + EVT3_HIGH_RANGE / 4).min(target),
                    _ => target,
                };
                put(0x8000 | (next & 0xFFF) as u16, out);
                self.high = Some(next);
                self.low = None;
            }
            let l = t & 0xFFF;
            if self.low != Some(l) {
                put(0x6000 | l as u16, out);
                self.low = Some(l);
            }
            if self.y != Some(e.y) {
                put(e.y & 0x7FF, out);
                self.y = Some(e.y);
            }
            put(
                0x2000 | if e.on != 0 { 0x800 } else { 0 } | (e.x & 0x7FF),
                out,
            );
        }
    }
}

/// Writes events as EVT 3.0 words (see [`Evt3Encoder`]); a stateless call, for tests.
pub fn encode_evt3(events: &[Event], out: &mut Vec<u8>) {
    Evt3Encoder::default().encode(events, out)
}

/// The header evgest writes: what Metavision, faery and the `evt3` package read.
pub fn raw_header(sensor: Sensor, comments: &[String]) -> String {
    let (w, h) = (sensor.width(), sensor.height());
    let mut header = String::from("% evt 3.0\n");
    header.push_str(&format!("% format EVT3;width={w};height={h}\n"));
    header.push_str(&format!("% geometry {w}x{h}\n"));
    for c in comments {
        // A comment is one printable line.
        let line: String = c
            .chars()
            .map(|ch| {
                if ch.is_ascii_graphic() || ch == ' ' {
                    ch
                } else {
                    '?'
                }
            })
            .collect();
        header.push_str(&format!("% evgest {line}\n"));
    }
    header.push_str("% end\n");
    header
}

/// An EVT 3.0 `.raw` file being written, in raw fields as every reader gives them.
pub struct RawWriter<W: std::io::Write> {
    out: std::io::BufWriter<W>,
    sensor: Sensor,
    encoder: Evt3Encoder,
    words: Vec<u8>,
    image: Vec<Event>,
    written: u64,
}

impl<W: std::io::Write> RawWriter<W> {
    /// Writes the header.
    pub fn new(out: W, sensor: Sensor, comments: &[String]) -> std::io::Result<RawWriter<W>> {
        let mut out = std::io::BufWriter::new(out);
        std::io::Write::write_all(&mut out, raw_header(sensor, comments).as_bytes())?;
        Ok(RawWriter {
            out,
            sensor,
            encoder: Evt3Encoder::default(),
            words: Vec::new(),
            image: Vec::new(),
            written: 0,
        })
    }

    /// Appends events (raw fields of the writer's sensor, in time order; negative times
    /// are written as 0).
    pub fn events(&mut self, events: &[RawEvent]) -> std::io::Result<()> {
        self.image.clear();
        self.image.extend(events.iter().filter_map(|e| {
            self.sensor
                .to_image(e.raw_x, e.raw_y)
                .map(|(x, y)| Event::new(e.t, x, y, e.on))
        }));
        self.words.clear();
        self.encoder.encode(&self.image, &mut self.words);
        std::io::Write::write_all(&mut self.out, &self.words)?;
        self.written += self.image.len() as u64;
        Ok(())
    }

    /// Events written so far (events outside the sensor are dropped, not counted).
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Flushes and returns the output.
    pub fn finish(self) -> std::io::Result<W> {
        self.out.into_inner().map_err(|e| e.into_error())
    }
}
