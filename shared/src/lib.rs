//! evgest's library: everything the stages share, as plain functions and types.
//!
//! Wire types ([`wire`]) and service wiring ([`ipc`]) are the only parts that know about
//! iceoryx2; the rest (codecs, TBR, colour map, resize, windows, stats) is pure and tested
//! on its own.

pub mod accumulate;
pub mod aedat;
pub mod aedat4;
pub mod augment;
pub mod capture;
pub mod colormap;
pub mod config;
pub mod dataset;
pub mod decode;
pub mod evaluate;
pub mod frame;
pub mod ipc;
pub mod jaer;
pub mod model;
pub mod npy;
pub mod pipeline;
pub mod plan;
pub mod plot;
pub mod process;
pub mod recording;
pub mod replay;
pub mod report;
pub mod resize;
pub mod sensor;
pub mod sequence;
pub mod spif;
pub mod stats;
pub mod tbr;
pub mod time;
pub mod validate;
pub mod window;
pub mod wire;
