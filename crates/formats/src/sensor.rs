//! Sensor geometry as data, and the one place where raw address fields become image
//! coordinates.
//!
//! A [`Sensor`] is a size (any `width × height` up to [`MAX_SIDE`] on a side) plus the
//! layout its jAER address words use. The cameras teams buy have presets ([`Sensor::ALL`]:
//! iniVation's DAVIS240C, DAVIS346, DVS128 and DVXplorer, Prophesee's IMX636, GenX320 and
//! Gen3.1); any other is `WxH` (`--sensor 1280x720`), or a preset's layout at another size
//! ([`Sensor::with_size`]).
//!
//! jAER, EDAT24 `.npy` files and AEDAT 2.0 recordings all carry the *raw* address fields of
//! the chip: `raw_x` counts from the side jAER mirrors, `raw_y` counts from the bottom row.
//! evgest works in image coordinates (column 0 = left, row 0 = top, as a picture and
//! OpenCV see it). [`Sensor::to_image`] is the only conversion; every reader and decoder
//! goes through it, so a `.npy` recording and the same recording replayed through the jAER
//! decoder give identical frames. Cameras that give image coordinates already (libcaer,
//! DV, Prophesee) enter through [`Sensor::camera_image`], or are kept in raw fields with
//! [`Sensor::to_raw`], its inverse.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// The longest side a sensor may have, in pixels (Prophesee's EVT 3.0 words hold 11-bit
/// coordinates; the largest sensor sold today is 1280×720).
pub const MAX_SIDE: u16 = 2048;

/// How a camera's 32-bit jAER address words hold an event.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum AddressLayout {
    /// DAVIS chips: bit 31 = APS/IMU, y = bits 30–22, x = bits 21–12, polarity = bit 11,
    /// bit 10 = external. Holds x < 1024 and y < 512.
    Davis,
    /// DVS128: bit 15 = external, y = bits 14–8, x = bits 7–1, bit 0 = OFF. Holds 128×128.
    Dvs128,
}

impl AddressLayout {
    /// The largest `(width, height)` whose every pixel a word of this layout can address.
    pub fn max_size(self) -> (u16, u16) {
        match self {
            AddressLayout::Davis => (DAVIS_X_MASK as u16 + 1, DAVIS_Y_MASK as u16 + 1),
            AddressLayout::Dvs128 => (DVS128_X_MASK as u16 + 1, DVS128_Y_MASK as u16 + 1),
        }
    }
}

/// A camera with a preset: its name, size, address layout and what it is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Preset {
    /// The name `--sensor` and files use, in lower case (`davis240c`).
    pub name: &'static str,
    /// Columns, in pixels.
    pub width: u16,
    /// Rows, in pixels.
    pub height: u16,
    /// How its jAER address words hold an event.
    pub layout: AddressLayout,
    /// Who makes it and how it usually reaches evgest.
    pub about: &'static str,
}

const PRESETS: [Preset; 7] = [
    Preset {
        name: "davis240c",
        width: 240,
        height: 180,
        layout: AddressLayout::Davis,
        about: "iniVation DAVIS240C (the EDAT24 camera), through jAER",
    },
    Preset {
        name: "davis346",
        width: 346,
        height: 260,
        layout: AddressLayout::Davis,
        about: "iniVation DAVIS346, through jAER, DV or libcaer_driver",
    },
    Preset {
        name: "dvs128",
        width: 128,
        height: 128,
        layout: AddressLayout::Dvs128,
        about: "iniVation DVS128, through jAER",
    },
    Preset {
        name: "dvxplorer",
        width: 640,
        height: 480,
        layout: AddressLayout::Davis,
        about: "iniVation DVXplorer, through DV or libcaer_driver",
    },
    Preset {
        name: "imx636",
        width: 1280,
        height: 720,
        layout: AddressLayout::Davis,
        about: "Sony IMX636 (Prophesee EVK4), through .raw files or metavision_driver",
    },
    Preset {
        name: "genx320",
        width: 320,
        height: 320,
        layout: AddressLayout::Davis,
        about: "Prophesee GenX320, through .raw files or metavision_driver",
    },
    Preset {
        name: "gen31",
        width: 640,
        height: 480,
        layout: AddressLayout::Davis,
        about: "Prophesee Gen3.1 VGA, through .raw files or metavision_driver",
    },
];

/// An event camera's geometry and address layout. Copy, 8 bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Sensor {
    width: u16,
    height: u16,
    layout: AddressLayout,
    /// Index into the presets, when the sensor is one of them at its own size.
    preset: Option<u8>,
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
    /// The x field of the address word (DAVIS: bits 21–12), counted from the side jAER
    /// mirrors.
    pub raw_x: u16,
    /// The y field of the address word (DAVIS: bits 30–22), 0 = bottom row.
    pub raw_y: u16,
    /// true = ON (brightness increase).
    pub on: bool,
}

/// A sensor that cannot be: the message says what is wrong and what is allowed.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidSensor(pub String);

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

const fn preset(i: usize) -> Sensor {
    Sensor {
        width: PRESETS[i].width,
        height: PRESETS[i].height,
        layout: PRESETS[i].layout,
        preset: Some(i as u8),
    }
}

impl Sensor {
    /// iniVation DAVIS240C, 240×180 (the EDAT24 camera, and the default).
    pub const DAVIS240C: Sensor = preset(0);
    /// iniVation DAVIS346, 346×260.
    pub const DAVIS346: Sensor = preset(1);
    /// iniVation DVS128, 128×128.
    pub const DVS128: Sensor = preset(2);
    /// iniVation DVXplorer, 640×480.
    pub const DVXPLORER: Sensor = preset(3);
    /// Sony IMX636 (Prophesee EVK4, HD), 1280×720.
    pub const IMX636: Sensor = preset(4);
    /// Prophesee GenX320, 320×320.
    pub const GENX320: Sensor = preset(5);
    /// Prophesee Gen3.1 (VGA), 640×480.
    pub const GEN31: Sensor = preset(6);

    /// Every preset, for help texts and tests.
    pub const ALL: [Sensor; 7] = [
        Sensor::DAVIS240C,
        Sensor::DAVIS346,
        Sensor::DVS128,
        Sensor::DVXPLORER,
        Sensor::IMX636,
        Sensor::GENX320,
        Sensor::GEN31,
    ];

    /// A camera of any size (DAVIS address layout for jAER words); each side 1..=[`MAX_SIDE`].
    pub fn custom(width: u16, height: u16) -> Result<Sensor, InvalidSensor> {
        Sensor::DAVIS240C.with_size(width, height)
    }

    /// This sensor's address layout at another size: a preset when the size is its own.
    pub fn with_size(self, width: u16, height: u16) -> Result<Sensor, InvalidSensor> {
        if !(1..=MAX_SIDE).contains(&width) || !(1..=MAX_SIDE).contains(&height) {
            return Err(InvalidSensor(format!(
                "a {width}×{height} sensor: each side must be 1..={MAX_SIDE} pixels"
            )));
        }
        if (self.width, self.height) == (width, height) {
            return Ok(self);
        }
        let preset = Sensor::ALL
            .into_iter()
            .find(|s| s.width == width && s.height == height && s.layout == self.layout);
        Ok(preset.unwrap_or(Sensor {
            width,
            height,
            layout: self.layout,
            preset: None,
        }))
    }

    /// The sensor of a file or stream that states its size: the preset of that size if
    /// there is one (the first, for sizes two presets share), else a custom sensor.
    pub fn of_size(width: u16, height: u16) -> Result<Sensor, InvalidSensor> {
        match Sensor::ALL
            .into_iter()
            .find(|s| s.width == width && s.height == height)
        {
            Some(s) => Ok(s),
            None => Sensor::custom(width, height),
        }
    }

    /// Width in pixels.
    #[inline]
    pub fn width(self) -> u16 {
        self.width
    }

    /// Height in pixels.
    #[inline]
    pub fn height(self) -> u16 {
        self.height
    }

    /// Pixels in all.
    pub fn pixels(self) -> usize {
        self.width as usize * self.height as usize
    }

    /// How its jAER address words are laid out.
    #[inline]
    pub fn layout(self) -> AddressLayout {
        self.layout
    }

    /// The same sensor with `layout` (a constant to the optimiser where the decoder's
    /// loop is specialised per layout; `layout` must be this sensor's own).
    #[inline(always)]
    pub fn with_layout(self, layout: AddressLayout) -> Sensor {
        debug_assert_eq!(layout, self.layout);
        Sensor { layout, ..self }
    }

    /// The preset this sensor is, if it is one at its own size.
    pub fn preset(self) -> Option<Preset> {
        self.preset.map(|i| PRESETS[i as usize])
    }

    /// Whether two sensors have the same size (a preset and `WxH` of its size do).
    pub fn same_size(self, other: Sensor) -> bool {
        (self.width, self.height) == (other.width, other.height)
    }

    /// The name used on command lines and in files: the preset's (`davis240c`), else `WxH`.
    pub fn name(self) -> String {
        match self.preset() {
            Some(p) => p.name.to_string(),
            None => format!("{}x{}", self.width, self.height),
        }
    }

    /// Whether every pixel can be addressed by a jAER address word of its layout; a larger
    /// camera cannot be sent through jAER's UDP format (use SPIF, DV, ROS 2 or files).
    pub fn fits_jaer_words(self) -> bool {
        let (w, h) = self.layout.max_size();
        self.width <= w && self.height <= h
    }

    /// Splits a raw jAER address word into its fields (no range check, no flip).
    #[inline]
    pub fn decode_address(self, addr: u32) -> AddressKind {
        match self.layout {
            AddressLayout::Davis => {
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
            AddressLayout::Dvs128 => {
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

    /// Builds the raw address word of a DVS event (the inverse of [`Sensor::decode_address`]
    /// for every pixel of a sensor that [`Sensor::fits_jaer_words`]).
    pub fn encode_address(self, ev: RawDvs) -> u32 {
        match self.layout {
            AddressLayout::Davis => {
                ((ev.raw_y as u32 & DAVIS_Y_MASK) << DAVIS_Y_SHIFT)
                    | ((ev.raw_x as u32 & DAVIS_X_MASK) << DAVIS_X_SHIFT)
                    | if ev.on { DAVIS_POL_BIT } else { 0 }
            }
            AddressLayout::Dvs128 => {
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
        let (w, h) = (self.width, self.height);
        if raw_x >= w || raw_y >= h {
            return None;
        }
        Some((w - 1 - raw_x, h - 1 - raw_y))
    }

    /// Coordinates from tools that give the picture's orientation already (libcaer:
    /// AEStream/SPIF, iniVation DV, AEDAT 4.0; Prophesee's EVT formats; ROS 2 event
    /// packets) → image coordinates, or `None` when outside the sensor.
    ///
    /// Column from the left, row from the top, as DV and Metavision display it, so nothing
    /// is flipped; a DV recording and the same scene seen through jAER (after
    /// [`Sensor::to_image`]) are the same image.
    #[inline]
    pub fn camera_image(self, x: u16, y: u16) -> Option<(u16, u16)> {
        (x < self.width && y < self.height).then_some((x, y))
    }

    /// Image coordinates → raw fields (the inverse of [`Sensor::to_image`]).
    pub fn to_raw(self, col: u16, row: u16) -> (u16, u16) {
        (self.width - 1 - col, self.height - 1 - row)
    }

    /// The presets, one per line, for help and error texts.
    pub fn describe_presets() -> String {
        PRESETS
            .iter()
            .map(|p| format!("{} ({}×{}): {}", p.name, p.width, p.height, p.about))
            .collect::<Vec<_>>()
            .join("\n")
    }
}

impl Default for Sensor {
    fn default() -> Sensor {
        Sensor::DAVIS240C
    }
}

impl std::str::FromStr for Sensor {
    type Err = String;
    /// A preset's name (any case) or `WxH` (`1280x720`, also with `×`).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if let Some(found) = Sensor::ALL.into_iter().find(|x| {
            PRESETS[x.preset.unwrap() as usize]
                .name
                .eq_ignore_ascii_case(s)
        }) {
            return Ok(found);
        }
        let size = s.split_once(['x', 'X', '×']).and_then(|(w, h)| {
            Some((w.trim().parse::<u16>().ok()?, h.trim().parse::<u16>().ok()?))
        });
        match size {
            Some((w, h)) => Sensor::of_size(w, h).map_err(|e| e.to_string()),
            None => Err(format!(
                "unknown sensor '{s}': use a preset ({}) or WIDTHxHEIGHT (e.g. 1280x720)",
                PRESETS.map(|p| p.name).join(", ")
            )),
        }
    }
}

impl std::fmt::Display for Sensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name())
    }
}

impl Serialize for Sensor {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.name())
    }
}

impl<'de> Deserialize<'de> for Sensor {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Sensor, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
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
            Sensor::DAVIS240C.decode_address(addr),
            AddressKind::Dvs(RawDvs {
                raw_x: 7,
                raw_y: 5,
                on: true
            })
        );
        assert_eq!(
            Sensor::DAVIS240C.decode_address(addr | (1 << 31)),
            AddressKind::ApsImu
        );
        assert_eq!(
            Sensor::DAVIS240C.decode_address(addr | (1 << 10)),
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
        let addr = Sensor::DAVIS346.encode_address(ev);
        assert_eq!(Sensor::DAVIS346.decode_address(addr), AddressKind::Dvs(ev));
        assert_eq!(addr >> 22, 259);
    }

    #[test]
    fn dvs128_fields_by_hand() {
        // x = 3 in bits 7..1, y = 100 in bits 14..8, type bit 0 = 1 (OFF).
        let addr = (100 << 8) | (3 << 1) | 1;
        assert_eq!(
            Sensor::DVS128.decode_address(addr),
            AddressKind::Dvs(RawDvs {
                raw_x: 3,
                raw_y: 100,
                on: false
            })
        );
    }

    #[test]
    fn encode_decode_round_trip_every_sensor_that_fits_jaer_words() {
        let jaer: Vec<Sensor> = Sensor::ALL
            .into_iter()
            .filter(|s| s.fits_jaer_words())
            .collect();
        // The IMX636's 720 rows do not fit the DAVIS layout's 9-bit y.
        assert_eq!(jaer.len(), Sensor::ALL.len() - 1);
        assert!(!Sensor::IMX636.fits_jaer_words());
        for s in jaer {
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
        let s = Sensor::DAVIS240C;
        assert_eq!(s.to_image(0, 0), Some((239, 179)));
        assert_eq!(s.to_image(239, 179), Some((0, 0)));
        assert_eq!(s.to_image(240, 0), None);
        assert_eq!(s.to_image(0, 180), None);
        assert_eq!(s.to_raw(239, 179), (0, 0));
        assert_eq!(s.camera_image(239, 179), Some((239, 179)));
        assert_eq!(s.camera_image(240, 0), None);
        assert_eq!(s.camera_image(0, 180), None);
        let hd = Sensor::IMX636;
        assert_eq!(hd.camera_image(1279, 719), Some((1279, 719)));
        assert_eq!(hd.to_image(0, 0), Some((1279, 719)));
        assert_eq!(hd.to_raw(1279, 719), (0, 0));
    }

    #[test]
    fn names_and_sizes_parse() {
        assert_eq!("DAVIS346".parse::<Sensor>().unwrap(), Sensor::DAVIS346);
        assert_eq!("imx636".parse::<Sensor>().unwrap(), Sensor::IMX636);
        // A preset's size by number is the preset; another size is a sensor of its own.
        assert_eq!("240x180".parse::<Sensor>().unwrap(), Sensor::DAVIS240C);
        let odd: Sensor = "800×600".parse().unwrap();
        assert_eq!(
            (odd.width(), odd.height(), odd.name()),
            (800, 600, "800x600".into())
        );
        assert_eq!(odd.preset(), None);
        assert_eq!(odd.layout(), AddressLayout::Davis);
        assert!(
            "davis999"
                .parse::<Sensor>()
                .unwrap_err()
                .contains("unknown sensor")
        );
        assert!("0x10".parse::<Sensor>().unwrap_err().contains("1..=2048"));
        assert!(
            "4096x10"
                .parse::<Sensor>()
                .unwrap_err()
                .contains("1..=2048")
        );
        // Two presets share 640×480: the size names the first; the names stay apart.
        assert_eq!(Sensor::of_size(640, 480).unwrap(), Sensor::DVXPLORER);
        assert_eq!("gen31".parse::<Sensor>().unwrap().name(), "gen31");
        for s in Sensor::ALL {
            assert_eq!(s.name().parse::<Sensor>().unwrap(), s);
            let json = serde_json::to_string(&s).unwrap();
            assert_eq!(json, format!("\"{}\"", s.name()));
            assert_eq!(serde_json::from_str::<Sensor>(&json).unwrap(), s);
        }
    }

    #[test]
    fn a_preset_layout_at_another_size() {
        let big = Sensor::DVS128.with_size(200, 100).unwrap();
        assert_eq!(big.layout(), AddressLayout::Dvs128);
        assert!(!big.fits_jaer_words());
        assert_eq!(
            Sensor::DAVIS346.with_size(346, 260).unwrap(),
            Sensor::DAVIS346
        );
        assert_eq!(
            Sensor::DAVIS240C.with_size(346, 260).unwrap(),
            Sensor::DAVIS346
        );
        assert!(Sensor::describe_presets().contains("imx636 (1280×720)"));
    }
}
