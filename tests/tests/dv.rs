//! DV's network stream: `evgest-acquire --format dv` as a TCP client of the real
//! dv-processing `NetworkWriter` (PyPI `dv-processing`, iniVation's own library) sending the
//! bundled recordings: every event arrives identical, the frames are the offline frames,
//! and a server that goes away and comes back is reconnected to and counted.

use evgest_pipeline::ipc;
use evgest_tests::*;
use evgest_wire::Event;
use std::process::Command;
use std::time::{Duration, Instant};

#[test]
fn dv_processing_network_writer_streams_every_event_and_reconnects() {
    let Some(python) = events_python("dv-processing") else {
        return;
    };
    let prefix = unique_prefix("dv");
    let port = free_port().to_string();
    let common = [
        "--ipc-prefix",
        prefix.as_str(),
        "--stats-interval-ms",
        "100",
    ];
    let connect = format!("127.0.0.1:{port}");
    let mut args = vec!["--format", "dv", "--connect", connect.as_str()];
    args.extend(common);
    // Started before any server: it waits, and says so.
    let acquire = Stage::start("evgest-acquire", &args);
    let framer = Stage::start("evgest-framer", &common);
    let names = ipc::Names::new(&prefix);
    let node = ipc::node("evgest-test-dv").unwrap();
    let events = ipc::events_receiver(&node, &names).unwrap();
    let offline = offline_frames(&[&recording("pick")], &[]);
    let n_frames = offline.values.shape()[0];
    let mut frames = Received {
        headers: vec![],
        values: vec![],
        tbr: vec![],
        stats: vec![],
    };
    let frames_rx = ipc::frames_receiver(&node, &names).unwrap();
    let stats_rx = ipc::stats_receiver(&node, &names).unwrap();
    let mut last_epoch = 0;
    for (k, class) in ["pick", "idle"].into_iter().enumerate() {
        let want = image_events(class);
        let sender = Command::new(&python)
            .arg(repo().join("tests/tools/dv_send.py"))
            .args([port.as_str(), recording(class).to_str().unwrap()])
            .output();
        let mut got: Vec<ImageEvent> = Vec::new();
        let mut epochs = std::collections::BTreeSet::new();
        let deadline = Instant::now() + Duration::from_secs(30);
        while got.len() < want.len() && Instant::now() < deadline {
            while let Some(s) = events.subscriber.receive().unwrap() {
                let h = s.user_header();
                assert_eq!(
                    (h.sensor_width, h.sensor_height),
                    (240, 180),
                    "from the description"
                );
                epochs.insert(h.epoch);
                got.extend(s.payload().iter().map(|e: &Event| (e.t, e.x, e.y, e.on)));
            }
            while let Some(f) = frames_rx.subscriber.receive().unwrap() {
                if f.payload().header.epoch == 0 {
                    frames.headers.push(f.payload().header);
                    frames.values.push(f.payload().values.to_vec());
                    frames.tbr.push(f.payload().tbr_pixels().to_vec());
                }
            }
            while let Some(s) = stats_rx.subscriber.receive().unwrap() {
                frames.stats.push(*s.payload());
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        let sent = output_text(&sender.unwrap());
        assert!(sent.contains(&format!("sent {}", want.len())), "{sent}");
        assert_eq!(got.len(), want.len(), "{class}: events received");
        assert!(
            got == want,
            "{class}: the events differ from the recording's"
        );
        // Each connection is its own time epoch: one for each recording, later for the
        // later one. (A reconnection that lands while the dying server's listening socket
        // still takes connections is accepted and reset at once: a connection of its own,
        // counted and said, so the epochs need not be 0 and 1.)
        assert_eq!(epochs.len(), 1, "{class}: one epoch\n{}", acquire.log());
        let epoch = *epochs.first().unwrap();
        assert!(
            k == 0 || epoch > last_epoch,
            "{class}: epoch {epoch} after {last_epoch}"
        );
        last_epoch = epoch;
    }
    // The pick connection's frames are the offline frames of the recording.
    // (All but its last, which the next connection's epoch closes.)
    let pick = frames.part(0..(n_frames - 1).min(frames.headers.len()));
    assert_same_frames(&pick, &offline.first(n_frames - 1), true);
    let deadline = Instant::now() + Duration::from_secs(5);
    let lost = |stats: &[evgest_wire::StageStats]| latest_counter(stats, 1, "connections_lost");
    while lost(&frames.stats) < 2 && Instant::now() < deadline {
        while let Some(s) = stats_rx.subscriber.receive().unwrap() {
            frames.stats.push(*s.payload());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let (made, lost) = (
        latest_counter(&frames.stats, 1, "connections"),
        lost(&frames.stats),
    );
    assert!(
        made >= 2 && lost >= 2 && made - lost <= 1,
        "{made} connections, {lost} lost"
    );
    assert_eq!(latest_counter(&frames.stats, 1, "drop_malformed"), 0);
    let log = acquire.log();
    assert!(log.contains("no DV output at"), "the wait is said:\n{log}");
    assert!(log.contains("lost DV at"), "the loss is said:\n{log}");
    acquire.stop();
    framer.stop();
}
