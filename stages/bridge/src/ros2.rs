//! The bridge's ROS 2 side (`--ros2`): the same samples as typed ROS 2 topics, published the
//! way rmw_zenoh (ROS 2 Jazzy) publishes, on the bridge's Zenoh session, so a ROS 2 node
//! with `RMW_IMPLEMENTATION=rmw_zenoh_cpp` on the same router or peers lists them with
//! `ros2 topic list` and reads them with `ros2 topic echo`, with no code of ours beside it.
//!
//! Topics, under `--ros-namespace` (default `/<key prefix>/<cell>`, every character ROS
//! refuses as `_`): `classification` as `vision_msgs/msg/Classification` (one hypothesis per
//! class, in the model's order; `header.stamp` is the window's end, its sensor time mapped
//! to the wall clock by the framer, `header.frame_id` is `--ros-frame-id`), and `action`, `next`, `status` as
//! `std_msgs/msg/String` whose `data` is the same JSON as on the Zenoh keys (there are no
//! standard ROS types for a validated action or a plan position). Each sample carries
//! rmw_zenoh's attachment; the node and each publisher declare their liveliness tokens.
//! With `--ros2-events`, the camera's events go out on `events` as
//! `event_camera_msgs/msg/EventPacket` (evt3 by default, or mono), one packet per event
//! batch, at low priority so they never hold up a classification.
//! Puts never wait (congestion control drop): a slow or vanished ROS subscriber costs only
//! its own samples, counted as `drop_ros2_put` when Zenoh refuses one.

use crate::session::zenoh_error;
use anyhow::{Context, Result};
use evgest_formats::event_packet::{Encoding, PacketEncoder};
use evgest_ros2::attachment::{Attachment, gid};
use evgest_ros2::messages::{self, EventPacket, Header, ObjectHypothesis, StringMsg, Time};
use evgest_ros2::names::{self, Node, Qos};
use evgest_ros2::types::{CLASSIFICATION, EVENT_PACKET, MessageType, STRING};
use evgest_wire::{BatchHeader, Classification, Event, RobotKind};
use zenoh::Wait;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};

#[derive(clap::Args, Clone, Debug)]
pub struct RosArgs {
    /// Also publish typed ROS 2 topics (rmw_zenoh, ROS 2 Jazzy and later) on the Zenoh session.
    #[arg(long)]
    pub ros2: bool,
    /// The ROS namespace of the topics [default: /<key prefix>/<cell>].
    #[arg(long, value_name = "NS", requires = "ros2")]
    pub ros_namespace: Option<String>,
    /// The ROS node name the topics belong to (`ros2 node list`).
    #[arg(
        long,
        default_value = "evgest_bridge",
        value_name = "NAME",
        requires = "ros2"
    )]
    pub ros_node_name: String,
    /// The ROS domain id (0-232) [default: $ROS_DOMAIN_ID, else 0].
    #[arg(long, value_name = "ID", requires = "ros2")]
    pub ros_domain_id: Option<u32>,
    /// Also publish the camera's events on `events` as `event_camera_msgs/msg/EventPacket`
    /// (what libcaer_driver and metavision_driver publish), for `ros2 bag record` and
    /// event_camera_renderer: any camera evgest reads, jAER and DV ones too.
    #[arg(long, requires = "ros2")]
    pub ros2_events: bool,
    /// The encoding of those packets: evt3 (Prophesee's words, metavision_driver's) or mono.
    #[arg(long, value_enum, default_value_t = EventsEncoding::Evt3, requires = "ros2_events")]
    pub ros_events_encoding: EventsEncoding,
    /// `header.frame_id` of the classifications.
    #[arg(
        long,
        default_value = "event_camera",
        value_name = "FRAME",
        requires = "ros2"
    )]
    pub ros_frame_id: String,
}

/// The encodings the bridge writes event packets in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EventsEncoding {
    Evt3,
    Mono,
}

impl EventsEncoding {
    fn encoding(self) -> Encoding {
        match self {
            EventsEncoding::Evt3 => Encoding::Evt3,
            EventsEncoding::Mono => Encoding::Mono,
        }
    }
}

/// The camera's events as packets on `events`.
struct EventsOut<'s> {
    publisher: RosPublisher<'s>,
    encoding: Encoding,
    encoder: PacketEncoder,
    /// The stream and epoch the encoder's state belongs to.
    stream: Option<(u64, u32)>,
    seq: u64,
    payload: Vec<u8>,
}

/// The namespace the flags give: `--ros-namespace`, or one made from the Zenoh keys.
pub fn namespace(args: &RosArgs, key_prefix: &str, cell: &str) -> String {
    match &args.ros_namespace {
        Some(ns) => ns.clone(),
        None => key_prefix
            .split('/')
            .chain([cell])
            .map(|p| format!("/{}", names::sanitize(p)))
            .collect(),
    }
}

/// The domain: `--ros-domain-id`, else `ROS_DOMAIN_ID` (see [`names::domain_id`]).
pub fn domain_id(flag: Option<u32>, env: Option<&str>) -> Result<u32> {
    names::domain_id(flag, env).map_err(anyhow::Error::msg)
}

pub fn node(args: &RosArgs, key_prefix: &str, cell: &str) -> Result<Node> {
    let env = std::env::var("ROS_DOMAIN_ID").ok();
    let domain = domain_id(args.ros_domain_id, env.as_deref())?;
    let ns = namespace(args, key_prefix, cell);
    Node::new(domain, &ns, &args.ros_node_name).with_context(|| {
        format!(
            "the ROS 2 node (--ros-namespace '{ns}', --ros-node-name '{}'); ROS names are \
             letters, digits and '_' between '/', e.g. --ros-namespace /evgest/cell1",
            args.ros_node_name
        )
    })
}

/// One ROS 2 publisher: its data key, token, GID and sequence.
struct RosPublisher<'s> {
    publisher: Publisher<'s>,
    gid: [u8; 16],
    seq: i64,
    /// Some subscriber matched at the last look.
    matched: bool,
    _token: LivelinessToken,
}

impl RosPublisher<'_> {
    /// Looks whether any subscriber matches now; true when the last one just went away.
    fn lost_subscribers(&mut self) -> bool {
        let now = self
            .publisher
            .matching_status()
            .wait()
            .is_ok_and(|m| m.matching());
        let lost = self.matched && !now;
        self.matched = now;
        lost
    }

    /// Puts one encoded message with its attachment; false when Zenoh refused it.
    fn put(&mut self, bytes: Vec<u8>, now_ns: u64) -> bool {
        self.seq += 1;
        let attachment = Attachment {
            sequence_number: self.seq,
            source_timestamp_ns: now_ns as i64,
            gid: self.gid,
        };
        self.publisher
            .put(bytes)
            .attachment(attachment.to_bytes().to_vec())
            .wait()
            .is_ok()
    }
}

/// The node's token and its four publishers, alive as long as this value.
pub struct Ros<'s> {
    node: Node,
    frame_id: String,
    classification: RosPublisher<'s>,
    action: RosPublisher<'s>,
    next: RosPublisher<'s>,
    status: RosPublisher<'s>,
    events: Option<EventsOut<'s>>,
    _node_token: LivelinessToken,
}

impl<'s> Ros<'s> {
    pub fn declare(
        session: &'s zenoh::Session,
        node: Node,
        frame_id: &str,
        events: Option<EventsEncoding>,
    ) -> Result<Ros<'s>> {
        let zid = session.zid().to_string();
        let token = |key: String| -> Result<LivelinessToken> {
            session
                .liveliness()
                .declare_token(key.clone())
                .wait()
                .map_err(zenoh_error)
                .with_context(|| format!("declaring the ROS 2 liveliness token '{key}'"))
        };
        let node_token = token(node.node_token(&zid))?;
        let mut entity = 0;
        let mut publisher = |name: &str, ty: &MessageType, priority: Priority| {
            entity += 1;
            let topic = node.topic(name)?;
            let key = node.data_key(&topic, ty);
            let liveliness = node.publisher_token(&zid, entity, &topic, ty, Qos::default());
            let publisher = session
                .declare_publisher(key.clone())
                .congestion_control(CongestionControl::Drop)
                .priority(priority)
                .express(true)
                .wait()
                .map_err(zenoh_error)
                .with_context(|| format!("declaring the ROS 2 publisher on '{key}'"))?;
            Ok::<_, anyhow::Error>(RosPublisher {
                publisher,
                gid: gid(&liveliness),
                seq: 0,
                matched: false,
                _token: token(liveliness)?,
            })
        };
        let classification = publisher("classification", &CLASSIFICATION, Priority::Data)?;
        let action = publisher("action", &STRING, Priority::InteractiveHigh)?;
        let next = publisher("next", &STRING, Priority::InteractiveHigh)?;
        let status = publisher("status", &STRING, Priority::DataLow)?;
        let events = match events {
            Some(e) => Some(EventsOut {
                publisher: publisher("events", &EVENT_PACKET, Priority::DataLow)?,
                encoding: e.encoding(),
                encoder: PacketEncoder::default(),
                stream: None,
                seq: 0,
                payload: Vec::new(),
            }),
            None => None,
        };
        Ok(Ros {
            classification,
            action,
            next,
            status,
            events,
            frame_id: frame_id.to_string(),
            node,
            _node_token: node_token,
        })
    }

    /// The topics and types, for the ready line.
    pub fn describe(&self) -> String {
        format!(
            "ROS 2 domain {} node {}/{}: classification (vision_msgs/msg/Classification), \
             action, next, status (std_msgs/msg/String){}",
            self.node.domain_id,
            self.node.namespace.trim_end_matches('/'),
            self.node.name,
            self.events.as_ref().map_or(String::new(), |e| format!(
                ", events (event_camera_msgs/msg/EventPacket, {})",
                e.encoding.name()
            ))
        )
    }

    /// Publishes one event batch as an EventPacket; false when it could not be put. A new
    /// stream or epoch starts the encoder's state anew (evt3's time words).
    pub fn events(&mut self, h: &BatchHeader, events: &[Event], now_ns: u64) -> bool {
        let Some(out) = self.events.as_mut() else {
            return true;
        };
        if out.stream != Some((h.stream_id, h.epoch)) {
            out.encoder = PacketEncoder::default();
            out.stream = Some((h.stream_id, h.epoch));
        }
        out.payload.clear();
        let time_base = out.encoder.encode(out.encoding, events, &mut out.payload);
        let packet = EventPacket {
            header: Header {
                stamp: Time::from_ns(h.recv_ns as i64),
                frame_id: self.frame_id.clone(),
            },
            height: h.sensor_height as u32,
            width: h.sensor_width as u32,
            seq: out.seq,
            time_base,
            encoding: out.encoding.name().into(),
            is_bigendian: false,
            events: std::mem::take(&mut out.payload),
        };
        out.seq += 1;
        let bytes = packet.encode();
        out.payload = packet.events;
        out.publisher.put(bytes, now_ns)
    }

    /// How many topics lost their last subscriber since the last call (a ROS controller
    /// that disconnected or died); the bridge looks once per status interval.
    pub fn lost_subscribers(&mut self) -> u64 {
        [
            Some(&mut self.classification),
            Some(&mut self.action),
            Some(&mut self.next),
            Some(&mut self.status),
            self.events.as_mut().map(|e| &mut e.publisher),
        ]
        .into_iter()
        .flatten()
        .map(|p| p.lost_subscribers() as u64)
        .sum()
    }

    /// Publishes a raw classification; false when it could not be put.
    pub fn classification(&mut self, c: &Classification, now_ns: u64) -> bool {
        match messages::encode(&classification(c, &self.frame_id)) {
            Ok(bytes) => self.classification.put(bytes, now_ns),
            Err(_) => false,
        }
    }

    /// Publishes one derived JSON payload as `std_msgs/msg/String` on the topic of its
    /// kind; false when it could not be put.
    pub fn json(&mut self, kind: RobotKind, json: &[u8], now_ns: u64) -> bool {
        let msg = StringMsg {
            data: String::from_utf8_lossy(json).into_owned(),
        };
        let Ok(bytes) = messages::encode(&msg) else {
            return false;
        };
        let publisher = match kind {
            RobotKind::ACTION => &mut self.action,
            RobotKind::NEXT => &mut self.next,
            _ => &mut self.status,
        };
        publisher.put(bytes, now_ns)
    }
}

/// The ROS message of a classification: every class's probability, in the model's order,
/// stamped with the window's end (sensor time, mapped to the wall clock by the framer).
pub fn classification(c: &Classification, frame_id: &str) -> messages::Classification {
    let names = &c.class_names;
    let window_end_ns = c
        .produced_ns
        .saturating_sub(c.latency_us.saturating_mul(1000));
    messages::Classification {
        header: Header {
            stamp: Time::from_ns(window_end_ns as i64),
            frame_id: frame_id.to_string(),
        },
        results: c
            .probabilities()
            .iter()
            .zip(names.iter())
            .map(|(p, n)| ObjectHypothesis {
                class_id: n.as_str().to_string(),
                score: *p as f64,
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use evgest_robot::payload::fixture::classification as sample;

    fn args(ns: Option<&str>, domain: u32) -> RosArgs {
        RosArgs {
            ros2: true,
            ros_namespace: ns.map(str::to_string),
            ros_node_name: "evgest_bridge".into(),
            ros_domain_id: Some(domain),
            ros2_events: false,
            ros_events_encoding: EventsEncoding::Evt3,
            ros_frame_id: "event_camera".into(),
        }
    }

    #[test]
    fn the_namespace_comes_from_the_keys_unless_given() {
        assert_eq!(
            namespace(&args(None, 0), "evgest", "cell1"),
            "/evgest/cell1"
        );
        assert_eq!(
            namespace(&args(None, 0), "site-a/evgest", "line-2.cell3"),
            "/site_a/evgest/line_2_cell3"
        );
        assert_eq!(
            namespace(&args(Some("/robots/r1"), 0), "evgest", "c"),
            "/robots/r1"
        );
        let e = node(&args(Some("robots"), 0), "evgest", "c").unwrap_err();
        assert!(format!("{e:#}").contains("starts with '/'"), "{e:#}");
        let e = node(&args(None, 233), "evgest", "c").unwrap_err();
        assert!(e.to_string().contains("0 to 232"), "{e}");
    }

    #[test]
    fn the_domain_comes_from_the_flag_then_ros_domain_id() {
        assert_eq!(domain_id(Some(7), Some("3")).unwrap(), 7);
        assert_eq!(domain_id(None, Some("3")).unwrap(), 3);
        assert_eq!(domain_id(None, Some("")).unwrap(), 0);
        assert_eq!(domain_id(None, None).unwrap(), 0);
        let e = domain_id(None, Some("lab")).unwrap_err().to_string();
        assert!(
            e.contains("ROS_DOMAIN_ID='lab'") && e.contains("--ros-domain-id"),
            "{e}"
        );
        assert!(domain_id(None, Some("500")).is_err());
    }

    #[test]
    fn a_classification_has_one_hypothesis_per_class_in_the_models_order() {
        let c = sample(3, 2, 0.7);
        let m = classification(&c, "cam");
        let ids: Vec<_> = m.results.iter().map(|r| r.class_id.as_str()).collect();
        assert_eq!(ids, ["idle", "pick", "place", "screw"]);
        assert!((m.results[2].score - 0.7).abs() < 1e-6);
        let end = c.produced_ns - c.latency_us * 1000;
        assert_eq!(m.header.stamp, Time::from_ns(end as i64));
        assert_eq!(m.header.frame_id, "cam");
    }
}
