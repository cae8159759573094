//! Any bytes as an AEDAT 2.0 file: an error or events, never a panic; the events framed
//! within the frame bound.
#![no_main]

#[path = "frame_bound.rs"]
mod frame_bound;

use evgest_formats::sensor::Sensor;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    for sensor in Sensor::ALL {
        if let Ok((events, _)) = evgest_formats::aedat::parse(data, sensor) {
            frame_bound::frame_raw_events(&events, sensor);
        }
    }
});
