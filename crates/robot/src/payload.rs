//! What the bridge publishes: one JSON object per Zenoh sample. Every payload names its
//! schema and version in `schema` (`evgest-<kind>/<major>`); the JSON Schema files in
//! `crates/robot/schema/` describe them, and a test checks every payload against its schema.
//! A new optional field keeps the major version; removing or changing a field bumps it.

use crate::plan::Progress;
use evgest_wire::Classification;
use serde::Serialize;
use serde::ser::SerializeMap;

/// The `schema` of a [`ClassificationMsg`]: payload kind and major version.
pub const CLASSIFICATION_SCHEMA: &str = "evgest-classification/1";
/// The `schema` of an [`ActionMsg`]: payload kind and major version.
pub const ACTION_SCHEMA: &str = "evgest-action/1";
/// The `schema` of a [`NextMsg`]: payload kind and major version.
pub const NEXT_SCHEMA: &str = "evgest-next/1";
/// The `schema` of a [`StatusMsg`]: payload kind and major version.
pub const STATUS_SCHEMA: &str = "evgest-status/1";

/// The JSON Schema file of a payload kind (`classification`, `action`, `next`, `status`),
/// for recorders and viewers that want the schema with the data (MCAP, Foxglove).
pub fn schema_file(kind: &str) -> Option<&'static str> {
    Some(match kind {
        "classification" => include_str!("../schema/classification.schema.json"),
        "action" => include_str!("../schema/action.schema.json"),
        "next" => include_str!("../schema/next.schema.json"),
        "status" => include_str!("../schema/status.schema.json"),
        _ => return None,
    })
}

/// Class name → probability, serialised as a JSON object in the model's class order.
#[derive(Clone, Debug, PartialEq)]
pub struct Probabilities(pub Vec<(String, f32)>);

impl Serialize for Probabilities {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

/// The window a classification was made on: frame indices and sensor time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Window {
    /// Index of the window's first frame (inclusive).
    pub first_frame: u64,
    /// Index of the window's last frame (inclusive).
    pub last_frame: u64,
    /// Sensor time of the window's start, µs.
    pub t_start_us: i64,
    /// Sensor time of the window's end (exclusive), µs.
    pub t_end_us: i64,
    /// New frames per classification (the classifier's stride): a window overlaps the
    /// previous one by `window - stride` frames; omitted when the classifier did not say.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stride: Option<u32>,
}

/// `<prefix>/<cell>/classification`: every raw classification, as the classifier made it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClassificationMsg {
    /// Payload kind and major version: [`CLASSIFICATION_SCHEMA`].
    pub schema: &'static str,
    /// The work cell (the bridge's `--cell`).
    pub cell: String,
    /// The classifier's sequence number (per model; starts at 0 when a classifier starts).
    pub seq: u64,
    /// The most probable class.
    pub label: String,
    /// The label's probability.
    pub confidence: f32,
    /// Class name to probability (softmax output; they sum to 1).
    pub probabilities: Probabilities,
    /// The class names in the model's order.
    pub classes: Vec<String>,
    /// The classified window.
    pub window: Window,
    /// The model's name (from its sidecar).
    pub model: String,
    /// Time spent in the network, µs.
    pub inference_us: u32,
    /// From the window's end (sensor time, mapped to the wall clock by the framer) to the
    /// classification, µs.
    pub latency_us: u64,
    /// When the classifier published it (wall clock, UNIX ns).
    pub produced_ns: u64,
    /// When the bridge put it on Zenoh (wall clock, UNIX ns).
    pub published_ns: u64,
}

impl ClassificationMsg {
    /// The payload for classification `c` in `cell`, put on Zenoh at `published_ns`
    /// (wall clock, UNIX ns).
    pub fn new(cell: &str, c: &Classification, published_ns: u64) -> ClassificationMsg {
        let probs = c.probabilities();
        let classes: Vec<String> = c.class_names[..probs.len()]
            .iter()
            .map(|n| n.as_str().to_string())
            .collect();
        ClassificationMsg {
            schema: CLASSIFICATION_SCHEMA,
            cell: cell.to_string(),
            seq: c.seq,
            label: c.label_name().to_string(),
            confidence: probs.get(c.label as usize).copied().unwrap_or(0.0),
            probabilities: Probabilities(
                classes.iter().cloned().zip(probs.iter().copied()).collect(),
            ),
            classes,
            window: window(c),
            model: c.model.as_str().to_string(),
            inference_us: c.inference_us,
            latency_us: c.latency_us,
            produced_ns: c.produced_ns,
            published_ns,
        }
    }
}

/// The window `c` was made on; a stride of 0 (not said) is left out.
pub(crate) fn window(c: &Classification) -> Window {
    Window {
        first_frame: c.first_frame,
        last_frame: c.last_frame,
        t_start_us: c.t_start,
        t_end_us: c.t_end,
        stride: (c.stride > 0).then_some(c.stride),
    }
}

/// The classification an action or next step was derived from.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Source {
    /// The classification's `seq`: its classifier's sequence number.
    pub seq: u64,
    /// The model that made it.
    pub model: String,
    /// Its most probable class (the raw label).
    pub label: String,
    /// The window it was made on.
    pub window: Window,
    /// When the classifier published it (wall clock, UNIX ns).
    pub produced_ns: u64,
}

impl Source {
    /// The source record of classification `c`.
    pub fn new(c: &Classification) -> Source {
        Source {
            seq: c.seq,
            model: c.model.as_str().to_string(),
            label: c.label_name().to_string(),
            window: window(c),
            produced_ns: c.produced_ns,
        }
    }
}

/// `<prefix>/<cell>/action`: the validated action, one per classification.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ActionMsg {
    /// Payload kind and major version: [`ACTION_SCHEMA`].
    pub schema: &'static str,
    /// The work cell (the bridge's `--cell`).
    pub cell: String,
    /// Action samples this bridge published before this one.
    pub seq: u64,
    /// A class name, or `uncertain` when no action is trustworthy now.
    pub action: String,
    /// True exactly when `action` is `uncertain`.
    pub uncertain: bool,
    /// Smoothed probability of the action (of the best class when uncertain).
    pub confidence: f32,
    /// Sensor time (µs) since when this action (or uncertainty) holds.
    pub since_us: i64,
    /// Sensor time (µs) of this step: the end of the classified window.
    pub t_us: i64,
    /// The action differs from the previous sample's.
    pub changed: bool,
    /// The raw classification this sample was derived from.
    pub source: Source,
    /// When the bridge put it on Zenoh (wall clock, UNIX ns).
    pub published_ns: u64,
}

/// `<prefix>/<cell>/next`: where the assembly plan stands and the step expected next, one
/// per classification (so a controller that subscribes late knows at once). The position
/// and the totals start over when the stream does (`Derived::restarted`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NextMsg {
    /// Payload kind and major version: [`NEXT_SCHEMA`].
    pub schema: &'static str,
    /// The work cell (the bridge's `--cell`).
    pub cell: String,
    /// Next samples this bridge published before this one.
    pub seq: u64,
    /// The plan's name.
    pub plan: String,
    /// The action to prepare for; `null` when a non-cyclic plan is at its last step.
    pub expected: Option<String>,
    /// 0-based index of the step in progress; `null` before the first step.
    pub step_index: Option<usize>,
    /// The step in progress; `null` before the first step.
    pub step: Option<String>,
    /// Steps done of the plan, counting the one in progress, of `total`.
    pub done: usize,
    /// Steps in the plan (at least 1).
    pub total: usize,
    /// Completed runs through a cyclic plan.
    pub cycles: u64,
    /// Steps left out so far.
    pub skipped_total: u64,
    /// Actions that fitted nowhere in the plan so far.
    pub off_plan_total: u64,
    /// What the validated action did to the plan in this sample (`{"kind": "advanced"}`,
    /// `{"kind": "skipped", "steps": 1}`, ...); `null` when the action did not change.
    pub progress: Option<Progress>,
    /// The plan's position moved with this sample.
    pub changed: bool,
    /// The validated action the position is based on (a class name or `uncertain`).
    pub action: String,
    /// The raw classification this sample was derived from.
    pub source: Source,
    /// When the bridge put it on Zenoh (wall clock, UNIX ns).
    pub published_ns: u64,
}

/// Samples published per key.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Published {
    /// Samples put on `<prefix>/<cell>/classification`.
    pub classification: u64,
    /// Samples put on `<prefix>/<cell>/action`.
    pub action: u64,
    /// Samples put on `<prefix>/<cell>/next`.
    pub next: u64,
    /// Samples put on `<prefix>/<cell>/status`.
    pub status: u64,
}

/// Data the bridge lost, by cause (the same numbers as its `drop_*` stats counters).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Drops {
    /// Zenoh refused a put.
    pub zenoh_put: u64,
    /// Classifications missing from the classifier's sequence (the bridge fell behind).
    pub ipc_gaps: u64,
}

/// Classifications the validated stream treated differently (the same numbers as the
/// bridge's stats counters of those names).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ValidationCounts {
    /// Published raw but not validated: another model than the one followed (A/B).
    pub not_validated_other_model: u64,
    /// Validated with parameters tuned for another classifier stride.
    pub validated_at_other_stride: u64,
}

/// The newest classification the bridge saw.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LastSeen {
    /// The classification's `seq`: its classifier's sequence number.
    pub seq: u64,
    /// The model that made it.
    pub model: String,
    /// Its most probable class.
    pub label: String,
    /// Wall-clock time since the classifier produced it, ms.
    pub age_ms: u64,
}

/// `<prefix>/<cell>/status`: the bridge's liveness and counters, about once a second and
/// once more with `state: "stopping"` when it stops.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StatusMsg {
    /// Payload kind and major version: [`STATUS_SCHEMA`].
    pub schema: &'static str,
    /// The work cell (the bridge's `--cell`).
    pub cell: String,
    /// `running`, or `stopping` in the last sample.
    pub state: &'static str,
    /// Status samples this bridge published before this one.
    pub seq: u64,
    /// The bridge's process id.
    pub pid: u32,
    /// The bridge's Zenoh id.
    pub zid: String,
    /// The bridge's Zenoh mode: `peer`, `client` or `router`.
    pub mode: String,
    /// Time since the bridge started, ms.
    pub uptime_ms: u64,
    /// Zenoh peers connected to the bridge now.
    pub peers: usize,
    /// Zenoh routers connected to the bridge now.
    pub routers: usize,
    /// Classifications received from the classifier.
    pub received: u64,
    /// Samples put on each key so far.
    pub published: Published,
    /// Data lost so far, by cause.
    pub drops: Drops,
    /// Validated actions are published on `<prefix>/<cell>/action`.
    pub action_enabled: bool,
    /// The plan's next step is published on `<prefix>/<cell>/next`.
    pub next_enabled: bool,
    /// Present when `action` is published.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub validation: Option<ValidationCounts>,
    /// The newest classification seen; `null` before the first.
    pub last_classification: Option<LastSeen>,
    /// When the bridge put it on Zenoh (wall clock, UNIX ns).
    pub published_ns: u64,
}

/// A made-up classification for tests of code built on these payloads (here, the
/// bridge's and the monitor's).
#[doc(hidden)]
pub mod fixture {
    use evgest_wire::{Classification, MAX_CLASSES, Name};

    /// A classification as the classifier makes it.
    pub fn classification(seq: u64, label: usize, p: f32) -> Classification {
        let names = ["idle", "pick", "place", "screw"];
        let mut class_names = [Name::default(); MAX_CLASSES];
        let mut probabilities = [0.0; MAX_CLASSES];
        for (i, n) in names.iter().enumerate() {
            class_names[i] = Name::new(n);
            probabilities[i] = if i == label { p } else { (1.0 - p) / 3.0 };
        }
        Classification {
            first_frame: seq * 2,
            last_frame: seq * 2 + 14,
            t_start: seq as i64 * 200_000,
            t_end: seq as i64 * 200_000 + 1_500_000,
            n_classes: 4,
            label: label as u32,
            probabilities,
            class_names,
            model: Name::new("evgest-default"),
            inference_us: 12_000,
            stride: 2,
            segment: 0,
            _reserved: 0,
            latency_us: 15_000,
            produced_ns: 1_700_000_000_000_000_000 + seq,
            seq,
        }
    }
}

/// The payload tests, and the payloads other modules' tests build on.
#[cfg(test)]
pub mod tests {
    pub use super::fixture::classification;
    use super::*;

    #[test]
    fn classification_payload_keeps_the_class_order() {
        let m = ClassificationMsg::new("cell1", &classification(7, 3, 0.91), 5);
        let json = serde_json::to_string(&m).unwrap();
        let at = |k: &str| json.find(&format!("\"{k}\":0.")).unwrap();
        assert!(
            at("idle") < at("pick") && at("pick") < at("place") && at("place") < at("screw"),
            "class order kept: {json}"
        );
        let v: serde_json::Value = serde_json::from_str(&json).unwrap();
        assert_eq!(v["schema"], CLASSIFICATION_SCHEMA);
        assert_eq!(v["label"], "screw");
        assert_eq!(v["seq"], 7);
        assert!((v["confidence"].as_f64().unwrap() - 0.91).abs() < 1e-6);
        assert_eq!(v["window"]["last_frame"], 28);
        assert_eq!(v["classes"][3], "screw");
    }

    fn schema(kind: &str) -> serde_json::Value {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("schema");
        crate::schema_check::load(&dir, kind)
    }

    fn assert_valid(kind: &str, payload: &impl Serialize) {
        let v = serde_json::to_value(payload).unwrap();
        let errors = crate::schema_check::check(&schema(kind), &v, true);
        assert!(errors.is_empty(), "{kind}: {errors:#?}\n{v:#}");
        assert_eq!(v["schema"], format!("evgest-{kind}/1"));
    }

    /// A running cell's status sample, with `last` as its newest classification.
    pub fn status(last: Option<LastSeen>) -> StatusMsg {
        StatusMsg {
            schema: STATUS_SCHEMA,
            cell: "cell1".into(),
            state: "running",
            seq: 3,
            pid: 42,
            zid: "3d36ab930b5c8c0fbaa37a6701c0ab92".into(),
            mode: "peer".into(),
            uptime_ms: 3000,
            peers: 1,
            routers: 0,
            received: 10,
            published: Published {
                classification: 10,
                action: 10,
                next: 10,
                status: 3,
            },
            drops: Drops::default(),
            action_enabled: true,
            next_enabled: true,
            validation: Some(ValidationCounts {
                not_validated_other_model: 0,
                validated_at_other_stride: 4,
            }),
            last_classification: last,
            published_ns: 1_700_000_000_000_000_000,
        }
    }

    #[test]
    fn every_payload_kind_matches_its_schema() {
        use crate::derive::{Derive, Validating};
        assert_valid(
            "classification",
            &ClassificationMsg::new("cell1", &classification(7, 3, 0.91), 5),
        );
        let plan = crate::plan::Plan {
            name: "bracket".into(),
            steps: vec!["pick".into(), "place".into(), "screw".into()],
            cyclic: true,
            max_skip: 1,
            max_back: 1,
            ignore: vec!["idle".into()],
        };
        let mut d = Validating::new(
            "cell1",
            crate::validate::ValidationConfig::default(),
            Some(plan),
        );
        // Uncertain at first, then pick, place, screw, pick again: every kind of progress.
        let mut kinds = std::collections::BTreeSet::new();
        for (i, label) in [1, 1, 1, 1, 0, 2, 2, 2, 2, 3, 3, 3, 3, 1, 1, 1, 1]
            .into_iter()
            .enumerate()
        {
            let mut c = classification(i as u64, label, 0.95);
            c.produced_ns = 1_000_000_000 * (i as u64 + 1);
            let out = d.push(&c, 9);
            assert_valid("action", out.action.as_ref().unwrap());
            let next = out.next.unwrap();
            if let Some(p) = next.progress {
                kinds.insert(
                    serde_json::to_value(p).unwrap()["kind"]
                        .as_str()
                        .unwrap()
                        .to_string(),
                );
            }
            assert_valid("next", &next);
        }
        assert!(
            kinds.contains("started") && kinds.contains("advanced"),
            "{kinds:?}"
        );
        assert_valid("status", &status(None));
        let last = LastSeen {
            seq: 9,
            model: "evgest-default".into(),
            label: "pick".into(),
            age_ms: 20,
        };
        assert_valid(
            "status",
            &StatusMsg {
                state: "stopping",
                ..status(Some(last))
            },
        );
    }

    #[test]
    fn the_schema_check_finds_what_is_wrong() {
        let m = ClassificationMsg::new("cell1", &classification(7, 3, 0.91), 5);
        let mut v = serde_json::to_value(&m).unwrap();
        v.as_object_mut().unwrap().remove("seq");
        v["confidence"] = serde_json::json!(1.5);
        v["window"]["first_frame"] = serde_json::json!("zero");
        v["probabilities"]["idle"] = serde_json::json!(-0.1);
        v["extra"] = serde_json::json!(1);
        v["schema"] = serde_json::json!("evgest-classification/2");
        let errors = crate::schema_check::check(&schema("classification"), &v, true);
        for want in [
            "seq",
            "confidence",
            "first_frame",
            "idle",
            "extra",
            "schema",
        ] {
            assert!(
                errors.iter().any(|e| e.contains(want)),
                "{want} not found in {errors:#?}"
            );
        }
        // Open schemas: an unknown field is fine for a consumer (not strict).
        v = serde_json::to_value(&m).unwrap();
        v["extra"] = serde_json::json!(1);
        assert!(crate::schema_check::check(&schema("classification"), &v, false).is_empty());
    }
}
