//! Interoperability with an independent implementation: `rosbags` (Python) decodes the crate's
//! payloads and serialises what it read, and the bytes must come back unchanged; it also computes
//! each type's RIHS01 hash, which must equal the crate's. Skipped with a printed reason where
//! python3 or rosbags is not installed.

use std::io::Write as _;
use std::process::{Command, Stdio};

use lbrgrasp_bridge::ros2::msg::builtin_interfaces::Time;
use lbrgrasp_bridge::ros2::msg::geometry_msgs::{
    Point, Pose, PoseStamped, PoseWithCovariance, Quaternion, Vector3,
};
use lbrgrasp_bridge::ros2::msg::sensor_msgs::JointState;
use lbrgrasp_bridge::ros2::msg::std_msgs::{Header, StringMsg};
use lbrgrasp_bridge::ros2::msg::vision_msgs::{
    BoundingBox3D, Detection3D, Detection3DArray, ObjectHypothesis, ObjectHypothesisWithPose,
};
use lbrgrasp_bridge::ros2::msg::{encode, Message};

fn line<M: Message>(msg: &M) -> String {
    let hex: String = encode(msg).iter().map(|b| format!("{b:02x}")).collect();
    format!("{} {hex} {}", M::type_name(), M::type_hash())
}

fn header(frame: &str) -> Header {
    Header {
        stamp: Time {
            sec: 1_766_000_000,
            nanosec: 123_456_789,
        },
        frame_id: frame.into(),
    }
}

fn pose() -> Pose {
    Pose {
        position: Point {
            x: 0.6,
            y: -0.1,
            z: 0.25,
        },
        orientation: Quaternion {
            x: 0.0,
            y: 1.0,
            z: 0.0,
            w: 0.0,
        },
    }
}

fn samples() -> Vec<String> {
    let joints = JointState {
        header: header("lbr_link_0"),
        name: (1..=7).map(|i| format!("A{i}")).collect(),
        position: vec![0.1, -0.2, 0.3, -1.4, 0.5, 0.6, -0.7],
        velocity: vec![0.0; 7],
        effort: vec![1.5, -2.5, 0.25, 4.0, 0.0, -0.125, 3.0],
    };
    let mut covariance = [0.0; 36];
    covariance[0] = 1e-4;
    let detection = Detection3D {
        header: header("camera"),
        results: vec![ObjectHypothesisWithPose {
            hypothesis: ObjectHypothesis {
                class_id: "orange drill".into(),
                score: 0.93,
            },
            pose: PoseWithCovariance {
                pose: pose(),
                covariance,
            },
        }],
        bbox: BoundingBox3D {
            center: pose(),
            size: Vector3 {
                x: 0.2,
                y: 0.07,
                z: 0.25,
            },
        },
        id: "7".into(),
    };
    vec![
        line(&joints),
        line(&PoseStamped {
            header: header("lbr_link_0"),
            pose: pose(),
        }),
        line(&StringMsg {
            data: "Please grasp the orange drill".into(),
        }),
        line(&Detection3DArray {
            header: header("camera"),
            detections: vec![detection.clone(), detection],
        }),
    ]
}

#[test]
fn rosbags_reads_our_bytes_writes_them_back_and_agrees_on_the_hash() {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/rosbags_interop.py");
    let child = Command::new("python3")
        .arg(script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn();
    let Ok(mut child) = child else {
        println!("skipped: python3 not runnable");
        return;
    };
    let expected = samples();
    let input: Vec<String> = expected
        .iter()
        .map(|l| {
            l.rsplit_once(' ')
                .map_or(l.clone(), |(head, _)| head.to_owned())
        })
        .collect();
    child
        .stdin
        .take()
        .expect("stdin piped")
        .write_all(input.join("\n").as_bytes())
        .expect("write payloads");
    let out = child.wait_with_output().expect("script ran");
    if out.status.code() == Some(3) {
        println!("skipped: the rosbags Python package is not installed");
        return;
    }
    assert!(
        out.status.success(),
        "rosbags failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).expect("UTF-8 output");
    let got: Vec<&str> = text.lines().collect();
    assert_eq!(got, expected);
}
