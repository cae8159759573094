//! EDAT24 `.npy` events: an integer array of shape (4, N) with rows x, y, ts, pol, read and
//! written; and [`F32Writer`], a float32 array streamed to disk one row at a time (training
//! windows too many to hold in memory).
//!
//! The rows hold jAER's raw address fields: x is *not* flipped and y counts from the bottom,
//! so the reader keeps them raw and [`crate::sensor::Sensor::to_image`] does the rest.

use crate::recording::{RawEvent, Recording, RecordingError};
use crate::sensor::Sensor;
use ndarray::Array2;
use ndarray_npy::{ReadNpyError, ReadNpyExt};
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::Path;

const EXPECTED: &str = "expected an EDAT24 events file: an int32 (or int64) array of shape (4, N) \
                        with rows x, y, ts (µs), pol";

/// Reads an EDAT24 `*_events.npy` file.
pub fn read_events(path: &Path, sensor: Sensor) -> Result<Recording, RecordingError> {
    let file = File::open(path).map_err(|source| RecordingError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    read_events_from(BufReader::new(file), path, sensor)
}

/// Reads EDAT24 events from any seekable reader (`path` names the source in errors).
pub fn read_events_from(
    mut reader: impl Read + Seek,
    path: &Path,
    sensor: Sensor,
) -> Result<Recording, RecordingError> {
    let io = |source| RecordingError::Io {
        path: path.to_path_buf(),
        source,
    };
    // A header may declare more data than the file holds (truncated, or hostile): check
    // before anything is allocated for it.
    if let Some(declared) = declared_bytes(&mut reader).map_err(io)? {
        let total = reader.seek(SeekFrom::End(0)).map_err(io)?;
        let held = total.saturating_sub(declared.header);
        if declared.header > total || declared.data > held {
            return Err(RecordingError::format(
                path,
                format!(
                    "{EXPECTED}; the header declares {} bytes of header and data but the file \
                     holds {total}: the file is truncated",
                    declared.header.saturating_add(declared.data)
                ),
            ));
        }
    }
    reader.rewind().map_err(io)?;
    let rows: Array2<i64> = match Array2::<i32>::read_npy(&mut reader) {
        Ok(a) => a.mapv(i64::from),
        Err(ReadNpyError::WrongDescriptor(_)) => {
            reader.rewind().map_err(io)?;
            Array2::<i64>::read_npy(&mut reader).map_err(|e| bad(path, e))?
        }
        Err(e) => return Err(bad(path, e)),
    };
    if rows.nrows() != 4 {
        return Err(RecordingError::format(
            path,
            format!("{EXPECTED}; this array has shape {:?}", rows.shape()),
        ));
    }
    let mut events = Vec::with_capacity(rows.ncols());
    for (i, col) in rows.columns().into_iter().enumerate() {
        let (x, y, t, p) = (col[0], col[1], col[2], col[3]);
        let field = |v: i64, name: &str| {
            u16::try_from(v).map_err(|_| {
                RecordingError::format(
                    path,
                    format!("event {i}: {name}={v} is not a pixel coordinate"),
                )
            })
        };
        let on = match p {
            0 => false,
            1 => true,
            _ => {
                return Err(RecordingError::format(
                    path,
                    format!("event {i}: pol={p}; EDAT24 polarity is 0 (OFF) or 1 (ON)"),
                ));
            }
        };
        events.push(RawEvent {
            t,
            raw_x: field(x, "x")?,
            raw_y: field(y, "y")?,
            on,
        });
    }
    Ok(Recording {
        sensor,
        events,
        source: path.to_path_buf(),
        skipped_words: 0,
    })
}

/// Header length and data size a `.npy` header declares, when it can be read.
struct Declared {
    header: u64,
    data: u64,
}

fn declared_bytes(r: &mut impl Read) -> std::io::Result<Option<Declared>> {
    let mut pre = [0u8; 10];
    if r.read_exact(&mut pre).is_err() || &pre[..6] != b"\x93NUMPY" {
        return Ok(None);
    }
    let (len, start) = if pre[6] == 1 {
        (u16::from_le_bytes([pre[8], pre[9]]) as usize, 10)
    } else {
        let mut more = [0u8; 2];
        if r.read_exact(&mut more).is_err() {
            return Ok(None);
        }
        (
            u32::from_le_bytes([pre[8], pre[9], more[0], more[1]]) as usize,
            12,
        )
    };
    if len > 1 << 20 {
        // No real header is this long; let the size check below refuse what the file lacks.
        return Ok(Some(Declared {
            header: (start + len) as u64,
            data: 0,
        }));
    }
    let mut text = vec![0u8; len];
    if r.read_exact(&mut text).is_err() {
        return Ok(None);
    }
    let text = String::from_utf8_lossy(&text);
    let item: u64 = if text.contains("8'") {
        8
    } else if text.contains("4'") {
        4
    } else {
        1
    };
    let Some(shape) = text
        .split("'shape':")
        .nth(1)
        .and_then(|t| t.split(')').next())
    else {
        return Ok(None);
    };
    let mut data = item;
    for dim in shape
        .trim()
        .trim_start_matches('(')
        .split(',')
        .map(str::trim)
        .filter(|d| !d.is_empty())
    {
        let Ok(d) = dim.parse::<u64>() else {
            return Ok(None);
        };
        data = data.saturating_mul(d);
    }
    Ok(Some(Declared {
        header: (start + len) as u64,
        data,
    }))
}

fn bad(path: &Path, e: ReadNpyError) -> RecordingError {
    let why = match e {
        ReadNpyError::WrongNdim(_, n) => format!("the array has {n} dimensions"),
        ReadNpyError::WrongDescriptor(d) => format!("its element type is {d}"),
        ReadNpyError::MissingData => "the file is truncated".to_string(),
        other => other.to_string(),
    };
    RecordingError::format(path, format!("{EXPECTED}; {why}"))
}

/// Writes events as EDAT24 does: int32 `(4, N)`, rows raw x, y, ts (µs from the first
/// event, which is 0), pol (1 = ON).
pub fn write_events(path: &Path, events: &[RawEvent]) -> std::io::Result<()> {
    let n = events.len();
    let t0 = events.first().map_or(0, |e| e.t);
    let mut a = Array2::<i32>::zeros((4, n));
    for (i, e) in events.iter().enumerate() {
        a[(0, i)] = e.raw_x as i32;
        a[(1, i)] = e.raw_y as i32;
        a[(2, i)] = (e.t - t0).clamp(i32::MIN as i64, i32::MAX as i64) as i32;
        a[(3, i)] = e.on as i32;
    }
    ndarray_npy::write_npy(path, &a).map_err(std::io::Error::other)
}

/// A little-endian float32 `.npy` array of a fixed shape, written row by row (a row is
/// everything after the first axis), so its size is bounded by the disk, not by memory.
/// [`F32Writer::finish`] checks that exactly `shape[0]` rows were written.
pub struct F32Writer<W: std::io::Write> {
    out: W,
    row: usize,
    rows_left: usize,
}

impl<W: std::io::Write> F32Writer<W> {
    /// Writes the header of an array of `shape`.
    pub fn new(mut out: W, shape: &[usize]) -> std::io::Result<F32Writer<W>> {
        let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
        let tuple = match dims.len() {
            1 => format!("({},)", dims[0]),
            _ => format!("({})", dims.join(", ")),
        };
        let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {tuple}, }}");
        // Magic (6) + version (2) + length (2) + header + newline, padded to 64 bytes.
        while (10 + header.len() + 1) % 64 != 0 {
            header.push(' ');
        }
        header.push('\n');
        out.write_all(b"\x93NUMPY\x01\x00")?;
        out.write_all(&(header.len() as u16).to_le_bytes())?;
        out.write_all(header.as_bytes())?;
        Ok(F32Writer {
            out,
            row: shape.iter().skip(1).product(),
            rows_left: shape.first().copied().unwrap_or(0),
        })
    }

    /// Appends values; a row may come in several pieces.
    pub fn write(&mut self, values: &[f32]) -> std::io::Result<()> {
        let mut bytes = Vec::with_capacity(values.len() * 4);
        for v in values {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        self.out.write_all(&bytes)?;
        Ok(())
    }

    /// Marks one row as complete.
    pub fn end_row(&mut self) {
        self.rows_left = self.rows_left.saturating_sub(1);
    }

    /// Flushes; an array with rows missing is an error (its header would lie).
    pub fn finish(mut self) -> std::io::Result<W> {
        if self.rows_left != 0 {
            return Err(std::io::Error::other(format!(
                "{} rows of {} values missing",
                self.rows_left, self.row
            )));
        }
        self.out.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn f32_writer_makes_a_file_ndarray_npy_reads() {
        let mut w = super::F32Writer::new(Vec::new(), &[2, 3]).unwrap();
        w.write(&[1.0, 2.0]).unwrap();
        w.write(&[3.0]).unwrap();
        w.end_row();
        w.write(&[4.0, 5.0, 6.0]).unwrap();
        w.end_row();
        let bytes = w.finish().unwrap();
        assert_eq!((bytes.len() - 24) % 64, 0);
        let a = ndarray::Array2::<f32>::read_npy(std::io::Cursor::new(bytes)).unwrap();
        assert_eq!(a, ndarray::arr2(&[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]));
        let mut w = super::F32Writer::new(Vec::new(), &[2, 1]).unwrap();
        w.write(&[1.0]).unwrap();
        w.end_row();
        assert!(
            w.finish()
                .unwrap_err()
                .to_string()
                .contains("1 rows of 1 values missing")
        );
        let empty = super::F32Writer::new(Vec::new(), &[0, 15])
            .unwrap()
            .finish()
            .unwrap();
        assert_eq!(
            ndarray::Array2::<f32>::read_npy(std::io::Cursor::new(empty))
                .unwrap()
                .dim(),
            (0, 15)
        );
    }

    #[test]
    fn written_events_read_back() {
        use super::*;
        let p = std::env::temp_dir().join(format!("evgest-npy-{}_events.npy", std::process::id()));
        let ev = vec![
            RawEvent {
                t: 0,
                raw_x: 3,
                raw_y: 170,
                on: true,
            },
            RawEvent {
                t: 250,
                raw_x: 239,
                raw_y: 0,
                on: false,
            },
        ];
        write_events(&p, &ev).unwrap();
        assert_eq!(read_events(&p, Sensor::DAVIS240C).unwrap().events, ev);
        std::fs::remove_file(p).unwrap();
    }

    use super::*;
    use ndarray::array;
    use ndarray_npy::write_npy;

    fn tmp(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("evgest-npy-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    #[test]
    fn reads_int32_and_int64() {
        let p = tmp("ok32.npy");
        write_npy(&p, &array![[1i32, 2], [3, 4], [10, 20], [0, 1]]).unwrap();
        let r = read_events(&p, Sensor::DAVIS240C).unwrap();
        assert_eq!(
            r.events[1],
            RawEvent {
                t: 20,
                raw_x: 2,
                raw_y: 4,
                on: true
            }
        );
        let p = tmp("ok64.npy");
        write_npy(&p, &array![[1i64], [3], [10], [0]]).unwrap();
        assert_eq!(read_events(&p, Sensor::DAVIS240C).unwrap().events.len(), 1);
    }

    #[test]
    fn malformed_files_give_clear_errors() {
        let p = tmp("shape.npy");
        write_npy(&p, &array![[1i32, 2], [3, 4]]).unwrap();
        let e = read_events(&p, Sensor::DAVIS240C).unwrap_err().to_string();
        assert!(e.contains("shape [2, 2]") && e.contains("(4, N)"), "{e}");

        let p = tmp("dtype.npy");
        write_npy(&p, &array![[1f32], [3.], [1.], [0.]]).unwrap();
        let e = read_events(&p, Sensor::DAVIS240C).unwrap_err().to_string();
        assert!(e.contains("element type"), "{e}");

        let p = tmp("ndim.npy");
        write_npy(&p, &array![1i32, 2, 3]).unwrap();
        let e = read_events(&p, Sensor::DAVIS240C).unwrap_err().to_string();
        assert!(e.contains("1 dimensions"), "{e}");

        let p = tmp("trunc.npy");
        write_npy(&p, &array![[1i32, 2], [3, 4], [10, 20], [0, 1]]).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() - 3]).unwrap();
        let e = read_events(&p, Sensor::DAVIS240C).unwrap_err().to_string();
        assert!(e.contains("truncated"), "{e}");

        let p = tmp("pol.npy");
        write_npy(&p, &array![[1i32], [3], [10], [7]]).unwrap();
        let e = read_events(&p, Sensor::DAVIS240C).unwrap_err().to_string();
        assert!(e.contains("pol=7"), "{e}");

        // A header that declares far more data than there is must not allocate it.
        let p = tmp("huge.npy");
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        let header = "{'descr': '<i4', 'fortran_order': False, 'shape': (4, 1000000000), }";
        let padded = format!("{header:<118}\n");
        bytes.extend_from_slice(&(padded.len() as u16).to_le_bytes());
        bytes.extend_from_slice(padded.as_bytes());
        bytes.extend_from_slice(&[0u8; 64]);
        std::fs::write(&p, &bytes).unwrap();
        let e = read_events(&p, Sensor::DAVIS240C).unwrap_err().to_string();
        assert!(
            e.contains("declares 16000000129 bytes") && e.contains("truncated"),
            "{e}"
        );

        let p = tmp("garbage.npy");
        std::fs::write(&p, b"not a numpy file at all").unwrap();
        assert!(read_events(&p, Sensor::DAVIS240C).is_err());
        let e = read_events(&tmp("missing.npy"), Sensor::DAVIS240C)
            .unwrap_err()
            .to_string();
        assert!(e.contains("cannot read"), "{e}");
    }
}
