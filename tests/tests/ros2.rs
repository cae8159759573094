//! ROS 2 over rmw_zenoh, checked by code no one here wrote: `evgest-bridge --ros2` on a real
//! recording, read by `tests/ros2-listener` (a subscriber made with hiroz, the rmw_zenoh
//! authors' pure-Rust ROS 2 stack). The listener must find the topics in the ROS graph built
//! from the liveliness tokens, subscribe with its own keys (type hashes included), decode the
//! CDR into `vision_msgs/msg/Classification` and `std_msgs/msg/String`, and read the
//! attachments; its values must equal the bridge's JSON samples of the same classifications.
//! Then the ROS subscriber disconnects: the JSON consumer loses nothing and the bridge
//! counts the lost subscriber.

use evgest_tests::*;
use evgest_wire::StageId;
use serde_json::Value;
use std::collections::HashMap;
use std::time::{Duration, Instant};

const LISTENER: &str = "evgest-ros2-listener";
const BUILD_LISTENER: &str = "cargo build --release --manifest-path tests/ros2-listener/Cargo.toml";

fn listener_built() -> bool {
    let exe = std::env::current_exe().unwrap();
    exe.parent()
        .unwrap()
        .parent()
        .unwrap()
        .join(LISTENER)
        .exists()
}

#[test]
fn a_hiroz_subscriber_discovers_and_decodes_the_bridges_ros2_topics() {
    if !listener_built() {
        return skip_or_fail_without(LISTENER, BUILD_LISTENER);
    }
    let listen = format!("tcp/127.0.0.1:{}", free_port());
    let front = Front::start("ros2", &[], &[]);
    let ipc = ["--ipc-prefix", front.prefix.as_str()];
    let _classifier = Stage::start("evgest-classifier", &ipc);
    let bridge = Stage::start(
        "evgest-bridge",
        &[
            &["--listen", &listen, "--validate", "--ros2"][..],
            &["--status-interval-ms", "200"],
            &ipc,
        ]
        .concat(),
    );
    assert!(
        bridge
            .log()
            .contains("ROS 2 domain 0 node /evgest/cell1/evgest_bridge"),
        "{}",
        bridge.log()
    );
    let json = Stage::start(
        "examples/robot_subscriber",
        &["--connect", &listen, "--key", "evgest/cell1/classification"],
    );
    let ros = Stage::start(
        LISTENER,
        &["--connect", &listen, "--count", "40", "--timeout-s", "60"],
    );

    // The graph, as hiroz reads it from the liveliness tokens: the listener's first stdout
    // line, printed after its ready line (so it may reach the test a little later).
    let deadline = Instant::now() + Duration::from_secs(10);
    while ros.json_lines().is_empty() {
        assert!(
            Instant::now() < deadline,
            "no graph line from the listener:\n{}",
            ros.log()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let first = ros.json_lines().swap_remove(0);
    let graph = &first["graph"];
    let topics: HashMap<String, String> = graph["topics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| (t[0].as_str().unwrap().into(), t[1].as_str().unwrap().into()))
        .collect();
    assert_eq!(
        topics["/evgest/cell1/classification"], "vision_msgs::msg::dds_::Classification_",
        "{graph}"
    );
    for t in ["action", "next", "status"] {
        assert_eq!(
            topics[&format!("/evgest/cell1/{t}")],
            "std_msgs::msg::dds_::String_",
            "{graph}"
        );
    }
    let publishers = graph["publishers"].as_array().unwrap();
    assert_eq!(publishers.len(), 4, "{graph}");
    for p in publishers {
        assert_eq!(p["node"], "/evgest/cell1/evgest_bridge", "{p}");
        assert!(p["hash"].as_str().unwrap().starts_with("RIHS01_"), "{p}");
        assert!(p["qos"].as_str().unwrap().contains("Reliable"), "{p}");
    }
    assert!(
        graph["nodes"].to_string().contains("evgest_bridge"),
        "{graph}"
    );

    replay(&front.to, "1", &["pick", "screw"]);
    let ros_lines = ros.wait_for_topic(
        "/evgest/cell1/classification",
        40,
        Duration::from_secs(60),
        || format!("bridge:\n{}", bridge.log()),
    );

    // Every JSON classification by its sequence number: the bridge's ROS publisher numbers
    // its samples from 1, the classifier from 0, and the bridge publishes each on both.
    let by_seq: HashMap<i64, Value> = json
        .stdout_lines()
        .iter()
        .map(|l| serde_json::from_str::<Value>(l).unwrap()["payload"].clone())
        .map(|p| (p["seq"].as_i64().unwrap() + 1, p))
        .collect();
    let mut seqs: HashMap<String, Vec<i64>> = HashMap::new();
    let mut gids: HashMap<String, String> = HashMap::new();
    let (mut matched, mut actions, mut latency_ms) = (0, 0, Vec::new());
    for l in ros_lines.iter().skip(1) {
        let topic = l["topic"].as_str().unwrap().to_string();
        let a = &l["attachment"];
        assert!(a.is_object(), "hiroz could not read the attachment: {l}");
        seqs.entry(topic.clone())
            .or_default()
            .push(a["sequence_number"].as_i64().unwrap());
        let gid = a["gid"].as_str().unwrap().to_string();
        assert_eq!(gids.entry(topic.clone()).or_insert(gid.clone()), &gid);
        let msg = &l["msg"];
        assert!(msg.get("decode_error").is_none(), "{l}");
        match topic.rsplit('/').next().unwrap() {
            "classification" => {
                assert_eq!(msg["header"]["frame_id"], "event_camera");
                let stamp = msg["header"]["stamp"]["sec"].as_u64().unwrap() * 1_000_000_000
                    + msg["header"]["stamp"]["nanosec"].as_u64().unwrap();
                let results = msg["results"].as_array().unwrap();
                let ids: Vec<&str> = results
                    .iter()
                    .map(|r| r["class_id"].as_str().unwrap())
                    .collect();
                assert_eq!(ids, ["idle", "pick", "place", "screw"], "{l}");
                if let Some(p) = by_seq.get(&a["sequence_number"].as_i64().unwrap()) {
                    matched += 1;
                    // The stamp: when the window's newest events arrived (wall clock).
                    let end = p["produced_ns"].as_u64().unwrap()
                        - p["latency_us"].as_u64().unwrap() * 1000;
                    assert_eq!(stamp, end, "{l}\n{p}");
                    for r in results {
                        let id = r["class_id"].as_str().unwrap();
                        let want = p["probabilities"][id].as_f64().unwrap() as f32;
                        assert_eq!(r["score"].as_f64().unwrap() as f32, want, "{id}: {l}\n{p}");
                    }
                    let received = l["received_ns"].as_u64().unwrap();
                    latency_ms.push(
                        received.saturating_sub(p["produced_ns"].as_u64().unwrap()) as f64 / 1e6,
                    );
                }
            }
            kind @ ("action" | "next" | "status") => {
                let data: Value = serde_json::from_str(msg["data"].as_str().unwrap())
                    .unwrap_or_else(|e| panic!("{kind}: {e}: {l}"));
                assert_eq!(data["schema"], format!("evgest-{kind}/1"), "{l}");
                actions += (kind == "action") as usize;
            }
            other => panic!("unexpected topic {other}"),
        }
    }
    assert!(
        matched >= 30,
        "{matched} of the ROS classifications matched a JSON one"
    );
    assert!(actions > 0, "no action on the ROS topic");
    for (topic, s) in &seqs {
        assert!(s.windows(2).all(|w| w[1] > w[0]), "{topic}: {s:?}");
    }
    let distinct: std::collections::HashSet<_> = gids.values().collect();
    assert_eq!(
        distinct.len(),
        gids.len(),
        "one GID per publisher: {gids:?}"
    );
    latency_ms.sort_by(f64::total_cmp);
    eprintln!(
        "ros2: {matched} classifications matched; classifier publish → hiroz receipt p50 {:.2} ms, max {:.2} ms",
        latency_ms[latency_ms.len() / 2],
        latency_ms[latency_ms.len() - 1]
    );

    // The ROS subscriber disconnects; the JSON consumer keeps getting every classification.
    ros.kill9();
    let before = json.stdout_lines().len();
    replay(&front.to, "4", &["place"]);
    let stats = collect(&front.prefix, |r| {
        latest_counter(&r.stats, StageId::BRIDGE.0, "ros2_subscribers_lost") > 0
    });
    let latest = latest_stats(&stats.stats, StageId::BRIDGE.0).unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while json.stdout_lines().len() < before + 10 {
        assert!(
            Instant::now() < deadline,
            "the JSON consumer stopped getting samples"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    for c in latest.counters() {
        if evgest_pipeline::stats::is_drop(c.name.as_str()) {
            assert_eq!(c.value, 0, "{} = {}", c.name.as_str(), c.value);
        }
    }
    assert!(latest.counter("published_ros2").unwrap() > 40);
}

/// `tests/tools/ros2_router.py gid` on `router` in a thread: the classification topic's
/// publisher token as eclipse-zenoh finds it in the graph, its XXH3-128 by the PyPI
/// `xxhash` package and the GID in one of its samples' attachments, as one JSON object.
fn classification_gid(
    python: &std::path::Path,
    router: &str,
    extra: Vec<String>,
) -> std::thread::JoinHandle<Value> {
    let (python, router) = (python.to_path_buf(), router.to_string());
    std::thread::spawn(move || {
        let out = std::process::Command::new(&python)
            .arg(repo().join("tests/tools/ros2_router.py"))
            .args(["gid", &router, "/evgest/cell1/classification", "40"])
            .args(&extra)
            .output()
            .unwrap();
        let said = output_text(&out);
        said.lines()
            .find_map(|l| serde_json::from_str(l).ok())
            .unwrap_or_else(|| panic!("{said}"))
    })
}

/// The bridge beside ROS 2's router: with `--ros2` it is a client of the router (started
/// after it here, as a user may), binding no port; the hiroz subscriber and the JSON robot
/// example both reach it through the router; and the GID in its samples' attachments is
/// rmw_zenoh's, the XXH3-128 of its liveliness token, as computed by the PyPI `xxhash`
/// package from the token eclipse-zenoh finds in the graph.
#[test]
fn the_bridge_is_a_client_of_the_ros_router_and_its_gids_are_rmw_zenohs() {
    if !listener_built() {
        return skip_or_fail_without(LISTENER, BUILD_LISTENER);
    }
    let Some(python) = events_python("eclipse-zenoh and xxhash") else {
        return;
    };
    let router = format!("tcp/127.0.0.1:{}", free_port());
    let front = Front::start("ros2-router", &[], &[]);
    let ipc = ["--ipc-prefix", front.prefix.as_str()];
    let _classifier = Stage::start("evgest-classifier", &ipc);
    let bridge = Stage::start(
        "evgest-bridge",
        &[
            &["--ros2", "--connect", &router][..],
            &["--status-interval-ms", "200"],
            &ipc,
        ]
        .concat(),
    );
    let log = bridge.log();
    assert!(
        log.contains(&format!("no Zenoh router at {router} yet")),
        "{log}"
    );
    let tool = |args: &[&str]| {
        Stage::start_tool(
            python.to_str().unwrap(),
            &[
                &[repo().join("tests/tools/ros2_router.py").to_str().unwrap()][..],
                args,
            ]
            .concat(),
        )
    };
    let _router = tool(&["router", &router]);
    let deadline = Instant::now() + Duration::from_secs(15);
    while !bridge.log().contains("connected to the Zenoh router") {
        assert!(Instant::now() < deadline, "{}", bridge.log());
        std::thread::sleep(Duration::from_millis(50));
    }
    let deadline = Instant::now() + Duration::from_secs(5);
    while !bridge.log().contains("client mode, listen [], connect [") {
        assert!(Instant::now() < deadline, "binds no port: {}", bridge.log());
        std::thread::sleep(Duration::from_millis(50));
    }
    let json = Stage::start(
        "examples/robot_subscriber",
        &["--connect", &router, "--key", "evgest/cell1/classification"],
    );
    let ros = Stage::start(
        LISTENER,
        &["--connect", &router, "--count", "10", "--timeout-s", "60"],
    );
    let gid = classification_gid(&python, &router, vec![]);
    std::thread::sleep(Duration::from_secs(2));
    replay(&front.to, "1", &["pick", "screw"]);
    ros.wait_for_topic(
        "/evgest/cell1/classification",
        10,
        Duration::from_secs(60),
        || format!("bridge:\n{}", bridge.log()),
    );
    let line = gid.join().unwrap();
    assert_eq!(line["attachment_len"], 33, "{line}");
    assert_eq!(line["attachment_gid"], line["xxh3_gid"], "{line}");
    assert!(
        !json.stdout_lines().is_empty(),
        "the JSON keys reach the robot example through the router"
    );
}

/// The bridge inside a ROS 2 system secured as rmw_zenoh's `zenoh_security_tools` secures
/// it: a router that takes TLS with client certificates only (eclipse-zenoh, configured as
/// the tool configures `rmw_zenohd`); the bridge connects with its certificate of the
/// system's authority, and a ROS-side subscriber with its own certificate receives the
/// classification topic through the router, GID and all. Without a certificate the bridge
/// reaches no router.
#[test]
fn the_bridge_joins_a_tls_secured_ros_router() {
    let Some(python) = events_python("eclipse-zenoh and xxhash") else {
        return;
    };
    let dir = temp_dir("ros2-tls");
    let out = dir.join("certs").display().to_string();
    let said = run(
        "evgest",
        &[
            "certs", "--cell", "cell1", "--out", &out, "--robot", "router", "--robot", "ros-node",
        ],
    );
    assert!(said.contains("certificate authority"), "{said}");
    let c = |f: &str| dir.join("certs").join(f).display().to_string();
    let router = format!("tls/127.0.0.1:{}", free_port());
    let script = repo().join("tests/tools/ros2_router.py");
    let _router = Stage::start_tool(
        python.to_str().unwrap(),
        &[
            script.to_str().unwrap(),
            "router",
            &router,
            "--ca",
            &c("ca.pem"),
            "--cert",
            &c("evgest-bridge-cell1.pem"),
            "--key",
            &c("evgest-bridge-cell1.key"),
        ],
    );
    let front = Front::start("ros2-tls", &[], &[]);
    let ipc = ["--ipc-prefix", front.prefix.as_str()];
    let _classifier = Stage::start("evgest-classifier", &ipc);
    let bridge = Stage::start(
        "evgest-bridge",
        &[
            &["--ros2", "--connect", &router][..],
            &["--tls-certificate", &c("robot-router.pem")],
            &["--tls-private-key", &c("robot-router.key")],
            &["--tls-root-ca", &c("ca.pem")],
            &ipc,
        ]
        .concat(),
    );
    let deadline = Instant::now() + Duration::from_secs(15);
    while !bridge.log().contains("client mode, listen [], connect [") {
        assert!(Instant::now() < deadline, "{}", bridge.log());
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(
        bridge.log().contains("TLS with client certificates"),
        "{}",
        bridge.log()
    );
    let tls = vec![
        "--ca".into(),
        c("ca.pem"),
        "--cert".into(),
        c("robot-ros-node.pem"),
        "--key".into(),
        c("robot-ros-node.key"),
    ];
    let gid = classification_gid(&python, &router, tls);
    std::thread::sleep(Duration::from_secs(2));
    replay(&front.to, "1", &["pick"]);
    let line = gid.join().unwrap();
    assert_eq!(line["attachment_gid"], line["xxh3_gid"], "{line}");
    bridge.stop();
    // Without its certificate the bridge reaches no router (and says it waits for one).
    let prefix = unique_prefix("ros2-tls-none");
    let bare = Stage::start(
        "evgest-bridge",
        &[
            "--ros2",
            "--connect",
            &router,
            "--tls-root-ca",
            &c("ca.pem"),
            "--ipc-prefix",
            &prefix,
        ],
    );
    std::thread::sleep(Duration::from_secs(2));
    let log = bare.log();
    assert!(
        log.contains("no Zenoh router at") && !log.contains("connected to the Zenoh router"),
        "{log}"
    );
    bare.stop();
    std::fs::remove_dir_all(&dir).ok();
}
