//! Scoring a continuous stream the way a robot lives it: actions start and stop, and the
//! robot must hear each one soon after it starts, be told nothing wrong meanwhile, and say
//! when it is unsure.
//!
//! A stream's ground truth is a list of labelled stretches; contiguous stretches of one
//! class are one *episode* (an action repeated back to back is one thing to the robot). For
//! every episode but a stream's first (whose onset the window has not seen filling), the
//! *onset-to-decision latency* is the time from its start to the first validated decision
//! of its class, made before it ended or within `grace` after (a decision for an action
//! that just ended is late, not wrong); an episode with none is *missed*. A *trigger* is a
//! validated decision of an action other than the last one decided (uncertain in between
//! does not count); it is *false* when it names neither the action being performed nor the
//! one just before it, if that ended within `grace`. *Flicker* is every trigger, right or wrong. *Uncertain time*
//! is the share of the stream, from its first decision to its last, during which the
//! newest validated decision was uncertain. The raw stream is scored window by window at
//! each window's end, as [`crate::evaluate::score`] does.

use crate::evaluate::{Decision, Truth, truth_at};
use serde::Serialize;

/// The counts of one stream or of many, added up; [`Tally::summary`] gives the figures.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tally {
    /// Sensor time covered by decisions, µs.
    pub span_us: i64,
    /// Raw decisions made inside a labelled stretch.
    pub windows: usize,
    /// Those whose label was the action being performed.
    pub windows_correct: usize,
    /// Episodes scored (every episode but each stream's first).
    pub episodes: usize,
    /// Onset-to-decision latency of each episode that was heard, ms.
    pub latencies_ms: Vec<f64>,
    /// Episodes with no validated decision of their class in time.
    pub missed: usize,
    /// Validated decisions of a new action.
    pub triggers: usize,
    /// Those naming an action neither performed nor just ended.
    pub false_triggers: usize,
    /// Sensor time during which the newest validated decision was uncertain, µs.
    pub uncertain_us: i64,
}

/// The figures a robot cares about, from a [`Tally`].
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct OnlineSummary {
    /// Minutes of stream scored.
    pub minutes: f64,
    /// Share of raw windows whose label was the action being performed at their end.
    pub raw_accuracy: f64,
    /// Raw windows scored.
    pub windows: usize,
    /// Episodes scored.
    pub episodes: usize,
    /// Median onset-to-decision latency of the episodes heard, ms (`None`: none heard).
    pub onset_p50_ms: Option<f64>,
    /// Its 95th percentile, ms.
    pub onset_p95_ms: Option<f64>,
    /// Episodes never heard in time.
    pub missed: usize,
    /// Their share of the episodes.
    pub missed_share: f64,
    /// Validated decisions of a wrong action, per minute.
    pub false_triggers_per_min: f64,
    /// Validated changes of action, per minute.
    pub flicker_per_min: f64,
    /// Share of the time the validated output was uncertain.
    pub uncertain_share: f64,
}

/// Contiguous stretches of one class joined into episodes, in order.
pub fn episodes(truth: &[Truth]) -> Vec<Truth> {
    let mut out: Vec<Truth> = Vec::new();
    for t in truth {
        match out.last_mut() {
            Some(last) if last.class == t.class && last.t_end == t.t_start => last.t_end = t.t_end,
            _ => out.push(t.clone()),
        }
    }
    out
}

impl Tally {
    /// Scores one stream: its raw and validated decisions in time order, its ground truth,
    /// and how late (µs) a decision for an action that just ended may come.
    pub fn of_stream(
        raw: &[Decision],
        validated: &[Decision],
        truth: &[Truth],
        grace_us: i64,
    ) -> Tally {
        let mut t = Tally::default();
        for d in raw {
            if let Some(gt) = truth_at(truth, d.t) {
                t.windows += 1;
                t.windows_correct += (d.label == Some(gt)) as usize;
            }
        }
        let eps = episodes(truth);
        for e in eps.iter().skip(1) {
            t.episodes += 1;
            let heard = validated
                .iter()
                .find(|d| d.t >= e.t_start && d.t < e.t_end + grace_us && d.label == Some(e.class));
            match heard {
                Some(d) => t.latencies_ms.push((d.t - e.t_start) as f64 / 1e3),
                None => t.missed += 1,
            }
        }
        // The episode before the one under way at `at`, if it ended within the grace.
        let just_ended = |class: usize, at: i64| {
            let now = eps.iter().position(|e| e.t_start <= at && at < e.t_end);
            let before = match now {
                Some(i) => i.checked_sub(1),
                None => eps.iter().rposition(|e| e.t_end <= at),
            };
            before.is_some_and(|i| eps[i].class == class && at < eps[i].t_end + grace_us)
        };
        let mut last_action = None;
        for d in validated {
            let Some(l) = d.label else { continue };
            if last_action == Some(l) {
                continue;
            }
            last_action = Some(l);
            t.triggers += 1;
            if truth_at(truth, d.t) != Some(l) && !just_ended(l, d.t) {
                t.false_triggers += 1;
            }
        }
        if let (Some(first), Some(last)) = (validated.first(), validated.last()) {
            t.span_us = last.t - first.t;
        }
        for pair in validated.windows(2) {
            if pair[0].label.is_none() {
                t.uncertain_us += pair[1].t - pair[0].t;
            }
        }
        t
    }

    /// Adds another stream's counts.
    pub fn add(&mut self, other: &Tally) {
        self.span_us += other.span_us;
        self.windows += other.windows;
        self.windows_correct += other.windows_correct;
        self.episodes += other.episodes;
        self.latencies_ms.extend_from_slice(&other.latencies_ms);
        self.missed += other.missed;
        self.triggers += other.triggers;
        self.false_triggers += other.false_triggers;
        self.uncertain_us += other.uncertain_us;
    }

    /// The figures: shares, rates per minute and latency percentiles.
    pub fn summary(&self) -> OnlineSummary {
        let minutes = self.span_us as f64 / 60e6;
        let per_min = |n: usize| {
            if minutes > 0.0 {
                n as f64 / minutes
            } else {
                0.0
            }
        };
        let share = |a: f64, b: f64| if b > 0.0 { a / b } else { 0.0 };
        let mut lat = self.latencies_ms.clone();
        lat.sort_by(f64::total_cmp);
        OnlineSummary {
            minutes,
            raw_accuracy: share(self.windows_correct as f64, self.windows as f64),
            windows: self.windows,
            episodes: self.episodes,
            onset_p50_ms: percentile(&lat, 0.5),
            onset_p95_ms: percentile(&lat, 0.95),
            missed: self.missed,
            missed_share: share(self.missed as f64, self.episodes as f64),
            false_triggers_per_min: per_min(self.false_triggers),
            flicker_per_min: per_min(self.triggers),
            uncertain_share: share(self.uncertain_us as f64, self.span_us as f64),
        }
    }
}

/// The `q` quantile of sorted values (nearest rank), `None` for none.
pub fn percentile(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    Some(sorted[rank - 1])
}

/// One bin of a reliability diagram: the predictions whose top probability fell in it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ReliabilityBin {
    /// Their mean top probability.
    pub confidence: f64,
    /// The share of them that were right.
    pub accuracy: f64,
    /// How many there were.
    pub predictions: usize,
}

/// Expected calibration error: the mean gap between confidence and accuracy over `bins`
/// equal-width confidence bins, each weighted by its share of the predictions. Each
/// prediction is (its top probability, whether its label was right). Also the bins, `None`
/// for an empty one, for a reliability diagram.
pub fn calibration_error(
    predictions: &[(f64, bool)],
    bins: usize,
) -> (f64, Vec<Option<ReliabilityBin>>) {
    let mut sums = vec![(0.0f64, 0usize, 0usize); bins.max(1)];
    for &(p, right) in predictions {
        let b = ((p * bins as f64) as usize).min(bins.max(1) - 1);
        sums[b].0 += p;
        sums[b].1 += right as usize;
        sums[b].2 += 1;
    }
    let n = predictions.len().max(1) as f64;
    let mut ece = 0.0;
    let table = sums
        .iter()
        .map(|&(conf, right, count)| {
            (count > 0).then(|| {
                let (confidence, accuracy) = (conf / count as f64, right as f64 / count as f64);
                ece += count as f64 / n * (confidence - accuracy).abs();
                ReliabilityBin {
                    confidence,
                    accuracy,
                    predictions: count,
                }
            })
        })
        .collect();
    (ece, table)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth(spans: &[(usize, i64, i64)]) -> Vec<Truth> {
        spans
            .iter()
            .map(|&(class, t_start, t_end)| Truth {
                class,
                t_start,
                t_end,
            })
            .collect()
    }

    fn decisions(ds: &[(i64, Option<usize>)]) -> Vec<Decision> {
        ds.iter().map(|&(t, label)| Decision { t, label }).collect()
    }

    #[test]
    fn contiguous_stretches_of_one_class_are_one_episode() {
        let e = episodes(&truth(&[(0, 0, 10), (0, 10, 20), (1, 20, 30), (0, 30, 40)]));
        assert_eq!(e, truth(&[(0, 0, 20), (1, 20, 30), (0, 30, 40)]));
    }

    #[test]
    fn onset_latency_misses_and_false_triggers() {
        // idle 0–2 s, pick 2–4 s, place 4–6 s, idle 6–8 s.
        let gt = truth(&[
            (0, 0, 2_000_000),
            (1, 2_000_000, 4_000_000),
            (2, 4_000_000, 6_000_000),
            (0, 6_000_000, 8_000_000),
        ]);
        let validated = decisions(&[
            (1_000_000, Some(0)),
            (2_500_000, None),
            (2_800_000, Some(1)), // pick heard 0.8 s after its onset
            (3_500_000, Some(3)), // a false trigger (screw, never performed)
            (4_200_000, Some(1)), // pick again after it ended: late, not false
            (5_000_000, Some(1)), // the same action: no trigger
            (6_500_000, Some(0)), // idle heard 0.5 s after its onset; place is missed
        ]);
        let raw = decisions(&[
            (1_000_000, Some(0)),
            (3_000_000, Some(2)),
            (7_000_000, Some(0)),
        ]);
        let t = Tally::of_stream(&raw, &validated, &gt, 1_500_000);
        assert_eq!(t.episodes, 3, "the first episode is not scored");
        assert_eq!(t.latencies_ms, vec![800.0, 500.0]);
        assert_eq!(t.missed, 1);
        assert_eq!((t.triggers, t.false_triggers), (5, 1));
        assert_eq!((t.windows, t.windows_correct), (3, 2));
        assert_eq!(t.span_us, 5_500_000);
        assert_eq!(t.uncertain_us, 300_000);
        let s = t.summary();
        assert!((s.false_triggers_per_min - 60.0 / 5.5).abs() < 1e-9);
        assert_eq!(s.onset_p50_ms, Some(500.0));
        assert_eq!(s.onset_p95_ms, Some(800.0));
        assert!((s.missed_share - 1.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn only_the_action_just_before_is_excused() {
        // pick 0–1 s, place 1–2 s, screw 2–3 s: "pick" at 2.2 s is within the grace of the
        // pick's end, but two actions back.
        let gt = truth(&[
            (1, 0, 1_000_000),
            (2, 1_000_000, 2_000_000),
            (3, 2_000_000, 3_000_000),
        ]);
        let validated = decisions(&[
            (500_000, Some(1)),
            (1_500_000, Some(2)),
            (2_200_000, Some(1)),
            (2_300_000, Some(2)),
        ]);
        let t = Tally::of_stream(&[], &validated, &gt, 1_500_000);
        assert_eq!((t.triggers, t.false_triggers), (4, 1));
    }

    #[test]
    fn a_decision_long_after_an_action_ended_is_false() {
        let gt = truth(&[
            (0, 0, 1_000_000),
            (1, 1_000_000, 2_000_000),
            (0, 2_000_000, 9_000_000),
        ]);
        let validated = decisions(&[(500_000, Some(0)), (5_000_000, Some(1))]);
        let t = Tally::of_stream(&[], &validated, &gt, 1_500_000);
        assert_eq!((t.triggers, t.false_triggers, t.missed), (2, 1, 2));
    }

    #[test]
    fn tallies_add_up() {
        let gt = truth(&[(0, 0, 1_000_000), (1, 1_000_000, 2_000_000)]);
        let v = decisions(&[(500_000, Some(0)), (1_200_000, Some(1))]);
        let one = Tally::of_stream(&[], &v, &gt, 0);
        let mut two = one.clone();
        two.add(&one);
        assert_eq!(two.episodes, 2);
        assert_eq!(two.latencies_ms, vec![200.0, 200.0]);
        assert_eq!(two.summary().flicker_per_min, one.summary().flicker_per_min);
    }

    #[test]
    fn calibration_error_of_a_calibrated_and_an_overconfident_model() {
        // Confidence 0.75, right 3 times in 4: calibrated.
        let calibrated = [(0.75, true), (0.75, true), (0.75, true), (0.75, false)];
        let (ece, bins) = calibration_error(&calibrated, 10);
        assert!(ece.abs() < 1e-12, "{ece}");
        assert_eq!(
            bins[7],
            Some(ReliabilityBin {
                confidence: 0.75,
                accuracy: 0.75,
                predictions: 4
            })
        );
        // Confidence 0.95, right half the time: 0.45 off.
        let over = [(0.95, true), (0.95, false)];
        assert!((calibration_error(&over, 10).0 - 0.45).abs() < 1e-12);
        assert_eq!(
            calibration_error(&[(1.0, true)], 10).1[9].map(|b| b.predictions),
            Some(1)
        );
    }

    #[test]
    fn percentiles_by_nearest_rank() {
        let v: Vec<f64> = (1..=20).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.5), Some(10.0));
        assert_eq!(percentile(&v, 0.95), Some(19.0));
        assert_eq!(percentile(&[], 0.5), None);
    }
}
