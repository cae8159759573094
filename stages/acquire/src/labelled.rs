//! Labelled recording at the bench, without another tool.
//!
//! `evgest-acquire takes DIR --class pick`: one gesture per take. Space (or Enter, or a
//! `toggle` datagram from a pedal or a script on `--control`) starts a countdown, then the
//! take; the next press ends it (or `--duration-s` does). Each take is written in EDAT24's
//! layout, `DIR/<class>/<name>_<n>_events.npy` + `<name>_<n>_labels.csv`, numbered after
//! the takes already there, so DIR is a corpus `evgest-framer dataset` and
//! `train/make-model.sh` read directly and the files mix with the published dataset.
//!
//! `evgest-acquire session DIR`: a continuous recording labelled live. A key per class (or a
//! class name sent to `--control`) says what the operator does from now on, 0 (`none`) a
//! transition or nothing. On quit it writes `DIR/<name>_events.npy`, `DIR/<name>.labels.csv`
//! (what `evgest-classifier offline --labels` reads) and one EDAT24 clip per labelled
//! stretch into the class folders. `evgest-acquire labels` draws a session's labels over its
//! event rate, and cuts the clips again after the labels file was corrected by hand.
//!
//! Events are held in memory while recording, bounded by `--max-events` (16 bytes each):
//! beyond it the take or session is written and ended, and the operator told.

use crate::record::to_raw_events;
use anyhow::{Context, Result, bail};
use evgest_formats::labels::{self, Labelled};
use evgest_formats::npy;
use evgest_formats::recording::{RawEvent, Recording};
use evgest_formats::sensor::Sensor;
use evgest_model::training::bench::{
    Command, LabelTrack, Stretch, key_command, key_help, next_take, parse_command, take_paths,
};
use evgest_pipeline::camera::SensorArgs;
use evgest_pipeline::gaps::SequenceGaps;
use evgest_pipeline::ipc;
use evgest_pipeline::runtime::{Cycle, IpcArgs, Stage, StageRuntime};
use evgest_pipeline::stats::StatsRecorder;
use evgest_wire::{BatchHeader, Event, StageId};
use std::io::{IsTerminal, Write};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const DEFAULT_CLASSES: &str = "idle,pick,place,screw";

/// What both modes share.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// The data folder: class sub-folders are made in it.
    #[arg(value_name = "DIR")]
    pub dir: PathBuf,
    /// File name stem of the takes (`NAME_<n>_events.npy`) or of the session.
    #[arg(long, default_value = "take")]
    pub name: String,
    /// Classes in label order; keys 1–9 pick them.
    #[arg(long, value_delimiter = ',', default_value = DEFAULT_CLASSES)]
    pub classes: Vec<String>,
    /// Also take commands as UDP datagrams here (toggle, start, stop, quit, none, a class
    /// name): a foot pedal, as EDAT24's capture used through jAER, or a script.
    #[arg(long, value_name = "ADDR")]
    pub control: Option<SocketAddr>,
    /// Most events held while recording (16 bytes each); beyond it the recording is
    /// written and ended.
    #[arg(long, default_value_t = 50_000_000)]
    pub max_events: usize,
    #[command(flatten)]
    pub ipc: IpcArgs,
}

#[derive(clap::Args, Debug)]
pub struct TakesArgs {
    #[command(flatten)]
    pub bench: BenchArgs,
    /// The class of the takes (keys 1–9 switch it between takes).
    #[arg(long)]
    pub class: String,
    /// Seconds counted down before a take starts.
    #[arg(long, default_value_t = 3.0)]
    pub countdown_s: f64,
    /// End each take after this many seconds (otherwise the next press ends it).
    #[arg(long, value_name = "SECS")]
    pub duration_s: Option<f64>,
}

#[derive(clap::Args, Debug)]
pub struct SessionArgs {
    #[command(flatten)]
    pub bench: BenchArgs,
    /// Replace a session of that name.
    #[arg(long)]
    pub overwrite: bool,
}

#[derive(clap::Args, Debug)]
pub struct LabelsArgs {
    /// A session's events (`NAME_events.npy`, or any recording).
    #[arg(value_name = "RECORDING")]
    pub recording: PathBuf,
    /// Its labels file (`label, start_us, end_us`) [default: NAME.labels.csv beside it].
    #[arg(long, value_name = "CSV")]
    pub labels: Option<PathBuf>,
    /// Draw the labels under the event rate into this PNG.
    #[arg(long, value_name = "PNG")]
    pub plot: Option<PathBuf>,
    /// Cut one EDAT24 clip per labelled stretch into DIR/<class>/ (after correcting labels).
    #[arg(long, value_name = "DIR")]
    pub split_into: Option<PathBuf>,
    #[arg(long, value_delimiter = ',', default_value = DEFAULT_CLASSES)]
    pub classes: Vec<String>,
    #[command(flatten)]
    pub camera: SensorArgs,
}

evgest_pipeline::declare_stats! {
    /// The bench recorder's counters, in wire order.
    enum Count {
        Events = "events",
        Takes = "takes",
        /// Batches acquire published that this recorder never got.
        Missed = "drop_batches_missed",
        /// Events outside the sensor the batch names.
        Outside = "drop_outside_sensor",
        /// Control datagrams that were not a command (answered with what is allowed).
        BadCommands = "bad_commands",
    }
}

evgest_pipeline::declare_stats! {
    /// The bench recorder's timed steps.
    enum Step {
        Write = "write",
    }
}

enum State {
    Idle,
    Countdown(Instant),
    Recording(Instant),
}

enum Mode {
    Takes {
        class: usize,
        countdown: Duration,
        duration: Option<Duration>,
    },
    Session {
        track: LabelTrack,
    },
}

struct Bench {
    args: BenchArgs,
    mode: Mode,
    state: State,
    events: Vec<RawEvent>,
    raw: Vec<RawEvent>,
    /// The stream being recorded (acquire run, sensor, epoch): a change ends the recording.
    stream: Option<(u64, Sensor, u32)>,
    /// Newest sensor time seen, µs.
    last_t: Option<i64>,
    batches: SequenceGaps,
    control: Option<UdpSocket>,
    keys: Option<RawTerminal>,
    quit: bool,
    last_draw: Instant,
    stats: StatsRecorder,
}

/// The terminal in raw mode (single key presses) while the recorder runs.
struct RawTerminal;

impl RawTerminal {
    fn enable() -> Option<RawTerminal> {
        (std::io::stdin().is_terminal() && crossterm::terminal::enable_raw_mode().is_ok())
            .then_some(RawTerminal)
    }
}

impl Drop for RawTerminal {
    fn drop(&mut self) {
        let _ = crossterm::terminal::disable_raw_mode();
    }
}

/// Writes one EDAT24 clip (events from 0, labels in absolute µs) as the next take of `name`.
fn write_clip(dir: &Path, name: &str, events: &[RawEvent]) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let n = next_take(dir, name);
    let (npy_path, labels_path) = take_paths(dir, name, n);
    let (t0, t1) = (events[0].t, events[events.len() - 1].t);
    npy::write_events(&npy_path, events)
        .with_context(|| format!("writing {} (disk full?)", npy_path.display()))?;
    std::fs::write(&labels_path, labels::edat24_line(t0, t1))
        .with_context(|| format!("writing {}", labels_path.display()))?;
    Ok(npy_path)
}

/// One clip per labelled stretch into `dir/<class>/`; returns the paths.
fn write_clips(
    dir: &Path,
    name: &str,
    events: &[RawEvent],
    stretches: &[Stretch],
    classes: &[String],
) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for &(class, t0, t1) in stretches {
        let lo = events.partition_point(|e| e.t < t0);
        let hi = events.partition_point(|e| e.t < t1);
        if hi > lo {
            out.push(write_clip(
                &dir.join(&classes[class]),
                name,
                &events[lo..hi],
            )?);
        }
    }
    Ok(out)
}

fn say(raw: bool, text: &str) {
    // In raw mode a newline does not return the carriage.
    let text = if raw {
        text.replace('\n', "\r\n")
    } else {
        text.to_string()
    };
    eprint!("\r\x1b[2K{text}");
    let _ = std::io::stderr().flush();
}

impl Bench {
    fn raw(&self) -> bool {
        self.keys.is_some()
    }

    fn line(&self, text: &str) {
        say(self.raw(), &format!("{text}\n"));
    }

    fn class_name(&self, k: Option<usize>) -> &str {
        k.map_or("none", |k| self.args.classes[k].as_str())
    }

    fn command(&mut self, c: Command) -> Result<()> {
        let recording = matches!(self.state, State::Recording(_));
        match (&mut self.mode, c) {
            (_, Command::Quit) => self.quit = true,
            (Mode::Takes { .. }, Command::Toggle | Command::Stop) if recording => {
                self.end_take()?
            }
            (Mode::Takes { countdown, .. }, Command::Toggle | Command::Start)
                if matches!(self.state, State::Idle) =>
            {
                self.state = State::Countdown(Instant::now() + *countdown);
            }
            (Mode::Takes { class, .. }, Command::Label(Some(k))) if !recording => {
                *class = k;
                let name = self.args.classes[k].clone();
                self.line(&format!("takes of '{name}' from now on"));
            }
            (Mode::Session { track }, Command::Label(k)) => {
                let t = self.last_t.unwrap_or(i64::MIN / 2);
                track.set(k, t);
                let name = self.class_name(k).to_string();
                self.line(&format!("label: {name} from {:.2} s", self.secs(t)));
            }
            (Mode::Session { .. }, Command::Stop) => self.quit = true,
            _ => {}
        }
        Ok(())
    }

    fn secs(&self, t: i64) -> f64 {
        let t0 = self.events.first().map_or(t, |e| e.t);
        (t - t0) as f64 / 1e6
    }

    fn end_take(&mut self) -> Result<()> {
        self.state = State::Idle;
        let Mode::Takes { class, .. } = self.mode else {
            return Ok(());
        };
        if self.events.is_empty() {
            self.line("take had no events: is the camera streaming (is evgest-acquire running)? Not written.");
            return Ok(());
        }
        let t0 = Instant::now();
        let events = std::mem::take(&mut self.events);
        let dir = self.args.dir.join(&self.args.classes[class]);
        let path = write_clip(&dir, &self.args.name, &events)?;
        self.stats.time(Step::Write, t0.elapsed());
        self.stats.add(Count::Takes, 1);
        let secs = (events[events.len() - 1].t - events[0].t) as f64 / 1e6;
        self.line(&format!(
            "wrote {} ({} events, {secs:.2} s); space for the next take",
            path.display(),
            events.len()
        ));
        Ok(())
    }

    fn write_session(&mut self) -> Result<()> {
        let Mode::Session { track } = std::mem::replace(
            &mut self.mode,
            Mode::Session {
                track: LabelTrack::default(),
            },
        ) else {
            return Ok(());
        };
        if self.events.is_empty() {
            bail!(
                "the session had no events: is the camera streaming (is evgest-acquire running)? Nothing written."
            );
        }
        let t_origin = self.events[0].t;
        // In the stream's time (the clips cut the stream); the labels file counts from 0 as
        // the session's `.npy` does.
        let stretches: Vec<Stretch> = track
            .finish(self.last_t.unwrap_or(t_origin) + 1)
            .into_iter()
            .filter(|&(_, _, t_end)| t_end > t_origin)
            .collect();
        let dir = &self.args.dir;
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let name = &self.args.name;
        let npy_path = dir.join(format!("{name}_events.npy"));
        npy::write_events(&npy_path, &self.events)
            .with_context(|| format!("writing {} (disk full?)", npy_path.display()))?;
        let labelled: Vec<Labelled> = stretches
            .iter()
            .map(|&(c, t_start, t_end)| Labelled {
                label: self.args.classes[c].clone(),
                // A label given before the first event starts with it.
                t_start: t_start.max(t_origin) - t_origin,
                t_end: t_end - t_origin,
            })
            .collect();
        let labels_path = dir.join(format!("{name}.labels.csv"));
        std::fs::write(
            &labels_path,
            labels::write(
                &labelled,
                &format!("labels of {name}_events.npy, given live by evgest-acquire session"),
            ),
        )?;
        let clips = write_clips(dir, name, &self.events, &stretches, &self.args.classes)?;
        self.line(&format!(
            "wrote {} ({} events), {} ({} labelled stretches) and {} clips in the class folders",
            npy_path.display(),
            self.events.len(),
            labels_path.display(),
            labelled.len(),
            clips.len()
        ));
        Ok(())
    }

    fn status(&mut self) {
        if self.last_draw.elapsed() < Duration::from_millis(200) {
            return;
        }
        self.last_draw = Instant::now();
        let n = self.events.len();
        let text = match (&self.mode, &self.state) {
            (Mode::Takes { class, .. }, State::Idle) => format!(
                "[{}] ready: space starts a take ({})",
                self.args.classes[*class],
                key_help(&self.args.classes)
            ),
            (Mode::Takes { class, .. }, State::Countdown(at)) => format!(
                "[{}] starting in {:.0} …",
                self.args.classes[*class],
                at.saturating_duration_since(Instant::now())
                    .as_secs_f64()
                    .ceil()
            ),
            (Mode::Takes { class, .. }, State::Recording(at)) => format!(
                "[{}] ● REC {:.1} s, {n} events (space stops)",
                self.args.classes[*class],
                at.elapsed().as_secs_f64()
            ),
            (Mode::Session { track }, _) => format!(
                "● session {:.1} s, {n} events, now: {} ({})",
                self.last_t.map_or(0.0, |t| self.secs(t)),
                self.class_name(track.current()),
                key_help(&self.args.classes)
            ),
        };
        say(self.raw(), &text);
    }

    fn batch(&mut self, h: &BatchHeader, events: &[Event]) -> Result<()> {
        self.stats
            .add(Count::Missed, self.batches.push(h.batch_seq));
        let Ok(sensor) = Sensor::of_size(h.sensor_width, h.sensor_height) else {
            self.stats.add(Count::Outside, events.len() as u64);
            return Ok(());
        };
        let stream = (h.stream_id, sensor, h.epoch);
        // A session records from its start to its end (its state is always Recording).
        let recording = matches!(self.state, State::Recording(_));
        if recording && !self.events.is_empty() && self.stream.is_some_and(|s| s != stream) {
            self.line("the camera stream restarted (acquire restart, camera reset or another sensor): ending the recording here");
            match self.mode {
                Mode::Takes { .. } => self.end_take()?,
                Mode::Session { .. } => self.quit = true,
            }
            self.batches.reset();
        }
        self.stream = Some(stream);
        let outside = to_raw_events(sensor, events, &mut self.raw);
        self.stats.add(Count::Outside, outside);
        if let Some(e) = self.raw.last() {
            self.last_t = Some(e.t);
        }
        if recording && !self.quit {
            self.stats.add(Count::Events, self.raw.len() as u64);
            self.events.extend_from_slice(&self.raw);
            if self.events.len() >= self.args.max_events {
                self.line(&format!(
                    "{} events held (--max-events): writing and ending the recording",
                    self.events.len()
                ));
                match self.mode {
                    Mode::Takes { .. } => self.end_take()?,
                    Mode::Session { .. } => self.quit = true,
                }
            }
        }
        Ok(())
    }

    fn poll_commands(&mut self) -> Result<()> {
        let mut buf = [0u8; 256];
        let mut got = Vec::new();
        if let Some(sock) = &self.control {
            while let Ok((n, from)) = sock.recv_from(&mut buf) {
                let text = String::from_utf8_lossy(&buf[..n]).to_string();
                match parse_command(&text, &self.args.classes) {
                    Ok(c) => {
                        let _ = sock.send_to(b"ok\n", from);
                        got.push(c);
                    }
                    Err(why) => {
                        self.stats.add(Count::BadCommands, 1);
                        let _ = sock.send_to(format!("error: {why}\n").as_bytes(), from);
                    }
                }
            }
        }
        if self.keys.is_some() {
            use crossterm::event::{
                Event as Term, KeyCode, KeyEventKind, KeyModifiers, poll, read,
            };
            while poll(Duration::ZERO).unwrap_or(false) {
                if let Ok(Term::Key(k)) = read() {
                    if k.kind != KeyEventKind::Press {
                        continue;
                    }
                    let ch = match k.code {
                        KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => 'q',
                        KeyCode::Char(c) => c,
                        KeyCode::Enter => '\n',
                        KeyCode::Esc => '\u{1b}',
                        _ => continue,
                    };
                    got.extend(key_command(ch, &self.args.classes));
                }
            }
        }
        for c in got {
            self.command(c)?;
        }
        Ok(())
    }
}

impl Stage for Bench {
    type Inputs = ipc::Receiver<[Event], BatchHeader>;
    type Error = anyhow::Error;

    fn wake_on(input: &Self::Inputs) -> Vec<&ipc::Listener> {
        vec![&input.listener]
    }

    fn cycle(&mut self, input: &Self::Inputs) -> Result<Cycle> {
        let mut backlog = 0;
        while let Some(sample) = input.receive()? {
            backlog += 1;
            self.batch(sample.user_header(), sample.payload())?;
        }
        self.poll_commands()?;
        if let State::Countdown(at) = self.state
            && Instant::now() >= at
        {
            self.events.clear();
            self.state = State::Recording(Instant::now());
            self.line("● recording");
        }
        if let (
            Mode::Takes {
                duration: Some(d), ..
            },
            State::Recording(at),
        ) = (&self.mode, &self.state)
            && at.elapsed() >= *d
        {
            self.end_take()?;
        }
        self.status();
        Ok(Cycle { backlog, lag_us: 0 })
    }

    fn stats(&mut self) -> Option<&mut StatsRecorder> {
        Some(&mut self.stats)
    }

    fn max_wait(&self) -> Duration {
        Duration::from_millis(50)
    }

    fn finished(&self) -> bool {
        self.quit
    }

    fn stop(&mut self) -> Result<String> {
        match self.mode {
            Mode::Takes { .. } => {
                if matches!(self.state, State::Recording(_)) {
                    self.end_take()?;
                }
            }
            Mode::Session { .. } => self.write_session()?,
        }
        self.keys = None;
        Ok(format!(
            "{} events recorded, {} takes written, {} batches missed",
            self.stats.get(Count::Events),
            self.stats.get(Count::Takes),
            self.stats.get(Count::Missed)
        ))
    }
}

fn seconds(what: &str, s: f64) -> Result<Duration> {
    if !(s.is_finite() && (0.0..=3600.0).contains(&s)) {
        bail!("{what} {s}: give seconds from 0 to 3600");
    }
    Ok(Duration::from_secs_f64(s))
}

fn start(args: BenchArgs, mode: Mode, process: &'static str) -> Result<()> {
    if args.classes.is_empty() || args.classes.iter().any(|c| c.is_empty() || c.contains('/')) {
        bail!(
            "--classes {:?}: give plain class names (they become folder names)",
            args.classes
        );
    }
    if args.name.is_empty() || args.name.contains('/') {
        bail!("--name '{}': a plain file name stem", args.name);
    }
    let control = match args.control {
        Some(addr) => {
            let s = UdpSocket::bind(addr).with_context(|| {
                format!("--control {addr}: cannot listen there (in use? another port?)")
            })?;
            s.set_nonblocking(true)?;
            Some(s)
        }
        None => None,
    };
    let mut rt = StageRuntime::open(process, &args.ipc)?;
    let names = rt.names().clone();
    let input = ipc::events_receiver(rt.node(), &names)?;
    let stats = StatsRecorder::new::<Count, Step>(
        StageId::RECORD,
        "bench",
        (Count::Events, Count::Events),
        args.ipc.stats_interval(),
    );
    let keys = RawTerminal::enable();
    let ready = format!(
        "{} → {}{}",
        names.events(),
        args.dir.display(),
        args.control
            .map_or(String::new(), |a| format!(", commands on udp {a}"))
    );
    let state = match mode {
        Mode::Session { .. } => State::Recording(Instant::now()),
        Mode::Takes { .. } => State::Idle,
    };
    let mut bench = Bench {
        args,
        mode,
        state,
        events: Vec::new(),
        raw: Vec::new(),
        stream: None,
        last_t: None,
        batches: SequenceGaps::default(),
        control,
        keys,
        quit: false,
        last_draw: Instant::now() - Duration::from_secs(1),
        stats,
    };
    let result = rt.run(&mut bench, &input, &ready);
    bench.keys = None;
    eprintln!();
    result
}

pub fn run_takes(args: TakesArgs) -> Result<()> {
    let class = args
        .bench
        .classes
        .iter()
        .position(|c| c.eq_ignore_ascii_case(&args.class))
        .with_context(|| {
            format!(
                "--class {}: not one of --classes {:?}",
                args.class, args.bench.classes
            )
        })?;
    let mode = Mode::Takes {
        class,
        countdown: seconds("--countdown-s", args.countdown_s)?,
        duration: args
            .duration_s
            .map(|s| seconds("--duration-s", s))
            .transpose()?,
    };
    start(args.bench, mode, "evgest-acquire-takes")
}

pub fn run_session(args: SessionArgs) -> Result<()> {
    let p = args
        .bench
        .dir
        .join(format!("{}_events.npy", args.bench.name));
    if p.exists() && !args.overwrite {
        bail!(
            "{} exists: choose another --name, or pass --overwrite",
            p.display()
        );
    }
    let mode = Mode::Session {
        track: LabelTrack::default(),
    };
    start(args.bench, mode, "evgest-acquire-session")
}

/// Events per second in 100 ms bins, seconds from the first event.
fn event_rate(events: &[RawEvent]) -> Vec<(f64, f64)> {
    let Some(first) = events.first() else {
        return vec![];
    };
    let bin = 100_000i64;
    let n = ((events[events.len() - 1].t - first.t) / bin + 1) as usize;
    let mut counts = vec![0u64; n];
    for e in events {
        counts[((e.t - first.t) / bin) as usize] += 1;
    }
    counts
        .iter()
        .enumerate()
        .map(|(i, &c)| ((i as f64 + 0.5) * 0.1, c as f64 * 10.0))
        .collect()
}

pub fn run_labels(args: LabelsArgs) -> Result<()> {
    let labels_path = args.labels.clone().unwrap_or_else(|| {
        let name = args
            .recording
            .file_name()
            .unwrap_or_default()
            .to_string_lossy();
        let stem = name.trim_end_matches(".npy").trim_end_matches("_events");
        args.recording.with_file_name(format!("{stem}.labels.csv"))
    });
    let text = std::fs::read_to_string(&labels_path)
        .with_context(|| format!("reading {} (pass --labels)", labels_path.display()))?;
    let labelled = labels::parse(&text)
        .map_err(|e| anyhow::anyhow!("{}:{}: {}", labels_path.display(), e.line, e.why))?;
    let mut stretches = Vec::new();
    for l in &labelled {
        let c = args
            .classes
            .iter()
            .position(|c| c.eq_ignore_ascii_case(&l.label))
            .with_context(|| {
                format!(
                    "{}: label '{}' is not one of --classes {:?}",
                    labels_path.display(),
                    l.label,
                    args.classes
                )
            })?;
        stretches.push((c, l.t_start, l.t_end));
    }
    let rec = Recording::open(&args.recording, args.camera.sensor())?;
    let events = rec.events;
    if args.plot.is_none() && args.split_into.is_none() {
        bail!("say what to do: --plot PNG and/or --split-into DIR");
    }
    let t0 = events.first().map_or(0, |e| e.t);
    if let Some(png) = &args.plot {
        let spans: Vec<evgest_plot::Span> = stretches
            .iter()
            .map(|&(class, a, b)| evgest_plot::Span {
                t_start: (a - t0) as f64 / 1e6,
                t_end: (b - t0) as f64 / 1e6,
                class,
            })
            .collect();
        evgest_plot::labels_over_rate_png(
            png,
            &format!(
                "{}: labels over the event rate",
                args.recording
                    .file_name()
                    .unwrap_or_default()
                    .to_string_lossy()
            ),
            &args.classes,
            &spans,
            &event_rate(&events),
        )
        .with_context(|| format!("writing {}", png.display()))?;
        eprintln!("wrote {}", png.display());
    }
    if let Some(dir) = &args.split_into {
        let name = args
            .recording
            .file_name()
            .unwrap_or_default()
            .to_string_lossy();
        let stem = name
            .trim_end_matches(".npy")
            .trim_end_matches("_events")
            .to_string();
        let clips = write_clips(dir, &stem, &events, &stretches, &args.classes)?;
        eprintln!(
            "wrote {} clips into the class folders of {}",
            clips.len(),
            dir.display()
        );
    }
    Ok(())
}
