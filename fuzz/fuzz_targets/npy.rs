//! Any bytes as an EDAT24 `.npy` file: an error or a recording, never a panic.
#![no_main]

use evgest::sensor::Sensor;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = evgest::npy::read_events_from(std::io::Cursor::new(data), std::path::Path::new("fuzz.npy"), Sensor::Davis240c);
});
