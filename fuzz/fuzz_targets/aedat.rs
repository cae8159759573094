//! Any bytes as an AEDAT 2.0 file: an error or events, never a panic.
#![no_main]

use evgest::sensor::Sensor;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    for sensor in Sensor::ALL {
        let _ = evgest::aedat::parse(data, sensor);
    }
});
