//! Any bytes as DV's network stream, in pieces cut where the first byte says: an error
//! (the stream cannot be followed) or events inside the stream's sensor, never a panic,
//! and never more than one packet held.
#![no_main]

use evgest_formats::dv_network::{MAX_HEADER_BYTES, NetworkStream};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let cut = data.first().map_or(1, |&b| b as usize + 1);
    let mut stream = NetworkStream::new();
    let mut out = Vec::new();
    for piece in data.chunks(cut) {
        if stream.feed(piece, &mut out).is_err() {
            return;
        }
        assert!(stream.pending_bytes() <= MAX_HEADER_BYTES.max(evgest_formats::aedat4::MAX_PACKET_BYTES) + 8 + piece.len());
    }
    if let Some(info) = stream.info() {
        let s = info.sensor;
        assert!(out.iter().all(|e| e.x < s.width() && e.y < s.height()));
    }
});
