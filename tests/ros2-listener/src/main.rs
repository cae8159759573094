//! A ROS 2 subscriber to evgest's topics, written only with hiroz (ZettaScaleLabs' pure-Rust
//! ROS 2 over Zenoh, by the rmw_zenoh authors): it finds the topics in the ROS graph that
//! hiroz builds from rmw_zenoh liveliness tokens, subscribes with hiroz's own data keys
//! (type names and type hashes included, so a wrong hash gets nothing), and prints each
//! message decoded by hiroz's CDR deserialiser, with hiroz's reading of the attachment.
//!
//! The message structs below are written from the ROS definitions (vision_msgs 4.1,
//! std_msgs, builtin_interfaces), and the type hashes are ROS's published values; no
//! evgest code is used.
//!
//! ```sh
//! evgest-ros2-listener --connect tcp/127.0.0.1:7447 --namespace /evgest/cell1 --count 10
//! ```
//! stdout: one JSON line `{"graph": ...}` once every topic is discovered, then one line per
//! message `{"topic", "attachment", "received_ns", "msg"}`. Exit 0 after `--count`
//! classifications, 2 when `--timeout-s` passes first.

use hiroz::context::ZContextBuilder;
use hiroz::entity::{EndpointKind, entity_get_endpoint};
use hiroz::msg::{SerdeCdrSerdes, ZDeserializer, ZMessage};
use hiroz::{Builder, MessageTypeInfo, TypeHash, WithTypeInfo};
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct ObjectHypothesis {
    pub class_id: String,
    pub score: f64,
}
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Classification {
    pub header: Header,
    pub results: Vec<ObjectHypothesis>,
}
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct RosString {
    pub data: String,
}

macro_rules! ros_type {
    ($t:ty, $name:literal, $hash:literal) => {
        impl MessageTypeInfo for $t {
            fn type_name() -> &'static str {
                $name
            }
            fn type_hash() -> TypeHash {
                TypeHash::from_rihs_string($hash).expect("a RIHS01 hash")
            }
        }
        impl WithTypeInfo for $t {}
        impl ZMessage for $t {
            type Serdes = SerdeCdrSerdes<$t>;
        }
    };
}
ros_type!(
    Classification,
    "vision_msgs::msg::dds_::Classification_",
    "RIHS01_f74db28d0eaef3afb78f48bf2161cd709a1383a0309d3454383b25be11345143"
);
ros_type!(
    RosString,
    "std_msgs::msg::dds_::String_",
    "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
);

struct Options {
    connect: Vec<String>,
    namespace: String,
    count: u64,
    timeout: Duration,
}

fn options() -> Result<Options, String> {
    let mut o = Options {
        connect: Vec::new(),
        namespace: "/evgest/cell1".into(),
        count: 10,
        timeout: Duration::from_secs(60),
    };
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().ok_or(format!("{a} needs a value"));
        match a.as_str() {
            "--connect" => o.connect.push(value()?),
            "--namespace" => o.namespace = value()?,
            "--count" => o.count = value()?.parse().map_err(|e| format!("--count: {e}"))?,
            "--timeout-s" => {
                o.timeout =
                    Duration::from_secs(value()?.parse().map_err(|e| format!("--timeout-s: {e}"))?)
            }
            other => return Err(format!("unknown option {other}")),
        }
    }
    if o.connect.is_empty() {
        o.connect.push("tcp/127.0.0.1:7447".into());
    }
    Ok(o)
}

fn now_ns() -> u128 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos()
}

/// One received sample as a JSON line.
fn line(topic: &str, sample: &zenoh::sample::Sample, msg: serde_json::Value) -> String {
    let attachment = sample
        .attachment()
        .and_then(|a| hiroz::attachment::Attachment::try_from(a).ok())
        .map(|a| {
            serde_json::json!({
                "sequence_number": a.sequence_number,
                "source_timestamp": a.source_timestamp,
                "gid": a.source_gid.iter().map(|b| format!("{b:02x}")).collect::<String>(),
            })
        });
    serde_json::json!({
        "topic": topic,
        "attachment": attachment,
        "received_ns": now_ns(),
        "msg": msg,
    })
    .to_string()
}

fn decode<T: ZMessage + Serialize>(bytes: &[u8]) -> serde_json::Value
where
    SerdeCdrSerdes<T>: for<'a> ZDeserializer<Input<'a> = &'a [u8], Output = T>,
{
    match SerdeCdrSerdes::<T>::deserialize(bytes) {
        Ok(m) => serde_json::to_value(m).unwrap(),
        Err(e) => serde_json::json!({ "decode_error": e.to_string() }),
    }
}

#[tokio::main]
async fn main() {
    let o = match options() {
        Ok(o) => o,
        Err(e) => {
            eprintln!("evgest-ros2-listener: {e}");
            std::process::exit(1);
        }
    };
    let deadline = Instant::now() + o.timeout;
    let ctx = ZContextBuilder::default()
        .with_mode("peer")
        .with_connect_endpoints(o.connect.iter().map(String::as_str))
        .build()
        .expect("a hiroz context");
    let node = ctx
        .create_node("evgest_listener")
        .build()
        .expect("a hiroz node");
    let topics = ["classification", "action", "next", "status"]
        .map(|t| format!("{}/{t}", o.namespace.trim_end_matches('/')));
    // The graph, as `ros2 topic list -t` would show it, once every topic is there.
    loop {
        let listed = ctx.graph().get_topic_names_and_types();
        if topics.iter().all(|t| listed.iter().any(|(n, _)| n == t)) {
            let publishers: Vec<_> = topics
                .iter()
                .flat_map(|t| {
                    ctx.graph()
                        .get_entities_by_topic(EndpointKind::Publisher, t)
                })
                .filter_map(|e| {
                    entity_get_endpoint(&e).map(|ep| {
                        serde_json::json!({
                            "topic": ep.topic,
                            "type": ep.type_info.as_ref().map(|t| t.name.clone()),
                            "hash": ep.type_info.as_ref().map(|t| t.hash.to_rihs_string()),
                            "node": ep.node.as_ref().map(|n| format!("{}/{}", n.namespace, n.name)),
                            "qos": format!("{:?}", ep.qos),
                        })
                    })
                })
                .collect();
            let nodes = ctx.graph().get_node_names();
            println!(
                "{}",
                serde_json::json!({"graph": {"topics": listed, "nodes": nodes, "publishers": publishers}})
            );
            break;
        }
        if Instant::now() > deadline {
            eprintln!("evgest-ros2-listener: timed out; the graph lists {listed:?}");
            std::process::exit(2);
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let classification = node
        .create_sub::<Classification>(&topics[0])
        .build()
        .expect("a subscriber");
    let strings: Vec<_> = topics[1..]
        .iter()
        .map(|t| {
            node.create_sub::<RosString>(t)
                .build()
                .expect("a subscriber")
        })
        .collect();
    eprintln!("evgest-ros2-listener: ready ({})", topics.join(", "));
    let mut seen = 0u64;
    while seen < o.count {
        let left = deadline.saturating_duration_since(Instant::now());
        tokio::select! {
            s = classification.async_recv_serialized() => {
                let s = s.expect("a sample");
                let bytes = s.payload().to_bytes();
                println!("{}", line(&topics[0], &s, decode::<Classification>(&bytes)));
                seen += 1;
            }
            s = strings[0].async_recv_serialized() => {
                let s = s.expect("a sample");
                println!("{}", line(&topics[1], &s, decode::<RosString>(&s.payload().to_bytes())));
            }
            s = strings[1].async_recv_serialized() => {
                let s = s.expect("a sample");
                println!("{}", line(&topics[2], &s, decode::<RosString>(&s.payload().to_bytes())));
            }
            s = strings[2].async_recv_serialized() => {
                let s = s.expect("a sample");
                println!("{}", line(&topics[3], &s, decode::<RosString>(&s.payload().to_bytes())));
            }
            _ = tokio::time::sleep(left) => {
                eprintln!("evgest-ros2-listener: timed out after {seen} classifications");
                std::process::exit(2);
            }
        }
    }
}
