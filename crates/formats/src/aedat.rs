//! jAER AEDAT 2.0 recordings: `#` header lines, then big-endian (address, timestamp) pairs.

use crate::recording::Malformed;
use crate::recording::{RawEvent, Recording, RecordingError};
use crate::sensor::{AddressKind, Sensor};
use crate::time::TimeUnwrapper;
use std::io::Write;
use std::path::Path;

/// The first header line of an AEDAT 2.0 file.
pub const MAGIC: &str = "#!AER-DAT2.0";
/// The last header line jAER writes (`AEFileOutputStream`); its reader needs it when the
/// first data byte is `#`.
pub const END_OF_HEADER: &str = "#End Of ASCII Header";

/// Reads an AEDAT 2.0 file, keeping DVS events and counting the other words it skips.
pub fn read(path: &Path, sensor: Sensor) -> Result<Recording, RecordingError> {
    let bytes = std::fs::read(path).map_err(|source| RecordingError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse(&bytes, sensor)
        .map_err(|msg| RecordingError::format(path, msg))
        .map(|(events, skipped)| Recording {
            sensor,
            events,
            source: path.to_path_buf(),
            skipped_words: skipped,
        })
}

/// The length of the `#` header. The format has no end-of-header mark, and an event whose
/// address starts with the byte `#` (a DAVIS event in rows 140–143 of the raw y) looks like
/// one more header line; the same trap is documented in jAER's MATLAB loader. So a header
/// line must be text (no control bytes but tab and CR), and where the last lines leave data
/// that is not a whole number of 8-byte events, the header ends before them.
fn header_len(bytes: &[u8]) -> Result<usize, Malformed> {
    if let Some(end) = marked_header_len(bytes) {
        return Ok(end);
    }
    let is_text = |line: &[u8]| line.iter().all(|&b| b >= 0x20 || b == b'\t' || b == b'\r');
    let mut ends = Vec::new();
    let mut pos = 0;
    while pos < bytes.len() && bytes[pos] == b'#' {
        let Some(n) = bytes[pos..].iter().position(|&b| b == b'\n') else {
            if ends.is_empty() {
                return Err(Malformed(
                    "the header never ends: a '#' line has no newline".into(),
                ));
            }
            break;
        };
        if !is_text(&bytes[pos..pos + n]) {
            break;
        }
        pos += n + 1;
        ends.push(pos);
    }
    let whole = |end: &usize| (bytes.len() - end).is_multiple_of(8);
    Ok(match ends.iter().rev().find(|e| whole(e)) {
        Some(&end) => end,
        // No reading gives whole events: the data is cut; say so against the full header.
        None => ends.last().copied().unwrap_or(0),
    })
}

/// Where the header ends when it carries jAER's end marker: after that line.
fn marked_header_len(bytes: &[u8]) -> Option<usize> {
    let mut pos = 0;
    while pos < bytes.len() && bytes[pos] == b'#' {
        let n = bytes[pos..].iter().position(|&b| b == b'\n')?;
        let line = &bytes[pos..pos + n];
        pos += n + 1;
        if line.strip_suffix(b"\r").unwrap_or(line) == END_OF_HEADER.as_bytes() {
            return Some(pos);
        }
    }
    None
}

/// Parses AEDAT 2.0 bytes into DVS events and the count of skipped non-DVS words.
pub fn parse(bytes: &[u8], sensor: Sensor) -> Result<(Vec<RawEvent>, u64), Malformed> {
    if !bytes.starts_with(b"#!AER-DAT") {
        return Err(Malformed(format!(
            "no AEDAT header: the file must start with '{MAGIC}' (is it an AEDAT 2.0 recording?)"
        )));
    }
    if bytes.starts_with(b"#!AER-DAT4.0") {
        return Err(
            "this is an AEDAT 4.0 (iniVation DV) recording: name it .aedat4 and evgest reads it"
                .into(),
        );
    }
    if !bytes.starts_with(MAGIC.as_bytes()) {
        let line = bytes.split(|&b| b == b'\n').next().unwrap_or_default();
        return Err(Malformed(format!(
            "unsupported AEDAT version '{}': evgest reads AEDAT 2.0 (jAER); convert the file with jAER",
            String::from_utf8_lossy(line).trim()
        )));
    }
    let data = &bytes[header_len(bytes)?..];
    if !data.len().is_multiple_of(8) {
        return Err(Malformed(format!(
            "truncated data: {} bytes after the header is not a whole number of 8-byte events \
             ({} bytes left over)",
            data.len(),
            data.len() % 8
        )));
    }
    let mut unwrap = TimeUnwrapper::default();
    let mut events = Vec::with_capacity(data.len() / 8);
    let mut skipped = 0;
    for (i, c) in data.chunks_exact(8).enumerate() {
        let addr = u32::from_be_bytes([c[0], c[1], c[2], c[3]]);
        let ts = i32::from_be_bytes([c[4], c[5], c[6], c[7]]);
        let (t, reset) = unwrap.unwrap(ts);
        if reset {
            return Err(Malformed(format!(
                "event {i}: the timestamp jumps from the previous one (camera reset?); \
                 split the recording there"
            )));
        }
        match sensor.decode_address(addr) {
            AddressKind::Dvs(d) => events.push(RawEvent {
                t,
                raw_x: d.raw_x,
                raw_y: d.raw_y,
                on: d.on,
            }),
            AddressKind::ApsImu | AddressKind::External => skipped += 1,
        }
    }
    Ok((events, skipped))
}

/// Writes DVS events as an AEDAT 2.0 file (used to convert `.npy` recordings and in tests).
pub fn write(path: &Path, sensor: Sensor, events: &[RawEvent]) -> std::io::Result<()> {
    let file = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut w = Writer::new(file, sensor, &[])?;
    for chunk in events.chunks(1 << 16) {
        w.events(chunk)?;
    }
    w.finish().map(drop)
}

/// Writes an AEDAT 2.0 stream as events come (a live recording): the header at once, then
/// each event as jAER stores it (big-endian DAVIS address, 32-bit µs timestamp, which
/// wraps as jAER's does and is unwrapped again by [`parse`]).
///
/// Each [`Writer::events`] call is one `write_all` of whole events, so a file written
/// straight to disk (no `BufWriter`) never ends inside an event, even when the writing
/// process is killed.
pub struct Writer<W: Write> {
    out: W,
    sensor: Sensor,
    buf: Vec<u8>,
    events: u64,
}

impl<W: Write> Writer<W> {
    /// Writes the header as jAER does: the version line first, CRLF line ends, evgest's
    /// line, the sensor, `comments` (one `# ` line each), and jAER's end marker last, so
    /// jAER's reader finds the data even when its first byte is `#`.
    pub fn new(mut out: W, sensor: Sensor, comments: &[String]) -> std::io::Result<Writer<W>> {
        let mut header = format!(
            "{MAGIC}\r\n# This is a raw AE data file created by evgest\r\n# Sensor: {sensor}\r\n"
        );
        for c in comments {
            // A newline inside a comment would end the header early.
            header.push_str(&format!("# {}\r\n", c.replace(['\r', '\n'], " ")));
        }
        header.push_str(END_OF_HEADER);
        header.push_str("\r\n");
        out.write_all(header.as_bytes())?;
        Ok(Writer {
            out,
            sensor,
            buf: Vec::new(),
            events: 0,
        })
    }

    /// Appends events, in one write.
    pub fn events(&mut self, events: &[RawEvent]) -> std::io::Result<()> {
        self.buf.clear();
        for e in events {
            let addr = self.sensor.encode_address(crate::sensor::RawDvs {
                raw_x: e.raw_x,
                raw_y: e.raw_y,
                on: e.on,
            });
            self.buf.extend_from_slice(&addr.to_be_bytes());
            self.buf.extend_from_slice(&(e.t as i32).to_be_bytes());
        }
        self.out.write_all(&self.buf)?;
        self.events += events.len() as u64;
        Ok(())
    }

    /// Events written so far.
    pub fn written(&self) -> u64 {
        self.events
    }

    /// Flushes and returns the underlying writer.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_skips_non_dvs() {
        let ev = vec![
            RawEvent {
                t: 5,
                raw_x: 10,
                raw_y: 20,
                on: true,
            },
            RawEvent {
                t: 9,
                raw_x: 239,
                raw_y: 0,
                on: false,
            },
        ];
        let p = std::env::temp_dir().join(format!("evgest-aedat-{}.aedat", std::process::id()));
        write(&p, Sensor::DAVIS240C, &ev).unwrap();
        // Append an APS word and an external event.
        let mut bytes = std::fs::read(&p).unwrap();
        for addr in [1u32 << 31, 1 << 10] {
            bytes.extend_from_slice(&addr.to_be_bytes());
            bytes.extend_from_slice(&12i32.to_be_bytes());
        }
        let (got, skipped) = parse(&bytes, Sensor::DAVIS240C).unwrap();
        assert_eq!(got, ev);
        assert_eq!(skipped, 2);
        let r = read(&p, Sensor::DAVIS240C).unwrap();
        assert_eq!(r.events, ev);
    }

    #[test]
    fn a_streamed_file_reads_back_across_a_timestamp_wrap() {
        // jAER's 32-bit µs wrap after 71.6 min: the writer stores them wrapped, the reader
        // unwraps them again.
        let t0 = i32::MAX as i64 - 10;
        let ev: Vec<RawEvent> = (0..50)
            .map(|i| RawEvent {
                t: t0 + i,
                raw_x: (i % 240) as u16,
                raw_y: (i % 180) as u16,
                on: i % 2 == 0,
            })
            .collect();
        let comments = ["recorded live\nby a test".to_string()];
        let mut w = Writer::new(Vec::new(), Sensor::DAVIS240C, &comments).unwrap();
        w.events(&ev[..20]).unwrap();
        w.events(&ev[20..]).unwrap();
        assert_eq!(w.written(), 50);
        let bytes = w.finish().unwrap();
        let text = String::from_utf8_lossy(&bytes[..120]);
        assert!(text.contains("# recorded live by a test\r\n"), "{text}");
        let (got, skipped) = parse(&bytes, Sensor::DAVIS240C).unwrap();
        assert_eq!(skipped, 0);
        assert_eq!(got.len(), 50);
        for (g, e) in got.iter().zip(&ev) {
            assert_eq!((g.raw_x, g.raw_y, g.on), (e.raw_x, e.raw_y, e.on));
            // The same time line: starts where the file starts, keeps every step.
            assert_eq!(g.t - got[0].t, e.t - ev[0].t);
        }
    }

    #[test]
    fn an_event_that_starts_with_a_hash_byte_is_data_not_header() {
        // Raw y 140 puts 0x23 ('#') in the address's first byte. With raw x 35 a '\n' comes
        // later, after a 0 byte (the text rule ends the header); with raw x 160 the second
        // byte is '\n', so "#\n" looks like a whole header line (the length rule ends it).
        for raw_x in [35, 160] {
            let ev: Vec<RawEvent> = (0..6)
                .map(|i| RawEvent {
                    t: 0x0a0a + i,
                    raw_x: if i == 0 { raw_x } else { 65 },
                    raw_y: 140,
                    on: i % 2 == 0,
                })
                .collect();
            let mut w = Writer::new(Vec::new(), Sensor::DAVIS240C, &[]).unwrap();
            w.events(&ev).unwrap();
            let marked = w.finish().unwrap();
            // Files from other writers may lack jAER's end marker: still read right.
            let marker = format!("{END_OF_HEADER}\r\n");
            let at = marked
                .windows(marker.len())
                .position(|w| w == marker.as_bytes())
                .unwrap();
            let mut unmarked = marked.clone();
            unmarked.drain(at..at + marker.len());
            for bytes in [&marked, &unmarked] {
                let (got, _) = parse(bytes, Sensor::DAVIS240C).unwrap();
                assert_eq!(got.len(), ev.len(), "raw x {raw_x}");
                for (g, e) in got.iter().zip(&ev) {
                    assert_eq!((g.raw_x, g.raw_y, g.on), (e.raw_x, e.raw_y, e.on));
                }
            }
        }
    }

    /// The header as jAER's `AEFileInputStream` reads it: CRLF lines starting with `#`, the
    /// version line first, up to and including the end marker; the data right after it.
    fn jaer_header_rules(bytes: &[u8]) -> Result<usize, Malformed> {
        let mut pos = 0;
        let mut first = true;
        loop {
            if bytes.get(pos) != Some(&b'#') {
                return Err(Malformed(format!(
                    "byte {pos}: header line does not start with '#'"
                )));
            }
            let n = bytes[pos..]
                .windows(2)
                .position(|w| w == b"\r\n")
                .ok_or("a header line has no CRLF")?;
            let line = &bytes[pos..pos + n];
            if line.contains(&b'\n') {
                return Err(Malformed("a bare LF inside the header".into()));
            }
            if first && line != MAGIC.as_bytes() {
                return Err(Malformed("the first line is not the version line".into()));
            }
            first = false;
            pos += n + 2;
            if line == END_OF_HEADER.as_bytes() {
                return Ok(pos);
            }
        }
    }

    #[test]
    fn the_writer_follows_the_header_rules_of_jaers_reader() {
        // The first event's address starts with '#' (raw y 140), as the bundled pick
        // recording's does: without the end marker jAER would read it as header text.
        let ev: Vec<RawEvent> = (0..40)
            .map(|i| RawEvent {
                t: 1000 + i,
                raw_x: 35 + i as u16,
                raw_y: 140,
                on: true,
            })
            .collect();
        let mut w = Writer::new(
            Vec::new(),
            Sensor::DAVIS240C,
            &["a comment\nwith a newline".into()],
        )
        .unwrap();
        w.events(&ev).unwrap();
        let bytes = w.finish().unwrap();
        let data = jaer_header_rules(&bytes).unwrap();
        assert_eq!(bytes[data], b'#', "the test needs a '#' first data byte");
        assert_eq!(bytes.len() - data, ev.len() * 8);
        assert_eq!(header_len(&bytes).unwrap(), data);
        assert_eq!(parse(&bytes, Sensor::DAVIS240C).unwrap().0.len(), ev.len());
    }

    #[test]
    fn malformed_files_give_clear_errors() {
        let e = parse(b"\x00\x01garbage", Sensor::DAVIS240C)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no AEDAT header"), "{e}");
        let e = parse(b"#!AER-DAT3.1\r\n", Sensor::DAVIS240C)
            .unwrap_err()
            .to_string();
        assert!(e.contains("unsupported AEDAT version"), "{e}");
        let e = parse(b"#!AER-DAT4.0\r\n", Sensor::DAVIS240C)
            .unwrap_err()
            .to_string();
        assert!(e.contains("name it .aedat4"), "{e}");
        let e = parse(b"#!AER-DAT2.0\r\n\x00\x00\x00", Sensor::DAVIS240C)
            .unwrap_err()
            .to_string();
        assert!(e.contains("truncated"), "{e}");
        let e = parse(b"#!AER-DAT2.0", Sensor::DAVIS240C)
            .unwrap_err()
            .to_string();
        assert!(e.contains("never ends"), "{e}");
        assert_eq!(
            parse(b"#!AER-DAT2.0\r\n# c\r\n", Sensor::DAVIS240C)
                .unwrap()
                .0
                .len(),
            0
        );
    }
}
