//! ROS 2 event packets in: `evgest-acquire --format ros2` subscribed, over Zenoh as
//! rmw_zenoh carries them, to `event_camera_msgs/msg/EventPacket` messages made by tools no
//! one here wrote: payloads by faery (EVT 3.0) or numpy (mono, libcaer), each message
//! serialised by rosbags' CDR serialiser and put by eclipse-zenoh. Every event arrives
//! identical, in each encoding; a lost message is counted; rosbags' type hash is evgest's.

use evgest_formats::recording::Recording;
use evgest_formats::sensor::Sensor;
use evgest_pipeline::ipc;
use evgest_pipeline::wire::Event;
use evgest_ros2::types::EVENT_PACKET;
use evgest_tests::*;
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

/// The recording's events in image coordinates, in packets of 1000 as the tool cuts them.
fn image_events(class: &str) -> Vec<(i64, u16, u16, u8)> {
    let rec = Recording::open(&recording(class), Sensor::DAVIS240C).unwrap();
    rec.events
        .iter()
        .map(|e| {
            let (x, y) = Sensor::DAVIS240C.to_image(e.raw_x, e.raw_y).unwrap();
            (e.t, x, y, e.on as u8)
        })
        .collect()
}

/// acquire subscribed to the topic through the test's Zenoh peer; the events it publishes
/// and its stats while `publish` runs.
fn receive(
    python: &std::path::Path,
    encoding: &str,
    gap_at: Option<usize>,
    want: usize,
) -> (
    Vec<(i64, u16, u16, u8)>,
    Vec<evgest_pipeline::wire::StageStats>,
    String,
) {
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
    (got, st, output_text(&out))
}

#[test]
fn every_encoding_brings_every_event() {
    let Some(python) = events_python("eclipse-zenoh, rosbags and faery") else {
        return;
    };
    let want = image_events("pick");
    for encoding in ["evt3", "mono", "libcaer"] {
        let (got, stats, said) = receive(&python, encoding, None, want.len());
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
    let (got, stats, said) = receive(&python, "mono", Some(5), want.len());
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
