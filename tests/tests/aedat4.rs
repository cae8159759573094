//! A DV AEDAT 4.0 recording (real DAVIS346 data) works wherever a recording is opened:
//! `evgest-framer offline` frames it, and `evgest-acquire replay` of it through a live
//! acquire and framer gives exactly the offline frames.

use evgest_tests::*;
use std::path::PathBuf;

fn dv_recording() -> PathBuf {
    repo().join("crates/formats/tests/fixtures/aedat4/test_data.aedat4")
}

#[test]
fn offline_framing_of_a_dv_recording() {
    let rec = dv_recording();
    let offline = offline_frames(&[&rec], &["--sensor", "davis346"]);
    // 2.36 s of events at 100 ms per frame, the grey TBR image at the camera's size.
    let n = offline.values.shape()[0];
    assert!((23..=25).contains(&n), "{n} frames");
    assert_eq!(&offline.tbr.shape()[1..], &[260, 346]);
    assert_eq!(offline.meta["sensor"], "davis346");
    let events: u64 = offline.meta["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["events"].as_u64().unwrap())
        .sum();
    assert_eq!(events, 78_830);
    assert!(offline.tbr.iter().any(|&v| v > 0));

    // The default sensor is the wrong one: the error says which to pass.
    let out = temp_dir("aedat4-wrong-sensor");
    let (code, text) = run_status(
        "evgest-framer",
        &[
            "offline",
            rec.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert_ne!(code, 0);
    assert!(text.contains("pass --sensor davis346"), "{text}");
}

#[test]
fn replayed_dv_recording_equals_offline_frames() {
    let front = Front::start("aedat4", &["--sensor", "davis346"], &[]);
    let (prefix, to) = (front.prefix.clone(), front.to.clone());
    let rec = dv_recording();
    let offline = offline_frames(&[&rec], &["--sensor", "davis346"]);
    let n = offline.values.shape()[0];
    let replay = std::thread::spawn({
        let (rec, to) = (rec.clone(), to.clone());
        move || {
            run(
                "evgest-acquire",
                &[
                    "replay",
                    rec.to_str().unwrap(),
                    "--sensor",
                    "davis346",
                    "--to",
                    &to,
                    "--speed",
                    "2",
                ],
            )
        }
    });
    let live = collect(&prefix, |r| r.headers.len() >= n + 2);
    replay.join().unwrap();
    // DV's absolute µs go over jAER's wrapping int32 timestamps, so the live frames start
    // at other sensor times; their contents are the same.
    assert_same_frames(&live, &offline, false);
    let acq = latest_stats(&live.stats, 1).expect("acquire stats");
    assert_eq!(acq.counter("drop_udp_lost"), Some(0));
    assert_eq!(acq.counter("drop_outside_sensor"), Some(0));
    front.stop();
}
