//! Any bytes as AEStream SPIF datagrams (the input cut in two): an error or events, never
//! a panic; the events framed within the frame bound.
#![no_main]

#[path = "frame_bound.rs"]
mod frame_bound;

use evgest_formats::decode::decode_spif;
use evgest_formats::sensor::Sensor;
use evgest_formats::time::StreamClock;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let (mut time, mut out, mut epochs) = (StreamClock::default(), Vec::new(), Vec::new());
    let cut = (data.len() / 2) & !3;
    for part in [&data[..cut], &data[cut..]] {
        let _ = decode_spif(part, Sensor::DAVIS346, 0, &mut time, &mut out, &mut epochs);
    }
    frame_bound::frame_image_events(&out, Sensor::DAVIS346.width(), Sensor::DAVIS346.height());
});
