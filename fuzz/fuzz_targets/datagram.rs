//! Any bytes as a jAER datagram, in every format, decoded down to image coordinates as
//! acquire does: must never panic.
#![no_main]

use evgest::jaer::DatagramFormat;
use evgest::sensor::{AddressKind, Sensor};
use evgest::sequence::SequenceTracker;
use evgest::time::TimeUnwrapper;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut seq = SequenceTracker::default();
    let mut time = TimeUnwrapper::default();
    for bits in 0..8u8 {
        let f = DatagramFormat { sequence_number: bits & 1 != 0, address_first: bits & 2 != 0, swap_bytes: bits & 4 != 0 };
        let Ok(d) = f.decode(data) else { continue };
        if let Some(s) = d.sequence {
            seq.check(s);
        }
        for (addr, ts) in d.events() {
            for sensor in Sensor::ALL {
                if let AddressKind::Dvs(e) = sensor.decode_address(addr) {
                    let _ = sensor.to_image(e.raw_x, e.raw_y);
                }
            }
            time.unwrap(ts);
        }
    }
});
