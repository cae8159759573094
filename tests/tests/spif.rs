//! AEStream / SPIF input: `evgest-acquire --format spif` fed what the real `aestream` tool
//! sends for a real DV recording, compared with evgest's own AEDAT 4.0 reading of the same
//! file. From datagrams captured from AEStream 0.6.4 (committed test data), and from the
//! `aestream` tool itself when it is installed (`.ci/run` installs it).

use evgest_formats::recording::Recording;
use evgest_formats::sensor::Sensor;
use evgest_tests::*;
use std::collections::BTreeSet;
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Events in the DV recording; AEStream's timestamped stream repeats 14 more at its end.
const EVENTS: u64 = 78_830;
const AESTREAM_REPEATED_TAIL: u64 = 14;

fn dv_recording() -> PathBuf {
    repo().join("crates/formats/tests/fixtures/aedat4/test_data.aedat4")
}

/// The datagrams of a capture file in tests/data/aestream.
fn capture(name: &str) -> Vec<Vec<u8>> {
    let bytes = std::fs::read(repo().join("tests/data/aestream").join(name)).unwrap();
    let datagrams =
        evgest_formats::capture::datagrams(&bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
    datagrams.into_iter().map(<[u8]>::to_vec).collect()
}

/// acquire (SPIF, DAVIS346) and framer under a fresh prefix.
fn start() -> Front {
    Front::start("spif", &["--format", "spif", "--sensor", "davis346"], &[])
}

/// AEStream sends a whole file in one burst of small datagrams; two bursts at once on two
/// cores can overrun the kernel's receive buffer (counted as `drop_socket_overflow`), so the
/// bursting tests take turns.
static BURST: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Frames and stats until acquire has counted `events` events and the framer has framed
/// them; `send` starts once the test is subscribed (AEStream sends a file in one burst).
fn receive(p: &Front, events: u64, send: impl FnOnce() + Send + 'static) -> Received {
    let mut sender = None;
    let framed = |r: &Received| r.headers.iter().map(|h| h.event_count as u64).sum::<u64>();
    let live = collect_after(
        &p.prefix,
        || sender = Some(std::thread::spawn(send)),
        |r| {
            let counted = latest_stats(&r.stats, 1)
                .and_then(|s| s.counter("events"))
                .unwrap_or(0);
            framed(r) >= events && counted >= events && r.headers.len() > 3
        },
    );
    sender.unwrap().join().unwrap();
    live
}

/// AEStream's timed output (as captured, or altered) sent in one burst, as AEStream sends a
/// file: what the framer made of it and acquire's stats, with nothing lost to the kernel.
fn burst_timed(p: &Front, datagrams: Vec<Vec<u8>>) -> (Received, evgest_wire::StageStats) {
    let to = p.to.clone();
    let live = receive(p, EVENTS + AESTREAM_REPEATED_TAIL, move || {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        for d in &datagrams {
            socket.send_to(d, &to).unwrap();
        }
    });
    let acq = acquire_stats(&live);
    assert_eq!(acq.counter("drop_socket_overflow"), Some(0));
    (live, acq)
}

fn acquire_stats(live: &Received) -> evgest_wire::StageStats {
    *latest_stats(&live.stats, 1).expect("acquire stats")
}

/// Pixels (column, row) where the recording has events, as the AEDAT 4.0 reader sees them.
fn recording_pixels(path: &Path) -> BTreeSet<(usize, usize)> {
    let rec = Recording::open(path, Sensor::DAVIS346).unwrap();
    rec.events
        .iter()
        .map(|e| {
            let (c, r) = Sensor::DAVIS346.to_image(e.raw_x, e.raw_y).unwrap();
            (c as usize, r as usize)
        })
        .collect()
}

/// Pixels set in any live TBR image.
fn live_pixels(live: &Received) -> BTreeSet<(usize, usize)> {
    let w = 346;
    live.tbr
        .iter()
        .flat_map(|img| {
            img.iter()
                .enumerate()
                .filter(|(_, v)| **v > 0)
                .map(move |(i, _)| (i % w, i / w))
        })
        .collect()
}

/// All but the last frame equal the offline frames of the DV recording (the last one holds
/// AEStream's repeated tail).
fn assert_same_frames_but_last(live: &Received) {
    let offline = offline_frames(&[&dv_recording()], &["--sensor", "davis346"]);
    let n = offline.values.shape()[0] - 1;
    assert_same_frames(&live.part(0..n), &offline.first(n), false);
}

#[test]
fn aestream_datagrams_with_timestamps_give_the_recordings_frames() {
    let _turn = BURST.lock().unwrap_or_else(|e| e.into_inner());
    let p = start();
    let datagrams = capture("dv-test-data.with-timestamps.udp");
    let (live, acq) = burst_timed(&p, datagrams);
    assert_same_frames_but_last(&live);
    assert_eq!(acq.counter("datagrams"), Some(2464));
    assert_eq!(acq.counter("events"), Some(EVENTS + AESTREAM_REPEATED_TAIL));
    assert_eq!(acq.counter("drop_malformed"), Some(0));
    assert_eq!(acq.counter("drop_outside_sensor"), Some(0));
    assert_eq!(acq.counter("events_receive_timed"), Some(0));
    p.stop();
}

#[test]
fn aestream_datagrams_without_timestamps_take_the_arrival_time() {
    let p = start();
    let datagrams = capture("dv-test-data.no-timestamps.udp");
    let to = p.to.clone();
    // Sent over about 2.4 s, as the recording lasts, so the frames spread over time.
    let live = receive(&p, EVENTS, move || {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        for d in &datagrams {
            socket.send_to(d, &to).unwrap();
            std::thread::sleep(Duration::from_millis(4));
        }
    });
    let acq = acquire_stats(&live);
    assert_eq!(acq.counter("events"), Some(EVENTS));
    assert_eq!(acq.counter("events_receive_timed"), Some(EVENTS));
    assert_eq!(acq.counter("drop_malformed"), Some(0));
    assert!(
        live.headers.iter().filter(|h| h.event_count > 0).count() >= 15,
        "receive times spread the events over frames"
    );
    // The events land on the very pixels the AEDAT 4.0 reader puts them on.
    assert_eq!(live_pixels(&live), recording_pixels(&dv_recording()));
    p.stop();
}

#[test]
fn malformed_spif_datagrams_are_counted_and_jaer_options_refused() {
    let p = start();
    let to = p.to.clone();
    let good = capture("dv-test-data.no-timestamps.udp");
    let n = good[0].len() as u64 / 4;
    let live = receive(&p, n, move || {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        socket.send_to(&[1, 2, 3], &to).unwrap(); // not whole words
        socket.send_to(&0x00d7_80a4u32.to_le_bytes(), &to).unwrap(); // timestamp missing
        socket.send_to(&good[0], &to).unwrap();
    });
    let acq = acquire_stats(&live);
    assert_eq!(acq.counter("drop_malformed"), Some(2));
    assert_eq!(acq.counter("events"), Some(n));
    p.stop();

    let (code, text) = run_status("evgest-acquire", &["--format", "spif", "--swap-bytes"]);
    assert_ne!(code, 0);
    assert!(
        text.contains("SPIF (--format spif) has no such options"),
        "{text}"
    );
}

/// The `aestream` tool: $EVGEST_AESTREAM, else `aestream` on PATH.
fn aestream() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("EVGEST_AESTREAM") {
        return Some(PathBuf::from(p));
    }
    std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|d| d.join("aestream"))
            .find(|p| p.is_file())
    })
}

#[test]
fn the_real_aestream_tool_streams_a_dv_recording_into_acquire() {
    let Some(tool) = aestream() else {
        assert!(
            std::env::var_os("EVGEST_REQUIRE_AESTREAM").is_none(),
            "EVGEST_REQUIRE_AESTREAM is set but no aestream was found: \
             pip install aestream==0.6.4 and put it on PATH or in EVGEST_AESTREAM"
        );
        return skip_or_fail_without(
            "aestream",
            "pip install aestream==0.6.4; put it on PATH or in EVGEST_AESTREAM",
        );
    };
    let _turn = BURST.lock().unwrap_or_else(|e| e.into_inner());
    let p = start();
    let (host, port) = p.to.split_once(':').unwrap();
    let (host, port) = (host.to_string(), port.to_string());
    let live = receive(&p, EVENTS + AESTREAM_REPEATED_TAIL, move || {
        let out = std::process::Command::new(&tool)
            .args(["input", "file"])
            .arg(dv_recording())
            .args(["output", "udp", &host, &port, "--include-timestamp", "true"])
            .output()
            .unwrap();
        assert!(out.status.success(), "{out:?}");
    });
    let acq = acquire_stats(&live);
    let counters: Vec<_> = acq
        .counters()
        .iter()
        .map(|c| (c.name.as_str().to_string(), c.value))
        .collect();
    assert_eq!(acq.counter("drop_socket_overflow"), Some(0), "{counters:?}");
    assert_eq!(acq.counter("drop_ipc_undelivered"), Some(0), "{counters:?}");
    assert_same_frames_but_last(&live);
    assert_eq!(acq.counter("events"), Some(EVENTS + AESTREAM_REPEATED_TAIL));
    assert_eq!(acq.counter("drop_malformed"), Some(0));
    p.stop();
}

#[test]
fn spif_events_without_timestamps_never_join_a_timed_stream() {
    // One datagram of AEStream's untimed output in the middle of its timed output: its
    // arrival times (wall clock, ~1.7·10^15 µs) would otherwise flood the framer.
    let _turn = BURST.lock().unwrap_or_else(|e| e.into_inner());
    let p = start();
    let mut datagrams = capture("dv-test-data.with-timestamps.udp");
    let untimed = capture("dv-test-data.no-timestamps.udp").swap_remove(0);
    let mixed = untimed.len() as u64 / 4;
    datagrams.insert(1000, untimed);
    let (live, acq) = burst_timed(&p, datagrams);
    assert_eq!(acq.counter("drop_mixed_time_base"), Some(mixed));
    assert_eq!(acq.counter("events_receive_timed"), Some(0));
    assert_eq!(acq.counter("events"), Some(EVENTS + AESTREAM_REPEATED_TAIL));
    assert_same_frames_but_last(&live);
    p.stop();
}
