//! Any bytes as an EDAT24 `.npy` file: an error or a recording, never a panic; its events
//! framed within the frame bound.
#![no_main]

#[path = "frame_bound.rs"]
mod frame_bound;

use evgest_formats::sensor::Sensor;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let sensor = Sensor::DAVIS240C;
    let path = std::path::Path::new("fuzz.npy");
    if let Ok(rec) = evgest_formats::npy::read_events_from(std::io::Cursor::new(data), path, sensor) {
        frame_bound::frame_raw_events(&rec.events, sensor);
    }
});
