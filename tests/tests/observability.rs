//! Seeing the back-pressure: the per-cycle trace recorded by the monitor, the plots drawn
//! from it, and Prometheus metrics scraped over HTTP and parsed by a Prometheus parser.

use evgest_tests::*;
use std::io::{Read, Write};
use std::net::TcpStream;

fn scrape(addr: &str) -> String {
    let mut s = TcpStream::connect(addr).unwrap();
    write!(
        s,
        "GET /metrics HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut response = String::new();
    s.read_to_string(&mut response).unwrap();
    let (head, body) = response.split_once("\r\n\r\n").unwrap();
    assert!(head.starts_with("HTTP/1.1 200"), "{head}");
    assert!(
        head.to_ascii_lowercase()
            .contains("content-type: text/plain; version=0.0.4"),
        "{head}"
    );
    body.to_string()
}

#[test]
fn trace_plots_and_prometheus_metrics() {
    let prefix = unique_prefix("observe");
    let udp = format!("127.0.0.1:{}", free_port());
    let http = format!(
        "127.0.0.1:{}",
        std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port()
    );
    let dir = temp_dir("observe");
    let trace = dir.join("trace.csv");
    let common = [
        "--ipc-prefix",
        prefix.as_str(),
        "--stats-interval-ms",
        "200",
    ];
    let monitor = Stage::start(
        "evgest-monitor",
        &[
            &[
                "--record",
                trace.to_str().unwrap(),
                "--prometheus",
                http.as_str(),
            ][..],
            &common,
        ]
        .concat(),
    );
    let acquire = Stage::start(
        "evgest-acquire",
        &[&["--bind", udp.as_str()][..], &common].concat(),
    );
    let framer = Stage::start("evgest-framer", &common);
    let classifier = Stage::start(
        "evgest-classifier",
        &[&["--stride", "1"][..], &common].concat(),
    );
    run(
        "evgest-acquire",
        &[
            "replay",
            recording("pick").to_str().unwrap(),
            recording("place").to_str().unwrap(),
            "--to",
            &udp,
            "--speed",
            "2",
        ],
    );
    std::thread::sleep(std::time::Duration::from_millis(800));

    let body = scrape(&http);
    let lines: Vec<std::io::Result<String>> = body.lines().map(|l| Ok(l.to_string())).collect();
    let scrape =
        prometheus_parse::Scrape::parse(lines.into_iter()).expect("valid Prometheus text format");
    let find = |metric: &str, label: &str, value: &str| {
        scrape
            .samples
            .iter()
            .filter(|s| s.metric == metric && s.labels.get(label) == Some(value))
            .collect::<Vec<_>>()
    };
    let gauge = |s: &prometheus_parse::Sample| match s.value {
        prometheus_parse::Value::Gauge(v)
        | prometheus_parse::Value::Counter(v)
        | prometheus_parse::Value::Untyped(v) => v,
        _ => panic!("not a scalar: {s:?}"),
    };
    for stage in ["acquire", "framer", "classifier"] {
        assert_eq!(
            find("evgest_stage_up", "stage", stage).len(),
            1,
            "{stage} is up"
        );
        assert!(
            !find("evgest_dropped_total", "stage", stage).is_empty(),
            "{stage} exports its drop counters"
        );
    }
    // pick (118 558 events) and place (221 217), every one counted.
    let events = find("evgest_items_total", "counter", "events");
    assert!(
        events
            .iter()
            .any(|s| s.labels.get("stage") == Some("framer") && gauge(s) == 339_775.0),
        "{events:?}"
    );
    let steps = find("evgest_step_duration_seconds", "step", "classification");
    let Some(prometheus_parse::Value::Histogram(buckets)) = steps.first().map(|s| &s.value) else {
        panic!("classification step histogram missing: {steps:?}");
    };
    assert!(
        buckets.windows(2).all(|w| w[0].count <= w[1].count),
        "buckets are cumulative"
    );
    assert!(
        buckets.last().unwrap().count > 10.0,
        "one observation per classification cycle"
    );
    let total: f64 = scrape
        .samples
        .iter()
        .filter(|s| s.metric == "evgest_classifications_total")
        .map(gauge)
        .sum();
    assert!(total >= 20.0, "classifications counted by label: {total}");

    for s in [classifier, framer, acquire] {
        s.stop();
    }
    monitor.stop();

    // The trace: a row per step of every cycle of every stage.
    let csv = std::fs::read_to_string(&trace).unwrap();
    assert!(csv.starts_with("wall_s,stage,instance,pid,cycle,backlog,lag_us,step,us"));
    for step in [
        "acquire,acquire",
        "framer,framer",
        "classifier,evgest-default",
    ] {
        assert!(csv.contains(step), "trace rows of {step}");
    }
    let classification_rows = csv
        .lines()
        .filter(|l| l.contains(",classification,"))
        .count();
    assert!(
        classification_rows >= 30,
        "{classification_rows} classifier cycles"
    );

    let out = dir.join("plots");
    run(
        "evgest-monitor",
        &[
            "plot",
            trace.to_str().unwrap(),
            trace.to_str().unwrap(),
            "--labels",
            "a,b",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    for png in ["steps.png", "queue.png", "cycle.png"] {
        let bytes = std::fs::read(out.join(png)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{png}");
    }
    let (code, text) = run_status(
        "evgest-monitor",
        &["plot", "/nonexistent.csv", "--out", out.to_str().unwrap()],
    );
    assert_eq!(code, 2);
    assert!(text.contains("/nonexistent.csv"), "{text}");
}
