//! A recording as another camera would have recorded the same scene: its events mapped to
//! another sensor's geometry, for measuring how well the fit to a model
//! ([`evgest_frames::fit`]) carries a model to cameras it was not trained on.
//!
//! Exactly how: the recording's image fills the region that `--roi auto` of the other
//! camera looks at (the largest centred region of the recording's aspect ratio), so one
//! source pixel covers `s × s` of its pixels, `s` = region width / source width. A sensor
//! with `s²` times the pixels sees `s²` times the events of the same moving edges, so each
//! source event becomes `⌊s²⌋` events plus one more with probability `s² − ⌊s²⌋` (for
//! `s < 1`, a lower-resolution camera, most events vanish), each placed uniformly at random
//! inside the source pixel's `s × s` footprint (sub-pixel jitter), at the source event's
//! time and polarity. What lies outside the region stays dark: the recording never saw it.
//! Seeded, so a run can be repeated.

use evgest_formats::recording::RawEvent;
use evgest_formats::sensor::Sensor;
use evgest_frames::fit::{Downscale, Fit, RoiChoice};
use rand::{RngExt, SeedableRng};

/// `events` of a `from` recording (raw fields) as a `to` camera would record the scene
/// (raw fields of `to`), sorted in time.
pub fn to_geometry(events: &[RawEvent], from: Sensor, to: Sensor, seed: u64) -> Vec<RawEvent> {
    let model = (from.width(), from.height());
    let roi = Fit::resolve(
        (to.width(), to.height()),
        RoiChoice::Auto,
        Downscale::Auto,
        model,
    )
    .expect("the automatic fit always resolves")
    .roi();
    let s = roi.width as f64 / from.width() as f64;
    let sy = roi.height as f64 / from.height() as f64;
    let copies = s * sy;
    let (whole, extra) = (copies.floor() as u32, copies.fract());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity((events.len() as f64 * copies.max(0.1)) as usize + 1);
    for e in events {
        let Some((x, y)) = from.to_image(e.raw_x, e.raw_y) else {
            continue;
        };
        let n = whole + (rng.random::<f64>() < extra) as u32;
        for _ in 0..n {
            let tx = roi.x as f64 + (x as f64 + rng.random::<f64>()) * s;
            let ty = roi.y as f64 + (y as f64 + rng.random::<f64>()) * sy;
            let (tx, ty) = (tx as u16, ty as u16);
            let (tx, ty) = (
                tx.min(roi.x + roi.width - 1),
                ty.min(roi.y + roi.height - 1),
            );
            let (raw_x, raw_y) = to.to_raw(tx, ty);
            out.push(RawEvent { raw_x, raw_y, ..*e });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(x: u16, y: u16, t: i64) -> RawEvent {
        let (raw_x, raw_y) = Sensor::DAVIS240C.to_raw(x, y);
        RawEvent {
            t,
            raw_x,
            raw_y,
            on: true,
        }
    }

    #[test]
    fn an_hd_camera_sees_sixteen_events_in_each_footprint() {
        let events: Vec<_> = (0..1000).map(|i| at(10, 20, i)).collect();
        let out = to_geometry(&events, Sensor::DAVIS240C, Sensor::IMX636, 1);
        // s = 960 / 240 = 4: 16 events each, inside the 4×4 footprint at (160 + 40, 80).
        assert_eq!(out.len(), 16_000);
        for e in &out {
            let (x, y) = Sensor::IMX636.to_image(e.raw_x, e.raw_y).unwrap();
            assert!((200..204).contains(&x) && (80..84).contains(&y), "{x},{y}");
        }
        // Time order and times are kept.
        assert!(out.windows(2).all(|w| w[0].t <= w[1].t));
        // The fit brings them all back to the source pixel.
        let fit = Fit::resolve((1280, 720), RoiChoice::Auto, Downscale::Auto, (240, 180)).unwrap();
        let (x, y) = Sensor::IMX636.to_image(out[0].raw_x, out[0].raw_y).unwrap();
        assert_eq!(fit.map(x, y), Some((10, 20)));
    }

    #[test]
    fn fractional_and_smaller_scales_keep_the_expected_density() {
        let events: Vec<_> = (0..20_000)
            .map(|i| at((i % 240) as u16, 90, i as i64))
            .collect();
        // GenX320: region 320×240, s = 4/3, 16/9 ≈ 1.78 events each.
        let n = to_geometry(&events, Sensor::DAVIS240C, Sensor::GENX320, 2).len() as f64;
        assert!((n / 20_000.0 - 16.0 / 9.0).abs() < 0.03, "{n}");
        // DVS128: region 128×96, s = 0.533, 0.284 events each.
        let n = to_geometry(&events, Sensor::DAVIS240C, Sensor::DVS128, 3).len() as f64;
        assert!((n / 20_000.0 - 0.2844).abs() < 0.02, "{n}");
        // Same seed, same events.
        assert_eq!(
            to_geometry(&events, Sensor::DAVIS240C, Sensor::GEN31, 4),
            to_geometry(&events, Sensor::DAVIS240C, Sensor::GEN31, 4)
        );
    }
}
