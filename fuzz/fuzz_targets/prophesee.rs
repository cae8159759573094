//! Any bytes as a Prophesee `.raw` file (EVT 2.0 or 3.0), and as an EVT 3.0 stream cut into
//! packets: an error or events, never a panic or an allocation past the events it returns;
//! the events inside the sensor and framed within the frame bound.
#![no_main]

#[path = "frame_bound.rs"]
mod frame_bound;

use evgest_formats::prophesee::{Decoder, EvtVersion, parse_file};
use evgest_formats::sensor::Sensor;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    for sensor in [Sensor::DAVIS240C, Sensor::IMX636] {
        if let Ok(file) = parse_file(data, sensor) {
            assert!(file.events.iter().all(|e| e.x < sensor.width() && e.y < sensor.height()));
            let raw: Vec<_> = file
                .events
                .iter()
                .map(|e| {
                    let (raw_x, raw_y) = sensor.to_raw(e.x, e.y);
                    evgest_formats::recording::RawEvent { t: e.t, raw_x, raw_y, on: e.on != 0 }
                })
                .collect();
            frame_bound::frame_raw_events(&raw, sensor);
        }
    }
    // The same bytes as packets of a live EVT 3.0 stream, cut where the first byte says.
    let cut = data.first().map_or(1, |&b| b as usize + 1);
    for version in [EvtVersion::Evt2, EvtVersion::Evt3] {
        let mut decoder = Decoder::new(version, Sensor::IMX636);
        let mut out = Vec::new();
        for packet in data.chunks(cut) {
            decoder.decode(packet, &mut out);
        }
        assert!(out.len() <= data.len() * 6, "{} events from {} bytes", out.len(), data.len());
    }
});
