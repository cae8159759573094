//! Overload: events at about twice what the classifier can take at stride 1. Memory stays
//! bounded, what is not classified is counted (skipped windows, or frames the full queue
//! refused), and once the load drops the pipeline is back to real time.

use evgest_pipeline::ipc;
use evgest_tests::*;
use evgest_wire::{Classification, StageStats};
use std::time::{Duration, Instant};

fn rss_kb(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    status
        .lines()
        .find(|l| l.starts_with("VmRSS:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .unwrap()
        .parse()
        .unwrap()
}

struct Seen {
    classifications: Vec<Classification>,
    stats: Vec<StageStats>,
}

fn watch(prefix: &str, d: Duration) -> Seen {
    let names = ipc::Names::new(prefix);
    let node = ipc::node("evgest-test").unwrap();
    let c = ipc::classifications_receiver(&node, &names).unwrap();
    let s = ipc::stats_receiver(&node, &names).unwrap();
    let mut seen = Seen {
        classifications: vec![],
        stats: vec![],
    };
    let start = Instant::now();
    while start.elapsed() < d {
        while let Some(x) = c.subscriber.receive().unwrap() {
            seen.classifications.push(*x.payload());
        }
        while let Some(x) = s.subscriber.receive().unwrap() {
            seen.stats.push(*x.payload());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    seen
}

fn last(seen: &Seen, stage: u32, counter: &str) -> u64 {
    latest_counter(&seen.stats, stage, counter)
}

fn overload(mode: &str) {
    let prefix = unique_prefix(&format!("overload-{mode}"));
    let addr = format!("127.0.0.1:{}", free_port());
    let common = [
        "--ipc-prefix",
        prefix.as_str(),
        "--stats-interval-ms",
        "200",
    ];
    let acquire = Stage::start(
        "evgest-acquire",
        &[&["--bind", addr.as_str()][..], &common].concat(),
    );
    let framer = Stage::start("evgest-framer", &common);
    // The full window (12 ms a window here): incremental inference takes about three times
    // the windows, more than the replay can send through acquire and framer on 2 cores.
    let classifier = Stage::start(
        "evgest-classifier",
        &[
            &[
                "--stride",
                "1",
                "--when-behind",
                mode,
                "--inference",
                "full",
            ][..],
            &common,
        ]
        .concat(),
    );
    let rss_start = rss_kb(classifier.pid());

    // 16× real time at stride 1: 160 windows/s for a network that takes about 80.
    let mut fast = loop_replay(&addr, "16");
    let during = watch(&prefix, Duration::from_secs(5));
    fast.kill().unwrap();
    let _ = fast.wait();
    let rss_overloaded = rss_kb(classifier.pid());
    let frames_in = last(&during, 2, "frames");
    let classified = during.classifications.len() as u64;
    assert!(
        frames_in > 300,
        "the framer made {frames_in} frames in 5 s at 16×"
    );
    match mode {
        "skip" => {
            let skipped = last(&during, 3, "drop_skipped_windows");
            assert!(skipped > 0, "skip mode counts the windows it skipped");
            assert!(
                classified < frames_in,
                "fewer classifications ({classified}) than frames ({frames_in})"
            );
        }
        _ => {
            let refused = last(&during, 2, "drop_ipc_undelivered");
            assert!(
                refused > 0,
                "queue mode: the full frames queue refused frames, counted by the framer"
            );
            // The queue holds 32 frames; a few more can arrive while it is being read.
            let max_backlog = during
                .stats
                .iter()
                .filter(|s| s.stage.0 == 3)
                .map(|s| s.backlog)
                .max()
                .unwrap();
            assert!(
                max_backlog <= 2 * ipc::FRAMES_QOS.buffer as u32,
                "backlog {max_backlog} is bounded by the queue"
            );
        }
    }
    assert!(
        rss_overloaded < rss_start + 32 * 1024,
        "classifier RSS grew from {rss_start} kB to {rss_overloaded} kB"
    );

    // The load drops to real time: classifications are prompt again and nothing is skipped.
    let mut slow = loop_replay(&addr, "1");
    let _settle = watch(&prefix, Duration::from_secs(2));
    let after = watch(&prefix, Duration::from_secs(2));
    slow.kill().unwrap();
    let _ = slow.wait();
    assert!(
        after.classifications.len() >= 15,
        "about 10 classifications per second at real time"
    );
    let worst = after
        .classifications
        .iter()
        .map(|c| c.latency_us)
        .max()
        .unwrap();
    assert!(worst < 200_000, "back to real time: latency {worst} µs");
    let (skipped, before) = (
        last(&after, 3, "drop_skipped_windows"),
        last(&_settle, 3, "drop_skipped_windows"),
    );
    assert_eq!(skipped, before, "nothing skipped at real time");
    eprintln!(
        "{mode}: {frames_in} frames, {classified} classified in 5 s at 16×; RSS {rss_start} → {rss_overloaded} kB; worst latency after {worst} µs"
    );
    classifier.stop();
    framer.stop();
    acquire.stop();
}

#[test]
fn overload_with_skip_counts_skipped_windows_and_recovers() {
    overload("skip");
}

#[test]
fn overload_with_queue_stays_bounded_and_recovers() {
    overload("queue");
}
