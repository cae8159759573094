//! The decoder against hand-made words, faery's files and a reference decoder; headers;
//! the writer's round trip.

use super::decoder::*;
use super::file::*;
use super::header::*;
use super::writer::*;
use crate::event::Event;
use crate::recording::RawEvent;
use crate::sensor::Sensor;

fn evt3_file(header: &str, words: &[u16]) -> Vec<u8> {
    let mut b = header.as_bytes().to_vec();
    for w in words {
        b.extend_from_slice(&w.to_le_bytes());
    }
    b
}

#[test]
fn headers_with_and_without_end() {
    let faery =
        "% evt 3.0\n% format EVT3;width=1280;height=720\n% geometry 1280x720\n% t0 5000000\n";
    let h = parse_header(&evt3_file(faery, &[0x8000])).unwrap();
    assert_eq!(h.t0, 5_000_000);
    assert_eq!(h.version, EvtVersion::Evt3);
    assert_eq!(h.size, Some((1280, 720)));
    assert_eq!(h.data_start, faery.len());
    assert!(!h.end_marker);
    // Prophesee's own: `% end`, then data that may begin with a '%' byte (0x25).
    let own = "% camera_integrator_name Prophesee\r\n% evt 2.0\r\n% geometry 640x480\r\n% end\n";
    let mut b = own.as_bytes().to_vec();
    b.extend_from_slice(b"%\n\x00\x80");
    let h = parse_header(&b).unwrap();
    assert_eq!(
        (h.version, h.size, h.data_start, h.end_marker),
        (EvtVersion::Evt2, Some((640, 480)), own.len(), true)
    );
    // Without `% end`, a '%' byte that begins binary data is data.
    let mut b = "% evt 3.0\n".as_bytes().to_vec();
    b.extend_from_slice(&[0x25, 0x00, 0x01, 0x28]);
    assert_eq!(parse_header(&b).unwrap().data_start, 10);
}

#[test]
fn header_refusals_say_what_is_wrong() {
    let e = parse_header(b"% evt 2.1\n").unwrap_err().0;
    assert!(e.contains("EVT 2.0 and EVT 3.0"), "{e}");
    let e = parse_header(b"% geometry 1x1\n").unwrap_err().0;
    assert!(e.contains("no `% evt"), "{e}");
    let e = parse_header(b"% evt 3.0\n% geometry 640x480\n% format EVT3;width=1280;height=720\n")
        .unwrap_err()
        .0;
    assert!(e.contains("two sizes"), "{e}");
    let e = parse_header(b"% evt 3.0\n% geometry 99999x1\n")
        .unwrap_err()
        .0;
    assert!(e.contains("1..=2048"), "{e}");
    let e = parse_header(b"% evt 3.0\n% format EVT2\n").unwrap_err().0;
    assert!(e.contains("two event formats"), "{e}");
    let mut long = b"% evt 3.0\n% ".to_vec();
    long.extend(std::iter::repeat_n(b'a', MAX_HEADER_BYTES));
    long.push(b'\n');
    assert!(parse_header(&long).unwrap_err().0.contains("past"));
}

/// The words faery 0.7.1 wrote for six events (read off its output with xxd).
#[test]
fn evt3_words_by_hand() {
    let words = [
        0x8000, 0x0000, 0x2801, 0x6005, 0x2002, 0x2803, 0x8011, 0x6170, 0x02CF, 0x2864, 0x8411,
        0x8811, 0x8C11, 0x8000, 0x6054, 0x0003, 0x24FF, 0x6055, 0x2805,
    ];
    let mut d = Decoder::new(EvtVersion::Evt3, Sensor::IMX636);
    let mut out = vec![];
    let bytes: Vec<u8> = words.iter().flat_map(|w: &u16| w.to_le_bytes()).collect();
    d.decode(&bytes, &mut out);
    let got: Vec<_> = out.iter().map(|e| (e.t, e.x, e.y, e.on)).collect();
    assert_eq!(
        got,
        vec![
            (0, 1, 0, 1),
            (5, 2, 0, 0),
            (5, 3, 0, 1),
            (70_000, 100, 719, 1),
            (16_777_300, 1279, 3, 0),
            (16_777_301, 5, 3, 1),
        ]
    );
    assert_eq!(d.counts.time_wraps, 1);
}

#[test]
fn evt3_vectors_and_missing_state() {
    let mut d = Decoder::new(EvtVersion::Evt3, Sensor::GENX320);
    let mut out = vec![];
    // An event before any time high, a vector before its base, then a base at x=310
    // with a 12-mask of bits 0, 3 and 11 (x = 310, 313, 321: the last is outside), then
    // an 8-mask continuing at 322 (outside), and a trigger.
    let words: [u16; 9] = [
        0x0005,
        0x2001,
        0x8000,
        0x4001,
        0x3000 | 0x800 | 310,
        0x4809,
        0x5001,
        0xA001,
        0xE000,
    ];
    let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
    d.decode(&bytes, &mut out);
    assert_eq!(
        out.iter().map(|e| (e.x, e.y, e.on)).collect::<Vec<_>>(),
        vec![(310, 5, 1), (313, 5, 1)]
    );
    assert_eq!(d.counts.before_time, 1);
    assert_eq!(d.counts.without_address, 1);
    assert_eq!(d.counts.outside, 2);
    assert_eq!(d.counts.triggers, 1);
    assert_eq!(d.counts.other_words, 1);
}

/// The words faery 0.7.1 wrote in EVT 2.0 for the same six events.
#[test]
fn evt2_words_by_hand() {
    let words: [u32; 2] = [0x8000_0000, 0x1000_0800];
    let mut d = Decoder::new(EvtVersion::Evt2, Sensor::IMX636);
    let mut out = vec![];
    let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
    d.decode(&bytes, &mut out);
    let mut more = vec![];
    // OFF at t = 5, x = 2, y = 0; then time high 1 → t = 64 + 7, ON at (1279, 719).
    for w in [
        0x0140_1000u32,
        0x8000_0001,
        0x11C0_0000 | (1279 << 11) | 719,
        0xA000_0001,
    ] {
        more.extend_from_slice(&w.to_le_bytes());
    }
    d.decode(&more, &mut out);
    assert_eq!(
        out.iter()
            .map(|e| (e.t, e.x, e.y, e.on))
            .collect::<Vec<_>>(),
        vec![(0, 1, 0, 1), (5, 2, 0, 0), (71, 1279, 719, 1)]
    );
    assert_eq!(d.counts.triggers, 1);
}

/// EVT 3.0 decoded word by word, the plainest way: what the fast loop must equal.
fn reference_evt3(words: &[u16], sensor: Sensor) -> (Vec<Event>, DecodeCounts) {
    let (mut y, mut base, mut on, mut high, mut wraps, mut low) =
        (None::<u16>, None::<u16>, false, None::<u64>, 0u64, 0u64);
    let (mut out, mut c) = (Vec::new(), DecodeCounts::default());
    let mut emit = |t: Option<i64>, x: u16, y: u16, on: bool, c: &mut DecodeCounts| match t {
        None => c.before_time += 1,
        Some(t) if x < sensor.width() && y < sensor.height() => {
            c.events += 1;
            out.push(Event::new(t, x, y, on))
        }
        Some(_) => c.outside += 1,
    };
    for &w in words {
        let p = w & 0xFFF;
        let t = high.map(|h: u64| (((wraps * EVT3_HIGH_RANGE + h) << 12) | low) as i64);
        match w >> 12 {
            0 => y = Some(p & 0x7FF),
            2 => match y {
                Some(y) => emit(t, p & 0x7FF, y, p & 0x800 != 0, &mut c),
                None => c.without_address += 1,
            },
            3 => {
                base = Some(p & 0x7FF);
                on = p & 0x800 != 0;
            }
            k @ (4 | 5) => {
                let (span, mask) = if k == 4 { (12, p) } else { (8, p & 0xFF) };
                match (base, y) {
                    (Some(b), Some(y)) => {
                        for i in 0..span {
                            if mask & (1 << i) != 0 {
                                emit(t, b.saturating_add(i), y, on, &mut c);
                            }
                        }
                        base = Some(b.saturating_add(span));
                    }
                    _ => c.without_address += mask.count_ones() as u64,
                }
            }
            6 => low = p as u64,
            8 => {
                if high
                    .is_some_and(|last| (p as u64) < last && last - p as u64 > EVT3_HIGH_RANGE / 2)
                {
                    wraps += 1;
                    c.time_wraps += 1;
                }
                high = Some(p as u64);
                low = 0;
            }
            0xA => c.triggers += 1,
            _ => c.other_words += 1,
        }
    }
    (out, c)
}

#[test]
fn fast_path_equals_the_reference() {
    // Random words, weighted towards the stream's usual ones, on a small sensor so that
    // outside events are common too; and every word type alone.
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    for round in 0..200 {
        let words: Vec<u16> = (0..2000)
            .map(|_| {
                let r = next();
                let ty = [0u16, 2, 2, 2, 6, 6, 3, 4, 5, 8, 0xA, 0xE, 1][(r % 13) as usize];
                let limit = if round % 2 == 0 { 0x1000 } else { 700 };
                (ty << 12) | (((r >> 8) as u16 & 0x0FFF) % limit)
            })
            .collect();
        let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        let sensor = Sensor::custom(640, 480).unwrap();
        let mut d = Decoder::new(EvtVersion::Evt3, sensor);
        let mut out = vec![];
        for chunk in bytes.chunks(1 + round * 37 % 900) {
            d.decode(chunk, &mut out);
        }
        let (want, counts) = reference_evt3(&words, sensor);
        assert_eq!(out, want, "round {round}");
        assert_eq!(d.counts, counts, "round {round}");
    }
}

#[test]
fn packets_cut_anywhere_decode_as_the_whole() {
    let events: Vec<Event> = (0..500)
        .map(|i| {
            Event::new(
                i * 37_001,
                (i * 7 % 1280) as u16,
                (i * 13 % 720) as u16,
                i % 3 == 0,
            )
        })
        .collect();
    let mut bytes = vec![];
    encode_evt3(&events, &mut bytes);
    for cut in [1, 3, 7, 64, 999] {
        let mut d = Decoder::new(EvtVersion::Evt3, Sensor::IMX636);
        let mut out = vec![];
        for chunk in bytes.chunks(cut) {
            d.decode(chunk, &mut out);
        }
        assert_eq!(out, events, "packets of {cut} bytes");
        assert!(d.counts.time_wraps > 0);
    }
}

#[test]
fn a_written_file_reads_back() {
    let events: Vec<RawEvent> = (0..3000)
        .map(|i| {
            let (raw_x, raw_y) =
                Sensor::IMX636.to_raw((i * 11 % 1280) as u16, (i * 5 % 720) as u16);
            RawEvent {
                t: i * 9_000,
                raw_x,
                raw_y,
                on: i % 2 == 0,
            }
        })
        .collect();
    let mut w = RawWriter::new(Vec::new(), Sensor::IMX636, &["a\ncomment".into()]).unwrap();
    w.events(&events[..1000]).unwrap();
    w.events(&events[1000..]).unwrap();
    assert_eq!(w.written(), 3000);
    let bytes = w.finish().unwrap();
    let file = parse_file(&bytes, Sensor::IMX636).unwrap();
    assert!(file.header.end_marker);
    assert_eq!(file.events.len(), 3000);
    for (a, b) in file.events.iter().zip(&events) {
        assert_eq!(
            (a.t, Sensor::IMX636.to_raw(a.x, a.y), a.on != 0),
            (b.t, (b.raw_x, b.raw_y), b.on)
        );
    }
    // 27 s of sensor time: the time high wrapped once and was read as one.
    assert_eq!(file.counts.time_wraps, 1);
}

#[test]
fn files_truncated_or_mismatched_are_refused() {
    let mut b = evt3_file("% evt 3.0\n% geometry 320x320\n", &[0x8000, 0x0001, 0x2002]);
    let f = parse_file(&b, Sensor::GENX320).unwrap();
    assert_eq!(f.events.len(), 1);
    let e = parse_file(&b, Sensor::DAVIS240C).unwrap_err().0;
    assert!(e.contains("pass --sensor genx320"), "{e}");
    b.push(0x00);
    let e = parse_file(&b, Sensor::GENX320).unwrap_err().0;
    assert!(e.contains("truncated"), "{e}");
    // No size in the header: the sensor given is taken.
    let b = evt3_file("% evt 3.0\n", &[0x8000, 0x0001, 0x2002]);
    assert_eq!(
        parse_file(&b, Sensor::DAVIS240C).unwrap().sensor,
        Sensor::DAVIS240C
    );
}
