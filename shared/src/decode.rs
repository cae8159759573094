//! From one jAER datagram to image events with 64-bit time: what acquire does per datagram.
//!
//! The sensor is matched once per datagram and each sensor gets its own inlined loop, so the
//! per-event work is a few masks and shifts; the coordinate convention stays in
//! [`Sensor::to_image`].

use crate::jaer::Datagram;
use crate::sensor::{AddressKind, Sensor};
use crate::time::TimeUnwrapper;
use crate::wire::Event;

/// Words of a datagram that did not become events, by kind.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Skipped {
    pub outside: u64,
    pub aps_imu: u64,
    pub external: u64,
}

/// Appends the datagram's DVS events to `out`. Where a camera reset starts a new time epoch
/// inside the datagram, the index in `out` of its first event is pushed to `epoch_starts`.
pub fn decode_events(
    datagram: &Datagram,
    sensor: Sensor,
    time: &mut TimeUnwrapper,
    out: &mut Vec<Event>,
    epoch_starts: &mut Vec<usize>,
) -> Skipped {
    out.reserve(datagram.len());
    // A constant sensor per arm lets the address layout and image size fold into the loop.
    match sensor {
        Sensor::Davis240c => decode_as(datagram, Sensor::Davis240c, time, out, epoch_starts),
        Sensor::Davis346 => decode_as(datagram, Sensor::Davis346, time, out, epoch_starts),
        Sensor::Dvs128 => decode_as(datagram, Sensor::Dvs128, time, out, epoch_starts),
    }
}

#[inline(always)]
fn decode_as(
    datagram: &Datagram,
    sensor: Sensor,
    time: &mut TimeUnwrapper,
    out: &mut Vec<Event>,
    epoch_starts: &mut Vec<usize>,
) -> Skipped {
    let mut skipped = Skipped::default();
    for (addr, ts) in datagram.events() {
        match sensor.decode_address(addr) {
            AddressKind::Dvs(d) => {
                let Some((x, y)) = sensor.to_image(d.raw_x, d.raw_y) else {
                    skipped.outside += 1;
                    continue;
                };
                let (t, new_epoch) = time.unwrap(ts);
                if new_epoch {
                    epoch_starts.push(out.len());
                }
                out.push(Event::new(t, x, y, d.on));
            }
            AddressKind::ApsImu => skipped.aps_imu += 1,
            AddressKind::External => skipped.external += 1,
        }
    }
    skipped
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jaer::DatagramFormat;
    use crate::sensor::RawDvs;

    #[test]
    fn decodes_flips_skips_and_splits_epochs() {
        let s = Sensor::Davis240c;
        let ev = |x, y, on| {
            s.encode_address(RawDvs {
                raw_x: x,
                raw_y: y,
                on,
            })
        };
        let words = [
            (ev(0, 0, true), 1_000_000),
            (1 << 31, 1_000_001),           // APS
            (1 << 10, 1_000_002),           // external
            (ev(1000, 0, true), 1_000_003), // outside
            (ev(239, 179, false), 5),       // camera reset: time jumps back
        ];
        let mut buf = Vec::new();
        DatagramFormat::default().encode(1, &words, &mut buf);
        let d = DatagramFormat::default().decode(&buf).unwrap();
        let (mut time, mut out, mut epochs) = (TimeUnwrapper::default(), Vec::new(), Vec::new());
        let skipped = decode_events(&d, s, &mut time, &mut out, &mut epochs);
        assert_eq!(
            skipped,
            Skipped {
                outside: 1,
                aps_imu: 1,
                external: 1
            }
        );
        assert_eq!(
            out,
            vec![
                Event::new(1_000_000, 239, 179, true),
                Event::new(5, 0, 0, false)
            ]
        );
        assert_eq!(epochs, vec![1]);
    }
}
