//! What a robot acts on.
pub mod config;
pub mod evaluate;
pub mod plan;
pub mod validate;
