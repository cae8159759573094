//! Supervision under systemd: the units in deploy/systemd pass `systemd-analyze verify`, and
//! every stage speaks the notify protocol: READY=1 once its services are open, WATCHDOG=1
//! heartbeats from its main loop, STOPPING=1 on SIGTERM.

use evgest_tests::*;
use std::os::unix::net::UnixDatagram;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn units_pass_systemd_analyze_verify() {
    if Command::new("systemd-analyze")
        .arg("--version")
        .output()
        .is_err()
    {
        return skip_or_fail_without("systemd-analyze", "apt-get install systemd");
    }
    // The templates and their shared drop-in, with the binaries where this build has them,
    // verified as the instances of two cells.
    let dir = temp_dir("units");
    let release = bin("evgest-acquire")
        .parent()
        .unwrap()
        .display()
        .to_string();
    copy_units(&repo().join("deploy/systemd"), &dir, &release);
    let mut units = Vec::new();
    for cell in ["cell1", "cell2"] {
        units.push(format!("evgest@{cell}.target"));
        for stage in ["acquire", "framer", "classifier", "bridge", "monitor"] {
            units.push(format!("evgest-{stage}@{cell}.service"));
        }
    }
    let out = Command::new("systemd-analyze")
        .args(["verify", "--man=no"])
        .args(&units)
        .current_dir(&dir)
        .env("SYSTEMD_UNIT_PATH", format!("{}:", dir.display()))
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success() && text.trim().is_empty(),
        "systemd-analyze verify:\n{text}"
    );
    // The drop-in is read: a wrong key in it is reported.
    let conf = dir.join("evgest-.service.d/evgest.conf");
    let mut text = std::fs::read_to_string(&conf).unwrap();
    text.push_str("NotASetting=1\n");
    std::fs::write(&conf, text).unwrap();
    let out = Command::new("systemd-analyze")
        .args(["verify", "--man=no", "evgest-framer@cell1.service"])
        .current_dir(&dir)
        .env("SYSTEMD_UNIT_PATH", format!("{}:", dir.display()))
        .output()
        .unwrap();
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("NotASetting"),
        "the shared drop-in was not read"
    );
}

/// Copies a folder of units (and their drop-in folders), with `/usr/bin` replaced by `bin`.
fn copy_units(from: &std::path::Path, to: &std::path::Path, bin: &str) {
    for entry in std::fs::read_dir(from).unwrap() {
        let p = entry.unwrap().path();
        let target = to.join(p.file_name().unwrap());
        if p.is_dir() {
            std::fs::create_dir_all(&target).unwrap();
            copy_units(&p, &target, bin);
        } else {
            let text = std::fs::read_to_string(&p)
                .unwrap()
                .replace("/usr/bin/evgest", &format!("{bin}/evgest"));
            std::fs::write(&target, text).unwrap();
        }
    }
}

#[test]
fn every_stage_notifies_ready_watchdog_and_stopping() {
    let dir = temp_dir("notify");
    let prefix = unique_prefix("notify");
    let port = free_port().to_string();
    let zenoh_port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    for (binary, args) in [
        (
            "evgest-acquire",
            vec!["--bind".to_string(), format!("127.0.0.1:{port}")],
        ),
        ("evgest-framer", vec![]),
        ("evgest-classifier", vec![]),
        ("evgest-monitor", vec!["--plain".to_string()]),
        (
            "evgest-bridge",
            vec![
                "--listen".to_string(),
                format!("tcp/127.0.0.1:{zenoh_port}"),
            ],
        ),
    ] {
        let path = dir.join(format!("{binary}.sock"));
        let socket = UnixDatagram::bind(&path).unwrap();
        socket
            .set_read_timeout(Some(Duration::from_millis(100)))
            .unwrap();
        let mut child = Command::new(bin(binary))
            .args(&args)
            .args(["--ipc-prefix", &prefix])
            .current_dir(repo())
            .env("NOTIFY_SOCKET", &path)
            .env("WATCHDOG_USEC", "200000")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut messages = Vec::new();
        let mut buf = [0u8; 4096];
        let deadline = Instant::now() + Duration::from_secs(3);
        while Instant::now() < deadline {
            if let Ok(n) = socket.recv(&mut buf) {
                messages.push(String::from_utf8_lossy(&buf[..n]).into_owned());
            }
            let beats = messages.iter().filter(|m| m.contains("WATCHDOG=1")).count();
            if beats >= 3 {
                break;
            }
        }
        assert!(
            messages.first().is_some_and(|m| m.contains("READY=1")),
            "{binary}: first message {messages:?}"
        );
        let beats = messages.iter().filter(|m| m.contains("WATCHDOG=1")).count();
        assert!(
            beats >= 3,
            "{binary}: watchdog heartbeats every 100 ms expected, got {messages:?}"
        );
        // A stuck stage sends none: stopped, it falls silent; let go, it beats again.
        signal(child.id(), "STOP");
        std::thread::sleep(Duration::from_millis(50));
        while socket.recv(&mut buf).is_ok() {}
        let silent_until = Instant::now() + Duration::from_millis(500);
        while Instant::now() < silent_until {
            if let Ok(n) = socket.recv(&mut buf) {
                let m = String::from_utf8_lossy(&buf[..n]);
                assert!(
                    !m.contains("WATCHDOG=1"),
                    "{binary}: a heartbeat while stopped"
                );
            }
        }
        signal(child.id(), "CONT");
        let deadline = Instant::now() + Duration::from_secs(2);
        let mut again = false;
        while !again && Instant::now() < deadline {
            if let Ok(n) = socket.recv(&mut buf) {
                again = String::from_utf8_lossy(&buf[..n]).contains("WATCHDOG=1");
            }
        }
        assert!(again, "{binary}: heartbeats resume after SIGCONT");
        signal(child.id(), "TERM");
        let status = child.wait().unwrap();
        assert!(status.success(), "{binary} exits 0 on SIGTERM");
        let mut rest = Vec::new();
        while let Ok(n) = socket.recv(&mut buf) {
            rest.push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
        assert!(
            rest.iter().any(|m| m.contains("STOPPING=1")),
            "{binary}: no STOPPING=1 in {rest:?}"
        );
    }
}

#[test]
fn the_classifier_keeps_beating_while_it_reloads_its_model() {
    // Loading and optimising a model takes longer than a watchdog period; the reload runs
    // on a worker thread, so the main loop's heartbeats go on.
    let dir = temp_dir("reload-watchdog");
    let path = dir.join("notify.sock");
    let socket = UnixDatagram::bind(&path).unwrap();
    socket
        .set_read_timeout(Some(Duration::from_millis(10)))
        .unwrap();
    let prefix = unique_prefix("reload-watchdog");
    let child = Command::new(bin("evgest-classifier"))
        .args(["--ipc-prefix", &prefix])
        .current_dir(repo())
        .env("NOTIFY_SOCKET", &path)
        .env("WATCHDOG_USEC", "100000")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut buf = [0u8; 4096];
    let mut beats = Vec::new();
    let mut ready = false;
    let (mut hups, mut next_hup) = (0, 3);
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(30) && hups < 3 {
        if let Ok(n) = socket.recv(&mut buf) {
            let m = String::from_utf8_lossy(&buf[..n]);
            ready |= m.contains("READY=1");
            if m.contains("WATCHDOG=1") {
                beats.push(Instant::now());
            }
        }
        // Three reloads, 14 heartbeats (700 ms) apart, once the heartbeats run.
        if ready && beats.len() >= next_hup {
            next_hup += 14;
            signal(child.id(), "HUP");
            hups += 1;
        }
    }
    let until = Instant::now() + Duration::from_millis(1500);
    while Instant::now() < until {
        if let Ok(n) = socket.recv(&mut buf)
            && String::from_utf8_lossy(&buf[..n]).contains("WATCHDOG=1")
        {
            beats.push(Instant::now());
        }
    }
    signal(child.id(), "TERM");
    let out = child.wait_with_output().unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert_eq!(hups, 3, "{log}");
    assert_eq!(
        log.matches("evgest-classifier: reloaded").count(),
        3,
        "{log}"
    );
    let longest = beats.windows(2).map(|w| w[1] - w[0]).max().unwrap();
    assert!(
        longest < Duration::from_millis(100),
        "a heartbeat gap of {longest:?} (the watchdog period is 100 ms)"
    );
}

/// How to give the test a Debian root file system to boot (made from Debian's packages).
const NSPAWN_INSTALL: &str = "apt-get install debootstrap systemd-container && debootstrap \
    --variant=minbase --include=systemd,systemd-sysv,dbus trixie ROOT http://deb.debian.org/debian; \
    EVGEST_NSPAWN_ROOT=ROOT (and EVGEST_DEB, the package)";

/// The package's units under a real systemd as PID 1 (systemd-nspawn --boot of a Debian
/// root made by debootstrap): all five stages active as notify services with their 5 s
/// watchdog, as the evgest user, without capabilities, with no_new_privs and a seccomp
/// filter, sharing one RuntimeDirectory; SIGKILL restarts the framer and SIGSTOP makes the
/// watchdog restart the classifier.
#[test]
fn the_cell_runs_under_systemd_as_pid_1() {
    let (Some(root), Some(deb)) = (
        std::env::var_os("EVGEST_NSPAWN_ROOT"),
        std::env::var_os("EVGEST_DEB"),
    ) else {
        return skip_or_fail_without("a Debian root to boot (EVGEST_NSPAWN_ROOT)", NSPAWN_INSTALL);
    };
    let out = Command::new(repo().join("deploy/nspawn/boot-check.sh"))
        .arg(&root)
        .arg(&deb)
        .output()
        .unwrap();
    let report = output_text(&out);
    assert!(out.status.success(), "{report}");
    assert!(report.contains("pid1 systemd systemd"), "{report}");
    for stage in ["acquire", "framer", "classifier", "bridge", "monitor"] {
        let line = report
            .lines()
            .find(|l| l.starts_with(&format!("unit {stage} ")))
            .unwrap_or_else(|| panic!("{report}"));
        for want in [
            "state=active/running",
            "type=notify",
            "watchdog=5s",
            "user=evgest",
            "nonewprivs=1",
            "seccomp=2",
            "capeff=0000000000000000",
        ] {
            assert!(line.contains(want), "{stage}: {want} in {line}");
        }
    }
    assert!(report.contains("runtime_dir evgest 755"), "{report}");
    let field = |line: &str, key: &str| {
        line.split_whitespace()
            .find_map(|w| w.strip_prefix(&format!("{key}=")).map(str::to_string))
            .unwrap()
    };
    for (what, restart) in [
        (
            "sigkill framer",
            "Main process exited, code=killed, status=9/KILL",
        ),
        (
            "sigstop classifier",
            "evgest-classifier@cell1.service: Watchdog timeout",
        ),
    ] {
        let line = report.lines().find(|l| l.starts_with(what)).unwrap();
        assert_ne!(field(line, "was"), field(line, "now"), "{line}");
        assert_eq!(field(line, "restarts"), "1", "{line}");
        assert_eq!(field(line, "state"), "active", "{line}");
        assert!(report.contains(restart), "{report}");
    }
}
