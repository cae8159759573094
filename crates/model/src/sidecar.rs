//! The model contract: the sidecar JSON next to an ONNX file.
//!
//! It names the classes and says how the model was trained: channel order, window, stride,
//! TBR parameters and accumulation (time by default), and whether the output is probabilities or logits. The classifier refuses
//! a model whose sidecar is missing, malformed or does not match the frames it receives.

use crate::calibration::{Calibration, TEMPERATURE_RANGE};
use crate::window::WindowSpec;
use evgest_frames::accumulate::Accumulation;
use evgest_frames::colormap::ChannelOrder;
use evgest_frames::tbr::TbrParams;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The schema tag a sidecar must carry.
pub const SCHEMA: &str = "evgest-model/1";

/// What the network's output holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OutputKind {
    /// Probabilities, used as they are.
    Probabilities,
    /// Logits: the classifier puts them through softmax.
    Logits,
}

/// The sidecar JSON of a model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sidecar {
    /// The schema tag; must be [`SCHEMA`].
    pub schema: String,
    /// The model's name, not empty: what classifications and stats call it.
    pub name: String,
    /// Free text about the model, for people; absent = empty.
    #[serde(default)]
    pub description: String,
    /// False for test models with random weights: their predictions mean nothing.
    pub trained: bool,
    /// The class names, in the order of the network's outputs; 1..=16
    /// ([`evgest_wire::MAX_CLASSES`]).
    pub classes: Vec<String>,
    /// The channel order of the frames it was trained on; the classifier swaps the channels
    /// of frames made in the other order.
    pub channel_order: ChannelOrder,
    /// What the network outputs: probabilities or logits.
    pub output: OutputKind,
    /// Frames per window the model classifies, at least 1.
    pub window: usize,
    /// Frames from one window to the next, 1..=`window`; the classifier's default stride.
    pub stride: usize,
    /// The TBR parameters (period, bins) of the frames it was trained on.
    pub tbr: TbrParams,
    /// How the frames it was trained on were accumulated; absent = `time`, which is what
    /// every sidecar written before count and area existed means.
    #[serde(default, skip_serializing_if = "Accumulation::is_time")]
    pub accumulation: Accumulation,
    /// The TBR grid the model was trained on, after any fit of its camera (`--roi`,
    /// `--downscale`); absent = 240×180, the DAVIS240C of EDAT24, which every sidecar
    /// written before it means. See [`Sidecar::geometry`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub geometry: Option<Geometry>,
    /// The network split at its pooling boundaries, for incremental inference across
    /// overlapping windows (the trainer writes it); absent = the full window only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stream: Option<StreamSpec>,
    /// The temperature the classifier applies to the network's output before it publishes
    /// it ([`crate::calibration`]); absent = the output as it is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<Calibration>,
}

/// A TBR grid's size in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    /// Width, pixels.
    pub width: u16,
    /// Height, pixels.
    pub height: u16,
}

/// What a sidecar without `geometry` was trained at: EDAT24's DAVIS240C, 240×180.
pub const DEFAULT_GEOMETRY: Geometry = Geometry {
    width: 240,
    height: 180,
};

/// How far a frame's grid may be from the model's, on either side, before the classifier
/// says so: a DAVIS346 (346×260) fed to a 240×180 model is within it.
pub const GEOMETRY_TOLERANCE: f64 = 1.5;

impl Geometry {
    /// `(width, height)`, pixels.
    pub fn size(self) -> (u16, u16) {
        (self.width, self.height)
    }

    /// Whether frames made on a `width × height` grid suit a model trained on this one:
    /// the same aspect ratio within 5 % and each side within [`GEOMETRY_TOLERANCE`]×.
    pub fn suits(self, width: u16, height: u16) -> bool {
        let ratio = |a: u16, b: u16| a.max(1) as f64 / b.max(1) as f64;
        let (rw, rh) = (ratio(width, self.width), ratio(height, self.height));
        let within = |r: f64| (1.0 / GEOMETRY_TOLERANCE..=GEOMETRY_TOLERANCE).contains(&r);
        within(rw) && within(rh) && (rw / rh - 1.0).abs() <= 0.05
    }
}

impl std::fmt::Display for Geometry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}×{}", self.width, self.height)
    }
}

/// The streaming parts of a model, files next to it: one part per convolution level, from
/// three consecutive steps `[1,3,H,W,C]` to one `[1,1,H',W',C']` (zero padding in space, none
/// in time, the level's spatial pooling), then the maximum over each `temporal_pool` steps;
/// the head from the last level's `head_steps` steps to the output.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StreamSpec {
    /// The convolution levels, input side first; at least one.
    pub levels: Vec<StreamLevel>,
    /// File name of the head part, next to the model (no folders).
    pub head: String,
    /// Steps the head takes: what a window leaves after every level's pooling.
    pub head_steps: usize,
    /// What the trainer measured: the parts composed (onnxruntime) against Keras.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_abs_diff_vs_keras: Option<f64>,
}

/// One convolution level of [`StreamSpec`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StreamLevel {
    /// File name of the level's part, next to the model (no folders).
    pub model: String,
    /// Steps whose maximum makes one step of the next level; at least 1.
    pub temporal_pool: usize,
}

impl StreamSpec {
    /// The steps each level sees, the window's frames first: `window`, then each level's
    /// count divided by its pool (a last incomplete group dropped).
    pub fn steps(&self, window: usize) -> Vec<usize> {
        let mut steps = vec![window];
        for level in &self.levels {
            steps.push(steps.last().unwrap() / level.temporal_pool.max(1));
        }
        steps
    }

    fn validate(&self, window: usize) -> Result<(), InvalidSidecar> {
        let invalid = |why: String| Err(InvalidSidecar(format!("stream: {why}")));
        if self.levels.is_empty() {
            return invalid("no levels".into());
        }
        let files = self.levels.iter().map(|l| &l.model).chain([&self.head]);
        for file in files {
            let plain = Path::new(file)
                .components()
                .all(|c| matches!(c, std::path::Component::Normal(_)));
            if file.is_empty() || !plain {
                return invalid(format!(
                    "'{file}' is not a file name next to the model (no folders, no '..')"
                ));
            }
        }
        if let Some(l) = self.levels.iter().find(|l| l.temporal_pool == 0) {
            return invalid(format!("{}: temporal_pool is 0", l.model));
        }
        let steps = self.steps(window);
        let last = *steps.last().unwrap();
        if last == 0 || last != self.head_steps {
            return invalid(format!(
                "head_steps is {} but a window of {window} frames pooled by the levels leaves {last}",
                self.head_steps
            ));
        }
        Ok(())
    }
}

/// A sidecar whose settings cannot describe a model; the message names the setting.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidSidecar(pub String);

/// Why a model's sidecar could not be used; each variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum SidecarError {
    /// The sidecar file could not be read (missing, unreadable).
    #[error(
        "{}: cannot read the model's sidecar; every model needs a JSON file next to it naming \
         its classes, channel order, window, stride and TBR parameters (see docs/TRAINING.md, \
         'The model contract')",
        path.display()
    )]
    Read {
        /// The sidecar's path.
        path: PathBuf,
        /// Why reading failed.
        source: std::io::Error,
    },
    /// The file is not a sidecar's JSON: malformed, a field missing, unknown or of the
    /// wrong type.
    #[error("{}: not a valid sidecar", path.display())]
    Json {
        /// The sidecar's path.
        path: PathBuf,
        /// What the parser found.
        source: serde_json::Error,
    },
    /// The sidecar parsed, but a setting cannot describe a model.
    #[error("{}: {reason}", path.display())]
    Invalid {
        /// The sidecar's path.
        path: PathBuf,
        /// The setting, and what is wrong with it.
        reason: InvalidSidecar,
    },
}

/// The sidecar path of a model: the same name with `.json`.
pub fn sidecar_path(model: &Path) -> PathBuf {
    model.with_extension("json")
}

impl Sidecar {
    /// Reads and validates the sidecar of `model`.
    pub fn load_for(model: &Path) -> Result<Sidecar, SidecarError> {
        let path = sidecar_path(model);
        let text = std::fs::read_to_string(&path).map_err(|source| SidecarError::Read {
            path: path.clone(),
            source,
        })?;
        let card: Sidecar = serde_json::from_str(&text).map_err(|source| SidecarError::Json {
            path: path.clone(),
            source,
        })?;
        card.validate()
            .map_err(|reason| SidecarError::Invalid { path, reason })?;
        Ok(card)
    }

    /// Checks what parsing cannot: the schema, a name, 1..=16 classes, window and stride,
    /// TBR, accumulation, the streaming parts and the geometry; the error names the first
    /// setting that is wrong.
    pub fn validate(&self) -> Result<(), InvalidSidecar> {
        let invalid = |why: String| Err(InvalidSidecar(why));
        if self.schema != SCHEMA {
            return invalid(format!("schema is '{}', expected '{SCHEMA}'", self.schema));
        }
        if self.name.is_empty() {
            return invalid("name is empty".into());
        }
        if self.classes.is_empty() || self.classes.len() > evgest_wire::MAX_CLASSES {
            return invalid(format!(
                "classes: {} given, 1..={} supported",
                self.classes.len(),
                evgest_wire::MAX_CLASSES
            ));
        }
        if let Err(e) = self.window_spec().validate() {
            return invalid(format!("window/stride: {e}"));
        }
        if let Err(e) = self.tbr.validate() {
            return invalid(format!("tbr: {e}"));
        }
        if let Err(e) = self.accumulation.validate(self.tbr.bins) {
            return invalid(format!("accumulation: {e}"));
        }
        if let Some(stream) = &self.stream {
            stream.validate(self.window)?;
        }
        if let Some(g) = self.geometry
            && (g.width == 0 || g.height == 0)
        {
            return invalid(format!("geometry: {g} has no pixels"));
        }
        if let Some(c) = &self.calibration
            && !TEMPERATURE_RANGE.contains(&c.temperature)
        {
            return invalid(format!(
                "calibration: temperature {} is outside {}..={}",
                c.temperature,
                TEMPERATURE_RANGE.start(),
                TEMPERATURE_RANGE.end()
            ));
        }
        Ok(())
    }

    /// The temperature to apply to its output (1: none).
    pub fn temperature(&self) -> f32 {
        self.calibration.as_ref().map_or(1.0, |c| c.temperature)
    }

    /// The TBR grid it was trained on ([`DEFAULT_GEOMETRY`] when the sidecar names none).
    pub fn geometry(&self) -> Geometry {
        self.geometry.unwrap_or(DEFAULT_GEOMETRY)
    }

    /// The window it names: `window` frames, every `stride` frames.
    pub fn window_spec(&self) -> WindowSpec {
        WindowSpec {
            length: self.window,
            stride: self.stride,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"{"schema":"evgest-model/1","name":"m","trained":false,
        "classes":["idle","pick"],"channel_order":"BGR","output":"probabilities",
        "window":15,"stride":2,"tbr":{"period_us":100000,"bins":8}}"#;

    #[test]
    fn parses_and_validates() {
        let s: Sidecar = serde_json::from_str(GOOD).unwrap();
        s.validate().unwrap();
        assert_eq!(s.channel_order, ChannelOrder::Bgr);
        assert_eq!(
            s.window_spec(),
            WindowSpec {
                length: 15,
                stride: 2
            }
        );
    }

    #[test]
    fn refuses_unknown_keys_and_bad_values() {
        let typo = GOOD.replace("\"stride\"", "\"strde\"");
        assert!(
            serde_json::from_str::<Sidecar>(&typo)
                .unwrap_err()
                .to_string()
                .contains("strde")
        );
        let mut s: Sidecar = serde_json::from_str(GOOD).unwrap();
        s.stride = 0;
        assert!(s.validate().unwrap_err().0.contains("stride"));
        s.stride = 2;
        s.schema = "x".into();
        assert!(s.validate().unwrap_err().0.contains("schema"));
    }

    #[test]
    fn accumulation_defaults_to_time_and_is_checked() {
        let s: Sidecar = serde_json::from_str(GOOD).unwrap();
        assert_eq!(s.accumulation, Accumulation::Time);
        // A time sidecar is written exactly as before.
        assert!(!serde_json::to_string(&s).unwrap().contains("accumulation"));
        let count = GOOD.replace(
            "\"stride\":2,",
            "\"stride\":2,\"accumulation\":{\"mode\":\"count\",\"events_per_frame\":7500},",
        );
        let c: Sidecar = serde_json::from_str(&count).unwrap();
        c.validate().unwrap();
        assert_eq!(
            c.accumulation,
            Accumulation::Count {
                events_per_frame: 7500
            }
        );
        let bad = count.replace("7500", "3");
        let e = serde_json::from_str::<Sidecar>(&bad)
            .unwrap()
            .validate()
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("accumulation: events per frame = 3"), "{e}");
        let typo = count.replace("events_per_frame", "events_per_frmae");
        assert!(serde_json::from_str::<Sidecar>(&typo).is_err());
    }

    #[test]
    fn the_shipped_model_declares_time() {
        let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let s = Sidecar::load_for(&repo.join("models/evgest-default/evgest-default.onnx")).unwrap();
        assert_eq!(s.accumulation, Accumulation::Time);
    }

    #[test]
    fn stream_parts_are_checked() {
        let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let s = Sidecar::load_for(&repo.join("models/evgest-default/evgest-default.onnx")).unwrap();
        let stream = s
            .stream
            .clone()
            .expect("the shipped model has streaming parts");
        assert_eq!(stream.steps(15), [15, 7, 3, 1]);
        let mut bad = s.clone();
        bad.stream.as_mut().unwrap().head_steps = 2;
        let e = bad.validate().unwrap_err().0;
        assert!(
            e.contains("head_steps is 2") && e.contains("leaves 1"),
            "{e}"
        );
        let mut bad = s.clone();
        bad.stream.as_mut().unwrap().levels[1].model = "../x.onnx".into();
        assert!(bad.validate().unwrap_err().0.contains("no '..'"));
        let mut bad = s;
        bad.stream.as_mut().unwrap().levels[0].temporal_pool = 0;
        assert!(bad.validate().unwrap_err().0.contains("temporal_pool is 0"));
    }

    #[test]
    fn geometry_defaults_to_edat24_and_judges_frames() {
        let s: Sidecar = serde_json::from_str(GOOD).unwrap();
        assert_eq!(s.geometry(), DEFAULT_GEOMETRY);
        assert!(!serde_json::to_string(&s).unwrap().contains("geometry"));
        let hd = GOOD.replace(
            "\"stride\":2,",
            "\"stride\":2,\"geometry\":{\"width\":320,\"height\":240},",
        );
        let g = serde_json::from_str::<Sidecar>(&hd).unwrap().geometry();
        assert_eq!(g.size(), (320, 240));
        let g = DEFAULT_GEOMETRY;
        assert!(g.suits(240, 180) && g.suits(346, 260) && g.suits(214, 160));
        assert!(!g.suits(1280, 720), "an HD sensor's own grid");
        assert!(!g.suits(320, 180), "16:9 against 4:3");
        assert!(!g.suits(128, 96), "under two thirds of the size");
        let zero = GOOD.replace(
            "\"stride\":2,",
            "\"stride\":2,\"geometry\":{\"width\":0,\"height\":240},",
        );
        let e = serde_json::from_str::<Sidecar>(&zero)
            .unwrap()
            .validate()
            .unwrap_err();
        assert!(e.0.contains("geometry"), "{e}");
    }

    #[test]
    fn missing_sidecar_says_what_to_do() {
        let e = Sidecar::load_for(Path::new("/nonexistent/model.onnx"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("model.json") && e.contains("sidecar"), "{e}");
    }
}
