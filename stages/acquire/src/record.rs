//! `evgest-acquire record`: the live event stream → AEDAT 2.0 files (`.aedat`, what jAER
//! reads) or Prophesee EVT 3.0 files (`.raw`, what Metavision reads, and the only choice for
//! a sensor larger than jAER's addresses hold), for replay, offline evaluation and the
//! dataset builder.
//!
//! It is one more subscriber of `evgest/events`, in its own process, so a slow disk can
//! never hold up the UDP receiver: acquire never waits for a subscriber, and batches the
//! recorder could not take in time are counted on both sides (acquire's
//! `drop_ipc_undelivered`, the recorder's `drop_batches_missed`). Whatever the input (jAER,
//! SPIF, a replay), the file holds jAER's raw addresses, so a recording read back gives
//! the frames the live stream gave.

use anyhow::{Context, Result, bail};
use evgest_formats::aedat::Writer;
use evgest_formats::prophesee::RawWriter;
use evgest_formats::recording::RawEvent;
use evgest_formats::sensor::Sensor;
use evgest_pipeline::gaps::SequenceGaps;
use evgest_pipeline::ipc;
use evgest_pipeline::runtime::{Cycle, IpcArgs, Stage, StageRuntime, lag_us};
use evgest_pipeline::stats::StatsRecorder;
use evgest_wire::{BatchHeader, Event, StageId};
use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct RecordArgs {
    /// The file to write: `.aedat` (AEDAT 2.0, jAER's) or `.raw` (Prophesee EVT 3.0, any
    /// sensor size). A camera reset, a restarted acquire or another sensor starts the next
    /// file: NAME-1.aedat, NAME-2.aedat, ...
    #[arg(value_name = "FILE")]
    pub out: PathBuf,
    /// Replace files that exist (otherwise an existing file is refused).
    #[arg(long)]
    pub overwrite: bool,
    /// Stop by itself after this many seconds (wall clock from start): one take of a
    /// gesture for a dataset. Without it, recording goes on until SIGINT/SIGTERM.
    #[arg(long, value_name = "SECS")]
    pub duration_s: Option<f64>,
    #[command(flatten)]
    pub ipc: IpcArgs,
}

evgest_pipeline::declare_stats! {
    /// The recorder's counters, in wire order.
    enum Count {
        Batches = "batches",
        Events = "events",
        Files = "files",
        /// Batches acquire published that this recorder never got (its queue was full).
        Missed = "drop_batches_missed",
        /// Events outside the sensor the batch names (cannot be stored as a jAER address).
        Outside = "drop_outside_sensor",
    }
}

evgest_pipeline::declare_stats! {
    /// The recorder's timed steps (and `cycle`).
    enum Step {
        Write = "write",
    }
}

/// The `k`-th file of a recording: `out` itself, then `stem-k.ext`.
pub fn file_name(out: &Path, k: u32) -> PathBuf {
    if k == 0 {
        return out.to_path_buf();
    }
    let stem = out.file_stem().unwrap_or_default().to_string_lossy();
    let name = match out.extension() {
        Some(ext) => format!("{stem}-{k}.{}", ext.to_string_lossy()),
        None => format!("{stem}-{k}"),
    };
    out.with_file_name(name)
}

/// What a file holds: one unbroken stream of one acquire, one sensor, one time epoch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Stream {
    /// The acquire run ([`evgest_wire::BatchHeader::stream_id`]).
    id: u64,
    sensor: Sensor,
    epoch: u32,
}

/// The writer of the file's format, chosen by its extension.
enum EventWriter {
    Aedat(Writer<File>),
    Raw(RawWriter<File>),
}

impl EventWriter {
    fn create(path: &Path, file: File, sensor: Sensor, comments: &[String]) -> Result<Self> {
        let raw = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("raw"));
        if raw {
            return Ok(EventWriter::Raw(RawWriter::new(file, sensor, comments)?));
        }
        if !sensor.fits_jaer_words() {
            bail!(
                "{}: a {sensor}'s events do not fit AEDAT 2.0's jAER addresses; record to a \
                 .raw file (Prophesee EVT 3.0) instead",
                path.display()
            );
        }
        Ok(EventWriter::Aedat(Writer::new(file, sensor, comments)?))
    }

    fn events(&mut self, events: &[RawEvent]) -> std::io::Result<()> {
        match self {
            EventWriter::Aedat(w) => w.events(events),
            EventWriter::Raw(w) => w.events(events),
        }
    }

    fn written(&self) -> u64 {
        match self {
            EventWriter::Aedat(w) => w.written(),
            EventWriter::Raw(w) => w.written(),
        }
    }

    fn finish(self) -> std::io::Result<()> {
        match self {
            EventWriter::Aedat(w) => w.finish().map(drop),
            EventWriter::Raw(w) => w.finish().map(drop),
        }
    }
}

/// The file being written.
struct OpenFile {
    writer: EventWriter,
    stream: Stream,
    path: PathBuf,
}

/// The file being written and where the stream stands.
struct Recorder {
    args: RecordArgs,
    file: Option<OpenFile>,
    next_file: u32,
    batches: SequenceGaps,
    /// When the newest batch's data arrived at acquire (wall clock, ns).
    last_recv_ns: u64,
    raw: Vec<RawEvent>,
    started: Instant,
    /// `--duration-s`: the recorder stops by itself this long after it started.
    duration: Option<Duration>,
    stats: StatsRecorder,
}

impl Recorder {
    fn open(&mut self, stream: Stream) -> Result<()> {
        let prefix = self.args.ipc.ipc_prefix.clone();
        self.close()?;
        let path = file_name(&self.args.out, self.next_file);
        self.next_file += 1;
        let file = create(&path, self.args.overwrite)?;
        let since = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default()
            .as_secs();
        let comments = [
            format!("Recorded live by evgest-acquire record from {prefix}/events"),
            format!(
                "Started at UNIX time {since} s; acquire's time epoch {}",
                stream.epoch
            ),
        ];
        let writer = EventWriter::create(&path, file, stream.sensor, &comments)
            .with_context(|| format!("writing the header of {}", path.display()))?;
        eprintln!(
            "evgest-acquire record: writing {} ({}, epoch {})",
            path.display(),
            stream.sensor,
            stream.epoch
        );
        self.stats.add(Count::Files, 1);
        self.file = Some(OpenFile {
            writer,
            stream,
            path,
        });
        Ok(())
    }

    fn close(&mut self) -> Result<()> {
        if let Some(OpenFile { writer, path, .. }) = self.file.take() {
            let n = writer.written();
            writer
                .finish()
                .with_context(|| format!("closing {}", path.display()))?;
            eprintln!(
                "evgest-acquire record: closed {} ({n} events)",
                path.display()
            );
        }
        Ok(())
    }

    fn batch(&mut self, h: &BatchHeader, events: &[Event]) -> Result<()> {
        let Ok(sensor) = Sensor::of_size(h.sensor_width, h.sensor_height) else {
            // acquire only publishes sizes a sensor can have; counted, never a crash.
            self.stats.add(Count::Outside, events.len() as u64);
            return Ok(());
        };
        let stream = Stream {
            id: h.stream_id,
            sensor,
            epoch: h.epoch,
        };
        // A restarted acquire has another stream identity and numbers its batches anew.
        let restarted = self.file.as_ref().is_some_and(|f| f.stream.id != stream.id);
        if restarted {
            self.batches.reset();
        }
        self.stats
            .add(Count::Missed, self.batches.push(h.batch_seq));
        self.last_recv_ns = h.recv_ns;
        if restarted || self.file.as_ref().is_none_or(|f| f.stream != stream) {
            self.open(stream)?;
        }
        let outside = to_raw_events(sensor, events, &mut self.raw);
        self.stats.add(Count::Outside, outside);
        let file = self.file.as_mut().expect("opened above");
        let t0 = Instant::now();
        file.writer.events(&self.raw).with_context(|| {
            format!(
                "writing {}: the recording stops here (disk full? check the free space, or \
                 record somewhere else)",
                file.path.display()
            )
        })?;
        self.stats.time(Step::Write, t0.elapsed());
        self.stats.add(Count::Batches, 1);
        self.stats.add(Count::Events, self.raw.len() as u64);
        Ok(())
    }
}

/// A batch's events as jAER's raw addresses into `raw` (cleared first); returns how many
/// lay outside the sensor (left out: they have no address).
pub fn to_raw_events(sensor: Sensor, events: &[Event], raw: &mut Vec<RawEvent>) -> u64 {
    raw.clear();
    let mut outside = 0;
    for e in events {
        if e.x >= sensor.width() || e.y >= sensor.height() {
            outside += 1;
            continue;
        }
        let (raw_x, raw_y) = sensor.to_raw(e.x, e.y);
        raw.push(RawEvent {
            t: e.t,
            raw_x,
            raw_y,
            on: e.on != 0,
        });
    }
    outside
}

/// Refuses to replace a file unless told to.
fn refuse_existing(path: &Path, overwrite: bool) -> Result<()> {
    if path.exists() && !overwrite {
        bail!(
            "{} exists: choose another name, or pass --overwrite to replace it",
            path.display()
        );
    }
    Ok(())
}

fn create(path: &Path, overwrite: bool) -> Result<File> {
    refuse_existing(path, overwrite)?;
    File::create(path).with_context(|| format!("creating {}", path.display()))
}

impl Stage for Recorder {
    type Inputs = ipc::Receiver<[Event], BatchHeader>;
    type Error = anyhow::Error;

    fn wake_on(input: &Self::Inputs) -> Vec<&ipc::Listener> {
        vec![&input.listener]
    }

    fn cycle(&mut self, input: &Self::Inputs) -> Result<Cycle> {
        let mut backlog = 0u32;
        while let Some(sample) = input.receive()? {
            backlog += 1;
            self.batch(sample.user_header(), sample.payload())?;
        }
        // How far behind acquire the file is; with nothing queued it is not behind,
        // however long the stream has been quiet.
        let lag_us = if backlog > 0 {
            lag_us(self.last_recv_ns)
        } else {
            0
        };
        Ok(Cycle { backlog, lag_us })
    }

    fn stats(&mut self) -> Option<&mut StatsRecorder> {
        Some(&mut self.stats)
    }

    /// Wakes in time for the end of `--duration-s`.
    fn max_wait(&self) -> Duration {
        let wait = Duration::from_millis(100);
        self.duration
            .map_or(wait, |d| d.saturating_sub(self.started.elapsed()).min(wait))
    }

    fn finished(&self) -> bool {
        self.duration.is_some_and(|d| self.started.elapsed() >= d)
    }

    fn stop(&mut self) -> Result<String> {
        self.close()?;
        Ok(format!(
            "{} events in {} batches to {} file(s), {} batches missed, {} events outside the \
             sensor",
            self.stats.get(Count::Events),
            self.stats.get(Count::Batches),
            self.stats.get(Count::Files),
            self.stats.get(Count::Missed),
            self.stats.get(Count::Outside)
        ))
    }
}

pub fn run(args: RecordArgs) -> Result<()> {
    // Refused before anything is opened, not at the first batch.
    refuse_existing(&args.out, args.overwrite)?;
    let duration = match args.duration_s {
        Some(s) if s.is_finite() && s > 0.0 && s <= 1e7 => Some(Duration::from_secs_f64(s)),
        Some(s) => bail!("--duration-s {s}: give a number of seconds above 0"),
        None => None,
    };
    let mut rt = StageRuntime::open("evgest-acquire-record", &args.ipc)?;
    let names = rt.names().clone();
    let input = ipc::events_receiver(rt.node(), &names)?;
    let stats = StatsRecorder::new::<Count, Step>(
        StageId::RECORD,
        "record",
        (Count::Events, Count::Events),
        args.ipc.stats_interval(),
    );
    let ready = format!("{} → {}", names.events(), args.out.display());
    let mut rec = Recorder {
        args,
        file: None,
        next_file: 0,
        batches: SequenceGaps::default(),
        last_recv_ns: 0,
        raw: Vec::new(),
        started: Instant::now(),
        duration,
        stats,
    };
    rt.run(&mut rec, &input, &ready)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn later_files_are_numbered_beside_the_first() {
        let out = Path::new("/data/cell1/session.aedat");
        assert_eq!(file_name(out, 0), out);
        assert_eq!(file_name(out, 2), Path::new("/data/cell1/session-2.aedat"));
        assert_eq!(file_name(Path::new("rec"), 1), Path::new("rec-1"));
    }
}
