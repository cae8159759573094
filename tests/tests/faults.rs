//! Faults of issue 08, each replayed as it was found: one datagram, one restart or one
//! wrong setting must not blind, flood or kill the pipeline; the damage is bounded and
//! counted, and the genuine stream's frames stay the offline frames.

use evgest_formats::sensor::{RawDvs, Sensor};
use evgest_pipeline::ipc;
use evgest_tests::*;
use evgest_wire::{Classification, StageStats};
use std::net::UdpSocket;
use std::path::Path;
use std::time::{Duration, Instant};

const ACQUIRE: u32 = 1;
const FRAMER: u32 = 2;
const CLASSIFIER: u32 = 3;

/// A datagram that holds only a sequence number (legal in jAER's format, no events).
fn header_only(seq: u32, last_t: i64) -> Datagram {
    Datagram {
        last_t,
        bytes: seq.to_be_bytes().to_vec(),
    }
}

/// The sequence number of a jAER datagram.
fn seq_of(d: &Datagram) -> u32 {
    u32::from_be_bytes(d.bytes[..4].try_into().unwrap())
}

/// Events in a recording.
fn events_in(path: &Path) -> u64 {
    evgest_formats::recording::Recording::open(path, Sensor::DAVIS240C)
        .unwrap()
        .events
        .len() as u64
}

#[test]
fn a_poisoned_sequence_number_costs_only_itself() {
    // The fault: during a replay of pick, one datagram holding only 0xFFFFFFF0 made acquire
    // drop every later datagram as stale. Here the numbers also cross jAER's wrap from
    // 2^31−1 to 0, and a forward poison and a pair of far-behind numbers follow.
    let front = Front::start("poison-seq", &[], &[]);
    let pick = recording("pick");
    let offline = offline_frames(&[&pick], &[]);
    let mut stream = jaer_datagrams(&pick, 0, i32::MAX as u32 - 50);
    assert!(
        stream.len() > 100 && seq_of(&stream[60]) < 100,
        "the stream wraps"
    );
    let at = |s: &[Datagram], i: usize| s[i].last_t;
    let (t40, t70, t90) = (at(&stream, 40), at(&stream, 70), at(&stream, 90));
    stream.insert(40, header_only(0xFFFF_FFF0, t40));
    stream.insert(71, header_only(0x3000_0000, t70));
    stream.insert(92, header_only(1_500_000_000, t90));
    stream.insert(93, header_only(1_500_000_001, t90));
    let live = play(&front, stream, &offline);
    assert_eq!(counter(&live, ACQUIRE, "events"), events_in(&pick));
    assert_eq!(counter(&live, ACQUIRE, "drop_bad_sequence"), 1);
    assert_eq!(counter(&live, ACQUIRE, "drop_unconfirmed_jump"), 1);
    assert_eq!(counter(&live, ACQUIRE, "drop_stale"), 2);
    assert_eq!(counter(&live, ACQUIRE, "drop_udp_lost"), 0);
    assert_eq!(counter(&live, ACQUIRE, "sequence_resyncs"), 0);
    assert_eq!(counter(&live, ACQUIRE, "stream_restarts"), 0);
    front.stop();
}

/// Sends `stream` at 4× real time and collects until every datagram is counted and the
/// recording's frames are out; they must equal `offline`.
fn play(front: &Front, stream: Vec<Datagram>, offline: &OfflineFrames) -> Received {
    let sent = stream.len() as u64;
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let to = front.to.clone();
    let sender = std::thread::spawn(move || send_paced(&socket, &to, &stream, 4.0));
    let n = offline.values.shape()[0];
    let live = collect(&front.prefix, |r| {
        r.headers.len() >= n + 2 && counter(r, ACQUIRE, "datagrams") >= sent
    });
    sender.join().unwrap();
    assert_same_frames(&live, offline, true);
    live
}

/// A jAER datagram of DVS events at pixel (5, 5) with these timestamps.
fn events_at(seq: u32, times: impl Iterator<Item = i64>, last_t: i64) -> Datagram {
    let addr = Sensor::DAVIS240C.encode_address(RawDvs {
        raw_x: 5,
        raw_y: 5,
        on: true,
    });
    let words: Vec<(u32, i32)> = times.map(|t| (addr, t as i32)).collect();
    let mut bytes = Vec::new();
    evgest_formats::jaer::DatagramFormat::default().encode(seq, &words, &mut bytes);
    Datagram { last_t, bytes }
}

#[test]
fn datagrams_of_wild_timestamps_are_outliers_not_frames() {
    // The fault: one datagram of 30 events, each 59 s after the one before, made the framer
    // emit 17 117 empty frames. Here that datagram and a full one (7874 events, 0.9 s
    // apart) come in the middle of a stream, numbered in sequence.
    let front = Front::start("wild-time", &[], &[]);
    let place = recording("place");
    let offline = offline_frames(&[&place], &[]);
    let mut stream = jaer_datagrams(&place, 0, 1);
    for (at, step, count) in [(30, 59_000_000, 30), (70, 900_000, 7874)] {
        let t = stream[at - 1].last_t;
        let hostile = events_at(0, (1..=count).map(|k| t + k * step), t);
        stream.insert(at, hostile);
    }
    for (i, d) in stream.iter_mut().enumerate() {
        d.bytes[..4].copy_from_slice(&(i as u32 + 1).to_be_bytes());
    }
    let live = play(&front, stream, &offline);
    assert_eq!(counter(&live, ACQUIRE, "drop_time_outliers"), 30 + 7874);
    assert_eq!(counter(&live, ACQUIRE, "events"), events_in(&place));
    assert_eq!(counter(&live, ACQUIRE, "epochs"), 0);
    assert_eq!(counter(&live, FRAMER, "drop_late_events"), 0);
    assert_eq!(counter(&live, FRAMER, "skipped_gap_frames"), 0);
    // The framer emitted the recording's frames and its idle beat, nothing more: well
    // under a frame per 100 ms of the test's wall time.
    let (frames, n) = (counter(&live, FRAMER, "frames"), offline.values.shape()[0]);
    assert!(frames < n as u64 + 200, "{frames} frames for {n} offline");
    front.stop();
}

/// Classifications and stats under a prefix, read as they come.
struct Watch {
    classes: ipc::Receiver<Classification, ()>,
    stats: ipc::Receiver<StageStats, ()>,
    latest: Vec<StageStats>,
    _node: iceoryx2::node::Node<ipc::Service>,
}

impl Watch {
    fn new(prefix: &str) -> Watch {
        let names = ipc::Names::new(prefix);
        let node = ipc::node("evgest-test").unwrap();
        Watch {
            classes: ipc::classifications_receiver(&node, &names).unwrap(),
            stats: ipc::stats_receiver(&node, &names).unwrap(),
            latest: Vec::new(),
            _node: node,
        }
    }

    /// Waits up to `within` for `n` classifications; returns them and how long it took.
    fn classifications(&mut self, n: usize, within: Duration) -> (Vec<Classification>, Duration) {
        let start = Instant::now();
        let mut got = Vec::new();
        while got.len() < n && start.elapsed() < within {
            while let Some(c) = self.classes.subscriber.receive().unwrap() {
                got.push(*c.payload());
            }
            self.read_stats();
            std::thread::sleep(Duration::from_millis(2));
        }
        (got, start.elapsed())
    }

    fn read_stats(&mut self) {
        while let Some(s) = self.stats.subscriber.receive().unwrap() {
            self.latest.push(*s.payload());
        }
    }

    /// The latest value of a counter of `stage`.
    fn counter(&mut self, stage: u32, name: &str) -> u64 {
        self.read_stats();
        latest_counter(&self.latest, stage, name)
    }

    /// Forgets what was read so far (classifications queued and stats).
    fn drain(&mut self) {
        while self.classes.subscriber.receive().unwrap().is_some() {}
        self.read_stats();
    }
}

/// Stats every 100 ms under `prefix`.
fn common(prefix: &str) -> [&str; 4] {
    ["--ipc-prefix", prefix, "--stats-interval-ms", "100"]
}

#[test]
fn a_framer_restarted_with_another_period_does_not_stop_the_classifier() {
    // The fault: the classifier exited on frames of another TBR period, and under systemd
    // the history frames killed it again at every restart.
    let front = Front::start("period", &[], &[]);
    let classifier = Stage::start("evgest-classifier", &common(&front.prefix));
    let mut w = Watch::new(&front.prefix);
    let mut replay = loop_replay(&front.to, "1");
    let (got, _) = w.classifications(2, Duration::from_secs(20));
    assert!(got.len() >= 2, "classifying before the fault");

    front.framer.kill9();
    let wrong = Stage::start(
        "evgest-framer",
        &[&common(&front.prefix)[..], &["--period-us", "50000"]].concat(),
    );
    std::thread::sleep(Duration::from_millis(1500));
    w.drain();
    let dropped = w.counter(CLASSIFIER, "drop_tbr_mismatch");
    assert!(
        dropped >= 10,
        "frames of T = 50 ms dropped and counted: {dropped}"
    );
    let mut classifier = classifier;
    assert!(classifier.alive(), "{}", classifier.log());
    let said = classifier
        .log()
        .matches("--period-us 100000 --bins 8")
        .count();
    assert_eq!(
        said,
        1,
        "said once which framer options the model needs:\n{}",
        classifier.log()
    );

    wrong.kill9();
    let restart = Instant::now();
    let good = Stage::start("evgest-framer", &common(&front.prefix));
    w.drain();
    let (got, _) = w.classifications(1, Duration::from_secs(10));
    let resumed = restart.elapsed();
    assert!(!got.is_empty(), "classifications resume");
    eprintln!(
        "classifying again {:.0} ms after the framer restart",
        resumed.as_secs_f64() * 1e3
    );
    assert!(
        resumed < Duration::from_secs(3),
        "resumed after {resumed:?} (a window is 1.5 s of frames)"
    );
    assert!(got[0].t_start <= got[0].t_end);
    let _ = replay.kill();
    let _ = replay.wait();
    classifier.stop();
    good.stop();
    front.acquire.stop();
}

#[test]
fn a_reload_to_a_model_that_does_not_fit_keeps_the_old_one() {
    // The fault: SIGHUP swapped in any model that loaded; the next frame then killed the
    // classifier if the model wanted other frames.
    let dir = temp_dir("reload-misfit");
    let src = repo().join("models/evgest-default");
    let model = dir.join("model.onnx");
    std::fs::copy(src.join("evgest-default.onnx"), &model).unwrap();
    std::fs::copy(src.join("evgest-default.json"), dir.join("model.json")).unwrap();
    let front = Front::start("reload-misfit", &[], &[]);
    let model_arg = model.display().to_string();
    let mut classifier = Stage::start(
        "evgest-classifier",
        &[&common(&front.prefix)[..], &["--model", &model_arg]].concat(),
    );
    let mut w = Watch::new(&front.prefix);
    let mut replay = loop_replay(&front.to, "1");
    assert!(w.classifications(2, Duration::from_secs(20)).0.len() >= 2);

    // The same network, its sidecar now saying it was trained on T = 50 ms.
    let card = std::fs::read_to_string(dir.join("model.json")).unwrap();
    let mut card: serde_json::Value = serde_json::from_str(&card).unwrap();
    card["tbr"]["period_us"] = serde_json::json!(50_000);
    std::fs::write(dir.join("model.json"), card.to_string()).unwrap();
    classifier.signal("HUP");
    let deadline = Instant::now() + Duration::from_secs(20);
    while !classifier.log().contains("reload failed") && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    let log = classifier.log();
    assert!(
        log.contains("reload failed, keeping model") && log.contains("does not fit the frames"),
        "{log}"
    );
    w.drain();
    let (got, _) = w.classifications(3, Duration::from_secs(5));
    assert!(got.len() >= 3, "the old model keeps classifying");
    assert!(classifier.alive());
    assert_eq!(w.counter(CLASSIFIER, "reload_failures"), 1);
    assert_eq!(w.counter(CLASSIFIER, "drop_tbr_mismatch"), 0);
    let _ = replay.kill();
    let _ = replay.wait();
    classifier.stop();
    front.stop();
}

#[test]
fn a_restarted_acquire_starts_a_new_stream_anywhere_on_the_clock() {
    // The camera ran for more than 35.8 minutes: its int32 clock crosses the sign during
    // the first recording. acquire is killed; the camera is reset while it is down; the
    // new acquire sees a clock 1.9·10^9 µs earlier and numbers from 1 again.
    let prefix = unique_prefix("acquire-restart");
    let addr = format!("127.0.0.1:{}", free_port());
    let acquire_args = [&["--bind", addr.as_str()][..], &common(&prefix)].concat();
    let acquire = Stage::start("evgest-acquire", &acquire_args);
    let framer = Stage::start("evgest-framer", &common(&prefix));
    let (idle, pick) = (recording("idle"), recording("pick"));
    let (a, b) = (offline_frames(&[&idle], &[]), offline_frames(&[&pick], &[]));
    let (na, nb) = (a.values.shape()[0], b.values.shape()[0]);
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let first = jaer_datagrams(&idle, i32::MAX as i64 - 1_000_000, 1);
    let live = collect_after(
        &prefix,
        || send_paced(&socket, &addr, &first, 4.0),
        |r| r.headers.len() > na,
    );
    assert_same_frames(&live, &a, false);
    acquire.kill9();
    let acquire = Stage::start("evgest-acquire", &acquire_args);
    let second = jaer_datagrams(&pick, -1_900_000_000, 1);
    let live = collect_after(
        &prefix,
        || send_paced(&socket, &addr, &second, 4.0),
        |r| {
            let newest = r.headers.iter().map(|h| h.segment).max().unwrap_or(0);
            r.headers.iter().filter(|h| h.segment == newest).count() > nb
                && counter(r, FRAMER, "stream_changes") == 1
        },
    );
    // The new stream's frames: its own segment (the frames' history still holds the old
    // stream's last frames).
    let segment = live.headers.iter().map(|h| h.segment).max().unwrap();
    let start = live
        .headers
        .iter()
        .position(|h| h.segment == segment)
        .unwrap();
    let after = live.part(start..live.headers.len());
    assert_same_frames(&after, &b, false);
    assert!(after.headers.iter().take(nb).all(|h| h.segment == segment));
    assert_eq!(counter(&live, FRAMER, "stream_changes"), 1);
    assert_eq!(counter(&live, FRAMER, "drop_late_events"), 0);
    acquire.stop();
    framer.stop();
}

#[test]
fn a_killed_subscriber_stops_counting_as_undelivered() {
    // A recorder subscribes to the events and is killed with kill -9: until its node is
    // cleaned, every batch counts as undelivered to it.
    let front = Front::start("dead-subscriber", &[], &[]);
    let dir = temp_dir("dead-subscriber");
    let out = dir.join("take.aedat").display().to_string();
    let recorder = Stage::start(
        "evgest-acquire",
        &[
            &["record", out.as_str()][..],
            &["--ipc-prefix", &front.prefix],
        ]
        .concat(),
    );
    let mut replay = loop_replay(&front.to, "1");
    let mut w = Watch::new(&front.prefix);
    std::thread::sleep(Duration::from_millis(800));
    recorder.kill9();
    std::thread::sleep(Duration::from_millis(1500));
    let before = w.counter(ACQUIRE, "drop_ipc_undelivered");
    let batches = w.counter(ACQUIRE, "batches");
    std::thread::sleep(Duration::from_secs(2));
    let after = w.counter(ACQUIRE, "drop_ipc_undelivered");
    let more = w.counter(ACQUIRE, "batches");
    assert!(
        more > batches + 20,
        "the stream goes on: {batches} → {more} batches"
    );
    assert_eq!(
        after, before,
        "a dead subscriber is no longer counted as missing batches"
    );
    let _ = replay.kill();
    let _ = replay.wait();
    front.stop();
}

#[test]
fn a_replay_at_a_tenth_of_real_time_gives_the_offline_frames() {
    // The idle beat once closed frames on the wall clock, so events of a slow replay came
    // after their frame was closed; it now follows the stream's own pace.
    let front = Front::start("slow-replay", &[], &[]);
    let idle = recording("idle");
    let offline = offline_frames(&[&idle], &[]);
    let n = offline.values.shape()[0];
    let to = front.to.clone();
    let mut replay = None;
    let live = collect_after(
        &front.prefix,
        || {
            replay = Some(
                std::process::Command::new(bin("evgest-acquire"))
                    .args(["replay", "--speed", "0.1", "--to", &to])
                    .arg(&idle)
                    .stderr(std::process::Stdio::null())
                    .spawn()
                    .unwrap(),
            )
        },
        |r| r.headers.len() > n || counter(r, FRAMER, "drop_late_events") > 0,
    );
    let mut replay = replay.unwrap();
    let _ = replay.kill();
    let _ = replay.wait();
    assert_eq!(counter(&live, FRAMER, "drop_late_events"), 0);
    assert_same_frames(&live, &offline, true);
    front.stop();
}

#[test]
fn offline_inputs_with_wild_timestamps_are_bounded() {
    // Two events, 10^12 µs apart: two frames, not a hundred-gigabyte array of empty ones.
    let dir = temp_dir("wild-offline");
    let npy = dir.join("two_events.npy");
    let rows = ndarray::arr2(&[[10i64, 20], [10, 20], [0, 1_000_000_000_000], [1, 0]]);
    ndarray_npy::write_npy(&npy, &rows).unwrap();
    let out = dir.join("frames");
    let npy_arg = npy.display().to_string();
    let out_arg = out.display().to_string();
    let text = run("evgest-framer", &["offline", &npy_arg, "--out", &out_arg]);
    let values: ndarray::Array4<f32> = ndarray_npy::read_npy(out.join("frames.npy")).unwrap();
    assert_eq!(values.shape()[0], 2, "{text}");

    // The DV recording with one timestamp bit flipped in its first packet: an error that
    // says where, or frames of bounded count, never a huge allocation.
    let dv = repo().join("crates/formats/tests/fixtures/aedat4/test_data.aedat4");
    let bytes = std::fs::read(&dv).unwrap();
    let reference = offline_frames(&[&dv], &["--sensor", "davis346"])
        .values
        .shape()[0];
    for bit in [40u32, 52, 60] {
        let mut damaged = bytes.clone();
        // The first packet's first event timestamp (int64 µs) sits after the header and
        // the packet header; flipping a high bit of one byte moves it by years.
        let at = find_first_event_timestamp(&damaged);
        damaged[at + (bit / 8) as usize] ^= 1 << (bit % 8);
        let path = dir.join(format!("flipped-{bit}.aedat4"));
        std::fs::write(&path, &damaged).unwrap();
        let path_arg = path.display().to_string();
        let out_arg = dir.join(format!("flipped-{bit}")).display().to_string();
        let started = Instant::now();
        let (code, text) = run_status(
            "evgest-framer",
            &[
                "offline", &path_arg, "--sensor", "davis346", "--out", &out_arg,
            ],
        );
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "bit {bit}: {text}"
        );
        if code == 0 {
            let values: ndarray::Array4<f32> =
                ndarray_npy::read_npy(dir.join(format!("flipped-{bit}/frames.npy"))).unwrap();
            assert!(
                values.shape()[0] <= reference + 2,
                "bit {bit}: {:?}",
                values.shape()
            );
        } else {
            assert!(text.contains("error"), "bit {bit}: {text}");
        }
    }
}

/// Where the first event's timestamp of an AEDAT 4.0 file lies: the first packet's
/// payload is a flatbuffer; its first event's int64 timestamp is found by its value.
fn find_first_event_timestamp(bytes: &[u8]) -> usize {
    let rec = evgest_formats::recording::Recording::open(
        &repo().join("crates/formats/tests/fixtures/aedat4/test_data.aedat4"),
        Sensor::DAVIS346,
    )
    .unwrap();
    let t = rec.events[0].t.to_le_bytes();
    bytes
        .windows(8)
        .position(|w| w == t)
        .expect("the first timestamp is stored uncompressed")
}
