//! The message types evgest publishes, described field by field, and their type hashes.
//!
//! rmw_zenoh (Jazzy and later) puts the type's hash in every data key expression and
//! liveliness token, and a subscriber only matches a publisher whose hash equals its own,
//! so the hash must be exactly what ROS computes: REP 2011's `RIHS01_` + the SHA-256 of the
//! type description as `rosidl_generator_type_description` writes it (Python's
//! `json.dumps` with `", "` and `": "` separators, keys in a fixed order, default values
//! left out), with every type it refers to, sorted by name. The tests check the hashes
//! against the values ROS's own generator gives.

use sha2::Digest;

/// A field's type (the subset of ROS IDL these messages use).
#[derive(Clone, Copy, Debug)]
pub enum FieldType {
    /// `bool`: one byte in CDR, 0 or 1.
    Bool,
    /// `uint16`: an unsigned 16-bit integer.
    Uint16,
    /// `int32`: a signed 32-bit integer.
    Int32,
    /// `uint32`: an unsigned 32-bit integer.
    Uint32,
    /// `uint64`: an unsigned 64-bit integer.
    Uint64,
    /// `float64`: an IEEE 754 double.
    Float64,
    /// `string`: UTF-8 text of any length.
    String,
    /// One message of a nested type.
    Nested(&'static MessageType),
    /// An unbounded sequence of a nested type (`Type[]`).
    NestedSequence(&'static MessageType),
    /// `uint8[]`: packed bytes.
    Uint8Sequence,
}

impl FieldType {
    /// rosidl's `FieldType` id.
    fn type_id(self) -> u32 {
        match self {
            FieldType::Bool => 15,
            FieldType::Uint16 => 5,
            FieldType::Int32 => 6,
            FieldType::Uint32 => 7,
            FieldType::Uint64 => 9,
            FieldType::Float64 => 11,
            FieldType::String => 17,
            FieldType::Nested(_) => 1,
            FieldType::NestedSequence(_) => 1 + 144,
            FieldType::Uint8Sequence => 3 + 144,
        }
    }

    fn nested(self) -> Option<&'static MessageType> {
        match self {
            FieldType::Nested(t) | FieldType::NestedSequence(t) => Some(t),
            _ => None,
        }
    }
}

/// One field of a message type.
#[derive(Clone, Copy, Debug)]
pub struct Field {
    /// The field's name, as in the `.msg` file.
    pub name: &'static str,
    /// The field's type.
    pub ty: FieldType,
}

/// A ROS 2 message type: `package/msg/Name` and its fields in declaration order.
#[derive(Debug)]
pub struct MessageType {
    /// The full type name, `package/msg/Name`.
    pub name: &'static str,
    /// The fields, in declaration order (the order of the CDR encoding too).
    pub fields: &'static [Field],
}

impl MessageType {
    /// The DDS-style name rmw_zenoh uses in keys: `vision_msgs::msg::dds_::Classification_`.
    pub fn dds_name(&self) -> String {
        let (package_and_kind, short) = self.name.rsplit_once('/').expect("pkg/msg/Name");
        format!("{}::dds_::{short}_", package_and_kind.replace('/', "::"))
    }

    /// The type hash, `RIHS01_` and 64 lowercase hex digits.
    pub fn hash(&self) -> String {
        let digest = sha2::Sha256::digest(self.description_json().as_bytes());
        let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
        format!("RIHS01_{hex}")
    }

    /// Every type this one refers to, directly or not, sorted by name, each once.
    pub fn referenced(&self) -> Vec<&'static MessageType> {
        let mut out: Vec<&'static MessageType> = Vec::new();
        let mut todo: Vec<&'static MessageType> =
            self.fields.iter().filter_map(|f| f.ty.nested()).collect();
        while let Some(t) = todo.pop() {
            if out.iter().any(|o| o.name == t.name) {
                continue;
            }
            out.push(t);
            todo.extend(t.fields.iter().filter_map(|f| f.ty.nested()));
        }
        out.sort_by_key(|t| t.name);
        out
    }

    /// The JSON that is hashed (exactly, byte for byte).
    pub fn description_json(&self) -> String {
        let referenced: Vec<String> = self.referenced().iter().map(|t| t.type_json()).collect();
        format!(
            "{{\"type_description\": {}, \"referenced_type_descriptions\": [{}]}}",
            self.type_json(),
            referenced.join(", ")
        )
    }

    fn type_json(&self) -> String {
        let fields: Vec<String> = self
            .fields
            .iter()
            .map(|f| {
                format!(
                    "{{\"name\": \"{}\", \"type\": {{\"type_id\": {}, \"capacity\": 0, \
                     \"string_capacity\": 0, \"nested_type_name\": \"{}\"}}}}",
                    f.name,
                    f.ty.type_id(),
                    f.ty.nested().map_or("", |t| t.name)
                )
            })
            .collect();
        format!(
            "{{\"type_name\": \"{}\", \"fields\": [{}]}}",
            self.name,
            fields.join(", ")
        )
    }

    /// The `.msg` text with its dependencies, as MCAP's `ros2msg` schema encoding wants it
    /// (each referenced type after a line of 80 `=` and `MSG: package/Name`).
    pub fn ros2msg_definition(&self) -> String {
        let mut text = msg_text(self);
        for t in self.referenced() {
            text.push_str(&"=".repeat(80));
            text.push_str(&format!("\nMSG: {}\n", t.name.replace("/msg/", "/")));
            text.push_str(&msg_text(t));
        }
        text
    }
}

fn msg_text(t: &MessageType) -> String {
    t.fields
        .iter()
        .map(|f| {
            let ty = match f.ty {
                FieldType::Bool => "bool".to_string(),
                FieldType::Uint16 => "uint16".to_string(),
                FieldType::Int32 => "int32".to_string(),
                FieldType::Uint32 => "uint32".to_string(),
                FieldType::Uint64 => "uint64".to_string(),
                FieldType::Uint8Sequence => "uint8[]".to_string(),
                FieldType::Float64 => "float64".to_string(),
                FieldType::String => "string".to_string(),
                FieldType::Nested(n) => n.name.replace("/msg/", "/"),
                FieldType::NestedSequence(n) => format!("{}[]", n.name.replace("/msg/", "/")),
            };
            format!("{ty} {}\n", f.name)
        })
        .collect()
}

/// `builtin_interfaces/msg/Time`: seconds and nanoseconds.
pub static TIME: MessageType = MessageType {
    name: "builtin_interfaces/msg/Time",
    fields: &[
        Field {
            name: "sec",
            ty: FieldType::Int32,
        },
        Field {
            name: "nanosec",
            ty: FieldType::Uint32,
        },
    ],
};

/// `std_msgs/msg/Header`: a time stamp and a frame id.
pub static HEADER: MessageType = MessageType {
    name: "std_msgs/msg/Header",
    fields: &[
        Field {
            name: "stamp",
            ty: FieldType::Nested(&TIME),
        },
        Field {
            name: "frame_id",
            ty: FieldType::String,
        },
    ],
};

/// `std_msgs/msg/String`: one string (the bridge sends its JSON payloads in it).
pub static STRING: MessageType = MessageType {
    name: "std_msgs/msg/String",
    fields: &[Field {
        name: "data",
        ty: FieldType::String,
    }],
};

/// `vision_msgs/msg/ObjectHypothesis`: a class id and its score.
pub static OBJECT_HYPOTHESIS: MessageType = MessageType {
    name: "vision_msgs/msg/ObjectHypothesis",
    fields: &[
        Field {
            name: "class_id",
            ty: FieldType::String,
        },
        Field {
            name: "score",
            ty: FieldType::Float64,
        },
    ],
};

/// `vision_msgs/msg/Classification`: a header and a sequence of object hypotheses.
pub static CLASSIFICATION: MessageType = MessageType {
    name: "vision_msgs/msg/Classification",
    fields: &[
        Field {
            name: "header",
            ty: FieldType::Nested(&HEADER),
        },
        Field {
            name: "results",
            ty: FieldType::NestedSequence(&OBJECT_HYPOTHESIS),
        },
    ],
};

/// `dvs_msgs/msg/Event` (the event-camera community's ROS message, rpg_dvs_ros).
pub static DVS_EVENT: MessageType = MessageType {
    name: "dvs_msgs/msg/Event",
    fields: &[
        Field {
            name: "x",
            ty: FieldType::Uint16,
        },
        Field {
            name: "y",
            ty: FieldType::Uint16,
        },
        Field {
            name: "ts",
            ty: FieldType::Nested(&TIME),
        },
        Field {
            name: "polarity",
            ty: FieldType::Bool,
        },
    ],
};

/// `dvs_msgs/msg/EventArray`: a batch of events of one sensor.
pub static DVS_EVENT_ARRAY: MessageType = MessageType {
    name: "dvs_msgs/msg/EventArray",
    fields: &[
        Field {
            name: "header",
            ty: FieldType::Nested(&HEADER),
        },
        Field {
            name: "height",
            ty: FieldType::Uint32,
        },
        Field {
            name: "width",
            ty: FieldType::Uint32,
        },
        Field {
            name: "events",
            ty: FieldType::NestedSequence(&DVS_EVENT),
        },
    ],
};

/// `event_camera_msgs/msg/EventPacket` (ros-event-camera): a packet of events in one of
/// `event_camera_codecs`' encodings, what libcaer_driver and metavision_driver publish.
pub static EVENT_PACKET: MessageType = MessageType {
    name: "event_camera_msgs/msg/EventPacket",
    fields: &[
        Field {
            name: "header",
            ty: FieldType::Nested(&HEADER),
        },
        Field {
            name: "height",
            ty: FieldType::Uint32,
        },
        Field {
            name: "width",
            ty: FieldType::Uint32,
        },
        Field {
            name: "seq",
            ty: FieldType::Uint64,
        },
        Field {
            name: "time_base",
            ty: FieldType::Uint64,
        },
        Field {
            name: "encoding",
            ty: FieldType::String,
        },
        Field {
            name: "is_bigendian",
            ty: FieldType::Bool,
        },
        Field {
            name: "events",
            ty: FieldType::Uint8Sequence,
        },
    ],
};

#[cfg(test)]
mod tests {
    use super::*;

    /// The hashes ROS's generator gives (std_msgs, builtin_interfaces and vision_msgs as
    /// installed with Jazzy; the same values are in hiroz's hash regression tests).
    #[test]
    fn hashes_are_the_ones_ros_computes() {
        assert_eq!(
            STRING.hash(),
            "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
        assert_eq!(
            TIME.hash(),
            "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197"
        );
        assert_eq!(
            HEADER.hash(),
            "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01"
        );
        assert_eq!(
            CLASSIFICATION.hash(),
            "RIHS01_f74db28d0eaef3afb78f48bf2161cd709a1383a0309d3454383b25be11345143"
        );
    }

    #[test]
    fn the_hashed_text_is_pythons_json_dumps() {
        assert_eq!(
            STRING.description_json(),
            "{\"type_description\": {\"type_name\": \"std_msgs/msg/String\", \"fields\": \
             [{\"name\": \"data\", \"type\": {\"type_id\": 17, \"capacity\": 0, \
             \"string_capacity\": 0, \"nested_type_name\": \"\"}}]}, \
             \"referenced_type_descriptions\": []}"
        );
        let names: Vec<_> = CLASSIFICATION.referenced().iter().map(|t| t.name).collect();
        assert_eq!(
            names,
            [
                "builtin_interfaces/msg/Time",
                "std_msgs/msg/Header",
                "vision_msgs/msg/ObjectHypothesis"
            ]
        );
    }

    #[test]
    fn the_event_array_definition_is_rpg_dvs_ros() {
        let d = DVS_EVENT_ARRAY.ros2msg_definition();
        assert!(d.starts_with(
            "std_msgs/Header header\nuint32 height\nuint32 width\ndvs_msgs/Event[] events\n"
        ));
        assert!(d.contains(
            "\nMSG: dvs_msgs/Event\nuint16 x\nuint16 y\nbuiltin_interfaces/Time ts\nbool polarity\n"
        ));
    }

    #[test]
    fn the_event_packet_definition_is_event_camera_msgs() {
        let d = EVENT_PACKET.ros2msg_definition();
        assert!(d.starts_with(
            "std_msgs/Header header\nuint32 height\nuint32 width\nuint64 seq\n\
             uint64 time_base\nstring encoding\nbool is_bigendian\nuint8[] events\n"
        ));
        assert!(EVENT_PACKET.description_json().contains(
            "{\"name\": \"events\", \"type\": {\"type_id\": 147, \"capacity\": 0, \
             \"string_capacity\": 0, \"nested_type_name\": \"\"}}"
        ));
        assert_eq!(
            EVENT_PACKET.dds_name(),
            "event_camera_msgs::msg::dds_::EventPacket_"
        );
    }

    #[test]
    fn dds_names_and_definitions() {
        assert_eq!(
            CLASSIFICATION.dds_name(),
            "vision_msgs::msg::dds_::Classification_"
        );
        assert_eq!(STRING.dds_name(), "std_msgs::msg::dds_::String_");
        let d = CLASSIFICATION.ros2msg_definition();
        assert!(d.starts_with("std_msgs/Header header\nvision_msgs/ObjectHypothesis[] results\n"));
        assert!(d.contains("\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"));
    }
}
