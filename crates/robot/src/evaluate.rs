//! Scoring a stream of decisions against ground truth the way a robot lives it.
//!
//! A decision made at a window's end is judged by what the operator is doing *then* (the
//! truth at that instant), not by the window's majority: a robot acts now. A stream may
//! abstain (`None`, the validator's `uncertain`); abstaining is neither right nor wrong but
//! lowers the coverage. Flicker and transition errors show as *wrong episodes*: maximal runs
//! of one decided label that are wrong everywhere they are. The delay of a true change is
//! the time from its start to the first decision for the new action.

use serde::Serialize;

/// A labelled stretch of sensor time, `[t_start, t_end)` in µs.
#[derive(Clone, Debug, PartialEq)]
pub struct Truth {
    /// The class index being performed.
    pub class: usize,
    /// Start of the stretch (inclusive), sensor µs.
    pub t_start: i64,
    /// End of the stretch (exclusive), sensor µs.
    pub t_end: i64,
}

/// The class whose stretch overlaps `[t0, t1)` most, if any does (a window's majority).
pub fn truth_of(truth: &[Truth], t0: i64, t1: i64) -> Option<usize> {
    truth
        .iter()
        .map(|s| (s.class, s.t_end.min(t1) - s.t_start.max(t0)))
        .filter(|(_, overlap)| *overlap > 0)
        .max_by_key(|(_, overlap)| *overlap)
        .map(|(c, _)| c)
}

/// The class being performed at instant `t`, if any stretch covers it.
pub fn truth_at(truth: &[Truth], t: i64) -> Option<usize> {
    truth
        .iter()
        .find(|s| s.t_start <= t && t < s.t_end)
        .map(|s| s.class)
}

/// One decision: at sensor time `t` (µs), a class, or `None` for uncertain.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Decision {
    /// When it was made (a window's end), sensor µs.
    pub t: i64,
    /// The class index decided; `None` = uncertain (abstained).
    pub label: Option<usize>,
}

/// How a decision stream fares against the truth.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Score {
    /// Decisions made at a labelled instant.
    pub decisions: usize,
    /// Of those, not uncertain.
    pub decided: usize,
    /// Of the decided, those equal to the truth at their instant.
    pub correct: usize,
    /// correct / decided.
    pub accuracy: f64,
    /// decided / decisions.
    pub coverage: f64,
    /// Runs of one decided label.
    pub episodes: usize,
    /// Runs that are wrong at every decision they hold: flicker and transition errors.
    pub wrong_episodes: usize,
    /// Changes of the true class.
    pub transitions: usize,
    /// Changes the stream followed before the next one began.
    pub transitions_followed: usize,
    /// From each followed change to the stream's first decision for it, ms.
    pub delay_ms_mean: f64,
    /// The longest of those delays, ms (0 when no change was followed).
    pub delay_ms_max: f64,
}

/// Scores `stream` (in time order) against `truth` (stretches in time order).
pub fn score(stream: &[Decision], truth: &[Truth]) -> Score {
    let mut s = Score::default();
    // Accuracy and coverage at each decision's instant.
    for d in stream {
        let Some(gt) = truth_at(truth, d.t) else {
            continue;
        };
        s.decisions += 1;
        if let Some(l) = d.label {
            s.decided += 1;
            s.correct += (l == gt) as usize;
        }
    }
    // Episodes: runs of one decided label, uncertain breaks neither nor joins them.
    let mut run: Option<(usize, bool)> = None; // (label, right somewhere)
    let close = |run: &mut Option<(usize, bool)>, s: &mut Score| {
        if let Some((_, right)) = run.take() {
            s.episodes += 1;
            s.wrong_episodes += (!right) as usize;
        }
    };
    for d in stream {
        let Some(l) = d.label else { continue };
        let right = truth_at(truth, d.t) == Some(l);
        match &mut run {
            Some((label, r)) if *label == l => *r |= right,
            _ => {
                close(&mut run, &mut s);
                run = Some((l, right));
            }
        }
    }
    close(&mut run, &mut s);
    // Delays of true changes.
    let mut delays = Vec::new();
    for pair in truth.windows(2) {
        let (from, to) = (&pair[0], &pair[1]);
        if from.class == to.class {
            continue;
        }
        s.transitions += 1;
        if let Some(d) = stream
            .iter()
            .filter(|d| d.t >= to.t_start && d.t < to.t_end)
            .find(|d| d.label == Some(to.class))
        {
            delays.push((d.t - to.t_start) as f64 / 1e3);
        }
    }
    s.transitions_followed = delays.len();
    let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    s.accuracy = ratio(s.correct, s.decided);
    s.coverage = ratio(s.decided, s.decisions);
    if !delays.is_empty() {
        s.delay_ms_mean = delays.iter().sum::<f64>() / delays.len() as f64;
        s.delay_ms_max = delays.iter().copied().fold(0.0, f64::max);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth() -> Vec<Truth> {
        // screw 0..1 s, place 1..2 s.
        vec![
            Truth {
                class: 3,
                t_start: 0,
                t_end: 1_000_000,
            },
            Truth {
                class: 2,
                t_start: 1_000_000,
                t_end: 2_000_000,
            },
        ]
    }

    fn stream(labels: &[Option<usize>]) -> Vec<Decision> {
        labels
            .iter()
            .enumerate()
            .map(|(i, &label)| Decision {
                t: i as i64 * 100_000,
                label,
            })
            .collect()
    }

    #[test]
    fn majority_and_instant_truth() {
        assert_eq!(truth_of(&truth(), 500_000, 1_600_000), Some(2));
        assert_eq!(truth_of(&truth(), 3_000_000, 4_000_000), None);
        assert_eq!(truth_at(&truth(), 999_999), Some(3));
        assert_eq!(truth_at(&truth(), 1_000_000), Some(2));
        assert_eq!(truth_at(&truth(), 2_000_000), None);
    }

    #[test]
    fn flicker_is_a_wrong_episode_and_delay_is_measured() {
        let (s, p) = (Some(3), Some(2));
        // screw with one place flicker at 0.4 s, then place from 1.2 s.
        let raw = [s, s, s, s, p, s, s, s, s, s, s, s, p, p, p, p, p, p, p, p];
        let r = score(&stream(&raw), &truth());
        assert_eq!((r.decisions, r.decided, r.correct), (20, 20, 17));
        assert_eq!((r.episodes, r.wrong_episodes), (4, 1));
        assert_eq!((r.transitions, r.transitions_followed), (1, 1));
        assert_eq!(r.delay_ms_mean, 200.0);
        // The validated stream: no flicker, screw held into the change (two late decisions,
        // wrong, but not a wrong episode), uncertain, place from 1.4 s.
        let u = None;
        let val = [u, u, s, s, s, s, s, s, s, s, s, s, u, u, p, p, p, p, p, p];
        let v = score(&stream(&val), &truth());
        assert_eq!((v.decided, v.correct, v.wrong_episodes), (16, 14, 0));
        assert_eq!(v.accuracy, 14.0 / 16.0);
        assert_eq!(v.coverage, 0.8);
        assert_eq!(v.delay_ms_max, 400.0);
    }

    #[test]
    fn a_change_never_followed_has_no_delay() {
        let s = Some(3);
        let r = score(&stream(&[s; 20]), &truth());
        assert_eq!((r.transitions, r.transitions_followed), (1, 0));
        assert_eq!(r.delay_ms_mean, 0.0);
    }
}
