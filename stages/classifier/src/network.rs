//! Loading an ONNX model with tract and running it on one window.
//!
//! Loading checks the model against its sidecar: the input layout is detected from the
//! declared input shape (NDHWC `[1,15,64,64,3]` as Keras exports, NCDHW `[1,3,15,64,64]` as
//! PyTorch exports), the batch dimension is pinned to 1, and the output width must equal the
//! number of classes. Running only fills the input tensor and reads the probabilities.

use evgest_pipeline::model::{OutputKind, Sidecar, SidecarError};
use evgest_pipeline::wire::{FRAME_CHANNELS, FRAME_SIDE, FRAME_VALUES};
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

/// A loaded, optimised model and its contract.
pub struct Network {
    plan: Arc<TypedRunnableModel>,
    pub layout: Layout,
    pub card: Sidecar,
    input: Vec<f32>,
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
        }
    }

    /// Loads `path` and its sidecar, checks one against the other and optimises the model.
    pub fn load(path: &Path) -> Result<Network, NetworkError> {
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
        let mut net = Network {
            plan,
            layout,
            input: vec![0.0; card.window * FRAME_VALUES],
            card,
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
        if self.card.output == OutputKind::Logits {
            softmax(&mut values);
        }
        Ok(values)
    }
}

/// Turns logits into probabilities.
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
        softmax(&mut v);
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
