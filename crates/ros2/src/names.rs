//! ROS names and the Zenoh keys rmw_zenoh (Jazzy) derives from them.
//!
//! A topic `/evgest/cell1/classification` of type `vision_msgs/msg/Classification` in domain 0
//! is published on the data key `0/evgest/cell1/classification/<dds type>/<hash>` (the
//! topic without its outer slashes). The graph (`ros2 node list`, `ros2 topic list`) is built
//! from liveliness tokens under `@ros2_lv/<domain>/`: one per node (`NN`) and one per
//! publisher (`MP`), whose parts are separated by `/`, so each part has its own slashes
//! written as `%` (the root namespace `/` is `%`). A token's part may never be empty.

use crate::types::MessageType;

/// A name ROS would refuse, with the reason.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("ROS name '{name}': {reason}")]
pub struct InvalidName {
    /// The name checked (for a topic, its full name).
    pub name: String,
    /// What ROS refuses in it.
    pub reason: String,
}

fn invalid(name: &str, reason: impl Into<String>) -> InvalidName {
    InvalidName {
        name: name.to_string(),
        reason: reason.into(),
    }
}

/// One name token: `[A-Za-z_][A-Za-z0-9_]*` (rmw's rule).
fn check_token(whole: &str, token: &str) -> Result<(), InvalidName> {
    let mut chars = token.chars();
    match chars.next() {
        None => return Err(invalid(whole, "has an empty part ('//' or a trailing '/')")),
        Some(c) if c.is_ascii_digit() => {
            return Err(invalid(
                whole,
                format!("part '{token}' starts with a digit"),
            ));
        }
        _ => {}
    }
    if let Some(c) = token
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_'))
    {
        return Err(invalid(
            whole,
            format!("'{c}' is not allowed (only letters, digits and '_' between '/')"),
        ));
    }
    Ok(())
}

/// Checks an absolute namespace (`/`, or `/a/b`).
pub fn check_namespace(ns: &str) -> Result<(), InvalidName> {
    if ns == "/" {
        return Ok(());
    }
    let Some(rest) = ns.strip_prefix('/') else {
        return Err(invalid(
            ns,
            "a namespace starts with '/' (e.g. /evgest/cell1)",
        ));
    };
    rest.split('/').try_for_each(|t| check_token(ns, t))
}

/// Checks a node name (one token).
pub fn check_node_name(name: &str) -> Result<(), InvalidName> {
    check_token(name, name)
}

/// Makes a namespace part from free text (a cell name such as `line-1.cell2`): every
/// character ROS refuses becomes `_`, and a leading digit gets a `_` in front.
pub fn sanitize(part: &str) -> String {
    let mut s: String = part
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if s.is_empty() || s.starts_with(|c: char| c.is_ascii_digit()) {
        s.insert(0, '_');
    }
    s
}

/// A part of a liveliness token: its slashes as `%`.
fn mangle(s: &str) -> String {
    s.replace('/', "%")
}

/// A fully qualified topic name.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Topic(String);

impl Topic {
    /// The full name, from the root: `/evgest/cell1/classification`.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

/// A publisher's QoS, as far as rmw_zenoh's token says it. The default is what a default
/// `ros2 topic echo` subscriber accepts and what rclcpp's default publisher has: reliable,
/// volatile, keep last 10.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    /// Reliable delivery; `false` = best effort.
    pub reliable: bool,
    /// Transient-local durability (samples kept for late subscribers); `false` = volatile.
    pub transient_local: bool,
    /// The history depth: keep the last `depth` samples.
    pub depth: u32,
}

impl Default for Qos {
    fn default() -> Self {
        Qos {
            reliable: true,
            transient_local: false,
            depth: 10,
        }
    }
}

impl Qos {
    /// rmw_zenoh's QoS string: `<reliability>:<durability>:<history>,<depth>:<deadline s>,
    /// <ns>:<lifespan s>,<ns>:<liveliness>,<s>,<ns>`, a field empty where it is rmw_zenoh's
    /// default (reliable, volatile, keep last, infinite durations, automatic liveliness).
    pub fn token_part(&self) -> String {
        let reliability = if self.reliable { "" } else { "2" };
        let durability = if self.transient_local { "1" } else { "" };
        format!("{reliability}:{durability}:,{}:,:,:,,", self.depth)
    }
}

/// A node: its domain, namespace and name. Entity ids are per Zenoh session: the node
/// has id 0 and its publishers 1, 2, ...
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Node {
    /// The ROS domain id, the first part of every key and token.
    pub domain_id: u32,
    /// The absolute namespace: `/`, or `/a/b`.
    pub namespace: String,
    /// The node name: one token (letters, digits and `_`, not first a digit).
    pub name: String,
}

/// The enclave (SROS 2 security scope): the root, as a node without security has.
const ENCLAVE: &str = "/";
/// The node's own entity id.
pub const NODE_ID: u32 = 0;

impl Node {
    /// A node, when ROS accepts its namespace and name; the domain id is taken as given
    /// ([`domain_id()`] checks one).
    pub fn new(domain_id: u32, namespace: &str, name: &str) -> Result<Node, InvalidName> {
        check_namespace(namespace)?;
        check_node_name(name)?;
        Ok(Node {
            domain_id,
            namespace: namespace.to_string(),
            name: name.to_string(),
        })
    }

    /// A topic relative to the node's namespace (or absolute, if it starts with `/`).
    pub fn topic(&self, name: &str) -> Result<Topic, InvalidName> {
        let full = if name.starts_with('/') {
            name.to_string()
        } else if self.namespace == "/" {
            format!("/{name}")
        } else {
            format!("{}/{name}", self.namespace)
        };
        let rest = full.strip_prefix('/').expect("absolute");
        rest.split('/').try_for_each(|t| check_token(&full, t))?;
        Ok(Topic(full))
    }

    /// The key samples of `topic` go out on.
    pub fn data_key(&self, topic: &Topic, ty: &MessageType) -> String {
        format!(
            "{}/{}/{}/{}",
            self.domain_id,
            topic.0.trim_matches('/'),
            ty.dds_name(),
            ty.hash()
        )
    }

    /// The node's liveliness token (`ros2 node list` shows it).
    pub fn node_token(&self, zid: &str) -> String {
        format!(
            "@ros2_lv/{}/{zid}/{NODE_ID}/{NODE_ID}/NN/{}/{}/{}",
            self.domain_id,
            mangle(ENCLAVE),
            mangle(&self.namespace),
            self.name
        )
    }

    /// A publisher's liveliness token (`ros2 topic list` shows its topic and type).
    pub fn publisher_token(
        &self,
        zid: &str,
        entity_id: u32,
        topic: &Topic,
        ty: &MessageType,
        qos: Qos,
    ) -> String {
        self.entity_token("MP", zid, entity_id, topic, ty, qos)
    }

    /// A subscription's liveliness token (`ros2 topic info` counts it).
    pub fn subscription_token(
        &self,
        zid: &str,
        entity_id: u32,
        topic: &Topic,
        ty: &MessageType,
        qos: Qos,
    ) -> String {
        self.entity_token("MS", zid, entity_id, topic, ty, qos)
    }

    fn entity_token(
        &self,
        kind: &str,
        zid: &str,
        entity_id: u32,
        topic: &Topic,
        ty: &MessageType,
        qos: Qos,
    ) -> String {
        format!(
            "@ros2_lv/{}/{zid}/{NODE_ID}/{entity_id}/{kind}/{}/{}/{}/{}/{}/{}/{}",
            self.domain_id,
            mangle(ENCLAVE),
            mangle(&self.namespace),
            self.name,
            mangle(&topic.0),
            ty.dds_name(),
            ty.hash(),
            qos.token_part()
        )
    }
}

/// The largest ROS domain id (ROS 2's documented range is 0–232).
pub const MAX_DOMAIN_ID: u32 = 232;

/// The ROS domain: the flag (`--ros-domain-id`), else `ROS_DOMAIN_ID` as ROS 2 nodes read
/// it (unset or empty is 0); the message says what is wrong with a bad one.
pub fn domain_id(flag: Option<u32>, env: Option<&str>) -> Result<u32, String> {
    let id = match (flag, env.map(str::trim)) {
        (Some(id), _) => id,
        (None, None | Some("")) => 0,
        (None, Some(v)) => v.parse().map_err(|_| {
            format!(
                "ROS_DOMAIN_ID='{v}' is not a domain id (0 to {MAX_DOMAIN_ID}); fix the \
                 variable or pass --ros-domain-id"
            )
        })?,
    };
    if id > MAX_DOMAIN_ID {
        return Err(format!(
            "ROS 2 domain id {id} (--ros-domain-id or ROS_DOMAIN_ID): ids go from 0 to \
             {MAX_DOMAIN_ID}"
        ));
    }
    Ok(id)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{CLASSIFICATION, STRING};

    #[test]
    fn keys_and_tokens_follow_rmw_zenoh() {
        let node = Node::new(3, "/evgest/cell1", "evgest_bridge").unwrap();
        let topic = node.topic("classification").unwrap();
        assert_eq!(
            node.data_key(&topic, &CLASSIFICATION),
            "3/evgest/cell1/classification/vision_msgs::msg::dds_::Classification_/\
             RIHS01_f74db28d0eaef3afb78f48bf2161cd709a1383a0309d3454383b25be11345143"
        );
        assert_eq!(
            node.node_token("aa11"),
            "@ros2_lv/3/aa11/0/0/NN/%/%evgest%cell1/evgest_bridge"
        );
        let status = node.topic("/other/status").unwrap();
        assert_eq!(
            node.publisher_token("aa11", 4, &status, &STRING, Qos::default()),
            "@ros2_lv/3/aa11/0/4/MP/%/%evgest%cell1/evgest_bridge/%other%status/\
             std_msgs::msg::dds_::String_/\
             RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,10:,:,:,,"
        );
        assert_eq!(
            node.subscription_token("aa11", 5, &status, &STRING, Qos::default()),
            "@ros2_lv/3/aa11/0/5/MS/%/%evgest%cell1/evgest_bridge/%other%status/\
             std_msgs::msg::dds_::String_/\
             RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,10:,:,:,,"
        );
        let root = Node::new(0, "/", "n").unwrap();
        assert_eq!(root.topic("t").unwrap().as_str(), "/t");
        assert_eq!(root.node_token("z"), "@ros2_lv/0/z/0/0/NN/%/%/n");
    }

    #[test]
    fn qos_strings_leave_rmw_zenohs_defaults_empty() {
        assert_eq!(Qos::default().token_part(), "::,10:,:,:,,");
        let q = Qos {
            reliable: false,
            transient_local: true,
            depth: 1,
        };
        assert_eq!(q.token_part(), "2:1:,1:,:,:,,");
    }

    #[test]
    fn names_ros_refuses_are_refused_with_the_reason() {
        for (ns, why) in [
            ("evgest", "starts with '/'"),
            ("/evgest/", "empty part"),
            ("/a//b", "empty part"),
            ("/cell-1", "'-' is not allowed"),
            ("/1cell", "starts with a digit"),
        ] {
            let e = check_namespace(ns).unwrap_err();
            assert!(e.to_string().contains(why), "{ns}: {e}");
        }
        assert!(check_node_name("evgest bridge").is_err());
        assert!(Node::new(0, "/a", "n").unwrap().topic("x/").is_err());
        assert_eq!(sanitize("line-1.cell2"), "line_1_cell2");
        assert_eq!(sanitize("2nd"), "_2nd");
    }
}
