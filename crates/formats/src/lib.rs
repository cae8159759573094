//! Event-camera formats: everything between the bytes a camera, jAER, AEStream or a file
//! delivers and [`event::Event`]s with 64-bit time. Nothing here knows about processes,
//! shared memory or the command line, so a parser, a fuzz target or another tool uses this
//! crate alone.
//!
//! How the parts connect:
//! - [`event`] is the event every decoder produces: a pixel in image coordinates, its
//!   polarity and its µs time, 16 bytes with no padding.
//! - [`sensor`] is a camera's geometry as data (presets for the cameras teams buy, or any
//!   `WxH`) and the one place where raw address fields become image coordinates (jAER
//!   shows `x = 239 − raw_x` on a DAVIS240C; EDAT24 `.npy` files hold raw x).
//! - Live input: [`jaer`] splits a UDP datagram into (address, timestamp) pairs, [`spif`]
//!   reads AEStream's words; [`sequence`] judges jAER's sequence numbers (losses,
//!   duplicates, restarts, numbers no single datagram may make it believe); [`time`]
//!   unwraps 32-bit µs timestamps into a clock no single datagram can move; [`decode`]
//!   runs a datagram through all of them into events. [`dv_network`] follows DV's TCP
//!   event stream (AEDAT 4.0 framing), [`prophesee`] decodes EVT 2.0/3.0 words in any
//!   packets, and [`event_packet`] the payloads of ROS 2 event packets (`evt3`, `mono`,
//!   `libcaer`, `libcaer_cmp`).
//! - Files: [`recording`] is what every reader gives (raw events, the sensor, the errors)
//!   and how recordings are joined back to back; [`files`] opens any of them by extension:
//!   `.npy` ([`npy`]), AEDAT 2.0 ([`aedat`], which also writes what jAER reads), AEDAT 4.0
//!   ([`aedat4`]) and Prophesee EVT 2.0/3.0 `.raw` ([`prophesee`]) recordings, and the event
//!   channel of `.mcap` files ([`mcap_events`]), as raw events; [`pacing`] cuts a
//!   recording into datagrams and paces them as jAER would stream them; [`capture`] reads
//!   recorded datagrams back; [`labels`] reads and writes the files that say which action
//!   happens when; [`huge`] allocates large event buffers on transparent huge pages where
//!   Linux offers them.
//!
//! ```
//! use evgest_formats::decode::decode_events;
//! use evgest_formats::jaer::DatagramFormat;
//! use evgest_formats::sensor::{RawDvs, Sensor};
//! use evgest_formats::time::StreamClock;
//!
//! // One jAER datagram (sequence number 1) of two DAVIS240C events 500 µs apart.
//! let sensor = Sensor::DAVIS240C;
//! let address = sensor.encode_address(RawDvs { raw_x: 10, raw_y: 20, on: true });
//! let mut bytes = Vec::new();
//! DatagramFormat::default().encode(1, &[(address, 1_000), (address, 1_500)], &mut bytes);
//!
//! let datagram = DatagramFormat::default().decode(&bytes).unwrap();
//! assert_eq!(datagram.sequence, Some(1));
//! let (mut events, mut epoch_starts) = (Vec::new(), Vec::new());
//! let mut clock = StreamClock::default();
//! decode_events(&datagram, sensor, &mut clock, &mut events, &mut epoch_starts);
//! assert_eq!(events.len(), 2);
//! assert_eq!(events[0].x, 239 - 10); // the image as jAER shows it
//! assert_eq!(events[1].t - events[0].t, 500);
//! ```

#![deny(missing_docs)]

pub mod aedat;
pub mod aedat4;
pub mod capture;
pub mod decode;
pub mod dv_network;
pub mod event;
pub mod event_packet;
pub mod files;
pub mod huge;
pub mod jaer;
pub mod labels;
pub mod mcap_events;
pub mod npy;
pub mod pacing;
pub mod prophesee;
pub mod recording;
pub mod sensor;
pub mod sequence;
pub mod spif;
pub mod time;
