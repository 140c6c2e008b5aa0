//! The bridge end to end on loopback: real iceoryx2 services on one side, a zenoh session of
//! the test's own on the other. Every wait is bounded by `common::PATIENCE` and waits for an
//! event; nothing measures time.

mod common;

use std::time::Duration;

use common::{config, detections, prefix, session, utc_now, wait_for, Running};
use lbrgrasp_bridge::counters::{In, Out};
use lbrgrasp_bridge::inbound::DropReason;
use lbrgrasp_bridge::ros2::attachment::Attachment;
use lbrgrasp_bridge::ros2::cdr::Limits;
use lbrgrasp_bridge::ros2::msg::geometry_msgs::PoseStamped;
use lbrgrasp_bridge::ros2::msg::sensor_msgs::JointState;
use lbrgrasp_bridge::ros2::msg::std_msgs::StringMsg;
use lbrgrasp_bridge::ros2::msg::{decode, encode};
use lbrgrasp_shared::ipc::{node, open_service};
use lbrgrasp_shared::msg::{
    ControllerState, ObjectPose, PlannerCommand, PlannerStatus, StatusText, VisionQuery,
    SERVICE_CONTROLLER_STATE, SERVICE_OBJECT_POSE, SERVICE_PLANNER_COMMAND, SERVICE_PLANNER_STATUS,
    SERVICE_VISION_QUERY,
};
use lbrgrasp_shared::time::MonoNs;
use zenoh::Wait;

/// The key expressions as docs/zenoh-and-ros2.md writes them for domain 0.
const JOINT_STATES_KEY: &str = "0/lbr/joint_states/sensor_msgs::msg::dds_::JointState_/\
    RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e";
const STRING_HASH: &str = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18";
const DETECTIONS_KEY: &str = "0/lbr/detections/vision_msgs::msg::dds_::Detection3DArray_/\
    RIHS01_793f5eab9595ac1c0da07873cc859db42eae51f0ee76056db8562515d830e018";

fn string_key(topic: &str) -> String {
    format!("0/{topic}/std_msgs::msg::dds_::String_/{STRING_HASH}")
}

#[test]
fn joint_states_from_the_controller_reach_a_zenoh_subscriber() {
    let port = common::free_port();
    let bridge = Running::start(config("joints", port));
    let z = session(port);
    let sub = z.declare_subscriber(JOINT_STATES_KEY).wait().unwrap();
    let poses = z.declare_subscriber("0/lbr/tcp_pose/**").wait().unwrap();
    let ipc = node(None).unwrap();
    let state_svc =
        open_service::<ControllerState>(&ipc, &prefix("joints"), &SERVICE_CONTROLLER_STATE)
            .unwrap();
    let publisher = state_svc.publisher().unwrap();
    let q = [0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7];
    let sample = wait_for("a joint state on zenoh", || {
        let s = ControllerState {
            monotonic_ns: MonoNs::now().as_nanos(),
            q,
            tau: [1.5; 7],
            tau_msr: [-4.0; 7],
            ..ControllerState::default()
        };
        publisher.send_copy(s).unwrap();
        sub.recv_timeout(Duration::from_millis(20)).ok().flatten()
    });
    let bytes = sample.payload().to_bytes();
    let js: JointState = decode(&bytes, Limits::DEFAULT).unwrap();
    assert_eq!(js.name, ["A1", "A2", "A3", "A4", "A5", "A6", "A7"]);
    assert_eq!(js.position, q);
    assert_eq!(js.effort, [-4.0; 7], "effort is the measured torque");
    assert!(js.header.stamp.sec > 1_600_000_000, "{:?}", js.header);
    let att = Attachment::decode(&sample.attachment().unwrap().to_bytes()).unwrap();
    assert!(att.sequence_number >= 1);
    // The TCP pose of the same states, by forward kinematics, in the base frame.
    let pose = wait_for("a TCP pose on zenoh", || {
        poses.recv_timeout(Duration::from_millis(20)).ok().flatten()
    });
    assert!(pose
        .key_expr()
        .as_str()
        .contains("geometry_msgs::msg::dds_::PoseStamped_"));
    let pose: PoseStamped = decode(&pose.payload().to_bytes(), Limits::DEFAULT).unwrap();
    assert_eq!(pose.header.frame_id, "lbr_link_0");
    let o = pose.pose.orientation;
    assert!((o.x * o.x + o.y * o.y + o.z * o.z + o.w * o.w - 1.0).abs() < 1e-9);
    assert!(pose.pose.position.z > 0.5, "{:?}", pose.pose);
    assert!(bridge.counters.sent_count(Out::JointStates) >= 1);
    // The ROS 2 graph sees the publisher.
    let replies = z.liveliness().get("@ros2_lv/0/**").wait().unwrap();
    let tokens: Vec<String> = std::iter::from_fn(|| replies.recv().ok())
        .filter_map(|r| r.into_result().ok().map(|s| s.key_expr().to_string()))
        .collect();
    assert!(
        tokens
            .iter()
            .any(|t| t.contains("/MP/%/%/lbr_bridge/%lbr%joint_states/")),
        "{tokens:?}"
    );
}

#[test]
fn a_command_on_zenoh_reaches_the_planner_and_its_answer_comes_back() {
    let port = common::free_port();
    let bridge = Running::start(config("command", port));
    let z = session(port);
    let answers = z
        .declare_subscriber(string_key("lbr/command_answer"))
        .wait()
        .unwrap();
    let command_pub = z
        .declare_publisher(string_key("lbr/command"))
        .wait()
        .unwrap();
    let ipc = node(None).unwrap();
    let p = prefix("command");
    let cmd_svc = open_service::<PlannerCommand>(&ipc, &p, &SERVICE_PLANNER_COMMAND).unwrap();
    let commands = cmd_svc.subscriber().unwrap();
    let status_svc = open_service::<PlannerStatus>(&ipc, &p, &SERVICE_PLANNER_STATUS).unwrap();
    let status = status_svc.publisher().unwrap();
    let text = "Please grasp the orange drill";
    let payload = encode(&StringMsg { data: text.into() });
    let cmd = wait_for("the command on planner/command", || {
        command_pub.put(payload.clone()).wait().unwrap();
        std::thread::sleep(Duration::from_millis(20));
        commands.receive().unwrap().map(|s| *s.payload())
    });
    assert_eq!(cmd.validate(), Ok(text));
    assert!(bridge.counters.forwarded_count(In::Command) >= 1);
    let reply = PlannerStatus {
        in_reply_to: cmd.seq,
        message: StatusText::new("searching for orange drill").unwrap(),
        ..PlannerStatus::default()
    };
    let answer = wait_for("the answer on zenoh", || {
        status.send_copy(reply).unwrap();
        answers
            .recv_timeout(Duration::from_millis(20))
            .ok()
            .flatten()
    });
    let a: StringMsg = decode(&answer.payload().to_bytes(), Limits::DEFAULT).unwrap();
    assert!(
        a.data
            .contains("\"command\":\"Please grasp the orange drill\""),
        "{}",
        a.data
    );
    assert!(a.data.contains("searching for orange drill"), "{}", a.data);
}

#[test]
fn bad_detections_are_counted_and_never_forwarded() {
    let port = common::free_port();
    let bridge = Running::start(config("detect", port));
    let z = session(port);
    let queries = z
        .declare_subscriber(string_key("lbr/vision_query"))
        .wait()
        .unwrap();
    let det_pub = z.declare_publisher(DETECTIONS_KEY).wait().unwrap();
    let ipc = node(None).unwrap();
    let p = prefix("detect");
    let query_svc = open_service::<VisionQuery>(&ipc, &p, &SERVICE_VISION_QUERY).unwrap();
    let query_pub = query_svc.publisher().unwrap();
    let pose_svc = open_service::<ObjectPose>(&ipc, &p, &SERVICE_OBJECT_POSE).unwrap();
    let poses = pose_svc.subscriber().unwrap();
    let query = VisionQuery::track(7, "orange drill").unwrap();
    // The bridge has the query once it sends it out.
    let q = wait_for("the vision query on zenoh", || {
        query_pub.send_copy(query).unwrap();
        queries
            .recv_timeout(Duration::from_millis(20))
            .ok()
            .flatten()
    });
    let q: StringMsg = decode(&q.payload().to_bytes(), Limits::DEFAULT).unwrap();
    assert_eq!(q.data, "orange drill");
    let nan = encode(&detections(f64::NAN, utc_now()));
    wait_for("the NaN detection to be counted", || {
        det_pub.put(nan.clone()).wait().unwrap();
        std::thread::sleep(Duration::from_millis(20));
        (bridge
            .counters
            .dropped_count(In::Detections, DropReason::NonFinite)
            > 0)
        .then_some(())
    });
    let good = encode(&detections(0.5, utc_now()));
    let truncated = good[..good.len() - 9].to_vec();
    wait_for("the truncated detection to be counted", || {
        det_pub.put(truncated.clone()).wait().unwrap();
        std::thread::sleep(Duration::from_millis(20));
        (bridge
            .counters
            .dropped_count(In::Detections, DropReason::BadCdr)
            > 0)
        .then_some(())
    });
    // Samples keep their order, so a bad one forwarded would arrive before the good one.
    let pose = wait_for("the good detection on vision/object_pose", || {
        det_pub.put(good.clone()).wait().unwrap();
        std::thread::sleep(Duration::from_millis(20));
        poses.receive().unwrap().map(|s| *s.payload())
    });
    assert_eq!(pose.position, [0.5, 0.1, 0.05]);
    assert_eq!(pose.query_id, 7);
    assert_eq!(pose.label.as_str(), Ok("orange drill"));
    assert_eq!(pose.validate(), Ok(()));
    while let Some(s) = poses.receive().unwrap() {
        assert_eq!(s.payload().position, [0.5, 0.1, 0.05]);
    }
}

/// Prints the zenoh → iceoryx2 hop of a detection on loopback (put to `vision/object_pose`
/// sample), p50 and p99 over 500 one-at-a-time detections. A measurement, not a check: run
/// with `--ignored --nocapture`.
#[test]
#[ignore = "a measurement; prints figures and asserts none"]
fn detection_hop_latency() {
    let port = common::free_port();
    let _bridge = Running::start(config("latency", port));
    let z = session(port);
    let det_pub = z.declare_publisher(DETECTIONS_KEY).wait().unwrap();
    let ipc = node(None).unwrap();
    let p = prefix("latency");
    let query_svc = open_service::<VisionQuery>(&ipc, &p, &SERVICE_VISION_QUERY).unwrap();
    let query_pub = query_svc.publisher().unwrap();
    query_pub
        .send_copy(VisionQuery::track(1, "orange drill").unwrap())
        .unwrap();
    let pose_svc = open_service::<ObjectPose>(&ipc, &p, &SERVICE_OBJECT_POSE).unwrap();
    let poses = pose_svc.subscriber().unwrap();
    wait_for("a first pose", || {
        det_pub
            .put(encode(&detections(0.5, utc_now())))
            .wait()
            .unwrap();
        std::thread::sleep(Duration::from_millis(20));
        poses.receive().unwrap().map(|_| ())
    });
    while poses.receive().unwrap().is_some() {}
    let mut hops: Vec<u64> = (0..500)
        .map(|_| {
            let t0 = MonoNs::now();
            det_pub
                .put(encode(&detections(0.5, utc_now())))
                .wait()
                .unwrap();
            // Polled every 50 us: the figure includes the bridge's own 1 ms loop, not the test's.
            while poses.receive().unwrap().is_none() {
                assert!(MonoNs::now().secs_since(t0) < common::PATIENCE.as_secs_f64());
                std::thread::sleep(Duration::from_micros(50));
            }
            MonoNs::now().as_nanos() - t0.as_nanos()
        })
        .collect();
    hops.sort_unstable();
    let at = |q: f64| hops[((hops.len() - 1) as f64 * q).round() as usize] as f64 * 1e-3;
    eprintln!(
        "detection put -> vision/object_pose over loopback zenoh: p50 {:.0} us, p99 {:.0} us, max {:.0} us ({} samples)",
        at(0.5),
        at(0.99),
        at(1.0),
        hops.len()
    );
}
