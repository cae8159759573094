//! ROS 2 event packets in: `evgest-acquire --format ros2` subscribed, over Zenoh as
//! rmw_zenoh carries them, to `event_camera_msgs/msg/EventPacket` messages made by tools no
//! one here wrote: payloads by faery (EVT 3.0) or numpy (mono, libcaer), each message
//! serialised by rosbags' CDR serialiser and put by eclipse-zenoh. Every event arrives
//! identical, in each encoding; a lost message is counted; rosbags' type hash is evgest's.

use evgest_pipeline::ipc;
use evgest_ros2::types::EVENT_PACKET;
use evgest_tests::*;
use evgest_wire::Event;
use std::process::Command;
use std::time::{Duration, Instant};

fn tool(python: &std::path::Path, args: &[&str]) -> std::process::Child {
    Command::new(python)
        .arg(repo().join("tests/tools/ros2_events.py"))
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

/// What acquire published, its stats, and what the publishing tool said.
struct Received {
    events: Vec<ImageEvent>,
    stats: Vec<evgest_wire::StageStats>,
    said: String,
}

/// acquire subscribed to the topic through the test's Zenoh peer; the events it publishes
/// and its stats while `publish` runs.
fn receive(
    python: &std::path::Path,
    encoding: &str,
    gap_at: Option<usize>,
    want: usize,
) -> Received {
    let prefix = unique_prefix("ros2-in");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let acquire = Stage::start(
        "evgest-acquire",
        &[
            "--format",
            "ros2",
            "--zenoh-connect",
            &endpoint,
            "--ipc-prefix",
            &prefix,
            "--stats-interval-ms",
            "100",
        ],
    );
    let names = ipc::Names::new(&prefix);
    let node = ipc::node("evgest-test-ros2-in").unwrap();
    let events = ipc::events_receiver(&node, &names).unwrap();
    let stats = ipc::stats_receiver(&node, &names).unwrap();
    let gap = gap_at.map(|g| g.to_string());
    let mut args = vec![
        "publish",
        endpoint.as_str(),
        recording("pick").to_str().unwrap().to_string().leak(),
        encoding,
        "/event_camera/events",
    ];
    if let Some(g) = &gap {
        args.push(g);
    }
    let publisher = tool(python, &args);
    let (mut got, mut st) = (Vec::new(), Vec::new());
    let deadline = Instant::now() + Duration::from_secs(45);
    while got.len() < want && Instant::now() < deadline {
        while let Some(s) = events.subscriber.receive().unwrap() {
            let h = s.user_header();
            assert_eq!(
                (h.sensor_width, h.sensor_height),
                (240, 180),
                "from the packets"
            );
            got.extend(s.payload().iter().map(|e: &Event| (e.t, e.x, e.y, e.on)));
        }
        while let Some(s) = stats.subscriber.receive().unwrap() {
            st.push(*s.payload());
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let out = publisher.wait_with_output().unwrap();
    // The last stats after everything arrived.
    std::thread::sleep(Duration::from_millis(300));
    while let Some(s) = stats.subscriber.receive().unwrap() {
        st.push(*s.payload());
    }
    acquire.stop();
    Received {
        events: got,
        stats: st,
        said: output_text(&out),
    }
}

#[test]
fn every_encoding_brings_every_event() {
    let Some(python) = events_python("eclipse-zenoh, rosbags and faery") else {
        return;
    };
    let want = image_events("pick");
    for encoding in ["evt3", "mono", "libcaer"] {
        let Received {
            events: got,
            stats,
            said,
        } = receive(&python, encoding, None, want.len());
        assert!(said.starts_with("sent "), "{encoding}: {said}");
        assert_eq!(got.len(), want.len(), "{encoding}: events ({said})");
        assert!(
            got == want,
            "{encoding}: the events differ from the recording's"
        );
        for counter in ["drop_udp_lost", "drop_malformed", "drop_outside_sensor"] {
            assert_eq!(
                latest_counter(&stats, 1, counter),
                0,
                "{encoding}: {counter}"
            );
        }
    }
}

#[test]
fn a_lost_message_is_counted_and_the_rest_arrive() {
    let Some(python) = events_python("eclipse-zenoh, rosbags and faery") else {
        return;
    };
    let all = image_events("pick");
    // mono packets of 1000: packet 5 (events 5000..6000) is never sent.
    let want: Vec<_> = all[..5000].iter().chain(&all[6000..]).copied().collect();
    let Received {
        events: got,
        stats,
        said,
    } = receive(&python, "mono", Some(5), want.len());
    assert!(said.contains(&format!("{} events", want.len())), "{said}");
    assert!(got == want, "the events around the lost message");
    assert_eq!(latest_counter(&stats, 1, "drop_udp_lost"), 1);
}

#[test]
fn rosbags_computes_evgests_type_hash() {
    let Some(python) = events_python("eclipse-zenoh, rosbags and faery") else {
        return;
    };
    let out = tool(&python, &["hash"]).wait_with_output().unwrap();
    assert_eq!(output_text(&out).trim(), EVENT_PACKET.hash());
}

/// ROS 2 event packets out: `evgest-bridge --ros2 --ros2-events` publishes a jAER camera's
/// events on `events` as evt3 EventPackets; a subscriber of eclipse-zenoh and rosbags reads
/// them and the `evt3` package decodes every event of the replayed recording.
#[test]
fn the_bridge_publishes_a_jaer_cameras_events_as_evt3_packets() {
    let Some(python) = events_python("eclipse-zenoh, rosbags and evt3") else {
        return;
    };
    let listen = format!("tcp/127.0.0.1:{}", free_port());
    let front = Front::start("ros2-out", &[], &[]);
    let ipc = ["--ipc-prefix", front.prefix.as_str()];
    let bridge = Stage::start(
        "evgest-bridge",
        &[&["--listen", &listen, "--ros2", "--ros2-events"][..], &ipc].concat(),
    );
    assert!(
        bridge
            .log()
            .contains("events (event_camera_msgs/msg/EventPacket, evt3)")
    );
    let dir = temp_dir("ros2-out");
    let out = dir.join("got.npy");
    let subscriber = tool(
        &python,
        &[
            "subscribe",
            &listen,
            "/evgest/cell1/events",
            "6",
            out.to_str().unwrap(),
        ],
    );
    std::thread::sleep(Duration::from_millis(1500));
    replay(&front.to, "1", &["pick"]);
    let said = output_text(&subscriber.wait_with_output().unwrap());
    assert!(said.contains("240x180, encoding evt3"), "{said}");
    let got: ndarray::Array2<i64> = ndarray_npy::read_npy(&out).unwrap();
    let want = image_events("pick");
    assert_eq!(got.shape()[1], want.len(), "{said}");
    // The evt3 package's times count from the stream's first time high: compare from there.
    let (t0, w0) = (got[[2, 0]], want[0].0);
    for (i, w) in want.iter().enumerate() {
        let g = got.column(i);
        assert_eq!(
            (g[2] - t0, g[0] as u16, g[1] as u16, g[3] as u8),
            (w.0 - w0, w.1, w.2, w.3),
            "event {i}"
        );
    }
    bridge.stop();
    front.stop();
    std::fs::remove_dir_all(dir).unwrap();
}
