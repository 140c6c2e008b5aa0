//! Outgoing telemetry: iceoryx2 payloads turned into ROS 2 messages. Pure functions, no I/O.
//!
//! - `controller/state` → `sensor_msgs/msg/JointState` ([`joint_state`]: names `A1`…`A7`,
//!   measured position, estimated velocity, and as effort the measured joint torque, FRI's
//!   `measuredTorque` as the controller forwards it in `ControllerState::tau_msr`) and `geometry_msgs/msg/PoseStamped` ([`tcp_pose`]: the
//!   TCP by forward kinematics of the shared model, in the base frame). Both stamped with the
//!   state's `monotonic_ns` (the same instant as its robot time) mapped to UTC.
//! - `planner/status` → `std_msgs/msg/String` holding one JSON object ([`status_json`], and
//!   [`answer_json`] for the answer to a command).
//! - `vision/query` → `std_msgs/msg/String` holding the phrase, empty for "stop"
//!   ([`query_text`]).

use lbrgrasp_shared::dynamics::flange_pose;
use lbrgrasp_shared::msg::{
    ControllerState, FailureCode, PlannerStatus, TaskStateCode, VisionQuery,
};
use lbrgrasp_shared::{JointVector, Model, DOF};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::config::TcpConfig;
use crate::ros2::msg::builtin_interfaces::Time;
use crate::ros2::msg::geometry_msgs::{Point, Pose, PoseStamped, Quaternion};
use crate::ros2::msg::sensor_msgs::JointState;
use crate::ros2::msg::std_msgs::Header;

/// Joint names on `/lbr/joint_states`, as KUKA names the axes.
pub const JOINT_NAMES: [&str; DOF] = ["A1", "A2", "A3", "A4", "A5", "A6", "A7"];

/// The TCP in the flange frame.
#[must_use]
pub fn tcp_isometry(tcp: &TcpConfig) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(Vector3::from(tcp.position)),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), tcp.yaw),
    )
}

/// The joint state of a controller state.
#[must_use]
pub fn joint_state(s: &ControllerState, stamp: Time) -> JointState {
    JointState {
        header: Header {
            stamp,
            frame_id: String::new(),
        },
        name: JOINT_NAMES.iter().map(|n| (*n).to_owned()).collect(),
        position: s.q.to_vec(),
        velocity: s.qd.to_vec(),
        effort: s.tau_msr.to_vec(),
    }
}

/// The TCP pose of a controller state in `frame`, by forward kinematics of `model`.
#[must_use]
pub fn tcp_pose(
    model: &Model,
    tcp: &Isometry3<f64>,
    s: &ControllerState,
    stamp: Time,
    frame: &str,
) -> PoseStamped {
    let pose = flange_pose(model, &JointVector::from(s.q)) * tcp;
    let t = pose.translation.vector;
    let r = pose.rotation;
    PoseStamped {
        header: Header {
            stamp,
            frame_id: frame.to_owned(),
        },
        pose: Pose {
            position: Point {
                x: t.x,
                y: t.y,
                z: t.z,
            },
            orientation: Quaternion {
                x: r.i,
                y: r.j,
                z: r.k,
                w: r.w,
            },
        },
    }
}

/// `CamelCase` → `snake_case`, for the Debug names of the status codes.
fn snake(name: &str) -> String {
    let mut out = String::with_capacity(name.len() + 4);
    for (i, c) in name.chars().enumerate() {
        if c.is_ascii_uppercase() {
            if i > 0 {
                out.push('_');
            }
            out.push(c.to_ascii_lowercase());
        } else {
            out.push(c);
        }
    }
    out
}

#[derive(Serialize)]
struct StatusJson<'a> {
    state: String,
    failure: String,
    target: &'a str,
    message: &'a str,
    target_position_m: [f64; 3],
    segment_id: u64,
}

#[derive(Serialize)]
struct AnswerJson<'a> {
    command: &'a str,
    accepted: bool,
    failure: String,
    state: String,
    message: &'a str,
}

/// State, failure, target and message of a valid status; `None` for an invalid one.
fn fields(s: &PlannerStatus) -> Option<(TaskStateCode, FailureCode, &str, &str)> {
    let (state, failure) = s.validate().ok()?;
    Some((
        state,
        failure,
        s.target.as_str().ok()?,
        s.message.as_str().ok()?,
    ))
}

/// The JSON text of a status on `/lbr/status`:
/// `{"state":"approach","failure":"none","target":"orange drill","message":"…",
/// "target_position_m":[x,y,z],"segment_id":12}`; `None` for a status that fails validation.
#[must_use]
pub fn status_json(s: &PlannerStatus) -> Option<String> {
    let (state, failure, target, message) = fields(s)?;
    serde_json::to_string(&StatusJson {
        state: snake(&format!("{state:?}")),
        failure: snake(&format!("{failure:?}")),
        target,
        message,
        target_position_m: s.target_position,
        segment_id: s.segment_id,
    })
    .ok()
}

/// The JSON text of the answer to `command` on `/lbr/command_answer`:
/// `{"command":"…","accepted":true,"failure":"none","state":"searching","message":"…"}`;
/// `None` for a status that fails validation.
#[must_use]
pub fn answer_json(command: &str, s: &PlannerStatus) -> Option<String> {
    let (state, failure, _, message) = fields(s)?;
    serde_json::to_string(&AnswerJson {
        command,
        accepted: failure == FailureCode::None,
        failure: snake(&format!("{failure:?}")),
        state: snake(&format!("{state:?}")),
        message,
    })
    .ok()
}

/// The text of a vision query on `/lbr/vision_query`: the phrase to track, empty for "stop";
/// `None` for a query that fails validation.
#[must_use]
pub fn query_text(q: &VisionQuery) -> Option<String> {
    q.validate().ok()?;
    if q.action == VisionQuery::ACTION_TRACK {
        q.phrase.as_str().ok().map(str::to_owned)
    } else {
        Some(String::new())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lbrgrasp_shared::msg::{Phrase, StatusText};

    #[test]
    fn the_joint_state_names_the_axes_and_carries_the_arrays() {
        let s = ControllerState {
            q: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7],
            qd: [1.0; DOF],
            tau: [-2.0; DOF],
            tau_msr: [3.0, -3.0, 1.5, -1.5, 0.5, -0.5, 0.25],
            ..ControllerState::default()
        };
        let js = joint_state(&s, Time { sec: 3, nanosec: 4 });
        assert_eq!(js.name, JOINT_NAMES);
        assert_eq!(js.position, s.q);
        assert_eq!(js.velocity, s.qd);
        assert_eq!(
            js.effort, s.tau_msr,
            "effort is the measured torque, not the command"
        );
        assert_eq!(js.header.stamp, Time { sec: 3, nanosec: 4 });
    }

    #[test]
    fn the_tcp_at_zero_is_above_the_base_by_flange_height_plus_tool() {
        let model = Model::iiwa14();
        let tcp = tcp_isometry(&TcpConfig {
            position: [0.0, 0.0, 0.15],
            yaw: 0.0,
        });
        let p = tcp_pose(
            &model,
            &tcp,
            &ControllerState::default(),
            Time::default(),
            "lbr_link_0",
        );
        // The straight arm: flange 1.306 m above the base, tool 0.15 m further up.
        assert!((p.pose.position.z - 1.456).abs() < 1e-6, "{:?}", p.pose);
        assert!(p.pose.position.x.abs() < 1e-9 && p.pose.position.y.abs() < 1e-9);
        let o = p.pose.orientation;
        let n = o.x * o.x + o.y * o.y + o.z * o.z + o.w * o.w;
        assert!((n - 1.0).abs() < 1e-12);
        assert_eq!(p.header.frame_id, "lbr_link_0");
    }

    #[test]
    fn status_and_answers_are_json_and_invalid_ones_are_none() {
        let s = PlannerStatus {
            state: TaskStateCode::Searching as u32,
            failure: FailureCode::NotUnderstood as u32,
            target: Phrase::new("orange drill").unwrap(),
            message: StatusText::new("what is a \"drll\"?").unwrap(),
            ..PlannerStatus::default()
        };
        let j: serde_json::Value = serde_json::from_str(&status_json(&s).unwrap()).unwrap();
        assert_eq!(j["state"], "searching");
        assert_eq!(j["failure"], "not_understood");
        assert_eq!(j["message"], "what is a \"drll\"?");
        let a: serde_json::Value =
            serde_json::from_str(&answer_json("grasp the drll", &s).unwrap()).unwrap();
        assert_eq!(a["accepted"], false);
        assert_eq!(a["command"], "grasp the drll");
        let bad = PlannerStatus {
            state: 99,
            ..PlannerStatus::default()
        };
        assert_eq!(status_json(&bad), None);
    }

    #[test]
    fn a_query_is_its_phrase_and_stop_is_empty() {
        let q = VisionQuery::track(3, "orange drill").unwrap();
        assert_eq!(query_text(&q).as_deref(), Some("orange drill"));
        let stop = VisionQuery {
            query_id: 4,
            ..VisionQuery::default()
        };
        assert_eq!(query_text(&stop).as_deref(), Some(""));
    }
}
