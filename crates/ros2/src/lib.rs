//! ROS 2 over Zenoh, spoken the way `rmw_zenoh_cpp` speaks it, without a ROS installation:
//! what a publisher must declare and send so that ROS 2 nodes (`ros2 topic list`,
//! `ros2 topic echo`) see and read it. The format is the one of rmw_zenoh for ROS 2
//! **Jazzy** (0.2.4 and later; also Kilted and Rolling), which has type hashes in key
//! expressions and the 33-byte attachment.
//!
//! How the parts connect: [`names`] checks ROS names and builds the data key expression
//! and the liveliness tokens of a node and its publishers, with the [`names::Qos`] string;
//! [`types`] describes each message type and computes its `RIHS01_` type hash (REP 2011)
//! from that description; [`messages`] holds the message structs and encodes them as CDR
//! with the encapsulation header; [`attachment`] is the per-sample attachment (sequence
//! number, source time, publisher GID). This crate only makes strings and bytes; the
//! bridge opens the Zenoh session and puts them.
//!
//! ```
//! use evgest_ros2::messages::{Classification, Header, ObjectHypothesis, Time, encode};
//! use evgest_ros2::names::{Node, Qos};
//! use evgest_ros2::types::CLASSIFICATION;
//!
//! let node = Node::new(0, "/evgest/cell1", "evgest_bridge").unwrap();
//! let topic = node.topic("classification").unwrap();
//! assert_eq!(topic.as_str(), "/evgest/cell1/classification");
//! let key = node.data_key(&topic, &CLASSIFICATION);
//! assert!(key.starts_with("0/evgest/cell1/classification/vision_msgs::msg::dds_::Classification_/RIHS01_"));
//! let token = node.publisher_token("0123abcd", 1, &topic, &CLASSIFICATION, Qos::default());
//! assert!(token.starts_with("@ros2_lv/0/0123abcd/0/1/MP/%/%evgest%cell1/evgest_bridge/"));
//! let bytes = encode(&Classification {
//!     header: Header { stamp: Time { sec: 1, nanosec: 2 }, frame_id: "cam".into() },
//!     results: vec![ObjectHypothesis { class_id: "cat".into(), score: 0.5 }],
//! })
//! .unwrap();
//! assert_eq!(&bytes[..4], &[0, 1, 0, 0]); // CDR, little-endian
//! assert_eq!(bytes.len(), 44);
//! ```

#![deny(missing_docs)]

pub mod attachment;
pub mod messages;
pub mod names;
pub mod types;
