//! The pipeline's shared parts: what crosses between the stage processes and how a stage
//! process runs. Formats live in `evgest-formats`, frame making in `evgest-frames`, the
//! robot side in `evgest-robot`; this crate is where iceoryx2 comes in.
//!
//! How the parts connect:
//! - [`wire`] defines, once, every type that crosses a process boundary (`#[repr(C)]`,
//!   fixed size, checked for padding) and [`ipc`] opens their shared-memory services with
//!   one QoS table, so every process agrees.
//! - [`runtime`] is the stage runtime: [`runtime::StageRuntime`] owns signals, the node,
//!   the WaitSet, the systemd watchdog, stats, trace and stopping; a stage implements
//!   [`runtime::Stage`] and holds only what it does with a sample.
//! - [`stats`] declares a stage's counters and timings once ([`declare_stats!`]) and says
//!   which are drops ([`stats::is_drop`]); [`report`] writes samples as JSON.
//! - [`window`] is the classifier's sliding window, [`model`] the contract a model's sidecar
//!   states, [`training`] the windows and splits of a training set.
//!
//! ```
//! use evgest_pipeline::ipc::{self, Names};
//! use evgest_pipeline::stats::StatsRecorder;
//! use evgest_pipeline::wire::StageId;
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

pub mod camera;
pub mod cell;
pub mod gaps;
pub mod ipc;
pub mod late_grace;
pub mod model;
pub mod report;
pub mod runtime;
pub mod stats;
pub mod training;
pub mod window;
pub mod wire;
