//! rmw_zenoh (Jazzy, rmw_zenoh_cpp 0.2.x) key expressions, liveliness tokens and attachments.
//!
//! Expected strings follow `liveliness_utils.cpp` (token layout, `%` for `/`, the QoS item
//! order and the empty-when-default rule with default depth 42) and `attachment_helpers.cpp`
//! with zenoh-ext serialisation (two `i64` little endian, then the GID as a length-prefixed byte
//! sequence) of that release.

use lbrgrasp_bridge::ros2::attachment::{gid_for_token, Attachment, AttachmentError};
use lbrgrasp_bridge::ros2::keyexpr::{
    dds_type_name, mangle, topic_key_expr, Durability, Endpoint, EntityKind, History, KeyExprError,
    NodeIdentity, Qos, Reliability,
};
use lbrgrasp_bridge::ros2::msg::sensor_msgs::JointState;
use lbrgrasp_bridge::ros2::msg::std_msgs::StringMsg;
use lbrgrasp_bridge::ros2::msg::Message;

const JOINT_STATE_HASH: &str =
    "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e";

#[test]
fn dds_type_names() {
    assert_eq!(
        dds_type_name("sensor_msgs/msg/JointState").unwrap(),
        "sensor_msgs::msg::dds_::JointState_"
    );
    assert_eq!(
        JointState::dds_type_name(),
        "sensor_msgs::msg::dds_::JointState_"
    );
    for bad in [
        "",
        "sensor_msgs/JointState",
        "a/msg/B/c",
        "pkg/msg/Na-me",
        "pkg//Name",
        "1pkg/msg/Name",
    ] {
        assert_eq!(
            dds_type_name(bad),
            Err(KeyExprError::BadTypeName(bad.into()))
        );
    }
}

#[test]
fn topic_key_expressions() {
    // The example rmw_zenoh users quote for the demo talker.
    assert_eq!(
        topic_key_expr(
            0,
            "/chatter",
            StringMsg::type_name(),
            &StringMsg::type_hash()
        )
        .unwrap(),
        "0/chatter/std_msgs::msg::dds_::String_/\
         RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    );
    assert_eq!(
        topic_key_expr(
            7,
            "/lbr/joint_states",
            JointState::type_name(),
            &JointState::type_hash()
        )
        .unwrap(),
        format!("7/lbr/joint_states/sensor_msgs::msg::dds_::JointState_/{JOINT_STATE_HASH}")
    );
    for bad in ["joint_states", "/", "/a//b", "/a/", "/a b", "/a/*", ""] {
        assert_eq!(
            topic_key_expr(0, bad, JointState::type_name(), &JointState::type_hash()),
            Err(KeyExprError::BadTopicName(bad.into()))
        );
    }
}

fn node() -> NodeIdentity {
    NodeIdentity {
        domain_id: 0,
        zid: "aabbccdd11223344".into(),
        node_id: 3,
        enclave: "/".into(),
        namespace: "/".into(),
        name: "lbr_bridge".into(),
    }
}

#[test]
fn node_tokens() {
    assert_eq!(
        node().node_token().unwrap(),
        "@ros2_lv/0/aabbccdd11223344/3/3/NN/%/%/lbr_bridge"
    );
    let namespaced = NodeIdentity {
        namespace: "/lbr/cell".into(),
        ..node()
    };
    assert_eq!(
        namespaced.node_token().unwrap(),
        "@ros2_lv/0/aabbccdd11223344/3/3/NN/%/%lbr%cell/lbr_bridge"
    );
}

#[test]
fn endpoint_tokens() {
    let ep = Endpoint {
        entity_id: 4,
        kind: EntityKind::Publisher,
        topic: "/lbr/joint_states",
        ros_type: JointState::type_name(),
        hash: JointState::type_hash(),
        qos: Qos::DEFAULT,
    };
    assert_eq!(
        node().endpoint_token(&ep).unwrap(),
        format!(
            "@ros2_lv/0/aabbccdd11223344/3/4/MP/%/%/lbr_bridge/%lbr%joint_states/\
             sensor_msgs::msg::dds_::JointState_/{JOINT_STATE_HASH}/::,10:,:,:,,"
        )
    );
    let sub = Endpoint {
        kind: EntityKind::Subscription,
        topic: "/lbr/command",
        ros_type: StringMsg::type_name(),
        hash: StringMsg::type_hash(),
        ..ep
    };
    let token = node().endpoint_token(&sub).unwrap();
    assert!(token.starts_with("@ros2_lv/0/aabbccdd11223344/3/4/MS/%/%/lbr_bridge/%lbr%command/"));
    let codes: Vec<&str> = [
        EntityKind::Node,
        EntityKind::Publisher,
        EntityKind::Subscription,
        EntityKind::ServiceServer,
        EntityKind::ServiceClient,
    ]
    .iter()
    .map(|k| k.code())
    .collect();
    assert_eq!(codes, ["NN", "MP", "MS", "SS", "SC"]);
}

#[test]
fn qos_items_are_empty_at_rmw_zenoh_defaults() {
    let default_depth = Qos {
        depth: Qos::RMW_ZENOH_DEFAULT_DEPTH,
        ..Qos::DEFAULT
    };
    assert_eq!(default_depth.key_part(), "::,:,:,:,,");
    let other = Qos {
        reliability: Reliability::BestEffort,
        durability: Durability::TransientLocal,
        history: History::KeepAll,
        depth: 1,
    };
    assert_eq!(other.key_part(), "2:1:2,1:,:,:,,");
}

#[test]
fn malformed_identities_are_refused() {
    for zid in ["", "XYZ", "aabb-ccdd", &"a".repeat(33)] {
        let n = NodeIdentity {
            zid: zid.to_owned(),
            ..node()
        };
        assert_eq!(n.node_token(), Err(KeyExprError::BadZid(zid.to_owned())));
    }
    for name in ["", "1abc", "a/b", "a b"] {
        let n = NodeIdentity {
            name: name.into(),
            ..node()
        };
        assert_eq!(n.node_token(), Err(KeyExprError::BadNodeName(name.into())));
    }
    for ns in ["", "lbr", "/lbr/", "//"] {
        let n = NodeIdentity {
            namespace: ns.into(),
            ..node()
        };
        assert_eq!(n.node_token(), Err(KeyExprError::BadNamespace(ns.into())));
    }
    assert_eq!(mangle("/a/b"), "%a%b");
}

#[test]
fn attachment_golden_bytes() {
    let gid: [u8; 16] = std::array::from_fn(|i| i as u8);
    let a = Attachment {
        sequence_number: 1,
        source_timestamp_ns: 0x0102_0304_0506_0708,
        source_gid: gid,
    };
    let mut expected = vec![1, 0, 0, 0, 0, 0, 0, 0]; // sequence number, i64 LE
    expected.extend_from_slice(&[8, 7, 6, 5, 4, 3, 2, 1]); // time stamp, i64 LE
    expected.push(0x10); // GID length 16 as a one-byte LEB128 varint
    expected.extend_from_slice(&gid);
    assert_eq!(a.encode().to_vec(), expected);
    assert_eq!(Attachment::decode(&expected), Ok(a));
}

#[test]
fn attachment_errors() {
    let good = Attachment {
        sequence_number: 5,
        source_timestamp_ns: 6,
        source_gid: [9; 16],
    }
    .encode();
    for len in 0..good.len() {
        assert_eq!(
            Attachment::decode(&good[..len]),
            Err(AttachmentError::Truncated { len })
        );
    }
    let mut wrong_gid = good;
    wrong_gid[16] = 24; // the 24-byte GID of releases before Iron
    assert_eq!(
        Attachment::decode(&wrong_gid),
        Err(AttachmentError::BadGidLength(24))
    );
    let mut long = good.to_vec();
    long.push(0);
    assert_eq!(
        Attachment::decode(&long),
        Err(AttachmentError::TrailingBytes(1))
    );
}

#[test]
fn gids_are_stable_and_distinct_per_token() {
    let a = gid_for_token("@ros2_lv/0/aa/0/1/MP/%/%/n/%a/t/h/q");
    let b = gid_for_token("@ros2_lv/0/aa/0/2/MP/%/%/n/%a/t/h/q");
    assert_eq!(a, gid_for_token("@ros2_lv/0/aa/0/1/MP/%/%/n/%a/t/h/q"));
    assert_ne!(a, b);
}
