//! `evgest-acquire record` beside a live pipeline: the AEDAT 2.0 file it writes holds the
//! very events that came in over UDP, so it frames like the original recording; a camera
//! reset starts the next file; batches it misses are counted on both sides.

use evgest_formats::jaer::DatagramFormat;
use evgest_formats::recording::{RawEvent, Recording};
use evgest_formats::sensor::Sensor;
use evgest_pipeline::ipc::EVENTS_QOS;
use evgest_tests::*;
use evgest_wire::{StageId, StageStats};
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::time::Duration;

fn start_recorder(front: &Front, out: &Path) -> Stage {
    Stage::start(
        "evgest-acquire",
        &[
            "record",
            out.to_str().unwrap(),
            "--ipc-prefix",
            &front.prefix,
            "--stats-interval-ms",
            "100",
        ],
    )
}

fn latest(stats: &[StageStats], stage: StageId) -> Option<&StageStats> {
    latest_stats(stats, stage.0)
}

fn counter(stats: &[StageStats], stage: StageId, name: &str) -> u64 {
    latest(stats, stage)
        .and_then(|s| s.counter(name))
        .unwrap_or(0)
}

/// Waits until the recorder has written `events` events and `also` holds.
fn wait_recorded(front: &Front, events: u64, also: impl Fn(&Received) -> bool) -> Received {
    let r = collect(&front.prefix, |r| {
        counter(&r.stats, StageId::RECORD, "events") >= events && also(r)
    });
    assert_eq!(
        counter(&r.stats, StageId::RECORD, "events"),
        events,
        "the recorder wrote every event"
    );
    r
}

fn events_of(path: &Path) -> Vec<RawEvent> {
    Recording::open(path, Sensor::DAVIS240C)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .events
}

#[test]
fn a_live_recording_reads_back_as_the_same_events_and_frames() {
    let front = Front::start("record", &[], &[]);
    let dir = temp_dir("record");
    let out = dir.join("session.aedat");
    let recorder = start_recorder(&front, &out);
    let original = recording("pick");
    let want = events_of(&original);
    run(
        "evgest-acquire",
        &[
            "replay",
            original.to_str().unwrap(),
            "--to",
            &front.to,
            "--speed",
            "2",
        ],
    );
    let live = wait_recorded(&front, want.len() as u64, |_| true);
    assert_eq!(counter(&live.stats, StageId::RECORD, "files"), 1);
    assert_eq!(
        counter(&live.stats, StageId::RECORD, "drop_batches_missed"),
        0
    );
    // Once the stream is quiet the recorder is not behind (the monitor would mark a stage
    // whose lag grows as the bottleneck).
    std::thread::sleep(Duration::from_millis(700));
    let quiet = collect(&front.prefix, |r| {
        latest(&r.stats, StageId::RECORD).is_some()
    });
    assert_eq!(latest(&quiet.stats, StageId::RECORD).unwrap().lag_us, 0);
    let log = recorder.log();
    assert!(log.contains(&format!("writing {}", out.display())), "{log}");
    recorder.stop();

    // The same events, raw fields and timestamps, as the .npy the replay read.
    let got = events_of(&out);
    assert_eq!(got.len(), want.len());
    assert!(
        got == want,
        "the recorded events differ from the recording's"
    );
    // So the recorded file frames exactly like the original.
    let a = offline_frames(&[&original], &[]);
    let b = offline_frames(&[&out], &[]);
    assert_eq!(a.values, b.values);
    assert_eq!(a.tbr, b.tbr);

    // An existing file is not replaced unless asked.
    let (code, text) = run_status("evgest-acquire", &["record", out.to_str().unwrap()]);
    assert_eq!(code, 2, "{text}");
    assert!(
        text.contains("exists") && text.contains("--overwrite"),
        "{text}"
    );
    let other = dir.join("other.aedat");
    let (code, text) = run_status(
        "evgest-acquire",
        &["record", other.to_str().unwrap(), "--duration-s", "0"],
    );
    assert_eq!(code, 2, "{text}");
    assert!(
        text.contains("--duration-s 0: give a number of seconds"),
        "{text}"
    );
    front.stop();
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_camera_reset_starts_the_next_file() {
    let front = Front::start("record-reset", &[], &[]);
    let dir = temp_dir("record-reset");
    let out = dir.join("cell.aedat");
    let recorder = start_recorder(&front, &out);
    let original = recording("place");
    let want = events_of(&original);
    // The recording at +20 s, then again from its own start: time jumps back 20 s, as
    // when the camera is reset.
    let first = jaer_datagrams(&original, 20_000_000, 1);
    let second = jaer_datagrams(&original, 0, first.len() as u32 + 1);
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    send_paced(&socket, &front.to, &first, 2.0);
    send_paced(&socket, &front.to, &second, 2.0);
    // (acquire's stats come on their own beat: wait for the one that counts the reset)
    let live = wait_recorded(&front, 2 * want.len() as u64, |r| {
        counter(&r.stats, StageId::ACQUIRE, "epochs") >= 1
    });
    assert_eq!(counter(&live.stats, StageId::RECORD, "files"), 2);
    assert_eq!(counter(&live.stats, StageId::ACQUIRE, "epochs"), 1);
    recorder.stop();

    let files: Vec<PathBuf> = vec![out.clone(), dir.join("cell-1.aedat")];
    for (f, offset) in files.iter().zip([20_000_000, 0]) {
        let got = events_of(f);
        assert_eq!(got.len(), want.len(), "{}", f.display());
        // Each file is the recording once, shifted by its offset.
        for (g, w) in got.iter().zip(&want) {
            assert_eq!(
                (g.t, g.raw_x, g.raw_y, g.on),
                (w.t + offset, w.raw_x, w.raw_y, w.on),
                "{}",
                f.display()
            );
        }
    }
    assert!(!dir.join("cell-2.aedat").exists());
    front.stop();
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn batches_a_stalled_recorder_misses_are_counted_on_both_sides() {
    let front = Front::start("record-stall", &[], &[]);
    let dir = temp_dir("record-stall");
    let out = dir.join("stalled.aedat");
    let recorder = start_recorder(&front, &out);
    let original = recording("screw");
    let datagrams = jaer_datagrams(&original, 0, 1);
    let queue = EVENTS_QOS.buffer as u64;
    assert!(
        datagrams.len() as u64 > queue,
        "more batches than the recorder's queue holds"
    );
    // The recorder stops taking batches while the whole recording streams in.
    recorder.signal("STOP");
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    send_paced(&socket, &front.to, &datagrams, 8.0);
    std::thread::sleep(std::time::Duration::from_millis(300));
    recorder.signal("CONT");
    // It drains its full queue before the next batch comes: one sent while the queue is
    // still full would be dropped too, and nothing after it would show the recorder the
    // gap (acquire would still count it, as `drop_ipc_undelivered`).
    let drained = collect(&front.prefix, |r| {
        counter(&r.stats, StageId::RECORD, "batches") >= queue
    });
    assert_eq!(
        counter(&drained.stats, StageId::RECORD, "batches"),
        queue,
        "the recorder took its whole queue after the stall, and no more"
    );
    // One more datagram after the stall, 0.1 s after the recording's end (no camera reset):
    // only a later batch shows the gap.
    let events = events_of(&original);
    let after_end = events.last().unwrap().t - events[0].t + 100_000;
    let tail = jaer_datagrams(&original, after_end, datagrams.len() as u32 + 1);
    send_paced(&socket, &front.to, &tail[..1], 1.0);
    let sent = (datagrams.len() + 1) as u64;
    let tail_events = DatagramFormat::default()
        .decode(&tail[0].bytes)
        .unwrap()
        .events()
        .count() as u64;
    let live = collect(&front.prefix, |r| {
        let got = counter(&r.stats, StageId::RECORD, "batches");
        let missed = counter(&r.stats, StageId::RECORD, "drop_batches_missed");
        // ...and acquire's counts from after the last datagram.
        got + missed >= sent && counter(&r.stats, StageId::ACQUIRE, "datagrams") >= sent
    });
    let got = counter(&live.stats, StageId::RECORD, "batches");
    let missed = counter(&live.stats, StageId::RECORD, "drop_batches_missed");
    assert_eq!(
        got + missed,
        sent,
        "every batch written or counted as missed"
    );
    assert!(missed > 0, "the stall lost batches: {got} written");
    recorder.stop();
    // What was written is a whole, readable recording, and acquire counted the rest as
    // undelivered (the framer took every batch, the recorder did not): no event is lost
    // without a count.
    let written = events_of(&out).len() as u64;
    assert_eq!(written, counter(&live.stats, StageId::RECORD, "events"));
    let undelivered = counter(&live.stats, StageId::ACQUIRE, "drop_ipc_undelivered");
    assert_eq!(
        written + undelivered,
        events.len() as u64 + tail_events,
        "recorded {written} + undelivered {undelivered}"
    );
    front.stop();
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_take_of_fixed_length_ends_by_itself() {
    let front = Front::start("record-take", &[], &[]);
    let dir = temp_dir("record-take");
    let out = dir.join("take.aedat");
    // The bundled recordings, looping in real time, as a camera would stream.
    let mut replay = loop_replay(&front.to, "1");
    let recorder = Stage::start(
        "evgest-acquire",
        &[
            "record",
            out.to_str().unwrap(),
            "--duration-s",
            "1",
            "--ipc-prefix",
            &front.prefix,
        ],
    );
    let log = recorder.wait_exit(Duration::from_secs(20));
    let _ = replay.kill();
    let _ = replay.wait();
    assert!(log.contains("closed"), "{log}");
    // About one second of the stream: sensor time runs at wall-clock speed here.
    let ev = events_of(&out);
    let span = ev.last().unwrap().t - ev[0].t;
    assert!((200_000..=1_500_000).contains(&span), "{span} µs recorded");
    front.stop();
    let _ = std::fs::remove_dir_all(dir);
}
