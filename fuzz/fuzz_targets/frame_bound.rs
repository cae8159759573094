//! Frames what a target parsed, as the framer would, and checks the bound that no input can
//! break: at most `MAX_GAP_FRAMES + 1` frames per event (plus the last), whatever the
//! timestamps. Shared by the targets through `#[path]`.

use evgest_frames::image_event;
use evgest_formats::recording::RawEvent;
use evgest_formats::sensor::Sensor;
use evgest_frames::tbr::{MAX_GAP_FRAMES, TbrFramer, TbrParams};
use evgest_formats::event::Event;

/// TBR frames of image events (time accumulation, the default parameters).
#[allow(dead_code)] // each target uses one of the two
pub fn frame_image_events(events: &[Event], width: u16, height: u16) {
    let mut tbr = TbrFramer::new(TbrParams::default(), width, height);
    let mut frames = 0u64;
    tbr.push(events, &mut |_| frames += 1);
    tbr.finish(&mut |_| frames += 1);
    let bound = (events.len() as u64 + 1) * (MAX_GAP_FRAMES as u64 + 1);
    assert!(frames <= bound, "{frames} frames from {} events", events.len());
}

/// The same for raw events of a recording.
#[allow(dead_code)]
pub fn frame_raw_events(events: &[RawEvent], sensor: Sensor) {
    let image: Vec<Event> = events.iter().filter_map(|e| image_event(sensor, e)).collect();
    frame_image_events(&image, sensor.width(), sensor.height());
}
