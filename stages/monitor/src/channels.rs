//! The pipeline as Foxglove channels, logged to an MCAP file (`--record FILE.mcap`) and
//! served live over the Foxglove WebSocket protocol (`--foxglove ADDR`), the same channels
//! in both:
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/evgest/tbr` | `foxglove.RawImage` (protobuf), `mono8` | the grey TBR image, sensor size |
//! | `/evgest/frame` | `foxglove.RawImage`, `rgb8`/`bgr8` | the 64×64 Jet frame the model sees |
//! | `/evgest/classification` | `evgest-classification/1` (JSON) | every classification, probabilities by class |
//! | `/evgest/action`, `/evgest/next`, `/evgest/status` | `evgest-<kind>/1` (JSON) | what the bridges told robots |
//! | `/evgest/stats/<stage>` | `evgest-stats` (JSON) | each stage's stats samples (lag, rates, counters) |
//! | `/evgest/events` | `event_camera_msgs/msg/EventPacket` (ros2msg, CDR), `mono` | every event batch (recording with `--record-events` only) |
//!
//! Times: a message's log time is the wall clock (UNIX ns) when its stage produced it; the
//! images' `timestamp` and the JSON's `window`/`t_us` fields are sensor time.
//!
//! The two outputs have separate Foxglove contexts, so a recording that fails (a full disk)
//! stops alone, counted, while the live view goes on, and a slow viewer costs only its own
//! messages (the server keeps a bounded queue per client and drops the oldest).

use evgest_formats::event_packet::{Encoding, PacketEncoder};
use evgest_pipeline::report::stats_json;
use evgest_robot::payload::{ClassificationMsg, schema_file};
use evgest_ros2::messages::{EventPacket, Header, Time};
use evgest_ros2::types::EVENT_PACKET;
use evgest_wire::{BatchHeader, Classification, Event, Frame, RobotHeader, StageStats};
use foxglove::messages::{RawImage, Timestamp};
use foxglove::{Channel, Context, PartialMetadata, RawChannel, Schema};
use std::collections::HashMap;
use std::sync::Arc;

/// The JSON Schema of the stats channels (the fields a plot reads; open to the rest).
const STATS_SCHEMA: &str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"evgest-stats","type":"object","properties":{"stage":{"type":"string"},"instance":{"type":"string"},"lag_us":{"type":"integer"},"backlog":{"type":"integer"},"rate_in":{"type":"number"},"rate_out":{"type":"number"},"drops":{"type":"integer"},"counters":{"type":"object"},"timings":{"type":"object"}}}"#;

/// One context's channels.
pub struct Channels {
    ctx: Arc<Context>,
    tbr: Channel<RawImage>,
    frame: Channel<RawImage>,
    classification: Arc<RawChannel>,
    robot: HashMap<&'static str, Arc<RawChannel>>,
    stats: HashMap<&'static str, Arc<RawChannel>>,
    events: Option<Arc<RawChannel>>,
}

fn json_channel(
    ctx: &Arc<Context>,
    topic: &str,
    name: &str,
    schema: &'static str,
) -> Arc<RawChannel> {
    ctx.channel_builder(topic)
        .message_encoding("json")
        .schema(Schema::new(name, "jsonschema", schema.as_bytes()))
        .build_raw()
        .expect("a JSON channel with a schema is always valid")
}

fn meta(ns: u64) -> PartialMetadata {
    PartialMetadata { log_time: Some(ns) }
}

/// Sensor µs as a Foxglove timestamp (times before 0 as 0).
fn sensor_time(us: i64) -> Timestamp {
    let us = us.max(0) as u64;
    Timestamp::new((us / 1_000_000) as u32, ((us % 1_000_000) * 1000) as u32)
}

impl Channels {
    pub fn new(ctx: Arc<Context>) -> Channels {
        let robot = ["action", "next", "status"]
            .into_iter()
            .map(|kind| {
                let schema = schema_file(kind).expect("a payload kind");
                let c = json_channel(
                    &ctx,
                    &format!("/evgest/{kind}"),
                    &format!("evgest-{kind}"),
                    schema,
                );
                (kind, c)
            })
            .collect();
        Channels {
            tbr: ctx.channel_builder("/evgest/tbr").build(),
            frame: ctx.channel_builder("/evgest/frame").build(),
            classification: json_channel(
                &ctx,
                "/evgest/classification",
                "evgest-classification",
                schema_file("classification").expect("a payload kind"),
            ),
            robot,
            stats: HashMap::new(),
            events: None,
            ctx,
        }
    }

    /// Adds the event channel (a recording's option: events are too many for a live view).
    pub fn with_events(mut self) -> Channels {
        let definition = EVENT_PACKET.ros2msg_definition();
        let channel = self
            .ctx
            .channel_builder(evgest_formats::mcap_events::EVENTS_TOPIC)
            .message_encoding("cdr")
            .schema(Schema::new(
                EVENT_PACKET.name,
                "ros2msg",
                definition.into_bytes(),
            ))
            .build_raw()
            .expect("a CDR channel with a schema is always valid");
        self.events = Some(channel);
        self
    }

    /// Logs one message on its channel (an event batch only where events are recorded).
    pub fn log(&mut self, m: &Message) {
        match m {
            Message::Tbr(image, at) => self.tbr.log_with_meta(image, meta(*at)),
            Message::Frame(image, at) => self.frame.log_with_meta(image, meta(*at)),
            Message::Classification(json, at) => self.classification.log_with_meta(json, meta(*at)),
            Message::Robot(header, json) => {
                if let Some(c) = self.robot.get(header.kind.name()) {
                    c.log_with_meta(json, meta(header.published_ns));
                }
            }
            Message::Stats(stage, json, at) => {
                let ctx = &self.ctx;
                let channel = self.stats.entry(stage).or_insert_with(|| {
                    json_channel(
                        ctx,
                        &format!("/evgest/stats/{stage}"),
                        "evgest-stats",
                        STATS_SCHEMA,
                    )
                });
                channel.log_with_meta(json, meta(*at));
            }
            Message::Events(cdr, at) => {
                if let Some(c) = &self.events {
                    c.log_with_meta(cdr, meta(*at));
                }
            }
        }
    }
}

/// One message for the channels, made once however many sinks log it; each carries its
/// log time (wall clock, UNIX ns).
pub enum Message<'a> {
    Tbr(RawImage, u64),
    Frame(RawImage, u64),
    Classification(Vec<u8>, u64),
    /// A bridge's JSON as it went out (its header has the kind and the time).
    Robot(&'a RobotHeader, &'a [u8]),
    Stats(&'static str, Vec<u8>, u64),
    /// An `event_camera_msgs/msg/EventPacket`, CDR-encoded.
    Events(Vec<u8>, u64),
}

/// The grey TBR image at sensor size (`mono8`); none when the frame has no TBR image.
pub fn tbr_image(f: &Frame) -> Option<Message<'static>> {
    let h = &f.header;
    (h.tbr_width > 0 && h.tbr_height > 0).then(|| {
        let image = RawImage {
            timestamp: Some(sensor_time(h.t_end)),
            frame_id: "event_camera".into(),
            width: h.tbr_width as u32,
            height: h.tbr_height as u32,
            encoding: "mono8".into(),
            step: h.tbr_width as u32,
            data: f.tbr_pixels().to_vec().into(),
        };
        Message::Tbr(image, h.produced_ns)
    })
}

/// The 64×64 Jet frame the model sees, in the framer's channel order.
pub fn model_image(f: &Frame) -> Message<'static> {
    let h = &f.header;
    let side = evgest_wire::FRAME_SIDE as u32;
    let rgb: Vec<u8> = f
        .values
        .iter()
        .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
        .collect();
    let image = RawImage {
        timestamp: Some(sensor_time(h.t_end)),
        frame_id: "model_input".into(),
        width: side,
        height: side,
        encoding: if h.channel_order == 1 { "bgr8" } else { "rgb8" }.into(),
        step: side * 3,
        data: rgb.into(),
    };
    Message::Frame(image, h.produced_ns)
}

/// A classification as the robots' JSON (`evgest-classification/1`); `cell` names the
/// pipeline.
pub fn classification(cell: &str, c: &Classification) -> Option<Message<'static>> {
    let msg = ClassificationMsg::new(cell, c, c.produced_ns);
    let json = serde_json::to_vec(&msg).ok()?;
    Some(Message::Classification(json, c.produced_ns))
}

/// A stage's stats sample as JSON.
pub fn stats(s: &StageStats) -> Message<'static> {
    let json = stats_json(s).to_string().into_bytes();
    Message::Stats(s.stage.name(), json, s.produced_ns)
}

/// One event batch as an `event_camera_msgs/msg/EventPacket` in the `mono` encoding (each
/// packet stands alone: its `time_base` is its first event's sensor time in ns, so a cut
/// of the file still decodes), `seq` the batch's number, the arrival (wall clock) in the
/// header.
pub fn events(h: &BatchHeader, events: &[Event]) -> Option<Message<'static>> {
    let mut payload = Vec::new();
    let time_base = PacketEncoder::default().encode(Encoding::Mono, events, &mut payload);
    let packet = EventPacket {
        header: Header {
            stamp: Time::from_ns(h.recv_ns as i64),
            frame_id: "event_camera".into(),
        },
        height: h.sensor_height as u32,
        width: h.sensor_width as u32,
        seq: h.batch_seq,
        time_base,
        encoding: Encoding::Mono.name().into(),
        is_bigendian: false,
        events: payload,
    };
    Some(Message::Events(packet.encode(), h.recv_ns))
}
