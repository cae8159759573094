//! The Debian package (`cargo deb -p evgest`, built by `.ci/run`, path in `EVGEST_DEB`):
//! installed on this machine it creates its user, its units pass `systemd-analyze verify`,
//! its binaries run, its default cell classifies the bundled recordings with every stage
//! running as that user, and a purge leaves no file and no user behind.

use evgest_tests::*;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

fn sh(program: &str, args: &[&str]) -> (i32, String) {
    let out = Command::new(program)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("{program}: {e}"));
    (out.status.code().unwrap_or(-1), output_text(&out))
}

fn ok(program: &str, args: &[&str]) -> String {
    let (code, text) = sh(program, args);
    assert_eq!(code, 0, "{program} {args:?}:\n{text}");
    text
}

fn user_exists(name: &str) -> bool {
    sh("getent", &["passwd", name]).0 == 0
}

fn owner_uid(path: &str) -> String {
    ok("stat", &["-c", "%u", path]).trim().to_string()
}

#[test]
fn the_package_installs_runs_a_cell_as_its_user_and_purges_without_a_trace() {
    let Some(deb) = std::env::var_os("EVGEST_DEB").filter(|d| !d.is_empty()) else {
        return skip_or_fail_without(
            "EVGEST_DEB (a built package)",
            "cargo deb -p evgest --no-build --strip, then EVGEST_DEB=target/debian/evgest_*.deb",
        );
    };
    let deb = deb.to_string_lossy().into_owned();
    if sh("id", &["-u"]).1.trim() != "0" || Command::new("dpkg").arg("--version").output().is_err()
    {
        return skip_or_fail_without("root and dpkg", "run the package test as root on Debian");
    }
    // A previous run's install would hide what this one does.
    let _ = sh("dpkg", &["--purge", "evgest"]);
    assert!(
        !user_exists("evgest"),
        "a user evgest exists before the install"
    );
    let files: Vec<String> = ok("dpkg-deb", &["-c", &deb])
        .lines()
        .filter(|l| !l.starts_with('d'))
        .filter_map(|l| l.split_whitespace().last())
        .map(|p| p.trim_start_matches('.').to_string())
        .collect();
    assert!(files.len() > 20, "{files:?}");

    ok("dpkg", &["-i", &deb]);
    // The system user and its state folder.
    let passwd = ok("getent", &["passwd", "evgest"]);
    let uid: u32 = passwd.split(':').nth(2).unwrap().parse().unwrap();
    assert!(uid < 1000, "a system user: {passwd}");
    assert!(passwd.contains(":/var/lib/evgest:"), "{passwd}");
    assert_eq!(owner_uid("/var/lib/evgest"), uid.to_string());
    // The default cell file is a conffile.
    assert!(
        ok("dpkg-query", &["-W", "-f", "${Conffiles}", "evgest"])
            .contains("/etc/evgest/cell1.toml")
    );

    // The installed units, as the instances of a cell, from their installed place.
    let units: Vec<String> = std::iter::once("evgest@cell1.target".to_string())
        .chain(
            ["acquire", "framer", "classifier", "bridge", "monitor"]
                .iter()
                .map(|s| format!("evgest-{s}@cell1.service")),
        )
        .collect();
    let mut args = vec!["verify", "--man=no"];
    args.extend(units.iter().map(String::as_str));
    let (code, text) = sh("systemd-analyze", &args);
    assert!(
        code == 0 && text.trim().is_empty(),
        "systemd-analyze verify:\n{text}"
    );

    for binary in STAGES_AND_LAUNCHER {
        let version = ok(&format!("/usr/bin/{binary}"), &["--version"]);
        assert!(
            version.starts_with(binary) && version.contains(env!("CARGO_PKG_VERSION")),
            "{version}"
        );
    }
    // Every stage accepts the shipped cell file, its model path included.
    for binary in &STAGES_AND_LAUNCHER[1..] {
        ok(
            &format!("/usr/bin/{binary}"),
            &["--config", "/etc/evgest/cell1.toml", "--check-config"],
        );
    }

    // The default cell, started as root: every stage runs as evgest, its iceoryx2 files and
    // shared memory are evgest's, and it classifies a bundled recording.
    let up = Stage::start_tool("/usr/bin/evgest", &["up", "/etc/evgest/cell1.toml"]);
    let status = ok("/usr/bin/evgest", &["status", "cell1"]);
    for line in status.lines().skip(1) {
        let pid = line.split_whitespace().nth(3).unwrap();
        let proc_status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
        let real_uid = proc_status
            .lines()
            .find_map(|l| l.strip_prefix("Uid:"))
            .and_then(|l| l.split_whitespace().next())
            .unwrap();
        assert_eq!(real_uid, uid.to_string(), "{line}");
    }
    assert_eq!(owner_uid("/run/evgest/iceoryx2"), uid.to_string());
    // Its shared memory is the user's (and private to it: UMask 0077 under the units,
    // iceoryx2's 0600 here).
    let owned: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path().display().to_string())
        .filter(|p| owner_uid(p) == uid.to_string())
        .collect();
    assert!(
        !owned.is_empty(),
        "no shared memory of the user evgest in /dev/shm"
    );
    for path in &owned {
        let mode = ok("stat", &["-c", "%a", path]);
        assert_eq!(mode.trim(), "600", "{path} is readable by others");
    }
    ok(
        "/usr/bin/evgest-acquire",
        &[
            "replay",
            "/usr/share/evgest/data/edat24/idle/idle_example_events.npy",
            "--to",
            "127.0.0.1:8991",
        ],
    );
    std::thread::sleep(Duration::from_millis(1500));
    assert_eq!(
        ok("/usr/bin/evgest", &["down", "cell1"]).trim(),
        "cell cell1 stopped"
    );
    up.wait_exit(Duration::from_secs(15));
    let log = std::fs::read_to_string("/run/evgest/cell1/classifier.log").unwrap();
    let classified: u64 = log
        .lines()
        .filter_map(|l| l.strip_prefix("evgest-classifier: stopping: "))
        .find_map(|l| l.split("frames, ").nth(1))
        .and_then(|rest| rest.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no summary in the classifier's log:\n{log}"));
    assert!(classified > 0, "{log}");
    // The packaged model comes with its streaming parts, and the classifier uses them.
    assert!(log.contains("inference incremental"), "{log}");

    ok("dpkg", &["--purge", "evgest"]);
    let left: Vec<&String> = files.iter().filter(|f| Path::new(f).exists()).collect();
    assert!(left.is_empty(), "left behind by the purge: {left:?}");
    for dir in [
        "/etc/evgest",
        "/var/lib/evgest",
        "/run/evgest",
        "/usr/share/evgest",
        "/usr/share/doc/evgest",
    ] {
        assert!(!Path::new(dir).exists(), "{dir} left behind by the purge");
    }
    assert!(
        !user_exists("evgest"),
        "the user evgest left behind by the purge"
    );
    assert_ne!(
        sh("getent", &["group", "evgest"]).0,
        0,
        "the group evgest left behind"
    );
}

const STAGES_AND_LAUNCHER: [&str; 6] = [
    "evgest",
    "evgest-acquire",
    "evgest-framer",
    "evgest-classifier",
    "evgest-bridge",
    "evgest-monitor",
];

/// The arm64 package (`cargo deb -p evgest --target aarch64-unknown-linux-gnu`, path in
/// `EVGEST_DEB_ARM64`): the same files as the amd64 one, its control data for arm64, and
/// aarch64 executables inside.
#[test]
fn the_arm64_package_holds_what_the_amd64_one_does_built_for_arm64() {
    let (Some(amd64), Some(arm64)) = (
        std::env::var_os("EVGEST_DEB").filter(|d| !d.is_empty()),
        std::env::var_os("EVGEST_DEB_ARM64").filter(|d| !d.is_empty()),
    ) else {
        return skip_or_fail_without(
            "EVGEST_DEB and EVGEST_DEB_ARM64 (both packages)",
            "cargo deb -p evgest --target aarch64-unknown-linux-gnu --no-build --strip, then \
             EVGEST_DEB_ARM64=target/debian/evgest_*_arm64.deb",
        );
    };
    let (amd64, arm64) = (amd64.to_str().unwrap(), arm64.to_str().unwrap());
    let files = |deb: &str| -> Vec<String> {
        ok("dpkg-deb", &["-c", deb])
            .lines()
            .filter_map(|l| l.split_whitespace().nth(5).map(str::to_string))
            .collect()
    };
    assert_eq!(
        files(amd64),
        files(arm64),
        "the same files in both packages"
    );
    let field = |deb: &str, name: &str| ok("dpkg-deb", &["-f", deb, name]).trim().to_string();
    assert_eq!(field(arm64, "Architecture"), "arm64");
    assert_eq!(field(amd64, "Architecture"), "amd64");
    assert_eq!(field(arm64, "Package"), field(amd64, "Package"));
    assert_eq!(field(arm64, "Version"), field(amd64, "Version"));
    assert!(
        field(arm64, "Depends").contains("adduser"),
        "{}",
        field(arm64, "Depends")
    );
    // Its executables are aarch64 ELF files (e_machine 0xB7).
    let dir = temp_dir("deb-arm64");
    ok("dpkg-deb", &["-x", arm64, dir.to_str().unwrap()]);
    for b in STAGES_AND_LAUNCHER {
        let elf = std::fs::read(dir.join("usr/bin").join(b)).unwrap();
        assert_eq!(&elf[..4], b"\x7fELF", "{b}");
        assert_eq!(
            u16::from_le_bytes([elf[18], elf[19]]),
            0xB7,
            "{b} is not aarch64"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}
