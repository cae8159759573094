//! Recordings: a sensor and its DVS events in raw address fields, read from a file.
//!
//! Readers: EDAT24 `.npy` ([`crate::npy`]), jAER AEDAT 2.0 `.aedat` ([`crate::aedat`]) and
//! iniVation DV AEDAT 4.0 `.aedat4` ([`crate::aedat4`]), Prophesee EVT 2.0/3.0 `.raw`
//! ([`crate::prophesee`]), and the event channel of an MCAP file `.mcap`
//! ([`crate::mcap_events`]).
//! Events stay in raw fields so the replayer can send them exactly as jAER would; image
//! coordinates come from [`Sensor::to_image`], the one conversion every path uses.

use crate::sensor::Sensor;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// One DVS event as a recording stores it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RawEvent {
    /// Sensor time in µs.
    pub t: i64,
    /// jAER's raw x address field; the image column is `width − 1 − raw_x`
    /// ([`Sensor::to_image`]).
    pub raw_x: u16,
    /// jAER's raw y address field (0 = bottom row); the image row is `height − 1 − raw_y`.
    pub raw_y: u16,
    /// Polarity: true = ON, false = OFF.
    pub on: bool,
}

/// A recording held in memory.
#[derive(Clone, Debug)]
pub struct Recording {
    /// The camera the file was read as.
    pub sensor: Sensor,
    /// The DVS events in file order; [`Recording::open`] checks that they lie inside the
    /// sensor and that time never goes back.
    pub events: Vec<RawEvent>,
    /// The file it was read from.
    pub source: PathBuf,
    /// Non-DVS words (APS, IMU, external) that the reader skipped.
    pub skipped_words: u64,
}

/// Why a recording could not be read. Every message names the file and what to do.
#[derive(Debug, Error)]
pub enum RecordingError {
    /// The file could not be read (missing, a directory, no permission): `source` says why.
    #[error("{path}: cannot read the file")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system reported.
        source: std::io::Error,
    },
    /// The file was read but its bytes are not a recording evgest can use.
    #[error("{path}: {msg}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong and where, and what to do when something can be done.
        msg: String,
    },
    /// The extension is not one of `.npy`, `.aedat`, `.aedat4`, `.raw`, `.mcap`: rename or
    /// convert the file.
    #[error(
        "{path}: unknown recording type; expected a .npy (EDAT24 events), .aedat (jAER AEDAT 2.0), .aedat4 (iniVation DV AEDAT 4.0), .raw (Prophesee EVT 2.0/3.0) or .mcap (dvs_msgs/msg/EventArray events) file"
    )]
    UnknownType {
        /// The file.
        path: PathBuf,
    },
}

impl RecordingError {
    pub(crate) fn format(path: &Path, msg: impl std::fmt::Display) -> Self {
        RecordingError::Format {
            path: path.to_path_buf(),
            msg: msg.to_string(),
        }
    }
}

/// What is wrong inside a recording's bytes (a header, a packet, an event); the message
/// says where, and what to do when something can be done.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct Malformed(pub String);

impl From<String> for Malformed {
    fn from(msg: String) -> Malformed {
        Malformed(msg)
    }
}

impl From<&str> for Malformed {
    fn from(msg: &str) -> Malformed {
        Malformed(msg.to_string())
    }
}

/// A file that states its camera's size must have been recorded with `given`'s: else the
/// message names the sensor to pass (files that say their size: `.aedat4`, `.raw`).
pub(crate) fn check_recorded_size(recorded: Sensor, given: Sensor) -> Result<(), Malformed> {
    if recorded.same_size(given) {
        return Ok(());
    }
    Err(Malformed(format!(
        "recorded with a {}×{} camera: pass --sensor {} (not {given})",
        recorded.width(),
        recorded.height(),
        recorded.name()
    )))
}

impl Recording {
    /// Duration from first to last event in µs (0 for fewer than two events).
    pub fn duration_us(&self) -> i64 {
        match (self.events.first(), self.events.last()) {
            (Some(a), Some(b)) => b.t - a.t,
            _ => 0,
        }
    }

    /// Coordinates inside the sensor and time never going back: what replay and framing need.
    pub(crate) fn check(&self) -> Result<(), RecordingError> {
        let (w, h) = (self.sensor.width(), self.sensor.height());
        for (i, e) in self.events.iter().enumerate() {
            if e.raw_x >= w || e.raw_y >= h {
                return Err(RecordingError::format(
                    &self.source,
                    format!(
                        "event {i} at x={} y={} lies outside the {}'s {w}×{h} pixels; \
                         pass the right --sensor",
                        e.raw_x, e.raw_y, self.sensor
                    ),
                ));
            }
            if i > 0 && e.t < self.events[i - 1].t {
                return Err(RecordingError::format(
                    &self.source,
                    format!(
                        "timestamps go back at event {i} ({} µs after {} µs); \
                         split the recording where the camera was reset",
                        e.t,
                        self.events[i - 1].t
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// Where each recording of a back-to-back sequence starts and ends in the joined timeline.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Segment {
    /// The recording's file.
    pub source: PathBuf,
    /// Its first event's time in the joined timeline, µs.
    pub t_start: i64,
    /// Its last event's time in the joined timeline, µs (that event included).
    pub t_end: i64,
}

/// Joins recordings into one continuous stream: each one starts `gap_us` after the previous
/// one's last event. The replayer and the offline framer both call this, so they agree.
pub fn concatenate(recordings: &[Recording], gap_us: i64) -> (Vec<RawEvent>, Vec<Segment>) {
    let mut events = Vec::with_capacity(recordings.iter().map(|r| r.events.len()).sum());
    let mut segments = Vec::new();
    let mut next_start: Option<i64> = None;
    for rec in recordings {
        let Some(first) = rec.events.first() else {
            continue;
        };
        let shift = match next_start {
            None => 0,
            Some(start) => start - first.t,
        };
        events.extend(rec.events.iter().map(|e| RawEvent {
            t: e.t + shift,
            ..*e
        }));
        let (t_start, t_end) = (first.t + shift, rec.events.last().unwrap().t + shift);
        segments.push(Segment {
            source: rec.source.clone(),
            t_start,
            t_end,
        });
        next_start = Some(t_end + gap_us);
    }
    (events, segments)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(ts: &[i64]) -> Recording {
        Recording {
            sensor: Sensor::DAVIS240C,
            events: ts
                .iter()
                .map(|&t| RawEvent {
                    t,
                    raw_x: 1,
                    raw_y: 2,
                    on: true,
                })
                .collect(),
            source: PathBuf::from("r"),
            skipped_words: 0,
        }
    }

    #[test]
    fn concatenation_continues_the_timeline() {
        let (ev, seg) = concatenate(&[rec(&[0, 10]), rec(&[500, 520]), rec(&[])], 1);
        assert_eq!(
            ev.iter().map(|e| e.t).collect::<Vec<_>>(),
            vec![0, 10, 11, 31]
        );
        assert_eq!(seg.len(), 2);
        assert_eq!((seg[1].t_start, seg[1].t_end), (11, 31));
    }

    #[test]
    fn check_rejects_outside_and_backwards() {
        let mut r = rec(&[0, 5]);
        r.events[1].raw_x = 240;
        assert!(r.check().unwrap_err().to_string().contains("outside"));
        let r = rec(&[5, 0]);
        assert!(r.check().unwrap_err().to_string().contains("go back"));
    }
}
