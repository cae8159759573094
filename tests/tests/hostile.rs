//! A hostile network: duplicated, reordered and renumbered datagrams, poisoned sequence
//! numbers, a datagram of forward time jumps, a foreign sender, events outside the sensor,
//! APS/IMU and external words, the 32-bit timestamp wrap and a camera reset (mixed SPIF
//! input is in spif.rs). Nothing crashes or stalls, every kind is counted, and the frames equal the
//! clean stream's.

use evgest_formats::sensor::{RawDvs, Sensor};
use evgest_tests::*;
use std::net::UdpSocket;

/// Appends raw words to a datagram (after its events; same timestamp as its last event).
fn append_words(d: &mut Datagram, words: &[u32]) {
    let ts = d.bytes[d.bytes.len() - 4..].to_vec();
    for w in words {
        d.bytes.extend_from_slice(&w.to_be_bytes());
        d.bytes.extend_from_slice(&ts);
    }
}

#[test]
fn network_faults_are_counted_and_frames_match_the_clean_stream() {
    let prefix = unique_prefix("faults");
    let addr = format!("127.0.0.1:{}", free_port());
    let acquire = Stage::start(
        "evgest-acquire",
        &[
            "--bind",
            &addr,
            "--allow-sender",
            "127.0.0.1",
            "--ipc-prefix",
            &prefix,
            "--stats-interval-ms",
            "100",
        ],
    );
    let framer = Stage::start("evgest-framer", &["--ipc-prefix", &prefix]);
    let idle = recording("idle");
    let offline = offline_frames(&[&idle], &[]);
    let clean = jaer_datagrams(&idle, 0, 1);
    let t0 = evgest_formats::recording::Recording::open(&idle, Sensor::DAVIS240C)
        .unwrap()
        .events[0]
        .t;
    let frame_of = |t: i64| (t - t0) / 100_000;

    let mut stream: Vec<Datagram> = Vec::new();
    let (mut duplicates, mut swaps) = (0u64, 0u64);
    let mut i = 0;
    while i < clean.len() {
        let d = &clean[i];
        // Swap two datagrams that lie in one frame period: order does not matter to TBR.
        if i % 25 == 5
            && i + 1 < clean.len()
            && frame_of(first_t(&clean[i])) == frame_of(clean[i + 1].last_t)
        {
            stream.push(Datagram {
                last_t: clean[i + 1].last_t,
                bytes: clean[i + 1].bytes.clone(),
            });
            stream.push(Datagram {
                last_t: d.last_t,
                bytes: d.bytes.clone(),
            });
            swaps += 1;
            i += 2;
            continue;
        }
        stream.push(Datagram {
            last_t: d.last_t,
            bytes: d.bytes.clone(),
        });
        if i % 10 == 3 {
            stream.push(Datagram {
                last_t: d.last_t,
                bytes: d.bytes.clone(),
            });
            duplicates += 1;
        }
        i += 1;
    }
    // Sequence numbers jump by 5 from the 60th datagram on: a gap with no data lost.
    for d in stream.iter_mut().skip(60) {
        let seq = u32::from_be_bytes(d.bytes[..4].try_into().unwrap()) + 5;
        d.bytes[..4].copy_from_slice(&seq.to_be_bytes());
    }
    // A poisoned number (bit 31 set) and a forward poison: dropped, the stream goes on.
    let t20 = stream[20].last_t;
    for poison in [0xFFFF_FFF0u32, 0x3000_0000] {
        stream.insert(
            20,
            Datagram {
                last_t: t20,
                bytes: poison.to_be_bytes().to_vec(),
            },
        );
    }
    // A datagram that takes one number of the gap (so it is delivered, late) and holds 30
    // events, each 59 s after the one before: all outliers, no frame.
    let (seq62, t62) = (seq_of(&stream[62]), stream[62].last_t);
    let pixel = Sensor::DAVIS240C.encode_address(RawDvs {
        raw_x: 7,
        raw_y: 7,
        on: true,
    });
    let words: Vec<(u32, i32)> = (1..=30)
        .map(|k| (pixel, (t62 + k * 59_000_000) as i32))
        .collect();
    let mut flood = Vec::new();
    evgest_formats::jaer::DatagramFormat::default().encode(seq62 - 3, &words, &mut flood);
    stream.insert(
        63,
        Datagram {
            last_t: t62,
            bytes: flood,
        },
    );
    // One event outside the 240×180 sensor, one APS sample, one external event.
    let outside = Sensor::DAVIS240C.encode_address(RawDvs {
        raw_x: 1000,
        raw_y: 5,
        on: true,
    });
    append_words(&mut stream[30], &[outside, 1 << 31, 1 << 10]);

    let foreign = UdpSocket::bind("127.0.0.2:0").expect("loopback 127.0.0.2");
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let sender = std::thread::spawn({
        let addr = addr.clone();
        move || send_paced(&socket, &addr, &stream, 4.0)
    });
    for d in clean.iter().take(3) {
        foreign.send_to(&d.bytes, &addr).unwrap();
    }
    let n = offline.values.shape()[0];
    let live = collect(&prefix, |r| {
        r.headers.len() >= n + 2
            && counter(r, 1, "drop_foreign_sender") == 3
            && counter(r, 1, "datagrams") as usize >= clean.len()
    });
    sender.join().unwrap();
    assert_same_frames(&live, &offline, true);
    assert!(
        swaps >= 3 && duplicates >= 5,
        "the test stream holds faults ({swaps} swaps, {duplicates} duplicates)"
    );
    assert_eq!(counter(&live, 1, "drop_duplicate"), duplicates);
    assert_eq!(counter(&live, 1, "reordered"), swaps + 1);
    assert_eq!(
        counter(&live, 1, "drop_udp_lost"),
        4,
        "only the renumbering gap counts as lost (less the number the flood took)"
    );
    assert_eq!(counter(&live, 1, "drop_bad_sequence"), 1);
    assert_eq!(counter(&live, 1, "drop_unconfirmed_jump"), 1);
    assert_eq!(counter(&live, 1, "drop_time_outliers"), 30);
    assert_eq!(counter(&live, 1, "drop_foreign_sender"), 3);
    assert_eq!(counter(&live, 1, "drop_outside_sensor"), 1);
    assert_eq!(counter(&live, 1, "skipped_aps_imu"), 1);
    assert_eq!(counter(&live, 1, "skipped_external"), 1);
    assert_eq!(counter(&live, 2, "drop_late_events"), 0);
    acquire.stop();
    framer.stop();
}

/// The sequence number of a jAER datagram.
fn seq_of(d: &Datagram) -> u32 {
    u32::from_be_bytes(d.bytes[..4].try_into().unwrap())
}

/// The sensor time of a datagram's first event (big-endian timestamp after seq + address).
fn first_t(d: &Datagram) -> i64 {
    i32::from_be_bytes(d.bytes[8..12].try_into().unwrap()) as i64
}

#[test]
fn timestamp_wrap_and_camera_reset_keep_the_frames() {
    let prefix = unique_prefix("reset");
    let addr = format!("127.0.0.1:{}", free_port());
    let acquire = Stage::start(
        "evgest-acquire",
        &[
            "--bind",
            &addr,
            "--ipc-prefix",
            &prefix,
            "--stats-interval-ms",
            "100",
        ],
    );
    let framer = Stage::start(
        "evgest-framer",
        &["--ipc-prefix", &prefix, "--stats-interval-ms", "100"],
    );
    let (idle, pick) = (recording("idle"), recording("pick"));
    // Idle crosses the int32 wrap one second in; then the camera is reset: pick starts at
    // time 0 and jAER numbers its datagrams from 1 again.
    let mut stream = jaer_datagrams(&idle, i32::MAX as i64 - 1_000_000, 1);
    let reset = jaer_datagrams(&pick, 0, 1);
    let shift = stream.last().unwrap().last_t + 1;
    stream.extend(reset.into_iter().map(|d| Datagram {
        last_t: d.last_t + shift,
        bytes: d.bytes,
    }));
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let sender = std::thread::spawn({
        let addr = addr.clone();
        move || send_paced(&socket, &addr, &stream, 4.0)
    });
    let (a, b) = (offline_frames(&[&idle], &[]), offline_frames(&[&pick], &[]));
    let (na, nb) = (a.values.shape()[0], b.values.shape()[0]);
    let live = collect(&prefix, |r| {
        r.headers.len() >= na + nb + 2 && counter(r, 2, "epochs") == 1
    });
    sender.join().unwrap();
    assert_eq!(
        counter(&live, 1, "epochs"),
        1,
        "the reset opens one new epoch"
    );
    assert_eq!(counter(&live, 1, "stream_restarts"), 1);
    assert_eq!(counter(&live, 1, "drop_udp_lost"), 0);
    assert_eq!(counter(&live, 2, "drop_late_events"), 0);
    // Before the reset: idle's frames across the wrap; after it: pick's frames, re-anchored.
    let first = live.part(0..na);
    assert_same_frames(&first, &a, false);
    assert!(
        live.headers[na - 1].epoch == 0 && live.headers[na].epoch == 1,
        "epoch changes at the reset"
    );
    let second = live.part(na..live.headers.len());
    assert_same_frames(&second, &b, true);
    acquire.stop();
    framer.stop();
}

#[test]
fn datagrams_the_kernel_drops_are_counted() {
    // A small receive buffer and a stopped acquire: the kernel must drop most of a burst,
    // and UDP tells nobody; acquire reads the socket's drop count and reports it.
    let front = Front::start("kernel-drops", &["--recv-buffer", "4096"], &[]);
    let datagrams = jaer_datagrams(&recording("place"), 0, 1);
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let (last, burst) = datagrams.split_last().unwrap();
    front.acquire.signal("STOP");
    for d in burst {
        socket.send_to(&d.bytes, &front.to).unwrap();
    }
    front.acquire.signal("CONT");
    // One more after the burst, once acquire runs again and has emptied its socket (a
    // datagram that found the buffer still full would be dropped too): only a later
    // datagram shows a sequence gap.
    let resumed = collect(&front.prefix, |r| counter(r, 1, "datagrams") > 0);
    assert!(
        counter(&resumed, 1, "datagrams") > 0,
        "acquire read the burst"
    );
    std::thread::sleep(std::time::Duration::from_millis(300));
    socket.send_to(&last.bytes, &front.to).unwrap();
    let sent = datagrams.len() as u64;
    let live = collect(&front.prefix, |r| {
        counter(r, 1, "datagrams") + counter(r, 1, "drop_socket_overflow") >= sent
    });
    let (received, dropped) = (
        counter(&live, 1, "datagrams"),
        counter(&live, 1, "drop_socket_overflow"),
    );
    assert!(dropped > 0, "{received} received, {dropped} dropped");
    assert_eq!(
        received + dropped,
        sent,
        "every datagram received or counted"
    );
    // The jAER sequence numbers see the same loss, once a later datagram has come; SPIF
    // has no sequence numbers, so for it the kernel's count is the only one.
    assert_eq!(counter(&live, 1, "drop_udp_lost"), dropped);
    front.stop();
}
