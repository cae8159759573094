//! From one datagram (jAER or SPIF) to image events with 64-bit time: what acquire does per
//! datagram.
//!
//! The address layout is matched once per datagram and each gets its own inlined loop, so the
//! per-event work is a few masks and shifts; the coordinate convention stays in
//! [`Sensor::to_image`]. Time goes through the stream's [`StreamClock`], which bounds what
//! one datagram can do to it (outliers are dropped and counted there).

use crate::event::Event;
use crate::jaer::{Datagram, EVENT_BYTES};
use crate::sensor::{AddressKind, AddressLayout, Sensor};
use crate::spif::SpifError;
use crate::time::{Pixel, StreamClock, TimeBase};

/// Words of a datagram that did not become events, by kind.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Skipped {
    /// DVS events whose raw address lies outside the sensor's width × height.
    pub outside: u64,
    /// APS (frame) and IMU samples (bit 31 set on DAVIS chips).
    pub aps_imu: u64,
    /// External input events (bit 10 on DAVIS chips, bit 15 on the DVS128).
    pub external: u64,
}

/// Appends the datagram's DVS events to `out`. Where a camera reset starts a new time epoch
/// inside the datagram, the index in `out` of its first event is pushed to `epoch_starts`.
pub fn decode_events(
    datagram: &Datagram,
    sensor: Sensor,
    time: &mut StreamClock,
    out: &mut Vec<Event>,
    epoch_starts: &mut Vec<usize>,
) -> Skipped {
    out.reserve(datagram.len());
    // A constant layout per arm lets the address layout fold into the loop.
    match sensor.layout() {
        AddressLayout::Davis => decode_as::<DAVIS>(datagram, sensor, time, out, epoch_starts),
        AddressLayout::Dvs128 => decode_as::<DVS128>(datagram, sensor, time, out, epoch_starts),
    }
}

const DAVIS: u8 = 0;
const DVS128: u8 = 1;

#[inline(always)]
fn decode_as<const LAYOUT: u8>(
    datagram: &Datagram,
    sensor: Sensor,
    time: &mut StreamClock,
    out: &mut Vec<Event>,
    epoch_starts: &mut Vec<usize>,
) -> Skipped {
    // The word order and byte order are constants of each loop, too.
    let (body, f) = (datagram.body(), datagram.format());
    let sensor = sensor.with_layout(if LAYOUT == DAVIS {
        AddressLayout::Davis
    } else {
        AddressLayout::Dvs128
    });
    match (f.swap_bytes, f.address_first) {
        (false, true) => decode_words::<false, true>(body, sensor, time, out, epoch_starts),
        (false, false) => decode_words::<false, false>(body, sensor, time, out, epoch_starts),
        (true, true) => decode_words::<true, true>(body, sensor, time, out, epoch_starts),
        (true, false) => decode_words::<true, false>(body, sensor, time, out, epoch_starts),
    }
}

/// The events of a datagram body. Runs of the common case (a DVS event inside the sensor,
/// a small step in time) are written straight into `out`'s reserved capacity; any other
/// event leaves the run and takes the general way (skipped and counted, or through
/// [`StreamClock::place`]), after which a new run begins. Both ways give the same events.
#[inline(always)]
fn decode_words<const SWAP_BYTES: bool, const ADDRESS_FIRST: bool>(
    body: &[u8],
    sensor: Sensor,
    time: &mut StreamClock,
    out: &mut Vec<Event>,
    epoch_starts: &mut Vec<usize>,
) -> Skipped {
    let mut skipped = Skipped::default();
    time.begin_datagram();
    let word = |b: [u8; 4]| {
        if SWAP_BYTES {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        }
    };
    // Whole events only (the datagram was checked for that): fixed-size words, no bounds checks.
    let (whole, _) = body.as_chunks::<EVENT_BYTES>();
    let mut events = whole.iter().map(|c| {
        let (a, b) = (
            word([c[0], c[1], c[2], c[3]]),
            word([c[4], c[5], c[6], c[7]]),
        );
        if ADDRESS_FIRST {
            (a, b as i32)
        } else {
            (b, a as i32)
        }
    });
    loop {
        out.reserve(events.len());
        let mut written = 0;
        let mut other = None;
        for (slot, (addr, ts)) in out.spare_capacity_mut().iter_mut().zip(&mut events) {
            if let AddressKind::Dvs(d) = sensor.decode_address(addr)
                && let Some((x, y)) = sensor.to_image(d.raw_x, d.raw_y)
                && let Some(t) = time.step(ts)
            {
                slot.write(Event::new(t, x, y, d.on));
                written += 1;
            } else {
                other = Some((addr, ts));
                break;
            }
        }
        // SAFETY: the first `written` slots of the spare capacity were written just above.
        unsafe { out.set_len(out.len() + written) };
        let Some((addr, ts)) = other else {
            return skipped;
        };
        match sensor.decode_address(addr) {
            AddressKind::Dvs(d) => match sensor.to_image(d.raw_x, d.raw_y) {
                Some((x, y)) => time.place(ts, Pixel { x, y, on: d.on }, out, epoch_starts),
                None => skipped.outside += 1,
            },
            AddressKind::ApsImu => skipped.aps_imu += 1,
            AddressKind::External => skipped.external += 1,
        }
    }
}

/// Events of a SPIF datagram from AEStream, and how many carried no timestamp.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SpifDecoded {
    /// Events whose coordinates lie outside the sensor's width × height, dropped.
    pub outside: u64,
    /// Events stamped with `recv_us`, the datagram's arrival, for want of their own time.
    pub receive_timed: u64,
}

/// Appends a SPIF datagram's events to `out`. Events with a timestamp word go through
/// `time` like jAER's; events without one take `recv_us` (µs on acquire's clock). A stream
/// keeps one of the two time bases: events of the other are dropped and counted by `time`
/// (see [`StreamClock::accepts_base`]). A new epoch's first index is pushed to
/// `epoch_starts`, as for jAER.
pub fn decode_spif(
    buf: &[u8],
    sensor: Sensor,
    recv_us: i64,
    time: &mut StreamClock,
    out: &mut Vec<Event>,
    epoch_starts: &mut Vec<usize>,
) -> Result<SpifDecoded, SpifError> {
    // One pass: the words are checked as they are decoded (a datagram cut inside an event
    // is refused after the fact: its events and the clock's steps are taken back).
    if buf.is_empty() {
        return Err(SpifError::Empty);
    }
    if !buf.len().is_multiple_of(4) {
        return Err(SpifError::PartialWord { len: buf.len() });
    }
    let (out_len, epochs_len, clock) = (out.len(), epoch_starts.len(), time.clone());
    out.reserve(buf.len() / 4);
    time.begin_datagram();
    let mut d = SpifDecoded::default();
    let mut words = buf
        .chunks_exact(4)
        .map(|w| u32::from_le_bytes([w[0], w[1], w[2], w[3]]));
    while let Some(w) = words.next() {
        let ev = crate::spif::event_of(w);
        let raw = if w & crate::spif::NO_TIMESTAMP_BIT != 0 {
            None
        } else {
            let Some(raw) = words.next() else {
                out.truncate(out_len);
                epoch_starts.truncate(epochs_len);
                *time = clock;
                return Err(SpifError::MissingTimestamp);
            };
            Some(raw)
        };
        let Some((x, y)) = sensor.camera_image(ev.x, ev.y) else {
            d.outside += 1;
            continue;
        };
        let base = if raw.is_some() {
            TimeBase::Sensor
        } else {
            TimeBase::Arrival
        };
        if !time.accepts_base(base) {
            continue;
        }
        let px = Pixel { x, y, on: ev.on };
        match raw {
            Some(raw) => time.place_u32(raw, px, out, epoch_starts),
            None => {
                d.receive_timed += 1;
                time.place_arrival(recv_us, px, out, epoch_starts);
            }
        }
    }
    time.end_datagram();
    Ok(d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jaer::DatagramFormat;
    use crate::spif::{SpifEvent, encode};

    #[test]
    fn spif_keeps_image_coordinates_and_times() {
        let mut buf = Vec::new();
        for (x, y, t) in [
            (0, 0, Some(10)),
            (345, 259, None),
            (346, 0, Some(20)),
            (5, 6, Some(30)),
        ] {
            encode(&SpifEvent { x, y, on: true, t }, &mut buf);
        }
        let (mut time, mut out, mut epochs) = (StreamClock::default(), Vec::new(), Vec::new());
        let d = decode_spif(
            &buf,
            Sensor::DAVIS346,
            777,
            &mut time,
            &mut out,
            &mut epochs,
        )
        .unwrap();
        // The event without a timestamp does not join a timed stream: dropped, counted.
        assert_eq!(
            d,
            SpifDecoded {
                outside: 1,
                receive_timed: 0
            }
        );
        assert_eq!(time.mixed_base(), 1);
        assert_eq!(
            out,
            vec![Event::new(10, 0, 0, true), Event::new(30, 5, 6, true)]
        );
        assert!(epochs.is_empty());
        // Cut inside the last event (its timestamp word missing): refused, nothing appended.
        let n = out.len();
        let mut cut = buf.clone();
        cut.truncate(cut.len() - 4);
        assert_eq!(
            decode_spif(&cut, Sensor::DAVIS346, 0, &mut time, &mut out, &mut epochs),
            Err(SpifError::MissingTimestamp)
        );
        assert_eq!(out.len(), n);
        assert!(
            decode_spif(
                &buf[..3],
                Sensor::DAVIS346,
                0,
                &mut time,
                &mut out,
                &mut epochs
            )
            .is_err()
        );
        // Empty, not whole words, a timestamp announced and missing: refused with a reason.
        let mut spif =
            |b: &[u8]| decode_spif(b, Sensor::DAVIS346, 0, &mut time, &mut out, &mut epochs);
        assert_eq!(spif(&[]), Err(SpifError::Empty));
        assert_eq!(spif(&[1, 2, 3]), Err(SpifError::PartialWord { len: 3 }));
        let e = spif(&0x00d7_80a4u32.to_le_bytes()).unwrap_err();
        assert_eq!(e, SpifError::MissingTimestamp);
        assert!(e.to_string().contains("timestamp word is missing"));
    }
    use crate::sensor::RawDvs;

    #[test]
    fn decodes_flips_skips_and_splits_epochs() {
        let s = Sensor::DAVIS240C;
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
            (ev(239, 179, false), 5),       // camera reset: time jumps back...
            (ev(238, 179, true), 6),        // ...which the next event confirms
        ];
        let mut buf = Vec::new();
        DatagramFormat::default().encode(1, &words, &mut buf);
        let d = DatagramFormat::default().decode(&buf).unwrap();
        let (mut time, mut out, mut epochs) = (StreamClock::default(), Vec::new(), Vec::new());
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
                Event::new(5, 0, 0, false),
                Event::new(6, 1, 0, true)
            ]
        );
        assert_eq!(epochs, vec![1]);
    }

    /// The loop of runs gives what one general step per event gives (the way acquire
    /// decoded before the runs): same events, epochs, skips and clock, datagram after
    /// datagram, for every word layout and sensor, with APS, external and outside words,
    /// camera resets, outliers and the 32-bit wrap mixed in.
    #[test]
    fn runs_decode_exactly_as_one_event_at_a_time() {
        fn reference(
            d: &Datagram,
            sensor: Sensor,
            time: &mut StreamClock,
            out: &mut Vec<Event>,
            epochs: &mut Vec<usize>,
        ) -> Skipped {
            let mut skipped = Skipped::default();
            time.begin_datagram();
            for (addr, ts) in d.events() {
                match sensor.decode_address(addr) {
                    AddressKind::Dvs(r) => match sensor.to_image(r.raw_x, r.raw_y) {
                        Some((x, y)) => time.place(ts, Pixel { x, y, on: r.on }, out, epochs),
                        None => skipped.outside += 1,
                    },
                    AddressKind::ApsImu => skipped.aps_imu += 1,
                    AddressKind::External => skipped.external += 1,
                }
            }
            skipped
        }
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for sensor in Sensor::ALL.into_iter().filter(|s| s.fits_jaer_words()) {
            for (swap_bytes, address_first) in
                [(false, true), (false, false), (true, true), (true, false)]
            {
                let format = DatagramFormat {
                    sequence_number: true,
                    address_first,
                    swap_bytes,
                };
                let (mut fast, mut slow) = (StreamClock::default(), StreamClock::default());
                let mut ts: i32 = i32::MAX - 400_000; // wraps within the run
                for seq in 1..60u32 {
                    let n = (next() % 1200) as usize;
                    let mut words = Vec::with_capacity(n);
                    for _ in 0..n {
                        let r = next();
                        let addr = match r % 100 {
                            0 => 1 << 31,               // APS/IMU on DAVIS
                            1 => (1 << 10) | (1 << 15), // external
                            2 => sensor.encode_address(RawDvs {
                                raw_x: 1000,
                                raw_y: 3,
                                on: true,
                            }),
                            _ => sensor.encode_address(RawDvs {
                                raw_x: (r >> 8) as u16 % sensor.width(),
                                raw_y: (r >> 24) as u16 % sensor.height(),
                                on: r & (1 << 40) != 0,
                            }),
                        };
                        ts = match (r >> 44) % 1000 {
                            0 => ts.wrapping_sub(5_000_000),  // far back: a reset or an outlier
                            1 => ts.wrapping_add(59_000_000), // far ahead
                            2 => ts.wrapping_sub(300),        // a little back
                            _ => ts.wrapping_add(((r >> 50) % 40) as i32),
                        };
                        words.push((addr, ts));
                    }
                    let mut buf = Vec::new();
                    format.encode(seq, &words, &mut buf);
                    let d = format.decode(&buf).unwrap();
                    let (mut a, mut ea, mut b, mut eb) =
                        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
                    let sa = decode_events(&d, sensor, &mut fast, &mut a, &mut ea);
                    let sb = reference(&d, sensor, &mut slow, &mut b, &mut eb);
                    assert_eq!((sa, &ea), (sb, &eb), "{sensor:?} {format:?} datagram {seq}");
                    assert_eq!(a, b, "{sensor:?} {format:?} datagram {seq}");
                    assert_eq!(format!("{fast:?}"), format!("{slow:?}"));
                }
            }
        }
    }
}
