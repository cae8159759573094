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
