//! Reading a whole `.raw` file (from bytes, from a reader in chunks, or from its path as a
//! recording): its header, then its words through one [`super::Decoder`].

use super::decoder::{DecodeCounts, Decoder};
use super::header::{MAX_HEADER_BYTES, RawHeader, parse_header};
use crate::event::Event;
use crate::recording::{Malformed, RawEvent, Recording, RecordingError};
use crate::sensor::Sensor;
use std::io::Read;
use std::path::Path;

/// The events of a `.raw` file: its header, its events in image coordinates, what was
/// passed over.
#[derive(Clone, Debug)]
pub struct RawFile {
    /// What the file's header said.
    pub header: RawHeader,
    /// The sensor it was read as (the header's size, where it gives one, is the same).
    pub sensor: Sensor,
    /// The events in file order, in image coordinates, µs time with the header's `t0`
    /// added.
    pub events: Vec<Event>,
    /// What the decoder framed, passed over and counted.
    pub counts: DecodeCounts,
}

/// Bytes read from a file at a time.
pub(super) const CHUNK_BYTES: usize = 1 << 20;

/// Why a `.raw` stream could not be read.
#[derive(Debug, thiserror::Error)]
pub enum RawError {
    /// The bytes are not a `.raw` file evgest reads (header, a cut word, too many events):
    /// the message says what.
    #[error(transparent)]
    Malformed(#[from] Malformed),
    /// Reading the input failed.
    #[error("cannot read it")]
    Io(#[from] std::io::Error),
}

/// Decodes a whole `.raw` file held in memory (see [`parse_reader`]).
pub fn parse_file(bytes: &[u8], sensor: Sensor) -> Result<RawFile, Malformed> {
    parse_reader(bytes, sensor, bytes.len()).map_err(|e| match e {
        RawError::Malformed(m) => m,
        RawError::Io(e) => Malformed(e.to_string()),
    })
}

/// Decodes a `.raw` file from `input`, a chunk at a time, so memory holds its events and
/// one chunk, never the file: at most [`crate::aedat4::MAX_EVENTS`] events, else an error.
/// When the header names a size, `sensor` must have it; when it names none, `sensor`'s is
/// taken. `size_hint` (the file's length, 0 if unknown) lets the events be reserved at once
/// (a word per event, at most the cap) rather than grown and copied.
pub fn parse_reader(
    mut input: impl std::io::Read,
    sensor: Sensor,
    size_hint: usize,
) -> Result<RawFile, RawError> {
    let mut first = Vec::with_capacity(CHUNK_BYTES);
    (&mut input)
        .take((MAX_HEADER_BYTES + CHUNK_BYTES) as u64)
        .read_to_end(&mut first)?;
    let header = parse_header(&first)?;
    let recorded = match header.size {
        Some((w, h)) => Sensor::of_size(w, h).map_err(|e| Malformed(e.to_string()))?,
        None => sensor,
    };
    crate::recording::check_recorded_size(recorded, sensor)?;
    let mut decoder = Decoder::new(header.version, sensor).with_time_offset(header.t0 as i64);
    let words = size_hint.saturating_sub(header.data_start) / header.version.word_bytes();
    let mut events = crate::huge::with_capacity(words.min(crate::aedat4::MAX_EVENTS));
    let too_many = || {
        Malformed(format!(
            "more than {} events: too long to hold in memory; cut the recording into \
             shorter files (faery, or Metavision's metavision_file_cutter)",
            crate::aedat4::MAX_EVENTS
        ))
    };
    decoder.decode(&first[header.data_start..], &mut events);
    let mut chunk = vec![0u8; CHUNK_BYTES];
    loop {
        if events.len() > crate::aedat4::MAX_EVENTS {
            return Err(too_many().into());
        }
        let n = match input.read(&mut chunk) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e.into()),
        };
        decoder.decode(&chunk[..n], &mut events);
    }
    if decoder.pending_bytes() > 0 {
        return Err(Malformed(format!(
            "truncated: the file ends {} byte(s) into a {}-byte word; the recording was cut \
             off (copy it again)",
            decoder.pending_bytes(),
            header.version.word_bytes()
        ))
        .into());
    }
    Ok(RawFile {
        header,
        sensor,
        events,
        counts: decoder.counts,
    })
}

/// Reads a `.raw` recording as a [`Recording`] (raw fields, as every reader gives).
pub fn read(path: &Path, sensor: Sensor) -> Result<Recording, RecordingError> {
    let io = |source| RecordingError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let size = file.metadata().map_or(0, |m| m.len() as usize);
    let file = match parse_reader(std::io::BufReader::new(file), sensor, size) {
        Ok(f) => f,
        Err(RawError::Io(e)) => return Err(io(e)),
        Err(RawError::Malformed(m)) => return Err(RecordingError::format(path, m)),
    };
    let events = file
        .events
        .iter()
        .map(|e| {
            let (raw_x, raw_y) = sensor.to_raw(e.x, e.y);
            RawEvent {
                t: e.t,
                raw_x,
                raw_y,
                on: e.on != 0,
            }
        })
        .collect();
    let c = file.counts;
    Ok(Recording {
        sensor,
        events,
        source: path.to_path_buf(),
        skipped_words: c.triggers + c.other_words + c.dropped(),
    })
}
