//! Any bytes as an MCAP recording: an error or events, never a panic or a huge allocation;
//! the events framed within the frame bound.
#![no_main]

#[path = "frame_bound.rs"]
mod frame_bound;

use evgest_formats::sensor::Sensor;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = std::path::Path::new("fuzz.mcap");
    for sensor in Sensor::ALL {
        if let Ok(r) = evgest_formats::mcap_events::read_bytes(data, path, sensor) {
            frame_bound::frame_raw_events(&r.events, sensor);
        }
    }
});
