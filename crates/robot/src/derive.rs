//! What the bridge derives from the raw stream, besides passing it on: the validated action
//! (`action`, from [`crate::validate::Validator`]) and the assembly plan's expected next step
//! (`next`, from [`crate::plan::PlanTracker`]). Both are off unless configured
//! (`--config FILE` with a `[validation]` section and a plan, or `--validate` / `--plan`).

use crate::payload::{ACTION_SCHEMA, ActionMsg, NEXT_SCHEMA, NextMsg, Source};
use crate::plan::{Plan, PlanTracker, Progress};
use crate::validate::{ValidationConfig, Validator};
use evgest_wire::Classification;

/// The payloads one classification gives, besides the raw one.
#[derive(Debug, Default)]
pub struct Derived {
    /// The validated action; `None` without validation or for another model's
    /// classification.
    pub action: Option<ActionMsg>,
    /// The plan's position and next step; `None` without a plan or when `action` is `None`.
    pub next: Option<NextMsg>,
    /// Not validated: it came from another model than the one followed (counted).
    pub other_model: bool,
    /// Validated with parameters tuned for another stride (counted; said once).
    pub other_stride: bool,
    /// The stream started over (time went back, or a new segment): the evidence and the
    /// plan's position were forgotten before this classification (counted).
    pub restarted: bool,
    /// What the operator should be told, each said once when it happens (a model newly
    /// followed, classes the plan does not know, another stride); the bridge logs them.
    pub notices: Vec<String>,
}

/// Turns each raw classification into optional `action` and `next` payloads. The bridge
/// calls it once per classification, in order, and publishes what it returns.
pub trait Derive {
    /// Takes the next classification and returns the payloads it gives, stamped
    /// `published_ns` (when the bridge puts them on Zenoh: wall clock, UNIX ns).
    fn push(&mut self, c: &Classification, published_ns: u64) -> Derived;
    /// Whether this gives `action` / `next` payloads (told in the status samples).
    fn publishes(&self) -> (bool, bool);
}

/// The raw stream only.
pub struct RawOnly;

impl Derive for RawOnly {
    fn push(&mut self, _: &Classification, _: u64) -> Derived {
        Derived::default()
    }
    fn publishes(&self) -> (bool, bool) {
        (false, false)
    }
}

/// How long the followed model may be silent before another model's stream is taken
/// (a swapped classifier), in wall-clock ns.
const SWITCH_AFTER_NS: u64 = 1_000_000_000;

/// Validation and, with a plan, next-step prediction on one model's stream.
///
/// The validator follows one model: with two classifiers side by side (A/B) it keeps the
/// first one's stream, and it takes another model's only when the followed one has been
/// silent for a second (a classifier swapped for a new model); then it starts over.
pub struct Validating {
    cell: String,
    validator: Validator,
    tracker: Option<PlanTracker>,
    model: Option<(String, u64)>,
    classes: Vec<String>,
    action_seq: u64,
    next_seq: u64,
    /// The stride last reported as not the one the parameters were tuned for.
    reported_stride: Option<u32>,
    /// The followed stream's segment and the end of its newest window.
    position: Option<(u32, i64)>,
    /// Notices since the last classification returned.
    notices: Vec<String>,
}

impl Validating {
    /// Validation with these parameters for `cell`, and next-step prediction when a plan
    /// is given; no model is followed until the first classification.
    pub fn new(cell: &str, validation: ValidationConfig, plan: Option<Plan>) -> Validating {
        Validating {
            cell: cell.to_string(),
            validator: Validator::new(validation),
            tracker: plan.map(PlanTracker::new),
            model: None,
            classes: Vec::new(),
            action_seq: 0,
            next_seq: 0,
            reported_stride: None,
            position: None,
            notices: Vec::new(),
        }
    }

    /// Starts the evidence and the plan over when the stream does (a new segment, or time
    /// that goes back: a restarted framer or acquire, a camera reset). Returns whether it did.
    fn follow_time(&mut self, c: &Classification) -> bool {
        let restarted = self
            .position
            .is_some_and(|(segment, t_end)| segment != c.segment || c.t_end < t_end);
        self.position = Some((c.segment, c.t_end));
        if restarted {
            self.validator.reset();
            if let Some(t) = &mut self.tracker {
                *t = PlanTracker::new(t.plan().clone());
            }
        }
        restarted
    }

    /// Is `c` from the model followed (taking a new one when the old one fell silent)?
    fn follows(&mut self, c: &Classification) -> bool {
        let model = c.model.as_str();
        match &mut self.model {
            Some((m, last)) if m == model => {
                *last = c.produced_ns;
                true
            }
            Some((_, last)) if c.produced_ns.saturating_sub(*last) < SWITCH_AFTER_NS => false,
            _ => {
                if self.model.is_some() {
                    self.notices.push(format!(
                        "validating the classifications of model '{model}' now; its evidence \
                         starts over"
                    ));
                    self.validator.reset();
                }
                self.model = Some((model.to_string(), c.produced_ns));
                true
            }
        }
    }

    fn check_classes(&mut self, c: &Classification) {
        let n = c.probabilities().len();
        if self.classes.len() == n
            && self
                .classes
                .iter()
                .zip(&c.class_names)
                .all(|(a, b)| a == b.as_str())
        {
            return;
        }
        self.classes = c.class_names[..n]
            .iter()
            .map(|s| s.as_str().to_string())
            .collect();
        if let Some(t) = &self.tracker
            && let Err(e) = t.plan().check_classes(&self.classes)
        {
            // Not fatal: a model swap may bring the classes back; the plan just cannot move.
            self.notices.push(format!("warning: {e}"));
        }
    }

    /// Is `c` at another stride than the parameters were tuned for? Said once per stride
    /// (the message is only made then, not for every classification).
    fn check_stride(&mut self, c: &Classification) -> bool {
        let config = self.validator.config();
        if c.stride == 0 || config.fits_stride(c.stride) {
            return false;
        }
        if self.reported_stride != Some(c.stride) {
            self.reported_stride = Some(c.stride);
            let why = config.stride_mismatch(c.stride).unwrap_or_default();
            self.notices.push(format!(
                "warning: {why} (each such classification is counted as \
                 validated_at_other_stride)"
            ));
        }
        true
    }
}

impl Derive for Validating {
    fn push(&mut self, c: &Classification, published_ns: u64) -> Derived {
        if !self.follows(c) {
            return Derived {
                other_model: true,
                notices: std::mem::take(&mut self.notices),
                ..Derived::default()
            };
        }
        let restarted = self.follow_time(c);
        self.check_classes(c);
        let other_stride = self.check_stride(c);
        let v = self.validator.push(c.t_end, c.probabilities());
        let action = v.state.name(&self.classes).to_string();
        let source = Source::new(c);
        let progress = match &mut self.tracker {
            Some(t) if v.changed => Some(t.observe(&action)),
            _ => None,
        };
        let next = self.tracker.as_ref().map(|t| {
            let p = t.position();
            let msg = NextMsg {
                schema: NEXT_SCHEMA,
                cell: self.cell.clone(),
                seq: self.next_seq,
                plan: t.plan().name.clone(),
                expected: p.expected_next,
                step_index: p.step_index,
                step: p.step,
                done: p.done,
                total: p.total,
                cycles: p.cycles,
                skipped_total: p.skipped_total,
                off_plan_total: p.off_plan_total,
                progress,
                changed: progress.is_some_and(|p| {
                    !matches!(
                        p,
                        Progress::Ignored | Progress::OffPlan | Progress::Repeated
                    )
                }),
                action: action.clone(),
                source: source.clone(),
                published_ns,
            };
            self.next_seq += 1;
            msg
        });
        let msg = ActionMsg {
            schema: ACTION_SCHEMA,
            cell: self.cell.clone(),
            seq: self.action_seq,
            uncertain: v.state.action().is_none(),
            action,
            confidence: v.confidence,
            since_us: v.since_us,
            t_us: c.t_end,
            changed: v.changed,
            source,
            published_ns,
        };
        self.action_seq += 1;
        Derived {
            action: Some(msg),
            next,
            other_model: false,
            other_stride,
            restarted,
            notices: std::mem::take(&mut self.notices),
        }
    }

    fn publishes(&self) -> (bool, bool) {
        (true, self.tracker.is_some())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::payload::tests::classification;
    use evgest_wire::Name;

    fn plan() -> Plan {
        Plan {
            name: "bracket".into(),
            steps: vec!["pick".into(), "place".into(), "screw".into()],
            cyclic: false,
            max_skip: 1,
            max_back: 1,
            ignore: vec!["idle".into()],
        }
    }

    fn validation() -> ValidationConfig {
        ValidationConfig {
            smoothing: 1,
            min_confidence: 0.6,
            min_dwell_ms: 200,
            stride: None,
        }
    }

    /// Feeds one label per 200 ms window and returns what came out.
    fn feed(d: &mut Validating, labels: &[usize]) -> Vec<Derived> {
        labels
            .iter()
            .enumerate()
            .map(|(i, &l)| {
                let mut c = classification(i as u64, l, 0.9);
                c.produced_ns = 1_000_000_000 + i as u64 * 200_000_000;
                d.push(&c, 0)
            })
            .collect()
    }

    #[test]
    fn actions_are_validated_and_the_plan_predicts_the_next_step() {
        let mut d = Validating::new("cell1", validation(), Some(plan()));
        assert_eq!(d.publishes(), (true, true));
        // pick ×4, place ×4 at 200 ms windows, dwell 200 ms.
        let out = feed(&mut d, &[1, 1, 1, 1, 2, 2, 2, 2]);
        let actions: Vec<&str> = out
            .iter()
            .map(|o| o.action.as_ref().unwrap().action.as_str())
            .collect();
        assert_eq!(actions[0], "uncertain", "{actions:?}");
        assert!(out[0].action.as_ref().unwrap().uncertain);
        let first_pick = actions.iter().position(|a| *a == "pick").unwrap();
        let first_place = actions.iter().position(|a| *a == "place").unwrap();
        assert!(first_pick < 4 && first_place >= 4, "{actions:?}");
        assert_eq!(actions[7], "place");
        assert!(out[first_pick].action.as_ref().unwrap().changed);
        let next: Vec<_> = out.iter().map(|o| o.next.clone().unwrap()).collect();
        assert_eq!(next[0].expected.as_deref(), Some("pick"));
        assert_eq!(next[first_pick].expected.as_deref(), Some("place"));
        assert_eq!(next[first_pick].progress, Some(Progress::Started));
        assert!(next[first_pick].changed && !next[first_pick + 1].changed);
        assert_eq!(next[first_place].expected.as_deref(), Some("screw"));
        assert_eq!(next[first_place].progress, Some(Progress::Advanced));
        assert_eq!((next[7].done, next[7].total), (2, 3));
        assert_eq!(
            next.iter().map(|n| n.seq).collect::<Vec<_>>(),
            (0..8).collect::<Vec<u64>>()
        );
    }

    #[test]
    fn a_second_model_is_ignored_until_the_first_falls_silent() {
        let mut d = Validating::new("cell1", validation(), None);
        let mut a = classification(0, 1, 0.9);
        a.produced_ns = 1_000_000_000;
        assert!(d.push(&a, 0).action.is_some());
        let mut b = classification(0, 2, 0.9);
        b.model = Name::new("model-b");
        b.produced_ns = 1_100_000_000;
        let skipped = d.push(&b, 0);
        assert!(skipped.action.is_none() && skipped.other_model);
        assert!(skipped.notices.is_empty());
        b.produced_ns = 2_500_000_000;
        let taken = d.push(&b, 0);
        assert!(
            taken.notices[0].contains("model 'model-b' now"),
            "{:?}",
            taken.notices
        );
        let out = taken.action.unwrap();
        assert_eq!(out.source.model, "model-b");
        assert!(d.next_seq == 0 && d.publishes() == (true, false));
    }

    #[test]
    fn a_stream_at_another_stride_than_tuned_for_is_flagged_but_still_validated() {
        let tuned = ValidationConfig {
            stride: Some(1),
            ..validation()
        };
        let mut d = Validating::new("cell1", tuned, None);
        // The test classifications come at stride 2.
        let out = d.push(&classification(0, 1, 0.9), 0);
        assert!(out.action.is_some() && out.other_stride);
        assert_eq!(out.notices.len(), 1, "said once: {:?}", out.notices);
        assert!(out.notices[0].contains("validated_at_other_stride"));
        let again = d.push(&classification(1, 1, 0.9), 0);
        assert!(again.other_stride && again.notices.is_empty());
        let mut at_1 = classification(1, 1, 0.9);
        at_1.stride = 1;
        let out = d.push(&at_1, 0);
        assert!(!out.other_stride && out.notices.is_empty());
        // A classifier that does not say its stride is not flagged.
        at_1.stride = 0;
        assert!(!d.push(&at_1, 0).other_stride);
        let mut untuned = Validating::new("cell1", validation(), None);
        assert!(!untuned.push(&classification(0, 1, 0.9), 0).other_stride);
    }

    #[test]
    fn validation_and_the_plan_start_over_when_the_stream_does() {
        let mut d = Validating::new("cell1", validation(), Some(plan()));
        let out = feed(&mut d, &[1, 1, 1, 1]);
        assert_eq!(out[3].action.as_ref().unwrap().action, "pick");
        assert!(out.iter().all(|o| !o.restarted));
        // A restarted acquire: time starts over (earlier than the last window's end).
        let mut c = classification(0, 1, 0.9);
        c.produced_ns = 3_000_000_000;
        let again = d.push(&c, 0);
        assert!(again.restarted);
        let action = again.action.unwrap();
        assert_eq!(action.action, "uncertain", "the evidence was forgotten");
        let next = again.next.unwrap();
        assert_eq!((next.expected.as_deref(), next.done), (Some("pick"), 0));
        // A new segment with time going on restarts too.
        let mut c = classification(1, 1, 0.9);
        c.produced_ns = 3_200_000_000;
        c.segment = 4;
        assert!(d.push(&c, 0).restarted);
        c.seq = 2;
        c.t_end += 200_000;
        c.produced_ns += 200_000_000;
        assert!(!d.push(&c, 0).restarted);
    }
}
