//! Any bytes as an AEStream SPIF datagram: an error or events, never a panic.
#![no_main]

use evgest::decode::decode_spif;
use evgest::sensor::Sensor;
use evgest::time::StreamClock;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let (mut time, mut out, mut epochs) = (StreamClock::default(), Vec::new(), Vec::new());
    let _ = decode_spif(data, Sensor::Davis346, 0, &mut time, &mut out, &mut epochs);
});
