//! The session for Foxglove, checked with the official clients: `evgest-monitor --record
//! FILE.mcap --foxglove ADDR` during a real replay. The MCAP file is read with the `mcap`
//! Python package (every channel's schema and every message must decode, counts must match
//! what the stages published); the live view is read with the `@foxglove/ws-protocol`
//! client from npm (channels with schemas, frames and classifications decoded), while a
//! second client stalls (stops reading). Then a recording runs out of disk: it stops,
//! counted, while the live view and the pipeline go on.

use evgest_tests::*;
use evgest_wire::StageId;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const CLIENT_DIR: &str = "tests/foxglove-client";
const INSTALL_CLIENT: &str = "npm ci --prefix tests/foxglove-client";
const INSTALL_MCAP: &str = "python3 -m venv V && V/bin/pip install mcap==1.6.0 mcap-protobuf-support==0.6.0 mcap-ros2-support==0.6.0; EVGEST_MCAP_PYTHON=V/bin/python";

/// The Python with the `mcap` packages, and node with the client installed; None (after
/// saying so, or failing under CI) when either is missing.
fn tools() -> Option<PathBuf> {
    let client = repo()
        .join(CLIENT_DIR)
        .join("node_modules/@foxglove/ws-protocol");
    if !client.exists() || Command::new("node").arg("--version").output().is_err() {
        skip_or_fail_without("node and @foxglove/ws-protocol", INSTALL_CLIENT);
        return None;
    }
    match std::env::var_os("EVGEST_MCAP_PYTHON") {
        Some(p) => Some(PathBuf::from(p)),
        None => {
            skip_or_fail_without("the mcap Python package (EVGEST_MCAP_PYTHON)", INSTALL_MCAP);
            None
        }
    }
}

fn client(port: u16, extra: &[&str]) -> Stage {
    let url = format!("ws://127.0.0.1:{port}");
    let script = format!("{CLIENT_DIR}/client.js");
    Stage::start_tool(
        "node",
        &[&[script.as_str(), url.as_str()][..], extra].concat(),
    )
}

fn check_mcap(python: &Path, file: &Path) -> Value {
    let out = Command::new(python)
        .arg(repo().join(CLIENT_DIR).join("check_mcap.py"))
        .arg(file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "check_mcap.py {}: {}",
        file.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The monitor's port from its ready line (`... on ws://127.0.0.1:PORT`).
fn port(monitor: &Stage) -> u16 {
    let log = monitor.log();
    let at = log
        .find("ws://127.0.0.1:")
        .expect("the live view's address")
        + 15;
    log[at..]
        .split(|c: char| !c.is_ascii_digit())
        .next()
        .unwrap()
        .parse()
        .unwrap()
}

/// A small tmpfs, unmounted when dropped.
struct SmallDisk(PathBuf);

impl SmallDisk {
    fn mount(dir: PathBuf, size: &str) -> Option<SmallDisk> {
        std::fs::create_dir_all(&dir).unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(&dir)
            .status()
            .is_ok_and(|s| s.success());
        ok.then_some(SmallDisk(dir))
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_session_is_recorded_as_mcap_and_served_to_foxglove_clients() {
    let Some(python) = tools() else { return };
    let dir = temp_dir("foxglove");
    let file = dir.join("session.mcap");
    let file_arg = file.display().to_string();
    let t0 = Instant::now();
    let front = Front::start("foxglove", &[], &[]);
    let ipc = ["--ipc-prefix", front.prefix.as_str()];
    let classifier = Stage::start("evgest-classifier", &ipc);
    let bridge = Stage::start(
        "evgest-bridge",
        &[
            &[
                "--listen",
                &format!("tcp/127.0.0.1:{}", free_port()),
                "--validate",
            ][..],
            &ipc,
        ]
        .concat(),
    );
    let monitor = Stage::start(
        "evgest-monitor",
        &[
            &["--record", &file_arg, "--foxglove", "127.0.0.1:0"][..],
            &ipc,
        ]
        .concat(),
    );
    let port = port(&monitor);
    let viewer = client(port, &["--count", "30", "--timeout-s", "60"]);
    let stalled = client(port, &["--count", "1000000", "--stall"]);
    replay(&front.to, "1", &["pick", "screw"]);
    // The live view: the advertised channels and their schemas, then decoded messages.
    let seen = viewer.wait_for_topic(
        "/evgest/classification",
        30,
        Duration::from_secs(60),
        String::new,
    );
    let advertised = &seen[0]["advertise"];
    let schema_of = |topic: &str| {
        advertised
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["topic"] == topic)
            .cloned()
            .unwrap_or_else(|| panic!("{topic} not advertised: {advertised}"))
    };
    assert_eq!(schema_of("/evgest/tbr")["schemaName"], "foxglove.RawImage");
    assert_eq!(schema_of("/evgest/frame")["schemaEncoding"], "protobuf");
    assert_eq!(
        schema_of("/evgest/classification")["schemaEncoding"],
        "jsonschema"
    );
    assert_eq!(schema_of("/evgest/action")["encoding"], "json");
    let frame = seen
        .iter()
        .find(|l| l["topic"] == "/evgest/frame")
        .expect("a model frame");
    assert_eq!(frame["msg"]["width"], 64);
    assert_eq!(frame["msg"]["data"]["length"], 64 * 64 * 3);
    let tbr = seen
        .iter()
        .find(|l| l["topic"] == "/evgest/tbr")
        .expect("a TBR image");
    assert_eq!(tbr["msg"]["encoding"], "mono8");
    assert_eq!(tbr["msg"]["data"]["length"], 240 * 180);
    let c = seen
        .iter()
        .find(|l| l["topic"] == "/evgest/classification")
        .unwrap();
    let sum: f64 = c["msg"]["probabilities"]
        .as_object()
        .unwrap()
        .values()
        .map(|p| p.as_f64().unwrap())
        .sum();
    assert!((sum - 1.0).abs() < 1e-3, "{c}");
    // The viewer beside the stalled one lost nothing: its classifications are consecutive.
    let seqs: Vec<u64> = seen
        .iter()
        .filter(|l| l["topic"] == "/evgest/classification")
        .map(|l| l["msg"]["seq"].as_u64().unwrap())
        .collect();
    assert!(
        seqs.windows(2).all(|w| w[1] == w[0] + 1),
        "the live viewer missed classifications beside a stalled one: {seqs:?}"
    );
    let mut lag_ms: Vec<f64> = seen
        .iter()
        .filter(|l| l["topic"] == "/evgest/classification")
        .map(|l| {
            (l["received_ns"].as_f64().unwrap() - l["msg"]["produced_ns"].as_f64().unwrap()) / 1e6
        })
        .collect();
    lag_ms.sort_by(f64::total_cmp);
    eprintln!(
        "foxglove: classifier publish → ws-protocol client p50 {:.1} ms (ms clock), max {:.1} ms",
        lag_ms[lag_ms.len() / 2],
        lag_ms[lag_ms.len() - 1]
    );

    // The stages stop first, each sending a last stats sample with its final counts, which
    // the recording keeps; then the monitor.
    eprintln!("foxglove: live view checked after {:?}", t0.elapsed());
    front.stop();
    classifier.stop();
    bridge.stop();
    std::thread::sleep(Duration::from_millis(500));
    let log = monitor.log();
    drop(monitor.stop());
    drop(stalled);
    eprintln!("foxglove: monitor stopped after {:?}", t0.elapsed());
    let summary = check_mcap(&python, &file);
    let topics = &summary["topics"];
    eprintln!("mcap: {summary}");
    // Counts: what each stage said it published in its last stats sample, no drops anywhere
    // (a stalled viewer costs the pipeline nothing).
    let last = |stage: &str| topics[format!("/evgest/stats/{stage}")]["last"].clone();
    for stage in ["acquire", "framer", "classifier", "bridge"] {
        assert_eq!(last(stage)["drops"], 0, "{stage}: {}", last(stage));
    }
    let framed = last("framer")["counters"]["frames"].clone();
    let classified = last("classifier")["counters"]["classifications"].clone();
    assert_eq!(
        topics["/evgest/classification"]["count"], classified,
        "{log}"
    );
    assert_eq!(topics["/evgest/frame"]["count"], framed, "{log}");
    assert_eq!(topics["/evgest/tbr"]["count"], framed, "{log}");
    assert_eq!(
        topics["/evgest/action"]["count"],
        last("bridge")["counters"]["published_action"]
    );
    assert_eq!(
        topics["/evgest/frame"]["first"]["encoding"], "bgr8",
        "the framer's channel order"
    );
    assert!(
        topics["/evgest/action"]["count"].as_u64().unwrap() > 0,
        "{summary}"
    );
    assert_eq!(
        topics["/evgest/action"]["last"]["schema"],
        "evgest-action/1"
    );
    assert!(
        topics["/evgest/stats/classifier"]["count"]
            .as_u64()
            .unwrap()
            > 0
    );
    // Sensor time in the images, wall clock as log time.
    let first = &topics["/evgest/tbr"]["first"];
    assert!(
        first["timestamp_ns"].as_u64().unwrap() < 100_000_000_000,
        "{first}"
    );
    assert!(topics["/evgest/tbr"]["log_time_first"].as_u64().unwrap() > 1_600_000_000_000_000_000);
}

#[test]
fn a_recording_that_runs_out_of_disk_stops_alone_and_says_so() {
    let Some(_python) = tools() else { return };
    let dir = temp_dir("full-disk");
    let Some(disk) = SmallDisk::mount(dir.join("small"), "256k") else {
        return skip_or_fail_without("a tmpfs mount (root)", "run the tests as root, as CI does");
    };
    let file = disk.0.join("session.mcap").display().to_string();
    let front = Front::start("full-disk", &[], &[]);
    let ipc = ["--ipc-prefix", front.prefix.as_str()];
    let _classifier = Stage::start("evgest-classifier", &ipc);
    let monitor = Stage::start(
        "evgest-monitor",
        &[&["--record", &file, "--foxglove", "127.0.0.1:0"][..], &ipc].concat(),
    );
    let viewer = client(port(&monitor), &["--count", "20", "--timeout-s", "60"]);
    replay(&front.to, "1", &["place"]);
    let stats = collect(&front.prefix, |r| {
        latest_counter(&r.stats, StageId::MONITOR.0, "drop_record_write") > 0
            && latest_counter(&r.stats, StageId::CLASSIFIER.0, "classifications") > 0
    });
    // The live view went on after the disk was full.
    viewer.wait_for_topic(
        "/evgest/classification",
        20,
        Duration::from_secs(30),
        || {
            format!(
                "the live view stopped with the recording\n{}",
                monitor.log()
            )
        },
    );
    let m = latest_stats(&stats.stats, StageId::MONITOR.0).map(|m| {
        m.counters()
            .iter()
            .map(|c| format!("{}={}", c.name.as_str(), c.value))
            .collect::<Vec<_>>()
    });
    assert!(
        latest_counter(&stats.stats, StageId::MONITOR.0, "drop_record_write") > 0,
        "{m:?}\n{}",
        monitor.log()
    );
    let classifier = latest_stats(&stats.stats, StageId::CLASSIFIER.0).unwrap();
    assert!(classifier.counter("classifications").unwrap() > 0);
    for c in classifier.counters() {
        if evgest_pipeline::stats::is_drop(c.name.as_str()) {
            assert_eq!(
                c.value,
                0,
                "the classifier lost {} to a full disk",
                c.name.as_str()
            );
        }
    }
    let log = monitor.log();
    assert!(log.contains("No space left on device"), "{log}");
    assert!(log.contains("free disk space or record elsewhere"), "{log}");
    assert_eq!(
        log.matches("writing the MCAP recording").count(),
        1,
        "said once: {log}"
    );
    let mut m = monitor;
    assert!(m.alive(), "the monitor must outlive a full disk");
    m.signal("TERM");
    std::thread::sleep(Duration::from_secs(1));
}

/// `windows.csv` of `evgest-classifier offline` on recordings back to back, in `out`.
fn offline_windows(recordings: &[String], out: &Path) -> String {
    let out_arg = out.display().to_string();
    let mut args = vec!["offline", "--out", &out_arg];
    args.extend(recordings.iter().map(String::as_str));
    run("evgest-classifier", &args);
    std::fs::read_to_string(out.join("windows.csv")).unwrap()
}

#[test]
fn a_recording_with_events_plays_back_like_the_original() {
    let Some(python) = tools() else { return };
    let dir = temp_dir("mcap-events");
    // In a folder named after a class, as the offline evaluator reads ground truth.
    std::fs::create_dir_all(dir.join("idle")).unwrap();
    let file = dir.join("idle/session.mcap");
    let classes = ["idle", "pick", "place", "screw"];
    let recordings: Vec<String> = classes.map(|c| recording(c).display().to_string()).to_vec();
    let front = Front::start("mcap-events", &[], &[]);
    let ipc = ["--ipc-prefix", front.prefix.as_str()];
    let monitor = Stage::start(
        "evgest-monitor",
        &[
            &["--record", &file.display().to_string(), "--record-events"][..],
            &ipc,
        ]
        .concat(),
    );
    replay(&front.to, "2", &classes);
    std::thread::sleep(Duration::from_millis(500));
    front.stop();
    std::thread::sleep(Duration::from_millis(300));
    drop(monitor.stop());

    // The mcap package decodes every EventPacket (ROS 2 CDR, from the file's ros2msg schema),
    // and their mono words hold every event acquire said it delivered.
    let summary = check_mcap(&python, &file);
    let topics = &summary["topics"];
    let events = &topics["/evgest/events"];
    assert_eq!(
        events["schema"], "event_camera_msgs/msg/EventPacket",
        "{events}"
    );
    assert_eq!(events["first"]["encoding"], "mono");
    assert_eq!(events["schema_encoding"], "ros2msg");
    assert_eq!(events["message_encoding"], "cdr");
    assert_eq!(events["first"]["width"], 240);
    let delivered = &topics["/evgest/stats/acquire"]["last"]["counters"]["events"];
    assert_eq!(&events["events"], delivered, "{summary}");
    let in_files: usize = recordings
        .iter()
        .map(|r| {
            let sensor = evgest_formats::sensor::Sensor::DAVIS240C;
            evgest_formats::npy::read_events(Path::new(r), sensor)
                .unwrap()
                .events
                .len()
        })
        .sum();
    assert_eq!(events["events"], in_files, "every event of the recordings");

    // Played back offline, the recording classifies exactly as the original files do (all
    // but the ground truth column, which comes from the folders).
    let from_mcap = offline_windows(&[file.display().to_string()], &dir.join("out-mcap"));
    let from_npy = offline_windows(&recordings, &dir.join("out-npy"));
    let without_truth = |csv: &str| {
        csv.lines()
            .map(|l| {
                let mut f: Vec<&str> = l.split(',').collect();
                f.remove(5);
                f.join(",")
            })
            .collect::<Vec<_>>()
    };
    assert!(without_truth(&from_npy).len() > 20, "{from_npy}");
    assert_eq!(
        without_truth(&from_mcap),
        without_truth(&from_npy),
        "windows.csv from the MCAP vs the .npy files"
    );
}
