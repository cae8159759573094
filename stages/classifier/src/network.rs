//! Loading an ONNX model with tract and running it on one window.
//!
//! Loading checks the model against its sidecar: the input layout is detected from the
//! declared input shape (NDHWC `[1,15,64,64,3]` as Keras exports, NCDHW `[1,3,15,64,64]` as
//! PyTorch exports), the batch dimension is pinned to 1, and the output width must equal the
//! number of classes. Running only fills the input tensor and reads the probabilities.

use crate::stream::{StreamCache, StreamParts, WindowKey};
use evgest_model::calibration;
use evgest_model::sidecar::{OutputKind, Sidecar, SidecarError};
use evgest_wire::{FRAME_CHANNELS, FRAME_SIDE, FRAME_VALUES};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid;

/// How the model wants the window laid out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// `[1, frames, height, width, channels]` (Keras).
    Ndhwc,
    /// `[1, channels, frames, height, width]` (PyTorch).
    Ncdhw,
}

/// Why a model could not be loaded or run; tract's own error is kept as the source.
#[derive(Debug, thiserror::Error)]
pub enum NetworkError {
    #[error(transparent)]
    Sidecar(#[from] SidecarError),
    #[error("{}: no such model file", path.display())]
    Missing { path: PathBuf },
    #[error("{}: tract could not {step}", path.display())]
    Tract {
        path: PathBuf,
        step: &'static str,
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    #[error("{}: {why}", path.display())]
    Contract { path: PathBuf, why: String },
    #[error("{}: the test run failed", path.display())]
    TestRun {
        path: PathBuf,
        source: Box<NetworkError>,
    },
    #[error("frame {index} holds {len} values, a model frame {FRAME_VALUES} (64×64×3)")]
    FrameSize { index: usize, len: usize },
    #[error("window holds {count} frames, the model needs {needed}")]
    WindowLength { count: usize, needed: usize },
    #[error("running the model")]
    Run(#[source] Box<dyn std::error::Error + Send + Sync>),
}

/// Which way windows are computed: `auto` takes the model's streaming parts when it has
/// them and they pass the check at load, else the full window; `incremental` refuses a model
/// without usable parts; `full` always runs the whole window (the reference).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum InferenceMode {
    #[default]
    Auto,
    Incremental,
    Full,
}

/// The way a loaded network computes windows, and why.
#[derive(Clone, Debug, PartialEq)]
pub enum Inference {
    /// Streaming parts, checked at load against the full window on consecutive synthetic
    /// windows: the largest difference seen.
    Incremental {
        /// The largest absolute difference of the probabilities from the full window's.
        checked_max_abs_diff: f32,
    },
    /// The whole window through the network each time (`--inference full`, or a model
    /// whose streaming parts are missing or did not pass the load check).
    Full {
        /// Why the window is classified whole.
        why: String,
    },
}

impl std::fmt::Display for Inference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Inference::Incremental {
                checked_max_abs_diff,
            } => write!(
                f,
                "incremental (streaming parts; at load within {checked_max_abs_diff:.1e} of the full window)"
            ),
            Inference::Full { why } => write!(f, "full window ({why})"),
        }
    }
}

/// The largest difference between incremental and full-window output a model may show at
/// load (and the tests demand on real windows).
pub const STREAM_TOLERANCE: f32 = 1e-4;

/// A loaded, optimised model and its contract.
pub struct Network {
    plan: Arc<TypedRunnableModel>,
    /// How the model wants the window laid out.
    pub layout: Layout,
    /// Its sidecar: classes, window, frame making, geometry.
    pub card: Sidecar,
    input: Vec<f32>,
    stream: Option<StreamParts>,
    cache: StreamCache,
    /// Whether windows are classified incrementally or whole, and why.
    pub inference: Inference,
    audit: Audit,
    /// Applied to every output ([`Network::set_temperature`]); the sidecar's at load.
    temperature: f32,
}

/// Incremental windows checked against the full window while running: every `every`-th
/// (0: never), after the window's result is out.
#[derive(Clone, Copy, Debug, Default)]
pub struct Audit {
    pub every: u64,
    since: u64,
    /// Audits run, and those that found a difference beyond [`STREAM_TOLERANCE`].
    pub done: u64,
    pub mismatches: u64,
}

/// The default audit interval: one window in 100 (at stride 2, one every 20 s, 11 ms each).
pub const DEFAULT_AUDIT_EVERY: u64 = 100;

impl Audit {
    /// No audit run yet, one due every `every`-th window.
    fn every(every: u64) -> Audit {
        Audit {
            every,
            ..Audit::default()
        }
    }
}

/// The largest difference between two outputs, value by value; infinite if one is NaN.
fn largest_difference(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(
            0.0f32,
            |w, d| if d.is_nan() { f32::INFINITY } else { w.max(d) },
        )
}

fn detect_layout(dims: &[Option<i64>], window: usize) -> Result<Layout, String> {
    let (w, s, c) = (window as i64, FRAME_SIDE as i64, FRAME_CHANNELS as i64);
    let is = |i: usize, v: i64| dims.get(i).copied().flatten() == Some(v);
    if dims.len() != 5 {
        return Err(format!(
            "the model's input has {} dimensions; a 3D CNN window needs 5",
            dims.len()
        ));
    }
    if is(1, w) && is(2, s) && is(3, s) && is(4, c) {
        Ok(Layout::Ndhwc)
    } else if is(1, c) && is(2, w) && is(3, s) && is(4, s) {
        Ok(Layout::Ncdhw)
    } else {
        Err(format!(
            "the model's input shape {dims:?} is neither [1,{w},64,64,3] (NDHWC) nor [1,3,{w},64,64] \
             (NCDHW) for the sidecar's window of {w} frames; fix the sidecar's \"window\" or export \
             the model with that input"
        ))
    }
}

impl Network {
    /// Another handle on the same optimised model, with an input buffer of its own: for a
    /// second thread (the plan is shared, runs are independent).
    pub fn worker(&self) -> Network {
        Network {
            plan: Arc::clone(&self.plan),
            layout: self.layout,
            card: self.card.clone(),
            input: vec![0.0; self.input.len()],
            stream: self.stream.clone(),
            cache: StreamCache::default(),
            inference: self.inference.clone(),
            audit: Audit::every(self.audit.every),
            temperature: self.temperature,
        }
    }

    /// Loads `path` the `auto` way (`InferenceMode`).
    pub fn load(path: &Path) -> Result<Network, NetworkError> {
        Network::load_as(path, InferenceMode::Auto)
    }

    /// Loads `path` and its sidecar, checks one against the other, optimises the model and,
    /// unless `mode` is `full`, its streaming parts, checked against the full window.
    pub fn load_as(path: &Path, mode: InferenceMode) -> Result<Network, NetworkError> {
        let mut net = Network::load_full(path)?;
        let why = match (&net.card.stream, mode) {
            (_, InferenceMode::Full) => "--inference full".to_string(),
            (None, _) => "the model has no streaming parts".to_string(),
            (Some(spec), _) => {
                let dir = path.parent().unwrap_or(Path::new("."));
                match StreamParts::load(dir, spec, net.card.classes.len()) {
                    Err(e) => e.to_string(),
                    Ok(parts) => {
                        net.stream = Some(parts);
                        match net.check_stream() {
                            Ok(diff) => {
                                net.inference = Inference::Incremental {
                                    checked_max_abs_diff: diff,
                                };
                                return Ok(net);
                            }
                            Err(why) => {
                                net.stream = None;
                                why
                            }
                        }
                    }
                }
            }
        };
        if mode == InferenceMode::Incremental {
            return Err(NetworkError::Contract {
                path: path.to_path_buf(),
                why: format!(
                    "--inference incremental, but {why}; export the parts with `train/train.py \
                     --export-stream {}` or run --inference auto (falls back to the full window)",
                    path.display()
                ),
            });
        }
        net.inference = Inference::Full { why };
        Ok(net)
    }

    /// Incremental against full on consecutive windows of synthetic sparse frames (the
    /// first window of a run, then windows that reuse it): the largest difference, or why
    /// the parts cannot be used.
    fn check_stream(&mut self) -> Result<f32, String> {
        let (n, stride) = (self.card.window, self.card.stride);
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        let frames: Vec<Vec<f32>> = (0..n + 3 * stride)
            .map(|_| {
                (0..FRAME_VALUES)
                    .map(|_| {
                        let r = next();
                        if r % 16 == 0 {
                            (r >> 32) as u8 as f32 / 255.0
                        } else {
                            0.0
                        }
                    })
                    .collect()
            })
            .collect();
        let mut worst = 0.0f32;
        for k in 0..4 {
            let window: Vec<&[f32]> = frames[k * stride..k * stride + n]
                .iter()
                .map(|f| f.as_slice())
                .collect();
            let key = WindowKey {
                run: u64::MAX,
                first: (k * stride) as u64,
            };
            let full = self
                .classify(window.iter().copied(), false)
                .map_err(|e| format!("the full window failed in the check: {e}"))?;
            let part = self
                .classify_window(Some(key), &window, false)
                .map_err(|e| format!("the streaming parts failed in the check: {e}"))?;
            let d = largest_difference(&full, &part);
            if d > STREAM_TOLERANCE {
                return Err(format!(
                    "the streaming parts give {part:?} where the full window gives {full:?} \
                     (window {k} of the load check; tolerance {STREAM_TOLERANCE:e})"
                ));
            }
            worst = worst.max(d);
        }
        self.cache = StreamCache::default();
        self.audit = Audit::every(self.audit.every);
        Ok(worst)
    }

    /// Audits every `every`-th incremental window (0: never).
    pub fn set_audit_every(&mut self, every: u64) {
        self.audit.every = every;
    }

    /// How many incremental windows were audited against the full window, and how many
    /// differed by more than the tolerance.
    pub fn audits(&self) -> Audit {
        self.audit
    }

    /// Whether the window just classified incrementally is due for an audit.
    pub fn audit_due(&mut self) -> bool {
        if self.stream.is_none() || self.audit.every == 0 {
            return false;
        }
        self.audit.since += 1;
        if self.audit.since < self.audit.every {
            return false;
        }
        self.audit.since = 0;
        true
    }

    /// Computes `frames` whole and compares with `got`, what the incremental path gave for
    /// them: the largest difference, or, beyond `STREAM_TOLERANCE`, why; then the
    /// network computes full windows for the rest of its life (the reference), and says so
    /// in [`Network::inference`].
    pub fn audit(
        &mut self,
        frames: &[&[f32]],
        swap_channels: bool,
        got: &[f32],
    ) -> Result<f32, String> {
        let want = self
            .classify(frames.iter().copied(), swap_channels)
            .map_err(|e| format!("the audit's full window failed: {e}"))?;
        self.audit.done += 1;
        let worst = largest_difference(&want, got);
        if worst <= STREAM_TOLERANCE {
            return Ok(worst);
        }
        self.audit.mismatches += 1;
        self.stream = None;
        let why = format!(
            "the audit found the incremental window at {got:?} where the full window gives \
             {want:?} (tolerance {STREAM_TOLERANCE:e})"
        );
        self.inference = Inference::Full { why: why.clone() };
        Err(why)
    }

    /// Steps the streaming parts computed and reused so far (0, 0 on the full window).
    pub fn stream_steps(&self) -> (u64, u64) {
        (self.cache.computed, self.cache.reused)
    }

    /// Classifies a window (oldest first), incrementally when the network has streaming
    /// parts and `key` says which run of frames it belongs to; else the full window.
    pub fn classify_window(
        &mut self,
        key: Option<WindowKey>,
        frames: &[&[f32]],
        swap_channels: bool,
    ) -> Result<Vec<f32>, NetworkError> {
        let (Some(parts), Some(key)) = (&self.stream, key) else {
            return self.classify(frames.iter().copied(), swap_channels);
        };
        let n = self.card.window;
        if frames.len() != n {
            return Err(NetworkError::WindowLength {
                count: frames.len(),
                needed: n,
            });
        }
        if let Some((index, f)) = frames
            .iter()
            .enumerate()
            .find(|(_, f)| f.len() != FRAME_VALUES)
        {
            return Err(NetworkError::FrameSize {
                index,
                len: f.len(),
            });
        }
        let mut values = parts
            .run(&mut self.cache, key, frames, swap_channels)
            .map_err(|e| NetworkError::Run(e.into()))?;
        self.to_probabilities(&mut values);
        Ok(values)
    }

    /// Loads `path` and its sidecar, checks one against the other and optimises the model.
    fn load_full(path: &Path) -> Result<Network, NetworkError> {
        let card = Sidecar::load_for(path)?;
        let fail = |step: &'static str| {
            move |e: TractError| NetworkError::Tract {
                path: path.to_path_buf(),
                step,
                source: e.into(),
            }
        };
        if !path.exists() {
            return Err(NetworkError::Missing {
                path: path.to_path_buf(),
            });
        }
        let model = tract_onnx::onnx()
            .model_for_path(path)
            .map_err(fail("read the ONNX model"))?;
        let fact = model
            .input_fact(0)
            .map_err(fail("find the model's input"))?;
        let dims: Vec<Option<i64>> = fact
            .shape
            .dims()
            .map(|d| d.concretize().and_then(|t| t.to_i64().ok()))
            .collect();
        let layout = detect_layout(&dims, card.window).map_err(|why| NetworkError::Contract {
            path: path.to_path_buf(),
            why,
        })?;
        let shape = match layout {
            Layout::Ndhwc => [1, card.window, FRAME_SIDE, FRAME_SIDE, FRAME_CHANNELS],
            Layout::Ncdhw => [1, FRAME_CHANNELS, card.window, FRAME_SIDE, FRAME_SIDE],
        };
        let plan = model
            .with_input_fact(0, f32::fact(shape).into())
            .and_then(|m| m.into_optimized())
            .and_then(|m| m.into_runnable())
            .map_err(fail("optimise the model for one window"))?;
        let temperature = card.temperature();
        let mut net = Network {
            plan,
            layout,
            input: vec![0.0; card.window * FRAME_VALUES],
            card,
            stream: None,
            cache: StreamCache::default(),
            inference: Inference::Full {
                why: "not loaded yet".into(),
            },
            audit: Audit::every(DEFAULT_AUDIT_EVERY),
            temperature,
        };
        // One dry run proves the output matches the classes before any frame arrives.
        let out = net.run().map_err(|e| NetworkError::TestRun {
            path: path.to_path_buf(),
            source: Box::new(e),
        })?;
        if out.len() != net.card.classes.len() {
            return Err(NetworkError::Contract {
                path: path.to_path_buf(),
                why: format!(
                    "the model outputs {} values but the sidecar names {} classes",
                    out.len(),
                    net.card.classes.len()
                ),
            });
        }
        Ok(net)
    }

    /// Classifies a window of frames (oldest first, each 64×64×3 HWC). `swap_channels`
    /// reverses the channel order (RGB ↔ BGR) when frames and model disagree.
    pub fn classify<'a>(
        &mut self,
        frames: impl Iterator<Item = &'a [f32]>,
        swap_channels: bool,
    ) -> Result<Vec<f32>, NetworkError> {
        let n = self.card.window;
        let plane = FRAME_SIDE * FRAME_SIDE;
        let mut count = 0;
        for (d, frame) in frames.enumerate() {
            count += 1;
            if d >= n {
                continue;
            }
            if frame.len() != FRAME_VALUES {
                return Err(NetworkError::FrameSize {
                    index: d,
                    len: frame.len(),
                });
            }
            for p in 0..plane {
                for c in 0..FRAME_CHANNELS {
                    let src = frame[p * FRAME_CHANNELS
                        + if swap_channels {
                            FRAME_CHANNELS - 1 - c
                        } else {
                            c
                        }];
                    let dst = match self.layout {
                        Layout::Ndhwc => d * FRAME_VALUES + p * FRAME_CHANNELS + c,
                        Layout::Ncdhw => c * n * plane + d * plane + p,
                    };
                    self.input[dst] = src;
                }
            }
        }
        if count != n {
            return Err(NetworkError::WindowLength { count, needed: n });
        }
        self.run()
    }

    /// The network's output as the classifier publishes it: logits through softmax, and
    /// the temperature applied ([`evgest_model::calibration`]).
    fn to_probabilities(&self, values: &mut [f32]) {
        match self.card.output {
            OutputKind::Logits => calibration::apply_to_logits(self.temperature, values),
            OutputKind::Probabilities => {
                calibration::apply_to_probabilities(self.temperature, values)
            }
        }
    }

    /// Applies temperature `t` from now on instead of the sidecar's (1: the network's
    /// output as it is); the offline reports measure with and without it.
    pub fn set_temperature(&mut self, t: f32) {
        self.temperature = t;
    }

    /// The temperature applied to the output.
    pub fn temperature(&self) -> f32 {
        self.temperature
    }

    fn run(&mut self) -> Result<Vec<f32>, NetworkError> {
        let shape: &[usize] = match self.layout {
            Layout::Ndhwc => &[1, self.card.window, FRAME_SIDE, FRAME_SIDE, FRAME_CHANNELS],
            Layout::Ncdhw => &[1, FRAME_CHANNELS, self.card.window, FRAME_SIDE, FRAME_SIDE],
        };
        let run_error = |e: TractError| NetworkError::Run(e.into());
        let input = Tensor::from_shape(shape, &self.input).map_err(run_error)?;
        let out = self.plan.run(tvec!(input.into())).map_err(run_error)?;
        let view = out[0].to_plain_array_view::<f32>().map_err(run_error)?;
        let mut values: Vec<f32> = view.iter().copied().collect();
        self.to_probabilities(&mut values);
        Ok(values)
    }
}

/// Index of the largest value.
pub fn argmax(v: &[f32]) -> usize {
    v.iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map(|(i, _)| i)
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_are_detected() {
        let s = |v: &[i64]| v.iter().map(|&x| Some(x)).collect::<Vec<_>>();
        assert_eq!(
            detect_layout(&s(&[1, 15, 64, 64, 3]), 15),
            Ok(Layout::Ndhwc)
        );
        assert_eq!(
            detect_layout(&s(&[1, 3, 15, 64, 64]), 15),
            Ok(Layout::Ncdhw)
        );
        let mut sym = s(&[1, 15, 64, 64, 3]);
        sym[0] = None;
        assert_eq!(detect_layout(&sym, 15), Ok(Layout::Ndhwc));
        assert!(
            detect_layout(&s(&[1, 10, 64, 64, 3]), 15)
                .unwrap_err()
                .contains("window")
        );
        assert!(detect_layout(&s(&[1, 64, 64, 3]), 15).is_err());
    }

    #[test]
    fn softmax_and_argmax() {
        let mut v = [0.0f32, (2.0f32).ln()];
        evgest_model::calibration::softmax(&mut v);
        assert!((v[0] - 1.0 / 3.0).abs() < 1e-6 && (v[1] - 2.0 / 3.0).abs() < 1e-6);
        assert_eq!(argmax(&[0.1, 0.7, 0.2]), 1);
    }

    fn test_model(name: &str) -> std::path::PathBuf {
        std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../models/test")
            .join(name)
    }

    #[test]
    fn runs_the_test_models_like_onnxruntime() {
        use ndarray::{Array1, Array4};
        let window: Array4<f32> =
            ndarray_npy::read_npy(test_model("reference_window.npy")).unwrap();
        let want: Array1<f32> =
            ndarray_npy::read_npy(test_model("reference_probabilities.npy")).unwrap();
        let frames: Vec<Vec<f32>> = window
            .outer_iter()
            .map(|f| f.iter().copied().collect())
            .collect();
        for name in ["untrained-ndhwc.onnx", "untrained-ncdhw.onnx"] {
            let mut net = Network::load(&test_model(name)).unwrap();
            let got = net
                .classify(frames.iter().map(|f| f.as_slice()), false)
                .unwrap();
            for (g, w) in got.iter().zip(want.iter()) {
                assert!((g - w).abs() < 1e-5, "{name}: {got:?} vs {want:?}");
            }
        }
    }

    #[test]
    fn a_wrong_window_is_refused() {
        // bad-window-10 declares window 10 consistently: it loads, with window 10.
        let mut net = Network::load(&test_model("bad-window-10.onnx")).unwrap();
        assert_eq!(net.card.window, 10);
        // Given 9 or 11 frames, it refuses to classify.
        let frame = vec![0.0f32; FRAME_VALUES];
        for n in [9, 11] {
            let e = net
                .classify(std::iter::repeat_n(&frame[..], n), false)
                .unwrap_err()
                .to_string();
            assert!(
                e.contains(&format!("window holds {n} frames, the model needs 10")),
                "{e}"
            );
        }
        // The same network behind a sidecar that claims 15 frames: refused at load.
        let dir = std::env::temp_dir().join(format!("evgest-window-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::copy(test_model("bad-window-10.onnx"), dir.join("m.onnx")).unwrap();
        let card = std::fs::read_to_string(test_model("bad-window-10.json")).unwrap();
        std::fs::write(
            dir.join("m.json"),
            card.replace("\"window\": 10", "\"window\": 15"),
        )
        .unwrap();
        let e = Network::load(&dir.join("m.onnx"))
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("for the sidecar's window of 15 frames"), "{e}");
        let e = Network::load(Path::new("/nonexistent.onnx"))
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("sidecar"), "{e}");
    }
}

#[cfg(test)]
mod default_model {
    use super::*;
    use ndarray::{Array2, Array5};

    /// The shipped model in tract must give what Keras gave at export time, so a broken
    /// export or a layout or channel mix-up fails here.
    #[test]
    fn tract_matches_keras_on_the_stored_windows() {
        let dir = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../models/evgest-default");
        let windows: Array5<f32> = ndarray_npy::read_npy(dir.join("parity_windows.npy")).unwrap();
        let keras: Array2<f32> =
            ndarray_npy::read_npy(dir.join("parity_keras_outputs.npy")).unwrap();
        let mut net = Network::load(&dir.join("evgest-default.onnx")).unwrap();
        assert!(net.card.trained);
        assert_eq!(net.layout, Layout::Ndhwc);
        for (w, want) in windows.outer_iter().zip(keras.outer_iter()) {
            let frames: Vec<Vec<f32>> = w
                .outer_iter()
                .map(|f| f.iter().copied().collect())
                .collect();
            let got = net
                .classify(frames.iter().map(|f| f.as_slice()), false)
                .unwrap();
            for (g, k) in got.iter().zip(want.iter()) {
                assert!((g - k).abs() <= 1e-4, "tract {got:?} vs Keras {want:?}");
            }
        }
    }
}

#[cfg(test)]
mod incremental {
    use super::*;
    use ndarray::Array5;
    use std::path::PathBuf;

    fn models() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models")
    }

    /// The stored windows back to back: 60 real TBR frames.
    fn sequence() -> Vec<Vec<f32>> {
        let windows: Array5<f32> =
            ndarray_npy::read_npy(models().join("evgest-default/parity_windows.npy")).unwrap();
        windows
            .outer_iter()
            .flat_map(|w| {
                w.outer_iter()
                    .map(|f| f.iter().copied().collect::<Vec<f32>>())
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    fn window(seq: &[Vec<f32>], first: usize) -> Vec<&[f32]> {
        seq[first..first + 15]
            .iter()
            .map(|f| f.as_slice())
            .collect()
    }

    fn assert_close(got: &[f32], want: &[f32], what: &str) {
        for (g, w) in got.iter().zip(want) {
            assert!(
                (g - w).abs() <= STREAM_TOLERANCE,
                "{what}: {got:?} vs {want:?}"
            );
        }
    }

    #[test]
    fn reuses_steps_and_matches_the_full_window() {
        let seq = sequence();
        let base = Network::load(&models().join("evgest-default/evgest-default.onnx")).unwrap();
        assert!(
            matches!(base.inference, Inference::Incremental { .. }),
            "{}",
            base.inference
        );
        // Per window in the steady state: at stride 2, conv1 for the left edge and the two
        // new frames, conv2 for its two edge steps and one new, conv3 for its two edge
        // steps; at stride 1, one new frame's conv1 fewer. The first window computes all
        // 14 + 6 + 2 it needs.
        for (stride, steady) in [(2usize, 8u64), (1, 7)] {
            let mut net = base.worker();
            let mut last = (0, 0);
            for (k, first) in (0..=seq.len() - 15).step_by(stride).enumerate() {
                let frames = window(&seq, first);
                let key = WindowKey {
                    run: 7,
                    first: first as u64,
                };
                let got = net.classify_window(Some(key), &frames, false).unwrap();
                let want = net.classify(frames.iter().copied(), false).unwrap();
                assert_close(&got, &want, &format!("stride {stride}, window at {first}"));
                let now = net.stream_steps();
                let computed = now.0 - last.0;
                match k {
                    0 => assert_eq!(computed, 22, "the first window computes every step"),
                    1 if stride == 1 => {}
                    _ => assert_eq!(computed, steady, "stride {stride}, window {k}"),
                }
                last = now;
            }
            assert!(net.stream_steps().1 > 0);
        }
    }

    #[test]
    fn a_new_run_or_going_back_keeps_nothing() {
        let seq = sequence();
        let mut net = Network::load(&models().join("evgest-default/evgest-default.onnx")).unwrap();
        for first in [0u64, 2, 4] {
            let frames = window(&seq, first as usize);
            net.classify_window(Some(WindowKey { run: 1, first }), &frames, false)
                .unwrap();
        }
        // Other frames under the same indices: a new run must not reuse the old steps,
        // and neither may the same run going back to an index it has seen.
        let other = window(&seq, 30);
        let want = net.classify(other.iter().copied(), false).unwrap();
        for key in [
            WindowKey { run: 2, first: 6 },
            WindowKey { run: 2, first: 4 },
        ] {
            let got = net.classify_window(Some(key), &other, false).unwrap();
            assert_close(&got, &want, &format!("{key:?}"));
        }
        // A change of channel order is a new run as well.
        let want = net.classify(other.iter().copied(), true).unwrap();
        let got = net
            .classify_window(Some(WindowKey { run: 2, first: 4 }), &other, true)
            .unwrap();
        assert_close(&got, &want, "channels swapped");
    }

    #[test]
    fn the_audit_finds_reused_steps_that_are_wrong_and_falls_back() {
        let seq = sequence();
        let mut net = Network::load(&models().join("evgest-default/evgest-default.onnx")).unwrap();
        net.set_audit_every(2);
        let mut audited = 0;
        for first in [0usize, 2, 4, 6] {
            let frames = window(&seq, first);
            let key = WindowKey {
                run: 1,
                first: first as u64,
            };
            let got = net.classify_window(Some(key), &frames, false).unwrap();
            if net.audit_due() {
                assert!(net.audit(&frames, false, &got).unwrap() <= STREAM_TOLERANCE);
                audited += 1;
            }
        }
        assert_eq!(
            (audited, net.audits().done, net.audits().mismatches),
            (2, 2, 0)
        );
        // A caller that breaks the contract (other frames under indices of the same run):
        // the kept steps are wrong for them, and the audit says so.
        let other = window(&seq, 30);
        let key = WindowKey { run: 1, first: 8 };
        let stale = net.classify_window(Some(key), &other, false).unwrap();
        assert!(!net.audit_due(), "one in two");
        net.set_audit_every(1);
        assert!(net.audit_due());
        let why = net.audit(&other, false, &stale).unwrap_err();
        assert!(why.contains("where the full window gives"), "{why}");
        assert_eq!(net.audits().mismatches, 1);
        assert!(matches!(&net.inference, Inference::Full { why } if why.contains("the audit")));
        // From now on the full window, whatever the key.
        let want = net.classify(other.iter().copied(), false).unwrap();
        let got = net.classify_window(Some(key), &other, false).unwrap();
        assert_eq!(got, want);
        assert!(!net.audit_due());
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("evgest-stream-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        for entry in std::fs::read_dir(models().join("evgest-default")).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "onnx" || e == "json") {
                std::fs::copy(&path, dir.join(path.file_name().unwrap())).unwrap();
            }
        }
        dir
    }

    fn why_full(net: &Network) -> String {
        match &net.inference {
            Inference::Full { why } => why.clone(),
            other => panic!("expected the full window, got {other}"),
        }
    }

    #[test]
    fn unusable_parts_fall_back_to_the_full_window_and_say_why() {
        let model = |dir: &Path| dir.join("evgest-default.onnx");
        // Parts that do not chain (two files swapped).
        let dir = scratch("swapped");
        let (a, b) = (
            dir.join("evgest-default.stream-conv1.onnx"),
            dir.join("evgest-default.stream-conv2.onnx"),
        );
        std::fs::rename(&a, dir.join("t")).unwrap();
        std::fs::rename(&b, &a).unwrap();
        std::fs::rename(dir.join("t"), &b).unwrap();
        let why = why_full(&Network::load(&model(&dir)).unwrap());
        assert!(
            why.contains("stream-conv1.onnx") && why.contains("must take [1, 3, 64, 64, 3]"),
            "{why}"
        );
        // A truncated part.
        let dir = scratch("truncated");
        std::fs::write(dir.join("evgest-default.stream-conv3.onnx"), b"\x08\x07").unwrap();
        let why = why_full(&Network::load(&model(&dir)).unwrap());
        assert!(
            why.contains("stream-conv3.onnx") && why.contains("tract could not"),
            "{why}"
        );
        // Parts of other weights: the network of another training run, the same shapes.
        let dir = scratch("other-weights");
        std::fs::copy(models().join("test/evgest-v1/evgest-v1.onnx"), model(&dir)).unwrap();
        let why = why_full(&Network::load(&model(&dir)).unwrap());
        assert!(why.contains("where the full window gives"), "{why}");
        // Asked for explicitly, unusable parts are refused, with what to do.
        let e = Network::load_as(&model(&dir), InferenceMode::Incremental)
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("--inference incremental, but") && e.contains("--export-stream"),
            "{e}"
        );
        // A model without parts runs the full window; `full` forces it.
        let net = Network::load(&models().join("test/untrained-ndhwc.onnx")).unwrap();
        assert!(why_full(&net).contains("no streaming parts"));
        let net = Network::load_as(
            &models().join("evgest-default/evgest-default.onnx"),
            InferenceMode::Full,
        )
        .unwrap();
        assert_eq!(why_full(&net), "--inference full");
    }
}
