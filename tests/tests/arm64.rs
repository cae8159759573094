//! The edge box: the aarch64 build (`cargo build --release --target
//! aarch64-unknown-linux-gnu`, docs/ARM.md) run under qemu-user against Debian's arm64 C
//! library. Offline, its frames equal the x86-64 build's bit for bit and its probabilities
//! agree within 1e-4 (tract's arm64 kernels round differently), its incremental inference
//! passing its own audit against the full window; live, aarch64 acquire (replaying), framer,
//! classifier and monitor, all under emulation, classify the bundled recordings over
//! iceoryx2 with nothing dropped.

use evgest_tests::*;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const TARGET: &str = "aarch64-unknown-linux-gnu";
const BUILD: &str = "apt-get install crossbuild-essential-arm64 qemu-user && rustup target add \
    aarch64-unknown-linux-gnu && cargo build --release --target aarch64-unknown-linux-gnu --workspace";
/// Where Debian's arm64 C library lives for qemu-user (`qemu-aarch64 -L`).
const SYSROOT: &str = "/usr/aarch64-linux-gnu";

/// The aarch64 build of `name`, beside the x86-64 one (`target/<triple>/release`).
fn arm_bin(name: &str) -> Option<PathBuf> {
    let x86 = bin("evgest-framer");
    let target = x86.parent()?.parent()?;
    let path = target.join(TARGET).join("release").join(name);
    let qemu = Command::new("qemu-aarch64")
        .arg("--version")
        .output()
        .is_ok();
    (path.exists() && qemu && Path::new(SYSROOT).exists()).then_some(path)
}

fn qemu_args(bin: &Path) -> Vec<String> {
    vec!["-L".into(), SYSROOT.into(), bin.display().to_string()]
}

/// Runs an aarch64 binary under emulation to its end; its output, after checking it succeeded.
fn run_arm(bin: &Path, args: &[&str]) -> String {
    let out = Command::new("qemu-aarch64")
        .args(qemu_args(bin))
        .args(args)
        .current_dir(repo())
        .output()
        .unwrap();
    let text = output_text(&out);
    assert!(out.status.success(), "{} {args:?}: {text}", bin.display());
    text
}

#[test]
fn aarch64_offline_frames_equal_x86_64s_and_probabilities_agree() {
    let (Some(framer), Some(classifier)) = (arm_bin("evgest-framer"), arm_bin("evgest-classifier"))
    else {
        return skip_or_fail_without("the aarch64 build and qemu-user", BUILD);
    };
    let recs = recording_args();
    let recs: Vec<&str> = recs.iter().map(|s| s.as_str()).collect();
    let dir = temp_dir("arm64-offline");
    let (x86_out, arm_out) = (dir.join("x86"), dir.join("arm"));
    let frames = |out: &Path| -> Vec<String> {
        [&["offline"][..], &recs, &["--out", out.to_str().unwrap()]]
            .concat()
            .iter()
            .map(|s| s.to_string())
            .collect()
    };
    let x86_args = frames(&x86_out);
    run(
        "evgest-framer",
        &x86_args.iter().map(|s| s.as_str()).collect::<Vec<_>>(),
    );
    let arm_args = frames(&arm_out);
    run_arm(
        &framer,
        &arm_args.iter().map(|s| s.as_str()).collect::<Vec<_>>(),
    );
    for f in ["frames.npy", "tbr.npy", "frames.json"] {
        let (a, b) = (
            std::fs::read(x86_out.join(f)).unwrap(),
            std::fs::read(arm_out.join(f)).unwrap(),
        );
        assert!(
            a == b,
            "{f}: the aarch64 frames differ from the x86-64 ones"
        );
    }
    // The classifier at the paper's online stride, each build with its incremental path and
    // an audit of every 10th window against the full one (a failed audit fails the run).
    let classify = |out: &Path| -> Vec<String> {
        [
            &["offline"][..],
            &recs,
            &["--stride", "2", "--audit-every", "10", "--threads", "2"],
            &["--out", out.to_str().unwrap()],
        ]
        .concat()
        .iter()
        .map(|s| s.to_string())
        .collect()
    };
    let (x86_c, arm_c) = (dir.join("x86-c"), dir.join("arm-c"));
    let said_x86 = run(
        "evgest-classifier",
        &classify(&x86_c)
            .iter()
            .map(|s| s.as_str())
            .collect::<Vec<_>>(),
    );
    let said_arm = run_arm(
        &classifier,
        &classify(&arm_c)
            .iter()
            .map(|s| s.as_str())
            .collect::<Vec<_>>(),
    );
    let read =
        |d: &Path| window_probabilities(&std::fs::read_to_string(d.join("windows.csv")).unwrap());
    let (x86_p, arm_p) = (read(&x86_c), read(&arm_c));
    assert_eq!(
        x86_p.keys().collect::<Vec<_>>(),
        arm_p.keys().collect::<Vec<_>>(),
        "the same windows\nx86: {said_x86}\narm: {said_arm}"
    );
    let mut worst = 0f64;
    for (w, p) in &x86_p {
        for ((class, a), (class_b, b)) in p.iter().zip(&arm_p[w]) {
            assert_eq!(class, class_b);
            worst = worst.max((a - b).abs());
        }
    }
    assert!(worst <= 1e-4, "probabilities differ by up to {worst:e}");
    eprintln!(
        "arm64: {} windows, frames bit for bit, probabilities within {worst:.1e}",
        x86_p.len()
    );
}

#[test]
fn aarch64_stages_under_qemu_classify_the_recordings_live() {
    let names = [
        "evgest-acquire",
        "evgest-framer",
        "evgest-classifier",
        "evgest-monitor",
    ];
    let Some(bins) = names.iter().map(|n| arm_bin(n)).collect::<Option<Vec<_>>>() else {
        return skip_or_fail_without("the aarch64 build and qemu-user", BUILD);
    };
    let prefix = unique_prefix("arm64-live");
    let udp = format!("127.0.0.1:{}", free_port());
    let start = |bin: &Path, args: &[&str]| {
        let mut all = qemu_args(bin);
        all.extend(args.iter().map(|s| s.to_string()));
        let all: Vec<&str> = all.iter().map(|s| s.as_str()).collect();
        Stage::start_tool("qemu-aarch64", &all)
    };
    let ipc = ["--ipc-prefix", prefix.as_str()];
    let acquire = start(&bins[0], &[&["--bind", udp.as_str()][..], &ipc].concat());
    let framer = start(&bins[1], &ipc);
    let classifier = start(&bins[2], &[&["--when-behind", "queue"][..], &ipc].concat());
    let monitor = start(
        &bins[3],
        &[&["--json", "--stats-interval-ms", "500"][..], &ipc].concat(),
    );
    // A fifth of real time, with every window classified (`--when-behind queue`, its queue
    // bounded): what emulation keeps up with on 2 shared cores (the classifier's inference runs
    // some ten times slower under qemu).
    let t0 = Instant::now();
    let recs = recording_args();
    let replay_args: Vec<&str> = [
        &["replay"][..],
        &recs.iter().map(|s| s.as_str()).collect::<Vec<_>>(),
    ]
    .concat()
    .into_iter()
    .chain(["--to", udp.as_str(), "--speed", "0.2"])
    .collect();
    run_arm(&bins[0], &replay_args);
    let replayed = t0.elapsed();
    // The framer's idle beat keeps the classifier classifying after the replay: give the
    // last windows of the recordings time to come through emulation, then read.
    std::thread::sleep(Duration::from_secs(8));
    let lines = monitor.json_lines();
    let labels: std::collections::BTreeSet<String> = lines
        .iter()
        .filter(|v| v["type"] == "classification")
        .filter_map(|v| v["label"].as_str().map(str::to_string))
        .collect();
    let last = lines
        .iter()
        .filter(|v| v["type"] == "classification")
        .count();
    // Offline, the four recordings make 41 windows at stride 2.
    assert!(last >= 30, "{last} classifications:\n{}", monitor.log());
    assert!(
        labels.len() >= 3,
        "the recordings' gestures, classified: {labels:?}"
    );
    // Each stage's resident memory under emulation (qemu's own code cache included).
    let rss = |s: &Stage| {
        std::fs::read_to_string(format!("/proc/{}/status", s.pid()))
            .ok()
            .and_then(|t| {
                t.lines()
                    .find(|l| l.starts_with("VmRSS:"))
                    .map(|l| l.split_whitespace().nth(1).unwrap_or("?").to_string())
            })
            .unwrap_or_default()
    };
    eprintln!(
        "arm64 RSS under qemu, kB: acquire {}, framer {}, classifier {}, monitor {}",
        rss(&acquire),
        rss(&framer),
        rss(&classifier),
        rss(&monitor)
    );
    let mut drops = Vec::new();
    for stage in ["acquire", "framer", "classifier"] {
        let s = lines
            .iter()
            .rev()
            .find(|v| v["type"] == "stats" && v["stage"] == stage)
            .unwrap_or_else(|| panic!("no stats from {stage}"));
        for (name, value) in s["counters"].as_object().unwrap() {
            if evgest_pipeline::stats::is_drop(name) && value.as_u64() != Some(0) {
                drops.push(format!("{stage} {name} {value}"));
            }
        }
    }
    assert!(drops.is_empty(), "dropped under emulation: {drops:?}");
    eprintln!(
        "arm64 live under qemu: {last} classifications ({labels:?}), nothing dropped, replayed \
         at 0.2x in {:.1} s",
        replayed.as_secs_f64()
    );
}
