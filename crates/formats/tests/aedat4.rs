//! A real DV recording (DAVIS346, LZ4) read through `Recording::open` gives exactly the
//! events the `aedat` Python package's own tests expect: same count, and the same SHA3-224
//! digests of the t, x, y and on arrays.

use evgest_formats::aedat4;
use evgest_formats::recording::Recording;
use evgest_formats::sensor::Sensor;
use sha3::{Digest, Sha3_224};
use std::path::PathBuf;
use std::time::Instant;

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/aedat4/test_data.aedat4")
}

fn hex(d: impl AsRef<[u8]>) -> String {
    d.as_ref().iter().map(|b| format!("{b:02x}")).collect()
}

#[test]
fn real_dv_recording_matches_the_aedat_package_digests() {
    let start = Instant::now();
    let rec = Recording::open(&fixture(), Sensor::DAVIS346).unwrap();
    eprintln!(
        "read {} events in {:.1} ms",
        rec.events.len(),
        start.elapsed().as_secs_f64() * 1e3
    );
    assert_eq!(rec.sensor, Sensor::DAVIS346);
    assert_eq!(rec.events.len(), 78_830);
    let secs = rec.duration_us() as f64 / 1e6;
    assert!((2.3..2.4).contains(&secs), "{secs} s");
    // Frame, IMU and trigger packets are skipped and counted.
    assert_eq!(rec.skipped_words, 472);

    // The arrays the aedat package hashes: t i64, x i16, y i16, on as a byte, little-endian,
    // in DV's image coordinates, which to_image gives back from the raw fields.
    let (mut t, mut x, mut y, mut on) = (
        Sha3_224::new(),
        Sha3_224::new(),
        Sha3_224::new(),
        Sha3_224::new(),
    );
    for e in &rec.events {
        let (col, row) = rec.sensor.to_image(e.raw_x, e.raw_y).unwrap();
        t.update(e.t.to_le_bytes());
        x.update((col as i16).to_le_bytes());
        y.update((row as i16).to_le_bytes());
        on.update([e.on as u8]);
    }
    // From aedat 2.3.0's tests/assets.py.
    assert_eq!(
        hex(t.finalize()),
        "f1e093cad5afb6ecb971dfa2ef7646ab4ae0f467f73a48804e40bb68"
    );
    assert_eq!(
        hex(x.finalize()),
        "1d8ea97b0febadfde24dd0b9e608682fc6934fc88656823b15f0e7a7"
    );
    assert_eq!(
        hex(y.finalize()),
        "18f89da35f8f10b24c3407b03aa7f82bdd7c8e6ab5369e2c30f8bad0"
    );
    assert_eq!(
        hex(on.finalize()),
        "6f99cf01187da8a05e1a032f3782de51b87e51bdc31356669bdd7cb9"
    );
}

#[test]
fn real_dv_recording_header_and_streams() {
    let bytes = std::fs::read(fixture()).unwrap();
    let p = aedat4::parse(&bytes, Sensor::DAVIS346).unwrap();
    assert_eq!(p.compression, aedat4::Compression::Lz4);
    let kinds: Vec<(i32, &str)> = p
        .streams
        .iter()
        .map(|s| (s.id, s.type_identifier.as_str()))
        .collect();
    assert_eq!(
        kinds,
        vec![(0, "EVTS"), (1, "FRME"), (2, "IMUS"), (3, "TRIG")]
    );
    assert_eq!(p.streams[0].size, Some((346, 260)));
    // Counted by the aedat package too: 236 event, 59 frame, 236 IMU, 177 trigger packets.
    assert_eq!((p.event_packets, p.skipped_packets), (236, 472));
}

#[test]
fn real_dv_recording_with_the_wrong_sensor_says_which_to_pass() {
    let err = Recording::open(&fixture(), Sensor::DAVIS240C).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("recorded with a 346×260 camera: pass --sensor davis346"),
        "{msg}"
    );
}

#[test]
fn truncated_real_recording_is_an_error() {
    let bytes = std::fs::read(fixture()).unwrap();
    for cut in [bytes.len() / 2, bytes.len() - 30_000, 20] {
        let e = aedat4::parse(&bytes[..cut], Sensor::DAVIS346)
            .unwrap_err()
            .to_string();
        assert!(e.contains("truncated"), "{cut}: {e}");
    }
}
