//! Test harness: starts the real stage binaries as child processes, waits until each says
//! it is ready, and stops them with SIGTERM (checking they exit cleanly).

#![deny(missing_docs)]

use evgest_pipeline::ipc;
use evgest_wire::{FrameHeader, StageStats};
use std::io::{BufRead, BufReader, Write};
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The repository root.
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A test whose outside tool is missing: under CI (`CI` set, as `.ci/run` runs) that is a
/// failure, since CI installs every tool its tests use; elsewhere the test says it skipped,
/// at once and past the test harness's output capture, and the test binary's last line
/// names every test that skipped this way and how to install what it needed.
pub fn skip_or_fail_without(tool: &str, install: &str) {
    assert!(
        std::env::var_os("CI").is_none(),
        "{tool} is not installed but CI is set: CI must install it ({install})"
    );
    let test = std::thread::current()
        .name()
        .unwrap_or("a test")
        .to_string();
    // Written to the stream itself: the harness captures only print!/eprint!.
    let _ = writeln!(
        std::io::stderr(),
        "SKIPPED: {test}: {tool} is not installed ({install})"
    );
    SKIPPED
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .push(format!("{test} ({tool}: {install})"));
    static REPORT: std::sync::Once = std::sync::Once::new();
    // SAFETY: `report_skipped` is a plain function that only locks a static and writes.
    REPORT.call_once(|| unsafe {
        libc::atexit(report_skipped);
    });
}

/// The tests that skipped for want of a tool, said once more when the test binary exits.
static SKIPPED: Mutex<Vec<String>> = Mutex::new(Vec::new());

/// The one line after the harness's summary: how many real-client tests did not run and
/// what each needs.
extern "C" fn report_skipped() {
    let list = SKIPPED.lock().unwrap_or_else(|e| e.into_inner());
    if !list.is_empty() {
        let _ = writeln!(
            std::io::stderr(),
            "SKIPPED {} test(s) whose real client is not installed (they passed without \
             running; CI fails them): {}",
            list.len(),
            list.join("; ")
        );
    }
}

/// How to install the Python tools of the event-camera tests (faery, evt3, dv-processing,
/// eclipse-zenoh, rosbags); `.ci/run` does it.
pub const EVENTS_INSTALL: &str = "python3 -m venv V && V/bin/pip install faery==0.7.1 \
    evt3==0.4.1 dv-processing==2.0.4 eclipse-zenoh==1.10.2 rosbags==0.11.9 xxhash==4.1.0 numpy; \
    EVGEST_EVENTS_PYTHON=V/bin/python";

/// The Python with those tools (`EVGEST_EVENTS_PYTHON`); None after saying so (or failing
/// under CI) when it is not given.
pub fn events_python(what: &str) -> Option<PathBuf> {
    match std::env::var_os("EVGEST_EVENTS_PYTHON") {
        Some(p) => Some(PathBuf::from(p)),
        None => {
            skip_or_fail_without(&format!("{what} (EVGEST_EVENTS_PYTHON)"), EVENTS_INSTALL);
            None
        }
    }
}

/// How to give the tests the Zenoh client that Jazzy's rmw_zenoh 0.2.5 vendors.
pub const ZENOH_1_4_INSTALL: &str = "python3 -m venv V && V/bin/pip install eclipse-zenoh==1.4.0; EVGEST_ZENOH_1_4_PYTHON=V/bin/python";

/// The Python with eclipse-zenoh 1.4.0 (`EVGEST_ZENOH_1_4_PYTHON`); None after saying so
/// (or failing under CI) when it is not given.
pub fn zenoh_1_4_python(what: &str) -> Option<PathBuf> {
    match std::env::var_os("EVGEST_ZENOH_1_4_PYTHON") {
        Some(p) => Some(PathBuf::from(p)),
        None => {
            skip_or_fail_without(
                &format!("{what} (EVGEST_ZENOH_1_4_PYTHON)"),
                ZENOH_1_4_INSTALL,
            );
            None
        }
    }
}

/// An event as the event-camera tests compare it: time µs, x, y, polarity (1 = ON).
pub type ImageEvent = (i64, u16, u16, u8);

/// A bundled recording's events in image coordinates (as DV, ROS 2 drivers and Prophesee
/// tools give them), in order.
pub fn image_events(class: &str) -> Vec<ImageEvent> {
    use evgest_formats::sensor::Sensor;
    let rec =
        evgest_formats::recording::Recording::open(&recording(class), Sensor::DAVIS240C).unwrap();
    rec.events
        .iter()
        .map(|e| {
            let (x, y) = Sensor::DAVIS240C.to_image(e.raw_x, e.raw_y).unwrap();
            (e.t, x, y, e.on as u8)
        })
        .collect()
}

/// The classes of the bundled recordings, one recording each, in the order they are replayed.
pub const CLASSES: [&str; 4] = ["idle", "pick", "place", "screw"];

/// A bundled EDAT24 recording by class name.
pub fn recording(class: &str) -> PathBuf {
    repo().join(format!("data/edat24/{class}/{class}_example_events.npy"))
}

/// The four bundled recordings as command-line arguments, in [`CLASSES`] order (back to
/// back, the changes between them give windows that are not sure).
pub fn recording_args() -> Vec<String> {
    CLASSES.map(|c| recording(c).display().to_string()).to_vec()
}

/// A path of a built binary (`cargo build --release` puts them beside the test's deps/).
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap().parent().unwrap();
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is missing: build the binaries first (cargo build --release --workspace)",
        path.display()
    );
    path
}

/// A service prefix no other test uses, so tests run in parallel without seeing each other.
pub fn unique_prefix(test: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "evgest-test-{}-{}-{}",
        std::process::id(),
        test,
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// A port free right now on loopback for both UDP and TCP. It is taken from below the
/// kernel's ephemeral range (32768–60999 on Linux), so no socket bound to port 0 elsewhere
/// (a Zenoh peer, another test) can take it between this call and its use; each call in a
/// process gives another port.
pub fn free_port() -> u16 {
    const FIRST: u32 = 20_000;
    const SPAN: u32 = 12_000;
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let start = (std::process::id() % 100) * 120;
    for _ in 0..SPAN {
        let port = (FIRST + (start + NEXT.fetch_add(1, Ordering::Relaxed)) % SPAN) as u16;
        if UdpSocket::bind(("127.0.0.1", port)).is_ok()
            && std::net::TcpListener::bind(("127.0.0.1", port)).is_ok()
        {
            return port;
        }
    }
    panic!("no free port between {FIRST} and {}", FIRST + SPAN);
}

/// A running stage process with its stderr collected.
pub struct Stage {
    /// The binary's name (or the tool's program), as messages name it.
    pub name: String,
    child: Option<Child>,
    log: Arc<Mutex<Vec<String>>>,
    out: Arc<Mutex<Vec<String>>>,
    stdout: Option<std::thread::JoinHandle<()>>,
}

impl Stage {
    /// Starts `binary` with `args` and waits for its "ready" line (panics after 30 s).
    pub fn start(binary: &str, args: &[&str]) -> Stage {
        Stage::start_program(binary, &bin(binary), args)
    }

    /// [`Stage::start`] for a program that is not ours (found on PATH, e.g. `node`).
    pub fn start_tool(program: &str, args: &[&str]) -> Stage {
        Stage::start_program(program, Path::new(program), args)
    }

    fn start_program(binary: &str, path: &Path, args: &[&str]) -> Stage {
        let mut child = Command::new(path)
            .args(args)
            .current_dir(repo())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("starting {binary}: {e}"));
        let log = Arc::new(Mutex::new(Vec::new()));
        let (ready_tx, ready_rx) = mpsc::channel();
        let stderr = child.stderr.take().unwrap();
        let log2 = Arc::clone(&log);
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                let ready = line.contains(": ready");
                // Logged before the wake-up: a test reads the ready line right after.
                log2.lock().unwrap().push(line);
                if ready {
                    let _ = ready_tx.send(());
                }
            }
        });
        let stdout = child.stdout.take().unwrap();
        let out = Arc::new(Mutex::new(Vec::new()));
        let out2 = Arc::clone(&out);
        let stdout = std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                out2.lock().unwrap().push(line);
            }
        });
        let mut stage = Stage {
            name: binary.to_string(),
            child: Some(child),
            log,
            out,
            stdout: Some(stdout),
        };
        if ready_rx.recv_timeout(Duration::from_secs(30)).is_err() {
            panic!("{binary} did not become ready:\n{}", stage.log());
        }
        if let Some(status) = stage.child.as_mut().unwrap().try_wait().unwrap() {
            panic!("{binary} exited at start ({status}):\n{}", stage.log());
        }
        stage
    }

    /// Kills the process with SIGKILL, as a crash would: no cleanup of any kind.
    pub fn kill9(mut self) {
        let mut child = self.child.take().unwrap();
        signal(child.id(), "KILL");
        let _ = child.wait();
    }

    /// Sends a signal by name (HUP, TERM, ...).
    pub fn signal(&self, sig: &str) {
        signal(self.child.as_ref().unwrap().id(), sig);
    }

    /// Is the process still running?
    pub fn alive(&mut self) -> bool {
        self.child
            .as_mut()
            .is_some_and(|c| c.try_wait().unwrap().is_none())
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.as_ref().unwrap().id()
    }

    /// The stderr lines so far, joined by newlines.
    pub fn log(&self) -> String {
        self.log.lock().unwrap().join("\n")
    }

    /// Sends SIGTERM, expects exit status 0 within 10 s, returns its stdout lines.
    pub fn stop(mut self) -> Vec<String> {
        signal(self.pid(), "TERM");
        self.expect_clean_exit(Duration::from_secs(10), "SIGTERM");
        std::mem::take(&mut *self.out.lock().unwrap())
    }

    /// Waits for a process that ends by itself; expects exit status 0 within `within`
    /// (otherwise kills it and panics). Returns its stderr log.
    pub fn wait_exit(mut self, within: Duration) -> String {
        self.expect_clean_exit(within, "start");
        self.log()
    }

    /// Waits up to `within` (counted from `since`, for the message) for exit status 0,
    /// killing the process and panicking otherwise; then joins its stdout reader.
    fn expect_clean_exit(&mut self, within: Duration, since: &str) {
        let mut child = self.child.take().unwrap();
        let deadline = Instant::now() + within;
        let status = loop {
            if let Some(status) = child.try_wait().unwrap() {
                break status;
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                panic!(
                    "{} still running {within:?} after {since}:\n{}",
                    self.name,
                    self.log()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        assert!(
            status.success(),
            "{} exited with {status} (after {since}):\n{}",
            self.name,
            self.log()
        );
        self.stdout.take().unwrap().join().unwrap();
    }

    /// What the process printed on stdout so far.
    pub fn stdout_lines(&self) -> Vec<String> {
        self.out.lock().unwrap().clone()
    }

    /// Its stdout so far as JSON lines (a client that prints one object per line).
    pub fn json_lines(&self) -> Vec<serde_json::Value> {
        self.stdout_lines()
            .iter()
            .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
            .collect()
    }

    /// Waits until its JSON lines hold `n` whose `topic` is `topic`, and returns them all;
    /// panics after `within` with `context()` (logs worth reading then).
    pub fn wait_for_topic(
        &self,
        topic: &str,
        n: usize,
        within: Duration,
        context: impl Fn() -> String,
    ) -> Vec<serde_json::Value> {
        let deadline = Instant::now() + within;
        loop {
            let got = self.json_lines();
            let seen = got.iter().filter(|l| l["topic"] == topic).count();
            if seen >= n {
                return got;
            }
            assert!(
                Instant::now() < deadline,
                "{}: {seen} of {n} messages on {topic} after {within:?}\n{}\n{}",
                self.name,
                self.log(),
                context()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

/// Replays bundled recordings (by class name) to acquire at `to`, back to back, and waits
/// for the replay to end.
pub fn replay(to: &str, speed: &str, classes: &[&str]) {
    let files: Vec<String> = classes
        .iter()
        .map(|c| recording(c).display().to_string())
        .collect();
    let mut args = vec!["replay", "--speed", speed, "--to", to];
    args.extend(files.iter().map(String::as_str));
    run("evgest-acquire", &args);
}

impl Drop for Stage {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Sends a signal by name (KILL, STOP, ...) to a process, through `kill`.
pub fn signal(pid: u32, sig: &str) {
    Command::new("kill")
        .arg(format!("-{sig}"))
        .arg(pid.to_string())
        .status()
        .expect("running kill");
}

/// Runs a binary to completion; panics with its output unless it exits 0.
pub fn run(binary: &str, args: &[&str]) -> String {
    let (code, text) = run_status(binary, args);
    assert_eq!(code, 0, "{binary} {args:?} failed (exit {code}):\n{text}");
    text
}

/// The front of the pipeline most tests feed: acquire on a free loopback port and a framer,
/// under a fresh prefix, both with stats every 100 ms.
pub struct Front {
    /// The service prefix both stages run under, fresh for the test.
    pub prefix: String,
    /// acquire's UDP address.
    pub to: String,
    /// `evgest-acquire`, listening on `to`.
    pub acquire: Stage,
    /// `evgest-framer`, framing what acquire publishes.
    pub framer: Stage,
}

impl Front {
    /// Starts both; `acquire_args` and `framer_args` come after the common options.
    pub fn start(test: &str, acquire_args: &[&str], framer_args: &[&str]) -> Front {
        let prefix = unique_prefix(test);
        let to = format!("127.0.0.1:{}", free_port());
        let common = [
            "--ipc-prefix",
            prefix.as_str(),
            "--stats-interval-ms",
            "100",
        ];
        let mut args = vec!["--bind", to.as_str()];
        args.extend(common);
        args.extend(acquire_args);
        let acquire = Stage::start("evgest-acquire", &args);
        let mut args = common.to_vec();
        args.extend(framer_args);
        let framer = Stage::start("evgest-framer", &args);
        Front {
            prefix,
            to,
            acquire,
            framer,
        }
    }

    /// Stops both, checking they exit cleanly.
    pub fn stop(self) {
        self.acquire.stop();
        self.framer.stop();
    }
}

/// Runs a binary to completion and returns (exit code, combined output).
pub fn run_status(binary: &str, args: &[&str]) -> (i32, String) {
    let out = Command::new(bin(binary))
        .args(args)
        .current_dir(repo())
        .output()
        .unwrap();
    (out.status.code().unwrap_or(-1), output_text(&out))
}

/// A finished process's stdout then stderr, as text.
pub fn output_text(out: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// `evgest-acquire replay --loop` of the four bundled recordings to `to` at `speed`× real
/// time, until the test kills it.
pub fn loop_replay(to: &str, speed: &str) -> Child {
    loop_replay_with(to, speed, &[])
}

/// [`loop_replay`] with more replay options (`--time-offset-us`, `--first-seq`, ...).
pub fn loop_replay_with(to: &str, speed: &str, extra: &[&str]) -> Child {
    Command::new(bin("evgest-acquire"))
        .args(["replay", "--loop", "--speed", speed, "--to", to])
        .args(extra)
        .args(recording_args())
        .current_dir(repo())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// The probabilities of each window in a `windows.csv` of `evgest-classifier offline`, by
/// the window's first frame: (class, probability) in the file's column order.
pub fn window_probabilities(csv: &str) -> std::collections::BTreeMap<u64, Vec<(String, f64)>> {
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let first = header.iter().position(|h| *h == "first_frame").unwrap();
    csv.lines()
        .skip(1)
        .map(|row| {
            let cells: Vec<&str> = row.split(',').collect();
            let p = header
                .iter()
                .zip(&cells)
                .filter_map(|(h, v)| Some((h.strip_prefix("p_")?.to_string(), v.parse().unwrap())))
                .collect();
            (cells[first].parse().unwrap(), p)
        })
        .collect()
}

/// A fresh temporary folder for one test.
pub fn temp_dir(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(unique_prefix(test));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Offline frames as `evgest-framer offline` writes them.
pub struct OfflineFrames {
    /// `frames.npy`: the model frames, `n × 64 × 64 × 3`.
    pub values: ndarray::Array4<f32>,
    /// `tbr.npy`: the grey TBR images, `n × height × width`.
    pub tbr: ndarray::Array3<u8>,
    /// `frames.json`: the sensor, fit, parameters, and each frame's `t_start`, `t_end` and
    /// `events`.
    pub meta: serde_json::Value,
}

/// Runs `evgest-framer offline` on `recordings` (with the `extra` options) into a fresh
/// temporary folder and reads back what it wrote; panics if it fails.
pub fn offline_frames(recordings: &[&Path], extra: &[&str]) -> OfflineFrames {
    let out = temp_dir("offline");
    let mut args: Vec<String> = vec!["offline".into()];
    args.extend(recordings.iter().map(|p| p.display().to_string()));
    args.extend(["--out".into(), out.display().to_string()]);
    args.extend(extra.iter().map(|s| s.to_string()));
    let args: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
    run("evgest-framer", &args);
    let values = ndarray_npy::read_npy(out.join("frames.npy")).unwrap();
    let tbr = ndarray_npy::read_npy(out.join("tbr.npy")).unwrap();
    let meta =
        serde_json::from_str(&std::fs::read_to_string(out.join("frames.json")).unwrap()).unwrap();
    OfflineFrames { values, tbr, meta }
}

/// One datagram of a jAER stream, with the sensor time of its last event.
pub struct Datagram {
    /// Its last event's time in the recording, µs (before any time offset).
    pub last_t: i64,
    /// The datagram as jAER sends it: sequence number, then address and timestamp words.
    pub bytes: Vec<u8>,
}

/// A recording cut into jAER datagrams as the replayer cuts them (1000 events, 10 ms), with
/// `time_offset` µs added to every timestamp (wrapping into jAER's int32) and sequence
/// numbers from `first_seq`. Tests alter these to play a hostile network.
pub fn jaer_datagrams(recording: &Path, time_offset: i64, first_seq: u32) -> Vec<Datagram> {
    use evgest_formats::jaer::DatagramFormat;
    use evgest_formats::pacing::{Packing, datagrams};
    use evgest_formats::sensor::{RawDvs, Sensor};
    let rec = evgest_formats::recording::Recording::open(recording, Sensor::DAVIS240C).unwrap();
    let mut seq = first_seq;
    datagrams(&rec.events, Packing::default())
        .into_iter()
        .map(|r| {
            let words: Vec<(u32, i32)> = rec.events[r.clone()]
                .iter()
                .map(|e| {
                    let addr = Sensor::DAVIS240C.encode_address(RawDvs {
                        raw_x: e.raw_x,
                        raw_y: e.raw_y,
                        on: e.on,
                    });
                    (addr, (e.t + time_offset) as i32)
                })
                .collect();
            let mut bytes = Vec::new();
            DatagramFormat::default().encode(seq, &words, &mut bytes);
            // jAER's int32 sequence number wraps from 2³¹−1 to 0.
            seq = if seq >= i32::MAX as u32 { 0 } else { seq + 1 };
            Datagram {
                last_t: rec.events[r.end - 1].t,
                bytes,
            }
        })
        .collect()
}

/// Sends datagrams paced by their sensor time at `speed`× real time.
pub fn send_paced(socket: &UdpSocket, to: &str, datagrams: &[Datagram], speed: f64) {
    let start = Instant::now();
    let t0 = datagrams.first().map(|d| d.last_t).unwrap_or(0);
    for d in datagrams {
        let due = start + Duration::from_secs_f64((d.last_t - t0).max(0) as f64 / 1e6 / speed);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        socket.send_to(&d.bytes, to).unwrap();
    }
}

/// The latest value of a counter in the stats of `stage` (acquire 1, framer 2, classifier
/// 3, ...; see `StageId`), 0 before any.
pub fn counter(r: &Received, stage: u32, name: &str) -> u64 {
    latest_counter(&r.stats, stage, name)
}

/// The newest stats sample of `stage` (a [`StageId`](evgest_wire::StageId)'s
/// number) among samples in the order they came.
pub fn latest_stats(stats: &[StageStats], stage: u32) -> Option<&StageStats> {
    stats.iter().rev().find(|s| s.stage.0 == stage)
}

/// [`counter`] over stats samples in the order they came.
pub fn latest_counter(stats: &[StageStats], stage: u32, name: &str) -> u64 {
    latest_stats(stats, stage)
        .and_then(|s| s.counter(name))
        .unwrap_or(0)
}

/// What a test subscriber saw of frames and stats.
pub struct Received {
    /// Each frame's header, in the order received.
    pub headers: Vec<FrameHeader>,
    /// Each frame's model values (64 × 64 × 3).
    pub values: Vec<Vec<f32>>,
    /// Each frame's grey TBR image.
    pub tbr: Vec<Vec<u8>>,
    /// The stats samples of every stage, in the order they came.
    pub stats: Vec<StageStats>,
}

impl Received {
    /// The frames in `range`, numbered from 0: a later part of a stream (after a reset or a
    /// restart), to compare with the offline frames of what was sent then.
    pub fn part(&self, range: std::ops::Range<usize>) -> Received {
        Received {
            headers: self.headers[range.clone()]
                .iter()
                .enumerate()
                .map(|(i, h)| FrameHeader {
                    index: i as u64,
                    ..*h
                })
                .collect(),
            values: self.values[range.clone()].to_vec(),
            tbr: self.tbr[range].to_vec(),
            stats: vec![],
        }
    }
}

impl OfflineFrames {
    /// The first `n` frames only (the last frame of a recording runs into what follows it).
    pub fn first(mut self, n: usize) -> OfflineFrames {
        self.values = self.values.slice_move(ndarray::s![..n, .., .., ..]);
        self.tbr = self.tbr.slice_move(ndarray::s![..n, .., ..]);
        self
    }
}

/// Subscribes to frames and stats under `prefix` until `until` returns true or 60 s pass.
pub fn collect(prefix: &str, until: impl FnMut(&Received) -> bool) -> Received {
    collect_after(prefix, || {}, until)
}

/// [`collect`], calling `start` once subscribed: for senders that burst faster than the
/// frames' history would keep.
pub fn collect_after(
    prefix: &str,
    start: impl FnOnce(),
    mut until: impl FnMut(&Received) -> bool,
) -> Received {
    let names = ipc::Names::new(prefix);
    let node = ipc::node("evgest-test").unwrap();
    let frames = ipc::frames_receiver(&node, &names).unwrap();
    let stats = ipc::stats_receiver(&node, &names).unwrap();
    start();
    let mut r = Received {
        headers: vec![],
        values: vec![],
        tbr: vec![],
        stats: vec![],
    };
    let deadline = Instant::now() + Duration::from_secs(60);
    while !until(&r) && Instant::now() < deadline {
        while let Some(f) = frames.subscriber.receive().unwrap() {
            r.headers.push(f.payload().header);
            r.values.push(f.payload().values.to_vec());
            r.tbr.push(f.payload().tbr_pixels().to_vec());
        }
        while let Some(s) = stats.subscriber.receive().unwrap() {
            r.stats.push(*s.payload());
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    r
}

/// The first frames of `live` equal `offline`: values, TBR image, event count, and (with
/// `same_time`) the time span; frames past them are empty (the idle beat).
pub fn assert_same_frames(live: &Received, offline: &OfflineFrames, same_time: bool) {
    let n = offline.values.shape()[0];
    assert!(n > 5, "offline gave only {n} frames");
    assert!(
        live.headers.len() >= n,
        "live framer published {} frames, offline {n}",
        live.headers.len()
    );
    let spans = offline.meta["frames"].as_array().unwrap();
    for (i, h) in live.headers.iter().enumerate().take(n) {
        assert_eq!(h.index, i as u64, "frame order");
        if same_time {
            assert_eq!(
                h.t_start,
                spans[i]["t_start"].as_i64().unwrap(),
                "frame {i} start"
            );
        }
        assert_eq!(
            h.event_count as u64,
            spans[i]["events"].as_u64().unwrap(),
            "frame {i} events"
        );
        let want: Vec<f32> = offline
            .values
            .index_axis(ndarray::Axis(0), i)
            .iter()
            .copied()
            .collect();
        assert!(
            live.values[i] == want,
            "frame {i}: model values differ from the offline frame"
        );
        let want: Vec<u8> = offline
            .tbr
            .index_axis(ndarray::Axis(0), i)
            .iter()
            .copied()
            .collect();
        assert!(
            live.tbr[i] == want,
            "frame {i}: TBR image differs from the offline frame"
        );
    }
    // Past the recording the framer keeps its beat with empty frames.
    for h in &live.headers[n..] {
        assert_eq!(h.event_count, 0);
    }
}

#[cfg(test)]
mod tests {
    use std::process::Command;

    #[test]
    #[ignore = "run by the tests below, in a child process with or without CI"]
    fn skips_for_want_of_a_tool() {
        super::skip_or_fail_without("a tool no one has", "install it with: true");
    }

    fn run_the_skipping_test(ci: bool) -> std::process::Output {
        let mut child = Command::new(std::env::current_exe().unwrap());
        child.args([
            "--ignored",
            "--exact",
            "tests::skips_for_want_of_a_tool",
            "--test-threads",
            "1",
        ]);
        if ci {
            child.env("CI", "1");
        } else {
            child.env_remove("CI");
        }
        child.output().unwrap()
    }

    #[test]
    fn a_skipped_test_is_named_on_the_last_line_with_its_install() {
        let out = run_the_skipping_test(false);
        let (stdout, stderr) = (
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr),
        );
        assert!(out.status.success(), "{stdout}{stderr}");
        assert!(stdout.contains("test result: ok. 1 passed"), "{stdout}");
        let last = stderr.trim_end().lines().last().unwrap_or_default();
        assert!(
            last.starts_with("SKIPPED 1 test(s)")
                && last.contains(
                    "tests::skips_for_want_of_a_tool (a tool no one has: install it with: true)"
                ),
            "{stderr}"
        );
        // Also said when it happened, past the harness's capture.
        assert!(
            stderr.contains("SKIPPED: tests::skips_for_want_of_a_tool: a tool no one has"),
            "{stderr}"
        );
    }

    #[test]
    fn under_ci_a_missing_tool_fails_the_test() {
        let out = run_the_skipping_test(true);
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(!out.status.success(), "{stdout}");
        assert!(stdout.contains("CI must install it"), "{stdout}");
        assert!(!String::from_utf8_lossy(&out.stderr).contains("SKIPPED"));
    }
}
