//! Machine-readable forms of what crosses the pipeline: one JSON object per sample, as the
//! monitor's `--json` writes them (one per line) for scripts and tests.

use evgest_wire::{Classification, StageStats};
use serde_json::{Map, Value, json};

/// A stats sample as JSON: `{"type":"stats","stage":...,"counters":{...},"timings":{...}}`.
pub fn stats_json(s: &StageStats) -> Value {
    let counters: Map<String, Value> = s
        .counters()
        .iter()
        .map(|c| (c.name.as_str().to_string(), json!(c.value)))
        .collect();
    let timings: Map<String, Value> = s
        .timings()
        .iter()
        .map(|t| {
            (
                t.name.as_str().to_string(),
                json!({"count": t.count, "p50_us": t.p50_us, "p99_us": t.p99_us,
                       "max_us": t.max_us, "mean_us": t.mean_us}),
            )
        })
        .collect();
    json!({
        "type": "stats",
        "stage": s.stage.name(),
        "instance": s.instance.as_str(),
        "pid": s.pid,
        "seq": s.seq,
        "produced_ns": s.produced_ns,
        "interval_ms": s.interval_ms,
        "backlog": s.backlog,
        "lag_us": s.lag_us,
        "rate_in": s.rate_in,
        "rate_out": s.rate_out,
        "drops": total_drops(s),
        "counters": counters,
        "timings": timings,
    })
}

/// Counters named `drop_*` are data the stage lost; this is their sum.
pub fn total_drops(s: &StageStats) -> u64 {
    s.counters()
        .iter()
        .filter(|c| crate::stats::is_drop(c.name.as_str()))
        .map(|c| c.value)
        .sum()
}

/// A classification as JSON.
pub fn classification_json(c: &Classification) -> Value {
    let probabilities: Map<String, Value> = c
        .probabilities()
        .iter()
        .enumerate()
        .map(|(i, p)| (c.class_names[i].as_str().to_string(), json!(p)))
        .collect();
    json!({
        "type": "classification",
        "model": c.model.as_str(),
        "seq": c.seq,
        "label": c.label_name(),
        "probabilities": probabilities,
        "first_frame": c.first_frame,
        "last_frame": c.last_frame,
        "t_start": c.t_start,
        "t_end": c.t_end,
        "inference_us": c.inference_us,
        "latency_us": c.latency_us,
        "produced_ns": c.produced_ns,
    })
}
