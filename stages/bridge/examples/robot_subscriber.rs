//! How a robot controller subscribes to evgest: a Zenoh subscriber that prints every sample
//! as one JSON line `{"key": ..., "payload": ..., "received_ns": ...}` on stdout
//! (`received_ns`: when it arrived, wall clock UNIX ns, to measure the latency).
//!
//! It uses only the `zenoh` crate and `serde_json` (and `signal-hook` to stop cleanly on
//! SIGTERM), no evgest code: a controller written from the schemas in `crates/robot/schema/`
//! looks like this.
//!
//! ```sh
//! cargo run --release -p evgest-bridge --example robot_subscriber -- \
//!     --connect tcp/127.0.0.1:7447 --key 'evgest/cell1/**' --count 10
//! ```
//!
//! Options: `--connect ENDPOINT` (repeatable; default tcp/127.0.0.1:7447), `--key KEYEXPR`
//! (default `evgest/cell1/**`; `evgest/*/action` for the actions of every cell),
//! `--count N` (exit after N samples; default: until SIGINT/SIGTERM).
//! It prints `robot_subscriber: ready (...)` on stderr once subscribed.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use zenoh::Wait;

struct Options {
    connect: Vec<String>,
    key: String,
    count: Option<u64>,
}

fn options() -> Result<Options, String> {
    let mut o = Options {
        connect: vec![],
        key: "evgest/cell1/**".into(),
        count: None,
    };
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().ok_or(format!("{a} needs a value"));
        match a.as_str() {
            "--connect" => o.connect.push(value()?),
            "--key" => o.key = value()?,
            "--count" => o.count = Some(value()?.parse().map_err(|e| format!("--count: {e}"))?),
            "-h" | "--help" => {
                println!("robot_subscriber [--connect ENDPOINT]... [--key KEYEXPR] [--count N]");
                std::process::exit(0);
            }
            _ => return Err(format!("unknown argument '{a}'")),
        }
    }
    if o.connect.is_empty() {
        o.connect.push("tcp/127.0.0.1:7447".into());
    }
    Ok(o)
}

fn run(o: Options) -> Result<(), String> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop)).map_err(|e| e.to_string())?;
    }
    // A peer that connects to the bridge (or to a router) and listens on nothing; no
    // multicast scouting, so it talks only to the endpoints named.
    let mut config = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: serde_json::Value| {
        c.insert_json5(k, &v.to_string())
            .map_err(|e| format!("config {k}: {e}"))
    };
    set(&mut config, "mode", "peer".into())?;
    set(
        &mut config,
        "connect/endpoints",
        serde_json::json!(o.connect),
    )?;
    set(&mut config, "listen/endpoints", serde_json::json!([]))?;
    set(&mut config, "scouting/multicast/enabled", false.into())?;
    let session = zenoh::open(config)
        .wait()
        .map_err(|e| format!("opening Zenoh: {e}"))?;
    let subscriber = session
        .declare_subscriber(o.key.clone())
        .wait()
        .map_err(|e| format!("subscribing to '{}': {e}", o.key))?;
    eprintln!(
        "robot_subscriber: ready (subscribed to {}, connecting to {:?})",
        o.key, o.connect
    );
    let mut seen = 0u64;
    while !stop.load(Ordering::Relaxed) && o.count.is_none_or(|n| seen < n) {
        let Some(sample) = subscriber
            .recv_timeout(Duration::from_millis(100))
            .map_err(|e| format!("receiving: {e}"))?
        else {
            continue;
        };
        let bytes = sample.payload().to_bytes();
        // The payload is JSON; anything else is printed as a string so nothing is lost.
        let payload = serde_json::from_slice::<serde_json::Value>(&bytes)
            .unwrap_or_else(|_| String::from_utf8_lossy(&bytes).into_owned().into());
        let received_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        let line = serde_json::json!({
            "key": sample.key_expr().as_str(),
            "payload": payload,
            "received_ns": received_ns,
        });
        println!("{line}");
        seen += 1;
    }
    drop(subscriber);
    session
        .close()
        .wait()
        .map_err(|e| format!("closing: {e}"))?;
    Ok(())
}

fn main() -> std::process::ExitCode {
    match options().and_then(run) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("robot_subscriber: error: {e}");
            std::process::ExitCode::from(2)
        }
    }
}
