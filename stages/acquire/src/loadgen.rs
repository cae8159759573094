//! `evgest-acquire loadgen`: a synthetic jAER stream at a chosen event rate through the real
//! UDP path, uniform or bursty, to find where the pipeline stops keeping up.
//!
//! Datagrams are prepared once (random pixels of the sensor, full 7874-event datagrams by
//! default) and only their sequence numbers and timestamps are rewritten per send, so the
//! generator itself is not what limits the rate.

use crate::listen::FormatArgs;
use anyhow::{Context, Result};
use evgest_formats::sensor::RawDvs;
use evgest_pipeline::camera::SensorArgs;
use evgest_pipeline::runtime::Shutdown;
use rand::{RngExt, SeedableRng};
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// How events are spread in time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Pattern {
    /// The same rate all the time.
    Uniform,
    /// 50 ms at 4× the rate, then 150 ms without events (the same mean rate).
    Bursty,
}

#[derive(clap::Args, Clone, Debug)]
pub struct LoadArgs {
    /// Mean event rate, events per second (e.g. 1e6, 12e6, 50e6).
    #[arg(long, default_value_t = 1e6)]
    pub rate: f64,
    #[arg(long, value_enum, default_value_t = Pattern::Uniform)]
    pub pattern: Pattern,
    /// How long to send, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub duration_s: f64,
    #[arg(long, default_value = "127.0.0.1:8991", value_name = "ADDR:PORT")]
    pub to: SocketAddr,
    /// Events per datagram (jAER's maximum: 7874).
    #[arg(long, default_value_t = evgest_formats::jaer::MAX_EVENTS_PER_DATAGRAM)]
    pub events_per_datagram: usize,
    #[command(flatten)]
    pub camera: SensorArgs,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[command(flatten)]
    pub format: FormatArgs,
    /// Publish ROS 2 EventPackets of EVT 3.0 words instead (a Prophesee camera behind
    /// metavision_driver), as a Zenoh peer listening on this endpoint, for
    /// `evgest-acquire --format ros2 --zenoh-connect ENDPOINT`: one packet per 4 096 µs of
    /// sensor time (one EVT 3.0 time-high step), uniform rate only; puts wait for the
    /// subscriber (congestion control block), so the rate reached is what it takes in.
    #[arg(long, value_name = "ENDPOINT")]
    pub ros2_listen: Option<String>,
    /// With --ros2-listen: the topic.
    #[arg(long, default_value = "/event_camera/events", value_name = "TOPIC")]
    pub ros_topic: String,
}

/// Is the generator sending at `t` seconds into the run, and at what multiple of the rate?
fn gain(pattern: Pattern, t: f64) -> f64 {
    match pattern {
        Pattern::Uniform => 1.0,
        Pattern::Bursty => {
            if (t % 0.2) < 0.05 {
                4.0
            } else {
                0.0
            }
        }
    }
}

pub fn run(args: LoadArgs) -> Result<()> {
    anyhow::ensure!(args.rate > 0.0, "--rate {} must be positive", args.rate);
    if let Some(endpoint) = &args.ros2_listen {
        return ros2_evt3(&args, endpoint);
    }
    let per = args
        .events_per_datagram
        .clamp(1, evgest_formats::jaer::MAX_EVENTS_PER_DATAGRAM);
    let shutdown = Shutdown::install()?;
    let socket = UdpSocket::bind("127.0.0.1:0").context("opening a UDP socket")?;
    let _ = socket2::SockRef::from(&socket).set_send_buffer_size(8 << 20);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
    let (w, h) = (args.camera.sensor().width(), args.camera.sensor().height());
    let addresses: Vec<u32> = (0..per * 16)
        .map(|_| {
            args.camera.sensor().encode_address(RawDvs {
                raw_x: rng.random_range(0..w),
                raw_y: rng.random_range(0..h),
                on: rng.random(),
            })
        })
        .collect();
    let format = args.format.format();
    let mut words: Vec<(u32, i32)> = Vec::with_capacity(per);
    let mut buf = Vec::with_capacity(64 * 1024);
    let start = Instant::now();
    let (mut sent_events, mut datagrams, mut errors) = (0u64, 0u64, 0u64);
    let mut t_sensor_us = 0f64;
    let mut seq = 1u32;
    eprintln!(
        "evgest-acquire loadgen: {:.2} Mev/s {:?} for {} s → {} ({} events per datagram)",
        args.rate / 1e6,
        args.pattern,
        args.duration_s,
        args.to,
        per
    );
    while !shutdown.requested() {
        let elapsed = start.elapsed().as_secs_f64();
        if elapsed >= args.duration_s {
            break;
        }
        let g = gain(args.pattern, elapsed);
        if g == 0.0 {
            std::thread::sleep(Duration::from_millis(1));
            t_sensor_us = elapsed * 1e6;
            continue;
        }
        // Events due by now at the current rate; send whole datagrams.
        let due = (args.rate * g * elapsed) as u64;
        let behind = if args.pattern == Pattern::Uniform {
            due.saturating_sub(sent_events)
        } else {
            per as u64
        };
        if behind < per as u64 {
            std::thread::sleep(Duration::from_micros(200));
            continue;
        }
        let dt = 1e6 / (args.rate * g);
        let offset = (datagrams as usize * per) % (addresses.len() - per);
        words.clear();
        for &a in &addresses[offset..offset + per] {
            t_sensor_us += dt;
            words.push((a, t_sensor_us as i64 as i32));
        }
        format.encode(seq, &words, &mut buf);
        match socket.send_to(&buf, args.to) {
            Ok(_) => {
                sent_events += per as u64;
                datagrams += 1;
            }
            Err(_) => errors += 1,
        }
        seq = seq.wrapping_add(1);
        if args.pattern == Pattern::Bursty {
            // Pace bursts by the wall clock at 4× the rate.
            let ahead = t_sensor_us / 1e6 - start.elapsed().as_secs_f64();
            if ahead > 0.0 {
                std::thread::sleep(Duration::from_secs_f64(ahead));
            }
        }
    }
    let secs = start.elapsed().as_secs_f64();
    eprintln!(
        "evgest-acquire loadgen: sent {sent_events} events in {datagrams} datagrams in {secs:.2} s ({:.2} Mev/s; {errors} send errors)",
        sent_events as f64 / secs / 1e6
    );
    Ok(())
}

/// Sensor time one ROS 2 packet covers: one EVT 3.0 time-high step.
const PACKET_US: u64 = 4096;
/// Distinct packet bodies, cycled (only their time-high word is rewritten).
const BODIES: usize = 16;

/// `--ros2-listen`: EVT 3.0 EventPackets at `--rate` on Zenoh.
fn ros2_evt3(args: &LoadArgs, endpoint: &str) -> Result<()> {
    use evgest_formats::event::Event;
    use evgest_formats::prophesee::Evt3Encoder;
    use evgest_ros2::messages::{EventPacket, Header, Time};
    use evgest_ros2::names::Node;
    use evgest_ros2::types::EVENT_PACKET;
    use zenoh::Wait;
    anyhow::ensure!(
        args.pattern == Pattern::Uniform,
        "--ros2-listen sends a uniform rate; leave out --pattern"
    );
    let shutdown = Shutdown::install()?;
    let sensor = args.camera.sensor();
    let per = ((args.rate * PACKET_US as f64 / 1e6).round() as usize).max(1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
    // Each body: `per` events at random pixels spread evenly over one time-high step, its
    // first word the time high (rewritten per packet).
    let bodies: Vec<Vec<u8>> = (0..BODIES)
        .map(|_| {
            let events: Vec<Event> = (0..per)
                .map(|k| {
                    let t = (k as u64 * PACKET_US / per as u64) as i64;
                    let (x, y) = (
                        rng.random_range(0..sensor.width()),
                        rng.random_range(0..sensor.height()),
                    );
                    Event::new(t, x, y, rng.random())
                })
                .collect();
            let mut body = Vec::new();
            Evt3Encoder::default().encode(&events, &mut body);
            assert_eq!(
                u16::from_le_bytes([body[0], body[1]]),
                0x8000,
                "starts with its time high"
            );
            body
        })
        .collect();
    let config = crate::ros2_in::zenoh_config("peer", "listen/endpoints", &[endpoint.to_string()])?;
    let session = zenoh::open(config)
        .wait()
        .map_err(|e| anyhow::anyhow!("opening Zenoh on {endpoint}: {e}"))?;
    let node = Node::new(0, "/", "evgest_loadgen").map_err(|e| anyhow::anyhow!("{e}"))?;
    let topic = node
        .topic(&args.ros_topic)
        .map_err(|e| anyhow::anyhow!("--ros-topic: {e}"))?;
    let publisher = session
        .declare_publisher(node.data_key(&topic, &EVENT_PACKET))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .wait()
        .map_err(|e| anyhow::anyhow!("declaring the publisher: {e}"))?;
    eprintln!(
        "evgest-acquire loadgen: {:.1} Mev/s of EVT 3.0 ({per} events, {} bytes a packet, one per {PACKET_US} µs) \
         on {endpoint} {}; waiting for a subscriber",
        args.rate / 1e6,
        bodies[0].len(),
        topic.as_str()
    );
    while !publisher
        .matching_status()
        .wait()
        .is_ok_and(|m| m.matching())
    {
        if shutdown.requested() {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(200));
    let start = Instant::now();
    let (mut sent, mut late_max) = (0u64, Duration::ZERO);
    let mut packet = EventPacket {
        header: Header {
            stamp: Time::default(),
            frame_id: "loadgen".into(),
        },
        height: sensor.height() as u32,
        width: sensor.width() as u32,
        encoding: "evt3".into(),
        ..EventPacket::default()
    };
    let total = (args.duration_s * 1e6 / PACKET_US as f64) as u64;
    for i in 0..total {
        if shutdown.requested() {
            break;
        }
        let due = start + Duration::from_micros(i * PACKET_US);
        match due.checked_duration_since(Instant::now()) {
            Some(wait) => std::thread::sleep(wait),
            None => late_max = late_max.max(due.elapsed()),
        }
        packet.seq = i;
        packet.header.stamp = Time::from_ns(evgest_wire::now_ns() as i64);
        packet.events.clear();
        packet
            .events
            .extend_from_slice(&bodies[i as usize % BODIES]);
        let high = 0x8000u16 | (i & 0xFFF) as u16;
        packet.events[..2].copy_from_slice(&high.to_le_bytes());
        publisher
            .put(packet.encode())
            .wait()
            .map_err(|e| anyhow::anyhow!("put: {e}"))?;
        sent += per as u64;
    }
    let secs = start.elapsed().as_secs_f64();
    eprintln!(
        "evgest-acquire loadgen: sent {sent} events in {secs:.2} s ({:.1} Mev/s); at most \
         {:.1} ms behind the schedule",
        sent as f64 / secs / 1e6,
        late_max.as_secs_f64() * 1e3
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bursty_has_the_same_mean_rate() {
        let mean: f64 = (0..2000)
            .map(|i| gain(Pattern::Bursty, i as f64 * 1e-4))
            .sum::<f64>()
            / 2000.0;
        assert!((mean - 1.0).abs() < 0.01, "{mean}");
        assert_eq!(gain(Pattern::Uniform, 3.3), 1.0);
    }
}
