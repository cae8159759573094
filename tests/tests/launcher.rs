//! A cell run from its cell file: every stage refuses a broken file with the line, the
//! command line overrides the file, `evgest up` starts the stages (as an unprivileged user
//! when started as root), restarts one killed with SIGKILL until it classifies again, gives
//! up on one that keeps failing, and two cells side by side never see each other's data.

use evgest_tests::*;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

const STAGES: [&str; 5] = [
    "evgest-acquire",
    "evgest-framer",
    "evgest-classifier",
    "evgest-bridge",
    "evgest-monitor",
];

fn is_root() -> bool {
    let out = Command::new("id").arg("-u").output().unwrap();
    String::from_utf8_lossy(&out.stdout).trim() == "0"
}

/// The launcher and the stages where an unprivileged user can run them: as root the build
/// may sit under /root (0700), so they are linked (or copied) into a folder of their own.
fn launcher() -> PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    let dir = DIR.get_or_init(|| {
        if !is_root() {
            return bin("evgest").parent().unwrap().to_path_buf();
        }
        let dir = PathBuf::from(format!("/tmp/evgest-tests-bin-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for name in std::iter::once("evgest").chain(STAGES) {
            let to = dir.join(name);
            let _ = std::fs::remove_file(&to);
            if std::fs::hard_link(bin(name), &to).is_err() {
                std::fs::copy(bin(name), &to).unwrap();
            }
        }
        dir
    });
    dir.join("evgest")
}

/// A cell file in a folder of its own (world-readable, with a copy of the default model).
struct Cell {
    name: String,
    file: PathBuf,
    run_dir: PathBuf,
    port: u16,
    prefix: String,
}

fn cell(test: &str, name: &str, extra: &str) -> Cell {
    let dir = temp_dir(&format!("{test}-{name}"));
    let models = repo().join("models/evgest-default");
    for file in ["evgest-default.onnx", "evgest-default.json"] {
        std::fs::copy(models.join(file), dir.join(file)).unwrap();
    }
    let port = free_port();
    let prefix = unique_prefix(test);
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(
        &file,
        format!(
            "[cell]\nipc_prefix = \"{prefix}\"\nstats_interval_ms = 200\n\
             [acquire]\nbind = \"127.0.0.1:{port}\"\n\
             [classifier]\nmodel = \"evgest-default.onnx\"\n\
             [monitor]\njson = true\n{extra}"
        ),
    )
    .unwrap();
    Cell {
        name: name.to_string(),
        file,
        run_dir: dir.join("run"),
        port,
        prefix,
    }
}

impl Cell {
    fn up(&self) -> Stage {
        let mut args = vec![
            "up".to_string(),
            self.file.display().to_string(),
            "--run-dir".to_string(),
            self.run_dir.display().to_string(),
        ];
        if is_root() {
            args.extend(["--user".to_string(), "nobody".to_string()]);
        }
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        // The first ": ready" line may be the monitor's own (its messages go to the
        // launcher's stderr too): the cell is up once every stage runs.
        let up = Stage::start_tool(launcher().to_str().unwrap(), &args);
        let (code, text) = self.ctl(&["status", "--wait", "30"]);
        assert_eq!(code, 0, "the cell did not come up:\n{text}\n{}", up.log());
        up
    }

    fn ctl(&self, args: &[&str]) -> (i32, String) {
        let out = Command::new(launcher())
            .args(args)
            .arg(&self.name)
            .arg("--run-dir")
            .arg(&self.run_dir)
            .output()
            .unwrap();
        (out.status.code().unwrap_or(-1), output_text(&out))
    }

    fn status(&self) -> String {
        let (code, text) = self.ctl(&["status"]);
        assert_eq!(code, 0, "{text}");
        text
    }

    /// The pid `evgest status` gives for a stage.
    fn pid(&self, stage: &str) -> u32 {
        let status = self.status();
        status
            .lines()
            .find(|l| l.starts_with(stage))
            .and_then(|l| l.split_whitespace().nth(3))
            .and_then(|p| p.parse().ok())
            .unwrap_or_else(|| panic!("no pid of {stage} in\n{status}"))
    }

    /// Sends `sig` to the running `stage` and waits until the launcher runs a new process
    /// of it.
    fn signal_until_restarted(
        &self,
        up: &Stage,
        stage: &str,
        sig: &str,
        within: Duration,
        what: &str,
    ) {
        let old = self.pid(stage);
        signal(old, sig);
        wait_until(
            within,
            what,
            || {
                let status = self.status();
                let line = status.lines().find(|l| l.starts_with(stage));
                let words: Vec<&str> = line
                    .map(|l| l.split_whitespace().collect())
                    .unwrap_or_default();
                words.get(1) == Some(&"running") && words.get(3) != Some(&old.to_string().as_str())
            },
            || format!("{}\n{}", up.log(), self.status()),
        );
    }

    fn to(&self) -> String {
        format!("127.0.0.1:{}", self.port)
    }

    /// Replays a bundled recording into the cell at real time and waits until its monitor
    /// (`up`'s JSON lines) shows a classification more than before.
    fn feed(&self, up: &Stage, class: &str) {
        let before = classifications(up);
        replay(&self.to(), "1", &[class]);
        wait_until(
            Duration::from_secs(10),
            &format!("{}: a classification of the {class} replay", self.name),
            || classifications(up) > before,
            || up.log(),
        );
    }
}

fn classifications(up: &Stage) -> usize {
    up.json_lines()
        .iter()
        .filter(|l| l["type"] == "classification")
        .count()
}

/// The last value of a stage's counter in the monitor's JSON lines.
fn last_counter(up: &Stage, stage: &str, counter: &str) -> u64 {
    up.json_lines()
        .iter()
        .filter(|l| l["type"] == "stats" && l["stage"] == stage)
        .filter_map(|l| l["counters"][counter].as_u64())
        .next_back()
        .unwrap_or(0)
}

fn wait_until(
    within: Duration,
    what: &str,
    mut done: impl FnMut() -> bool,
    log: impl Fn() -> String,
) {
    let deadline = Instant::now() + within;
    while !done() {
        assert!(
            Instant::now() < deadline,
            "{what} within {within:?}:\n{}",
            log()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn uid_of(pid: u32) -> String {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("Uid:"))
        .and_then(|l| l.split_whitespace().next())
        .unwrap()
        .to_string()
}

#[test]
fn every_stage_refuses_a_broken_cell_file_with_its_line_and_the_command_line_wins() {
    let dir = temp_dir("cell-errors");
    let write = |name: &str, text: &str| {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path.display().to_string()
    };
    for (stage, section, good, bad, allowed) in [
        (
            "evgest-acquire",
            "acquire",
            "recv_buffer = 65536",
            "sensor = 3",
            "davis240c",
        ),
        (
            "evgest-framer",
            "framer",
            "bins = 4",
            "accumulate = \"often\"",
            "time, count, area",
        ),
        (
            "evgest-classifier",
            "classifier",
            "stride = 3",
            "when_behind = \"wait\"",
            "skip, queue",
        ),
        (
            "evgest-bridge",
            "bridge",
            "status_interval_ms = 500",
            "mode = \"router\"",
            "peer, client",
        ),
        (
            "evgest-monitor",
            "monitor",
            "duration_s = 2.5",
            "plain = \"yes\"",
            "plain = true",
        ),
    ] {
        // A good value is taken, with its line; the command line overrides the file.
        let file = write(
            &format!("{section}.toml"),
            &format!("[cell]\nipc_prefix = \"x\"\n[{section}]\n{good}\n"),
        );
        let text = run(stage, &["--config", &file, "--check-config"]);
        let key = good.split(" = ").next().unwrap();
        assert!(
            text.contains(&format!("{good}  # {file}:4")),
            "{stage}: {good} from line 4:\n{text}"
        );
        assert!(
            text.contains(&format!("ipc_prefix = \"x\"  # {file}:2")),
            "{text}"
        );
        let text = run(
            stage,
            &["--config", &file, "--check-config", "--ipc-prefix", "y"],
        );
        assert!(
            text.contains("ipc_prefix = \"y\"  # command line"),
            "{stage}:\n{text}"
        );
        // A wrong value, an unknown key: refused (exit 2), with the file's line.
        let refused = |name: &str, text: String| {
            let file = write(&format!("{section}-{name}.toml"), &text);
            let (code, out) = run_status(stage, &["--config", &file]);
            assert_eq!(code, 2, "{stage} {text}:\n{out}");
            (file, out)
        };
        let (file, text) = refused("bad", format!("[{section}]\n# a comment\n{bad}\n"));
        assert!(
            text.contains(&format!("{file}:3: ")) && text.contains(allowed),
            "{stage} {bad}: the line and what is allowed:\n{text}"
        );
        let (file, text) = refused("typo", format!("[{section}]\n{key}x = 1\n"));
        assert!(
            text.contains(&format!(
                "{file}:2: unknown key `{key}x` in [{section}] (did you mean `{key}`?)"
            )),
            "{stage}:\n{text}"
        );
    }
    // The shipped cell files are valid for every stage (the package's names a model path
    // of the installed system: the classifier's check loads it, so it is checked by the
    // package test instead).
    for stage in STAGES {
        run(
            stage,
            &["--config", "deploy/cells/demo.toml", "--check-config"],
        );
        if stage != "evgest-classifier" {
            run(
                stage,
                &["--config", "deploy/cells/cell1.toml", "--check-config"],
            );
        }
    }
    // Every setting the shipped file names in a comment is a real one with a valid value:
    // uncommented (the installed system's paths made the repository's), every stage takes it.
    let shipped = std::fs::read_to_string(repo().join("deploy/cells/cell1.toml")).unwrap();
    let mut uncommented = 0;
    let text: String = shipped
        .lines()
        .map(|line| {
            let setting = line.strip_prefix("# ").filter(|rest| {
                rest.split_once(" = ").is_some_and(|(key, _)| {
                    !key.is_empty() && key.chars().all(|c| c.is_ascii_lowercase() || c == '_')
                })
            });
            let line = match setting {
                Some(rest) => {
                    uncommented += 1;
                    rest.split("  #").next().unwrap().trim_end()
                }
                None => line,
            };
            let local = |dir: &str| repo().join(dir).display().to_string() + "/";
            line.replace("/usr/share/evgest/models/", &local("models"))
                .replace("/usr/share/evgest/robot/", &local("deploy/robot"))
                .replace(
                    "/var/lib/evgest/",
                    &(temp_dir("cell1-all").display().to_string() + "/"),
                )
                + "\n"
        })
        .collect();
    assert!(uncommented >= 15, "{uncommented} commented settings");
    let all = temp_dir("cell1-uncommented").join("cell1.toml");
    std::fs::write(&all, text).unwrap();
    for stage in STAGES {
        run(
            stage,
            &["--config", all.to_str().unwrap(), "--check-config"],
        );
    }
}

#[test]
fn up_restarts_a_stage_killed_with_sigkill_and_the_cell_classifies_again() {
    let cell = cell("up-restart", "cellr", "");
    let up = cell.up();
    let status = cell.status();
    for stage in [
        "evgest-acquire",
        "evgest-framer",
        "evgest-classifier",
        "evgest-monitor",
    ] {
        assert!(status.contains(&format!("{stage:<18} running")), "{status}");
        if is_root() {
            assert_eq!(uid_of(cell.pid(stage)), "65534", "{stage} runs as nobody");
        }
    }
    assert!(
        !status.contains("evgest-bridge"),
        "no [bridge]: no bridge\n{status}"
    );
    cell.feed(&up, "idle");

    cell.signal_until_restarted(
        &up,
        "evgest-framer",
        "KILL",
        Duration::from_secs(15),
        "the framer restarted",
    );
    let status = cell.status();
    assert!(
        status.contains("restarts 1") && status.contains("killed by SIGKILL"),
        "{status}"
    );
    assert!(
        up.log()
            .contains("evgest-framer was killed by SIGKILL; starting it again in 2 s"),
        "{}",
        up.log()
    );
    cell.feed(&up, "screw");

    // `evgest down` returns once everything has stopped; the launcher exits 0.
    let (code, text) = cell.ctl(&["down"]);
    assert_eq!((code, text.trim()), (0, "cell cellr stopped"));
    let log = up.wait_exit(Duration::from_secs(15));
    assert!(log.contains("cell cellr stopped"), "{log}");
    let (code, text) = cell.ctl(&["status"]);
    assert_eq!(code, 2);
    assert!(text.contains("cell cellr is not up"), "{text}");
}

#[test]
fn up_aborts_a_stage_whose_heartbeats_stop_and_kills_it_when_the_abort_does_not_end_it() {
    let cell = cell("up-watchdog", "cellw", "");
    let up = cell.up();
    // A stopped process sends no heartbeat and cannot act on SIGABRT (it stays pending):
    // a hung stage that the abort does not end. SIGKILL ends it.
    cell.signal_until_restarted(
        &up,
        "evgest-framer",
        "STOP",
        Duration::from_secs(40),
        "the framer aborted, killed and started again",
    );
    let log = up.log();
    let abort = log
        .find("evgest-framer: no watchdog heartbeat for 5 s: aborting it (SIGABRT)")
        .unwrap_or_else(|| panic!("{log}"));
    let kill = log
        .find("evgest-framer did not end 10 s after SIGABRT: killing it (SIGKILL)")
        .unwrap_or_else(|| panic!("{log}"));
    let restart = log
        .find("evgest-framer was killed by SIGKILL; starting it again in 2 s")
        .unwrap_or_else(|| panic!("{log}"));
    assert!(abort < kill && kill < restart, "{log}");
    cell.feed(&up, "idle");
    let (code, _) = cell.ctl(&["down"]);
    assert_eq!(code, 0);
    up.wait_exit(Duration::from_secs(15));
}

#[test]
fn up_gives_up_on_a_stage_that_keeps_failing_and_starts_nothing_from_a_broken_file() {
    // A port another process holds: the settings are fine, the bind fails at every start.
    let cell = cell("up-give-up", "cellg", "");
    let _held = std::net::UdpSocket::bind(cell.to()).unwrap();
    let mut args = vec!["up".to_string(), cell.file.display().to_string()];
    args.extend(["--run-dir".into(), cell.run_dir.display().to_string()]);
    if is_root() {
        args.extend(["--user".into(), "nobody".into()]);
    }
    let start = Instant::now();
    let out = Command::new(launcher()).args(&args).output().unwrap();
    let text = output_text(&out);
    assert_eq!(out.status.code(), Some(3), "{text}");
    assert_eq!(
        text.matches("evgest-acquire exited with status 2; starting it again in 2 s")
            .count(),
        4,
        "{text}"
    );
    assert!(
        text.contains(
            "evgest-acquire failed 5 times within 60 s (exited with status 2); giving up"
        ),
        "{text}"
    );
    assert!(
        text.contains("Address already in use") || text.contains("bind"),
        "its last words: {text}"
    );
    assert!(
        start.elapsed() >= Duration::from_secs(8),
        "the back-off is 2 s"
    );
    assert!(
        !text.contains("evgest-framer ready"),
        "nothing after acquire started: {text}"
    );

    // A broken file: refused before anything starts, with the stage, file and line.
    let broken = cell.file.with_file_name("broken.toml");
    std::fs::write(&broken, "[framer]\nbins = 9\n").unwrap();
    let out = Command::new(launcher())
        .arg("up")
        .arg(&broken)
        .arg("--run-dir")
        .arg(&cell.run_dir)
        .args(if is_root() {
            vec!["--user", "nobody"]
        } else {
            vec![]
        })
        .output()
        .unwrap();
    let text = output_text(&out);
    assert_eq!(out.status.code(), Some(2), "{text}");
    assert!(
        text.contains("evgest-framer refuses the cell file; nothing was started")
            && text.contains("broken.toml:2: bins in [framer]"),
        "{text}"
    );
    assert!(
        !Path::new(&cell.run_dir.join("broken")).exists(),
        "nothing started"
    );
}

#[test]
fn two_cells_side_by_side_never_see_each_others_data() {
    let a = cell("cells-apart", "cella", "");
    let b = cell("cells-apart", "cellb", "");
    assert_ne!(a.prefix, b.prefix);
    let up_a = a.up();
    let up_b = b.up();
    a.feed(&up_a, "idle");
    // The replay has ended; the last stats samples (every 200 ms) have come in.
    std::thread::sleep(Duration::from_millis(800));
    let sent_a = last_counter(&up_a, "acquire", "events");
    assert!(sent_a > 0);
    assert_eq!(classifications(&up_b), 0, "cell b saw cell a's data");
    assert_eq!(last_counter(&up_b, "acquire", "events"), 0);

    b.feed(&up_b, "pick");
    std::thread::sleep(Duration::from_millis(600));
    assert_eq!(
        last_counter(&up_a, "acquire", "events"),
        sent_a,
        "cell a saw cell b's events"
    );
    // Each monitor reports only its own cell's stages (their pids are its launcher's).
    for (cell, up) in [(&a, &up_a), (&b, &up_b)] {
        let framer = cell.pid("evgest-framer");
        let pids: Vec<u64> = up
            .json_lines()
            .iter()
            .filter(|l| l["type"] == "stats" && l["stage"] == "framer")
            .filter_map(|l| l["pid"].as_u64())
            .collect();
        assert!(
            pids.iter().all(|p| *p == u64::from(framer)),
            "{}: {pids:?}",
            cell.name
        );
    }
    up_a.stop();
    up_b.stop();
}

#[test]
fn a_launcher_killed_with_sigkill_takes_its_stages_with_it() {
    let cell = cell("up-orphans", "cello", "");
    let up = cell.up();
    let pids: Vec<u32> = STAGES
        .iter()
        .filter(|s| **s != "evgest-bridge")
        .map(|s| cell.pid(s))
        .collect();
    up.kill9();
    wait_until(
        Duration::from_secs(15),
        "every stage gone after its launcher",
        || {
            pids.iter()
                .all(|p| !Path::new(&format!("/proc/{p}")).exists() || is_zombie(*p))
        },
        || format!("{pids:?}"),
    );
    // The next `evgest up` of the cell finds the stale control socket and starts afresh.
    let again = cell.up();
    assert!(cell.status().contains("evgest-framer      running"));
    again.stop();
}

fn is_zombie(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| {
            s.rsplit(')')
                .next()
                .unwrap_or("")
                .trim_start()
                .starts_with('Z')
        })
        .unwrap_or(true)
}

#[test]
fn the_cell_files_ipc_root_holds_the_stages_iceoryx2_files_and_beats_the_environment() {
    let dir = temp_dir("ipc-root");
    let root = dir.join("iox");
    let file = dir.join("cellx.toml");
    let prefix = unique_prefix("ipc-root");
    std::fs::write(
        &file,
        format!("[cell]\nipc_prefix = \"{prefix}\"\nipc_root = \"iox\"\n"),
    )
    .unwrap();
    let config = file.display().to_string();
    // The file's line beats the environment; the command line beats the file.
    let check = |args: &[&str]| {
        let out = Command::new(bin("evgest-framer"))
            .args(["--config", &config, "--check-config"])
            .args(args)
            .env("EVGEST_IPC_ROOT", "/elsewhere")
            .output()
            .unwrap();
        output_text(&out)
    };
    let text = check(&[]);
    assert!(
        text.contains(&format!("ipc_root = \"{}\"  # {config}:3", root.display())),
        "{text}"
    );
    assert!(check(&["--ipc-root", "/cli"]).contains("ipc_root = \"/cli\"  # command line"));
    let framer = Stage::start("evgest-framer", &["--config", &config]);
    let entries: Vec<String> = std::fs::read_dir(&root)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    assert!(
        entries.iter().any(|e| e == "nodes") && entries.iter().any(|e| e == "services"),
        "iceoryx2's files under {}: {entries:?}",
        root.display()
    );
    framer.stop();
}

#[test]
fn an_ipc_root_iceoryx2_cannot_take_is_refused_not_replaced_by_its_default() {
    // A path over iceoryx2's 255 bytes: the stage must not quietly run on iceoryx2's
    // default folder, where the rest of its pipeline would never see it.
    let prefix = unique_prefix("bad-root");
    let root = format!("/tmp/{}", "x".repeat(300));
    let (code, out) = run_status(
        "evgest-framer",
        &["--ipc-root", &root, "--ipc-prefix", &prefix],
    );
    assert_eq!(code, 2, "{out}");
    assert!(
        out.contains(&format!("the iceoryx2 folder '{root}/'"))
            && out.contains("ExceedsMaximumLength")
            && out.contains("at most 255 bytes"),
        "{out}"
    );
}
