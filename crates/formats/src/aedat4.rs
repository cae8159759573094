//! iniVation AEDAT 4.0 recordings (DV, dv-processing), read for replay and offline use.
//!
//! Layout, as DV writes it (checked against a real DAVIS346 file, see
//! `crates/formats/tests/fixtures/aedat4/`):
//!
//! - the line `#!AER-DAT4.0\r\n`;
//! - a size-prefixed `Ioheader` flatbuffer (identifier `IOHE`): the compression of every
//!   packet, where the file data table starts (or -1), and an XML description of the
//!   streams (per stream id: `typeIdentifier` `EVTS`/`FRME`/`IMUS`/`TRIG`, `sizeX`, `sizeY`);
//! - packets: int32 LE stream id, int32 LE byte size, then a size-prefixed flatbuffer,
//!   compressed as the header says (LZ4 frame or zstd frame);
//! - optionally the file data table (an index DV uses for seeking), where reading stops.
//!
//! Only DVS events are kept (`EventPacket { elements: [Event { t, x, y, on }] }`); frame, IMU
//! and trigger packets are skipped without decompressing them and counted, one per packet,
//! in [`Recording::skipped_words`]. A file with several event streams (a stereo rig) gives
//! the one with the lowest stream id; the others are counted as skipped too.
//!
//! Coordinates: DV gives image coordinates (origin top-left, as displayed), while a
//! [`Recording`] holds jAER's raw address fields. The reader stores
//! `Sensor::to_raw(x, y)`, so [`Sensor::to_image`] gives back DV's `(x, y)` and a replay over
//! the jAER protocol shows the same picture. Times stay DV's absolute int64 µs.
//!
//! The file is untrusted input: every size is checked against the bytes that are there,
//! each packet decompresses to at most [`MAX_PACKET_BYTES`] and a recording holds at most
//! [`MAX_EVENTS`] events, so a hostile or truncated file gives an error, never a panic or an
//! unbounded allocation. Flatbuffers are checked with the `flatbuffers` verifier before any
//! field is read.

use crate::recording::Malformed;
use crate::recording::{RawEvent, Recording, RecordingError};
use crate::sensor::Sensor;
use flatbuffers::{
    Follow, ForwardsUOffset, InvalidFlatbuffer, SimpleToVerifyInSlice, Table, Vector, Verifiable,
    Verifier,
};
use std::borrow::Cow;
use std::io::Read;
use std::path::Path;

/// The first line of an AEDAT 4.0 file.
pub const MAGIC: &[u8] = b"#!AER-DAT4.0\r\n";

/// The most bytes one packet may decompress to (64 MiB: 4 M events; DV writes packets of a
/// few thousand events). A packet beyond it is refused rather than held in memory.
pub const MAX_PACKET_BYTES: usize = 64 << 20;

/// The most events one recording may hold (2^27, 2 GiB in memory): compressed packets can
/// expand a small file a hundredfold, so the count is capped, not only the file size.
pub const MAX_EVENTS: usize = 1 << 27;

/// How the packets of a file are compressed (the `Ioheader`'s `compression` field).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Compression {
    /// Code 0: packets are stored uncompressed.
    None,
    /// Code 1: each packet is an LZ4 frame.
    Lz4,
    /// Code 2: an LZ4 frame written at a higher compression level; read as
    /// [`Compression::Lz4`] is.
    Lz4High,
    /// Code 3: each packet is a zstd frame.
    Zstd,
    /// Code 4: a zstd frame written at a higher compression level; read as
    /// [`Compression::Zstd`] is.
    ZstdHigh,
}

impl Compression {
    fn from_code(code: i32) -> Option<Compression> {
        Some(match code {
            0 => Compression::None,
            1 => Compression::Lz4,
            2 => Compression::Lz4High,
            3 => Compression::Zstd,
            4 => Compression::ZstdHigh,
            _ => return None,
        })
    }
}

/// One stream of the file's description.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Stream {
    /// The stream's id: the name of its `outInfo` node, and the int32 that starts each of
    /// its packets.
    pub id: i32,
    /// `EVTS` (events), `FRME` (frames), `IMUS`, `TRIG`, …
    pub type_identifier: String,
    /// `sizeX`, `sizeY` of the stream's `info` node, where given.
    pub size: Option<(i64, i64)>,
}

/// What [`parse`] found besides the events.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Parsed {
    /// The events of the event stream (the lowest `EVTS` id), in file order: raw address
    /// fields (`Sensor::to_raw` of DV's image coordinates) and DV's absolute µs times.
    pub events: Vec<RawEvent>,
    /// The event stream's resolution, as the file gives it.
    pub sensor: Sensor,
    /// How the header says every packet is compressed.
    pub compression: Compression,
    /// Every stream the header's description lists, in the order it lists them.
    pub streams: Vec<Stream>,
    /// Packets of other streams (frames, IMU, triggers, further event streams), not read.
    pub skipped_packets: u64,
    /// Event packets read.
    pub event_packets: u64,
}

/// Reads an AEDAT 4.0 file recorded with `sensor`'s resolution.
pub fn read(path: &Path, sensor: Sensor) -> Result<Recording, RecordingError> {
    let bytes = std::fs::read(path).map_err(|source| RecordingError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let parsed = parse(&bytes, sensor).map_err(|msg| RecordingError::format(path, msg))?;
    Ok(Recording {
        sensor,
        events: parsed.events,
        source: path.to_path_buf(),
        skipped_words: parsed.skipped_packets,
    })
}

/// Parses the bytes of an AEDAT 4.0 file; `sensor` must match the resolution it records.
pub fn parse(bytes: &[u8], sensor: Sensor) -> Result<Parsed, Malformed> {
    let header = Header::parse(bytes)?;
    let events_stream = header
        .streams
        .iter()
        .filter(|s| s.type_identifier == "EVTS")
        .min_by_key(|s| s.id)
        .ok_or_else(|| {
            format!(
                "the file has no event stream (typeIdentifier EVTS), only {}: \
                 evgest needs DVS events",
                describe_streams(&header.streams)
            )
        })?;
    let recorded = recorded_sensor(events_stream)?;
    crate::recording::check_recorded_size(recorded, sensor)?;
    let mut parsed = Parsed {
        events: Vec::new(),
        sensor,
        compression: header.compression,
        streams: header.streams.clone(),
        skipped_packets: 0,
        event_packets: 0,
    };
    let end = header.data_end;
    let mut pos = header.data_start;
    let mut index = 0u64;
    while pos < end {
        let start = pos;
        if end - pos < 8 {
            return Err(Malformed(format!(
                "truncated: packet {index} at byte {pos} has only {} of its 8 header bytes; \
                 the recording was cut off (copy it again, or re-export it from DV)",
                end - pos
            )));
        }
        let id = i32::from_le_bytes(bytes[pos..pos + 4].try_into().unwrap());
        let size = i32::from_le_bytes(bytes[pos + 4..pos + 8].try_into().unwrap());
        let body_start = pos + 8;
        let left = end - body_start;
        if size < 0 || size as usize > left {
            return Err(Malformed(format!(
                "truncated or damaged: packet {index} at byte {pos} claims {size} bytes \
                 but only {left} remain{}; copy the recording again, or re-export it from DV",
                if header.data_end < bytes.len() {
                    " before the file data table"
                } else {
                    ""
                }
            )));
        }
        let body = &bytes[body_start..body_start + size as usize];
        pos = body_start + size as usize;
        if id == events_stream.id {
            read_event_packet(
                body,
                header.compression,
                index,
                recorded,
                &mut parsed.events,
            )?;
            parsed.event_packets += 1;
        } else if header.streams.iter().any(|s| s.id == id) {
            parsed.skipped_packets += 1;
        } else {
            return Err(Malformed(format!(
                "damaged: packet {index} at byte {start} belongs to stream {id}, which the \
                 description does not list (it lists {})",
                describe_streams(&header.streams)
            )));
        }
        index += 1;
    }
    Ok(parsed)
}

/// The sensor an event stream's `sizeX`/`sizeY` name.
fn recorded_sensor(stream: &Stream) -> Result<Sensor, Malformed> {
    let Some((w, h)) = stream.size else {
        return Err(Malformed(format!(
            "the description gives no sizeX/sizeY for event stream {}; \
             evgest needs the camera's resolution",
            stream.id
        )));
    };
    u16::try_from(w)
        .ok()
        .zip(u16::try_from(h).ok())
        .ok_or_else(|| format!("event stream {} comes from a {w}×{h} camera", stream.id))
        .and_then(|(w, h)| {
            Sensor::of_size(w, h).map_err(|e| format!("event stream {}: {e}", stream.id))
        })
        .map_err(Malformed)
}

fn describe_streams(streams: &[Stream]) -> String {
    if streams.is_empty() {
        return "no streams".into();
    }
    streams
        .iter()
        .map(|s| format!("{} ({})", s.id, s.type_identifier))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The parsed file header and where the packets lie.
struct Header {
    compression: Compression,
    streams: Vec<Stream>,
    /// First byte of the first packet.
    data_start: usize,
    /// One past the last packet byte: the file data table, or the end of the file.
    data_end: usize,
}

impl Header {
    fn parse(bytes: &[u8]) -> Result<Header, Malformed> {
        if bytes.len() < MAGIC.len() && MAGIC.starts_with(bytes) && !bytes.is_empty() {
            return Err(Malformed(
                "truncated: the file ends inside its first line".into(),
            ));
        }
        if !bytes.starts_with(MAGIC) {
            let line = bytes.split(|&b| b == b'\n').next().unwrap_or_default();
            let line = String::from_utf8_lossy(&line[..line.len().min(40)]);
            return Err(if line.starts_with("#!AER-DAT") {
                format!(
                    "unsupported AEDAT version '{}': a .aedat4 file must start with \
                     '#!AER-DAT4.0' (rename AEDAT 2.0 files to .aedat)",
                    line.trim()
                )
                .into()
            } else {
                "not an AEDAT 4.0 file: it must start with '#!AER-DAT4.0' \
                 (is it a DV recording?)"
                    .into()
            });
        }
        let rest = &bytes[MAGIC.len()..];
        if rest.len() < 4 {
            return Err(Malformed(
                "truncated: the file ends before its header's size".into(),
            ));
        }
        let size = u32::from_le_bytes(rest[..4].try_into().unwrap()) as usize;
        if size > rest.len() - 4 {
            return Err(Malformed(format!(
                "truncated: the header claims {size} bytes but only {} follow",
                rest.len() - 4
            )));
        }
        let (compression, streams, table) = parse_ioheader(&rest[..4 + size])?;
        let data_start = MAGIC.len() + 4 + size;
        let data_end = if table < 0 {
            bytes.len()
        } else if (table as u64) < data_start as u64 || table as u64 > bytes.len() as u64 {
            return Err(Malformed(format!(
                "truncated or damaged: the header puts the file data table at byte {table} \
                 but the packets start at byte {data_start} and the file has {} bytes; \
                 copy the recording again",
                bytes.len()
            )));
        } else {
            table as usize
        };
        Ok(Header {
            compression,
            streams,
            data_start,
            data_end,
        })
    }
}

/// A size-prefixed `Ioheader` flatbuffer (with its 4-byte size): the packets' compression,
/// the streams it describes and where the file data table is (-1: none). A file and DV's
/// network stream both begin with one.
pub(crate) fn parse_ioheader(buf: &[u8]) -> Result<(Compression, Vec<Stream>, i64), Malformed> {
    if !has_identifier(buf, b"IOHE") {
        return Err("damaged header: its flatbuffer is not an Ioheader (identifier IOHE)".into());
    }
    let ioheader = flatbuffers::size_prefixed_root::<Ioheader>(buf)
        .map_err(|e| Malformed(format!("damaged header: {}", flatbuffer_error(&e))))?;
    let code = ioheader.compression();
    let compression = Compression::from_code(code).ok_or_else(|| {
        format!(
            "the header names compression {code}, which AEDAT 4.0 does not define \
             (0 none, 1–2 LZ4, 3–4 zstd)"
        )
    })?;
    let description = ioheader
        .description()
        .ok_or("the header has no stream description")?;
    let streams = parse_description(description)?;
    Ok((compression, streams, ioheader.file_data_position()))
}

/// The event stream a header describes (the lowest id of type `EVTS`) and its sensor.
pub(crate) fn event_stream(streams: &[Stream]) -> Result<(i32, Sensor), Malformed> {
    let stream = streams
        .iter()
        .filter(|s| s.type_identifier == "EVTS")
        .min_by_key(|s| s.id)
        .ok_or_else(|| {
            format!(
                "the stream has no events (typeIdentifier EVTS), only {}: evgest needs DVS \
                 events",
                describe_streams(streams)
            )
        })?;
    Ok((stream.id, recorded_sensor(stream)?))
}

/// Whether a size-prefixed flatbuffer carries this file identifier (bytes 8..12).
/// `flatbuffers::buffer_has_identifier` panics on a short buffer, so this checks by hand.
fn has_identifier(buf: &[u8], ident: &[u8; 4]) -> bool {
    buf.get(8..12) == Some(&ident[..])
}

fn flatbuffer_error(e: &InvalidFlatbuffer) -> String {
    // The verifier's message is precise but long (it carries a trace); its first line says it.
    e.to_string().lines().next().unwrap_or_default().to_string()
}

/// Decompresses one packet, checks it is an event packet and appends its events as raw
/// fields. `index` names the packet in errors.
pub(crate) fn read_event_packet(
    body: &[u8],
    compression: Compression,
    index: u64,
    sensor: Sensor,
    out: &mut Vec<RawEvent>,
) -> Result<(), Malformed> {
    let data =
        decompress(body, compression).map_err(|e| Malformed(format!("packet {index}: {e}")))?;
    if !has_identifier(&data, b"EVTS") {
        return Err(Malformed(format!(
            "damaged: packet {index} of the event stream is not an event packet \
             (identifier EVTS)"
        )));
    }
    let packet = flatbuffers::size_prefixed_root::<EventPacket>(&data)
        .map_err(|e| Malformed(format!("damaged: packet {index}: {}", flatbuffer_error(&e))))?;
    let Some(elements) = packet.elements() else {
        return Ok(());
    };
    if out.len() + elements.len() > MAX_EVENTS {
        return Err(Malformed(format!(
            "more than {MAX_EVENTS} events: too long to hold in memory; \
             cut the recording into shorter files"
        )));
    }
    out.reserve(elements.len());
    let (w, h) = (sensor.width() as i16, sensor.height() as i16);
    for (i, e) in elements.iter().enumerate() {
        if !(0..w).contains(&e.x) || !(0..h).contains(&e.y) {
            return Err(Malformed(format!(
                "damaged: packet {index}, event {i} at x={} y={} lies outside the \
                 {w}×{h} pixels the description gives",
                e.x, e.y
            )));
        }
        let (raw_x, raw_y) = sensor.to_raw(e.x as u16, e.y as u16);
        out.push(RawEvent {
            t: e.t,
            raw_x,
            raw_y,
            on: e.on,
        });
    }
    Ok(())
}

/// A packet's flatbuffer bytes, decompressed as the header says, at most
/// [`MAX_PACKET_BYTES`].
fn decompress(body: &[u8], compression: Compression) -> Result<Cow<'_, [u8]>, Malformed> {
    let limit = MAX_PACKET_BYTES as u64 + 1;
    let mut out = Vec::new();
    let result = match compression {
        Compression::None => return Ok(Cow::Borrowed(body)),
        Compression::Lz4 | Compression::Lz4High => lz4_flex::frame::FrameDecoder::new(body)
            .take(limit)
            .read_to_end(&mut out)
            .map_err(|e| Malformed(format!("damaged LZ4 frame: {e}"))),
        Compression::Zstd | Compression::ZstdHigh => {
            ruzstd::decoding::StreamingDecoder::new_with_max_window_size(
                body,
                MAX_PACKET_BYTES as u64,
            )
            .map_err(|e| Malformed(format!("damaged zstd frame: {e}")))
            .and_then(|d| {
                d.take(limit)
                    .read_to_end(&mut out)
                    .map_err(|e| Malformed(format!("damaged zstd frame: {e}")))
            })
        }
    };
    result?;
    if out.len() > MAX_PACKET_BYTES {
        return Err(Malformed(format!(
            "decompresses to more than {MAX_PACKET_BYTES} bytes, beyond what a DV packet \
             holds; the file is damaged or hostile"
        )));
    }
    Ok(Cow::Owned(out))
}

/// Splits the XML description into streams: each `<node name="ID">` directly under
/// `outInfo` is a stream, its `typeIdentifier` attribute says what it carries and its
/// `info` node gives `sizeX`/`sizeY`. A few lines of scanning rather than an XML crate: DV
/// writes a fixed, simple shape (no entities or CDATA in the keys evgest reads).
fn parse_description(xml: &str) -> Result<Vec<Stream>, Malformed> {
    let mut streams: Vec<Stream> = Vec::new();
    let mut path: Vec<&str> = Vec::new();
    let mut rest = xml;
    while let Some(start) = rest.find('<') {
        rest = &rest[start..];
        if let Some(after) = rest.strip_prefix("<!--") {
            rest = after.find("-->").map_or("", |e| &after[e + 3..]);
            continue;
        }
        let Some(close) = rest.find('>') else {
            return Err(Malformed(
                "damaged stream description: an XML tag never ends".into(),
            ));
        };
        let tag = &rest[1..close];
        rest = &rest[close + 1..];
        let self_closing = tag.ends_with('/');
        if tag.starts_with("/node") {
            path.pop();
        } else if let Some(attrs) = tag.strip_prefix("node ") {
            if !self_closing {
                path.push(xml_attr(attrs, "name").unwrap_or(""));
            }
        } else if let Some(attrs) = tag.strip_prefix("attr ") {
            let value = if self_closing {
                ""
            } else {
                let end = rest.find("</attr>").ok_or(
                    "damaged stream description: an <attr> element is never closed".to_string(),
                )?;
                let v = &rest[..end];
                rest = &rest[end + "</attr>".len()..];
                v.trim()
            };
            let key = xml_attr(attrs, "key").unwrap_or("");
            let n = path.len();
            let (id, in_info) = if n >= 2 && path[n - 2] == "outInfo" {
                (path[n - 1], false)
            } else if n >= 3 && path[n - 3] == "outInfo" && path[n - 1] == "info" {
                (path[n - 2], true)
            } else {
                continue;
            };
            let Ok(id) = id.parse::<i32>() else {
                return Err(Malformed(format!(
                    "damaged stream description: stream '{id}' is not a number"
                )));
            };
            let stream = match streams.iter().position(|s| s.id == id) {
                Some(i) => &mut streams[i],
                None => {
                    streams.push(Stream {
                        id,
                        type_identifier: String::new(),
                        size: None,
                    });
                    streams.last_mut().unwrap()
                }
            };
            match (in_info, key) {
                (false, "typeIdentifier") => stream.type_identifier = value.to_string(),
                (true, "sizeX" | "sizeY") => {
                    let v: i64 = value.parse().map_err(|_| {
                        format!("damaged stream description: {key} '{value}' is not a number")
                    })?;
                    let (mut x, mut y) = stream.size.unwrap_or((0, 0));
                    if key == "sizeX" {
                        x = v
                    } else {
                        y = v
                    }
                    stream.size = Some((x, y));
                }
                _ => {}
            }
        }
    }
    // A size is only known when both dimensions are.
    for s in &mut streams {
        if matches!(s.size, Some((x, y)) if x <= 0 || y <= 0) {
            s.size = None;
        }
    }
    Ok(streams)
}

/// The value of `name="…"` in a tag's attribute text.
fn xml_attr<'a>(attrs: &'a str, name: &str) -> Option<&'a str> {
    let mut rest = attrs;
    while let Some(i) = rest.find(name) {
        let before_ok = i == 0 || rest.as_bytes()[i - 1].is_ascii_whitespace();
        let after = rest[i + name.len()..].trim_start();
        if before_ok && let Some(v) = after.strip_prefix('=') {
            let v = v.trim_start();
            let quote = v.chars().next()?;
            if quote == '"' || quote == '\'' {
                let v = &v[1..];
                return v.find(quote).map(|e| &v[..e]);
            }
        }
        rest = &rest[i + name.len()..];
    }
    None
}

// The two tables evgest reads, as hand-written accessors on `flatbuffers::Table`. Each is
// verified (`Verifiable`) before any accessor runs, which is what makes the reads sound.

/// `table Ioheader { compression: Compression = None; file_data_position: int64 = -1;
/// description: string; }`
struct Ioheader<'a>(Table<'a>);

impl Ioheader<'_> {
    const COMPRESSION: u16 = 4;
    const FILE_DATA_POSITION: u16 = 6;
    const DESCRIPTION: u16 = 8;

    fn compression(&self) -> i32 {
        // SAFETY: the verifier checked this slot holds an i32 inside the buffer.
        unsafe { self.0.get::<i32>(Self::COMPRESSION, Some(0)) }.unwrap_or(0)
    }

    fn file_data_position(&self) -> i64 {
        // SAFETY: the verifier checked this slot holds an i64 inside the buffer.
        unsafe { self.0.get::<i64>(Self::FILE_DATA_POSITION, Some(-1)) }.unwrap_or(-1)
    }

    fn description(&self) -> Option<&str> {
        // SAFETY: the verifier checked this slot is an offset to a UTF-8 string in the buffer.
        unsafe { self.0.get::<ForwardsUOffset<&str>>(Self::DESCRIPTION, None) }
    }
}

impl<'a> Follow<'a> for Ioheader<'a> {
    type Inner = Ioheader<'a>;
    unsafe fn follow(buf: &'a [u8], loc: usize) -> Self::Inner {
        // SAFETY: the caller (flatbuffers' root, after verification) passes a table position.
        Ioheader(unsafe { Table::new(buf, loc) })
    }
}

impl Verifiable for Ioheader<'_> {
    fn run_verifier(v: &mut Verifier, pos: usize) -> Result<(), InvalidFlatbuffer> {
        v.visit_table(pos)?
            .visit_field::<i32>("compression", Self::COMPRESSION, false)?
            .visit_field::<i64>("file_data_position", Self::FILE_DATA_POSITION, false)?
            .visit_field::<ForwardsUOffset<&str>>("description", Self::DESCRIPTION, false)?
            .finish();
        Ok(())
    }
}

/// `table EventPacket { elements: [Event]; }`
struct EventPacket<'a>(Table<'a>);

impl<'a> EventPacket<'a> {
    const ELEMENTS: u16 = 4;

    fn elements(&self) -> Option<Vector<'a, WireEvent>> {
        // SAFETY: the verifier checked this slot is an offset to a vector of 16-byte,
        // 8-aligned structs that lies inside the buffer.
        unsafe {
            self.0
                .get::<ForwardsUOffset<Vector<'a, WireEvent>>>(Self::ELEMENTS, None)
        }
    }
}

impl<'a> Follow<'a> for EventPacket<'a> {
    type Inner = EventPacket<'a>;
    unsafe fn follow(buf: &'a [u8], loc: usize) -> Self::Inner {
        // SAFETY: as for Ioheader.
        EventPacket(unsafe { Table::new(buf, loc) })
    }
}

impl Verifiable for EventPacket<'_> {
    fn run_verifier(v: &mut Verifier, pos: usize) -> Result<(), InvalidFlatbuffer> {
        v.visit_table(pos)?
            .visit_field::<ForwardsUOffset<Vector<WireEvent>>>("elements", Self::ELEMENTS, false)?
            .finish();
        Ok(())
    }
}

/// `struct Event { t: int64; x: int16; y: int16; on: bool; }`: 16 bytes, 8-aligned (3 bytes
/// of padding). This type only gives the verifier that size and alignment; elements are
/// decoded from their little-endian bytes into [`DvEvent`].
#[repr(C, align(8))]
struct WireEvent {
    _bytes: [u8; 16],
}

impl SimpleToVerifyInSlice for WireEvent {}

/// One event as DV stores it: image coordinates, absolute µs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct DvEvent {
    t: i64,
    x: i16,
    y: i16,
    on: bool,
}

impl<'a> Follow<'a> for WireEvent {
    type Inner = DvEvent;
    unsafe fn follow(buf: &'a [u8], loc: usize) -> DvEvent {
        // Bounds-checked slicing: a wrong position panics instead of reading out of bounds
        // (it cannot happen after verification).
        let b = &buf[loc..loc + 16];
        DvEvent {
            t: i64::from_le_bytes(b[0..8].try_into().unwrap()),
            x: i16::from_le_bytes([b[8], b[9]]),
            y: i16::from_le_bytes([b[10], b[11]]),
            on: b[12] != 0,
        }
    }
}

/// Test data of other modules' tests (DV's network stream).
#[cfg(test)]
pub(crate) mod tests_support {
    /// An event as DV gives it: t µs, x, y, ON.
    pub type DvTuple = (i64, i16, i16, bool);

    pub fn network_bytes(xml: &str, packets: &[(i32, Vec<DvTuple>)]) -> Vec<u8> {
        super::tests::network_bytes(xml, packets)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use flatbuffers::{FlatBufferBuilder, Push};

    /// An event for the test builder: pushed as the 16 bytes of DV's `Event` struct.
    struct TestEvent(DvEvent);

    impl Push for TestEvent {
        type Output = WireEvent;
        unsafe fn push(&self, dst: &mut [u8], _written_len: usize) {
            let e = self.0;
            dst[..8].copy_from_slice(&e.t.to_le_bytes());
            dst[8..10].copy_from_slice(&e.x.to_le_bytes());
            dst[10..12].copy_from_slice(&e.y.to_le_bytes());
            dst[12] = e.on as u8;
            dst[13..16].fill(0);
        }
    }

    fn description(streams: &[(i32, &str, u16, u16)]) -> String {
        let mut xml = String::from(
            "<dv version=\"2.0\">\n  <node name=\"outInfo\" path=\"/mainloop/Recorder/outInfo/\">\n",
        );
        for (id, ty, w, h) in streams {
            xml += &format!(
                "    <node name=\"{id}\" path=\"/mainloop/Recorder/outInfo/{id}/\">\n\
                 \x20     <attr key=\"typeIdentifier\" type=\"string\">{ty}</attr>\n\
                 \x20     <node name=\"info\" path=\"/mainloop/Recorder/outInfo/{id}/info/\">\n\
                 \x20       <attr key=\"sizeX\" type=\"int\">{w}</attr>\n\
                 \x20       <attr key=\"sizeY\" type=\"int\">{h}</attr>\n\
                 \x20     </node>\n    </node>\n"
            );
        }
        xml + "  </node>\n</dv>\n"
    }

    fn ioheader(compression: i32, file_data_position: i64, xml: &str) -> Vec<u8> {
        let mut b = FlatBufferBuilder::new();
        let d = b.create_string(xml);
        let t = b.start_table();
        b.push_slot::<i32>(Ioheader::COMPRESSION, compression, 0);
        // Always written (as DV does), so the header's length does not depend on it.
        b.push_slot_always::<i64>(Ioheader::FILE_DATA_POSITION, file_data_position);
        b.push_slot_always(Ioheader::DESCRIPTION, d);
        let root = b.end_table(t);
        b.finish_size_prefixed(root, Some("IOHE"));
        b.finished_data().to_vec()
    }

    fn event_packet(events: &[DvEvent]) -> Vec<u8> {
        let mut b = FlatBufferBuilder::new();
        let items: Vec<TestEvent> = events.iter().map(|&e| TestEvent(e)).collect();
        let v = b.create_vector(&items);
        let t = b.start_table();
        b.push_slot_always(EventPacket::ELEMENTS, v);
        let root = b.end_table(t);
        b.finish_size_prefixed(root, Some("EVTS"));
        b.finished_data().to_vec()
    }

    /// A whole file: header, the packets `(stream id, flatbuffer)` compressed with
    /// `compression`, and with `table` a file data table after them.
    fn file(compression: i32, xml: &str, packets: &[(i32, Vec<u8>)], table: bool) -> Vec<u8> {
        let mut body = Vec::new();
        for (id, fb) in packets {
            let data = match compression {
                0 => fb.clone(),
                1 | 2 => {
                    let mut enc = lz4_flex::frame::FrameEncoder::new(Vec::new());
                    std::io::Write::write_all(&mut enc, fb).unwrap();
                    enc.finish().unwrap()
                }
                3 | 4 => ruzstd::encoding::compress_to_vec(
                    &fb[..],
                    ruzstd::encoding::CompressionLevel::Fastest,
                ),
                _ => unreachable!(),
            };
            body.extend_from_slice(&id.to_le_bytes());
            body.extend_from_slice(&(data.len() as i32).to_le_bytes());
            body.extend_from_slice(&data);
        }
        let header_len = ioheader(compression, 0, xml).len();
        let position = if table {
            (MAGIC.len() + header_len + body.len()) as i64
        } else {
            -1
        };
        let mut out = MAGIC.to_vec();
        out.extend_from_slice(&ioheader(compression, position, xml));
        assert_eq!(out.len(), MAGIC.len() + header_len);
        out.extend_from_slice(&body);
        if table {
            out.extend_from_slice(TABLE);
        }
        out
    }

    /// What DV's network output sends: the file less its first line (no data table).
    pub(super) fn network_bytes(
        xml: &str,
        packets: &[(i32, Vec<super::tests_support::DvTuple>)],
    ) -> Vec<u8> {
        let packets: Packets = packets
            .iter()
            .map(|(id, evs)| {
                let evs: Vec<DvEvent> = evs.iter().map(|&(t, x, y, on)| ev(t, x, y, on)).collect();
                (*id, event_packet(&evs))
            })
            .collect();
        file(0, xml, &packets, false)[MAGIC.len()..].to_vec()
    }

    /// Stands for DV's file data table, which the reader never parses.
    const TABLE: &[u8] = b"a file data table";

    fn ev(t: i64, x: i16, y: i16, on: bool) -> DvEvent {
        DvEvent { t, x, y, on }
    }

    /// `(stream id, packet flatbuffer)` in file order.
    type Packets = Vec<(i32, Vec<u8>)>;

    fn sample() -> (String, Packets, Vec<DvEvent>) {
        let xml = description(&[
            (0, "EVTS", 240, 180),
            (1, "FRME", 240, 180),
            (2, "IMUS", 0, 0),
        ]);
        let a = vec![
            ev(1_600_000_000_000_000, 0, 0, true),
            ev(1_600_000_000_000_010, 239, 179, false),
        ];
        let b = vec![ev(1_600_000_000_000_010, 17, 5, true)];
        let packets = vec![
            (0, event_packet(&a)),
            (1, b"a frame packet, never decompressed".to_vec()),
            (2, b"imu".to_vec()),
            (0, event_packet(&b)),
            (0, event_packet(&[])),
        ];
        (xml, packets, [a, b].concat())
    }

    fn check_sample(bytes: &[u8], want: &[DvEvent], compression: Compression) {
        let s = Sensor::DAVIS240C;
        let p = parse(bytes, s).unwrap();
        assert_eq!(p.compression, compression);
        assert_eq!((p.event_packets, p.skipped_packets), (3, 2));
        assert_eq!(p.streams.len(), 3);
        assert_eq!(p.streams[0].size, Some((240, 180)));
        let got: Vec<DvEvent> = p
            .events
            .iter()
            .map(|e| {
                let (x, y) = s.to_image(e.raw_x, e.raw_y).unwrap();
                ev(e.t, x as i16, y as i16, e.on)
            })
            .collect();
        assert_eq!(got, want, "to_image gives back DV's coordinates");
        assert_eq!((p.events[0].raw_x, p.events[0].raw_y), (239, 179));
    }

    #[test]
    fn uncompressed_file_with_file_data_table() {
        let (xml, packets, want) = sample();
        check_sample(&file(0, &xml, &packets, true), &want, Compression::None);
        check_sample(&file(0, &xml, &packets, false), &want, Compression::None);
    }

    #[test]
    fn zstd_compressed_file() {
        let (xml, packets, want) = sample();
        check_sample(&file(3, &xml, &packets, true), &want, Compression::Zstd);
        check_sample(
            &file(4, &xml, &packets, false),
            &want,
            Compression::ZstdHigh,
        );
    }

    #[test]
    fn lz4_compressed_file() {
        let (xml, packets, want) = sample();
        check_sample(&file(1, &xml, &packets, true), &want, Compression::Lz4);
    }

    #[test]
    fn every_truncation_is_an_error_never_a_panic() {
        let (xml, packets, _) = sample();
        for compression in [0, 1, 3] {
            let whole = file(compression, &xml, &packets, true);
            for n in 0..whole.len() - TABLE.len() {
                let e = parse(&whole[..n], Sensor::DAVIS240C)
                    .unwrap_err()
                    .to_string();
                assert!(
                    e.contains("truncated") || e.contains("not an AEDAT 4.0"),
                    "{n}: {e}"
                );
            }
        }
        // Without a file data table, a cut inside a packet is still caught.
        let whole = file(0, &xml, &packets, false);
        let e = parse(&whole[..whole.len() - 3], Sensor::DAVIS240C)
            .unwrap_err()
            .to_string();
        assert!(e.contains("truncated"), "{e}");
    }

    #[test]
    fn damaged_bytes_never_panic() {
        // Every byte of small files, flipped in turn: an error or events, never a panic.
        let (xml, packets, _) = sample();
        for compression in [0, 1, 3] {
            let whole = file(compression, &xml, &packets, true);
            for i in 0..whole.len() {
                for flip in [0x01, 0x80, 0xFF] {
                    let mut bytes = whole.clone();
                    bytes[i] ^= flip;
                    let _ = parse(&bytes, Sensor::DAVIS240C);
                }
            }
        }
    }

    #[test]
    fn wrong_magic_is_refused() {
        let (xml, packets, _) = sample();
        let mut bytes = file(0, &xml, &packets, false);
        bytes[11] = b'1';
        let e = parse(&bytes, Sensor::DAVIS240C).unwrap_err().to_string();
        assert!(
            e.contains("unsupported AEDAT version '#!AER-DAT4.1'"),
            "{e}"
        );
        let e = parse(b"\x93NUMPY", Sensor::DAVIS240C)
            .unwrap_err()
            .to_string();
        assert!(e.contains("not an AEDAT 4.0 file"), "{e}");
    }

    #[test]
    fn packet_size_beyond_the_file_is_refused() {
        let (xml, packets, _) = sample();
        for table in [false, true] {
            let mut bytes = file(0, &xml, &packets, table);
            let first = MAGIC.len() + ioheader(0, 0, &xml).len();
            bytes[first + 4..first + 8].copy_from_slice(&i32::MAX.to_le_bytes());
            let e = parse(&bytes, Sensor::DAVIS240C).unwrap_err().to_string();
            assert!(e.contains("claims 2147483647 bytes"), "{e}");
            bytes[first + 4..first + 8].copy_from_slice(&(-1i32).to_le_bytes());
            let e = parse(&bytes, Sensor::DAVIS240C).unwrap_err().to_string();
            assert!(e.contains("claims -1 bytes"), "{e}");
        }
    }

    #[test]
    fn wrong_sensor_names_the_right_one() {
        let (xml, packets, _) = sample();
        let e = parse(&file(0, &xml, &packets, false), Sensor::DAVIS346)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("recorded with a 240×180 camera: pass --sensor davis240c"),
            "{e}"
        );
        let xml = description(&[(0, "EVTS", 640, 480)]);
        let e = parse(&file(0, &xml, &[], false), Sensor::DAVIS346)
            .unwrap_err()
            .to_string();
        assert!(e.contains("640×480 camera: pass --sensor dvxplorer"), "{e}");
        // A size no preset has is named by its size.
        let xml = description(&[(0, "EVTS", 800, 600)]);
        let e = parse(&file(0, &xml, &[], false), Sensor::DAVIS346)
            .unwrap_err()
            .to_string();
        assert!(e.contains("800×600 camera: pass --sensor 800x600"), "{e}");
        let hd: Sensor = "800x600".parse().unwrap();
        assert!(parse(&file(0, &xml, &[], false), hd).is_ok());
    }

    #[test]
    fn damaged_packets_give_clear_errors() {
        let xml = description(&[(0, "EVTS", 240, 180)]);
        let s = Sensor::DAVIS240C;
        let e = parse(&file(0, &xml, &[(0, b"garbage!".to_vec())], false), s)
            .unwrap_err()
            .to_string();
        assert!(e.contains("not an event packet"), "{e}");
        let e = parse(&file(0, &xml, &[(7, event_packet(&[]))], false), s)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("stream 7, which the description does not list"),
            "{e}"
        );
        let outside = event_packet(&[ev(0, 240, 0, true)]);
        let e = parse(&file(0, &xml, &[(0, outside)], false), s)
            .unwrap_err()
            .to_string();
        assert!(e.contains("x=240 y=0 lies outside"), "{e}");
        let negative = event_packet(&[ev(0, 3, -1, true)]);
        let e = parse(&file(0, &xml, &[(0, negative)], false), s)
            .unwrap_err()
            .to_string();
        assert!(e.contains("lies outside"), "{e}");
        let mut bad = file(1, &xml, &[(0, event_packet(&[ev(0, 1, 1, true)]))], false);
        let first = MAGIC.len() + ioheader(1, 0, &xml).len();
        bad[first + 8] ^= 0xFF; // the LZ4 frame's magic number
        let e = parse(&bad, s).unwrap_err().to_string();
        assert!(e.contains("packet 0: damaged LZ4 frame"), "{e}");
        let mut bad = file(3, &xml, &[(0, event_packet(&[ev(0, 1, 1, true)]))], false);
        bad[first + 8] ^= 0xFF; // the zstd frame's magic number
        let e = parse(&bad, s).unwrap_err().to_string();
        assert!(e.contains("packet 0: damaged zstd frame"), "{e}");
        let e = parse(
            &file(0, &description(&[(1, "FRME", 240, 180)]), &[], false),
            s,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("no event stream"), "{e}");
        // A flatbuffer whose vector claims more elements than it holds.
        let mut fb = event_packet(&[ev(0, 1, 1, true)]);
        let len_at = fb.len() - 20; // the vector's length word precedes its one element
        assert_eq!(fb[len_at..len_at + 4], 1u32.to_le_bytes());
        fb[len_at..len_at + 4].copy_from_slice(&1_000_000u32.to_le_bytes());
        let e = parse(&file(0, &xml, &[(0, fb)], false), s)
            .unwrap_err()
            .to_string();
        assert!(e.contains("damaged: packet 0"), "{e}");
    }

    #[test]
    fn decompression_is_capped() {
        // 65 MiB of zeros compress to a few kB; the reader stops at the cap.
        let zeros = vec![0u8; MAX_PACKET_BYTES + (1 << 20)];
        let z = ruzstd::encoding::compress_to_vec(
            &zeros[..],
            ruzstd::encoding::CompressionLevel::Fastest,
        );
        drop(zeros);
        let e = decompress(&z, Compression::Zstd).unwrap_err().to_string();
        assert!(e.contains("more than"), "{e}");
    }

    #[test]
    fn description_scanner() {
        let xml = "<?xml version=\"1.0\"?><!-- <node name=\"x\"> --><dv><node name=\"outInfo\">\
                   <node name=\"3\"><attr key=\"typeIdentifier\" type=\"string\"> EVTS </attr>\
                   <attr key=\"empty\" type=\"string\"/>\
                   <node name=\"info\"><attr type=\"int\" key=\"sizeY\">128</attr>\
                   <attr key=\"sizeX\" type=\"int\">128</attr></node></node></node></dv>";
        assert_eq!(
            parse_description(xml).unwrap(),
            vec![Stream {
                id: 3,
                type_identifier: "EVTS".into(),
                size: Some((128, 128))
            }]
        );
        assert!(parse_description("<dv><node name=\"outInfo\"><node").is_err());
    }
}
