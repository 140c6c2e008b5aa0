//! Golden CDR bytes for every message type, derived by hand.
//!
//! Each expected buffer is spelled out field by field with its offset counted from the first
//! payload byte (after the 4-byte header `00 01 00 00`), and with every alignment pad written out
//! explicitly (`pad(n)`), so a wrong alignment rule in the encoder shows up as a mismatch. Each
//! golden is also decoded back to the value it came from.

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

/// A hand-built payload: header first, then pieces appended in order.
struct Golden(Vec<u8>);

impl Golden {
    fn new() -> Self {
        Self(vec![0x00, 0x01, 0x00, 0x00])
    }
    /// Payload bytes so far (without the header).
    fn at(&self) -> usize {
        self.0.len() - 4
    }
    fn raw(mut self, b: &[u8]) -> Self {
        self.0.extend_from_slice(b);
        self
    }
    fn u32(self, v: u32) -> Self {
        self.raw(&v.to_le_bytes())
    }
    fn i32(self, v: i32) -> Self {
        self.raw(&v.to_le_bytes())
    }
    fn f64(self, v: f64) -> Self {
        self.raw(&v.to_le_bytes())
    }
    fn pad(self, n: usize) -> Self {
        self.raw(&vec![0; n])
    }
    /// Asserts the payload offset reached, to keep the listing honest.
    fn check(self, offset: usize) -> Self {
        assert_eq!(self.at(), offset, "golden listing offset");
        self
    }
}

fn assert_golden<M: Message + PartialEq + std::fmt::Debug>(msg: &M, golden: Golden) {
    let bytes = encode(msg);
    assert_eq!(bytes, golden.0, "{}", M::type_name());
    assert_eq!(&decode::<M>(&golden.0, Limits::DEFAULT).unwrap(), msg);
}

fn stamp() -> Time {
    Time { sec: 1, nanosec: 2 }
}

/// A header with stamp (1 s, 2 ns) and an empty frame id: sec, nanosec, length 1, NUL
/// (13 bytes; what follows decides the padding).
fn empty_header_bytes(g: Golden) -> Golden {
    g.i32(1).u32(2).u32(1).raw(&[0])
}

#[test]
fn time() {
    // 0: sec, 4: nanosec.
    let g = Golden::new().i32(-5).u32(999_999_999).check(8);
    assert_golden(
        &Time {
            sec: -5,
            nanosec: 999_999_999,
        },
        g,
    );
}

#[test]
fn header() {
    // 0: sec 1_700_000_000 = 0x6553_f100, 4: nanosec 500_000_000 = 0x1dcd_6500,
    // 8: frame_id length 5 (4 letters + NUL), 12: "base\0", ends at 17.
    let g = Golden::new()
        .raw(&[0x00, 0xf1, 0x53, 0x65])
        .raw(&[0x00, 0x65, 0xcd, 0x1d])
        .raw(&[5, 0, 0, 0])
        .raw(b"base\0")
        .check(17);
    let msg = Header {
        stamp: Time {
            sec: 1_700_000_000,
            nanosec: 500_000_000,
        },
        frame_id: "base".into(),
    };
    assert_golden(&msg, g);
}

#[test]
fn string() {
    // 0: length 3 ("hi" + NUL), 4: "hi\0".
    let g = Golden::new().raw(&[3, 0, 0, 0]).raw(b"hi\0").check(7);
    assert_golden(&StringMsg { data: "hi".into() }, g);
}

#[test]
fn joint_state() {
    // 0: sec, 4: nanosec, 8: frame_id length 1, 12: NUL, 13: pad to 16 for the u32 count,
    // 16: name count 1, 20: length 3, 24: "A1\0", 27: pad to 28,
    // 28: position count 1, 32: 1.0 (already 8-aligned), 40: velocity count 0,
    // 44: effort count 1, 48: -2.5, ends at 56.
    let g = empty_header_bytes(Golden::new())
        .pad(3)
        .check(16)
        .u32(1)
        .u32(3)
        .raw(b"A1\0")
        .pad(1)
        .check(28)
        .u32(1)
        .raw(&[0, 0, 0, 0, 0, 0, 0xf0, 0x3f])
        .u32(0)
        .u32(1)
        .raw(&[0, 0, 0, 0, 0, 0, 0x04, 0xc0])
        .check(56);
    let msg = JointState {
        header: Header {
            stamp: stamp(),
            frame_id: String::new(),
        },
        name: vec!["A1".into()],
        position: vec![1.0],
        velocity: vec![],
        effort: vec![-2.5],
    };
    assert_golden(&msg, g);
}

#[test]
fn point_vector3_quaternion() {
    // Three or four float64 at 0, 8, 16 (, 24); no padding.
    let g = Golden::new()
        .raw(&[0, 0, 0, 0, 0, 0, 0xf0, 0x3f])
        .raw(&[0, 0, 0, 0, 0, 0, 0x00, 0x40])
        .raw(&[0, 0, 0, 0, 0, 0, 0x08, 0x40])
        .check(24);
    assert_golden(
        &Point {
            x: 1.0,
            y: 2.0,
            z: 3.0,
        },
        g,
    );
    let g = Golden::new().f64(0.5).f64(-0.5).f64(0.25).check(24);
    assert_golden(
        &Vector3 {
            x: 0.5,
            y: -0.5,
            z: 0.25,
        },
        g,
    );
    let g = Golden::new().f64(0.0).f64(0.0).f64(0.0).f64(1.0).check(32);
    assert_golden(&Quaternion::default(), g);
}

fn pose_bytes(g: Golden) -> Golden {
    // position (1, 2, 3), orientation (0, 0, 0, 1): seven float64.
    g.f64(1.0)
        .f64(2.0)
        .f64(3.0)
        .f64(0.0)
        .f64(0.0)
        .f64(0.0)
        .f64(1.0)
}

fn pose() -> Pose {
    Pose {
        position: Point {
            x: 1.0,
            y: 2.0,
            z: 3.0,
        },
        orientation: Quaternion::default(),
    }
}

#[test]
fn pose_and_pose_stamped() {
    assert_golden(&pose(), pose_bytes(Golden::new()).check(56));
    // 0: sec, 4: nanosec, 8: frame_id length 6, 12: "world\0", 18: pad to 24 for the first
    // float64, 24: the pose, ends at 80.
    let g = Golden::new()
        .i32(1)
        .u32(2)
        .u32(6)
        .raw(b"world\0")
        .pad(6)
        .check(24);
    let g = pose_bytes(g).check(80);
    let msg = PoseStamped {
        header: Header {
            stamp: stamp(),
            frame_id: "world".into(),
        },
        pose: pose(),
    };
    assert_golden(&msg, g);
}

#[test]
fn pose_with_covariance() {
    // 0: the pose (56 bytes), 56: 36 float64 with no length prefix, ends at 344.
    let mut covariance = [0.0; 36];
    covariance[0] = 1.0;
    covariance[35] = 2.0;
    let mut g = pose_bytes(Golden::new()).check(56).f64(1.0);
    for _ in 1..35 {
        g = g.f64(0.0);
    }
    let g = g.f64(2.0).check(344);
    assert_golden(
        &PoseWithCovariance {
            pose: pose(),
            covariance,
        },
        g,
    );
}

#[test]
fn object_hypothesis() {
    // 0: length 6, 4: "drill\0", 10: pad to 16, 16: score 0.9, ends at 24.
    let g = Golden::new()
        .u32(6)
        .raw(b"drill\0")
        .pad(6)
        .check(16)
        .raw(&[0xcd, 0xcc, 0xcc, 0xcc, 0xcc, 0xcc, 0xec, 0x3f])
        .check(24);
    let msg = ObjectHypothesis {
        class_id: "drill".into(),
        score: 0.9,
    };
    assert_golden(&msg, g);
}

/// The bounding box of these goldens: centre [`pose_bytes`], size (0.1, 0.2, 0.3); 80 bytes.
fn bbox_bytes(g: Golden) -> Golden {
    pose_bytes(g).f64(0.1).f64(0.2).f64(0.3)
}

fn zeros_f64(g: Golden, n: usize) -> Golden {
    (0..n).fold(g, |g, _| g.f64(0.0))
}

#[test]
fn object_hypothesis_with_pose() {
    // 0: length 2, 4: "a\0", 6: pad to 8, 8: score 1.0, 16: pose, 72: covariance (all zero),
    // ends at 360.
    let g = Golden::new().u32(2).raw(b"a\0").pad(2).f64(1.0).check(16);
    let g = zeros_f64(pose_bytes(g).check(72), 36).check(360);
    let msg = ObjectHypothesisWithPose {
        hypothesis: ObjectHypothesis {
            class_id: "a".into(),
            score: 1.0,
        },
        pose: PoseWithCovariance {
            pose: pose(),
            covariance: [0.0; 36],
        },
    };
    assert_golden(&msg, g);
}

#[test]
fn bounding_box_3d() {
    // 0: centre pose, 56: size, ends at 80.
    let g = bbox_bytes(Golden::new()).check(80);
    let msg = BoundingBox3D {
        center: pose(),
        size: Vector3 {
            x: 0.1,
            y: 0.2,
            z: 0.3,
        },
    };
    assert_golden(&msg, g);
}

fn detection() -> Detection3D {
    Detection3D {
        header: Header {
            stamp: stamp(),
            frame_id: String::new(),
        },
        results: vec![ObjectHypothesisWithPose {
            hypothesis: ObjectHypothesis {
                class_id: "x".into(),
                score: 0.5,
            },
            pose: PoseWithCovariance {
                pose: pose(),
                covariance: [0.0; 36],
            },
        }],
        bbox: BoundingBox3D {
            center: pose(),
            size: Vector3 {
                x: 0.1,
                y: 0.2,
                z: 0.3,
            },
        },
        id: "t1".into(),
    }
}

#[test]
fn detection_3d() {
    // 0: sec, 4: nanosec, 8: frame_id length 1, 12: NUL, 13: pad to 16, 16: results count 1,
    // 20: class_id length 2, 24: "x\0", 26: pad to 32, 32: score, 40: pose, 96: covariance,
    // 384: bbox centre, 440: bbox size, 464: id length 3, 468: "t1\0", ends at 471.
    let g = empty_header_bytes(Golden::new())
        .pad(3)
        .u32(1)
        .u32(2)
        .raw(b"x\0")
        .pad(6)
        .check(32)
        .f64(0.5);
    let g = zeros_f64(pose_bytes(g).check(96), 36).check(384);
    let g = bbox_bytes(g).check(464).u32(3).raw(b"t1\0").check(471);
    assert_golden(&detection(), g);
}

#[test]
fn detection_3d_array() {
    // 0: sec, 4: nanosec, 8: frame_id length 4, 12: "cam\0", 16: detections count 1,
    // 20: detection's sec, 24: nanosec, 28: frame_id length 1, 32: NUL, 33: pad to 36,
    // 36: results count 0, 40: bbox (already 8-aligned), 120: id length 1, 124: NUL, ends at 125.
    let g = Golden::new()
        .i32(1)
        .u32(2)
        .u32(4)
        .raw(b"cam\0")
        .u32(1)
        .check(20);
    let g = empty_header_bytes(g).pad(3).u32(0).check(40);
    let g = bbox_bytes(g).check(120).u32(1).raw(&[0]).check(125);
    let mut det = detection();
    det.results.clear();
    det.id.clear();
    let msg = Detection3DArray {
        header: Header {
            stamp: stamp(),
            frame_id: "cam".into(),
        },
        detections: vec![det],
    };
    assert_golden(&msg, g);
}
