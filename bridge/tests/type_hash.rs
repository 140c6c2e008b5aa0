//! RIHS01 hashes of the bridge's message types against values from outside this crate.
//!
//! Sources of the expected values (ROS 2 Jazzy definitions; vision_msgs 4.1.1):
//! - `std_msgs/msg/String`: published `ros2 topic info -v` output for the demo talker's
//!   `/chatter` ("Topic type hash: RIHS01_df668c74…", e.g. in the `roc` tool's documentation,
//!   chapter "Topic Information System"), and the rmw_zenoh key expression
//!   `0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c74…` that rmw_zenoh users quote.
//! - `sensor_msgs/msg/JointState`: published `ros2 topic info --verbose /joint_states` output of a
//!   Jazzy `joint_state_broadcaster` ("Topic type hash: RIHS01_a13ee3a3…").
//! - every type: `rosbags` 0.11.9 (PyPI), `get_typestore(Stores.ROS2_JAZZY).hash_rihs01(...)`, with
//!   the five vision_msgs types registered from the vision_msgs 4.1.1 `.msg` files; the values
//!   below are what it printed.
//! - every type, again at test time: `tests/rihs01_reference.py`, a standard-library-only script
//!   that parses `.msg` field lines and hashes per REP 2011 (run when `python3` is present).

use std::process::Command;

use lbrgrasp_bridge::ros2::msg::builtin_interfaces::TIME;
use lbrgrasp_bridge::ros2::msg::geometry_msgs::{
    POINT, POSE, POSE_STAMPED, POSE_WITH_COVARIANCE, QUATERNION, VECTOR3,
};
use lbrgrasp_bridge::ros2::msg::sensor_msgs::JOINT_STATE;
use lbrgrasp_bridge::ros2::msg::std_msgs::{HEADER, STRING};
use lbrgrasp_bridge::ros2::msg::vision_msgs::{
    BOUNDING_BOX_3D, DETECTION_3D, DETECTION_3D_ARRAY, OBJECT_HYPOTHESIS,
    OBJECT_HYPOTHESIS_WITH_POSE,
};
use lbrgrasp_bridge::ros2::type_hash::TypeDescription;

/// (description, expected hash as printed by rosbags 0.11.9 for ROS 2 Jazzy).
const EXPECTED: [(&TypeDescription, &str); 15] = [
    (
        &TIME,
        "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197",
    ),
    (
        &HEADER,
        "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01",
    ),
    (
        &STRING,
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    ),
    (
        &JOINT_STATE,
        "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
    ),
    (
        &POINT,
        "RIHS01_6963084842a9b04494d6b2941d11444708d892da2f4b09843b9c43f42a7f6881",
    ),
    (
        &VECTOR3,
        "RIHS01_cc12fe83e4c02719f1ce8070bfd14aecd40f75a96696a67a2a1f37f7dbb0765d",
    ),
    (
        &QUATERNION,
        "RIHS01_8a765f66778c8ff7c8ab94afcc590a2ed5325a1d9a076ffff38fbce36f458684",
    ),
    (
        &POSE,
        "RIHS01_d501954e9476cea2996984e812054b68026ae0bfae789d9a10b23daf35cc90fa",
    ),
    (
        &POSE_STAMPED,
        "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    ),
    (
        &POSE_WITH_COVARIANCE,
        "RIHS01_9a7c0fd234b7f45c6098745ecccd773ca1085670e64107135397aee31c02e1bb",
    ),
    (
        &OBJECT_HYPOTHESIS,
        "RIHS01_51da43cec11c01957a64d1e05a24acd18aae7745ec30b74348ad5f6d634f7f90",
    ),
    (
        &OBJECT_HYPOTHESIS_WITH_POSE,
        "RIHS01_41c12344c0396c48b81df12467c192d99b2a0eb1463c5c37194e4223251c80bc",
    ),
    (
        &BOUNDING_BOX_3D,
        "RIHS01_bbb73a65c163d7f9bb29009c7bde9f7faa576bd2d23299c4511d19230dab4698",
    ),
    (
        &DETECTION_3D,
        "RIHS01_ddd703be132ab0b69d33121f1bb034132bfbb3b0ac5f9fb1516005ba1c8a265b",
    ),
    (
        &DETECTION_3D_ARRAY,
        "RIHS01_793f5eab9595ac1c0da07873cc859db42eae51f0ee76056db8562515d830e018",
    ),
];

#[test]
fn hashes_match_the_published_jazzy_values() {
    for (desc, expected) in EXPECTED {
        assert_eq!(desc.type_hash().to_string(), expected, "{}", desc.type_name);
    }
}

#[test]
fn hashes_match_the_independent_reference_script() {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/rihs01_reference.py");
    let output = match Command::new("python3").arg(script).output() {
        Ok(out) if out.status.success() => out,
        Ok(out) => panic!(
            "reference script failed: {}",
            String::from_utf8_lossy(&out.stderr)
        ),
        Err(e) => {
            println!("skipped: python3 not runnable ({e})");
            return;
        }
    };
    let text = String::from_utf8(output.stdout).expect("script prints UTF-8");
    let lines: Vec<(&str, &str)> = text.lines().filter_map(|l| l.split_once(' ')).collect();
    assert_eq!(lines.len(), EXPECTED.len());
    for (desc, _) in EXPECTED {
        let (_, script_hash) = lines
            .iter()
            .find(|(name, _)| *name == desc.type_name)
            .unwrap_or_else(|| panic!("script has no {}", desc.type_name));
        assert_eq!(
            desc.type_hash().to_string(),
            *script_hash,
            "{}",
            desc.type_name
        );
    }
}

#[test]
fn canonical_json_of_time_is_the_rep_2011_form() {
    // The whole text for the smallest type, written out by hand from REP 2011's rules.
    let expected = concat!(
        r#"{"type_description": {"type_name": "builtin_interfaces/msg/Time", "fields": ["#,
        r#"{"name": "sec", "type": {"type_id": 6, "capacity": 0, "string_capacity": 0, "#,
        r#""nested_type_name": ""}}, "#,
        r#"{"name": "nanosec", "type": {"type_id": 7, "capacity": 0, "string_capacity": 0, "#,
        r#""nested_type_name": ""}}]}, "referenced_type_descriptions": []}"#
    );
    assert_eq!(TIME.canonical_json(), expected);
}

#[test]
fn references_are_sorted_and_listed_once() {
    let names: Vec<&str> = DETECTION_3D_ARRAY
        .referenced()
        .iter()
        .map(|t| t.type_name)
        .collect();
    assert_eq!(
        names,
        [
            "builtin_interfaces/msg/Time",
            "geometry_msgs/msg/Point",
            "geometry_msgs/msg/Pose",
            "geometry_msgs/msg/PoseWithCovariance",
            "geometry_msgs/msg/Quaternion",
            "geometry_msgs/msg/Vector3",
            "std_msgs/msg/Header",
            "vision_msgs/msg/BoundingBox3D",
            "vision_msgs/msg/Detection3D",
            "vision_msgs/msg/ObjectHypothesis",
            "vision_msgs/msg/ObjectHypothesisWithPose",
        ]
    );
}
