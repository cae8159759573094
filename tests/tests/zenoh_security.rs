//! The bridge on a factory network, tried with real clients: Python `eclipse-zenoh` 1.10.2
//! and 1.4.0 (what Jazzy's rmw_zenoh 0.2.5 vendors) as robot controllers and intruders,
//! certificates made by `evgest certs`. With the cell's client certificate a controller
//! receives every classification; without one, with one of another authority, or over plain
//! TCP to the TLS port, it connects to nothing; a client allowed in cannot make the robot
//! example subscriber see a forged action (and with access control off it can: the control
//! that shows the test would catch it); user/password admits the right password only. The
//! classification → controller delay over TLS and plain TCP is printed (same run).

use evgest_pipeline::ipc;
use evgest_robot::payload::fixture::classification;
use evgest_tests::*;
use serde_json::Value;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// The cell's certificates, and an intruder's from another authority.
struct Certs {
    ca: String,
    bridge: (String, String),
    robot: (String, String),
    intruder: (String, String),
}

fn certs(dir: &Path) -> Certs {
    let make = |cell: &str, robot: &str, out: &Path| {
        let out_s = out.display().to_string();
        let said = run(
            "evgest",
            &["certs", "--cell", cell, "--out", &out_s, "--robot", robot],
        );
        assert!(said.contains("certificate authority"), "{said}");
    };
    let (cell, other) = (dir.join("cell1"), dir.join("other"));
    make("cell1", "arm1", &cell);
    make("other", "intruder", &other);
    let p = |d: &Path, f: &str| d.join(f).display().to_string();
    Certs {
        ca: p(&cell, "ca.pem"),
        bridge: (
            p(&cell, "evgest-bridge-cell1.pem"),
            p(&cell, "evgest-bridge-cell1.key"),
        ),
        robot: (p(&cell, "robot-arm1.pem"), p(&cell, "robot-arm1.key")),
        intruder: (
            p(&other, "robot-intruder.pem"),
            p(&other, "robot-intruder.key"),
        ),
    }
}

/// Sends classifications to the bridges under `prefix` at 50 Hz until dropped.
struct Feed {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Feed {
    fn start(prefix: &str) -> Feed {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let (flag, prefix) = (stop.clone(), prefix.to_string());
        let thread = std::thread::spawn(move || {
            let node = ipc::node("evgest-test-feed").unwrap();
            let names = ipc::Names::new(&prefix);
            let out = ipc::classifications_sender(&node, &names).unwrap();
            let mut seq = 0;
            while !flag.load(std::sync::atomic::Ordering::Relaxed) {
                let mut c = classification(seq, (seq % 4) as usize, 0.9);
                c.produced_ns = evgest_wire::now_ns();
                out.send_value(c);
                seq += 1;
                std::thread::sleep(Duration::from_millis(20));
            }
        });
        Feed {
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for Feed {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        self.thread.take().map(|t| t.join());
    }
}

/// What a client said: connected or refused, and the samples it received.
struct Client {
    connected: bool,
    said: String,
    samples: Vec<Value>,
}

fn client(python: &Path, args: &[&str]) -> Client {
    let out = Command::new(python)
        .arg(repo().join("tests/tools/zenoh_client.py"))
        .args(args)
        .output()
        .unwrap();
    let said = output_text(&out);
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let samples = stdout
        .lines()
        .filter(|l| l.starts_with('{'))
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let connected = stdout.lines().next() == Some("connected");
    if !connected {
        assert_eq!(out.status.code(), Some(3), "{said}");
        assert!(said.contains("refused:"), "{said}");
    }
    Client {
        connected,
        said,
        samples,
    }
}

fn tls_opts<'a>(ca: &'a str, pair: &'a (String, String)) -> Vec<&'a str> {
    vec!["--ca", ca, "--cert", &pair.0, "--key", &pair.1]
}

fn bridge(prefix: &str, extra: &[&str]) -> Stage {
    Stage::start(
        "evgest-bridge",
        &[
            &["--cell", "cell1", "--ipc-prefix", prefix][..],
            &["--status-interval-ms", "200"],
            extra,
        ]
        .concat(),
    )
}

/// Delays from the classification's making to the controller, ms: p50, p99.
fn delays(samples: &[Value]) -> (f64, f64) {
    let mut d: Vec<f64> = samples
        .iter()
        .filter(|s| s["key"] == "evgest/cell1/classification")
        .map(|s| {
            let p: Value = serde_json::from_str(s["payload"].as_str().unwrap()).unwrap();
            (s["received_ns"].as_u64().unwrap() as f64 - p["produced_ns"].as_u64().unwrap() as f64)
                / 1e6
        })
        .collect();
    assert!(d.len() > 20, "{} classifications", d.len());
    d.sort_by(f64::total_cmp);
    let at = |q: f64| d[((d.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.99))
}

#[test]
fn tls_admits_the_cells_robots_only_and_no_one_speaks_for_the_bridge() {
    let Some(new) = events_python("eclipse-zenoh 1.10.2") else {
        return;
    };
    let Some(old) = zenoh_1_4_python("eclipse-zenoh 1.4.0") else {
        return;
    };
    let dir = temp_dir("zenoh-tls");
    let c = certs(&dir);
    let prefix = unique_prefix("zenoh-tls");
    let (tls_port, tcp_port) = (free_port(), free_port());
    let tls = format!("tls/127.0.0.1:{tls_port}");
    let tcp_on_tls_port = format!("tcp/127.0.0.1:{tls_port}");
    let tcp = format!("tcp/127.0.0.1:{tcp_port}");
    let b = bridge(
        &prefix,
        &[
            "--listen",
            &tls,
            "--listen",
            &tcp,
            "--tls-certificate",
            &c.bridge.0,
            "--tls-private-key",
            &c.bridge.1,
            "--tls-root-ca",
            &c.ca,
        ],
    );
    assert!(
        b.log()
            .contains("TLS with client certificates, access control"),
        "{}",
        b.log()
    );
    let _feed = Feed::start(&prefix);
    // The robot example, on the loopback plain-TCP listener, watching the action key.
    let robot = Stage::start(
        "examples/robot_subscriber",
        &["--connect", &tcp, "--key", "evgest/cell1/**"],
    );
    for (name, python) in [("1.10.2", &new), ("1.4.0", &old)] {
        let good = client(
            python,
            &[
                &["subscribe", &tls, "evgest/cell1/**", "3"][..],
                &tls_opts(&c.ca, &c.robot),
            ]
            .concat(),
        );
        assert!(good.connected, "{name}: {}", good.said);
        let classifications = good
            .samples
            .iter()
            .filter(|s| s["key"] == "evgest/cell1/classification")
            .count();
        assert!(
            classifications >= 100,
            "{name}: {classifications} classifications in 3 s at 50 Hz"
        );
        let seqs: Vec<u64> = good
            .samples
            .iter()
            .filter(|s| s["key"] == "evgest/cell1/classification")
            .map(|s| {
                let p: Value = serde_json::from_str(s["payload"].as_str().unwrap()).unwrap();
                p["seq"].as_u64().unwrap()
            })
            .collect();
        assert!(
            seqs.windows(2).all(|w| w[1] == w[0] + 1),
            "{name}: every classification, in order"
        );
        // No certificate, another authority's, plain TCP to the TLS port: nothing.
        let bare = client(
            python,
            &["subscribe", &tls, "evgest/**", "1", "--ca", &c.ca],
        );
        assert!(
            !bare.connected,
            "{name} without a certificate: {}",
            bare.said
        );
        let foreign = client(
            python,
            &[
                &["subscribe", &tls, "evgest/**", "1"][..],
                &tls_opts(&c.ca, &c.intruder),
            ]
            .concat(),
        );
        assert!(
            !foreign.connected,
            "{name} with another authority's: {}",
            foreign.said
        );
        let plain = client(python, &["subscribe", &tcp_on_tls_port, "evgest/**", "1"]);
        assert!(!plain.connected, "{name} over plain TCP: {}", plain.said);
        // Let in, it may not put: the robot example and a TLS subscriber see no forgery.
        let watcher = std::thread::spawn({
            let (python, tls, ca, robot) =
                (python.clone(), tls.clone(), c.ca.clone(), c.robot.clone());
            move || {
                client(
                    &python,
                    &[
                        &["subscribe", &tls, "evgest/cell1/action", "3"][..],
                        &tls_opts(&ca, &robot),
                    ]
                    .concat(),
                )
            }
        });
        std::thread::sleep(Duration::from_millis(700));
        let forger = client(
            python,
            &[
                &["forge", &tls, "evgest/cell1/action", "1.5"][..],
                &tls_opts(&c.ca, &c.robot),
            ]
            .concat(),
        );
        assert!(
            forger.connected && forger.said.contains("put "),
            "{}",
            forger.said
        );
        let watched = watcher.join().unwrap();
        assert!(watched.connected, "{}", watched.said);
        assert!(
            watched.samples.is_empty(),
            "{name}: a TLS subscriber saw {:?}",
            watched.samples
        );
    }
    let robot_saw = robot.stdout_lines();
    assert!(
        robot_saw
            .iter()
            .any(|l| l.contains("evgest/cell1/classification")),
        "the robot example receives the bridge"
    );
    assert!(
        !robot_saw.iter().any(|l| l.contains("forged")),
        "the robot example saw a forged action"
    );
    // The same run: the classification → controller delay over TLS and plain TCP.
    let timed = |endpoint: &str, opts: &[&str]| {
        let s = client(
            &new,
            &[
                &["subscribe", endpoint, "evgest/cell1/classification", "6"][..],
                opts,
            ]
            .concat(),
        );
        delays(&s.samples)
    };
    let (tls_p50, tls_p99) = timed(&tls, &tls_opts(&c.ca, &c.robot));
    let (tcp_p50, tcp_p99) = timed(&tcp, &[]);
    println!(
        "classification -> controller (eclipse-zenoh 1.10.2, 300 at 50 Hz each): \
         TLS p50 {tls_p50:.2} ms p99 {tls_p99:.2} ms; plain TCP p50 {tcp_p50:.2} ms p99 {tcp_p99:.2} ms"
    );
    robot.stop();
    let log = b.log();
    assert!(log.contains("evgest-bridge: ready"), "{log}");
    assert!(!log.contains("remote_puts"), "{log}");
    b.stop();

    // The control: with access control off the same forgery reaches the robot, and the
    // bridge counts it.
    let prefix = unique_prefix("zenoh-open");
    let open_port = free_port();
    let open = format!("tcp/127.0.0.1:{open_port}");
    let b = bridge(&prefix, &["--listen", &open, "--no-access-control"]);
    assert!(b.log().contains("access control is off"), "{}", b.log());
    let robot = Stage::start(
        "examples/robot_subscriber",
        &["--connect", &open, "--key", "evgest/cell1/action"],
    );
    std::thread::sleep(Duration::from_millis(700));
    let forger = client(&new, &["forge", &open, "evgest/cell1/action", "1.5"]);
    assert!(forger.connected, "{}", forger.said);
    let deadline = Instant::now() + Duration::from_secs(5);
    while !robot.stdout_lines().iter().any(|l| l.contains("forged")) {
        assert!(
            Instant::now() < deadline,
            "the control: no forgery reached the robot"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    robot.stop();
    let deadline = Instant::now() + Duration::from_secs(3);
    while !b.log().contains("counted as remote_puts") {
        assert!(
            Instant::now() < deadline,
            "the bridge did not count it: {}",
            b.log()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    b.stop();
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn user_and_password_admit_the_right_password_only() {
    let Some(new) = events_python("eclipse-zenoh 1.10.2") else {
        return;
    };
    let Some(old) = zenoh_1_4_python("eclipse-zenoh 1.4.0") else {
        return;
    };
    let dir = temp_dir("zenoh-usrpwd");
    let users: PathBuf = dir.join("users");
    std::fs::write(&users, "arm1:correct-horse\n").unwrap();
    std::fs::set_permissions(&users, std::fs::Permissions::from_mode(0o644)).unwrap();
    let prefix = unique_prefix("zenoh-usrpwd");
    let port = free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let users_s = users.display().to_string();
    // A password file others can read is refused.
    let (code, err) = run_status(
        "evgest-bridge",
        &[
            "--listen",
            &ep,
            "--zenoh-users",
            &users_s,
            "--ipc-prefix",
            &prefix,
        ],
    );
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("chmod 600"), "{err}");
    std::fs::set_permissions(&users, std::fs::Permissions::from_mode(0o600)).unwrap();
    let b = bridge(&prefix, &["--listen", &ep, "--zenoh-users", &users_s]);
    assert!(b.log().contains("user/password"), "{}", b.log());
    let _feed = Feed::start(&prefix);
    for (name, python) in [("1.10.2", &new), ("1.4.0", &old)] {
        let good = client(
            python,
            &[
                "subscribe",
                &ep,
                "evgest/cell1/classification",
                "2",
                "--user",
                "arm1",
                "--password",
                "correct-horse",
            ],
        );
        assert!(good.connected, "{name}: {}", good.said);
        assert!(
            good.samples.len() >= 50,
            "{name}: {} samples",
            good.samples.len()
        );
        let wrong = client(
            python,
            &[
                "subscribe",
                &ep,
                "evgest/**",
                "1",
                "--user",
                "arm1",
                "--password",
                "guess",
            ],
        );
        assert!(
            !wrong.connected,
            "{name} with a wrong password: {}",
            wrong.said
        );
        let none = client(python, &["subscribe", &ep, "evgest/**", "1"]);
        assert!(!none.connected, "{name} without a user: {}", none.said);
    }
    b.stop();
    std::fs::remove_dir_all(&dir).ok();
}
