//! zenoh access control for the bridge's session, made from `[access]` and `[topics]`.
//!
//! Default deny. Subjects are told apart by the link: `authenticated` is any peer on a TLS link
//! (with mutual TLS: any peer holding a certificate of the CA), `vision` and `operator` are TLS
//! peers whose certificate carries one of the configured common names, `local` is any peer on
//! the loopback interface. The rules:
//!
//! | rule | messages (flow) | key expressions | subjects |
//! | --- | --- | --- | --- |
//! | `graph` | liveliness tokens, liveliness subscribers and queries, replies (both) | `@ros2_lv/<domain>/**` | authenticated, local |
//! | `telemetry-subscribe` | declare_subscriber (ingress) | the five outgoing topics | authenticated, local |
//! | `telemetry-deliver` | put (egress) | the five outgoing topics | authenticated, local |
//! | `detections-publish` | put (ingress) | the detections topic | vision |
//! | `detections-interest` | declare_subscriber (egress) | the detections topic | vision |
//! | `command-publish` | put (ingress) | the command topic | operator (and local if `local_may_command`) |
//! | `command-interest` | declare_subscriber (egress) | the command topic | operator (and local if `local_may_command`) |
//!
//! A topic `/a/b` is the key expression `<domain>/a/b/**` (any type and hash below it).

use serde_json::{json, Value};

use crate::config::{AccessConfig, Topics};

/// The key expression of every sample of `topic` on `domain`.
fn topic_keys(domain: u32, topic: &str) -> String {
    format!("{domain}/{}/**", topic.trim_matches('/'))
}

fn rule(id: &str, messages: &[&str], flow: &str, keys: &[String]) -> Value {
    json!({
        "id": id,
        "messages": messages,
        "flows": [flow],
        "permission": "allow",
        "key_exprs": keys,
    })
}

/// The `access_control` section of the zenoh configuration.
#[must_use]
pub fn acl(domain: u32, topics: &Topics, access: &AccessConfig) -> Value {
    let telemetry: Vec<String> = [
        &topics.joint_states,
        &topics.tcp_pose,
        &topics.status,
        &topics.vision_query,
        &topics.command_answer,
    ]
    .iter()
    .map(|t| topic_keys(domain, t))
    .collect();
    let detections = [topic_keys(domain, &topics.detections)];
    let command = [topic_keys(domain, &topics.command)];
    let graph = [format!("@ros2_lv/{domain}/**")];
    let liveliness = [
        "liveliness_token",
        "declare_liveliness_subscriber",
        "liveliness_query",
        "reply",
    ];
    let rules = vec![
        rule("graph-in", &liveliness, "ingress", &graph),
        rule("graph-out", &liveliness, "egress", &graph),
        rule(
            "telemetry-subscribe",
            &["declare_subscriber"],
            "ingress",
            &telemetry,
        ),
        rule("telemetry-deliver", &["put"], "egress", &telemetry),
        rule("detections-publish", &["put"], "ingress", &detections),
        rule(
            "detections-interest",
            &["declare_subscriber"],
            "egress",
            &detections,
        ),
        rule("command-publish", &["put"], "ingress", &command),
        rule(
            "command-interest",
            &["declare_subscriber"],
            "egress",
            &command,
        ),
    ];
    let subjects = json!([
        { "id": "authenticated", "link_protocols": ["tls"] },
        { "id": "local", "interfaces": ["lo"] },
        { "id": "vision", "link_protocols": ["tls"], "cert_common_names": access.vision_common_names },
        { "id": "operator", "link_protocols": ["tls"], "cert_common_names": access.operator_common_names },
    ]);
    let mut commanders = vec!["operator"];
    if access.local_may_command {
        commanders.push("local");
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": [
            { "id": "read", "rules": ["graph-in", "graph-out", "telemetry-subscribe", "telemetry-deliver"],
              "subjects": ["authenticated", "local"] },
            { "id": "vision", "rules": ["detections-publish", "detections-interest"], "subjects": ["vision"] },
            { "id": "command", "rules": ["command-publish", "command-interest"], "subjects": commanders },
        ],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::BridgeConfig;

    #[test]
    fn only_vision_publishes_detections_and_only_operators_command() {
        let mut cfg = BridgeConfig::load(None).unwrap();
        cfg.access.local_may_command = false;
        let a = acl(0, &cfg.topics, &cfg.access);
        assert_eq!(a["default_permission"], "deny");
        let policy = |id: &str| {
            a["policies"]
                .as_array()
                .unwrap()
                .iter()
                .find(|p| p["id"] == id)
                .unwrap()
                .clone()
        };
        assert_eq!(policy("vision")["subjects"], json!(["vision"]));
        assert_eq!(policy("command")["subjects"], json!(["operator"]));
        let rule = |id: &str| {
            a["rules"]
                .as_array()
                .unwrap()
                .iter()
                .find(|r| r["id"] == id)
                .unwrap()
                .clone()
        };
        assert_eq!(
            rule("detections-publish")["key_exprs"],
            json!(["0/lbr/detections/**"])
        );
        assert_eq!(
            rule("command-publish")["key_exprs"],
            json!(["0/lbr/command/**"])
        );
        // Telemetry is read-only: no rule lets anyone put on a telemetry topic.
        let puts_in: Vec<_> = a["rules"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["flows"] == json!(["ingress"]) && r["messages"] == json!(["put"]))
            .map(|r| r["id"].as_str().unwrap().to_owned())
            .collect();
        assert_eq!(puts_in, ["detections-publish", "command-publish"]);
    }
}
