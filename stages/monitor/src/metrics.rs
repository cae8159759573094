//! `--prometheus ADDR`: the Prometheus text exposition of every stage's counters, gauges and
//! step-time histograms, served over HTTP at `/metrics`.

use crate::histogram::{BUCKETS, Histogram};
use crate::state::State;
use std::fmt::Write;
use std::sync::{Arc, Mutex};

/// How a gauge is read off a stage's stats.
type Gauge = fn(&evgest_wire::StageStats) -> f64;

fn esc(v: &str) -> String {
    v.replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

fn histogram(out: &mut String, name: &str, labels: &str, h: &Histogram) {
    for (b, c) in BUCKETS.iter().zip(h.counts) {
        let _ = writeln!(out, "{name}_bucket{{{labels},le=\"{b}\"}} {c}");
    }
    let _ = writeln!(out, "{name}_bucket{{{labels},le=\"+Inf\"}} {}", h.count);
    let _ = writeln!(out, "{name}_sum{{{labels}}} {}", h.sum);
    let _ = writeln!(out, "{name}_count{{{labels}}} {}", h.count);
}

/// The exposition of everything the monitor knows.
pub fn exposition(state: &State) -> String {
    let mut out = String::new();
    let stage_labels = |s: &evgest_wire::StageStats| {
        format!(
            "stage=\"{}\",instance=\"{}\",pid=\"{}\"",
            s.stage.name(),
            esc(s.instance.as_str()),
            s.pid
        )
    };
    let gauges: [(&str, &str, Gauge); 5] = [
        (
            "evgest_backlog",
            "Samples waiting at the stage's input.",
            |s| s.backlog as f64,
        ),
        (
            "evgest_lag_seconds",
            "Wall clock minus the arrival of the newest data the stage processed.",
            |s| s.lag_us as f64 / 1e6,
        ),
        (
            "evgest_input_rate",
            "Items in per second (events, frames) over the last interval.",
            |s| s.rate_in as f64,
        ),
        (
            "evgest_output_rate",
            "Items out per second (batches, frames, classifications).",
            |s| s.rate_out as f64,
        ),
        (
            "evgest_stage_up",
            "1 for a stage that reported in the last stats interval.",
            |_| 1.0,
        ),
    ];
    for (name, help, f) in gauges {
        let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} gauge");
        for s in state.stages.values() {
            let _ = writeln!(out, "{name}{{{}}} {}", stage_labels(s), f(s));
        }
    }
    let _ = writeln!(
        out,
        "# HELP evgest_dropped_total Data a stage lost, by reason (the drop_* counters)."
    );
    let _ = writeln!(out, "# TYPE evgest_dropped_total counter");
    for s in state.stages.values() {
        for c in s
            .counters()
            .iter()
            .filter(|c| evgest_pipeline::stats::is_drop(c.name.as_str()))
        {
            let reason = c
                .name
                .as_str()
                .trim_start_matches(evgest_pipeline::stats::DROP_PREFIX);
            let _ = writeln!(
                out,
                "evgest_dropped_total{{{},reason=\"{reason}\"}} {}",
                stage_labels(s),
                c.value
            );
        }
    }
    let _ = writeln!(
        out,
        "# HELP evgest_items_total What a stage counted, by counter (events, frames, ...)."
    );
    let _ = writeln!(out, "# TYPE evgest_items_total counter");
    for s in state.stages.values() {
        for c in s
            .counters()
            .iter()
            .filter(|c| !evgest_pipeline::stats::is_drop(c.name.as_str()))
        {
            let _ = writeln!(
                out,
                "evgest_items_total{{{},counter=\"{}\"}} {}",
                stage_labels(s),
                c.name.as_str(),
                c.value
            );
        }
    }
    let _ = writeln!(
        out,
        "# HELP evgest_step_duration_seconds Time of one step in one processing cycle (the paper's steps)."
    );
    let _ = writeln!(out, "# TYPE evgest_step_duration_seconds histogram");
    for ((stage, instance, step), h) in &state.steps {
        histogram(
            &mut out,
            "evgest_step_duration_seconds",
            &format!(
                "stage=\"{stage}\",instance=\"{}\",step=\"{step}\"",
                esc(instance)
            ),
            h,
        );
    }
    let _ = writeln!(
        out,
        "# HELP evgest_classifications_total Classifications by model and label."
    );
    let _ = writeln!(out, "# TYPE evgest_classifications_total counter");
    for ((model, label), n) in &state.per_model_label {
        let _ = writeln!(
            out,
            "evgest_classifications_total{{model=\"{}\",label=\"{}\"}} {n}",
            esc(model),
            esc(label)
        );
    }
    let _ = writeln!(
        out,
        "# HELP evgest_classification_latency_seconds From the arrival of a window's newest data to its classification."
    );
    let _ = writeln!(
        out,
        "# TYPE evgest_classification_latency_seconds histogram"
    );
    for (model, h) in &state.latency {
        histogram(
            &mut out,
            "evgest_classification_latency_seconds",
            &format!("model=\"{}\"", esc(model)),
            h,
        );
    }
    let _ = writeln!(
        out,
        "# HELP evgest_class_probability The latest probability of each class, by model."
    );
    let _ = writeln!(out, "# TYPE evgest_class_probability gauge");
    for (model, c) in &state.latest_by_model {
        for (i, p) in c.probabilities().iter().enumerate() {
            let _ = writeln!(
                out,
                "evgest_class_probability{{model=\"{}\",class=\"{}\"}} {p}",
                esc(model),
                esc(c.class_names[i].as_str())
            );
        }
    }
    out
}

/// Serves `/metrics` from a thread until the process ends; the address it listens on.
pub fn serve(
    addr: std::net::SocketAddr,
    state: Arc<Mutex<State>>,
) -> anyhow::Result<std::net::SocketAddr> {
    let server = tiny_http::Server::http(addr).map_err(|e| {
        anyhow::anyhow!(
            "cannot serve Prometheus metrics on {addr}: {e}; pass another --prometheus address"
        )
    })?;
    let bound = server
        .server_addr()
        .to_ip()
        .ok_or_else(|| anyhow::anyhow!("the metrics server has no IP address"))?;
    std::thread::spawn(move || {
        for request in server.incoming_requests() {
            let response = if request.url() == "/metrics" {
                let body = exposition(&state.lock().unwrap());
                let header = tiny_http::Header::from_bytes(
                    "Content-Type",
                    "text/plain; version=0.0.4; charset=utf-8",
                )
                .unwrap();
                tiny_http::Response::from_string(body).with_header(header)
            } else {
                tiny_http::Response::from_string("evgest-monitor: metrics are at /metrics\n")
                    .with_status_code(404)
            };
            let _ = request.respond(response);
        }
    });
    Ok(bound)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_is_cumulative() {
        let mut h = Histogram::default();
        h.observe(3e-5);
        h.observe(2.0);
        assert_eq!(h.counts[0], 0);
        assert_eq!(h.counts[2], 1);
        assert_eq!(h.counts[15], 1);
        assert_eq!(h.count, 2);
        let mut out = String::new();
        histogram(&mut out, "x", "a=\"b\"", &h);
        assert!(out.contains("x_bucket{a=\"b\",le=\"+Inf\"} 2"));
    }

    #[test]
    fn label_values_are_escaped() {
        assert_eq!(esc("a\"b\\c"), "a\\\"b\\\\c");
    }
}
