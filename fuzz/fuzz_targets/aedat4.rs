//! Any bytes as an AEDAT 4.0 file: an error or events, never a panic or a huge allocation.
#![no_main]

use evgest::sensor::Sensor;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    for sensor in Sensor::ALL {
        let _ = evgest::aedat4::parse(data, sensor);
    }
});
