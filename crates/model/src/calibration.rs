//! Calibrated confidence: temperature scaling. A network's probabilities `p` become
//! `softmax(ln p / T)` (its logits `z`: `softmax(z / T)`) before anything reads them, so a
//! validator's "at least 0.6" means right six times in ten. `T > 1` softens an
//! overconfident network, `T < 1` sharpens an underconfident one; the top class never
//! changes, so accuracy does not either. `T` is fitted on held-out windows the network
//! was not trained on by minimising their negative log-likelihood ([`fit_temperature`]),
//! and stored in the sidecar ([`Calibration`]); the classifier applies it live.

use serde::{Deserialize, Serialize};

/// The calibration a sidecar states.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// The temperature `T`, in [`TEMPERATURE_RANGE`].
    pub temperature: f32,
    /// What it was fitted on, for people (the command and the windows).
    #[serde(default)]
    pub fitted_on: String,
}

/// The temperatures a sidecar may state (and [`fit_temperature`] searches).
pub const TEMPERATURE_RANGE: std::ops::RangeInclusive<f32> = 0.05..=20.0;

/// The smallest probability taken into a logarithm: a network's exact 0 stays finite.
const FLOOR: f32 = 1e-12;

/// Applies temperature `t` to probabilities in place (`t = 1` leaves them as they are).
pub fn apply_to_probabilities(t: f32, p: &mut [f32]) {
    if t == 1.0 {
        return;
    }
    for x in p.iter_mut() {
        *x = x.max(FLOOR).ln() / t;
    }
    softmax(p);
}

/// Applies temperature `t` to logits and turns them into probabilities, in place.
pub fn apply_to_logits(t: f32, z: &mut [f32]) {
    for x in z.iter_mut() {
        *x /= t;
    }
    softmax(z);
}

/// Turns logits into probabilities in place.
pub fn softmax(v: &mut [f32]) {
    let max = v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0;
    for x in v.iter_mut() {
        *x = (*x - max).exp();
        sum += *x;
    }
    for x in v.iter_mut() {
        *x /= sum;
    }
}

/// The mean negative log-likelihood of the labels under the probabilities at temperature
/// `t` (each window's probabilities as the network gives them, uncalibrated).
pub fn negative_log_likelihood(t: f32, windows: &[(Vec<f32>, usize)]) -> f64 {
    let mut total = 0.0;
    for (p, label) in windows {
        let mut q = p.clone();
        apply_to_probabilities(t, &mut q);
        total -= (q[*label].max(FLOOR) as f64).ln();
    }
    total / windows.len().max(1) as f64
}

/// The temperature in [`TEMPERATURE_RANGE`] that minimises [`negative_log_likelihood`]
/// (golden-section search on `ln T`; the likelihood is unimodal in it). `None` for no
/// windows.
pub fn fit_temperature(windows: &[(Vec<f32>, usize)]) -> Option<f32> {
    if windows.is_empty() {
        return None;
    }
    let nll = |log_t: f64| negative_log_likelihood(log_t.exp() as f32, windows);
    let (mut a, mut b) = (
        (*TEMPERATURE_RANGE.start() as f64).ln(),
        (*TEMPERATURE_RANGE.end() as f64).ln(),
    );
    let phi = (5f64.sqrt() - 1.0) / 2.0;
    let (mut c, mut d) = (b - phi * (b - a), a + phi * (b - a));
    let (mut fc, mut fd) = (nll(c), nll(d));
    for _ in 0..60 {
        if fc <= fd {
            (b, d, fd) = (d, c, fc);
            c = b - phi * (b - a);
            fc = nll(c);
        } else {
            (a, c, fc) = (c, d, fd);
            d = a + phi * (b - a);
            fd = nll(d);
        }
    }
    Some((((a + b) / 2.0).exp() as f32).clamp(*TEMPERATURE_RANGE.start(), *TEMPERATURE_RANGE.end()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temperature_keeps_the_top_class_and_softens_or_sharpens() {
        let p = vec![0.7f32, 0.2, 0.1];
        let mut soft = p.clone();
        apply_to_probabilities(2.0, &mut soft);
        assert!(soft[0] < 0.7 && soft[0] > soft[1] && soft[1] > soft[2]);
        assert!((soft.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        // T = 2 on probabilities is their square roots, renormalised.
        let r: f32 = p.iter().map(|x| x.sqrt()).sum();
        assert!((soft[0] - 0.7f32.sqrt() / r).abs() < 1e-6);
        let mut sharp = p.clone();
        apply_to_probabilities(0.5, &mut sharp);
        assert!(sharp[0] > 0.7);
        let mut same = p.clone();
        apply_to_probabilities(1.0, &mut same);
        assert_eq!(same, p);
        let mut z = vec![2.0f32, 0.0];
        apply_to_logits(2.0, &mut z);
        let mut direct = vec![1.0f32, 0.0];
        softmax(&mut direct);
        assert!((z[0] - direct[0]).abs() < 1e-6);
    }

    #[test]
    fn an_overconfident_network_is_fitted_a_temperature_above_one() {
        // Always 0.95 on its top class, right 70 % of the time: T makes the top ≈ 0.7.
        let mut windows = Vec::new();
        for k in 0..100 {
            let label = if k % 10 < 7 { 0 } else { 1 };
            windows.push((vec![0.95f32, 0.05], label));
        }
        let t = fit_temperature(&windows).unwrap();
        assert!(t > 1.0, "{t}");
        let mut p = vec![0.95f32, 0.05];
        apply_to_probabilities(t, &mut p);
        assert!((p[0] - 0.7).abs() < 0.01, "{p:?} at T = {t}");
        assert!(negative_log_likelihood(t, &windows) < negative_log_likelihood(1.0, &windows));
    }

    #[test]
    fn an_underconfident_network_is_sharpened_and_none_for_no_windows() {
        let windows: Vec<_> = (0..50).map(|_| (vec![0.6f32, 0.4], 0)).collect();
        assert!(fit_temperature(&windows).unwrap() < 1.0);
        assert_eq!(fit_temperature(&[]), None);
    }
}
