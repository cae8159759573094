//! jAER AEDAT 2.0 recordings: `#` header lines, then big-endian (address, timestamp) pairs.

use crate::recording::{RawEvent, Recording, RecordingError};
use crate::sensor::{AddressKind, Sensor};
use crate::time::TimeUnwrapper;
use std::io::Write;
use std::path::Path;

/// The first header line of an AEDAT 2.0 file.
pub const MAGIC: &str = "#!AER-DAT2.0";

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

/// Parses AEDAT 2.0 bytes into DVS events and the count of skipped non-DVS words.
pub fn parse(bytes: &[u8], sensor: Sensor) -> Result<(Vec<RawEvent>, u64), String> {
    if !bytes.starts_with(b"#!AER-DAT") {
        return Err(format!(
            "no AEDAT header: the file must start with '{MAGIC}' (is it an AEDAT 2.0 recording?)"
        ));
    }
    if bytes.starts_with(b"#!AER-DAT4.0") {
        return Err(
            "this is an AEDAT 4.0 (iniVation DV) recording: name it .aedat4 and evgest reads it"
                .into(),
        );
    }
    if !bytes.starts_with(MAGIC.as_bytes()) {
        let line = bytes.split(|&b| b == b'\n').next().unwrap_or_default();
        return Err(format!(
            "unsupported AEDAT version '{}': evgest reads AEDAT 2.0 (jAER); convert the file with jAER",
            String::from_utf8_lossy(line).trim()
        ));
    }
    let mut pos = 0;
    while pos < bytes.len() && bytes[pos] == b'#' {
        match bytes[pos..].iter().position(|&b| b == b'\n') {
            Some(n) => pos += n + 1,
            None => return Err("the header never ends: a '#' line has no newline".into()),
        }
    }
    let data = &bytes[pos..];
    if !data.len().is_multiple_of(8) {
        return Err(format!(
            "truncated data: {} bytes after the header is not a whole number of 8-byte events \
             ({} bytes left over)",
            data.len(),
            data.len() % 8
        ));
    }
    let mut unwrap = TimeUnwrapper::default();
    let mut events = Vec::with_capacity(data.len() / 8);
    let mut skipped = 0;
    for (i, c) in data.chunks_exact(8).enumerate() {
        let addr = u32::from_be_bytes([c[0], c[1], c[2], c[3]]);
        let ts = i32::from_be_bytes([c[4], c[5], c[6], c[7]]);
        let (t, reset) = unwrap.unwrap(ts);
        if reset {
            return Err(format!(
                "event {i}: the timestamp jumps from the previous one (camera reset?); \
                 split the recording there"
            ));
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
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    write!(
        out,
        "{MAGIC}\r\n# This is a raw AE data file created by evgest\r\n"
    )?;
    write!(out, "# Sensor: {sensor}\r\n")?;
    for e in events {
        let addr = sensor.encode_address(crate::sensor::RawDvs {
            raw_x: e.raw_x,
            raw_y: e.raw_y,
            on: e.on,
        });
        out.write_all(&addr.to_be_bytes())?;
        out.write_all(&(e.t as i32).to_be_bytes())?;
    }
    out.flush()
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
        write(&p, Sensor::Davis240c, &ev).unwrap();
        // Append an APS word and an external event.
        let mut bytes = std::fs::read(&p).unwrap();
        for addr in [1u32 << 31, 1 << 10] {
            bytes.extend_from_slice(&addr.to_be_bytes());
            bytes.extend_from_slice(&12i32.to_be_bytes());
        }
        let (got, skipped) = parse(&bytes, Sensor::Davis240c).unwrap();
        assert_eq!(got, ev);
        assert_eq!(skipped, 2);
        let r = read(&p, Sensor::Davis240c).unwrap();
        assert_eq!(r.events, ev);
    }

    #[test]
    fn malformed_files_give_clear_errors() {
        let e = parse(b"\x00\x01garbage", Sensor::Davis240c).unwrap_err();
        assert!(e.contains("no AEDAT header"), "{e}");
        let e = parse(b"#!AER-DAT3.1\r\n", Sensor::Davis240c).unwrap_err();
        assert!(e.contains("unsupported AEDAT version"), "{e}");
        let e = parse(b"#!AER-DAT4.0\r\n", Sensor::Davis240c).unwrap_err();
        assert!(e.contains("name it .aedat4"), "{e}");
        let e = parse(b"#!AER-DAT2.0\r\n\x00\x00\x00", Sensor::Davis240c).unwrap_err();
        assert!(e.contains("truncated"), "{e}");
        let e = parse(b"#!AER-DAT2.0", Sensor::Davis240c).unwrap_err();
        assert!(e.contains("never ends"), "{e}");
        assert_eq!(
            parse(b"#!AER-DAT2.0\r\n# c\r\n", Sensor::Davis240c)
                .unwrap()
                .0
                .len(),
            0
        );
    }
}
