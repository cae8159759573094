//! Event-camera formats: everything between bytes from a camera (or a file) and
//! [`event::Event`]s with 64-bit time. Nothing here knows about processes or shared memory.
pub mod aedat;
pub mod aedat4;
pub mod capture;
pub mod decode;
pub mod event;
pub mod jaer;
pub mod npy;
pub mod pacing;
pub mod recording;
pub mod sensor;
pub mod sequence;
pub mod spif;
pub mod time;
