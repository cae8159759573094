//! The ASCII header of a `.raw` file: `%` lines up to the first that is not one (with or
//! without Prophesee's `% end`), the EVT version and the sensor's size they state.

use crate::recording::Malformed;

/// The word formats of a `.raw` file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EvtVersion {
    /// EVT 2.0: 32-bit words.
    Evt2,
    /// EVT 3.0: 16-bit vectorised words.
    Evt3,
}

impl EvtVersion {
    /// Bytes per word.
    pub fn word_bytes(self) -> usize {
        match self {
            EvtVersion::Evt2 => 4,
            EvtVersion::Evt3 => 2,
        }
    }

    /// The name Prophesee's headers and ROS 2's event packets use (`evt2`, `evt3`).
    pub fn name(self) -> &'static str {
        match self {
            EvtVersion::Evt2 => "evt2",
            EvtVersion::Evt3 => "evt3",
        }
    }
}

/// What a `.raw` file's header says.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RawHeader {
    /// The word format, from `% evt` or `% format`.
    pub version: EvtVersion,
    /// `(width, height)` from `% geometry` or `% format`, if the header gives one.
    pub size: Option<(u16, u16)>,
    /// Where the words begin.
    pub data_start: usize,
    /// Whether it ended with `% end` (Prophesee's own files) rather than at the first
    /// line that is not a header line (faery's).
    pub end_marker: bool,
    /// `% t0 N`: µs that faery took off every timestamp (its `zero_t0`), added back.
    pub t0: u64,
}

/// The longest header evgest reads: Prophesee's run to a few hundred bytes.
pub const MAX_HEADER_BYTES: usize = 64 * 1024;

/// Reads a `.raw` file's header.
pub fn parse_header(bytes: &[u8]) -> Result<RawHeader, Malformed> {
    let mut pos = 0;
    let mut version = None;
    let mut geometry = None;
    let mut format_size = None;
    let mut end_marker = false;
    let mut t0 = 0;
    while pos < bytes.len() && bytes[pos] == b'%' {
        let len = match header_line_len(&bytes[pos..]) {
            Line::Text(len) if pos + len <= MAX_HEADER_BYTES => len,
            Line::Text(_) | Line::TooLong => {
                return Err(Malformed(format!(
                    "the header runs past {MAX_HEADER_BYTES} bytes; this is not a Prophesee \
                     .raw file"
                )));
            }
            Line::Binary => break, // a '%' that begins binary data, not a line
        };
        let line = std::str::from_utf8(&bytes[pos + 1..pos + len - 1])
            .expect("header lines are ASCII")
            .trim();
        pos += len;
        if line == "end" {
            end_marker = true;
            break;
        }
        let (key, value) = line.split_once(' ').unwrap_or((line, ""));
        match key {
            "evt" => {
                version = Some(match value.trim() {
                    "2.0" => EvtVersion::Evt2,
                    "3.0" => EvtVersion::Evt3,
                    other => return Err(unsupported_version(other)),
                })
            }
            "format" => {
                let mut fields = value.trim().split(';');
                let name = fields.next().unwrap_or("");
                let v = match name {
                    "EVT2" => EvtVersion::Evt2,
                    "EVT3" => EvtVersion::Evt3,
                    other => return Err(unsupported_version(other)),
                };
                if version.is_some_and(|known| known != v) {
                    return Err(Malformed(format!(
                        "the header names two event formats (`% evt` and `% format {name}`)"
                    )));
                }
                version = Some(v);
                let (mut w, mut h) = (None, None);
                for field in fields {
                    match field.split_once('=') {
                        Some(("width", n)) => w = Some(parse_side(n, "width")?),
                        Some(("height", n)) => h = Some(parse_side(n, "height")?),
                        _ => {}
                    }
                }
                if let (Some(w), Some(h)) = (w, h) {
                    format_size = Some((w, h));
                }
            }
            "t0" => {
                t0 = value
                    .trim()
                    .parse::<u64>()
                    .ok()
                    .filter(|&t| t < 1 << 53)
                    .ok_or_else(|| Malformed(format!("`% t0 {value}` is not a time in µs")))?;
            }
            "geometry" => {
                let (w, h) = value.trim().split_once('x').ok_or_else(|| {
                    Malformed(format!("`% geometry {value}` is not WIDTHxHEIGHT"))
                })?;
                geometry = Some((parse_side(w, "width")?, parse_side(h, "height")?));
            }
            _ => {}
        }
    }
    let version = version.ok_or_else(|| {
        Malformed(
            "no `% evt 2.0|3.0` or `% format EVT2|EVT3` header line: this is not a Prophesee \
             EVT 2.0 or 3.0 .raw file (EVT 2.1 and older formats: convert with Metavision's \
             metavision_file_to_raw or faery)"
                .into(),
        )
    })?;
    if let (Some(g), Some(f)) = (geometry, format_size)
        && g != f
    {
        return Err(Malformed(format!(
            "the header gives two sizes: `% geometry {}x{}` and `% format …;width={};height={}`",
            g.0, g.1, f.0, f.1
        )));
    }
    Ok(RawHeader {
        version,
        size: geometry.or(format_size),
        data_start: pos,
        end_marker,
        t0,
    })
}

/// What begins with a `%`.
pub(super) enum Line {
    /// A header line of this length (with its `\n`).
    Text(usize),
    /// Printable text with no line feed within [`MAX_HEADER_BYTES`].
    TooLong,
    /// Not a line: binary data that begins with the byte `%`.
    Binary,
}

/// Whether `bytes` begins with a header line: a `%` then printable ASCII (a `\r` before the
/// `\n` allowed).
pub(super) fn header_line_len(bytes: &[u8]) -> Line {
    let limit = bytes.len().min(MAX_HEADER_BYTES + 1);
    for (i, &b) in bytes[..limit].iter().enumerate().skip(1) {
        match b {
            b'\n' => return Line::Text(i + 1),
            b'\r' | b'\t' | 0x20..=0x7E => {}
            _ => return Line::Binary,
        }
    }
    if limit > MAX_HEADER_BYTES {
        Line::TooLong
    } else {
        Line::Binary
    }
}

pub(super) fn parse_side(n: &str, what: &str) -> Result<u16, Malformed> {
    n.trim()
        .parse::<u16>()
        .ok()
        .filter(|&v| (1..=crate::sensor::MAX_SIDE).contains(&v))
        .ok_or_else(|| {
            Malformed(format!(
                "the header's {what} `{n}` is not 1..={} pixels",
                crate::sensor::MAX_SIDE
            ))
        })
}

pub(super) fn unsupported_version(v: &str) -> Malformed {
    Malformed(format!(
        "event format `{v}`: evgest reads EVT 2.0 and EVT 3.0 (convert others with \
         Metavision's metavision_file_to_raw or faery)"
    ))
}
