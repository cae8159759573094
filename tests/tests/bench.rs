//! The end-to-end benchmark command and the load generator work through the real processes
//! and the real UDP path (what they measure is reported in docs/PERFORMANCE.md, not tested).

use evgest_tests::*;

#[test]
fn bench_with_a_synthetic_load_reports_every_process() {
    let out = temp_dir("bench").join("bench.json");
    let text = run(
        "evgest-monitor",
        &[
            "bench",
            "--rate",
            "1e6",
            "--duration-s",
            "4",
            "--warmup-s",
            "2",
            "--json-out",
            out.to_str().unwrap(),
        ],
    );
    assert!(
        text.contains("events/s") && text.contains("peak RSS"),
        "{text}"
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let rate = r["events_per_s"].as_f64().unwrap();
    assert!(
        (0.8e6..1.2e6).contains(&rate),
        "the load generator sends about 1 Mev/s: {rate}"
    );
    assert!(r["classifications_per_s"].as_f64().unwrap() > 5.0);
    assert!(r["latency_us"]["n"].as_u64().unwrap() > 10);
    // The warm-up's classifications are not measured: 4 s of them, not 6.
    assert_eq!(r["warmup_s"].as_f64(), Some(2.0));
    let measured = r["classifications_per_s"].as_f64().unwrap() * r["duration_s"].as_f64().unwrap();
    let n = r["latency_us"]["n"].as_u64().unwrap() as f64;
    assert!(
        n < 1.25 * measured,
        "{n} latencies for {measured:.0} classifications in the measured time"
    );
    let procs = r["processes"].as_array().unwrap();
    assert_eq!(
        procs
            .iter()
            .map(|p| p["name"].as_str().unwrap())
            .collect::<Vec<_>>(),
        ["evgest-acquire", "evgest-framer", "evgest-classifier"]
    );
    for p in procs {
        assert!(p["peak_rss_kb"].as_u64().unwrap() > 1000, "{p}");
    }
}

/// Runs `evgest-monitor bench` with a light synthetic load at stride 2 and `extra`;
/// returns what it printed and its JSON.
fn bench_light(extra: &[&str], json: &std::path::Path) -> (String, serde_json::Value) {
    let mut args = vec!["bench", "--rate", "2e5", "--stride", "2", "--warmup-s", "0"];
    args.extend(extra);
    args.extend(["--json-out", json.to_str().unwrap()]);
    let text = run("evgest-monitor", &args);
    let r = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    (text, r)
}

#[test]
fn bench_runs_pipelines_side_by_side_and_searches_the_largest_number() {
    let dir = temp_dir("bench-many");
    let (text, r) = bench_light(
        &["--pipelines", "2", "--duration-s", "3"],
        &dir.join("two.json"),
    );
    assert!(text.contains("2 pipelines: lost"), "{text}");
    let each = r["per_pipeline"].as_array().unwrap();
    assert_eq!(each.len(), 2);
    // Each pipeline has its own feeder on its own port, and classifies its own stream.
    assert_ne!(each[0]["input"], each[1]["input"]);
    for p in each {
        assert!(p["classifications_per_s"].as_f64().unwrap() > 1.0, "{p}");
        let rate = p["events_per_s"].as_f64().unwrap();
        assert!(
            (1.5e5..2.5e5).contains(&rate),
            "one feeder's rate each: {rate}"
        );
    }
    // The search tries 1, then 2, and names the largest that passed (what passes depends
    // on the machine; that it searches does not).
    let (text, r) = bench_light(
        &["--find-max", "2", "--duration-s", "2"],
        &dir.join("search.json"),
    );
    assert!(
        text.contains("largest number of pipelines with nothing lost"),
        "{text}"
    );
    let tried: Vec<u64> = r["trials"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["pipelines"].as_u64().unwrap())
        .collect();
    assert!(tried == [1, 2] || tried == [1], "{tried:?}");
    assert!(r["largest"].as_u64().unwrap() <= 2);
}
