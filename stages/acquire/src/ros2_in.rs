//! `evgest-acquire --format ros2`: a ROS 2 subscription (over rmw_zenoh, without ROS) to
//! an `event_camera_msgs/msg/EventPacket` topic, what libcaer_driver and metavision_driver
//! publish, decoded ([`evgest_formats::event_packet`]: `evt3`, `mono`, `libcaer`,
//! `libcaer_cmp`) and published as batches like every input.
//!
//! acquire joins the ROS 2 graph as the node `/evgest_acquire` with a subscription token,
//! so `ros2 topic info` counts it, and subscribes to the topic's data key with any type hash
//! (a publisher whose hash differs from the one computed here is still read, and said once).
//! The sensor is each packet's `width × height`; a new encoding, geometry or a `seq` that
//! goes back (a restarted driver) starts a new time epoch with a fresh decoder; a `seq` that
//! jumps ahead counts the packets lost (`drop_udp_lost`: messages lost on the way); a packet
//! that does not decode or has an encoding evgest does not read is dropped and counted
//! (`drop_malformed`), with the reason said once.

use crate::listen::{Acquire, Count, ListenArgs};
use anyhow::{Context, Result, bail};
use evgest_formats::event_packet::{Encoding, PacketDecoder};
use evgest_formats::sensor::Sensor;
use evgest_pipeline::ipc;
use evgest_pipeline::runtime::{Cycle, StageRuntime};
use evgest_ros2::messages::{EventPacket, MAX_EVENT_PACKET_BYTES};
use evgest_ros2::names::{self, Node, Qos};
use evgest_ros2::types::EVENT_PACKET;
use evgest_wire::now_ns;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// How long one wait for a sample lasts before the loop checks for a signal and its stats.
const RECV_TIMEOUT: Duration = Duration::from_millis(20);
/// Samples Zenoh queues for acquire; when full, Zenoh holds the connection (back-pressure
/// to the publisher) rather than drop. With messages of at most [`MAX_EVENT_PACKET_BYTES`]
/// (Zenoh drops larger ones while reassembling them), what a publisher can make acquire
/// hold is bounded: 16 queued + 1 being reassembled = 1.1 GiB at worst; a metavision_driver
/// packet is a few hundred kilobytes, the 150 M events/s load generator's 2.4 MB.
const QUEUE: usize = 16;
/// How long acquire waits between attempts to reach the Zenoh router.
const RETRY: Duration = Duration::from_millis(500);

/// The ROS 2 input's options.
#[derive(clap::Args, Clone, Debug)]
pub struct RosInArgs {
    /// `--format ros2`: the EventPacket topic (metavision_driver's and libcaer_driver's
    /// `~/events` under a node named `event_camera`).
    #[arg(long, default_value = "/event_camera/events", value_name = "TOPIC")]
    pub ros_topic: String,
    /// `--format ros2`: the ROS domain id (0-232) [default: $ROS_DOMAIN_ID, else 0].
    #[arg(long, value_name = "ID")]
    pub ros_domain_id: Option<u32>,
    /// `--format ros2`: the Zenoh router (or peer) to connect to, as a client: ROS 2's
    /// `rmw_zenohd` listens on tcp/127.0.0.1:7447. Repeatable.
    #[arg(
        long = "zenoh-connect",
        default_value = "tcp/127.0.0.1:7447",
        value_name = "ENDPOINT"
    )]
    pub zenoh_connect: Vec<String>,
}

/// The stream of one publisher, as far as it has come.
struct Stream {
    decoder: PacketDecoder,
    last_seq: u64,
    epoch: u32,
}

fn zenoh_error(e: zenoh::Error) -> anyhow::Error {
    anyhow::Error::from_boxed(e)
}

/// A Zenoh session's configuration as acquire and its load generator open one: `mode`
/// (`client`, `peer`), the endpoints under `endpoints_key` (`connect/endpoints`,
/// `listen/endpoints`), multicast scouting off (only the endpoints named are reached).
pub(crate) fn zenoh_config(
    mode: &str,
    endpoints_key: &str,
    endpoints: &[String],
) -> Result<zenoh::Config> {
    let mut config = zenoh::Config::default();
    for (key, value) in [
        ("mode", serde_json::to_string(mode)?),
        (endpoints_key, serde_json::to_string(endpoints)?),
        ("scouting/multicast/enabled", "false".to_string()),
    ] {
        config
            .insert_json5(key, &value)
            .map_err(zenoh_error)
            .with_context(|| format!("Zenoh config '{key}' = {value}"))?;
    }
    Ok(config)
}

pub fn run(args: ListenArgs) -> Result<()> {
    let ros = &args.ros;
    let domain = names::domain_id(
        ros.ros_domain_id,
        std::env::var("ROS_DOMAIN_ID").ok().as_deref(),
    )
    .map_err(anyhow::Error::msg)?;
    let node = Node::new(domain, "/", "evgest_acquire").map_err(|e| anyhow::anyhow!("{e}"))?;
    let topic = node
        .topic(&ros.ros_topic)
        .map_err(|e| anyhow::anyhow!("--ros-topic '{}': {e}", ros.ros_topic))?;
    let mut config = zenoh_config("client", "connect/endpoints", &ros.zenoh_connect)?;
    config
        .insert_json5(
            "transport/link/rx/max_message_size",
            &MAX_EVENT_PACKET_BYTES.to_string(),
        )
        .map_err(zenoh_error)
        .context("Zenoh config transport/link/rx/max_message_size")?;
    let mut rt = StageRuntime::open("evgest-acquire", &args.ipc)?;
    let names_ = rt.names().clone();
    let sender = ipc::events_sender(rt.node(), &names_)?;
    let mut acq = Acquire::new(&args, sender);
    rt.ready(&format!(
        "ros2 {} (event_camera_msgs/msg/EventPacket, domain {domain}) via {} → {}",
        topic.as_str(),
        ros.zenoh_connect.join(", "),
        names_.events()
    ));
    let Some(session) = wait_for_router(&config, &ros.zenoh_connect, &mut rt, &mut acq)? else {
        return Ok(());
    };
    eprintln!(
        "evgest-acquire: connected to Zenoh at {}",
        ros.zenoh_connect.join(", ")
    );
    let zid = session.zid().to_string();
    let hash = EVENT_PACKET.hash();
    let data_key = node.data_key(&topic, &EVENT_PACKET);
    let any_hash = data_key
        .strip_suffix(&hash)
        .map(|k| format!("{k}*"))
        .expect("a data key ends with its type hash");
    let subscriber = session
        .declare_subscriber(any_hash.clone())
        .with(zenoh::handlers::FifoChannel::new(QUEUE))
        .wait()
        .map_err(zenoh_error)
        .with_context(|| format!("subscribing to '{any_hash}'"))?;
    let liveliness = session.liveliness();
    let _tokens = [
        node.node_token(&zid),
        node.subscription_token(&zid, 1, &topic, &EVENT_PACKET, Qos::default()),
    ]
    .map(|key| liveliness.declare_token(key).wait());
    let mut reader = Reader::new(hash);
    while rt.running() {
        let sample = match subscriber.recv_timeout(RECV_TIMEOUT) {
            Ok(Some(s)) => s,
            Ok(None) => {
                rt.stats_if_due(&mut acq.stats, 0);
                continue;
            }
            Err(e) => bail!("the Zenoh subscription ended: {e}"),
        };
        let t0 = Instant::now();
        let recv_ns = now_ns();
        acq.stats.add(Count::Datagrams, 1);
        if let Some(epoch) = reader.read(&sample, &mut acq) {
            acq.publish_decoded(recv_ns, epoch);
        }
        let lag_us = t0.elapsed().as_micros() as i64;
        rt.end_cycle(&mut acq.stats, Cycle { backlog: 0, lag_us }, t0);
    }
    let summary = acq.summary("packets");
    rt.stop(Some(&mut acq.stats), &summary);
    Ok(())
}

/// Opens the Zenoh session; a client cannot open without its router, so this waits for it,
/// saying so once and keeping the stats going. `None`: the stage was stopped meanwhile.
fn wait_for_router(
    config: &zenoh::Config,
    connect: &[String],
    rt: &mut StageRuntime,
    acq: &mut Acquire,
) -> Result<Option<zenoh::Session>> {
    let mut waiting_said = false;
    loop {
        match zenoh::open(config.clone()).wait() {
            Ok(s) => return Ok(Some(s)),
            Err(e) if rt.running() => {
                if !std::mem::replace(&mut waiting_said, true) {
                    eprintln!(
                        "evgest-acquire: no Zenoh router at {} ({e}); trying again every {} ms \
                         (start rmw_zenohd or the camera driver's router, or pass \
                         --zenoh-connect)",
                        connect.join(", "),
                        RETRY.as_millis()
                    );
                }
                rt.stats_if_due(&mut acq.stats, 0);
                std::thread::sleep(RETRY);
            }
            Err(_) => {
                rt.stop(
                    Some(&mut acq.stats),
                    "stopped before a Zenoh router was found",
                );
                return Ok(None);
            }
        }
    }
}

/// Lines said once each (keyed by what they are about), so a stream of bad packets is
/// reported once and counted always.
#[derive(Default)]
struct SaidOnce(std::collections::BTreeSet<String>);

impl SaidOnce {
    fn say(&mut self, what: &str, line: String) {
        if self.0.insert(what.to_string()) {
            eprintln!("evgest-acquire: {line}");
        }
    }
}

/// The topic's packets as they arrive: the stream they continue (a new camera size,
/// encoding or sequence start begins a new epoch), and the buffer fragmented messages are
/// joined in.
struct Reader {
    /// The type hash of event_camera_msgs/msg/EventPacket as computed here.
    hash: String,
    stream: Option<Stream>,
    next_epoch: u32,
    /// A message Zenoh delivers in fragments is joined here, in a buffer kept from one
    /// message to the next (a fresh one a packet cost a page fault per 4 KiB of it).
    reassembled: Vec<u8>,
    said: SaidOnce,
}

impl Reader {
    fn new(hash: String) -> Reader {
        Reader {
            hash,
            stream: None,
            next_epoch: 0,
            reassembled: Vec::new(),
            said: SaidOnce::default(),
        }
    }

    /// Decodes one sample's events into `acq.events` and counts what it lost or dropped;
    /// the epoch of its stream, or `None` for a packet dropped as malformed.
    fn read(&mut self, sample: &zenoh::sample::Sample, acq: &mut Acquire) -> Option<u32> {
        if !sample.key_expr().as_str().ends_with(&self.hash) {
            self.said.say(
                "hash",
                format!(
                    "reading '{}', whose type hash is not the one computed here ({}): \
                 check that it is event_camera_msgs/msg/EventPacket",
                    sample.key_expr(),
                    self.hash
                ),
            );
        }
        let bytes = contiguous(sample.payload(), &mut self.reassembled);
        let (packet, packed) = match EventPacket::decode_borrowed(bytes) {
            Ok(p) => p,
            Err(e) => {
                acq.stats.add(Count::Malformed, 1);
                self.said.say(
                    "cdr",
                    format!("dropped an EventPacket that does not decode (drop_malformed): {e}"),
                );
                return None;
            }
        };
        let Some(encoding) = Encoding::from_name(&packet.encoding) else {
            acq.stats.add(Count::Malformed, 1);
            self.said.say(
                &format!("enc-{}", packet.encoding),
                format!(
                    "dropped packets of encoding '{}' (drop_malformed): evgest reads evt3, \
                 mono, libcaer and libcaer_cmp",
                    packet.encoding
                ),
            );
            return None;
        };
        let sensor = match u16::try_from(packet.width)
            .ok()
            .zip(u16::try_from(packet.height).ok())
            .map(|(w, h)| Sensor::of_size(w, h))
        {
            Some(Ok(s)) => s,
            _ => {
                acq.stats.add(Count::Malformed, 1);
                self.said.say(
                    "size",
                    format!(
                        "dropped packets of a {}×{} sensor (drop_malformed): not a size a \
                     sensor can have",
                        packet.width, packet.height
                    ),
                );
                return None;
            }
        };
        let fresh = match &self.stream {
            None => true,
            Some(s) if s.decoder.encoding() != encoding || s.decoder.sensor() != sensor => true,
            Some(s) if packet.seq <= s.last_seq => {
                acq.stats.add(Count::StreamRestarts, 1);
                true
            }
            Some(s) => {
                acq.stats.add(Count::Lost, packet.seq - s.last_seq - 1);
                false
            }
        };
        if fresh {
            self.said.say(
                &format!("stream-{encoding:?}-{sensor}"),
                format!(
                    "ROS 2 stream of a {}×{} camera, encoding {}",
                    sensor.width(),
                    sensor.height(),
                    encoding.name()
                ),
            );
            acq.sensor = sensor;
            self.stream = Some(Stream {
                decoder: PacketDecoder::new(encoding, sensor),
                last_seq: packet.seq,
                epoch: self.next_epoch,
            });
            self.next_epoch += 1;
        }
        let s = self.stream.as_mut().expect("set above");
        s.last_seq = packet.seq;
        let counts = s.decoder.decode(packet.time_base, packed, &mut acq.events);
        acq.stats.add(Count::Outside, counts.outside);
        acq.stats.add(Count::External, counts.other);
        acq.stats
            .add(Count::Malformed, (counts.partial_bytes > 0) as u64);
        acq.stats.add(Count::TimeOutliers, counts.no_state);
        Some(s.epoch)
    }
}

/// A message's bytes in one piece: the payload itself when Zenoh delivered it in one slice,
/// else its slices copied into `buf` (cleared first, its capacity kept).
fn contiguous<'a>(payload: &'a zenoh::bytes::ZBytes, buf: &'a mut Vec<u8>) -> &'a [u8] {
    let mut slices = payload.slices();
    match (slices.next(), slices.next()) {
        (None, _) => &[],
        (Some(only), None) => only,
        (Some(first), Some(second)) => {
            buf.clear();
            buf.extend_from_slice(first);
            buf.extend_from_slice(second);
            slices.for_each(|s| buf.extend_from_slice(s));
            buf
        }
    }
}
