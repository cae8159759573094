//! Zenoh access control for the bridge's session: only the bridge speaks for its cell.
//!
//! The bridge's Zenoh runtime checks every message that crosses a link (its own session's
//! messages cross none), with permission denied by default. What a remote (a robot
//! controller, a router) may do is listed, for anyone who connected: declare subscribers
//! and liveliness subscribers and query liveliness (on any key: a declaration says what
//! one wants, not what one is sent); be sent the bridge's samples, liveliness tokens and
//! replies on the cell's keys (`<prefix>/<cell>/**`) and, with ROS 2, on the domain's topics
//! (`<domain>/**`); exchange liveliness on the ROS 2 graph (`@ros2_lv/<domain>/**`). Nothing allows a
//! remote's `put` or `delete`, so a forged `action` is dropped where it enters, before any
//! subscriber of this runtime sees it. Zenoh drops such a message silently (a TRACE line of
//! `zenoh::net::routing::interceptor::access_control`, no counter without its `stats`
//! build); the bridge's own subscription to its keys ([`crate::live`]'s `remote_puts`)
//! counts any remote put that reaches it, which with access control on is none.
//!
//! This protects the robots connected to this bridge. Robots connected through a router
//! (ROS 2's `rmw_zenohd`) are protected by the router's access control, which the router's
//! configuration sets (docs/DEPLOYMENT.md, "Security", has the rules to add).

use serde_json::{Value, json};

/// The rule set for a bridge publishing under `cell_keys` (`<prefix>/<cell>`) and, with ROS 2,
/// in `ros_domain`.
pub fn rules(cell_keys: &str, ros_domain: Option<u32>) -> Value {
    let mut data = vec![format!("{cell_keys}/**")];
    let mut graph = Vec::new();
    if let Some(d) = ros_domain {
        data.push(format!("{d}/**"));
        graph.push(format!("@ros2_lv/{d}/**"));
    }
    let mut list = vec![
        // On any key: a subscriber declared on `evgest/**` (every cell) must be let in, and
        // what it is sent is limited by the rule below, sample by sample.
        json!({
            "id": "robots_subscribe",
            "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": ["**"],
        }),
        json!({
            "id": "bridge_publishes",
            "messages": ["put", "liveliness_token", "reply"],
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": data,
        }),
    ];
    if !graph.is_empty() {
        list.push(json!({
            "id": "ros2_graph",
            "messages": ["liveliness_token", "declare_liveliness_subscriber", "liveliness_query", "reply"],
            "flows": ["ingress", "egress"],
            "permission": "allow",
            "key_exprs": graph,
        }));
    }
    let ids: Vec<Value> = list.iter().map(|r| r["id"].clone()).collect();
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": list,
        // A subject with an id alone matches every remote.
        "subjects": [{ "id": "anyone" }],
        "policies": [{ "rules": ids, "subjects": ["anyone"] }],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn allowed(v: &Value, message: &str, flow: &str) -> Vec<String> {
        v["rules"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| {
                r["permission"] == "allow"
                    && r["messages"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .any(|m| m == message)
                    && r["flows"].as_array().unwrap().iter().any(|f| f == flow)
            })
            .flat_map(|r| r["key_exprs"].as_array().unwrap().clone())
            .map(|k| k.as_str().unwrap().to_string())
            .collect()
    }

    #[test]
    fn remotes_may_subscribe_and_be_sent_samples_but_never_put() {
        let v = rules("evgest/cell1", Some(7));
        assert_eq!(v["default_permission"], "deny");
        for m in ["put", "delete", "declare_queryable", "query"] {
            assert!(allowed(&v, m, "ingress").is_empty(), "{m} ingress");
        }
        assert_eq!(allowed(&v, "declare_subscriber", "ingress"), ["**"]);
        assert_eq!(allowed(&v, "put", "egress"), ["evgest/cell1/**", "7/**"]);
        assert_eq!(
            allowed(&v, "liveliness_token", "ingress"),
            ["@ros2_lv/7/**"]
        );
        // Every rule is in the one policy.
        assert_eq!(
            v["policies"][0]["rules"].as_array().unwrap().len(),
            v["rules"].as_array().unwrap().len()
        );
        let plain = rules("evgest/cell1", None);
        assert_eq!(allowed(&plain, "put", "egress"), ["evgest/cell1/**"]);
        assert!(allowed(&plain, "liveliness_token", "ingress").is_empty());
    }
}
