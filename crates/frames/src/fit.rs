//! Fitting a camera to a model: a region of interest, then binning of event coordinates,
//! before TBR.
//!
//! A model is trained at one geometry (the default model: a DAVIS240C's 240×180, the whole
//! sensor). A camera of another size gives it frames of the same shape and a comparable
//! event density when its events are first cropped to a region of the model's aspect ratio
//! and then binned onto a coarser grid: since a TBR bit is "any event in the bin", binning is
//! what a lower-resolution sensor seeing the same scene would record. [`Fit::resolve`]
//! chooses both from what the user asked (`--roi x,y,w,h|auto|full`, `--downscale N|auto`)
//! and the model's geometry: `N` bins `N×N` sensor pixels into one; `auto` keeps the
//! region's own grid when it is within [`AUTO_TOLERANCE`]× of the model's on each side (a
//! DAVIS346 for a 240×180 model), and otherwise maps the region onto the model's grid
//! exactly (`N×N` bins where the ratio is a whole `N`, as 960×720 → 240×180; a rational
//! scale where not, as 640×480 → 240×180, each TBR pixel taking 2 or 3 sensor columns).
//! [`FitMap::apply`] maps events, counting those outside the region. The fit for a camera of
//! the model's own size is the identity, which [`FitMap::apply`] passes through without
//! copying.

use evgest_formats::event::Event;

/// A rectangle of sensor pixels, in image coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Roi {
    /// The region's left column, pixels from the sensor's left edge.
    pub x: u16,
    /// The region's top row, pixels from the sensor's top edge.
    pub y: u16,
    /// Columns in the region, pixels.
    pub width: u16,
    /// Rows in the region, pixels.
    pub height: u16,
}

impl std::fmt::Display for Roi {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{},{},{},{}", self.x, self.y, self.width, self.height)
    }
}

/// What the user asked for the region of interest.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum RoiChoice {
    /// The largest centred region of the model's aspect ratio (the whole sensor when the
    /// aspect ratios agree within 1 %).
    #[default]
    Auto,
    /// The whole sensor.
    Full,
    /// This rectangle.
    Rect(Roi),
}

/// What the user asked for binning.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Downscale {
    /// The factor that brings the region closest to the model's geometry.
    #[default]
    Auto,
    /// `N×N` sensor pixels into one.
    Factor(u16),
}

/// The largest binning factor.
pub const MAX_DOWNSCALE: u16 = 16;

/// A region within this factor of the model's grid on each side keeps its own grid under
/// `--downscale auto` (the classifier's tolerance for a frame's geometry is the same).
pub const AUTO_TOLERANCE: f64 = 1.5;

/// How the region's pixels become TBR pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scale {
    /// `N×N` sensor pixels into one (1: the region's own grid).
    Bin(u16),
    /// The region onto a `width × height` grid, each axis by its own rational factor.
    To(u16, u16),
}

/// A fit that cannot be; the message says what is wrong.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidFit(pub String);

impl std::str::FromStr for RoiChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<RoiChoice, String> {
        match s.trim() {
            "auto" => return Ok(RoiChoice::Auto),
            "full" => return Ok(RoiChoice::Full),
            _ => {}
        }
        let parts: Vec<Option<u16>> = s.split(',').map(|p| p.trim().parse().ok()).collect();
        match parts[..] {
            [Some(x), Some(y), Some(width), Some(height)] if width > 0 && height > 0 => {
                Ok(RoiChoice::Rect(Roi {
                    x,
                    y,
                    width,
                    height,
                }))
            }
            _ => Err(format!(
                "--roi '{s}': expected x,y,width,height in sensor pixels (e.g. 160,0,960,720), \
                 auto or full"
            )),
        }
    }
}

impl std::fmt::Display for RoiChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RoiChoice::Auto => f.write_str("auto"),
            RoiChoice::Full => f.write_str("full"),
            RoiChoice::Rect(r) => write!(f, "{},{},{},{}", r.x, r.y, r.width, r.height),
        }
    }
}

impl std::str::FromStr for Downscale {
    type Err = String;
    fn from_str(s: &str) -> Result<Downscale, String> {
        if s.trim() == "auto" {
            return Ok(Downscale::Auto);
        }
        match s.trim().parse::<u16>() {
            Ok(n) if (1..=MAX_DOWNSCALE).contains(&n) => Ok(Downscale::Factor(n)),
            _ => Err(format!(
                "--downscale '{s}': expected auto or a factor 1..={MAX_DOWNSCALE}"
            )),
        }
    }
}

impl std::fmt::Display for Downscale {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Downscale::Auto => f.write_str("auto"),
            Downscale::Factor(n) => write!(f, "{n}"),
        }
    }
}

/// A resolved fit: the region, the scale, and the TBR grid they give.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Fit {
    sensor: (u16, u16),
    roi: Roi,
    scale: Scale,
}

impl Fit {
    /// No crop, no binning: the sensor's own grid.
    pub fn identity(width: u16, height: u16) -> Fit {
        Fit {
            sensor: (width, height),
            roi: Roi {
                x: 0,
                y: 0,
                width,
                height,
            },
            scale: Scale::Bin(1),
        }
    }

    /// The fit of a `width × height` sensor to a model trained at `model` (w, h).
    pub fn resolve(
        (width, height): (u16, u16),
        roi: RoiChoice,
        downscale: Downscale,
        model: (u16, u16),
    ) -> Result<Fit, InvalidFit> {
        let roi = match roi {
            RoiChoice::Full => Fit::identity(width, height).roi,
            RoiChoice::Auto => centred_aspect((width, height), model),
            RoiChoice::Rect(r) => {
                if r.x as u32 + r.width as u32 > width as u32
                    || r.y as u32 + r.height as u32 > height as u32
                {
                    return Err(InvalidFit(format!(
                        "--roi {},{},{},{} reaches past the {width}×{height} sensor",
                        r.x, r.y, r.width, r.height
                    )));
                }
                r
            }
        };
        let scale = match downscale {
            Downscale::Factor(n) => Scale::Bin(n),
            Downscale::Auto => auto_scale(roi, model),
        };
        Ok(Fit {
            sensor: (width, height),
            roi,
            scale,
        })
    }

    /// The sensor size it was resolved for.
    pub fn sensor(&self) -> (u16, u16) {
        self.sensor
    }

    /// The region of the sensor that events are cropped to.
    pub fn roi(&self) -> Roi {
        self.roi
    }

    /// How the region's pixels become TBR pixels.
    pub fn scale(&self) -> Scale {
        self.scale
    }

    /// The TBR grid: the region's size divided by the bin, rounded up, or the grid mapped to.
    pub fn output_size(&self) -> (u16, u16) {
        match self.scale {
            Scale::Bin(n) => (self.roi.width.div_ceil(n), self.roi.height.div_ceil(n)),
            Scale::To(w, h) => (w, h),
        }
    }

    /// Whether it passes events through unchanged.
    pub fn is_identity(&self) -> bool {
        *self == Fit::identity(self.sensor.0, self.sensor.1)
    }

    /// One pixel of the sensor → its TBR pixel, `None` outside the region.
    #[inline]
    pub fn map(&self, x: u16, y: u16) -> Option<(u16, u16)> {
        let (dx, dy) = (x.wrapping_sub(self.roi.x), y.wrapping_sub(self.roi.y));
        if dx >= self.roi.width || dy >= self.roi.height {
            return None;
        }
        Some(match self.scale {
            Scale::Bin(n) => (dx / n, dy / n),
            Scale::To(w, h) => (
                (dx as u32 * w as u32 / self.roi.width as u32) as u16,
                (dy as u32 * h as u32 / self.roi.height as u32) as u16,
            ),
        })
    }

    /// The scale in words: `÷ 4`, `→ 240×180`.
    pub fn describe_scale(&self) -> String {
        match self.scale {
            Scale::Bin(n) => format!("÷ {n}"),
            Scale::To(w, h) => format!("→ {w}×{h}"),
        }
    }

    /// A line for a start-up message: `1280×720 → roi 160,0,960,720 ÷ 4 → 240×180`.
    pub fn describe(&self) -> String {
        let (w, h) = self.output_size();
        if self.is_identity() {
            return format!("{}×{} (the sensor's own grid)", w, h);
        }
        format!(
            "{}×{} → roi {} {} → {w}×{h}",
            self.sensor.0,
            self.sensor.1,
            self.roi,
            self.describe_scale()
        )
    }
}

/// A [`Fit`] as two lookup tables, one a column, one a row (the fit is separable), so an
/// event is mapped without a division or a branch: the crop of a 1280×720 camera drops a
/// quarter of the events at random, and a branch on it missed that often (the framer spent
/// two thirds of its time mapping at 130 M events/s).
#[derive(Clone, Debug)]
pub struct FitMap {
    identity: bool,
    /// TBR column per sensor column; the last entry, [`OUTSIDE`], stands for every column
    /// at or past the region's right edge.
    columns: Vec<u16>,
    rows: Vec<u16>,
}

/// A table entry for a sensor column or row outside the region.
const OUTSIDE: u16 = u16::MAX;

impl FitMap {
    /// The tables of `fit`.
    pub fn new(fit: &Fit) -> FitMap {
        let roi = fit.roi;
        let axis = |end: u16, coordinate: &dyn Fn(u16) -> Option<u16>| -> Vec<u16> {
            (0..end)
                .map(|v| coordinate(v).unwrap_or(OUTSIDE))
                .chain([OUTSIDE])
                .collect()
        };
        FitMap {
            identity: fit.is_identity(),
            columns: axis(roi.x + roi.width, &|x| fit.map(x, roi.y).map(|(c, _)| c)),
            rows: axis(roi.y + roi.height, &|y| fit.map(roi.x, y).map(|(_, r)| r)),
        }
    }

    /// The events of `input` inside the region, on the TBR grid: `input` itself for the
    /// identity, else `scratch` refilled. The second value counts events outside the region.
    pub fn apply<'a>(&self, input: &'a [Event], scratch: &'a mut Vec<Event>) -> (&'a [Event], u64) {
        if self.identity {
            return (input, 0);
        }
        let (columns, rows) = (&self.columns[..], &self.rows[..]);
        let (last_column, last_row) = (columns.len() - 1, rows.len() - 1);
        scratch.clear();
        scratch.reserve(input.len());
        let out = scratch.as_mut_ptr();
        let mut len = 0;
        for e in input {
            let x = columns[(e.x as usize).min(last_column)];
            let y = rows[(e.y as usize).min(last_row)];
            // SAFETY: `len` < `input.len()` <= the capacity reserved; each event writes its
            // slot and keeps it only when inside (`len` grows by at most one an event).
            unsafe { out.add(len).write(Event { x, y, ..*e }) };
            len += ((x != OUTSIDE) & (y != OUTSIDE)) as usize;
        }
        // SAFETY: the first `len` slots are written events.
        unsafe { scratch.set_len(len) };
        (scratch, (input.len() - len) as u64)
    }
}

/// `--downscale auto`: the region's own grid within [`AUTO_TOLERANCE`] of the model's, else
/// the model's grid (as whole bins where the ratio is whole on both axes).
fn auto_scale(roi: Roi, (mw, mh): (u16, u16)) -> Scale {
    let (mw, mh) = (mw.max(1), mh.max(1));
    let ratio = (roi.width as f64 / mw as f64).min(roi.height as f64 / mh as f64);
    if ratio <= AUTO_TOLERANCE {
        return Scale::Bin(1);
    }
    let whole = roi.width / mw;
    if roi.width.is_multiple_of(mw) && roi.height.is_multiple_of(mh) && roi.height / mh == whole {
        return Scale::Bin(whole.min(MAX_DOWNSCALE));
    }
    Scale::To(mw.min(roi.width), mh.min(roi.height))
}

/// The largest centred region of `model`'s aspect ratio; the whole sensor when the two
/// agree within 1 % (a DAVIS346's 346×260 for a 240×180 model).
fn centred_aspect((w, h): (u16, u16), (mw, mh): (u16, u16)) -> Roi {
    let (sensor, model) = (w as f64 / h as f64, mw.max(1) as f64 / mh.max(1) as f64);
    if (sensor / model - 1.0).abs() <= 0.01 {
        return Fit::identity(w, h).roi;
    }
    if sensor > model {
        let cw = ((h as f64 * model).round() as u16).clamp(1, w);
        Roi {
            x: (w - cw) / 2,
            y: 0,
            width: cw,
            height: h,
        }
    } else {
        let ch = ((w as f64 / model).round() as u16).clamp(1, h);
        Roi {
            x: 0,
            y: (h - ch) / 2,
            width: w,
            height: ch,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MODEL: (u16, u16) = (240, 180);

    fn auto(w: u16, h: u16) -> Fit {
        Fit::resolve((w, h), RoiChoice::Auto, Downscale::Auto, MODEL).unwrap()
    }

    #[test]
    fn each_preset_fits_the_default_model() {
        // (sensor, its fit's TBR grid, region)
        let cases = [
            ((240, 180), (240, 180), (0, 0, 240, 180)),
            ((346, 260), (346, 260), (0, 0, 346, 260)),
            ((128, 128), (128, 96), (0, 16, 128, 96)),
            ((640, 480), (240, 180), (0, 0, 640, 480)),
            ((1280, 720), (240, 180), (160, 0, 960, 720)),
            ((320, 320), (320, 240), (0, 40, 320, 240)),
        ];
        for (sensor, grid, (x, y, w, h)) in cases {
            let f = auto(sensor.0, sensor.1);
            assert_eq!(f.output_size(), grid, "{sensor:?}");
            assert_eq!(
                f.roi(),
                Roi {
                    x,
                    y,
                    width: w,
                    height: h
                },
                "{sensor:?}"
            );
        }
        assert!(auto(240, 180).is_identity());
        assert_eq!(auto(1280, 720).scale(), Scale::Bin(4));
        assert_eq!(auto(640, 480).scale(), Scale::To(240, 180));
        assert_eq!(
            auto(1280, 720).describe(),
            "1280×720 → roi 160,0,960,720 ÷ 4 → 240×180"
        );
    }

    #[test]
    fn events_map_into_the_grid_and_outside_is_counted() {
        let f = auto(1280, 720);
        let input = [
            Event::new(1, 160, 0, true),    // the region's first pixel
            Event::new(2, 163, 3, false),   // same TBR pixel
            Event::new(3, 1119, 719, true), // the region's last pixel
            Event::new(4, 159, 10, true),   // left of it
            Event::new(5, 1120, 10, true),  // right of it
        ];
        let mut scratch = vec![];
        let (out, outside) = FitMap::new(&f).apply(&input, &mut scratch);
        assert_eq!(
            out.iter().map(|e| (e.t, e.x, e.y)).collect::<Vec<_>>(),
            vec![(1, 0, 0), (2, 0, 0), (3, 239, 179)]
        );
        assert_eq!(outside, 2);
        let id = Fit::identity(240, 180);
        let (same, none) = FitMap::new(&id).apply(&input, &mut scratch);
        assert_eq!((same.as_ptr(), none), (input.as_ptr(), 0));
    }

    #[test]
    fn the_tables_map_every_pixel_as_the_fit_does() {
        let fits = [
            auto(1280, 720),
            auto(640, 480),
            auto(346, 260),
            auto(320, 320),
            Fit::resolve(
                (640, 480),
                RoiChoice::Rect(Roi {
                    x: 7,
                    y: 11,
                    width: 300,
                    height: 200,
                }),
                Downscale::Factor(3),
                (240, 180),
            )
            .unwrap(),
        ];
        for f in fits {
            let (w, h) = f.sensor();
            // Every pixel, and but for the identity (which passes events through unseen)
            // coordinates past the sensor's edges: never from a stage, but never a panic
            // or an event either.
            let past = if f.is_identity() { 0 } else { 3 };
            let input: Vec<Event> = (0..w + past)
                .flat_map(|x| (0..h + past).map(move |y| Event::new(x as i64, x, y, true)))
                .chain((past > 0).then(|| Event::new(0, u16::MAX, u16::MAX, false)))
                .collect();
            let want: Vec<Event> = input
                .iter()
                .filter_map(|e| f.map(e.x, e.y).map(|(x, y)| Event { x, y, ..*e }))
                .collect();
            let mut scratch = vec![];
            let (got, outside) = FitMap::new(&f).apply(&input, &mut scratch);
            assert!(got == &want[..], "{}", f.describe());
            assert_eq!(outside as usize, input.len() - want.len());
        }
    }

    #[test]
    fn choices_parse_and_bad_ones_say_why() {
        assert_eq!("auto".parse::<RoiChoice>().unwrap(), RoiChoice::Auto);
        assert_eq!(
            "10, 20,30,40".parse::<RoiChoice>().unwrap(),
            RoiChoice::Rect(Roi {
                x: 10,
                y: 20,
                width: 30,
                height: 40
            })
        );
        assert!(
            "1,2,3"
                .parse::<RoiChoice>()
                .unwrap_err()
                .contains("x,y,width,height")
        );
        assert!("1,2,0,4".parse::<RoiChoice>().is_err());
        assert_eq!("3".parse::<Downscale>().unwrap(), Downscale::Factor(3));
        assert!("0".parse::<Downscale>().unwrap_err().contains("1..=16"));
        let e = Fit::resolve(
            (240, 180),
            "200,0,50,10".parse().unwrap(),
            Downscale::Auto,
            MODEL,
        )
        .unwrap_err();
        assert!(e.0.contains("reaches past the 240×180 sensor"), "{e}");
        let f = Fit::resolve((1280, 720), RoiChoice::Full, Downscale::Factor(3), MODEL).unwrap();
        assert_eq!(f.output_size(), (427, 240));
        assert_eq!(f.map(1279, 719), Some((426, 239)));
        // A rational scale: 640 columns onto 240, every pixel inside, each TBR column 2 or 3
        // sensor columns wide.
        let f = auto(640, 480);
        let mut widths = [0u32; 240];
        for x in 0..640 {
            let (tx, ty) = f.map(x, 479).unwrap();
            assert_eq!(ty, 179);
            widths[tx as usize] += 1;
        }
        assert!(widths.iter().all(|&w| w == 2 || w == 3), "{widths:?}");
    }
}
