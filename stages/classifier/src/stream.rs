//! Incremental inference: consecutive windows share all but `stride` frames, so most of a
//! window's convolutions were computed for the previous one; this computes only what the new
//! frames change.
//!
//! A model can come with its network split at the pooling boundaries (the sidecar's `stream`
//! section, written by the trainer): per convolution level a part that maps three consecutive
//! steps to one, then the maximum over each `temporal_pool` steps, and a head. A step of a
//! level is *interior* when nothing it depends on touches the window's edges (the zero steps
//! the runtime puts beyond them); its value then depends only on which frames it covers, so it
//! is kept, keyed by the index of its first frame, and reused by every later window of the
//! same run of frames. Steps at the edges are computed for each window. A step is computed
//! from the same inputs by the same part whether it is new or kept, so the result does not
//! depend on which windows came before; it differs from the full-window network only by the
//! order of the float additions (checked at load, ≤ 1e-4, and by the tests on every window of
//! the bundled recordings). A run is what [`WindowKey`] names: a new run (a gap, a new
//! segment, a channel order) drops everything kept, and kept steps older than the window's
//! first frame are dropped as it slides, so at most a window's worth is held per level.

use evgest_model::sidecar::StreamSpec;
use evgest_wire::{FRAME_CHANNELS, FRAME_SIDE, FRAME_VALUES};
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;
use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid;

/// Which windows may share steps: windows of one `run` whose frame `i` is `first + i`. The
/// caller guarantees that a run never shows two different frames under one index.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WindowKey {
    /// The unbroken run of frames the window belongs to.
    pub run: u64,
    /// The index of its first frame in that run.
    pub first: u64,
}

/// Why the streaming parts could not be used; the message names the file and the fault.
#[derive(Debug, thiserror::Error)]
#[error("streaming part {file}: {why}")]
pub struct StreamError {
    pub file: String,
    pub why: String,
}

/// One convolution level: its optimised part and shapes.
struct Level {
    plan: Arc<TypedRunnableModel>,
    pool: usize,
    /// `[1, 3, H, W, C]`.
    input_shape: [usize; 5],
    step_in: usize,
    step_out: usize,
}

/// The loaded parts of a model.
#[derive(Clone)]
pub struct StreamParts {
    levels: Arc<Vec<Level>>,
    head: Arc<TypedRunnableModel>,
    head_shape: [usize; 5],
    outputs: usize,
}

/// Steps kept between windows, per level, and how many were computed or reused.
#[derive(Default)]
pub struct StreamCache {
    run: Option<(u64, bool)>,
    last_first: u64,
    kept: Vec<HashMap<u64, Arc<[f32]>>>,
    pub computed: u64,
    pub reused: u64,
}

/// A step of a level in one window: the index of its first frame, whether it touches an
/// edge, and its values.
struct Step<'a> {
    key: u64,
    edge: bool,
    values: StepValues<'a>,
}

enum StepValues<'a> {
    Frame(&'a [f32]),
    Owned(Vec<f32>),
}

impl StepValues<'_> {
    fn get(&self) -> &[f32] {
        match self {
            StepValues::Frame(f) => f,
            StepValues::Owned(v) => v,
        }
    }
}

fn fixed_dims(model: &InferenceModel, file: &str) -> Result<Vec<usize>, StreamError> {
    let fact = model.input_fact(0).map_err(|e| StreamError {
        file: file.into(),
        why: format!("no input: {e}"),
    })?;
    fact.shape
        .dims()
        .map(|d| {
            d.concretize()
                .and_then(|t| t.to_i64().ok())
                .and_then(|v| usize::try_from(v).ok())
                .ok_or_else(|| StreamError {
                    file: file.into(),
                    why: format!("its input shape {fact:?} is not fixed"),
                })
        })
        .collect()
}

fn load_part(dir: &Path, file: &str) -> Result<(Arc<TypedRunnableModel>, Vec<usize>), StreamError> {
    let fail = |why: String| StreamError {
        file: file.into(),
        why,
    };
    let path = dir.join(file);
    let model = tract_onnx::onnx()
        .model_for_path(&path)
        .map_err(|e| fail(format!("tract could not read {}: {e}", path.display())))?;
    let dims = fixed_dims(&model, file)?;
    let plan = model
        .with_input_fact(0, f32::fact(&dims).into())
        .and_then(|m| m.into_optimized())
        .and_then(|m| m.into_runnable())
        .map_err(|e| fail(format!("tract could not optimise it: {e}")))?;
    Ok((plan, dims))
}

fn run_plan(
    plan: &Arc<TypedRunnableModel>,
    shape: &[usize],
    input: &[f32],
) -> TractResult<Vec<f32>> {
    let tensor = Tensor::from_shape(shape, input)?;
    let out = plan.run(tvec!(tensor.into()))?;
    Ok(out[0]
        .to_plain_array_view::<f32>()?
        .iter()
        .copied()
        .collect())
}

impl StreamParts {
    /// Loads the parts `spec` names from `dir` and checks that they chain: the first takes
    /// three 64×64×3 frames (NDHWC), each next one what the previous gives, the head the last
    /// level's `head_steps` steps, and its output has `outputs` values.
    pub fn load(dir: &Path, spec: &StreamSpec, outputs: usize) -> Result<StreamParts, StreamError> {
        let mut levels = Vec::new();
        let mut step = [FRAME_SIDE, FRAME_SIDE, FRAME_CHANNELS];
        for level in &spec.levels {
            let file = &level.model;
            let (plan, dims) = load_part(dir, file)?;
            if dims.len() != 5 || dims[..2] != [1, 3] || dims[2..] != step {
                return Err(StreamError {
                    file: file.clone(),
                    why: format!(
                        "takes {dims:?}; after the previous level it must take [1, 3, {}, {}, {}]",
                        step[0], step[1], step[2]
                    ),
                });
            }
            let input_shape = [1, 3, step[0], step[1], step[2]];
            let step_in = step.iter().product();
            let zeros = vec![0.0; 3 * step_in];
            let out = run_plan(&plan, &input_shape, &zeros).map_err(|e| StreamError {
                file: file.clone(),
                why: format!("the test run failed: {e}"),
            })?;
            let shape = plan.model().output_fact(0).ok().and_then(|f| {
                f.shape.as_concrete().map(|s| s.to_vec()).filter(|s| {
                    s.len() == 5
                        && s[..2] == [1, 1]
                        && s[2..].iter().product::<usize>() == out.len()
                })
            });
            let Some(shape) = shape else {
                return Err(StreamError {
                    file: file.clone(),
                    why: "its output is not one step [1, 1, H, W, C]".into(),
                });
            };
            step = [shape[2], shape[3], shape[4]];
            levels.push(Level {
                plan,
                pool: level.temporal_pool,
                input_shape,
                step_in,
                step_out: out.len(),
            });
        }
        let (head, dims) = load_part(dir, &spec.head)?;
        let want = [1, spec.head_steps, step[0], step[1], step[2]];
        if dims != want {
            return Err(StreamError {
                file: spec.head.clone(),
                why: format!("takes {dims:?}; after the levels it must take {want:?}"),
            });
        }
        let out =
            run_plan(&head, &want, &vec![0.0; want.iter().product()]).map_err(|e| StreamError {
                file: spec.head.clone(),
                why: format!("the test run failed: {e}"),
            })?;
        if out.len() != outputs {
            return Err(StreamError {
                file: spec.head.clone(),
                why: format!("outputs {} values, the model {outputs}", out.len()),
            });
        }
        Ok(StreamParts {
            levels: Arc::new(levels),
            head,
            head_shape: want,
            outputs,
        })
    }

    /// The network's output for one window (`frames` oldest first, HWC, in the model's
    /// channel order unless `swap_channels`), reusing the steps `cache` kept for this run.
    pub fn run(
        &self,
        cache: &mut StreamCache,
        key: WindowKey,
        frames: &[&[f32]],
        swap_channels: bool,
    ) -> TractResult<Vec<f32>> {
        let run = (key.run, swap_channels);
        if cache.run != Some(run) || key.first < cache.last_first {
            cache.kept.clear();
            cache.run = Some(run);
        }
        cache.last_first = key.first;
        cache.kept.resize_with(self.levels.len(), HashMap::new);
        for kept in &mut cache.kept {
            kept.retain(|&k, _| k >= key.first);
        }
        let mut seq: Vec<Step> = frames
            .iter()
            .enumerate()
            .map(|(i, f)| Step {
                key: key.first + i as u64,
                edge: false,
                values: if swap_channels {
                    StepValues::Owned(swapped(f))
                } else {
                    StepValues::Frame(f)
                },
            })
            .collect();
        for (level, kept) in self.levels.iter().zip(cache.kept.iter_mut()) {
            let len = seq.len();
            let needed = len / level.pool * level.pool;
            let mut input = vec![0.0f32; 3 * level.step_in];
            let mut outs: Vec<(bool, Arc<[f32]>)> = Vec::with_capacity(needed);
            for t in 0..needed {
                let edge =
                    t == 0 || t + 1 == len || seq[t - 1].edge || seq[t].edge || seq[t + 1].edge;
                if !edge && let Some(v) = kept.get(&seq[t].key) {
                    cache.reused += 1;
                    outs.push((false, Arc::clone(v)));
                    continue;
                }
                for (j, slot) in input.chunks_exact_mut(level.step_in).enumerate() {
                    match (t + j).checked_sub(1).and_then(|i| seq.get(i)) {
                        Some(s) => slot.copy_from_slice(s.values.get()),
                        None => slot.fill(0.0),
                    }
                }
                let v: Arc<[f32]> = run_plan(&level.plan, &level.input_shape, &input)?.into();
                debug_assert_eq!(v.len(), level.step_out);
                cache.computed += 1;
                if !edge {
                    kept.insert(seq[t].key, Arc::clone(&v));
                }
                outs.push((edge, v));
            }
            seq = outs
                .chunks_exact(level.pool)
                .enumerate()
                .map(|(q, group)| {
                    let mut values = group[0].1.to_vec();
                    for (_, other) in &group[1..] {
                        for (m, &x) in values.iter_mut().zip(other.iter()) {
                            *m = m.max(x);
                        }
                    }
                    Step {
                        key: seq[q * level.pool].key,
                        edge: group.iter().any(|(e, _)| *e),
                        values: StepValues::Owned(values),
                    }
                })
                .collect();
        }
        let mut input = Vec::with_capacity(self.head_shape.iter().product());
        for s in &seq {
            input.extend_from_slice(s.values.get());
        }
        let out = run_plan(&self.head, &self.head_shape, &input)?;
        debug_assert_eq!(out.len(), self.outputs);
        Ok(out)
    }
}

/// A frame with its channels reversed (RGB ↔ BGR).
fn swapped(frame: &[f32]) -> Vec<f32> {
    debug_assert_eq!(frame.len(), FRAME_VALUES);
    let mut out = frame.to_vec();
    for px in out.chunks_exact_mut(FRAME_CHANNELS) {
        px.reverse();
    }
    out
}
