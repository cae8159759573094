//! A chaos soak: acquire, framer and classifier on the looped bundled recordings at real
//! time, watched by the monitor, while a seeded driver injects faults at random moments:
//! `kill -9` and restart of each stage, a framer restarted with another TBR period, classifier reloads with a good
//! and a bad model, the input stream restarted with new sequence numbers and a new time
//! base, and hostile datagrams of every kind (poisoned sequence numbers, forward time
//! jumps, a forged confirmed jump, truncated, oversize, a foreign sender, SPIF words).
//!
//! After every fault it checks that classifications resume within 2 s of the fault's end
//! and that no stage stays dead; after every input restart, that the new stream's frames
//! equal the offline frames of the same events; at the end, where every event went (the
//! ledger) and that no stage's memory grew. It prints the table of faults, recovery times
//! and events lost by cause.
//!
//! `EVGEST_CHAOS_SECS` sets the length (75 s by default, as CI runs it; the long run is
//! `EVGEST_CHAOS_SECS=600 cargo test --release -p evgest-tests --test chaos -- --nocapture`),
//! `EVGEST_CHAOS_SEED` the seed.

use evgest_formats::pacing::{Packing, datagrams};
use evgest_formats::recording::concatenate;
use evgest_formats::sensor::{RawDvs, Sensor};
use evgest_pipeline::ipc;
use evgest_tests::*;
use evgest_wire::{FrameHeader, StageStats};
use std::collections::{BTreeMap, HashMap};
use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A small seeded generator (SplitMix64): the same seed, the same faults.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
enum Fault {
    KillAcquire,
    KillFramer,
    KillClassifier,
    KillMonitor,
    FramerPeriod,
    ReloadGood,
    ReloadBad,
    StreamRestart,
    PoisonSeq,
    ForwardSeq,
    StaleSeq,
    TimeFlood,
    ForgedJump,
    Truncated,
    Oversize,
    Foreign,
    SpifWords,
}

const FAULTS: [Fault; 17] = [
    Fault::KillAcquire,
    Fault::KillFramer,
    Fault::KillClassifier,
    Fault::KillMonitor,
    Fault::FramerPeriod,
    Fault::ReloadGood,
    Fault::ReloadBad,
    Fault::StreamRestart,
    Fault::PoisonSeq,
    Fault::ForwardSeq,
    Fault::StaleSeq,
    Fault::TimeFlood,
    Fault::ForgedJump,
    Fault::Truncated,
    Fault::Oversize,
    Fault::Foreign,
    Fault::SpifWords,
];

impl Fault {
    /// Does it break the stream of windows (so a new window of fresh frames must fill)?
    fn interrupts(self) -> bool {
        matches!(
            self,
            Fault::KillAcquire
                | Fault::KillFramer
                | Fault::FramerPeriod
                | Fault::StreamRestart
                | Fault::ForgedJump
        )
    }
}

/// What the sender thread is told; it answers on `done` once it has acted.
enum Command {
    Restart { seq_step: u32, raw_step: i64 },
    Hostile(Fault),
    Stop,
}

/// Counts kept by the sender thread.
#[derive(Default)]
struct Sent {
    genuine: AtomicU64,
    genuine_while_down: AtomicU64,
    hostile_events: AtomicU64,
    /// Hostile events in datagrams that acquire refuses whole (foreign, oversize).
    hostile_refused: AtomicU64,
    /// (sent, genuine events sent so far) after every genuine datagram.
    timeline: Mutex<Vec<(Instant, u64)>>,
}

impl Sent {
    /// Genuine events sent between `from` and `to`.
    fn between(&self, from: Instant, to: Instant) -> u64 {
        let timeline = self.timeline.lock().unwrap();
        let until = |t: Instant| {
            let n = timeline.partition_point(|(at, _)| *at <= t);
            n.checked_sub(1).map_or(0, |k| timeline[k].1)
        };
        until(to) - until(from)
    }
}

const ADDRESS: RawDvs = RawDvs {
    raw_x: 100,
    raw_y: 90,
    on: true,
};

/// The genuine stream (the four recordings looped at real time) with hostile datagrams
/// slipped in on command, numbered in sequence where a fault needs a valid number.
fn sender(
    to: String,
    commands: mpsc::Receiver<Command>,
    done: mpsc::Sender<()>,
    down: Arc<AtomicBool>,
    sent: Arc<Sent>,
) -> impl FnOnce() {
    move || {
        let recs: Vec<_> = ["idle", "pick", "place", "screw"]
            .iter()
            .map(|c| {
                evgest_formats::recording::Recording::open(&recording(c), Sensor::DAVIS240C)
                    .unwrap()
            })
            .collect();
        let (events, _) = concatenate(&recs, 0);
        let cuts = datagrams(&events, Packing::default());
        let cycle = events.last().unwrap().t - events[0].t + 1;
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        let foreign = UdpSocket::bind("127.0.0.2:0").unwrap();
        let format = evgest_formats::jaer::DatagramFormat::default();
        let (mut seq, mut offset) = (1u32, 0i64);
        let (mut start, mut pos, mut round) = (Instant::now(), 0usize, 0i64);
        let mut last_raw = 0i64;
        let mut buf = Vec::new();
        let next = |s: u32| if s >= i32::MAX as u32 { 0 } else { s + 1 };
        let addr = Sensor::DAVIS240C.encode_address(ADDRESS);
        loop {
            match commands.try_recv() {
                Ok(Command::Stop) | Err(mpsc::TryRecvError::Disconnected) => return,
                Ok(Command::Restart { seq_step, raw_step }) => {
                    // New numbers ahead of the old ones (a restart numbered from 1 again is
                    // tested in faults.rs; here the frames must stay whole).
                    seq = seq.wrapping_add(seq_step) & 0x7FFF_FFFF;
                    // The new stream's first raw time is `raw_step` from the last one sent.
                    offset = last_raw + raw_step - events[0].t;
                    (start, pos, round) = (Instant::now(), 0, 0);
                    let _ = done.send(());
                    continue;
                }
                Ok(Command::Hostile(f)) => {
                    let header_only = |n: u32| n.to_be_bytes().to_vec();
                    let timed = |seq: u32, times: &[i64]| {
                        let words: Vec<(u32, i32)> =
                            times.iter().map(|&t| (addr, t as i32)).collect();
                        let mut b = Vec::new();
                        format.encode(seq, &words, &mut b);
                        b
                    };
                    let (datagrams, from_foreign): (Vec<Vec<u8>>, bool) = match f {
                        Fault::PoisonSeq => (vec![header_only(0xFFFF_FFF0)], false),
                        Fault::ForwardSeq => (
                            vec![header_only(seq.wrapping_add(500_000) & 0x7FFF_FFFF)],
                            false,
                        ),
                        Fault::StaleSeq => (
                            (5..7)
                                .map(|k| header_only(seq.wrapping_add((1 << 30) + k) & 0x7FFF_FFFF))
                                .collect(),
                            false,
                        ),
                        Fault::TimeFlood => {
                            let times: Vec<i64> =
                                (1..=30).map(|k| last_raw + k * 59_000_000).collect();
                            sent.hostile_events.fetch_add(30, Ordering::Relaxed);
                            (vec![timed(seq, &times)], false)
                        }
                        Fault::ForgedJump => {
                            let t = last_raw + 59_000_000;
                            sent.hostile_events.fetch_add(2, Ordering::Relaxed);
                            (vec![timed(seq, &[t, t + 1])], false)
                        }
                        Fault::Truncated => (vec![timed(seq, &[last_raw])[..7].to_vec()], false),
                        Fault::Oversize => {
                            let times =
                                vec![last_raw; evgest_formats::jaer::MAX_EVENTS_PER_DATAGRAM + 1];
                            sent.hostile_events
                                .fetch_add(times.len() as u64, Ordering::Relaxed);
                            sent.hostile_refused
                                .fetch_add(times.len() as u64, Ordering::Relaxed);
                            (vec![timed(seq, &times)], false)
                        }
                        Fault::Foreign => {
                            sent.hostile_events.fetch_add(10, Ordering::Relaxed);
                            sent.hostile_refused.fetch_add(10, Ordering::Relaxed);
                            (vec![timed(seq, &[last_raw; 10])], true)
                        }
                        Fault::SpifWords => (vec![[0xa4, 0x80, 0xd7, 0x80].repeat(17)], false),
                        _ => (vec![], false),
                    };
                    // These carry the next number in the sequence, as the genuine stream would.
                    if matches!(f, Fault::TimeFlood | Fault::ForgedJump | Fault::Truncated) {
                        seq = next(seq);
                    }
                    for d in datagrams {
                        let s = if from_foreign { &foreign } else { &socket };
                        let _ = s.send_to(&d, &to);
                    }
                    let _ = done.send(());
                    continue;
                }
                Err(mpsc::TryRecvError::Empty) => {}
            }
            let range = cuts[pos].clone();
            let chunk = &events[range];
            let shift = round * cycle;
            let due = start
                + Duration::from_micros((chunk.last().unwrap().t + shift - events[0].t) as u64);
            let now = Instant::now();
            if due > now {
                std::thread::sleep((due - now).min(Duration::from_millis(5)));
                continue;
            }
            let words: Vec<(u32, i32)> = chunk
                .iter()
                .map(|e| {
                    let a = Sensor::DAVIS240C.encode_address(RawDvs {
                        raw_x: e.raw_x,
                        raw_y: e.raw_y,
                        on: e.on,
                    });
                    (a, (e.t + shift + offset) as i32)
                })
                .collect();
            last_raw = chunk.last().unwrap().t + shift + offset;
            format.encode(seq, &words, &mut buf);
            seq = next(seq);
            let _ = socket.send_to(&buf, &to);
            let so_far = sent
                .genuine
                .fetch_add(chunk.len() as u64, Ordering::Relaxed)
                + chunk.len() as u64;
            sent.timeline.lock().unwrap().push((Instant::now(), so_far));
            if down.load(Ordering::Relaxed) {
                sent.genuine_while_down
                    .fetch_add(chunk.len() as u64, Ordering::Relaxed);
            }
            pos += 1;
            if pos == cuts.len() {
                (pos, round) = (0, round + 1);
            }
        }
    }
}

/// What the watcher thread has seen.
#[derive(Default)]
struct Observed {
    /// (received, classification's segment, last frame).
    classifications: Vec<(Instant, u32, u64)>,
    /// (received, header) of every frame.
    frames: Vec<(Instant, FrameHeader)>,
    /// Frames kept whole since `capture_from` (values and TBR images).
    captured: Vec<(FrameHeader, Vec<f32>, Vec<u8>)>,
    capture_from: Option<Instant>,
    /// The latest stats of every process: (stage, pid) → stats.
    stats: BTreeMap<(u32, u32), StageStats>,
    /// When those latest stats arrived.
    stats_at: BTreeMap<(u32, u32), Instant>,
}

fn watcher(prefix: String, seen: Arc<Mutex<Observed>>, stop: Arc<AtomicBool>) -> impl FnOnce() {
    move || {
        let names = ipc::Names::new(&prefix);
        let node = ipc::node("evgest-chaos-watch").unwrap();
        let frames = ipc::frames_receiver(&node, &names).unwrap();
        let classes = ipc::classifications_receiver(&node, &names).unwrap();
        let stats = ipc::stats_receiver(&node, &names).unwrap();
        while !stop.load(Ordering::Relaxed) {
            {
                let mut o = seen.lock().unwrap();
                let now = Instant::now();
                while let Some(f) = frames.subscriber.receive().unwrap() {
                    let f = f.payload();
                    o.frames.push((now, f.header));
                    if o.capture_from.is_some_and(|t| now >= t) {
                        o.captured
                            .push((f.header, f.values.to_vec(), f.tbr_pixels().to_vec()));
                    }
                }
                while let Some(c) = classes.subscriber.receive().unwrap() {
                    let c = c.payload();
                    assert!(
                        c.t_start <= c.t_end,
                        "a window's time runs backwards: {c:?}"
                    );
                    o.classifications.push((now, c.segment, c.last_frame));
                }
                while let Some(s) = stats.subscriber.receive().unwrap() {
                    let s = *s.payload();
                    o.stats.insert((s.stage.0, s.pid), s);
                    o.stats_at.insert((s.stage.0, s.pid), now);
                }
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

impl Observed {
    /// When classifications came back after `end`: for a fault that breaks the windows,
    /// the first one whose newest frame came after `end`, holds events and belongs to the
    /// new stream (another segment than the last frame before `end`, or a restarted
    /// framer's, which numbers from 0 again); otherwise the first one after `end`.
    fn resumed(&self, end: Instant, interrupts: bool) -> Option<Duration> {
        let before = self
            .frames
            .iter()
            .rev()
            .find(|(t, _)| *t <= end)
            .map(|(_, h)| (h.segment, h.index));
        let fresh: HashMap<(u32, u64), u32> = self
            .frames
            .iter()
            .rev()
            .take_while(|(t, _)| *t > end)
            .filter(|(_, h)| {
                before.is_none_or(|(segment, index)| h.segment != segment || h.index < index)
            })
            .map(|(_, h)| ((h.segment, h.index), h.event_count))
            .collect();
        self.classifications
            .iter()
            .rev()
            .take_while(|(t, _, _)| *t > end)
            .filter(|(_, segment, last)| {
                !interrupts || fresh.get(&(*segment, *last)).is_some_and(|&n| n > 0)
            })
            .last()
            .map(|(t, _, _)| *t - end)
    }

    /// The sum over every process of a stage of its latest counter value.
    fn total(&self, stage: u32, name: &str) -> u64 {
        self.stats
            .iter()
            .filter(|((s, _), _)| *s == stage)
            .filter_map(|(_, st)| st.counter(name))
            .sum()
    }
}

/// Resident memory of a process, KiB.
fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

struct Cell {
    prefix: String,
    to: String,
    model: String,
    card: std::path::PathBuf,
    acquire: Option<Stage>,
    framer: Option<Stage>,
    classifier: Option<Stage>,
    monitor: Option<Stage>,
    /// (spawned, ready) of every acquire: what it receives in between it publishes
    /// although the sender still counts it as sent while acquire was down.
    acquire_starts: Vec<(Instant, Instant)>,
}

/// Every stage reports its counts this often, ms.
const STATS_INTERVAL_MS: &str = "100";

/// A stretch of stream that a killed stage may have handled without reporting it: from
/// one stats interval before its last stats arrived (what it had read but not yet
/// counted) until it was dead, and for a framer until its successor was ready: until a
/// node removes the dead one (every stage does at its start, and once a second), acquire
/// still delivers into the dead framer's queue.
struct Unreported {
    stage: u32,
    from: Instant,
    to: Instant,
}

impl Unreported {
    /// Kills `running` (`kill -9`, waiting for it) and gives the stretch of `stage` it
    /// leaves unreported.
    fn kill(running: &mut Option<Stage>, seen: &Mutex<Observed>, stage: u32) -> Unreported {
        let process = running.take().unwrap();
        let pid = process.pid();
        process.kill9();
        let last = seen.lock().unwrap().stats_at.get(&(stage, pid)).copied();
        let last = last
            .unwrap_or_else(|| panic!("stage {stage} (pid {pid}) killed before its first stats"));
        Unreported {
            stage,
            from: last - Duration::from_millis(STATS_INTERVAL_MS.parse().unwrap()),
            to: Instant::now(),
        }
    }

    /// The same stretch, extended to now.
    fn until_now(self) -> Unreported {
        Unreported {
            to: Instant::now(),
            ..self
        }
    }
}

impl Cell {
    fn args<'a>(&'a self, extra: &[&'a str]) -> Vec<&'a str> {
        let mut a = vec![
            "--ipc-prefix",
            self.prefix.as_str(),
            "--stats-interval-ms",
            STATS_INTERVAL_MS,
        ];
        a.extend(extra);
        a
    }
    fn start_acquire(&mut self) {
        let args = self.args(&["--bind", &self.to, "--allow-sender", "127.0.0.1"]);
        let spawned = Instant::now();
        self.acquire = Some(Stage::start("evgest-acquire", &args));
        self.acquire_starts.push((spawned, Instant::now()));
    }
    fn start_framer(&mut self, extra: &[&str]) {
        let args = self.args(extra);
        self.framer = Some(Stage::start("evgest-framer", &args));
    }
    fn start_classifier(&mut self) {
        let args = self.args(&["--model", &self.model]);
        self.classifier = Some(Stage::start("evgest-classifier", &args));
    }
    fn start_monitor(&mut self) {
        let args = self.args(&["--plain"]);
        self.monitor = Some(Stage::start("evgest-monitor", &args));
    }
    fn stages(&mut self) -> Vec<&mut Stage> {
        [
            &mut self.acquire,
            &mut self.framer,
            &mut self.classifier,
            &mut self.monitor,
        ]
        .into_iter()
        .filter_map(|s| s.as_mut())
        .collect()
    }
}

/// Waits until the log of `stage` holds `text` more than `before` times.
fn wait_log(stage: &Stage, text: &str, before: usize) {
    let deadline = Instant::now() + Duration::from_secs(20);
    while stage.log().matches(text).count() <= before && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(
        stage.log().matches(text).count() > before,
        "no '{text}':\n{}",
        stage.log()
    );
}

#[test]
fn the_pipeline_survives_seeded_chaos() {
    let secs: u64 = std::env::var("EVGEST_CHAOS_SECS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(75);
    let seed: u64 = std::env::var("EVGEST_CHAOS_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2026);
    let mut rng = Rng(seed);
    // EVGEST_CHAOS_FAULTS=StreamRestart,KillFramer draws from these only (to reproduce one).
    let faults: Vec<Fault> = match std::env::var("EVGEST_CHAOS_FAULTS") {
        Ok(names) => names
            .split(',')
            .map(|name| {
                *FAULTS
                    .iter()
                    .find(|f| format!("{f:?}") == name.trim())
                    .unwrap_or_else(|| {
                        panic!("EVGEST_CHAOS_FAULTS: no fault {name:?} in {FAULTS:?}")
                    })
            })
            .collect(),
        Err(_) => FAULTS.to_vec(),
    };
    let dir = temp_dir("chaos");
    let src = repo().join("models/evgest-default");
    std::fs::copy(src.join("evgest-default.onnx"), dir.join("model.onnx")).unwrap();
    std::fs::copy(src.join("evgest-default.json"), dir.join("model.json")).unwrap();
    let good_card = std::fs::read_to_string(dir.join("model.json")).unwrap();
    let mut bad_card: serde_json::Value = serde_json::from_str(&good_card).unwrap();
    bad_card["tbr"]["period_us"] = serde_json::json!(50_000);
    let mut cell = Cell {
        prefix: unique_prefix("chaos"),
        to: format!("127.0.0.1:{}", free_port()),
        model: dir.join("model.onnx").display().to_string(),
        card: dir.join("model.json"),
        acquire: None,
        framer: None,
        classifier: None,
        monitor: None,
        acquire_starts: Vec::new(),
    };
    cell.start_acquire();
    cell.start_framer(&[]);
    cell.start_classifier();
    cell.start_monitor();

    let seen = Arc::new(Mutex::new(Observed::default()));
    let stop = Arc::new(AtomicBool::new(false));
    let watch = std::thread::spawn(watcher(cell.prefix.clone(), seen.clone(), stop.clone()));
    let (commands, rx) = mpsc::channel();
    let (done_tx, done) = mpsc::channel();
    let down = Arc::new(AtomicBool::new(false));
    let sent = Arc::new(Sent::default());
    let send = std::thread::spawn(sender(
        cell.to.clone(),
        rx,
        done_tx,
        down.clone(),
        sent.clone(),
    ));
    // A command's fault has happened once the sender says so.
    let act = |c: Command| {
        commands.send(c).unwrap();
        done.recv_timeout(Duration::from_secs(5)).unwrap();
    };

    let idle_offline = offline_frames(&[&recording("idle")], &[]);
    let started = Instant::now();
    let deadline = started + Duration::from_secs(secs);
    let resumed_at_start = loop {
        if let Some(d) = seen.lock().unwrap().resumed(started, false) {
            break d;
        }
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "no classification at start"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    eprintln!("chaos: seed {seed}, {secs} s; first classification after {resumed_at_start:?}");

    let mut recovery: BTreeMap<Fault, Vec<Duration>> = BTreeMap::new();
    let mut compared_streams = 0;
    let mut rss: HashMap<(String, u32), (Instant, Option<u64>, u64)> = HashMap::new();
    let mut restarts = 0u64;
    let mut unreported: Vec<Unreported> = Vec::new();
    let (mut reloads, mut refusals) = (0, 0);
    while Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(500 + rng.below(1500)));
        let fault = faults[rng.below(faults.len() as u64) as usize];
        match fault {
            Fault::KillAcquire => {
                let killed = Unreported::kill(&mut cell.acquire, &seen, 1);
                down.store(true, Ordering::Relaxed);
                unreported.push(killed);
                std::thread::sleep(Duration::from_millis(rng.below(500)));
                // Down until the new acquire says it is ready; what it receives between
                // binding its socket and that line it also publishes (counted twice, a few
                // tens of ms of stream: the ledger allows for it).
                cell.start_acquire();
                down.store(false, Ordering::Relaxed);
                restarts += 1;
            }
            Fault::KillFramer => {
                let killed = Unreported::kill(&mut cell.framer, &seen, 2);
                std::thread::sleep(Duration::from_millis(rng.below(500)));
                cell.start_framer(&[]);
                unreported.push(killed.until_now());
                restarts += 1;
            }
            Fault::KillClassifier => {
                cell.classifier.take().unwrap().kill9();
                std::thread::sleep(Duration::from_millis(rng.below(500)));
                cell.start_classifier();
                restarts += 1;
            }
            Fault::KillMonitor => {
                cell.monitor.take().unwrap().kill9();
                std::thread::sleep(Duration::from_millis(rng.below(500)));
                cell.start_monitor();
                restarts += 1;
            }
            Fault::FramerPeriod => {
                let killed = Unreported::kill(&mut cell.framer, &seen, 2);
                cell.start_framer(&["--period-us", "50000"]);
                unreported.push(killed.until_now());
                std::thread::sleep(Duration::from_millis(800 + rng.below(700)));
                let killed = Unreported::kill(&mut cell.framer, &seen, 2);
                cell.start_framer(&[]);
                unreported.push(killed.until_now());
                restarts += 2;
            }
            Fault::ReloadGood => {
                let c = cell.classifier.as_ref().unwrap();
                let before = c.log().matches("evgest-classifier: reloaded").count();
                c.signal("HUP");
                wait_log(c, "evgest-classifier: reloaded", before);
                reloads += 1;
            }
            Fault::ReloadBad => {
                std::fs::write(&cell.card, bad_card.to_string()).unwrap();
                let c = cell.classifier.as_ref().unwrap();
                let before = c.log().matches("reload failed").count();
                c.signal("HUP");
                wait_log(c, "reload failed", before);
                std::fs::write(&cell.card, &good_card).unwrap();
                refusals += 1;
            }
            Fault::StreamRestart => {
                // A time base at least 100 s away on the 32-bit clock: a new epoch.
                let raw_step = 100_000_000 + rng.below(4_000_000_000) as i64;
                let seq_step = 2000 + rng.below((1 << 30) - 4000) as u32;
                seen.lock().unwrap().capture_from = Some(Instant::now());
                act(Command::Restart { seq_step, raw_step });
            }
            hostile => act(Command::Hostile(hostile)),
        }
        let end = Instant::now();
        // Recovery: within 2 s of the fault's end.
        let took = loop {
            if let Some(d) = seen.lock().unwrap().resumed(end, fault.interrupts()) {
                break Some(d);
            }
            if end.elapsed() > Duration::from_secs(5) {
                break None;
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        for s in cell.stages() {
            assert!(s.alive(), "{} died after {fault:?}:\n{}", s.name, s.log());
        }
        let took = took.unwrap_or_else(|| panic!("no classification within 5 s after {fault:?}"));
        assert!(
            took < Duration::from_secs(2),
            "{fault:?}: classifications resumed after {took:?}"
        );
        recovery.entry(fault).or_default().push(took);
        // The history a failure is read against (printed with it).
        eprintln!(
            "chaos: {:7.3} s {fault:?}, classifying again after {:.0} ms",
            (end - started).as_secs_f64(),
            took.as_secs_f64() * 1e3
        );

        if fault == Fault::StreamRestart {
            // The new stream's frames equal the offline frames of the same events (the
            // idle recording comes first; its last frame runs into pick).
            let n = idle_offline.values.shape()[0] - 1;
            let wait = Instant::now() + Duration::from_secs(10);
            let frames = loop {
                let captured = {
                    let mut o = seen.lock().unwrap();
                    let newest = o.captured.iter().map(|c| c.0.segment).max();
                    let mine: Vec<_> = o
                        .captured
                        .iter()
                        .filter(|c| Some(c.0.segment) == newest)
                        .cloned()
                        .collect();
                    if mine.len() > n || Instant::now() > wait {
                        o.capture_from = None;
                        o.captured.clear();
                        Some(mine)
                    } else {
                        None
                    }
                };
                if let Some(c) = captured {
                    break c;
                }
                std::thread::sleep(Duration::from_millis(20));
            };
            assert!(
                frames.len() > n,
                "the new stream gave {} frames",
                frames.len()
            );
            let live = Received {
                headers: frames.iter().map(|f| f.0).collect(),
                values: frames.iter().map(|f| f.1.clone()).collect(),
                tbr: frames.iter().map(|f| f.2.clone()).collect(),
                stats: vec![],
            }
            .part(0..n);
            let offline = offline_frames(&[&recording("idle")], &[]).first(n);
            {
                // What to look at first when they differ.
                let o = seen.lock().unwrap();
                eprintln!(
                    "restarted stream {}: so far framer drop_late_events {}, acquire \
                     drop_time_outliers {}, epochs {}",
                    compared_streams + 1,
                    o.total(2, "drop_late_events"),
                    o.total(1, "drop_time_outliers"),
                    o.total(1, "epochs"),
                );
            }
            assert_same_frames(&live, &offline, false);
            compared_streams += 1;
        }
        // Memory: every stage process, from 3 s after its start.
        for s in cell.stages() {
            let key = (s.name.clone(), s.pid());
            let entry = rss.entry(key).or_insert((Instant::now(), None, 0));
            if let Some(kib) = rss_kib(s.pid()) {
                if entry.0.elapsed() > Duration::from_secs(3) && entry.1.is_none() {
                    entry.1 = Some(kib);
                }
                entry.2 = kib;
            }
        }
    }
    std::thread::sleep(Duration::from_millis(500));
    commands.send(Command::Stop).unwrap();
    send.join().unwrap();
    std::thread::sleep(Duration::from_millis(800));
    stop.store(true, Ordering::Relaxed);
    watch.join().unwrap();

    // The table of faults and recovery times.
    eprintln!("\n| fault | injected | recovery p50 | recovery max |\n|---|---|---|---|");
    let mut all = Vec::new();
    for (fault, times) in &recovery {
        let mut t = times.clone();
        t.sort();
        all.extend(t.iter().copied());
        eprintln!(
            "| {fault:?} | {} | {:.0} ms | {:.0} ms |",
            t.len(),
            t[t.len() / 2].as_secs_f64() * 1e3,
            t.last().unwrap().as_secs_f64() * 1e3
        );
    }
    all.sort();
    let injected = all.len();
    eprintln!(
        "| all | {injected} | {:.0} ms | {:.0} ms |",
        all[injected / 2].as_secs_f64() * 1e3,
        all.last().unwrap().as_secs_f64() * 1e3
    );

    // The ledger: where every event went.
    let o = seen.lock().unwrap();
    let genuine = sent.genuine.load(Ordering::Relaxed);
    let hostile = sent.hostile_events.load(Ordering::Relaxed);
    let while_down = sent.genuine_while_down.load(Ordering::Relaxed);
    let refused = sent.hostile_refused.load(Ordering::Relaxed);
    let a = |name: &str| o.total(1, name);
    let f = |name: &str| o.total(2, name);
    // acquire's `events` are the events it published; with no subscriber (a framer
    // down) or no free sample it publishes nothing and counts them there instead.
    let published = a("events");
    let not_published = a("drop_no_subscriber") + a("drop_loan_failed");
    let acquire_side = published
        + not_published
        + a("drop_time_outliers")
        + a("drop_outside_sensor")
        + a("drop_mixed_time_base")
        + while_down
        + refused;
    // A killed stage's last stretch, and what a restarted acquire receives before its
    // ready line (the sender counts that as sent while acquire was down).
    let unreported_by = |stage: u32| -> u64 {
        unreported
            .iter()
            .filter(|u| u.stage == stage)
            .map(|u| sent.between(u.from, u.to))
            .sum()
    };
    let acquire_unreported = unreported_by(1);
    let framer_unreported = unreported_by(2);
    let before_ready: u64 = cell
        .acquire_starts
        .iter()
        .map(|(spawned, ready)| sent.between(*spawned, *ready))
        .sum();
    let acquire_balance = (genuine + hostile) as i64 - acquire_side as i64;
    // Published to the framer: a sample that reached no framer counts as undelivered.
    let delivered = published - a("drop_ipc_undelivered");
    let framed: u64 = o.frames.iter().map(|(_, h)| h.event_count as u64).sum();
    let framer_in = f("events");
    let framer_balance = delivered as i64 - framer_in as i64;
    let framer_side = framed + f("drop_late_events") + f("drop_outside_sensor");
    let rows: [(&str, i64); 18] = [
        ("sent: genuine events", genuine as i64),
        ("sent: hostile events", hostile as i64),
        ("acquire: published", published as i64),
        (
            "acquire: not published (no subscriber, no free sample)",
            not_published as i64,
        ),
        (
            "acquire: drop_time_outliers",
            a("drop_time_outliers") as i64,
        ),
        (
            "acquire: drop_mixed_time_base",
            a("drop_mixed_time_base") as i64,
        ),
        (
            "acquire: refused whole datagrams (foreign, oversize)",
            refused as i64,
        ),
        ("sent while acquire was down", while_down as i64),
        ("acquire: sent − accounted", acquire_balance),
        (
            "  allowed: sent while a killed acquire had not reported",
            acquire_unreported as i64,
        ),
        (
            "  allowed (negative): sent before a restarted acquire was ready",
            before_ready as i64,
        ),
        (
            "acquire → framer: drop_ipc_undelivered",
            a("drop_ipc_undelivered") as i64,
        ),
        ("framer: received", framer_in as i64),
        ("acquire delivered − framer received", framer_balance),
        (
            "  allowed: sent from a killed framer's last stats to its successor's ready line",
            framer_unreported as i64,
        ),
        ("framer: framed (events in frames seen)", framed as i64),
        ("framer: drop_late_events", f("drop_late_events") as i64),
        (
            "framer: received − framed (+ in unfinished frames at kills, − framed after a killed framer's last stats)",
            framer_in as i64 - framer_side as i64,
        ),
    ];
    eprintln!("\n| events | count |\n|---|---|");
    for (what, n) in rows {
        eprintln!("| {what} | {n} |");
    }
    let datagram_drops = [
        "drop_bad_sequence",
        "drop_unconfirmed_jump",
        "drop_stale",
        "drop_duplicate",
        "drop_malformed",
        "drop_foreign_sender",
        "drop_udp_lost",
        "drop_socket_overflow",
    ];
    eprintln!("\n| datagrams | count |\n|---|---|");
    for name in datagram_drops {
        eprintln!("| acquire: {name} | {} |", a(name));
    }
    eprintln!(
        "\n{restarts} stage restarts, {reloads} good reloads, {refusals} refused reloads, \
         {compared_streams} restarted streams compared with offline frames"
    );
    // Every event sent is published, counted as dropped, or was sent while acquire was
    // down. The only exceptions are what a killed acquire read after its last stats
    // (short) and what a restarted one received before its ready line (counted twice).
    assert!(
        acquire_balance <= acquire_unreported as i64,
        "{acquire_balance} events unaccounted at acquire: only {acquire_unreported} were sent \
         while a killed acquire had not reported them"
    );
    assert!(
        -acquire_balance <= before_ready as i64,
        "{} events counted twice at acquire: only {before_ready} were sent before a restarted \
         acquire was ready",
        -acquire_balance
    );
    // Every event delivered reaches the framer's count, except what a killed framer read
    // after its last stats or was delivered into its queue until its successor started;
    // the framer can count more than was reported published only by what a killed acquire
    // published after its last stats.
    assert!(
        framer_balance <= framer_unreported as i64,
        "{framer_balance} events delivered but not received by the framer: only \
         {framer_unreported} were sent between a killed framer's last stats and its \
         successor's ready line"
    );
    assert!(
        -framer_balance <= acquire_unreported as i64,
        "the framer received {} events more than acquire delivered: only {acquire_unreported} \
         were sent while a killed acquire had not reported them",
        -framer_balance
    );
    // Every hostile datagram is dropped under its own count, and no genuine one is.
    let count = |f: Fault| recovery.get(&f).map_or(0, Vec::len) as u64;
    let expected = [
        ("drop_unconfirmed_jump", count(Fault::ForwardSeq)),
        (
            "drop_bad_sequence",
            count(Fault::PoisonSeq) + count(Fault::SpifWords),
        ),
        ("drop_stale", 2 * count(Fault::StaleSeq)),
        (
            "drop_malformed",
            count(Fault::Truncated) + count(Fault::Oversize),
        ),
        ("drop_foreign_sender", count(Fault::Foreign)),
        ("drop_duplicate", 0),
    ];
    for (name, n) in expected {
        assert_eq!(a(name), n, "acquire's {name}");
    }
    // A truncated datagram carries a genuine number: the sequence sees it as lost.
    let truncated = count(Fault::Truncated);
    assert!(
        a("drop_udp_lost") <= truncated,
        "only the truncated datagrams count as lost: {} > {truncated}",
        a("drop_udp_lost")
    );
    drop(o);

    eprintln!("\n| process | RSS after 3 s | RSS last | growth |\n|---|---|---|---|");
    for ((name, pid), (_, first, last)) in &rss {
        if let Some(first) = first {
            let growth = *last as i64 - *first as i64;
            eprintln!("| {name} {pid} | {first} KiB | {last} KiB | {growth} KiB |");
            assert!(growth < 32 * 1024, "{name} grew by {growth} KiB");
        }
    }
    assert!(
        injected >= secs as usize / 4,
        "only {injected} faults in {secs} s"
    );
    for s in cell.stages() {
        assert!(s.alive(), "{} is not running at the end", s.name);
    }
}
