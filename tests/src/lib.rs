//! Test harness: starts the real stage binaries as child processes, waits until each says
//! it is ready, and stops them with SIGTERM (checking they exit cleanly).

use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The repository root.
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A bundled EDAT24 recording by class name.
pub fn recording(class: &str) -> PathBuf {
    repo().join(format!("data/edat24/{class}/{class}_example_events.npy"))
}

/// A path of a built binary (`cargo build --release` puts them beside the test's deps/).
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap().parent().unwrap();
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is missing: build the binaries first (cargo build --release --workspace)",
        path.display()
    );
    path
}

/// A service prefix no other test uses, so tests run in parallel without seeing each other.
pub fn unique_prefix(test: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "evgest-test-{}-{}-{}",
        std::process::id(),
        test,
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// A UDP port free right now on loopback.
pub fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A running stage process with its stderr collected.
pub struct Stage {
    pub name: String,
    child: Option<Child>,
    log: Arc<Mutex<Vec<String>>>,
    stdout: Option<std::thread::JoinHandle<Vec<String>>>,
}

impl Stage {
    /// Starts `binary` with `args` and waits for its "ready" line (panics after 30 s).
    pub fn start(binary: &str, args: &[&str]) -> Stage {
        let mut child = Command::new(bin(binary))
            .args(args)
            .current_dir(repo())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("starting {binary}: {e}"));
        let log = Arc::new(Mutex::new(Vec::new()));
        let (ready_tx, ready_rx) = mpsc::channel();
        let stderr = child.stderr.take().unwrap();
        let log2 = Arc::clone(&log);
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if line.contains(": ready") {
                    let _ = ready_tx.send(());
                }
                log2.lock().unwrap().push(line);
            }
        });
        let stdout = child.stdout.take().unwrap();
        let stdout = std::thread::spawn(move || {
            BufReader::new(stdout)
                .lines()
                .map_while(Result::ok)
                .collect()
        });
        let mut stage = Stage {
            name: binary.to_string(),
            child: Some(child),
            log,
            stdout: Some(stdout),
        };
        if ready_rx.recv_timeout(Duration::from_secs(30)).is_err() {
            panic!("{binary} did not become ready:\n{}", stage.log());
        }
        if let Some(status) = stage.child.as_mut().unwrap().try_wait().unwrap() {
            panic!("{binary} exited at start ({status}):\n{}", stage.log());
        }
        stage
    }

    pub fn pid(&self) -> u32 {
        self.child.as_ref().unwrap().id()
    }

    pub fn log(&self) -> String {
        self.log.lock().unwrap().join("\n")
    }

    /// Sends SIGTERM, expects exit status 0 within 10 s, returns its stdout lines.
    pub fn stop(mut self) -> Vec<String> {
        let mut child = self.child.take().unwrap();
        signal(child.id(), "TERM");
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            if let Some(status) = child.try_wait().unwrap() {
                assert!(
                    status.success(),
                    "{} exited with {status} on SIGTERM:\n{}",
                    self.name,
                    self.log()
                );
                break;
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                panic!(
                    "{} did not stop within 10 s of SIGTERM:\n{}",
                    self.name,
                    self.log()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        self.stdout.take().unwrap().join().unwrap()
    }
}

impl Drop for Stage {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn signal(pid: u32, sig: &str) {
    let _ = Command::new("kill")
        .arg(format!("-{sig}"))
        .arg(pid.to_string())
        .status();
}

/// Runs a binary to completion; panics with its output unless it exits 0.
pub fn run(binary: &str, args: &[&str]) -> String {
    let out = Command::new(bin(binary))
        .args(args)
        .current_dir(repo())
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success(),
        "{binary} {args:?} failed ({}):\n{text}",
        out.status
    );
    text
}

/// Runs a binary to completion and returns (exit code, combined output).
pub fn run_status(binary: &str, args: &[&str]) -> (i32, String) {
    let out = Command::new(bin(binary))
        .args(args)
        .current_dir(repo())
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.code().unwrap_or(-1), text)
}

/// A fresh temporary folder for one test.
pub fn temp_dir(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(unique_prefix(test));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Offline frames as `evgest-framer offline` writes them.
pub struct OfflineFrames {
    pub values: ndarray::Array4<f32>,
    pub tbr: ndarray::Array3<u8>,
    pub meta: serde_json::Value,
}

pub fn offline_frames(recordings: &[&Path], extra: &[&str]) -> OfflineFrames {
    let out = temp_dir("offline");
    let mut args: Vec<String> = vec!["offline".into()];
    args.extend(recordings.iter().map(|p| p.display().to_string()));
    args.extend(["--out".into(), out.display().to_string()]);
    args.extend(extra.iter().map(|s| s.to_string()));
    let args: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
    run("evgest-framer", &args);
    let values = ndarray_npy::read_npy(out.join("frames.npy")).unwrap();
    let tbr = ndarray_npy::read_npy(out.join("tbr.npy")).unwrap();
    let meta =
        serde_json::from_str(&std::fs::read_to_string(out.join("frames.json")).unwrap()).unwrap();
    OfflineFrames { values, tbr, meta }
}
