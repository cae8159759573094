//! `evgest-monitor bench`: the end-to-end benchmark. Starts acquire, framer and classifier as
//! separate processes, feeds them a replay (as fast as asked) or a synthetic load, and
//! reports throughput, latency, CPU, peak memory and drops of every process.

use anyhow::{Context, Result, bail};
use evgest_pipeline::ipc;
use evgest_pipeline::report::total_drops;
use evgest_pipeline::wire::StageStats;
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

#[derive(clap::Args, Clone, Debug)]
pub struct BenchArgs {
    /// Recordings to replay (default: the four bundled EDAT24 recordings), looped.
    #[arg(long, num_args = 1.., value_name = "RECORDING")]
    pub replay: Vec<PathBuf>,
    /// Replay speed (1 = real time).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Instead of a replay: synthetic events at this rate (events/s) through `loadgen`.
    #[arg(long)]
    pub rate: Option<f64>,
    /// Synthetic load pattern: uniform or bursty.
    #[arg(long, default_value = "uniform")]
    pub pattern: String,
    /// How long to measure, seconds.
    #[arg(long, default_value_t = 20.0)]
    pub duration_s: f64,
    /// Classifier stride (1 = 93 % overlap).
    #[arg(long, default_value_t = 1)]
    pub stride: usize,
    #[arg(long, default_value = "models/evgest-default/evgest-default.onnx")]
    pub model: PathBuf,
    /// Also write the results as JSON here.
    #[arg(long)]
    pub json_out: Option<PathBuf>,
}

struct Proc {
    name: &'static str,
    child: Child,
}

fn sibling(name: &str) -> Result<PathBuf> {
    let p = std::env::current_exe()?.with_file_name(name);
    if !p.exists() {
        bail!(
            "{} is missing: build the workspace (cargo build --release --workspace)",
            p.display()
        );
    }
    Ok(p)
}

fn start(name: &'static str, args: &[String]) -> Result<Proc> {
    let mut child = Command::new(sibling(name)?)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("starting {name}"))?;
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if line.contains(": ready") {
                let _ = tx.send(());
            }
        }
    });
    rx.recv_timeout(Duration::from_secs(30))
        .with_context(|| format!("{name} did not become ready"))?;
    Ok(Proc { name, child })
}

/// utime + stime of a process, seconds.
fn cpu_s(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let fields: Vec<&str> = stat
        .rsplit(')')
        .next()
        .unwrap_or("")
        .split_whitespace()
        .collect();
    let ticks: f64 = fields.get(11).and_then(|v| v.parse().ok()).unwrap_or(0.0)
        + fields
            .get(12)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(0.0);
    ticks / 100.0
}

/// A `/proc/<pid>/status` field in kB (VmHWM = peak RSS).
fn status_kb(pid: u32, field: &str) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap_or_default()
        .lines()
        .find(|l| l.starts_with(field))
        .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}

fn pct(sorted: &[u64], p: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    sorted[((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1]
}

pub fn run(args: BenchArgs) -> Result<()> {
    let prefix = format!("evgest-bench-{}", std::process::id());
    let port = std::net::UdpSocket::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let addr = format!("127.0.0.1:{port}");
    let common = [
        "--ipc-prefix".to_string(),
        prefix.clone(),
        "--stats-interval-ms".into(),
        "500".into(),
    ];
    let with = |extra: &[&str]| -> Vec<String> {
        extra
            .iter()
            .map(|s| s.to_string())
            .chain(common.iter().cloned())
            .collect()
    };
    let mut procs = vec![
        start("evgest-acquire", &with(&["--bind", &addr]))?,
        start("evgest-framer", &with(&[]))?,
        start(
            "evgest-classifier",
            &with(&[
                "--model",
                args.model.to_str().unwrap(),
                "--stride",
                &args.stride.to_string(),
            ]),
        )?,
    ];
    let names = ipc::Names::new(&prefix);
    let node = ipc::node("evgest-bench")?;
    let classes = ipc::classifications_receiver(&node, &names)?;
    let stats = ipc::stats_receiver(&node, &names)?;
    let cpu0: Vec<f64> = procs.iter().map(|p| cpu_s(p.child.id())).collect();
    let input: Vec<String> = match args.rate {
        Some(rate) => vec![
            "loadgen".into(),
            "--rate".into(),
            rate.to_string(),
            "--pattern".into(),
            args.pattern.clone(),
            "--duration-s".into(),
            args.duration_s.to_string(),
            "--to".into(),
            addr.clone(),
        ],
        None => {
            let recs: Vec<String> = if args.replay.is_empty() {
                ["idle", "pick", "place", "screw"]
                    .iter()
                    .map(|c| format!("data/edat24/{c}/{c}_example_events.npy"))
                    .collect()
            } else {
                args.replay
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect()
            };
            [
                vec![
                    "replay".to_string(),
                    "--loop".into(),
                    "--speed".into(),
                    args.speed.to_string(),
                    "--to".into(),
                    addr.clone(),
                ],
                recs,
            ]
            .concat()
        }
    };
    let mut feeder = Command::new(sibling("evgest-acquire")?)
        .args(&input)
        .stderr(Stdio::null())
        .spawn()?;
    let started = Instant::now();
    let mut latencies = Vec::new();
    let mut last: BTreeMap<u32, StageStats> = BTreeMap::new();
    let mut first: BTreeMap<u32, StageStats> = BTreeMap::new();
    while started.elapsed().as_secs_f64() < args.duration_s {
        while let Some(c) = classes.receive()? {
            latencies.push(c.payload().latency_us);
        }
        while let Some(s) = stats.receive()? {
            first.entry(s.payload().stage.0).or_insert(*s.payload());
            last.insert(s.payload().stage.0, *s.payload());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let wall = started.elapsed().as_secs_f64();
    let _ = feeder.kill();
    let _ = feeder.wait();
    let cpu: Vec<f64> = procs
        .iter()
        .zip(&cpu0)
        .map(|(p, c0)| (cpu_s(p.child.id()) - c0) / wall * 100.0)
        .collect();
    let rss: Vec<u64> = procs
        .iter()
        .map(|p| status_kb(p.child.id(), "VmHWM:"))
        .collect();
    for p in &mut procs {
        let _ = Command::new("kill")
            .args(["-TERM", &p.child.id().to_string()])
            .status();
        let _ = p.child.wait();
    }
    latencies.sort_unstable();
    let delta = |stage: u32, counter: &str| {
        let a = first
            .get(&stage)
            .and_then(|s| s.counter(counter))
            .unwrap_or(0);
        let b = last
            .get(&stage)
            .and_then(|s| s.counter(counter))
            .unwrap_or(0);
        b.saturating_sub(a)
    };
    let interval = |stage: u32| {
        let (a, b) = (
            first.get(&stage).map(|s| s.produced_ns),
            last.get(&stage).map(|s| s.produced_ns),
        );
        a.zip(b)
            .map(|(a, b)| (b.saturating_sub(a)) as f64 / 1e9)
            .filter(|d| *d > 0.0)
            .unwrap_or(wall)
    };
    let result = serde_json::json!({
        "input": input.join(" "),
        "duration_s": wall,
        "stride": args.stride,
        "events_per_s": delta(1, "events") as f64 / interval(1),
        "frames_per_s": delta(2, "frames") as f64 / interval(2),
        "classifications_per_s": delta(3, "classifications") as f64 / interval(3),
        "latency_us": {"p50": pct(&latencies, 0.5), "p99": pct(&latencies, 0.99), "max": latencies.last().copied().unwrap_or(0), "n": latencies.len()},
        "processes": procs.iter().enumerate().map(|(i, p)| serde_json::json!({
            "name": p.name, "cpu_percent": cpu[i], "peak_rss_kb": rss[i],
            "drops": last.get(&(i as u32 + 1)).map(total_drops).unwrap_or(0),
        })).collect::<Vec<_>>(),
        "udp_lost": last.get(&1).and_then(|s| s.counter("drop_udp_lost")).unwrap_or(0),
    });
    println!(
        "evgest end-to-end benchmark: {}",
        result["input"].as_str().unwrap()
    );
    println!(
        "  {:.0} events/s, {:.1} frames/s, {:.1} classifications/s over {:.1} s",
        result["events_per_s"].as_f64().unwrap(),
        result["frames_per_s"].as_f64().unwrap(),
        result["classifications_per_s"].as_f64().unwrap(),
        wall
    );
    println!(
        "  latency, last event of a frame at the socket → its classification: p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms ({} classifications)",
        pct(&latencies, 0.5) as f64 / 1e3,
        pct(&latencies, 0.99) as f64 / 1e3,
        latencies.last().copied().unwrap_or(0) as f64 / 1e3,
        latencies.len()
    );
    for (i, p) in procs.iter().enumerate() {
        println!(
            "  {:<18} CPU {:>5.1} %   peak RSS {:>6.1} MB   drops {}",
            p.name,
            cpu[i],
            rss[i] as f64 / 1024.0,
            result["processes"][i]["drops"]
        );
    }
    println!("  UDP datagrams lost: {}", result["udp_lost"]);
    if let Some(p) = &args.json_out {
        std::fs::write(p, serde_json::to_string_pretty(&result)?)?;
    }
    Ok(())
}
