//! Real recordings replayed over real UDP through acquire and framer give exactly the frames
//! of `evgest-framer offline`; hostile datagrams in the stream are counted and change nothing.

use evgest_tests::*;
use std::net::UdpSocket;
use std::time::Duration;

#[test]
fn replayed_frames_equal_offline_frames_bit_for_bit() {
    let prefix = unique_prefix("framing");
    let port = free_port().to_string();
    let acquire = Stage::start(
        "evgest-acquire",
        &[
            "--bind",
            &format!("127.0.0.1:{port}"),
            "--ipc-prefix",
            &prefix,
            "--stats-interval-ms",
            "200",
        ],
    );
    let framer = Stage::start(
        "evgest-framer",
        &["--ipc-prefix", &prefix, "--stats-interval-ms", "200"],
    );
    let (idle, pick) = (recording("idle"), recording("pick"));
    let offline = offline_frames(&[&idle, &pick], &[]);
    let n = offline.values.shape()[0];
    let replay = std::thread::spawn({
        let (idle, pick, port) = (idle.clone(), pick.clone(), port.clone());
        move || {
            run(
                "evgest-acquire",
                &[
                    "replay",
                    idle.to_str().unwrap(),
                    pick.to_str().unwrap(),
                    "--to",
                    &format!("127.0.0.1:{port}"),
                    "--speed",
                    "2",
                ],
            )
        }
    });
    // Frames beyond the recording prove the idle beat; wait for a few.
    let live = collect(&prefix, |r| r.headers.len() >= n + 3);
    replay.join().unwrap();
    assert_same_frames(&live, &offline, true);
    let acq = latest_stats(&live.stats, 1).expect("acquire stats");
    assert_eq!(acq.counter("drop_udp_lost"), Some(0));
    assert_eq!(acq.pid, acquire.pid());
    acquire.stop();
    framer.stop();
}

#[test]
fn hostile_datagrams_are_counted_and_change_no_frame() {
    let prefix = unique_prefix("hostile");
    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    let acquire = Stage::start(
        "evgest-acquire",
        &[
            "--bind",
            &addr,
            "--ipc-prefix",
            &prefix,
            "--stats-interval-ms",
            "100",
        ],
    );
    let framer = Stage::start("evgest-framer", &["--ipc-prefix", &prefix]);
    let idle = recording("idle");
    let offline = offline_frames(&[&idle], &[]);
    let n = offline.values.shape()[0];
    let replay = std::thread::spawn({
        let (idle, addr) = (idle.clone(), addr.clone());
        move || {
            run(
                "evgest-acquire",
                &[
                    "replay",
                    idle.to_str().unwrap(),
                    "--to",
                    &addr,
                    "--speed",
                    "2",
                ],
            )
        }
    });
    // Malformed datagrams while the replay streams: empty, too short for a header, and
    // not a whole number of events.
    let hostile = UdpSocket::bind("127.0.0.1:0").unwrap();
    std::thread::sleep(Duration::from_millis(300));
    for bad in [&[][..], &[0u8, 1][..], &[0, 0, 0, 9, 1, 2, 3][..]] {
        hostile.send_to(bad, &addr).unwrap();
        std::thread::sleep(Duration::from_millis(100));
    }
    let live = collect(&prefix, |r| {
        r.headers.len() >= n + 2
            && r.stats
                .iter()
                .any(|s| s.stage.0 == 1 && s.counter("drop_malformed") == Some(3))
    });
    replay.join().unwrap();
    assert_same_frames(&live, &offline, true);
    let acq = latest_stats(&live.stats, 1).unwrap();
    assert_eq!(
        acq.counter("drop_malformed"),
        Some(3),
        "every malformed datagram is counted"
    );
    acquire.stop();
    framer.stop();
}
