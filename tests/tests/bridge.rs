//! The robot-facing bridge: acquire → framer → classifier (default model) → evgest-bridge →
//! Zenoh over TCP on loopback → the `robot_subscriber` example in another process, on a
//! real recording. Every payload must match its JSON Schema (`crates/robot/schema/`).

use evgest_tests::*;
use evgest_wire::StageId;
use serde_json::Value;
use std::collections::HashMap;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use evgest_robot::schema_check;

/// The example's path relative to the binaries (`cargo test` builds examples).
const SUBSCRIBER: &str = "examples/robot_subscriber";

/// The subscriber's stdout lines, parsed: (key, payload, received_ns).
fn samples(sub: &Stage) -> Vec<(String, Value, u64)> {
    sub.stdout_lines()
        .iter()
        .map(|l| {
            let v: Value = serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}"));
            (
                v["key"].as_str().unwrap().to_string(),
                v["payload"].clone(),
                v["received_ns"].as_u64().unwrap(),
            )
        })
        .collect()
}

fn count(s: &[(String, Value, u64)], key: &str) -> usize {
    s.iter().filter(|(k, _, _)| k == key).count()
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    assert!(!v.is_empty(), "no samples for a percentile");
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// The last stats sample of each bridge (by instance = cell) under `prefix`.
fn bridge_stats(
    prefix: &str,
    until: impl Fn(&HashMap<String, evgest_wire::StageStats>) -> bool,
) -> HashMap<String, evgest_wire::StageStats> {
    let r = collect(prefix, |r| until(&latest(&r.stats)));
    latest(&r.stats)
}

fn latest(stats: &[evgest_wire::StageStats]) -> HashMap<String, evgest_wire::StageStats> {
    stats
        .iter()
        .filter(|s| s.stage == StageId::BRIDGE)
        .map(|s| (s.instance.as_str().to_string(), *s))
        .collect()
}

#[test]
fn classifications_reach_a_zenoh_subscriber_in_another_process() {
    let prefix = unique_prefix("bridge");
    let udp = format!("127.0.0.1:{}", free_port());
    let (port_raw, port_plan) = (free_port(), free_port());
    let dir = temp_dir("bridge");
    let config = dir.join("evgest.toml");
    std::fs::write(
        &config,
        // Tuned for stride 1, while the classifier runs at its model's stride 2: validated
        // all the same, said once and counted.
        "[validation]\nsmoothing = 3\nmin_confidence = 0.6\nmin_dwell_ms = 200\nstride = 1\n\n\
         [plan]\nname = \"bracket\"\nsteps = [\"pick\", \"place\", \"screw\"]\ncyclic = true\n",
    )
    .unwrap();
    let ipc = ["--ipc-prefix", prefix.as_str()];
    let acquire = Stage::start(
        "evgest-acquire",
        &[&["--bind", udp.as_str()][..], &ipc].concat(),
    );
    let framer = Stage::start("evgest-framer", &ipc);
    let classifier = Stage::start("evgest-classifier", &ipc);
    // Two cells on one pipeline: the raw stream only, and validation with a plan.
    let listen_raw = format!("tcp/127.0.0.1:{port_raw}");
    let listen_plan = format!("tcp/127.0.0.1:{port_plan}");
    let raw = Stage::start(
        "evgest-bridge",
        &[
            &[
                "--cell",
                "cell-raw",
                "--listen",
                &listen_raw,
                "--status-interval-ms",
                "300",
            ][..],
            &ipc,
        ]
        .concat(),
    );
    let config_arg = config.display().to_string();
    let plan = Stage::start(
        "evgest-bridge",
        &[
            &[
                "--cell",
                "cell-plan",
                "--listen",
                &listen_plan,
                "--config",
                &config_arg,
            ][..],
            &["--status-interval-ms", "300"],
            &ipc,
        ]
        .concat(),
    );
    assert!(raw.log().contains("action off, next off"), "{}", raw.log());
    assert!(plan.log().contains("action on, next on"), "{}", plan.log());
    // A controller that subscribes to every cell, connected to both bridges.
    let sub = Stage::start(
        SUBSCRIBER,
        &[
            "--connect",
            &listen_raw,
            "--connect",
            &listen_plan,
            "--key",
            "evgest/**",
        ],
    );

    let t0 = Instant::now();
    replay(&udp, "1", &["idle", "pick", "place", "screw"]);
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let s = samples(&sub);
        let enough = count(&s, "evgest/cell-raw/classification") >= 30
            && count(&s, "evgest/cell-plan/next") >= 30
            && count(&s, "evgest/cell-raw/status") >= 3;
        if enough {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "too few samples after {:?}: {:?}\nbridge:\n{}\nsubscriber:\n{}",
            t0.elapsed(),
            s.iter()
                .map(|x| &x.0)
                .collect::<std::collections::BTreeSet<_>>(),
            raw.log(),
            sub.log()
        );
        std::thread::sleep(Duration::from_millis(50));
    }

    // Every sample: a known key, a payload that matches its schema, the right cell.
    let schemas = repo().join("crates/robot/schema");
    let classes = ["idle", "pick", "place", "screw"];
    let s = samples(&sub);
    let mut last_seq: HashMap<(String, String), u64> = HashMap::new();
    let mut labels: HashMap<String, usize> = HashMap::new();
    let mut latency_ms = Vec::new();
    let mut hop_ms = Vec::new();
    let mut actions: Vec<String> = Vec::new();
    let mut expected: Vec<String> = Vec::new();
    let mut other_stride_in_status = 0;
    for (key, payload, received_ns) in &s {
        let parts: Vec<&str> = key.split('/').collect();
        assert_eq!(parts.len(), 3, "{key}");
        let (cell, kind) = (parts[1], parts[2]);
        assert!(["cell-raw", "cell-plan"].contains(&cell), "{key}");
        let schema = schema_check::load(&schemas, kind);
        let errors = schema_check::check(&schema, payload, true);
        assert!(errors.is_empty(), "{key}: {errors:#?}\n{payload:#}");
        assert_eq!(payload["cell"], cell, "{key}");
        assert_eq!(payload["schema"], format!("evgest-{kind}/1"));
        match kind {
            "classification" => {
                let label = payload["label"].as_str().unwrap();
                assert!(classes.contains(&label), "{label}");
                let names: Vec<&str> = payload["classes"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|c| c.as_str().unwrap())
                    .collect();
                assert_eq!(names, classes);
                let probs = payload["probabilities"].as_object().unwrap();
                assert_eq!(probs.len(), 4);
                let sum: f64 = probs.values().map(|p| p.as_f64().unwrap()).sum();
                assert!((sum - 1.0).abs() < 1e-3, "probabilities sum to {sum}");
                assert_eq!(payload["model"], "evgest-default");
                assert_eq!(payload["window"]["stride"], 2, "the model's stride");
                let seq = payload["seq"].as_u64().unwrap();
                let k = (
                    cell.to_string(),
                    payload["model"].as_str().unwrap().to_string(),
                );
                if let Some(prev) = last_seq.insert(k, seq) {
                    assert!(seq > prev, "{cell}: seq {seq} after {prev}");
                }
                if cell == "cell-raw" {
                    *labels.entry(label.to_string()).or_default() += 1;
                    let produced = payload["produced_ns"].as_u64().unwrap();
                    let published = payload["published_ns"].as_u64().unwrap();
                    latency_ms.push(received_ns.saturating_sub(produced) as f64 / 1e6);
                    hop_ms.push(received_ns.saturating_sub(published) as f64 / 1e6);
                }
            }
            "action" => {
                assert_eq!(cell, "cell-plan", "the raw bridge publishes no actions");
                let a = payload["action"].as_str().unwrap();
                assert!(classes.contains(&a) || a == "uncertain", "{a}");
                assert_eq!(payload["uncertain"], a == "uncertain");
                actions.push(a.to_string());
            }
            "next" => {
                assert_eq!(cell, "cell-plan", "the raw bridge has no plan");
                assert_eq!(payload["plan"], "bracket");
                if let Some(e) = payload["expected"].as_str() {
                    expected.push(e.to_string());
                }
            }
            "status" => {
                assert_eq!(payload["drops"]["zenoh_put"], 0, "{payload}");
                assert_eq!(payload["drops"]["ipc_gaps"], 0, "{payload}");
                assert_eq!(payload["action_enabled"], cell == "cell-plan");
                // Only a validating cell tells how it validated; the plan cell's config is
                // tuned for another stride than the classifier's.
                let v = &payload["validation"];
                if cell == "cell-plan" {
                    assert_eq!(v["not_validated_other_model"], 0, "{payload}");
                    let n = v["validated_at_other_stride"].as_u64().unwrap();
                    assert!(n <= payload["received"].as_u64().unwrap(), "{payload}");
                    other_stride_in_status = other_stride_in_status.max(n);
                } else {
                    assert!(v.is_null(), "{payload}");
                }
            }
            other => panic!("unexpected key kind {other}"),
        }
    }
    // The four recordings give more than one label; the plan cell validated some actions.
    assert!(labels.len() >= 2, "labels {labels:?}");
    assert!(
        actions.iter().any(|a| a != "uncertain"),
        "no validated action in {actions:?}"
    );
    assert!(
        expected
            .iter()
            .all(|e| ["pick", "place", "screw"].contains(&e.as_str()))
    );
    assert!(
        other_stride_in_status > 0,
        "the plan cell's status tells of classifications at another stride"
    );
    let n = latency_ms.len();
    let (lat50, lat_max) = (
        percentile(&mut latency_ms, 0.5),
        percentile(&mut latency_ms, 1.0),
    );
    let (hop50, hop_max) = (percentile(&mut hop_ms, 0.5), percentile(&mut hop_ms, 1.0));
    eprintln!(
        "bridge: {n} classifications on cell-raw, labels {labels:?}; classifier publish → \
         subscriber receipt p50 {lat50:.2} ms, max {lat_max:.2} ms; bridge put → receipt p50 \
         {hop50:.2} ms, max {hop_max:.2} ms"
    );
    assert!(lat50 < 100.0, "p50 latency {lat50} ms");

    // The bridges' stats on the stats service: zero drops, everything published.
    let stats = bridge_stats(&prefix, |m| m.len() == 2);
    assert_eq!(stats.len(), 2, "stats of both bridges: {:?}", stats.keys());
    for (cell, st) in &stats {
        for c in st.counters() {
            if evgest_pipeline::stats::is_drop(c.name.as_str()) {
                assert_eq!(c.value, 0, "{cell}: {} = {}", c.name.as_str(), c.value);
            }
        }
        assert!(st.counter("classifications").unwrap() > 0, "{cell}");
        assert!(
            st.counter("published_classification").unwrap() > 0,
            "{cell}"
        );
    }
    assert!(stats["cell-plan"].counter("published_next").unwrap() > 0);
    assert_eq!(stats["cell-raw"].counter("published_action"), Some(0));
    // Every classification the plan cell validated was at the stride it was not tuned for.
    assert_eq!(
        stats["cell-plan"].counter("validated_at_other_stride"),
        stats["cell-plan"].counter("published_action")
    );
    assert_eq!(
        stats["cell-raw"].counter("validated_at_other_stride"),
        Some(0)
    );
    assert_eq!(
        stats["cell-plan"].counter("not_validated_other_model"),
        Some(0)
    );
    let warned = plan.log().matches("tuned for classifier stride 1").count();
    assert_eq!(warned, 1, "said once:\n{}", plan.log());

    // Nobody listens any more: the bridges go on publishing (into the void) without error.
    let before = stats["cell-raw"].counter("classifications").unwrap();
    sub.kill9();
    let stats = bridge_stats(&prefix, |m| {
        m.get("cell-raw")
            .is_some_and(|s| s.counter("classifications").unwrap() >= before + 5)
    });
    let (mut raw, mut plan) = (raw, plan);
    assert!(raw.alive() && plan.alive(), "a bridge died:\n{}", raw.log());
    let st = &stats["cell-raw"];
    assert!(st.counter("classifications").unwrap() >= before + 5);
    assert_eq!(st.counter("drop_zenoh_put"), Some(0));

    plan.stop();
    raw.stop();
    classifier.stop();
    framer.stop();
    acquire.stop();
    let _ = std::fs::remove_dir_all(dir);
}

/// Runs the bridge with `args`; it must exit non-zero within 20 s. Returns its stderr.
fn refused(args: &[&str]) -> String {
    let mut child = Command::new(bin("evgest-bridge"))
        .args(args)
        .current_dir(repo())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("evgest-bridge {args:?} did not fail within 20 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(status.code(), Some(2), "{args:?}: {status}\n{err}");
    assert!(err.contains("evgest-bridge: error:"), "{err}");
    err
}

#[test]
fn bad_cells_endpoints_and_configs_fail_at_start_with_the_reason() {
    let prefix = unique_prefix("bridge-bad");
    let ipc = ["--ipc-prefix", prefix.as_str()];
    let with = |extra: &[&str]| refused(&[extra, &ipc].concat());
    assert!(with(&["--cell", "a/b"]).contains("--cell 'a/b' contains '/'"));
    assert!(with(&["--cell", "cell*"]).contains("Zenoh reserves"));
    assert!(with(&["--key-prefix", "evgest/"]).contains("--key-prefix"));
    assert!(
        with(&["--listen", "127.0.0.1:7447"])
            .contains("--listen '127.0.0.1:7447': not a Zenoh endpoint")
    );
    assert!(with(&["--listen", "udp/127.0.0.1:7447"]).contains("protocol 'udp' is not built"));
    assert!(with(&["--connect", "tcp/127.0.0.1:x"]).contains("--connect"));
    assert!(with(&["--mode", "client"]).contains("--mode client needs a router"));
    assert!(with(&["--config", "/nonexistent/evgest.toml"]).contains("cannot read the cell file"));
    assert!(with(&["--plan", "deploy/systemd/evgest@.target"]).contains("plan"));
    // A port another process holds: Zenoh cannot listen, the bridge says so and exits.
    let held = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let listen = format!("tcp/{}", held.local_addr().unwrap());
    let err = with(&["--listen", &listen]);
    assert!(err.contains("opening the Zenoh session"), "{err}");
    // A non-loopback listener that lets anyone in is refused, saying what to set; with
    // --allow-plain-network (an isolated lab network) it starts, with a warning.
    let port = free_port();
    let all = format!("tcp/0.0.0.0:{port}");
    let err = with(&["--listen", &all]);
    assert!(
        err.contains("beyond loopback anyone who reaches the port")
            && err.contains("--zenoh-users"),
        "{err}"
    );
    let bridge = Stage::start(
        "evgest-bridge",
        &[
            &["--listen", all.as_str(), "--allow-plain-network"][..],
            &ipc,
        ]
        .concat(),
    );
    assert!(
        bridge.log().contains("warning: listening on tcp/0.0.0.0:"),
        "{}",
        bridge.log()
    );
    bridge.stop();
}
