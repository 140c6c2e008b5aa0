//! Property tests: every message survives encode → decode → encode bit for bit (NaN and signed
//! zero included), and no input bytes make a decoder panic.

use lbrgrasp_bridge::ros2::attachment::Attachment;
use lbrgrasp_bridge::ros2::cdr::Limits;
use lbrgrasp_bridge::ros2::msg::builtin_interfaces::Time;
use lbrgrasp_bridge::ros2::msg::geometry_msgs::{
    Point, Pose, PoseStamped, PoseWithCovariance, Quaternion, Vector3,
};
use lbrgrasp_bridge::ros2::msg::sensor_msgs::JointState;
use lbrgrasp_bridge::ros2::msg::std_msgs::{Header, StringMsg};
use lbrgrasp_bridge::ros2::msg::vision_msgs::{
    BoundingBox3D, Detection3D, Detection3DArray, ObjectHypothesis, ObjectHypothesisWithPose,
};
use lbrgrasp_bridge::ros2::msg::{decode, encode, Message};
use proptest::prelude::*;

fn text() -> impl Strategy<Value = String> {
    "[^\u{0}]{0,24}"
}

fn float() -> impl Strategy<Value = f64> {
    proptest::num::f64::ANY
}

fn time() -> impl Strategy<Value = Time> {
    (any::<i32>(), any::<u32>()).prop_map(|(sec, nanosec)| Time { sec, nanosec })
}

fn header() -> impl Strategy<Value = Header> {
    (time(), text()).prop_map(|(stamp, frame_id)| Header { stamp, frame_id })
}

fn point() -> impl Strategy<Value = Point> {
    (float(), float(), float()).prop_map(|(x, y, z)| Point { x, y, z })
}

fn vector3() -> impl Strategy<Value = Vector3> {
    (float(), float(), float()).prop_map(|(x, y, z)| Vector3 { x, y, z })
}

fn quaternion() -> impl Strategy<Value = Quaternion> {
    (float(), float(), float(), float()).prop_map(|(x, y, z, w)| Quaternion { x, y, z, w })
}

fn pose() -> impl Strategy<Value = Pose> {
    (point(), quaternion()).prop_map(|(position, orientation)| Pose {
        position,
        orientation,
    })
}

fn pose_with_covariance() -> impl Strategy<Value = PoseWithCovariance> {
    (pose(), prop::collection::vec(float(), 36)).prop_map(|(pose, values)| {
        let mut covariance = [0.0; 36];
        for (c, v) in covariance.iter_mut().zip(values) {
            *c = v;
        }
        PoseWithCovariance { pose, covariance }
    })
}

fn hypothesis_with_pose() -> impl Strategy<Value = ObjectHypothesisWithPose> {
    (text(), float(), pose_with_covariance()).prop_map(|(class_id, score, pose)| {
        ObjectHypothesisWithPose {
            hypothesis: ObjectHypothesis { class_id, score },
            pose,
        }
    })
}

fn bbox() -> impl Strategy<Value = BoundingBox3D> {
    (pose(), vector3()).prop_map(|(center, size)| BoundingBox3D { center, size })
}

fn detection() -> impl Strategy<Value = Detection3D> {
    (
        header(),
        prop::collection::vec(hypothesis_with_pose(), 0..3),
        bbox(),
        text(),
    )
        .prop_map(|(header, results, bbox, id)| Detection3D {
            header,
            results,
            bbox,
            id,
        })
}

fn joint_state() -> impl Strategy<Value = JointState> {
    let floats = || prop::collection::vec(float(), 0..8);
    (
        header(),
        prop::collection::vec(text(), 0..8),
        floats(),
        floats(),
        floats(),
    )
        .prop_map(|(header, name, position, velocity, effort)| JointState {
            header,
            name,
            position,
            velocity,
            effort,
        })
}

/// encode → decode → encode gives the same bytes (bitwise, so NaN payloads count too).
fn round_trips<M: Message>(msg: &M) -> Result<(), TestCaseError> {
    let bytes = encode(msg);
    let back: M = decode(&bytes, Limits::DEFAULT)
        .map_err(|e| TestCaseError::fail(format!("{}: {e}", M::type_name())))?;
    prop_assert_eq!(encode(&back), bytes);
    Ok(())
}

proptest! {
    #[test]
    fn small_types_round_trip(
        t in time(), h in header(), s in text(), p in pose(), v in vector3(),
        pc in pose_with_covariance(),
    ) {
        round_trips(&t)?;
        round_trips(&h)?;
        round_trips(&StringMsg { data: s })?;
        round_trips(&p.position)?;
        round_trips(&p.orientation)?;
        round_trips(&p)?;
        round_trips(&v)?;
        round_trips(&pc)?;
        round_trips(&PoseStamped { header: h, pose: p })?;
    }

    #[test]
    fn joint_state_round_trips(js in joint_state()) {
        round_trips(&js)?;
    }

    #[test]
    fn vision_types_round_trip(
        d in detection(), more in prop::collection::vec(detection(), 0..3), h in header(),
    ) {
        round_trips(&d.bbox)?;
        for r in &d.results {
            round_trips(&r.hypothesis)?;
            round_trips(r)?;
        }
        round_trips(&d)?;
        round_trips(&Detection3DArray { header: h, detections: more })?;
    }

    #[test]
    fn attachment_round_trips(seq in any::<i64>(), ts in any::<i64>(), gid in any::<[u8; 16]>()) {
        let a = Attachment { sequence_number: seq, source_timestamp_ns: ts, source_gid: gid };
        prop_assert_eq!(Attachment::decode(&a.encode()), Ok(a));
    }
}

/// Runs every decoder on `bytes`; the only requirement is that none panics.
fn decode_all(bytes: &[u8]) {
    let l = Limits::DEFAULT;
    let _ = decode::<Time>(bytes, l);
    let _ = decode::<Header>(bytes, l);
    let _ = decode::<StringMsg>(bytes, l);
    let _ = decode::<JointState>(bytes, l);
    let _ = decode::<Point>(bytes, l);
    let _ = decode::<Vector3>(bytes, l);
    let _ = decode::<Quaternion>(bytes, l);
    let _ = decode::<Pose>(bytes, l);
    let _ = decode::<PoseStamped>(bytes, l);
    let _ = decode::<PoseWithCovariance>(bytes, l);
    let _ = decode::<ObjectHypothesis>(bytes, l);
    let _ = decode::<ObjectHypothesisWithPose>(bytes, l);
    let _ = decode::<BoundingBox3D>(bytes, l);
    let _ = decode::<Detection3D>(bytes, l);
    let _ = decode::<Detection3DArray>(bytes, l);
    let _ = Attachment::decode(bytes);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn random_bytes_never_panic(body in prop::collection::vec(any::<u8>(), 0..1024)) {
        decode_all(&body);
        let mut with_header = vec![0x00, 0x01, 0x00, 0x00];
        with_header.extend_from_slice(&body);
        decode_all(&with_header);
    }

    #[test]
    fn corrupted_messages_never_panic(
        d in detection(), js in joint_state(),
        flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        cut in any::<prop::sample::Index>(),
    ) {
        for mut bytes in [encode(&Detection3DArray { header: d.header.clone(), detections: vec![d] }),
                          encode(&js)] {
            for (at, value) in &flips {
                let i = at.index(bytes.len());
                bytes[i] = *value;
            }
            decode_all(&bytes);
            decode_all(&bytes[..cut.index(bytes.len())]);
        }
    }
}
