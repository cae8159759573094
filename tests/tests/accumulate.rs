//! Count and area accumulation through the real binaries: a recording replayed over UDP into
//! acquire + a framer started with `--accumulate count|area` gives exactly the frames of
//! `evgest-framer offline` with the same option, frames follow the events (none while
//! still), and a classifier whose model expects time frames drops them, counted.

use evgest_formats::recording::{Recording, concatenate};
use evgest_formats::sensor::Sensor;
use evgest_frames::accumulate::Accumulation;
use evgest_frames::image_event;
use evgest_tests::*;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// In-sensor events of recordings joined back to back, as acquire delivers them.
fn sensor_events(recordings: &[&Path]) -> usize {
    let recs: Vec<Recording> = recordings
        .iter()
        .map(|p| Recording::open(p, Sensor::DAVIS240C).unwrap())
        .collect();
    let (events, _) = concatenate(&recs, 0);
    events
        .iter()
        .filter(|e| image_event(Sensor::DAVIS240C, e).is_some())
        .count()
}

/// Starts acquire and a framer with `framer_args`, replays `recordings` at 2× real time,
/// and collects frames until the replay has been over for `quiet` (so any frame an idle
/// beat would make has had time to come).
fn live_frames(
    test: &str,
    recordings: &[&Path],
    framer_args: &[&str],
    min_frames: usize,
    quiet: Duration,
) -> Received {
    let prefix = unique_prefix(test);
    let addr = format!("127.0.0.1:{}", free_port());
    let acquire = Stage::start(
        "evgest-acquire",
        &["--bind", &addr, "--ipc-prefix", &prefix],
    );
    let mut args = vec!["--ipc-prefix", &prefix, "--stats-interval-ms", "100"];
    args.extend_from_slice(framer_args);
    let framer = Stage::start("evgest-framer", &args);
    let done = Arc::new(AtomicBool::new(false));
    let replay = std::thread::spawn({
        let mut args: Vec<String> = vec!["replay".into()];
        args.extend(recordings.iter().map(|p| p.display().to_string()));
        args.extend(["--to".into(), addr.clone(), "--speed".into(), "2".into()]);
        let done = Arc::clone(&done);
        move || {
            let args: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
            run("evgest-acquire", &args);
            done.store(true, Ordering::SeqCst);
        }
    });
    let mut ended: Option<Instant> = None;
    let live = collect(&prefix, |r| {
        if done.load(Ordering::SeqCst) && ended.is_none() {
            ended = Some(Instant::now());
        }
        r.headers.len() >= min_frames && ended.is_some_and(|t| t.elapsed() >= quiet)
    });
    replay.join().unwrap();
    acquire.stop();
    framer.stop();
    live
}

fn framer_counter(live: &Received, name: &str) -> Option<u64> {
    latest_stats(&live.stats, 2).and_then(|s| s.counter(name))
}

#[test]
fn count_frames_live_equal_offline_and_hold_events_per_frame_each() {
    let (idle, pick) = (recording("idle"), recording("pick"));
    let opts = ["--accumulate", "count", "--events-per-frame", "5000"];
    let offline = offline_frames(&[&idle, &pick], &opts);
    let n = offline.values.shape()[0];
    let total = sensor_events(&[&idle, &pick]);
    assert_eq!(
        n,
        total / 5000,
        "count mode: total events / events per frame"
    );
    let spans = offline.meta["frames"].as_array().unwrap();
    assert!(spans.iter().all(|f| f["events"] == 5000));
    assert_eq!(
        offline.meta["accumulation"],
        serde_json::json!({"mode": "count", "events_per_frame": 5000})
    );
    // 800 ms after the replay a time framer would have closed about 7 idle frames.
    let live = live_frames(
        "count",
        &[&idle, &pick],
        &opts,
        n,
        Duration::from_millis(800),
    );
    assert_same_frames(&live, &offline, true);
    assert_eq!(
        live.headers.len(),
        n,
        "count frames follow the events: none is made while no events come"
    );
    let want = Accumulation::Count {
        events_per_frame: 5000,
    };
    assert!(live.headers.iter().all(|h| h.accumulation() == Some(want)));
    // Each frame spans its first to just past its last event, and they follow each other.
    for w in live.headers.windows(2) {
        assert!(w[0].t_start < w[0].t_end && w[0].t_end - 1 <= w[1].t_start);
    }
    assert_eq!(framer_counter(&live, "empty_frames"), Some(0));
    assert_eq!(framer_counter(&live, "drop_late_events"), Some(0));
}

#[test]
fn area_frames_live_equal_offline_and_need_n_full_blocks_each() {
    let (idle, pick) = (recording("idle"), recording("pick"));
    let opts = [
        "--accumulate",
        "area",
        "--area-px",
        "20",
        "--area-events",
        "100",
    ];
    let offline = offline_frames(&[&idle, &pick], &opts);
    let n = offline.values.shape()[0];
    let spans = offline.meta["frames"].as_array().unwrap();
    // A frame is 8 bins, each ending when one of 12 × 9 blocks got its 100th event: at
    // least 8 × 100 events, at most 8 × (108 × 99 + 1).
    for f in spans {
        let e = f["events"].as_u64().unwrap();
        assert!((800..=8 * (108 * 99 + 1)).contains(&e), "{f}");
    }
    let total = sensor_events(&[&idle, &pick]) as u64;
    let framed: u64 = spans.iter().map(|f| f["events"].as_u64().unwrap()).sum();
    assert!(framed <= total && total - framed < 8 * (108 * 99 + 1));
    let live = live_frames(
        "area",
        &[&idle, &pick],
        &opts,
        n,
        Duration::from_millis(800),
    );
    assert_same_frames(&live, &offline, true);
    assert_eq!(live.headers.len(), n, "no area frame without events");
    let want = Accumulation::Area {
        area_px: 20,
        area_events: 100,
    };
    assert!(live.headers.iter().all(|h| h.accumulation() == Some(want)));
    assert_eq!(framer_counter(&live, "empty_frames"), Some(0));
}

#[test]
fn time_stays_the_default_and_bad_options_are_refused() {
    let idle = recording("idle");
    let plain = offline_frames(&[&idle], &[]);
    let time = offline_frames(&[&idle], &["--accumulate", "time"]);
    assert_eq!(plain.values, time.values);
    assert_eq!(plain.tbr, time.tbr);
    assert_eq!(
        plain.meta["accumulation"],
        serde_json::json!({"mode": "time"})
    );
    let out = temp_dir("acc-bad").display().to_string();
    let idle = idle.display().to_string();
    for (args, says) in [
        (
            vec!["--events-per-frame", "100"],
            "--events-per-frame applies to --accumulate count",
        ),
        (
            vec!["--accumulate", "count", "--events-per-frame", "3"],
            "events per frame = 3",
        ),
        (
            vec!["--accumulate", "area", "--area-px", "0"],
            "area block = 0",
        ),
        (vec!["--accumulate", "sometimes"], "sometimes"),
    ] {
        let mut a = vec!["offline", &idle, "--out", &out];
        a.extend(args.iter());
        let (code, text) = run_status("evgest-framer", &a);
        assert_ne!(code, 0, "{args:?} was accepted");
        assert!(text.contains(says), "{args:?}: {text}");
    }
}

#[test]
fn a_time_model_drops_count_frames_and_says_so_once() {
    let prefix = unique_prefix("acc-classifier");
    let addr = format!("127.0.0.1:{}", free_port());
    let common = ["--ipc-prefix", &prefix, "--stats-interval-ms", "100"];
    let acquire = Stage::start(
        "evgest-acquire",
        &[&["--bind", &addr][..], &common[..]].concat(),
    );
    let framer = Stage::start(
        "evgest-framer",
        &[&["--accumulate", "count"][..], &common[..]].concat(),
    );
    // The shipped model, whose sidecar says nothing of accumulation: time.
    let classifier = Stage::start("evgest-classifier", &common);
    let pick = recording("pick");
    let n = offline_frames(&[&pick], &["--accumulate", "count"])
        .values
        .shape()[0] as u64;
    assert!(n > 10);
    run(
        "evgest-acquire",
        &[
            "replay",
            pick.to_str().unwrap(),
            "--to",
            &addr,
            "--speed",
            "2",
        ],
    );
    let seen = collect(&prefix, |r| {
        r.stats
            .iter()
            .any(|s| s.stage.0 == 3 && s.counter("drop_accumulation_mismatch") == Some(n))
    });
    let last = latest_stats(&seen.stats, 3).expect("classifier stats");
    assert_eq!(last.counter("drop_accumulation_mismatch"), Some(n));
    assert_eq!(last.counter("classifications"), Some(0));
    assert_eq!(last.counter("frames"), Some(0));
    let log = classifier.log();
    classifier.stop();
    let said: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("dropping frames"))
        .collect();
    assert_eq!(said.len(), 1, "{log}");
    assert!(
        said[0].contains("count (5000 events/frame)")
            && said[0].contains("evgest-default")
            && said[0].contains("--accumulate time"),
        "{}",
        said[0]
    );
    framer.stop();
    acquire.stop();
}
