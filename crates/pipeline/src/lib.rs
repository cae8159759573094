//! How evgest's stage processes run and talk: this crate is where iceoryx2 comes in.
//! What crosses between the processes is defined in `evgest-wire`, formats live in
//! `evgest-formats`, frame making in `evgest-frames`, the model contract in `evgest-model`,
//! the robot side in `evgest-robot`.
//!
//! How the parts connect:
//! - [`ipc`] opens the shared-memory services of `evgest-wire`'s types with one QoS table,
//!   so every process agrees.
//! - [`runtime`] is the stage runtime: [`runtime::StageRuntime`] owns signals, the node,
//!   the WaitSet, the systemd watchdog, stats, trace and stopping; a stage implements
//!   [`runtime::Stage`] and holds only what it does with a sample.
//! - [`stats`] declares a stage's counters and timings once ([`declare_stats!`]) and says
//!   which are drops ([`stats::is_drop`]); [`report`] writes samples as JSON.
//! - [`cell`] reads the cell file (one TOML file for every stage of a robot cell) into each
//!   stage's options; [`camera`] declares the camera options every event reader shares.
//! - [`gaps`] counts what a numbered stream lost; [`late_grace`] is how long a stage waits
//!   for a late sample before it moves on.
//!
//! ```
//! use evgest_pipeline::ipc::{self, Names};
//! use evgest_pipeline::stats::StatsRecorder;
//! use evgest_wire::StageId;
//! use std::time::Duration;
//!
//! evgest_pipeline::declare_stats! { enum Count { Frames = "frames" } }
//! evgest_pipeline::declare_stats! { enum Step { Process = "frame_processing" } }
//!
//! // Both ends of the stats stream in one process, under a prefix of their own.
//! let node = ipc::node("evgest-doc-example")?;
//! let names = Names::new(&format!("evgest-doc-{}", std::process::id()));
//! let out = ipc::stats_sender(&node, &names)?;
//! let input = ipc::stats_receiver(&node, &names)?;
//! let mut stats = StatsRecorder::new::<Count, Step>(
//!     StageId::FRAMER, "doc", (Count::Frames, Count::Frames), Duration::ZERO,
//! );
//! stats.add(Count::Frames, 3);
//! assert_eq!(out.send_value(stats.snapshot(0, 0)), 0); // no subscriber missed it
//! let got = input.receive()?.expect("the sample just sent");
//! assert_eq!(got.payload().counter("frames"), Some(3));
//! # Ok::<(), evgest_pipeline::ipc::IpcError>(())
//! ```

#![deny(missing_docs)]

pub mod camera;
pub mod cell;
pub mod gaps;
pub mod ipc;
pub mod late_grace;
pub mod report;
pub mod runtime;
pub mod stats;
