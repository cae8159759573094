//! `evgest-acquire --format dv`: a TCP client of iniVation DV's event output (or
//! dv-processing's `NetworkWriter`), publishing its events as batches like every input.
//!
//! The sensor is what the stream's description says (`sizeX`/`sizeY`), whatever
//! `--sensor` is. acquire connects, and while no server is there it tries again every
//! [`RETRY`], saying so once; a server that goes away (or whose stream cannot be followed,
//! [`evgest_formats::dv_network::Broken`]) is counted (`connections_lost`) and reconnected
//! to. Each connection is a new time epoch, so the framer never joins two connections in one
//! frame. What was in flight when a connection broke is lost with it: TCP gives no count of
//! it, so the reconnection is what is counted and said. Damaged packets inside a good stream
//! are dropped and counted (`drop_malformed`), other streams' packets skipped
//! (`skipped_other_packets`).

use crate::listen::{Acquire, Count, ListenArgs};
use anyhow::Result;
use evgest_formats::dv_network::NetworkStream;
use evgest_pipeline::ipc;
use evgest_pipeline::runtime::{Cycle, StageRuntime};
use evgest_wire::now_ns;
use std::io::Read;
use std::net::TcpStream;
use std::time::{Duration, Instant};

/// How long acquire waits between attempts to connect.
pub const RETRY: Duration = Duration::from_millis(500);
/// How long one read waits before the loop checks for a signal and its stats.
const READ_TIMEOUT: Duration = Duration::from_millis(20);

pub fn run(args: ListenArgs) -> Result<()> {
    let addr = args.connect();
    let mut rt = StageRuntime::open("evgest-acquire", &args.ipc)?;
    let names = rt.names().clone();
    let sender = ipc::events_sender(rt.node(), &names)?;
    let mut acq = Acquire::new(&args, sender);
    rt.ready(&format!("dv tcp client of {addr} → {}", names.events()));
    let mut epoch = 0u32;
    let mut waiting_said = false;
    let mut buf = vec![0u8; 1 << 20];
    while rt.running() {
        let stream = match TcpStream::connect_timeout(&addr, Duration::from_secs(1)) {
            Ok(s) => s,
            Err(e) => {
                if !std::mem::replace(&mut waiting_said, true) {
                    eprintln!(
                        "evgest-acquire: no DV output at {addr} ({e}); trying again every {} ms \
                         (start DV's output or the NetworkWriter, or pass --connect)",
                        RETRY.as_millis()
                    );
                }
                rt.stats_if_due(&mut acq.stats, 0);
                sleep_while_running(&mut rt, RETRY);
                continue;
            }
        };
        waiting_said = false;
        acq.stats.add(Count::Connections, 1);
        eprintln!("evgest-acquire: connected to DV at {addr}");
        let why = follow(&mut rt, &mut acq, stream, &mut buf, epoch)?;
        epoch += 1;
        if let Some(why) = why {
            acq.stats.add(Count::ConnectionsLost, 1);
            eprintln!(
                "evgest-acquire: lost DV at {addr}: {why}; counted as connections_lost, \
                 reconnecting"
            );
        }
    }
    let summary = format!(
        "{} connections, {} lost, {} events, {} malformed packets",
        acq.stats.get(Count::Connections),
        acq.stats.get(Count::ConnectionsLost),
        acq.stats.get(Count::Events),
        acq.stats.get(Count::Malformed)
    );
    rt.stop(Some(&mut acq.stats), &summary);
    Ok(())
}

/// Reads one connection until it ends (`Some(why)`) or acquire is stopped (`None`).
fn follow(
    rt: &mut StageRuntime,
    acq: &mut Acquire,
    mut stream: TcpStream,
    buf: &mut [u8],
    epoch: u32,
) -> Result<Option<String>> {
    stream.set_read_timeout(Some(READ_TIMEOUT))?;
    let _ = stream.set_nodelay(true);
    let mut net = NetworkStream::new();
    let mut said_sensor = false;
    while rt.running() {
        let n = match stream.read(buf) {
            Ok(0) => return Ok(Some("the server closed the connection".into())),
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                rt.stats_if_due(&mut acq.stats, 0);
                continue;
            }
            Err(e) => return Ok(Some(e.to_string())),
        };
        let t0 = Instant::now();
        let recv_ns = now_ns();
        let before = net.counts;
        let fed = net.feed(&buf[..n], &mut acq.events);
        if let Some(info) = net.info()
            && !std::mem::replace(&mut said_sensor, true)
        {
            acq.sensor = info.sensor;
            eprintln!(
                "evgest-acquire: DV stream of a {}×{} camera ({:?} packets)",
                info.sensor.width(),
                info.sensor.height(),
                info.compression
            );
        }
        let after = net.counts;
        acq.stats.add(
            Count::Malformed,
            after.damaged_packets - before.damaged_packets,
        );
        acq.stats.add(
            Count::SkippedPackets,
            after.skipped_packets - before.skipped_packets,
        );
        if after.damaged_packets > before.damaged_packets {
            eprintln!(
                "evgest-acquire: dropped a damaged DV packet (drop_malformed): {}",
                net.last_damage.as_deref().unwrap_or("?")
            );
        }
        acq.publish_decoded(recv_ns, epoch);
        let lag_us = t0.elapsed().as_micros() as i64;
        rt.end_cycle(&mut acq.stats, Cycle { backlog: 0, lag_us }, t0);
        if let Err(broken) = fed {
            acq.stats.add(Count::Malformed, 1);
            return Ok(Some(broken.to_string()));
        }
    }
    Ok(None)
}

/// Sleeps up to `d`, waking early when acquire is told to stop.
fn sleep_while_running(rt: &mut StageRuntime, d: Duration) {
    let until = Instant::now() + d;
    while rt.running() && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(20));
    }
}
