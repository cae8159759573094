//! Any bytes as a ROS 2 `event_camera_msgs/msg/EventPacket` (CDR), and its payload in every
//! encoding: an error or events inside the packet's sensor, never a panic, never more
//! events than the payload's words can hold.
#![no_main]

use evgest_formats::event_packet::{Encoding, PacketDecoder};
use evgest_formats::sensor::Sensor;
use evgest_ros2::messages::EventPacket;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(p) = EventPacket::decode(data) {
        assert_eq!(EventPacket::decode(&p.encode()).ok().as_ref(), Some(&p));
    }
    // The bytes as a payload, whatever the message around them.
    for encoding in Encoding::ALL {
        for sensor in [Sensor::DAVIS346, Sensor::IMX636] {
            let mut out = Vec::new();
            let base = data.get(..8).map_or(0, |b| u64::from_le_bytes(b.try_into().unwrap()));
            PacketDecoder::new(encoding, sensor).decode(base, data, &mut out);
            assert!(out.len() <= data.len() * 6);
            assert!(out.iter().all(|e| e.x < sensor.width() && e.y < sensor.height()));
        }
    }
});
