//! The pipeline's shared parts.
pub mod ipc;
pub mod model;
pub mod report;
pub mod runtime;
pub mod stats;
pub mod training;
pub mod window;
pub mod wire;
