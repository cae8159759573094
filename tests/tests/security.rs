//! Exposure and configuration: loopback by default, other interfaces only when asked (with a
//! warning without an allow-list), shared memory for the running user only, and bad options
//! refused at start with a message that names them.

use evgest_tests::*;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

#[test]
fn acquire_listens_on_loopback_unless_told_otherwise() {
    let (code, help) = run_status("evgest-acquire", &["--help"]);
    assert_eq!(code, 0);
    assert!(
        help.contains("[default: 127.0.0.1:8991 for jaer, 127.0.0.1:3333"),
        "{help}"
    );
    let port = free_port();
    let any = format!("0.0.0.0:{port}");
    let prefix = unique_prefix("bind");
    // Beyond loopback without naming the camera's host: refused, saying what to set.
    let (code, err) = run_status("evgest-acquire", &["--bind", &any, "--ipc-prefix", &prefix]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains(&format!("--bind {any}: beyond loopback any host"))
            && err.contains("--allow-sender IP"),
        "{err}"
    );
    let named = Stage::start(
        "evgest-acquire",
        &[
            "--bind",
            &any,
            "--allow-sender",
            "127.0.0.1",
            "--ipc-prefix",
            &prefix,
        ],
    );
    assert!(!named.log().contains("warning"), "{}", named.log());
    named.stop();
    let open = Stage::start(
        "evgest-acquire",
        &[
            "--bind",
            &any,
            "--allow-any-sender",
            "--ipc-prefix",
            &prefix,
        ],
    );
    assert!(
        open.log()
            .contains("accepts datagrams from any host (--allow-any-sender)"),
        "{}",
        open.log()
    );
    open.stop();
}

#[test]
fn the_monitors_listeners_refuse_exposure_without_tls_and_authentication() {
    let ipc = unique_prefix("foxglove-bind");
    for (flag, what, web) in [
        (
            "--foxglove",
            "the Foxglove live view",
            "--foxglove-web-config",
        ),
        (
            "--prometheus",
            "Prometheus metrics",
            "--prometheus-web-config",
        ),
    ] {
        let (code, err) = run_status("evgest-monitor", &[flag, "0.0.0.0:0", "--ipc-prefix", &ipc]);
        assert_eq!(code, 2, "{err}");
        assert!(
            err.contains(&format!(
                "{what} on 0.0.0.0:0: beyond loopback it needs TLS and an authentication"
            )) && err.contains(&format!("give {web} FILE")),
            "{err}"
        );
    }
    let local = Stage::start(
        "evgest-monitor",
        &["--foxglove", "127.0.0.1:0", "--ipc-prefix", &ipc],
    );
    assert!(!local.log().contains("warning"), "{}", local.log());
    local.stop();
    // --record-events needs an MCAP recording to go into.
    let (code, err) = run_status(
        "evgest-monitor",
        &[
            "--record",
            "trace.csv",
            "--record-events",
            "--ipc-prefix",
            &ipc,
        ],
    );
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("name one ending in .mcap"), "{err}");
}

fn check_private(dir: &Path) -> usize {
    let mut checked = 0;
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    for e in entries.flatten() {
        let p = e.path();
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        if !name.starts_with("iox2_") && !p.is_dir() {
            continue;
        }
        let mode = std::fs::symlink_metadata(&p).unwrap().permissions().mode();
        if p.is_dir() {
            // Others may list names (iceoryx2's node directories are 0755), never write.
            assert_eq!(
                mode & 0o022,
                0,
                "{} is writable by other users ({mode:o})",
                p.display()
            );
            checked += check_private(&p);
        } else if name.ends_with(".global_mgmt") {
            // iceoryx2's global node counter is world-accessible by design (it is opened with
            // global access so the nodes of every user get unique ids); it holds no data.
            continue;
        } else {
            assert_eq!(
                mode & 0o077,
                0,
                "{} is open to group or others ({mode:o})",
                p.display()
            );
            checked += 1;
        }
    }
    checked
}

#[test]
fn shared_memory_belongs_to_the_running_user_only() {
    let framer = Stage::start("evgest-framer", &["--ipc-prefix", &unique_prefix("perm")]);
    let shm = check_private(Path::new("/dev/shm"));
    let state = check_private(Path::new("/tmp/iceoryx2"));
    assert!(
        shm > 0 && state > 0,
        "found the framer's shared memory ({shm}) and iceoryx2 state ({state})"
    );
    framer.stop();
}

#[test]
fn bad_options_are_refused_with_a_message_that_names_them() {
    for (binary, args, expect) in [
        ("evgest-framer", vec!["--bins", "9"], "9 is not in 1..=8"),
        ("evgest-framer", vec!["--period-us", "3"], "period = 3"),
        (
            "evgest-framer",
            vec!["--channel-order", "GRB"],
            "channel order 'GRB'",
        ),
        ("evgest-classifier", vec!["--stride", "0"], "stride 0"),
        (
            "evgest-classifier",
            vec!["--model", "models/none.onnx"],
            "models/none.json",
        ),
        ("evgest-acquire", vec!["--bind", "localhost-ish"], "--bind"),
        (
            "evgest-acquire",
            vec!["--sensor", "davis999"],
            "unknown sensor 'davis999'",
        ),
        ("evgest-acquire", vec!["--frobnicate"], "--frobnicate"),
        (
            "evgest-acquire",
            vec![
                "replay",
                "data/edat24/idle/idle_example_events.npy",
                "--speed=-2",
            ],
            "--speed -2",
        ),
        (
            "evgest-monitor",
            vec!["--duration-s", "soon"],
            "--duration-s",
        ),
    ] {
        let (code, text) = run_status(binary, &args);
        assert_ne!(code, 0, "{binary} {args:?} must refuse to start");
        assert!(
            text.contains(expect),
            "{binary} {args:?}: the message should name '{expect}':\n{text}"
        );
    }
}

/// A Prometheus exporter web configuration (TLS, and basic auth or client certificates) as
/// the monitor reads it, with a certificate pair from `evgest certs`.
fn web_config(dir: &Path, basic_auth: bool, client_certs: bool) -> (PathBuf, String) {
    let certs = dir.join("certs");
    if !certs.exists() {
        let out = certs.display().to_string();
        let said = run(
            "evgest",
            &["certs", "--cell", "mon", "--out", &out, "--robot", "viewer"],
        );
        assert!(said.contains("certificate authority"), "{said}");
    }
    let file = dir.join(format!("web-{basic_auth}-{client_certs}.yml"));
    let mut yaml = "tls_server_config:\n  cert_file: certs/evgest-bridge-mon.pem\n  \
                    key_file: certs/evgest-bridge-mon.key\n"
        .to_string();
    if client_certs {
        yaml.push_str(
            "  client_auth_type: RequireAndVerifyClientCert\n  client_ca_file: certs/ca.pem\n",
        );
    }
    if basic_auth {
        // A bcrypt hash as htpasswd -nBC 10 makes one (the bcrypt crate, cost 10).
        let hash = bcrypt::hash("s3cret", 10).unwrap();
        yaml.push_str(&format!("basic_auth_users:\n  prometheus: '{hash}'\n"));
    }
    std::fs::write(&file, yaml).unwrap();
    (file, certs.join("ca.pem").display().to_string())
}

fn curl(args: &[&str]) -> (i32, String) {
    let out = std::process::Command::new("curl")
        .args([
            "-sS",
            "-o",
            "-",
            "-w",
            "\nHTTP %{http_code}\n",
            "--max-time",
            "10",
        ])
        .args(args)
        .output()
        .expect("curl (the Prometheus scrape is tried with curl)");
    (out.status.code().unwrap_or(-1), output_text(&out))
}

#[test]
fn prometheus_and_foxglove_beyond_loopback_take_tls_and_authentication() {
    let dir = temp_dir("web-gate");
    let ipc = unique_prefix("web-gate");
    let (web, ca) = web_config(&dir, true, false);
    let port = free_port();
    let web_s = web.display().to_string();
    let m = Stage::start(
        "evgest-monitor",
        &[
            "--plain",
            "--prometheus",
            &format!("0.0.0.0:{port}"),
            "--prometheus-web-config",
            &web_s,
            "--ipc-prefix",
            &ipc,
        ],
    );
    assert!(
        m.log().contains(&format!(
            "Prometheus metrics on https://0.0.0.0:{port}/metrics"
        )),
        "{}",
        m.log()
    );
    let url = format!("https://127.0.0.1:{port}/metrics");
    let (code, out) = curl(&["--cacert", &ca, "-u", "prometheus:s3cret", &url]);
    assert!(
        code == 0 && out.contains("HTTP 200") && out.contains("evgest_"),
        "{out}"
    );
    let (_, out) = curl(&["--cacert", &ca, "-u", "prometheus:guess", &url]);
    assert!(out.contains("HTTP 401"), "{out}");
    let (_, out) = curl(&["--cacert", &ca, &url]);
    assert!(out.contains("HTTP 401"), "{out}");
    // Plain HTTP to the TLS port, and TLS to a client that does not trust the cell's CA.
    let (code, out) = curl(&[&format!("http://127.0.0.1:{port}/metrics")]);
    assert!(code != 0 || !out.contains("HTTP 200"), "{out}");
    let (code, out) = curl(&["-u", "prometheus:s3cret", &url]);
    assert!(code != 0 && !out.contains("HTTP 200"), "{out}");
    m.stop();

    // The Foxglove live view behind client certificates, with the official client (`ws`).
    let (web, ca) = web_config(&dir, false, true);
    let web_s = web.display().to_string();
    let port = free_port();
    let m = Stage::start(
        "evgest-monitor",
        &[
            "--plain",
            "--foxglove",
            &format!("0.0.0.0:{port}"),
            "--foxglove-web-config",
            &web_s,
            "--ipc-prefix",
            &ipc,
        ],
    );
    assert!(
        m.log()
            .contains(&format!("Foxglove live view on wss://0.0.0.0:{port}")),
        "{}",
        m.log()
    );
    let certs = dir.join("certs");
    let viewer = |cert: bool| {
        let mut c = std::process::Command::new("node");
        c.arg(repo().join("tests/foxglove-client/client.js"))
            .args([
                &format!("wss://127.0.0.1:{port}"),
                "--until-ready",
                "--timeout-s",
                "10",
            ])
            .env("EVGEST_WS_CA", &ca);
        if cert {
            c.env("EVGEST_WS_CERT", certs.join("robot-viewer.pem"))
                .env("EVGEST_WS_KEY", certs.join("robot-viewer.key"));
        }
        let out = c.output().expect("node (the Foxglove client)");
        (out.status.code(), output_text(&out))
    };
    let (code, said) = viewer(true);
    assert_eq!(code, Some(0), "{said}");
    assert!(
        said.contains("foxglove client: ready (server evgest)"),
        "{said}"
    );
    let (code, said) = viewer(false);
    assert_ne!(code, Some(0), "without a client certificate: {said}");
    m.stop();
    std::fs::remove_dir_all(&dir).ok();
}
