//! Any bytes as jAER datagrams (the input cut in three), in every format, through the
//! sequence check and the stream clock as acquire runs them: never a panic, no more lost
//! datagrams than the window, and the events framed within the frame bound.
#![no_main]

#[path = "frame_bound.rs"]
mod frame_bound;

use evgest_formats::decode::decode_events;
use evgest_formats::jaer::DatagramFormat;
use evgest_formats::sensor::Sensor;
use evgest_formats::sequence::{SequenceTracker, Verdict, WINDOW};
use evgest_formats::time::StreamClock;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let third = data.len() / 3;
    let parts = [&data[..third], &data[third..2 * third], &data[2 * third..]];
    for bits in 0..8u8 {
        let f = DatagramFormat { sequence_number: bits & 1 != 0, address_first: bits & 2 != 0, swap_bytes: bits & 4 != 0 };
        for sensor in Sensor::ALL {
            let mut seq = SequenceTracker::default();
            let mut time = StreamClock::default();
            let (mut out, mut epochs) = (Vec::new(), Vec::new());
            for part in parts {
                let Ok(d) = f.decode(part) else { continue };
                if let Some(s) = d.sequence
                    && let Verdict::InOrder { lost } = seq.check(s)
                {
                    assert!(lost < WINDOW as u64);
                }
                decode_events(&d, sensor, &mut time, &mut out, &mut epochs);
            }
            frame_bound::frame_image_events(&out, sensor.width(), sensor.height());
        }
    }
});
