//! Events to model frames.
pub mod accumulate;
pub mod colormap;
pub mod model_input;
mod pipeline;
pub mod resize;
pub mod tbr;

pub use pipeline::*;
