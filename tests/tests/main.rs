//! The integration tests: one binary, so the real stages are linked and started once per
//! run rather than once per file. Each module starts the real binaries and talks to them
//! over real UDP, shared memory and clients; `chaos` and `watchdog` stay binaries of their
//! own (the soak runs alone, and the watchdog test sets the process environment).

mod accumulate;
mod aedat4;
mod arm64;
mod bench;
mod bridge;
mod calibration;
mod crash;
mod dataset;
mod dv;
mod event_packets;
mod faults;
mod foxglove;
mod framing;
mod hostile;
mod launcher;
mod observability;
mod offline;
mod overload;
mod own_model;
mod package;
mod pipeline;
mod prophesee;
mod record;
mod ros2;
mod security;
mod spif;
mod swap;
mod systemd;
mod validation;
mod zenoh_security;
