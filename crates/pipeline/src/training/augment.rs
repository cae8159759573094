//! Event-level augmentation for training on few recordings of one operator.
//!
//! Each transform works on events, before framing, so an augmented recording goes through
//! exactly the pipeline a live one does: a spatial shift of the whole scene (the operator a
//! little further left or right), time scaling (the same motion faster or slower), event
//! drop-out (a less sensitive bias setting) and uniform background noise (a noisier sensor).

use evgest_formats::recording::RawEvent;
use evgest_formats::sensor::Sensor;
use rand::{Rng, RngExt};

/// The ranges random augmentations are drawn from.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct AugmentRanges {
    /// Largest shift in pixels, each axis.
    pub max_shift_px: i32,
    /// Time scale drawn from [1/max, max].
    pub max_time_scale: f64,
    /// Drop-out probability drawn from [0, max].
    pub max_dropout: f64,
    /// Noise events per pixel per second drawn from [0, max].
    pub max_noise_rate: f64,
}

impl Default for AugmentRanges {
    fn default() -> Self {
        AugmentRanges {
            max_shift_px: 12,
            max_time_scale: 1.25,
            max_dropout: 0.3,
            max_noise_rate: 0.05,
        }
    }
}

/// One drawn augmentation.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Augment {
    pub shift_x: i32,
    pub shift_y: i32,
    pub time_scale: f64,
    pub dropout: f64,
    pub noise_rate: f64,
}

impl Augment {
    /// Draws one augmentation from `ranges`.
    pub fn draw(ranges: &AugmentRanges, rng: &mut impl Rng) -> Augment {
        let s = ranges.max_shift_px.max(0);
        let log_max = ranges.max_time_scale.max(1.0).ln();
        Augment {
            shift_x: rng.random_range(-s..=s),
            shift_y: rng.random_range(-s..=s),
            time_scale: (rng.random_range(-log_max..=log_max)).exp(),
            dropout: rng.random_range(0.0..=ranges.max_dropout.clamp(0.0, 1.0)),
            noise_rate: rng.random_range(0.0..=ranges.max_noise_rate.max(0.0)),
        }
    }

    /// Drop-out and noise only: a harder test of a recording, not a training variation.
    pub fn degradation(dropout: f64, noise_rate: f64) -> Augment {
        Augment {
            shift_x: 0,
            shift_y: 0,
            time_scale: 1.0,
            dropout,
            noise_rate,
        }
    }

    /// [`Augment::apply`] with a generator seeded from `seed`, for repeatable runs.
    pub fn apply_seeded(&self, events: &[RawEvent], sensor: Sensor, seed: u64) -> Vec<RawEvent> {
        use rand::SeedableRng;
        self.apply(
            events,
            sensor,
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed),
        )
    }

    /// Applies the augmentation; the result is sorted in time and stays inside the sensor.
    pub fn apply(&self, events: &[RawEvent], sensor: Sensor, rng: &mut impl Rng) -> Vec<RawEvent> {
        let Some(first) = events.first() else {
            return vec![];
        };
        let t0 = first.t;
        let (w, h) = (sensor.width() as i32, sensor.height() as i32);
        let mut out: Vec<RawEvent> = Vec::with_capacity(events.len());
        for e in events {
            if self.dropout > 0.0 && rng.random::<f64>() < self.dropout {
                continue;
            }
            let (x, y) = (e.raw_x as i32 + self.shift_x, e.raw_y as i32 + self.shift_y);
            if x < 0 || y < 0 || x >= w || y >= h {
                continue;
            }
            let t = t0 + ((e.t - t0) as f64 * self.time_scale).round() as i64;
            out.push(RawEvent {
                t,
                raw_x: x as u16,
                raw_y: y as u16,
                on: e.on,
            });
        }
        let duration = ((events.last().unwrap().t - t0) as f64 * self.time_scale) as i64;
        let n_noise = (self.noise_rate * (w * h) as f64 * duration as f64 / 1e6).round() as usize;
        for _ in 0..n_noise {
            out.push(RawEvent {
                t: t0 + rng.random_range(0..=duration.max(0)),
                raw_x: rng.random_range(0..w) as u16,
                raw_y: rng.random_range(0..h) as u16,
                on: rng.random(),
            });
        }
        out.sort_by_key(|e| e.t);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn ev(t: i64, x: u16, y: u16) -> RawEvent {
        RawEvent {
            t,
            raw_x: x,
            raw_y: y,
            on: true,
        }
    }

    #[test]
    fn shift_and_time_scale_by_hand() {
        let a = Augment {
            shift_x: 2,
            shift_y: -1,
            time_scale: 2.0,
            dropout: 0.0,
            noise_rate: 0.0,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let out = a.apply(
            &[ev(100, 0, 5), ev(150, 239, 5), ev(200, 10, 0)],
            Sensor::Davis240c,
            &mut rng,
        );
        // x=239+2 leaves the sensor, y=0-1 too: only the first survives, time unchanged at t0.
        assert_eq!(out, vec![ev(100, 2, 4)]);
        let out = a.apply(&[ev(100, 0, 5), ev(150, 1, 5)], Sensor::Davis240c, &mut rng);
        assert_eq!(out[1].t, 200);
    }

    #[test]
    fn dropout_and_noise_change_the_count_deterministically() {
        let events: Vec<RawEvent> = (0..10_000).map(|i| ev(i * 100, 5, 5)).collect();
        let a = Augment {
            shift_x: 0,
            shift_y: 0,
            time_scale: 1.0,
            dropout: 0.5,
            noise_rate: 0.0,
        };
        let n = a
            .apply(
                &events,
                Sensor::Davis240c,
                &mut ChaCha8Rng::seed_from_u64(3),
            )
            .len();
        assert!((4500..5500).contains(&n), "{n}");
        assert_eq!(
            n,
            a.apply(
                &events,
                Sensor::Davis240c,
                &mut ChaCha8Rng::seed_from_u64(3)
            )
            .len()
        );
        let a = Augment {
            dropout: 0.0,
            noise_rate: 0.1,
            ..a
        };
        let out = a.apply(
            &events,
            Sensor::Davis240c,
            &mut ChaCha8Rng::seed_from_u64(3),
        );
        // 0.1 ev/px/s × 43 200 px × ~1 s ≈ 4 320 extra events, sorted in time.
        assert!((14_000..14_700).contains(&out.len()), "{}", out.len());
        assert!(out.windows(2).all(|w| w[0].t <= w[1].t));
    }

    #[test]
    fn draws_stay_in_range() {
        let r = AugmentRanges::default();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for _ in 0..100 {
            let a = Augment::draw(&r, &mut rng);
            assert!(a.shift_x.abs() <= 12 && a.shift_y.abs() <= 12);
            assert!((0.8 - 1e-9..=1.25 + 1e-9).contains(&a.time_scale));
            assert!((0.0..=0.3).contains(&a.dropout));
        }
    }
}
