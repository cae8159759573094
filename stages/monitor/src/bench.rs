//! `evgest-monitor bench`: the end-to-end benchmark. Starts acquire, framer and classifier as
//! separate processes, feeds them a replay (as fast as asked) or a synthetic load, and
//! reports throughput, latency, CPU, peak memory and drops of every process.

use anyhow::{Context, Result, bail};
use evgest_pipeline::ipc;
use evgest_pipeline::report::total_drops;
use evgest_wire::StageStats;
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
    /// The replay's `--max-datagram-span-us`: how much sensor time one datagram may pack
    /// (it is sent at its newest event's time, so its oldest comes that much late).
    #[arg(long, default_value_t = 10_000, value_name = "US")]
    pub max_datagram_span_us: i64,
    /// Instead of a replay: synthetic events at this rate (events/s) through `loadgen`.
    #[arg(long)]
    pub rate: Option<f64>,
    /// Synthetic load pattern: uniform or bursty.
    #[arg(long, default_value = "uniform")]
    pub pattern: String,
    /// How long to measure, seconds.
    #[arg(long, default_value_t = 20.0)]
    pub duration_s: f64,
    /// How long to run before measuring, seconds: the framer waits its largest grace for
    /// late events until it has measured the stream for one bucket (10 s), which begins a
    /// few seconds after the stages start; the default covers both. Drops count from the
    /// start.
    #[arg(long, default_value_t = 1.5 * evgest_pipeline::late_grace::BUCKET.as_secs_f64(), value_name = "S")]
    pub warmup_s: f64,
    /// Classifier stride (1 = 93 % overlap).
    #[arg(long, default_value_t = 1)]
    pub stride: usize,
    #[arg(long, default_value = "models/evgest-default/evgest-default.onnx")]
    pub model: PathBuf,
    /// Also write the results as JSON here.
    #[arg(long)]
    pub json_out: Option<PathBuf>,
    /// Independent pipelines side by side (each its own prefix, port and looped feeder).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..))]
    pub pipelines: u16,
    /// Find the largest number of pipelines, up to this, with nothing lost and every
    /// pipeline's p99 latency within --max-p99-ms.
    #[arg(long, value_name = "N")]
    pub find_max: Option<usize>,
    /// The latency bound of --find-max, ms.
    #[arg(long, default_value_t = 100.0, value_name = "MS")]
    pub max_p99_ms: f64,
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

/// One pipeline under test: its stages, its feeder and what the bench reads of it.
struct Pipeline {
    procs: Vec<Proc>,
    feeder: Child,
    input: Vec<String>,
    classes: ipc::Receiver<evgest_wire::Classification, ()>,
    stats: ipc::Receiver<StageStats, ()>,
    cpu0: Vec<f64>,
    latencies: Vec<u64>,
    first: BTreeMap<u32, StageStats>,
    last: BTreeMap<u32, StageStats>,
}

impl Pipeline {
    /// Starts acquire, framer and classifier under a prefix of their own, on a port of
    /// their own, and their feeder.
    fn start(
        args: &BenchArgs,
        node: &iceoryx2::node::Node<ipc::Service>,
        k: usize,
    ) -> Result<Pipeline> {
        let prefix = format!("evgest-bench-{}-{k}", std::process::id());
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
        let procs = vec![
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
        let classes = ipc::classifications_receiver(node, &names)?;
        let stats = ipc::stats_receiver(node, &names)?;
        let cpu0: Vec<f64> = procs.iter().map(|p| cpu_s(p.child.id())).collect();
        let input = feeder_args(args, &addr);
        let feeder = Command::new(sibling("evgest-acquire")?)
            .args(&input)
            .stderr(Stdio::null())
            .spawn()?;
        Ok(Pipeline {
            procs,
            feeder,
            input,
            classes,
            stats,
            cpu0,
            latencies: Vec::new(),
            first: BTreeMap::new(),
            last: BTreeMap::new(),
        })
    }

    fn poll(&mut self) -> Result<()> {
        while let Some(c) = self.classes.receive()? {
            self.latencies.push(c.payload().latency_us);
        }
        while let Some(s) = self.stats.receive()? {
            self.first
                .entry(s.payload().stage.0)
                .or_insert(*s.payload());
            self.last.insert(s.payload().stage.0, *s.payload());
        }
        Ok(())
    }

    /// Forgets what the warm-up measured: latencies, CPU and rates count from now (the
    /// drop counters stay whole, from the stages' start).
    fn start_measuring(&mut self) {
        self.latencies.clear();
        self.first.clear();
        self.cpu0 = self.procs.iter().map(|p| cpu_s(p.child.id())).collect();
    }

    /// Stops the feeder and the stages; the results as JSON.
    fn finish(mut self, args: &BenchArgs, wall: f64) -> serde_json::Value {
        let _ = self.feeder.kill();
        let _ = self.feeder.wait();
        let cpu: Vec<f64> = self
            .procs
            .iter()
            .zip(&self.cpu0)
            .map(|(p, c0)| (cpu_s(p.child.id()) - c0) / wall * 100.0)
            .collect();
        let rss: Vec<u64> = self
            .procs
            .iter()
            .map(|p| status_kb(p.child.id(), "VmHWM:"))
            .collect();
        for p in &mut self.procs {
            let _ = Command::new("kill")
                .args(["-TERM", &p.child.id().to_string()])
                .status();
            let _ = p.child.wait();
        }
        self.latencies.sort_unstable();
        let (first, last) = (&self.first, &self.last);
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
        let latencies = &self.latencies;
        serde_json::json!({
            "input": self.input.join(" "),
            "duration_s": wall,
            "warmup_s": args.warmup_s,
            "stride": args.stride,
            "events_per_s": delta(1, "events") as f64 / interval(1),
            "frames_per_s": delta(2, "frames") as f64 / interval(2),
            "classifications_per_s": delta(3, "classifications") as f64 / interval(3),
            "latency_us": {"p50": pct(latencies, 0.5), "p99": pct(latencies, 0.99), "max": latencies.last().copied().unwrap_or(0), "n": latencies.len()},
            "processes": self.procs.iter().enumerate().map(|(i, p)| serde_json::json!({
                "name": p.name, "cpu_percent": cpu[i], "peak_rss_kb": rss[i],
                "drops": last.get(&(i as u32 + 1)).map(total_drops).unwrap_or(0),
                "drop_counters": last.get(&(i as u32 + 1)).map(nonzero_drops).unwrap_or_default(),
            })).collect::<Vec<_>>(),
            "cpu_percent": cpu.iter().sum::<f64>(),
            "udp_lost": last.get(&1).and_then(|s| s.counter("drop_udp_lost")).unwrap_or(0),
        })
    }
}

/// What feeds a pipeline: a looped replay, or `loadgen`.
fn feeder_args(args: &BenchArgs, addr: &str) -> Vec<String> {
    match args.rate {
        Some(rate) => vec![
            "loadgen".into(),
            "--rate".into(),
            rate.to_string(),
            "--pattern".into(),
            args.pattern.clone(),
            "--duration-s".into(),
            (args.warmup_s + args.duration_s + 30.0).to_string(),
            "--to".into(),
            addr.to_string(),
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
                    "--max-datagram-span-us".into(),
                    args.max_datagram_span_us.to_string(),
                    "--to".into(),
                    addr.to_string(),
                ],
                recs,
            ]
            .concat()
        }
    }
}

/// Runs `n` pipelines side by side for the measuring time; one result per pipeline.
fn trial(args: &BenchArgs, n: usize) -> Result<Vec<serde_json::Value>> {
    let node = ipc::node("evgest-bench")?;
    let mut pipelines = Vec::with_capacity(n);
    for k in 0..n {
        pipelines.push(Pipeline::start(args, &node, k)?);
    }
    poll_for(&mut pipelines, args.warmup_s)?;
    for p in &mut pipelines {
        p.start_measuring();
    }
    let started = Instant::now();
    poll_for(&mut pipelines, args.duration_s)?;
    let wall = started.elapsed().as_secs_f64();
    Ok(pipelines
        .into_iter()
        .map(|p| p.finish(args, wall))
        .collect())
}

/// Takes in what the pipelines publish for `seconds`.
fn poll_for(pipelines: &mut [Pipeline], seconds: f64) -> Result<()> {
    let started = Instant::now();
    while started.elapsed().as_secs_f64() < seconds {
        for p in pipelines.iter_mut() {
            p.poll()?;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(())
}

/// The drop counters of a stage that are not 0, by name: what a "lost" is made of.
fn nonzero_drops(s: &StageStats) -> serde_json::Map<String, serde_json::Value> {
    s.counters()
        .iter()
        .filter(|c| evgest_pipeline::stats::is_drop(c.name.as_str()) && c.value > 0)
        .map(|c| (c.name.as_str().to_string(), c.value.into()))
        .collect()
}

/// Lost anything: a drop counter of a stage or a UDP datagram.
fn lost(r: &serde_json::Value) -> u64 {
    let drops: u64 = r["processes"]
        .as_array()
        .map(|a| a.iter().filter_map(|p| p["drops"].as_u64()).sum())
        .unwrap_or(0);
    drops + r["udp_lost"].as_u64().unwrap_or(0)
}

/// A trial's summary over its pipelines: loss, worst p99, CPU per pipeline.
fn summary(n: usize, results: &[serde_json::Value]) -> serde_json::Value {
    let worst_p99 = results
        .iter()
        .filter_map(|r| r["latency_us"]["p99"].as_u64())
        .max()
        .unwrap_or(0);
    let cpu: f64 = results
        .iter()
        .filter_map(|r| r["cpu_percent"].as_f64())
        .sum::<f64>()
        / n.max(1) as f64;
    serde_json::json!({
        "pipelines": n,
        "lost": results.iter().map(lost).sum::<u64>(),
        "worst_p99_us": worst_p99,
        "classifications_per_s": results.iter().filter_map(|r| r["classifications_per_s"].as_f64()).sum::<f64>(),
        "cpu_percent_per_pipeline": cpu,
        "per_pipeline": results,
    })
}

pub fn run(args: BenchArgs) -> Result<()> {
    if let Some(most) = args.find_max {
        return find_max(&args, most);
    }
    let n = usize::from(args.pipelines);
    let results = trial(&args, n)?;
    if n > 1 {
        let s = summary(n, &results);
        print_summary(&s, args.max_p99_ms);
        if let Some(p) = &args.json_out {
            std::fs::write(p, serde_json::to_string_pretty(&s)?)?;
        }
        return Ok(());
    }
    let result = &results[0];
    let wall = result["duration_s"].as_f64().unwrap_or(0.0);
    let ms = |key: &str| result["latency_us"][key].as_f64().unwrap_or(0.0) / 1e3;
    println!(
        "evgest end-to-end benchmark: {}",
        result["input"].as_str().unwrap()
    );
    println!(
        "  {:.0} events/s, {:.1} frames/s, {:.1} classifications/s over {:.1} s (after {:.0} s of warm-up)",
        result["events_per_s"].as_f64().unwrap(),
        result["frames_per_s"].as_f64().unwrap(),
        result["classifications_per_s"].as_f64().unwrap(),
        wall,
        args.warmup_s
    );
    println!(
        "  latency, a window's end (sensor time, on the wall clock) → its classification: p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms ({} classifications)",
        ms("p50"),
        ms("p99"),
        ms("max"),
        result["latency_us"]["n"]
    );
    for p in result["processes"].as_array().into_iter().flatten() {
        println!(
            "  {:<18} CPU {:>5.1} %   peak RSS {:>6.1} MB   drops {}",
            p["name"].as_str().unwrap_or(""),
            p["cpu_percent"].as_f64().unwrap_or(0.0),
            p["peak_rss_kb"].as_f64().unwrap_or(0.0) / 1024.0,
            p["drops"]
        );
    }
    println!("  UDP datagrams lost: {}", result["udp_lost"]);
    if let Some(p) = &args.json_out {
        std::fs::write(p, serde_json::to_string_pretty(result)?)?;
    }
    Ok(())
}

/// The largest number of pipelines, up to `most`, with nothing lost and every pipeline's
/// p99 latency within `--max-p99-ms`: doubling, then halving the interval between the last
/// number that passed and the first that failed.
fn find_max(args: &BenchArgs, most: usize) -> Result<()> {
    let limit_us = (args.max_p99_ms * 1e3) as u64;
    let mut trials = Vec::new();
    let mut run_one = |n: usize| -> Result<bool> {
        let s = summary(n, &trial(args, n)?);
        print_summary(&s, args.max_p99_ms);
        let ok = s["lost"].as_u64() == Some(0)
            && s["worst_p99_us"].as_u64().unwrap_or(u64::MAX) <= limit_us;
        trials.push(s);
        Ok(ok)
    };
    let (mut good, mut bad) = (0, None);
    let mut n = 1;
    loop {
        let tried = n.min(most);
        if run_one(tried)? {
            good = tried;
            if tried == most {
                break;
            }
            n *= 2;
        } else {
            bad = Some(tried);
            break;
        }
    }
    if let Some(mut bad) = bad {
        while bad - good > 1 {
            let mid = (good + bad) / 2;
            if run_one(mid)? {
                good = mid;
            } else {
                bad = mid;
            }
        }
    }
    println!(
        "largest number of pipelines with nothing lost and p99 ≤ {} ms: {good} (of at most {most})",
        args.max_p99_ms
    );
    if let Some(p) = &args.json_out {
        let json = serde_json::json!({"largest": good, "most": most, "max_p99_ms": args.max_p99_ms, "trials": trials});
        std::fs::write(p, serde_json::to_string_pretty(&json)?)?;
    }
    Ok(())
}

fn print_summary(s: &serde_json::Value, max_p99_ms: f64) {
    let p99_ms = s["worst_p99_us"].as_f64().unwrap_or(0.0) / 1e3;
    // What was lost, by stage and counter, summed over the pipelines.
    let mut lost: BTreeMap<String, u64> = BTreeMap::new();
    for pipeline in s["per_pipeline"].as_array().into_iter().flatten() {
        for p in pipeline["processes"].as_array().into_iter().flatten() {
            for (counter, n) in p["drop_counters"].as_object().into_iter().flatten() {
                *lost
                    .entry(format!("{} {counter}", p["name"].as_str().unwrap_or("?")))
                    .or_default() += n.as_u64().unwrap_or(0);
            }
        }
        if let Some(n) = pipeline["udp_lost"].as_u64().filter(|n| *n > 0) {
            *lost.entry("UDP datagrams".into()).or_default() += n;
        }
    }
    println!(
        "  {:>3} pipelines: lost {:>6}, worst p99 {:>7.1} ms{}, {:>6.1} classifications/s in all, CPU {:>5.1} % per pipeline",
        s["pipelines"],
        s["lost"],
        p99_ms,
        if p99_ms > max_p99_ms { " (over)" } else { "" },
        s["classifications_per_s"].as_f64().unwrap_or(0.0),
        s["cpu_percent_per_pipeline"].as_f64().unwrap_or(0.0)
    );
    if !lost.is_empty() {
        let parts: Vec<String> = lost.iter().map(|(k, n)| format!("{k} {n}")).collect();
        println!("        lost: {}", parts.join(", "));
    }
}
