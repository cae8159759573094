//! Validation before a robot acts: temporal smoothing, a confidence gate, a minimum dwell
//! time, and an explicit `uncertain` state.
//!
//! A raw classification is one window's opinion; a robot should move on a decision that has
//! held. The [`Validator`] averages the probabilities of the last `smoothing` windows; when
//! the best smoothed class is below `min_confidence` the observation is *uncertain*. An
//! action is reported only once it has been observed without a break for `min_dwell_ms` of
//! sensor time; until then, and whenever the evidence stops supporting it, the state is
//! `uncertain`. So a one-window flicker is absorbed by the smoothing, a longer one becomes
//! a short `uncertain` instead of a wrong action, and a transition is `uncertain` until the
//! new action has held. Time is sensor time (the window's end), so offline evaluation and the live
//! bridge give the same stream.

use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Validation parameters that cannot work; the message names the setting.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidValidation(pub String);

/// The validation parameters (the `[validation]` section of the config).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ValidationConfig {
    /// Classifications averaged, newest included: 1 = no smoothing.
    pub smoothing: usize,
    /// The smoothed probability the best class needs; below it the observation is uncertain.
    pub min_confidence: f32,
    /// How long, in sensor ms, a new observation must hold before it is reported.
    pub min_dwell_ms: u32,
    /// The classifier stride (new frames per classification) these parameters were tuned
    /// for. `smoothing` counts classifications, so at another stride it spans another
    /// time; when set, a stream at another stride is reported ([`Self::stride_mismatch`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stride: Option<u32>,
}

impl Default for ValidationConfig {
    fn default() -> Self {
        ValidationConfig {
            smoothing: 3,
            min_confidence: 0.6,
            min_dwell_ms: 100,
            stride: None,
        }
    }
}

impl ValidationConfig {
    /// Refuses parameters that cannot work, saying which and why.
    pub fn validate(&self) -> Result<(), InvalidValidation> {
        if self.smoothing == 0 || self.smoothing > 100 {
            return Err(InvalidValidation(format!(
                "validation.smoothing = {}: use 1 (off) to 100 classifications",
                self.smoothing
            )));
        }
        if !(0.0..=1.0).contains(&self.min_confidence) {
            return Err(InvalidValidation(format!(
                "validation.min_confidence = {}: use a probability between 0 and 1",
                self.min_confidence
            )));
        }
        if self.min_dwell_ms > 60_000 {
            return Err(InvalidValidation(format!(
                "validation.min_dwell_ms = {}: over a minute would hide every action; use 0 to 60000",
                self.min_dwell_ms
            )));
        }
        if let Some(s) = self.stride
            && !(1..=100).contains(&s)
        {
            return Err(InvalidValidation(format!(
                "validation.stride = {s}: the classifier stride these parameters were tuned \
                 for, 1 to 100 frames (or leave it out)"
            )));
        }
        Ok(())
    }

    /// Do these parameters fit classifications made at `stride` (or say nothing of one)?
    pub fn fits_stride(&self, stride: u32) -> bool {
        self.stride.is_none_or(|tuned| tuned == stride)
    }

    /// Why these parameters do not fit classifications made at `stride`, when they were
    /// tuned for another one; `None` when they fit or say nothing of a stride.
    pub fn stride_mismatch(&self, stride: u32) -> Option<String> {
        let tuned = self.stride?;
        (!self.fits_stride(stride)).then(|| {
            format!(
                "the validation parameters were tuned for classifier stride {tuned} \
                 (validation.stride) but the classifications come at stride {stride}: \
                 smoothing = {} spans {} new frames instead of {}, so the validated action \
                 comes {} than measured; use a config tuned for stride {stride} \
                 (deploy/robot/evgest.toml is for stride 1, evgest-stride2.toml for 2) or \
                 measure one with `evgest-classifier offline --config FILE --stride {stride}`",
                self.smoothing,
                self.smoothing as u64 * stride as u64,
                self.smoothing as u64 * tuned as u64,
                if stride > tuned {
                    "later"
                } else {
                    "sooner, with less evidence,"
                },
            )
        })
    }
}

/// What the validator reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum State {
    /// No action is trustworthy now: a transition, low confidence, or not enough evidence yet.
    Uncertain,
    /// The action with this class index has held for the dwell time.
    Action(usize),
}

impl State {
    /// The class index, if this is an action.
    pub fn action(self) -> Option<usize> {
        match self {
            State::Action(c) => Some(c),
            State::Uncertain => None,
        }
    }

    /// The name to publish: the class name, or `uncertain`.
    pub fn name(self, classes: &[impl AsRef<str>]) -> &str {
        match self {
            State::Action(c) => classes.get(c).map(|s| s.as_ref()).unwrap_or("unknown"),
            State::Uncertain => UNCERTAIN,
        }
    }
}

/// The published name of [`State::Uncertain`].
pub const UNCERTAIN: &str = "uncertain";

/// One validated step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Validated {
    /// The reported state: an action that has held for the dwell time, or uncertain.
    pub state: State,
    /// Smoothed probability of the state's class (of the best class when uncertain).
    pub confidence: f32,
    /// Sensor time (µs) at which the reported state was first observed.
    pub since_us: i64,
    /// The reported state differs from the previous step's (true on the first step).
    pub changed: bool,
}

/// Turns a stream of raw class probabilities into a validated state.
#[derive(Clone, Debug)]
pub struct Validator {
    config: ValidationConfig,
    history: VecDeque<Vec<f32>>,
    smoothed: Vec<f32>,
    current: State,
    current_since: Option<i64>,
    /// The latest observation and when it began without a break.
    observed_since: Option<(State, i64)>,
}

impl Validator {
    /// A validator with no evidence yet: uncertain until an action has held.
    pub fn new(config: ValidationConfig) -> Self {
        Validator {
            config,
            history: VecDeque::new(),
            smoothed: Vec::new(),
            current: State::Uncertain,
            current_since: None,
            observed_since: None,
        }
    }

    /// The parameters it validates with.
    pub fn config(&self) -> &ValidationConfig {
        &self.config
    }

    /// Forgets all evidence (a restarted stream or a swapped model): back to uncertain.
    pub fn reset(&mut self) {
        *self = Validator::new(self.config.clone());
    }

    /// The mean of the last `smoothing` probability vectors.
    pub fn smoothed(&self) -> &[f32] {
        &self.smoothed
    }

    /// Feeds one classification: its window's end in sensor µs and its probabilities.
    pub fn push(&mut self, t_us: i64, probabilities: &[f32]) -> Validated {
        if self
            .history
            .front()
            .is_some_and(|h| h.len() != probabilities.len())
        {
            // Another model with other classes: old evidence means nothing now.
            self.reset();
        }
        if self.history.len() == self.config.smoothing {
            self.history.pop_front();
        }
        self.history.push_back(probabilities.to_vec());
        self.smoothed.clear();
        self.smoothed.resize(probabilities.len(), 0.0);
        for h in &self.history {
            for (s, p) in self.smoothed.iter_mut().zip(h) {
                *s += p;
            }
        }
        let n = self.history.len() as f32;
        self.smoothed.iter_mut().for_each(|s| *s /= n);
        let (best, best_p) =
            self.smoothed
                .iter()
                .copied()
                .enumerate()
                .fold(
                    (0, f32::NEG_INFINITY),
                    |a, (i, p)| if p > a.1 { (i, p) } else { a },
                );
        // The newest window must agree with the smoothed vote: at a change the old action is
        // not carried on by its history, and a one-window flicker is not an action either.
        let latest_agrees = argmax(probabilities) == Some(best);
        let observed = if best_p >= self.config.min_confidence && latest_agrees {
            State::Action(best)
        } else {
            State::Uncertain
        };
        // How long the observation has held without a break.
        let first_seen = match self.observed_since {
            Some((o, t)) if o == observed => t,
            _ => {
                self.observed_since = Some((observed, t_us));
                t_us
            }
        };
        // An action is reported once it has held for the dwell; anything else (a new action
        // not yet confirmed, or low confidence) is uncertain at once: the robot never gets
        // an action the evidence no longer supports.
        let state = match observed {
            State::Action(_) if t_us - first_seen >= self.config.min_dwell_ms as i64 * 1000 => {
                observed
            }
            _ => State::Uncertain,
        };
        let changed = state != self.current || self.current_since.is_none();
        if changed {
            self.current = state;
            self.current_since = Some(match state {
                State::Action(_) => first_seen,
                State::Uncertain => t_us,
            });
        }
        let confidence = match self.current {
            State::Action(c) => self.smoothed.get(c).copied().unwrap_or(0.0),
            State::Uncertain => best_p.max(0.0),
        };
        Validated {
            state: self.current,
            confidence,
            since_us: self.current_since.unwrap_or(t_us),
            changed,
        }
    }
}

/// Index of the largest probability (the first of equals); `None` when empty.
fn argmax(p: &[f32]) -> Option<usize> {
    p.iter()
        .enumerate()
        .fold(None, |best: Option<(usize, f32)>, (i, &v)| match best {
            Some((_, b)) if b >= v => best,
            _ => Some((i, v)),
        })
        .map(|(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: i64 = 1000;

    fn one_hot(c: usize) -> Vec<f32> {
        let mut p = vec![0.0; 4];
        p[c] = 1.0;
        p
    }

    /// Feeds one class per 100 ms step and returns the reported states.
    fn run(config: ValidationConfig, classes: &[usize]) -> Vec<State> {
        let mut v = Validator::new(config);
        classes
            .iter()
            .enumerate()
            .map(|(i, &c)| v.push(i as i64 * 100 * MS, &one_hot(c)).state)
            .collect()
    }

    fn cfg(smoothing: usize, min_confidence: f32, min_dwell_ms: u32) -> ValidationConfig {
        ValidationConfig {
            smoothing,
            min_confidence,
            min_dwell_ms,
            stride: None,
        }
    }

    #[test]
    fn starts_uncertain_and_confirms_after_the_dwell() {
        use State::*;
        // Dwell 200 ms at 100 ms steps: the third agreeing step confirms.
        assert_eq!(
            run(cfg(1, 0.5, 200), &[3, 3, 3, 3]),
            vec![Uncertain, Uncertain, Action(3), Action(3)]
        );
        // No dwell, no smoothing: the raw stream itself.
        assert_eq!(
            run(cfg(1, 0.0, 0), &[3, 2, 3]),
            vec![Action(3), Action(2), Action(3)]
        );
    }

    #[test]
    fn a_flicker_never_shows_as_an_action() {
        use State::*;
        // screw, one window of place, screw again (the paper's screw→place flicker): that
        // window and the dwell after it are uncertain, never place.
        let out = run(cfg(3, 0.6, 200), &[3, 3, 3, 3, 2, 3, 3, 3]);
        assert_eq!(out[3], Action(3));
        assert_eq!(out[4], Uncertain);
        assert_eq!(out[7], Action(3));
        assert!(!out.contains(&Action(2)), "{out:?}");
        // Two windows of place: the smoothed vote turns to place, but it does not hold.
        let out = run(cfg(3, 0.6, 200), &[3, 3, 3, 3, 2, 2, 3, 3, 3, 3]);
        assert!(!out.contains(&Action(2)), "{out:?}");
        assert_eq!(out[9], Action(3));
    }

    #[test]
    fn the_old_action_is_not_carried_across_a_change() {
        use State::*;
        // The newest window says place while the smoothed vote is still screw: uncertain.
        let out = run(cfg(3, 0.6, 0), &[3, 3, 3, 2, 2, 2]);
        assert_eq!(
            out,
            vec![
                Action(3),
                Action(3),
                Action(3),
                Uncertain,
                Action(2),
                Action(2)
            ]
        );
    }

    #[test]
    fn a_real_change_is_reported_after_the_dwell_with_its_start_time() {
        let mut v = Validator::new(cfg(1, 0.5, 200));
        let mut last = None;
        for (i, c) in [1, 1, 1, 1, 2, 2, 2, 2].into_iter().enumerate() {
            last = Some(v.push(i as i64 * 100 * MS, &one_hot(c)));
            if i == 6 {
                // Place first seen at 400 ms, held until 600 ms: reported now.
                let r = last.unwrap();
                assert_eq!(r.state, State::Action(2));
                assert!(r.changed);
                assert_eq!(r.since_us, 400 * MS);
            }
        }
        assert!(!last.unwrap().changed);
    }

    #[test]
    fn low_confidence_for_longer_than_the_dwell_is_uncertain() {
        let mut v = Validator::new(cfg(1, 0.7, 100));
        let even = [0.5, 0.5, 0.0, 0.0];
        let mut states = vec![];
        for i in 0..3 {
            states.push(v.push(i * 100 * MS, &one_hot(0)).state);
        }
        for i in 3..6 {
            states.push(v.push(i * 100 * MS, &even).state);
        }
        assert_eq!(states[2], State::Action(0));
        assert_eq!(states[5], State::Uncertain);
        assert_eq!(v.push(600 * MS, &even).confidence, 0.5);
    }

    #[test]
    fn smoothing_averages_the_last_k() {
        let mut v = Validator::new(cfg(2, 0.0, 0));
        v.push(0, &[1.0, 0.0]);
        v.push(100, &[0.0, 1.0]);
        assert_eq!(v.smoothed(), &[0.5, 0.5]);
        v.push(200, &[0.0, 1.0]);
        assert_eq!(v.smoothed(), &[0.0, 1.0]);
        // Another model (3 classes) resets the evidence.
        let r = v.push(300, &[0.0, 0.0, 1.0]);
        assert_eq!(v.smoothed(), &[0.0, 0.0, 1.0]);
        assert_eq!(r.state, State::Action(2));
    }

    #[test]
    fn a_stream_at_another_stride_than_tuned_for_is_reported() {
        let mut c = ValidationConfig::default();
        // Says nothing of a stride: nothing to report.
        assert_eq!(c.stride_mismatch(2), None);
        assert!(c.fits_stride(2));
        c.stride = Some(1);
        assert_eq!(c.stride_mismatch(1), None);
        assert!(c.fits_stride(1) && !c.fits_stride(2));
        let why = c.stride_mismatch(2).unwrap();
        assert!(why.contains("tuned for classifier stride 1"), "{why}");
        assert!(why.contains("at stride 2"), "{why}");
        assert!(why.contains("spans 6 new frames instead of 3"), "{why}");
        assert!(why.contains("evgest-stride2.toml"), "{why}");
        // Read from the config file; left out of a summary when not set.
        let back: ValidationConfig = toml::from_str("smoothing = 3\nstride = 1\n").unwrap();
        assert_eq!(back.stride, Some(1));
        let json = serde_json::to_string(&ValidationConfig::default())
            .unwrap()
            .to_string();
        assert!(!json.contains("stride"), "{json}");
    }

    #[test]
    fn config_is_checked() {
        assert!(ValidationConfig::default().validate().is_ok());
        assert!(
            cfg(0, 0.5, 0)
                .validate()
                .unwrap_err()
                .0
                .contains("smoothing")
        );
        assert!(
            cfg(3, 1.5, 0)
                .validate()
                .unwrap_err()
                .0
                .contains("min_confidence")
        );
        assert!(
            cfg(3, 0.5, 70_000)
                .validate()
                .unwrap_err()
                .0
                .contains("min_dwell_ms")
        );
        let tuned = |stride| ValidationConfig {
            stride,
            ..ValidationConfig::default()
        };
        assert!(tuned(Some(0)).validate().unwrap_err().0.contains("stride"));
        assert!(tuned(Some(2)).validate().is_ok());
        assert_eq!(State::Uncertain.name(&["idle"]), "uncertain");
        assert_eq!(State::Action(0).name(&["idle"]), "idle");
    }
}
