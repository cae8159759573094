//! What the monitor knows: the latest stats of every stage, classifications, totals.

use crate::histogram::Histogram;
use evgest_pipeline::report::total_drops;
use evgest_wire::{Classification, Frame, StageStats, TraceRecord, now_ns};
use std::collections::{BTreeMap, VecDeque};
use std::fmt::Write;
use std::time::Duration;

/// Labels kept for the timeline.
pub const TIMELINE: usize = 120;

#[derive(Default)]
pub struct State {
    /// Latest stats per (stage, pid).
    pub stages: BTreeMap<(u32, u32), StageStats>,
    pub latest: Option<Classification>,
    pub timeline: VecDeque<(String, f32)>,
    pub classifications: u64,
    pub per_label: BTreeMap<String, u64>,
    pub per_model: BTreeMap<String, u64>,
    pub per_model_label: BTreeMap<(String, String), u64>,
    pub latest_by_model: BTreeMap<String, Classification>,
    /// Per-cycle step times from the trace, by (stage, instance, step).
    pub steps: BTreeMap<(String, String, String), Histogram>,
    /// Classification latency by model.
    pub latency: BTreeMap<String, Histogram>,
    /// The newest grey TBR image: (width, height, pixels, frame index).
    pub picture: Option<(u16, u16, Vec<u8>, u64)>,
}

/// A stage that has not reported for this long is gone from the view.
const STALE_NS: u64 = 5_000_000_000;

impl State {
    pub fn stats(&mut self, s: StageStats) {
        self.stages.insert((s.stage.0, s.pid), s);
    }

    /// Forgets stages that stopped reporting (a killed or stopped process).
    pub fn prune(&mut self) {
        let now = now_ns();
        self.stages
            .retain(|_, s| now.saturating_sub(s.produced_ns) < STALE_NS);
    }

    pub fn trace(&mut self, r: &TraceRecord) {
        for (step, us) in r.steps() {
            let key = (
                r.stage.name().to_string(),
                r.instance.as_str().to_string(),
                step.to_string(),
            );
            self.steps.entry(key).or_default().observe(us as f64 / 1e6);
        }
    }

    pub fn frame(&mut self, f: &Frame) {
        let h = &f.header;
        self.picture = Some((h.tbr_width, h.tbr_height, f.tbr_pixels().to_vec(), h.index));
    }

    pub fn classification(&mut self, c: Classification) {
        self.classifications += 1;
        let model = c.model.as_str().to_string();
        *self
            .per_model_label
            .entry((model.clone(), c.label_name().to_string()))
            .or_default() += 1;
        self.latency
            .entry(model.clone())
            .or_default()
            .observe(c.latency_us as f64 / 1e6);
        self.latest_by_model.insert(model, c);
        let label = c.label_name().to_string();
        *self.per_label.entry(label.clone()).or_default() += 1;
        *self
            .per_model
            .entry(c.model.as_str().to_string())
            .or_default() += 1;
        let p = c.probabilities()[c.label as usize];
        self.timeline.push_back((label, p));
        while self.timeline.len() > TIMELINE {
            self.timeline.pop_front();
        }
        self.latest = Some(c);
    }

    /// The stage that limits the pipeline: the one with the largest backlog, then lag.
    pub fn bottleneck(&self) -> Option<(u32, u32)> {
        self.stages
            .iter()
            .filter(|(_, s)| s.backlog > 1 || s.lag_us > 500_000)
            .max_by_key(|(_, s)| (s.backlog, s.lag_us))
            .map(|(k, _)| *k)
    }

    pub fn status_line(&self) -> String {
        let mut line = String::new();
        for s in self.stages.values() {
            let _ = write!(
                line,
                "{}[{}] in {:.0}/s out {:.0}/s backlog {} lag {:.1} ms drops {} | ",
                s.stage.name(),
                s.pid,
                s.rate_in,
                s.rate_out,
                s.backlog,
                s.lag_us as f64 / 1e3,
                total_drops(s)
            );
        }
        match &self.latest {
            Some(c) => {
                let _ = write!(
                    line,
                    "latest: {} ({:.2}) frames {}..{} by {}",
                    c.label_name(),
                    c.probabilities()[c.label as usize],
                    c.first_frame,
                    c.last_frame,
                    c.model.as_str()
                );
            }
            None => line.push_str("no classification yet"),
        }
        line
    }

    pub fn summary(&self, elapsed: Duration) -> String {
        let mut s = format!(
            "evgest-monitor: summary after {:.1} s: {} classifications",
            elapsed.as_secs_f64(),
            self.classifications
        );
        for (label, n) in &self.per_label {
            let _ = write!(s, ", {label} {n}");
        }
        for st in self.stages.values() {
            let drops: Vec<String> = st
                .counters()
                .iter()
                .filter(|c| evgest_pipeline::stats::is_drop(c.name.as_str()) && c.value > 0)
                .map(|c| format!("{} {}", c.name.as_str(), c.value))
                .collect();
            let _ = write!(
                s,
                "\n  {}[{}] {}: drops {}",
                st.stage.name(),
                st.pid,
                st.instance.as_str(),
                if drops.is_empty() {
                    "none".to_string()
                } else {
                    drops.join(", ")
                }
            );
        }
        s
    }
}
