//! Exposure and configuration: loopback by default, other interfaces only when asked (with a
//! warning without an allow-list), shared memory for the running user only, and bad options
//! refused at start with a message that names them.

use evgest_tests::*;
use std::os::unix::fs::PermissionsExt;
use std::path::Path;

#[test]
fn acquire_listens_on_loopback_unless_told_otherwise() {
    let (code, help) = run_status("evgest-acquire", &["--help"]);
    assert_eq!(code, 0);
    assert!(
        help.contains("[default: 127.0.0.1:8991 for jaer, 127.0.0.1:3333"),
        "{help}"
    );
    let port = free_port();
    let open = Stage::start(
        "evgest-acquire",
        &[
            "--bind",
            &format!("0.0.0.0:{port}"),
            "--ipc-prefix",
            &unique_prefix("bind"),
        ],
    );
    assert!(
        open.log()
            .contains("accepts datagrams from the network; restrict senders with --allow-sender"),
        "{}",
        open.log()
    );
    open.stop();
}

#[test]
fn the_foxglove_live_view_warns_when_served_beyond_loopback() {
    let ipc = unique_prefix("foxglove-bind");
    let open = Stage::start(
        "evgest-monitor",
        &["--foxglove", "0.0.0.0:0", "--ipc-prefix", &ipc],
    );
    assert!(
        open.log()
            .contains("not only loopback: anyone who reaches this host sees the camera's frames"),
        "{}",
        open.log()
    );
    open.stop();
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
