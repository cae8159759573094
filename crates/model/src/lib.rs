//! The model contract: what a model is, what it is given and what it is trained on. No IPC
//! and no inference engine; the classifier stage runs models, the framer stage builds their
//! training sets, and both read this crate.
//!
//! - [`sidecar`]: the JSON a model ships beside its ONNX file (`evgest-model/1`): classes,
//!   window, frame making (TBR, accumulation, channel order), the TBR grid it was trained on,
//!   its streaming form.
//! - [`frame_fit`]: whether a frame suits a model ([`sidecar::Sidecar::misfit`],
//!   [`sidecar::Sidecar::geometry_note`]), with the framer options that make them agree.
//! - [`calibration`]: temperature scaling of a network's confidences, fitted on held-out
//!   windows and stated in the sidecar.
//! - [`window`]: the sliding window of frames a model classifies (length, stride).
//! - [`training`]: the windows, splits and augmentations of a training set, shared by
//!   `evgest-framer dataset` and the benchmarks.

#![deny(missing_docs)]

pub mod calibration;
pub mod frame_fit;
pub mod sidecar;
pub mod training;
pub mod window;
