//! Event-level augmentation and perturbation: what changes between one robot cell and
//! another, applied to events before they are framed.
//!
//! Each transform works on events, so an augmented recording goes through exactly the
//! pipeline a live one does. The geometric part models the camera and the operator: the
//! scene mirrored (a left-handed operator), shifted (the operator further left or right, the
//! camera panned), scaled about the sensor centre (the camera nearer or further) and rotated
//! about it (the camera rolled). The temporal part scales time (the same gesture faster or
//! slower). The sensor part drops events (a less sensitive bias), adds uniform background
//! noise (a noisier sensor) and hot pixels (pixels that fire on their own at a steady rate).
//! An occluder (a hand, an arm, a tool or a second person over part of the work area)
//! hides a rectangle of the scene for a while: its events are lost, and its edges fire as
//! it comes and goes.
//!
//! The same [`Augment`] serves training ([`Augment::draw`] from [`AugmentRanges`]) and the
//! robustness evaluation (parsed from a spec such as `mirror+scale=0.8`, [`Augment::from_str`]),
//! so a model is tested against exactly the transforms it may have been trained with.

use evgest_formats::recording::RawEvent;
use evgest_formats::sensor::Sensor;
use rand::{Rng, RngExt};
use std::str::FromStr;

/// Firing rate of a hot pixel, Hz: enough to light every bin of a 100 ms / 8-bin TBR frame.
pub const HOT_PIXEL_RATE_HZ: f64 = 200.0;

/// The ranges random augmentations are drawn from.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct AugmentRanges {
    /// Largest shift in pixels, each axis.
    pub max_shift_px: i32,
    /// Time scale drawn log-uniformly from [min, max] (a gesture at 0.7–1.4× speed is a
    /// time scale of 1/1.4–1/0.7).
    pub min_time_scale: f64,
    /// Largest time scale (see `min_time_scale`).
    pub max_time_scale: f64,
    /// Drop-out probability drawn from [0, max].
    pub max_dropout: f64,
    /// Noise events per pixel per second drawn from [0, max].
    pub max_noise_rate: f64,
    /// Probability that a copy is mirrored left-right.
    pub mirror_probability: f64,
    /// Scale about the sensor centre drawn log-uniformly from [1/max, max].
    pub max_scale: f64,
    /// Rotation about the sensor centre drawn from [-max, max] degrees.
    pub max_rotate_deg: f64,
    /// Hot pixels drawn from 0..=max.
    pub max_hot_pixels: u32,
    /// Probability that a copy is partly occluded (0: never, and nothing is drawn for it,
    /// so the other draws stay those of a seed without occlusion).
    #[serde(default)]
    pub occlude_probability: f64,
}

impl AugmentRanges {
    /// The ranges the first default model was trained with: shift, time, drop-out, noise.
    pub fn legacy() -> AugmentRanges {
        AugmentRanges {
            max_shift_px: 12,
            min_time_scale: 0.8,
            max_time_scale: 1.25,
            max_dropout: 0.3,
            max_noise_rate: 0.05,
            mirror_probability: 0.0,
            max_scale: 1.0,
            max_rotate_deg: 0.0,
            max_hot_pixels: 0,
            occlude_probability: 0.0,
        }
    }
}

impl Default for AugmentRanges {
    /// What changes between cells: ±20 px, 0.7–1.4× speed, mirrored half the time, ±20 %
    /// distance, ±10° roll, up to 30 % of events lost, noise, up to 20 hot pixels.
    fn default() -> Self {
        AugmentRanges {
            max_shift_px: 20,
            min_time_scale: 1.0 / 1.4,
            max_time_scale: 1.0 / 0.7,
            max_dropout: 0.3,
            max_noise_rate: 2.0,
            mirror_probability: 0.5,
            max_scale: 1.2,
            max_rotate_deg: 10.0,
            max_hot_pixels: 20,
            occlude_probability: 0.0,
        }
    }
}

/// One drawn augmentation, or one named perturbation of a test.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Augment {
    /// Mirrored left-right (before the other geometric transforms).
    pub mirror: bool,
    /// Shift along x, pixels (positive: towards larger x), after mirror, scale and rotation.
    pub shift_x: i32,
    /// Shift along y, pixels (positive: towards larger y), after mirror, scale and rotation.
    pub shift_y: i32,
    /// Scale about the sensor centre (> 1: the camera nearer).
    pub scale: f64,
    /// Rotation about the sensor centre, degrees.
    pub rotate_deg: f64,
    /// Time scale (> 1: the gesture slower).
    pub time_scale: f64,
    /// Probability that an event is dropped, 0..=1.
    pub dropout: f64,
    /// Uniform background noise added, events per pixel per second (over the
    /// time-scaled duration).
    pub noise_rate: f64,
    /// Pixels that fire by themselves at [`HOT_PIXEL_RATE_HZ`].
    pub hot_pixels: u32,
    /// What covers part of the scene, if anything.
    pub occluder: Option<Occluder>,
}

/// A rectangle of the scene hidden for a stretch of the recording: no event inside it gets
/// through, and its border fires once per pixel over [`EDGE_BURST_US`] as it arrives (ON)
/// and as it leaves (OFF), as the edges of a hand or a tool do.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Occluder {
    /// Its side as a share of the sensor's width and height, 0..=1.
    pub size: f64,
    /// Its centre as shares of the sensor's width and height.
    pub centre: (f64, f64),
    /// When it covers the scene, as shares of the recording's (time-scaled) duration.
    pub during: (f64, f64),
}

/// How long an occluder's edges take to fire as it comes or goes, µs.
pub const EDGE_BURST_US: i64 = 50_000;

impl Occluder {
    /// Its pixel rectangle on a `w` × `h` sensor: `[x0, x1) × [y0, y1)`.
    fn rect(&self, w: i32, h: i32) -> (i32, i32, i32, i32) {
        let (rw, rh) = (self.size * w as f64, self.size * h as f64);
        let (cx, cy) = (self.centre.0 * w as f64, self.centre.1 * h as f64);
        let x0 = ((cx - rw / 2.0).round() as i32).clamp(0, w);
        let y0 = ((cy - rh / 2.0).round() as i32).clamp(0, h);
        let x1 = ((cx + rw / 2.0).round() as i32).clamp(x0, w);
        let y1 = ((cy + rh / 2.0).round() as i32).clamp(y0, h);
        (x0, x1, y0, y1)
    }
}

impl Default for Augment {
    /// The identity: the recording as it is.
    fn default() -> Self {
        Augment {
            mirror: false,
            shift_x: 0,
            shift_y: 0,
            scale: 1.0,
            rotate_deg: 0.0,
            time_scale: 1.0,
            dropout: 0.0,
            noise_rate: 0.0,
            hot_pixels: 0,
            occluder: None,
        }
    }
}

/// A perturbation spec that cannot be read.
#[derive(Debug, thiserror::Error)]
#[error(
    "perturbation '{spec}': {why}; write terms joined by '+', from: clean, mirror, \
     shift=PX, shift-y=PX, scale=F (0.25..4), rotate=DEG, speed=F (0.25..4, 1.4 = faster), \
     dropout=P (0..1), noise=RATE (events/pixel/s), hot=N (hot pixels), occlude=SIZE (0..1, \
     a centred occluder of that share of each side, all the time; occlude-x=F, occlude-y=F \
     move its centre), e.g. mirror+scale=0.8"
)]
pub struct SpecError {
    spec: String,
    why: String,
}

impl FromStr for Augment {
    type Err = SpecError;

    /// Reads `clean`, or terms joined by `+`: `mirror`, `shift=PX`, `shift-y=PX`,
    /// `scale=F`, `rotate=DEG`, `speed=F` (the gesture F times as fast: time scale 1/F),
    /// `dropout=P`, `noise=RATE`, `hot=N`.
    fn from_str(spec: &str) -> Result<Augment, SpecError> {
        let err = |why: String| SpecError {
            spec: spec.to_string(),
            why,
        };
        let mut a = Augment::default();
        for term in spec.split('+').map(str::trim) {
            let (key, value) = match term.split_once('=') {
                Some((k, v)) => (k.trim(), Some(v.trim())),
                None => (term, None),
            };
            let number = |lo: f64, hi: f64| -> Result<f64, SpecError> {
                let v = value.ok_or_else(|| err(format!("'{key}' needs a value ({key}=...)")))?;
                let f: f64 = v
                    .parse()
                    .map_err(|_| err(format!("'{v}' is not a number")))?;
                if !(lo..=hi).contains(&f) {
                    return Err(err(format!("{key}={v} is outside {lo}..{hi}")));
                }
                Ok(f)
            };
            match key {
                "clean" | "none" if value.is_none() => {}
                "mirror" if value.is_none() => a.mirror = true,
                "shift" | "shift-x" => a.shift_x = number(-1000.0, 1000.0)?.round() as i32,
                "shift-y" => a.shift_y = number(-1000.0, 1000.0)?.round() as i32,
                "scale" => a.scale = number(0.25, 4.0)?,
                "rotate" => a.rotate_deg = number(-180.0, 180.0)?,
                "speed" => a.time_scale = 1.0 / number(0.25, 4.0)?,
                "dropout" => a.dropout = number(0.0, 1.0)?,
                "noise" => a.noise_rate = number(0.0, 100.0)?,
                "hot" => a.hot_pixels = number(0.0, 10_000.0)?.round() as u32,
                "occlude" => {
                    let size = number(0.0, 1.0)?;
                    let o = a.occluder.get_or_insert(Occluder {
                        size,
                        centre: (0.5, 0.5),
                        during: (0.0, 1.0),
                    });
                    o.size = size;
                }
                "occlude-x" | "occlude-y" => {
                    let v = number(0.0, 1.0)?;
                    let Some(o) = a.occluder.as_mut() else {
                        return Err(err(format!(
                            "'{key}' moves an occluder: give occlude=SIZE first"
                        )));
                    };
                    if key == "occlude-x" {
                        o.centre.0 = v;
                    } else {
                        o.centre.1 = v;
                    }
                }
                "" => return Err(err("an empty term".into())),
                _ => return Err(err(format!("unknown term '{term}'"))),
            }
        }
        Ok(a)
    }
}

/// Hides what `o` covers during its stretch of `[t0, t1]` and adds its border's events as it
/// arrives and leaves (not at the recording's own edges: it was there before, or stays).
fn occlude(
    o: &Occluder,
    events: &mut Vec<RawEvent>,
    (w, h): (i32, i32),
    (t0, t1): (i64, i64),
    rng: &mut impl Rng,
) {
    let (x0, x1, y0, y1) = o.rect(w, h);
    let span = (t1 - t0) as f64;
    let (from, to) = (
        t0 + (o.during.0 * span).round() as i64,
        t0 + (o.during.1 * span).round() as i64,
    );
    events.retain(|e| {
        let inside = (x0..x1).contains(&(e.raw_x as i32)) && (y0..y1).contains(&(e.raw_y as i32));
        !(inside && e.t >= from && e.t <= to)
    });
    if x1 <= x0 || y1 <= y0 {
        return;
    }
    let border = (x0..x1)
        .flat_map(|x| [(x, y0), (x, y1 - 1)])
        .chain((y0..y1).flat_map(|y| [(x0, y), (x1 - 1, y)]));
    let border: Vec<(i32, i32)> = border.collect();
    for (at, on) in [(from, true), (to, false)] {
        if (at == t0 && on) || (at == t1 && !on) {
            continue;
        }
        for &(x, y) in &border {
            events.push(RawEvent {
                t: (at + rng.random_range(0..EDGE_BURST_US)).min(t1),
                raw_x: x as u16,
                raw_y: y as u16,
                on,
            });
        }
    }
}

/// The perturbations `evgest-classifier robustness` tests by default: each change between
/// cells alone, at the edge of (or beyond) the training ranges, then all of them at once.
pub const DEFAULT_PERTURBATIONS: &[&str] = &[
    "clean",
    "mirror",
    "shift=-20",
    "shift=20",
    "shift-y=15",
    "scale=0.8",
    "scale=1.2",
    "rotate=-10",
    "rotate=10",
    "speed=0.7",
    "speed=1.4",
    "dropout=0.5",
    "noise=0.2",
    "noise=3",
    "hot=20",
    "occlude=0.3+occlude-x=0.3",
    "occlude=0.5",
    "mirror+shift=15+scale=0.85+rotate=8+speed=1.2+dropout=0.2+noise=0.1+hot=10",
];

impl Occluder {
    /// With probability `p`: a rectangle of 20–50 % of each side, anywhere on the sensor,
    /// for a random 30–100 % of the recording. Draws nothing when `p` is 0.
    fn draw(p: f64, rng: &mut impl Rng) -> Option<Occluder> {
        if p <= 0.0 || rng.random::<f64>() >= p {
            return None;
        }
        let size = rng.random_range(0.2..=0.5);
        let length = rng.random_range(0.3..=1.0);
        let start = rng.random_range(0.0..=1.0 - length);
        Some(Occluder {
            size,
            centre: (rng.random_range(0.0..=1.0), rng.random_range(0.0..=1.0)),
            during: (start, start + length),
        })
    }
}

impl Augment {
    /// Draws one augmentation from `ranges`.
    pub fn draw(ranges: &AugmentRanges, rng: &mut impl Rng) -> Augment {
        let s = ranges.max_shift_px.max(0);
        let log_uniform = |lo: f64, hi: f64, rng: &mut dyn FnMut(f64, f64) -> f64| {
            let (lo, hi) = (lo.max(1e-3).ln(), hi.max(lo).max(1e-3).ln());
            if hi > lo { rng(lo, hi).exp() } else { lo.exp() }
        };
        let mut uniform = |lo: f64, hi: f64| rng.random_range(lo..=hi);
        let time_scale = log_uniform(ranges.min_time_scale, ranges.max_time_scale, &mut uniform);
        let max_scale = ranges.max_scale.max(1.0);
        let scale = log_uniform(1.0 / max_scale, max_scale, &mut uniform);
        let r = ranges.max_rotate_deg.abs();
        let rotate_deg = if r > 0.0 { uniform(-r, r) } else { 0.0 };
        let dropout = uniform(0.0, ranges.max_dropout.clamp(0.0, 1.0));
        let noise_rate = uniform(0.0, ranges.max_noise_rate.max(0.0));
        Augment {
            mirror: rng.random::<f64>() < ranges.mirror_probability,
            shift_x: rng.random_range(-s..=s),
            shift_y: rng.random_range(-s..=s),
            scale,
            rotate_deg,
            time_scale,
            dropout,
            noise_rate,
            hot_pixels: rng.random_range(0..=ranges.max_hot_pixels),
            occluder: Occluder::draw(ranges.occlude_probability, rng),
        }
    }

    /// Drop-out and noise only: a harder test of a recording, not a training variation.
    pub fn degradation(dropout: f64, noise_rate: f64) -> Augment {
        Augment {
            dropout,
            noise_rate,
            ..Augment::default()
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

    /// Applies the augmentation; the result is sorted in time and stays inside the sensor
    /// (events moved outside it are dropped, as a camera would not see them).
    pub fn apply(&self, events: &[RawEvent], sensor: Sensor, rng: &mut impl Rng) -> Vec<RawEvent> {
        let Some(first) = events.first() else {
            return vec![];
        };
        let t0 = first.t;
        let (w, h) = (sensor.width() as i32, sensor.height() as i32);
        let (cx, cy) = ((w - 1) as f64 / 2.0, (h - 1) as f64 / 2.0);
        let (sin, cos) = self.rotate_deg.to_radians().sin_cos();
        let (a, b) = (self.scale * cos, self.scale * sin);
        let affine = self.scale != 1.0 || self.rotate_deg != 0.0;
        let mut out: Vec<RawEvent> = Vec::with_capacity(events.len());
        for e in events {
            if self.dropout > 0.0 && rng.random::<f64>() < self.dropout {
                continue;
            }
            let mut x = e.raw_x as i32;
            if self.mirror {
                x = w - 1 - x;
            }
            let mut y = e.raw_y as i32;
            if affine {
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                x = (cx + a * dx - b * dy).round() as i32;
                y = (cy + b * dx + a * dy).round() as i32;
            }
            let (x, y) = (x + self.shift_x, y + self.shift_y);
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
        let period_us = (1e6 / HOT_PIXEL_RATE_HZ) as i64;
        for _ in 0..self.hot_pixels {
            let (x, y) = (rng.random_range(0..w) as u16, rng.random_range(0..h) as u16);
            let mut t = t0 + rng.random_range(0..period_us);
            while t <= t0 + duration {
                out.push(RawEvent {
                    t,
                    raw_x: x,
                    raw_y: y,
                    on: true,
                });
                t += period_us;
            }
        }
        if let Some(o) = &self.occluder {
            occlude(o, &mut out, (w, h), (t0, t0 + duration), rng);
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
            ..Augment::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let out = a.apply(
            &[ev(100, 0, 5), ev(150, 239, 5), ev(200, 10, 0)],
            Sensor::DAVIS240C,
            &mut rng,
        );
        // x=239+2 leaves the sensor, y=0-1 too: only the first survives, time unchanged at t0.
        assert_eq!(out, vec![ev(100, 2, 4)]);
        let out = a.apply(&[ev(100, 0, 5), ev(150, 1, 5)], Sensor::DAVIS240C, &mut rng);
        assert_eq!(out[1].t, 200);
    }

    #[test]
    fn dropout_and_noise_change_the_count_deterministically() {
        let events: Vec<RawEvent> = (0..10_000).map(|i| ev(i * 100, 5, 5)).collect();
        let a = Augment {
            dropout: 0.5,
            ..Augment::default()
        };
        let n = a
            .apply(
                &events,
                Sensor::DAVIS240C,
                &mut ChaCha8Rng::seed_from_u64(3),
            )
            .len();
        assert!((4500..5500).contains(&n), "{n}");
        assert_eq!(
            n,
            a.apply(
                &events,
                Sensor::DAVIS240C,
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
            Sensor::DAVIS240C,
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
        let mut mirrored = 0;
        for _ in 0..200 {
            let a = Augment::draw(&r, &mut rng);
            assert!(a.shift_x.abs() <= 20 && a.shift_y.abs() <= 20);
            assert!((1.0 / 1.4 - 1e-9..=1.0 / 0.7 + 1e-9).contains(&a.time_scale));
            assert!((1.0 / 1.2 - 1e-9..=1.2 + 1e-9).contains(&a.scale));
            assert!(a.rotate_deg.abs() <= 10.0 && a.hot_pixels <= 20);
            assert!((0.0..=0.3).contains(&a.dropout));
            mirrored += a.mirror as u32;
        }
        assert!((60..140).contains(&mirrored), "{mirrored}");
        // The first default's ranges draw no mirror, scale, rotation or hot pixel.
        let a = Augment::draw(&AugmentRanges::legacy(), &mut rng);
        assert!(!a.mirror && a.scale == 1.0 && a.rotate_deg == 0.0 && a.hot_pixels == 0);
    }

    #[test]
    fn mirror_scale_and_rotation_move_events_about_the_centre() {
        let s = Sensor::DAVIS240C;
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let apply = |spec: &str, e: RawEvent, rng: &mut ChaCha8Rng| {
            spec.parse::<Augment>().unwrap().apply(&[e], s, rng)
        };
        assert_eq!(apply("mirror", ev(0, 0, 7), &mut rng), vec![ev(0, 239, 7)]);
        assert_eq!(apply("mirror", ev(0, 200, 7), &mut rng), vec![ev(0, 39, 7)]);
        // The centre (119.5, 89.5) stays; a point 40 px right of it comes 20 px near at 0.5×.
        assert_eq!(
            apply("scale=0.5", ev(0, 160, 90), &mut rng),
            vec![ev(0, 140, 90)]
        );
        // A quarter turn takes +x to +y.
        assert_eq!(
            apply("rotate=90", ev(0, 160, 90), &mut rng),
            vec![ev(0, 119, 130)]
        );
        // Pushed off the sensor: gone.
        assert!(apply("scale=2", ev(0, 230, 90), &mut rng).is_empty());
        // Mirror first, then shift.
        assert_eq!(
            apply("mirror+shift=-9", ev(0, 0, 7), &mut rng),
            vec![ev(0, 230, 7)]
        );
    }

    #[test]
    fn speed_and_hot_pixels() {
        let events: Vec<RawEvent> = (0..=100).map(|i| ev(i * 10_000, 5, 5)).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let fast =
            "speed=2"
                .parse::<Augment>()
                .unwrap()
                .apply(&events, Sensor::DAVIS240C, &mut rng);
        assert_eq!(fast.last().unwrap().t, 500_000);
        let hot = "hot=3"
            .parse::<Augment>()
            .unwrap()
            .apply(&events, Sensor::DAVIS240C, &mut rng);
        // 3 pixels at 200 Hz over 1 s: 200 events each, on top of the 101.
        assert_eq!(hot.len(), 101 + 3 * 200);
        assert!(hot.windows(2).all(|w| w[0].t <= w[1].t));
    }

    #[test]
    fn specs_parse_or_say_what_is_allowed() {
        assert_eq!("clean".parse::<Augment>().unwrap(), Augment::default());
        let a: Augment = "mirror + scale=0.8+speed=1.25+hot=4".parse().unwrap();
        assert!(a.mirror && a.scale == 0.8 && a.time_scale == 0.8 && a.hot_pixels == 4);
        for bad in [
            "mirrors",
            "scale",
            "scale=x",
            "scale=9",
            "dropout=2",
            "mirror+",
            "clean=1",
        ] {
            let e = bad.parse::<Augment>().unwrap_err().to_string();
            assert!(e.contains(bad) && e.contains("from: clean, mirror"), "{e}");
        }
        for spec in DEFAULT_PERTURBATIONS {
            spec.parse::<Augment>().unwrap();
        }
    }

    #[test]
    fn an_occluder_hides_its_rectangle_while_there_and_its_edges_fire_as_it_comes_and_goes() {
        let a: Augment = "occlude=0.5".parse().unwrap();
        assert_eq!(
            a.occluder,
            Some(Occluder {
                size: 0.5,
                centre: (0.5, 0.5),
                during: (0.0, 1.0)
            })
        );
        // A 240×180 sensor: the occluder covers x 60..180, y 45..135 for the whole clip.
        let events = [ev(0, 10, 10), ev(100_000, 120, 90), ev(200_000, 200, 90)];
        let out = a.apply_seeded(&events, Sensor::DAVIS240C, 1);
        assert!(
            out.iter().all(|e| !(e.raw_x == 120 && e.raw_y == 90)),
            "inside: hidden"
        );
        assert!(out.contains(&ev(0, 10, 10)) && out.contains(&ev(200_000, 200, 90)));
        // There from the first event to the last: no edge bursts at the clip's own ends.
        assert_eq!(out.len(), 2);
        // For the middle of the clip only: the border (2 × 120 + 2 × 90 pixels) fires ON as it
        // arrives and OFF as it leaves, each within EDGE_BURST_US.
        let mut late = a;
        late.occluder.as_mut().unwrap().during = (0.25, 0.75);
        let out = late.apply_seeded(&events, Sensor::DAVIS240C, 1);
        let border = 2 * 120 + 2 * 90;
        let on: Vec<_> = out
            .iter()
            .filter(|e| e.on && e.raw_x != 10 && e.raw_x != 200)
            .collect();
        let off: Vec<_> = out.iter().filter(|e| !e.on).collect();
        assert_eq!((on.len(), off.len()), (border, border));
        assert!(
            on.iter()
                .all(|e| (50_000..50_000 + EDGE_BURST_US).contains(&e.t))
        );
        assert!(
            off.iter()
                .all(|e| (150_000..150_000 + EDGE_BURST_US).contains(&e.t))
        );
        assert!(
            on.iter()
                .all(|e| e.raw_x == 60 || e.raw_x == 179 || e.raw_y == 45 || e.raw_y == 134)
        );
        assert!(out.windows(2).all(|w| w[0].t <= w[1].t), "sorted in time");
        assert!(
            "occlude-x=0.2".parse::<Augment>().is_err(),
            "needs occlude= first"
        );
    }

    #[test]
    fn occlusion_is_drawn_only_when_asked_and_leaves_the_other_draws_alone() {
        let ranges = AugmentRanges::default();
        let mut with = ranges;
        with.occlude_probability = 1.0;
        let (mut a, mut b) = (ChaCha8Rng::seed_from_u64(3), ChaCha8Rng::seed_from_u64(3));
        let plain = Augment::draw(&ranges, &mut a);
        let occluded = Augment::draw(&with, &mut b);
        assert_eq!(plain.occluder, None);
        let o = occluded.occluder.expect("drawn with probability 1");
        assert!((0.2..=0.5).contains(&o.size) && o.during.1 - o.during.0 >= 0.3 - 1e-12);
        assert_eq!(
            Augment {
                occluder: None,
                ..occluded
            },
            plain,
            "the draws before it are those of the seed without occlusion"
        );
    }
}
