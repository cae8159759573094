//! Opening a recording of any format: [`Recording::open`] chooses the reader by the file's
//! extension (`.npy`, `.aedat`, `.aedat4`, `.raw`, `.mcap`) and checks what it read
//! (coordinates inside the sensor, time never going back); [`open_all`] opens a list. The
//! readers know only the types of [`crate::recording`]; this module knows the readers.

use crate::recording::{Recording, RecordingError};
use crate::sensor::Sensor;
use std::path::{Path, PathBuf};

impl Recording {
    /// Reads a `.npy`, `.aedat`, `.aedat4`, `.raw` or `.mcap` recording, chosen by the file
    /// extension.
    pub fn open(path: &Path, sensor: Sensor) -> Result<Recording, RecordingError> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
            .to_ascii_lowercase();
        let rec = match ext.as_str() {
            "npy" => crate::npy::read_events(path, sensor)?,
            "aedat" => crate::aedat::read(path, sensor)?,
            "aedat4" => crate::aedat4::read(path, sensor)?,
            "mcap" => crate::mcap_events::read(path, sensor)?,
            "raw" => crate::prophesee::read(path, sensor)?,
            _ => {
                return Err(RecordingError::UnknownType {
                    path: path.to_path_buf(),
                });
            }
        };
        rec.check()?;
        Ok(rec)
    }
}

/// Reads every recording of a list, in order (the first bad one stops it with its error).
pub fn open_all(paths: &[PathBuf], sensor: Sensor) -> Result<Vec<Recording>, RecordingError> {
    paths.iter().map(|p| Recording::open(p, sensor)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_extension_is_refused() {
        let err = Recording::open(Path::new("x.txt"), Sensor::DAVIS240C).unwrap_err();
        assert!(err.to_string().contains("unknown recording type"));
    }
}
