//! Sensor geometry and the one place where raw address fields become image coordinates.
//!
//! jAER, EDAT24 `.npy` files and AEDAT 2.0 recordings all carry the *raw* address fields of
//! the chip: `raw_x` counts from the side jAER mirrors, `raw_y` counts from the bottom row.
//! evgest works in image coordinates (column 0 = left, row 0 = top, as a picture and
//! OpenCV see it). [`Sensor::to_image`] is the only conversion; every reader and decoder
//! goes through it, so a `.npy` recording and the same recording replayed through the jAER
//! decoder give identical frames.

use serde::{Deserialize, Serialize};

/// The event cameras whose raw address layout evgest decodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Sensor {
    /// iniVation DAVIS240C, 240×180 (the EDAT24 camera).
    Davis240c,
    /// iniVation DAVIS346, 346×260.
    Davis346,
    /// iniVation DVS128, 128×128.
    Dvs128,
}

/// What one 32-bit raw address word describes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AddressKind {
    /// A DVS brightness-change event, raw fields.
    Dvs(RawDvs),
    /// An APS (frame) or IMU sample: bit 31 set on DAVIS chips.
    ApsImu,
    /// An external input event: bit 10 set on DAVIS chips.
    External,
}

/// The raw address fields of a DVS event, before any coordinate flip.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RawDvs {
    pub raw_x: u16,
    pub raw_y: u16,
    /// true = ON (brightness increase).
    pub on: bool,
}

const DAVIS_APS_IMU_BIT: u32 = 1 << 31;
const DAVIS_EXTERNAL_BIT: u32 = 1 << 10;
const DAVIS_Y_SHIFT: u32 = 22;
const DAVIS_Y_MASK: u32 = 0x1FF; // bits 30..22
const DAVIS_X_SHIFT: u32 = 12;
const DAVIS_X_MASK: u32 = 0x3FF; // bits 21..12
const DAVIS_POL_BIT: u32 = 1 << 11;

const DVS128_X_SHIFT: u32 = 1;
const DVS128_X_MASK: u32 = 0x7F;
const DVS128_Y_SHIFT: u32 = 8;
const DVS128_Y_MASK: u32 = 0x7F;

impl Sensor {
    /// All supported sensors, for help texts and tests.
    pub const ALL: [Sensor; 3] = [Sensor::Davis240c, Sensor::Davis346, Sensor::Dvs128];

    /// Width in pixels.
    #[inline]
    pub fn width(self) -> u16 {
        match self {
            Sensor::Davis240c => 240,
            Sensor::Davis346 => 346,
            Sensor::Dvs128 => 128,
        }
    }

    /// Height in pixels.
    #[inline]
    pub fn height(self) -> u16 {
        match self {
            Sensor::Davis240c => 180,
            Sensor::Davis346 => 260,
            Sensor::Dvs128 => 128,
        }
    }

    /// The sensor with this resolution, if evgest knows one.
    pub fn from_size(width: u16, height: u16) -> Option<Sensor> {
        Sensor::ALL
            .into_iter()
            .find(|s| s.width() == width && s.height() == height)
    }

    /// The lower-case name used on command lines and in files.
    pub fn name(self) -> &'static str {
        match self {
            Sensor::Davis240c => "davis240c",
            Sensor::Davis346 => "davis346",
            Sensor::Dvs128 => "dvs128",
        }
    }

    /// Splits a raw jAER address word into its fields (no range check, no flip).
    #[inline]
    pub fn decode_address(self, addr: u32) -> AddressKind {
        match self {
            Sensor::Davis240c | Sensor::Davis346 => {
                if addr & DAVIS_APS_IMU_BIT != 0 {
                    AddressKind::ApsImu
                } else if addr & DAVIS_EXTERNAL_BIT != 0 {
                    AddressKind::External
                } else {
                    AddressKind::Dvs(RawDvs {
                        raw_x: ((addr >> DAVIS_X_SHIFT) & DAVIS_X_MASK) as u16,
                        raw_y: ((addr >> DAVIS_Y_SHIFT) & DAVIS_Y_MASK) as u16,
                        on: addr & DAVIS_POL_BIT != 0,
                    })
                }
            }
            // DVS128 (jAER's DVS128 extractor): bit 15 marks special/external events,
            // bit 0 is the type: 0 = ON, 1 = OFF.
            Sensor::Dvs128 => {
                if addr & (1 << 15) != 0 {
                    AddressKind::External
                } else {
                    AddressKind::Dvs(RawDvs {
                        raw_x: ((addr >> DVS128_X_SHIFT) & DVS128_X_MASK) as u16,
                        raw_y: ((addr >> DVS128_Y_SHIFT) & DVS128_Y_MASK) as u16,
                        on: addr & 1 == 0,
                    })
                }
            }
        }
    }

    /// Builds the raw address word of a DVS event (the inverse of [`Sensor::decode_address`]).
    pub fn encode_address(self, ev: RawDvs) -> u32 {
        match self {
            Sensor::Davis240c | Sensor::Davis346 => {
                ((ev.raw_y as u32 & DAVIS_Y_MASK) << DAVIS_Y_SHIFT)
                    | ((ev.raw_x as u32 & DAVIS_X_MASK) << DAVIS_X_SHIFT)
                    | if ev.on { DAVIS_POL_BIT } else { 0 }
            }
            Sensor::Dvs128 => {
                ((ev.raw_y as u32 & DVS128_Y_MASK) << DVS128_Y_SHIFT)
                    | ((ev.raw_x as u32 & DVS128_X_MASK) << DVS128_X_SHIFT)
                    | if ev.on { 0 } else { 1 }
            }
        }
    }

    /// Raw fields → image coordinates `(column, row)`, or `None` when outside the sensor.
    ///
    /// jAER decodes `x = width-1-raw_x` for every chip here; its `y` counts from the bottom,
    /// so the image row is `height-1-raw_y`. This is the single coordinate convention.
    #[inline]
    pub fn to_image(self, raw_x: u16, raw_y: u16) -> Option<(u16, u16)> {
        let (w, h) = (self.width(), self.height());
        if raw_x >= w || raw_y >= h {
            return None;
        }
        Some((w - 1 - raw_x, h - 1 - raw_y))
    }

    /// Coordinates from libcaer-based tools (AEStream/SPIF, iniVation DV, AEDAT 4.0) →
    /// image coordinates, or `None` when outside the sensor.
    ///
    /// libcaer already gives the picture's orientation (column from the left, row from the
    /// top, as DV displays it), so nothing is flipped; a DV recording and the same scene seen
    /// through jAER (after [`Sensor::to_image`]) are the same image.
    #[inline]
    pub fn camera_image(self, x: u16, y: u16) -> Option<(u16, u16)> {
        (x < self.width() && y < self.height()).then_some((x, y))
    }

    /// Image coordinates → raw fields (the inverse of [`Sensor::to_image`]).
    pub fn to_raw(self, col: u16, row: u16) -> (u16, u16) {
        (self.width() - 1 - col, self.height() - 1 - row)
    }
}

impl std::str::FromStr for Sensor {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Sensor::ALL
            .into_iter()
            .find(|x| x.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| format!("unknown sensor '{s}': use davis240c, davis346 or dvs128"))
    }
}

impl std::fmt::Display for Sensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn davis_fields_by_hand() {
        // y = 5 (bits 30..22), x = 7 (bits 21..12), ON (bit 11).
        let addr = (5 << 22) | (7 << 12) | (1 << 11);
        assert_eq!(
            Sensor::Davis240c.decode_address(addr),
            AddressKind::Dvs(RawDvs {
                raw_x: 7,
                raw_y: 5,
                on: true
            })
        );
        assert_eq!(
            Sensor::Davis240c.decode_address(addr | (1 << 31)),
            AddressKind::ApsImu
        );
        assert_eq!(
            Sensor::Davis240c.decode_address(addr | (1 << 10)),
            AddressKind::External
        );
    }

    #[test]
    fn davis346_uses_nine_bit_y() {
        let ev = RawDvs {
            raw_x: 345,
            raw_y: 259,
            on: false,
        };
        let addr = Sensor::Davis346.encode_address(ev);
        assert_eq!(Sensor::Davis346.decode_address(addr), AddressKind::Dvs(ev));
        assert_eq!(addr >> 22, 259);
    }

    #[test]
    fn dvs128_fields_by_hand() {
        // x = 3 in bits 7..1, y = 100 in bits 14..8, type bit 0 = 1 (OFF).
        let addr = (100 << 8) | (3 << 1) | 1;
        assert_eq!(
            Sensor::Dvs128.decode_address(addr),
            AddressKind::Dvs(RawDvs {
                raw_x: 3,
                raw_y: 100,
                on: false
            })
        );
    }

    #[test]
    fn encode_decode_round_trip_every_sensor() {
        for s in Sensor::ALL {
            for (x, y, on) in [
                (0, 0, true),
                (s.width() - 1, s.height() - 1, false),
                (17, 9, true),
            ] {
                let ev = RawDvs {
                    raw_x: x,
                    raw_y: y,
                    on,
                };
                assert_eq!(
                    s.decode_address(s.encode_address(ev)),
                    AddressKind::Dvs(ev),
                    "{s}"
                );
            }
        }
    }

    #[test]
    fn image_coordinates_flip_x_and_y() {
        let s = Sensor::Davis240c;
        assert_eq!(s.to_image(0, 0), Some((239, 179)));
        assert_eq!(s.to_image(239, 179), Some((0, 0)));
        assert_eq!(s.to_image(240, 0), None);
        assert_eq!(s.to_image(0, 180), None);
        assert_eq!(s.to_raw(239, 179), (0, 0));
        assert_eq!(s.camera_image(239, 179), Some((239, 179)));
        assert_eq!(s.camera_image(240, 0), None);
        assert_eq!(s.camera_image(0, 180), None);
    }

    #[test]
    fn names_parse() {
        assert_eq!("DAVIS346".parse::<Sensor>().unwrap(), Sensor::Davis346);
        assert!(
            "davis999"
                .parse::<Sensor>()
                .unwrap_err()
                .contains("unknown sensor")
        );
        assert_eq!(Sensor::from_size(240, 180), Some(Sensor::Davis240c));
    }
}
