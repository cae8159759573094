//! The whole pipeline, four stage processes plus the monitor: classifications arrive with
//! the configured stride and cover the recording, two classifiers run side by side, and the
//! statistics of every stage reach the monitor from distinct processes.

use evgest_tests::*;
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};

fn args(v: &[String]) -> Vec<&str> {
    v.iter().map(|s| s.as_str()).collect()
}

#[test]
fn classifications_follow_the_stride_cover_the_recording_and_every_stage_reports() {
    let prefix = unique_prefix("pipeline");
    let addr = format!("127.0.0.1:{}", free_port());
    let common = [
        "--ipc-prefix",
        prefix.as_str(),
        "--stats-interval-ms",
        "200",
    ];
    let with = |extra: &[&'static str]| -> Vec<String> {
        extra
            .iter()
            .map(|s| s.to_string())
            .chain(common.iter().map(|s| s.to_string()))
            .collect()
    };

    let monitor_args = with(&["--json"]);
    let monitor = Stage::start("evgest-monitor", &args(&monitor_args));
    let acquire_args = [vec!["--bind".to_string(), addr.clone()], with(&[])].concat();
    let acquire = Stage::start("evgest-acquire", &args(&acquire_args));
    let framer = Stage::start("evgest-framer", &args(&with(&[])));
    // A: the Keras-layout model at the default stride 2; B: the PyTorch-layout twin at stride 1.
    let a = Stage::start(
        "evgest-classifier",
        &args(&with(&["--model", "models/test/untrained-ndhwc.onnx"])),
    );
    let b = Stage::start(
        "evgest-classifier",
        &args(&with(&[
            "--model",
            "models/test/untrained-ncdhw.onnx",
            "--stride",
            "1",
        ])),
    );
    // C: the trained default model, incremental, every other window audited.
    let c = Stage::start("evgest-classifier", &args(&with(&["--audit-every", "2"])));

    // The stages woken by another's notification run under SCHED_BATCH (3), so they do not
    // preempt their producer mid-publish; acquire, woken by its socket, under the default (0).
    let policy = |pid: u32| -> u64 {
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
        let after_name = &stat[stat.rfind(')').unwrap() + 2..];
        after_name.split(' ').nth(38).unwrap().parse().unwrap()
    };
    std::thread::sleep(std::time::Duration::from_millis(300));
    assert_eq!(policy(acquire.pid()), 0, "acquire");
    for (name, pid) in [("framer", framer.pid()), ("classifier", a.pid())] {
        assert_eq!(policy(pid), 3, "{name}");
    }

    let idle = recording("idle");
    let offline = offline_frames(&[&idle], &[]);
    let n_frames = offline.values.shape()[0] as u64;
    run(
        "evgest-acquire",
        &[
            "replay",
            idle.to_str().unwrap(),
            "--to",
            &addr,
            "--speed",
            "1",
        ],
    );
    // Let the last frames close on the wall clock and the last stats go out.
    std::thread::sleep(std::time::Duration::from_millis(800));
    let pids = [
        ("acquire", acquire.pid()),
        ("framer", framer.pid()),
        ("classifier", a.pid()),
        ("classifier", b.pid()),
        ("classifier", c.pid()),
    ];
    for s in [a, b, c, framer, acquire] {
        s.stop();
    }
    let lines = monitor.stop();
    let objects: Vec<Value> = lines
        .iter()
        .map(|l| serde_json::from_str(l).expect("monitor prints JSON lines"))
        .collect();

    let mut by_model: BTreeMap<String, Vec<&Value>> = BTreeMap::new();
    for c in objects.iter().filter(|o| o["type"] == "classification") {
        by_model
            .entry(c["model"].as_str().unwrap().to_string())
            .or_default()
            .push(c);
    }
    for (model, stride) in [("untrained-ndhwc", 2u64), ("untrained-ncdhw", 1)] {
        let cs = by_model
            .get(model)
            .unwrap_or_else(|| panic!("no classification from {model}"));
        let last: Vec<u64> = cs
            .iter()
            .map(|c| c["last_frame"].as_u64().unwrap())
            .collect();
        assert_eq!(last[0], 14, "{model}: the first window is frames 0..=14");
        for c in cs {
            assert_eq!(
                c["last_frame"]
                    .as_u64()
                    .unwrap()
                    .checked_sub(c["first_frame"].as_u64().unwrap()),
                Some(14),
                "{model}: 15-frame windows"
            );
            let p: f64 = c["probabilities"]
                .as_object()
                .unwrap()
                .values()
                .map(|v| v.as_f64().unwrap())
                .sum();
            assert!((p - 1.0).abs() < 1e-4, "{model}: probabilities sum to {p}");
        }
        for w in last.windows(2) {
            assert_eq!(
                w[1].checked_sub(w[0]),
                Some(stride),
                "{model}: a classification every {stride} frames, got {last:?}"
            );
        }
        assert!(
            *last.last().unwrap() + 1 >= n_frames,
            "{model}: windows {last:?} must cover all {n_frames} frames"
        );
    }
    // Same weights, other layout: where both classified the same window, they agree.
    let a_probs: BTreeMap<u64, &Value> = by_model["untrained-ndhwc"]
        .iter()
        .map(|c| (c["last_frame"].as_u64().unwrap(), &c["probabilities"]))
        .collect();
    let mut compared = 0;
    for c in &by_model["untrained-ncdhw"] {
        if let Some(pa) = a_probs.get(&c["last_frame"].as_u64().unwrap()) {
            for (k, v) in c["probabilities"].as_object().unwrap() {
                assert!(
                    (v.as_f64().unwrap() - pa[k].as_f64().unwrap()).abs() < 1e-4,
                    "NCDHW and NDHWC disagree"
                );
            }
            compared += 1;
        }
    }
    assert!(compared >= 5, "only {compared} common windows");

    // Stats of every stage reached the monitor, each from its own process.
    let stats: Vec<&Value> = objects.iter().filter(|o| o["type"] == "stats").collect();
    let seen: BTreeSet<(String, u64)> = stats
        .iter()
        .map(|s| {
            (
                s["stage"].as_str().unwrap().to_string(),
                s["pid"].as_u64().unwrap(),
            )
        })
        .collect();
    for (stage, pid) in pids {
        assert!(
            seen.contains(&(stage.to_string(), pid as u64)),
            "no stats from {stage} (pid {pid}); saw {seen:?}"
        );
    }
    let distinct: BTreeSet<u32> = pids.iter().map(|p| p.1).collect();
    assert_eq!(distinct.len(), 5, "each stage runs as its own process");

    // C classified incrementally: it reused steps, its audits found nothing, and each of
    // its windows gives what the full window gives offline on the same recording.
    let c_stats = stats
        .iter()
        .rfind(|s| s["stage"] == "classifier" && s["pid"] == pids[4].1 as u64)
        .unwrap();
    let counter = |name: &str| c_stats["counters"][name].as_u64().unwrap();
    assert!(counter("stream_steps_reused") > 0, "{c_stats}");
    assert!(counter("stream_audits") > 0, "{c_stats}");
    assert_eq!(counter("stream_audit_mismatches"), 0, "{c_stats}");
    let full = temp_dir("pipeline-full-window");
    run(
        "evgest-classifier",
        &[
            "offline",
            idle.to_str().unwrap(),
            "--stride",
            "2",
            "--inference",
            "full",
            "--out",
            full.to_str().unwrap(),
        ],
    );
    let reference =
        window_probabilities(&std::fs::read_to_string(full.join("windows.csv")).unwrap());
    let mut compared = 0;
    for c in &by_model["evgest-default"] {
        let Some(want) = reference.get(&c["first_frame"].as_u64().unwrap()) else {
            continue;
        };
        for (class, p) in want {
            let got = c["probabilities"][class].as_f64().unwrap();
            assert!(
                (got - p).abs() <= 1e-4,
                "live incremental {c} vs offline full {want:?}"
            );
        }
        compared += 1;
    }
    assert!(compared >= 5, "only {compared} windows compared");
    let framer_stats = stats.iter().rfind(|s| s["stage"] == "framer").unwrap();
    assert!(
        framer_stats["counters"]["events"].as_u64().unwrap() >= 42_177,
        "framer saw every event: {framer_stats}"
    );
    // Frame processing was timed (the last sample, sent as the framer stops, may cover an
    // interval with no frames).
    assert!(
        stats
            .iter()
            .filter(|s| s["stage"] == "framer")
            .any(|s| s["timings"]["frame_processing"]["count"].as_u64().unwrap() > 0),
        "no framer stats sample timed frame processing"
    );
}

#[test]
fn a_model_without_a_valid_contract_is_refused_with_a_clear_message() {
    let (code, out) = run_status(
        "evgest-classifier",
        &["--model", "models/test/does-not-exist.onnx"],
    );
    assert_eq!(code, 2);
    assert!(out.contains("sidecar"), "{out}");
    let dir = temp_dir("contract");
    std::fs::copy(
        repo().join("models/test/untrained-ndhwc.onnx"),
        dir.join("m.onnx"),
    )
    .unwrap();
    let card = std::fs::read_to_string(repo().join("models/test/untrained-ndhwc.json")).unwrap();
    std::fs::write(
        dir.join("m.json"),
        card.replace("\"window\": 15", "\"window\": 12"),
    )
    .unwrap();
    let (code, out) = run_status(
        "evgest-classifier",
        &["--model", dir.join("m.onnx").to_str().unwrap()],
    );
    assert_eq!(code, 2);
    assert!(out.contains("window of 12"), "{out}");
}

#[test]
fn malformed_recordings_fail_with_a_clear_error() {
    let dir = temp_dir("badrec");
    let bad = dir.join("bad.aedat");
    std::fs::write(&bad, b"#!AER-DAT2.0\r\n\x00\x00\x00").unwrap();
    let out = dir.join("out");
    let (code, text) = run_status(
        "evgest-framer",
        &[
            "offline",
            bad.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert_eq!(code, 2);
    assert!(text.contains("truncated"), "{text}");
    let (code, text) = run_status("evgest-acquire", &["replay", "nothing.npy"]);
    assert_eq!(code, 2);
    assert!(text.contains("nothing.npy"), "{text}");
}
