//! The camera options every stage that reads events shares, declared once so the flags,
//! the cell file's keys and their help agree: [`SensorArgs`] (`--sensor` a preset or
//! `WIDTHxHEIGHT`, `--width/--height` for a camera of another size) and, where frames are
//! made, [`FitArgs`] (`--roi`, `--downscale`: how the camera is fitted to the model, see
//! [`evgest_frames::fit`]).

use evgest_formats::sensor::{MAX_SIDE, Sensor};
use evgest_frames::fit::{Downscale, Fit, InvalidFit, RoiChoice};

/// `--sensor`, `--width`, `--height`.
#[derive(clap::Args, Clone, Debug)]
pub struct SensorArgs {
    /// The camera: a preset (davis240c, davis346, dvs128, dvxplorer, imx636, genx320,
    /// gen31) or WIDTHxHEIGHT (e.g. 1280x720). Sets the image size and, for jAER words,
    /// the address layout (DAVIS for every preset but dvs128).
    #[arg(long, default_value = "davis240c", value_name = "SENSOR")]
    pub sensor: Sensor,
    /// The camera's width in pixels, for a size no preset has (with --height); the
    /// address layout stays --sensor's.
    #[arg(long, requires = "height", value_name = "PX", value_parser = side())]
    pub width: Option<u16>,
    /// The camera's height in pixels (with --width).
    #[arg(long, requires = "width", value_name = "PX", value_parser = side())]
    pub height: Option<u16>,
}

fn side() -> clap::builder::RangedI64ValueParser<u16> {
    clap::value_parser!(u16).range(1..=MAX_SIDE as i64)
}

impl Default for SensorArgs {
    fn default() -> Self {
        SensorArgs {
            sensor: Sensor::DAVIS240C,
            width: None,
            height: None,
        }
    }
}

impl SensorArgs {
    /// The camera these options name.
    pub fn sensor(&self) -> Sensor {
        match (self.width, self.height) {
            (Some(w), Some(h)) => self
                .sensor
                .with_size(w, h)
                .expect("clap keeps --width and --height within 1..=MAX_SIDE"),
            _ => self.sensor,
        }
    }
}

/// `--roi`, `--downscale`.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct FitArgs {
    /// The region of the sensor the model sees: X,Y,WIDTH,HEIGHT in sensor pixels, auto
    /// (the largest centred region of the model's aspect ratio: the whole sensor when they
    /// agree) or full.
    #[arg(long, default_value = "auto", value_name = "X,Y,W,H|auto|full")]
    pub roi: RoiChoice,
    /// Sensor pixels binned into one TBR pixel along each side: a factor 1..=16, or auto
    /// (the factor that brings the region nearest the model's geometry).
    #[arg(long, default_value = "auto", value_name = "N|auto")]
    pub downscale: Downscale,
}

impl FitArgs {
    /// The fit of `sensor` to a model trained on a `model` grid.
    pub fn fit(&self, sensor: Sensor, model: (u16, u16)) -> Result<Fit, InvalidFit> {
        Fit::resolve(
            (sensor.width(), sensor.height()),
            self.roi,
            self.downscale,
            model,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        camera: SensorArgs,
    }

    fn parse(args: &[&str]) -> Result<Sensor, clap::Error> {
        Cli::try_parse_from(std::iter::once("x").chain(args.iter().copied()))
            .map(|c| c.camera.sensor())
    }

    #[test]
    fn presets_sizes_and_both_sides() {
        assert_eq!(parse(&[]).unwrap(), Sensor::DAVIS240C);
        assert_eq!(parse(&["--sensor", "imx636"]).unwrap(), Sensor::IMX636);
        let s = parse(&["--width", "800", "--height", "600"]).unwrap();
        assert_eq!(
            (s.width(), s.height(), s.name()),
            (800, 600, "800x600".into())
        );
        assert_eq!(parse(&["--sensor", "800x600"]).unwrap(), s);
        let s = parse(&["--sensor", "dvs128", "--width", "64", "--height", "64"]).unwrap();
        assert_eq!(s.layout(), evgest_formats::sensor::AddressLayout::Dvs128);
    }

    #[test]
    fn refusals_say_what_is_wrong() {
        assert!(parse(&["--width", "800"]).is_err());
        let e = parse(&["--width", "0", "--height", "10"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("1..=2048"), "{e}");
        let e = parse(&["--sensor", "kinect"]).unwrap_err().to_string();
        assert!(e.contains("WIDTHxHEIGHT"), "{e}");
    }
}
