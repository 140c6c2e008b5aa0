//! Incoming samples: ROS 2 messages from the network checked and turned into iceoryx2 payloads.
//! Pure functions, no I/O; every refusal is a [`DropReason`] reason that the bridge counts.
//!
//! - `std_msgs/msg/String` on the command topic → `planner/command` ([`command_text`]): the text
//!   must be non-empty and fit a `PlannerCommand` (255 bytes).
//! - `vision_msgs/msg/Detection3DArray` on the detections topic → `vision/object_pose`
//!   ([`detections_to_poses`]): per detection its best-scoring hypothesis becomes one
//!   `ObjectPose` with `label` = the hypothesis' `class_id` (the object phrase), `position` and
//!   `orientation` from its pose (quaternion reordered from ROS `x y z w` to `w x y z`),
//!   `confidence` = `score`, `query_id` = the id of the query being answered, and `capture_ns`
//!   = the detection's header stamp (the array's when the detection's is zero) mapped from UTC
//!   to this host's CLOCK_MONOTONIC. A detection is dropped when its class id is empty or is not
//!   the phrase of the current query (unknown label), its frame is not the base frame, its
//!   stamp is missing, too old or in the future, or its pose fails `ObjectPose::validate`
//!   (NaN, a non-unit quaternion, out of range, score outside `[0, 1]`).

use lbrgrasp_shared::msg::{
    MsgError, ObjectPose, Phrase, PlannerCommand, VisionQuery, COMMAND_MAX, PHRASE_MAX,
};
use lbrgrasp_shared::time::MonoNs;

use crate::clock::UtcClock;
use crate::ros2::cdr::{DecodeError, Limits};
use crate::ros2::msg::builtin_interfaces::Time;
use crate::ros2::msg::decode;
use crate::ros2::msg::std_msgs::StringMsg;
use crate::ros2::msg::vision_msgs::{Detection3D, Detection3DArray, ObjectHypothesisWithPose};

/// Why an incoming sample (or one detection of it) was not forwarded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum DropReason {
    /// Not valid CDR of the topic's type (truncated, bad header, bad string, trailing bytes).
    BadCdr,
    /// A sequence or string over its cap, or more detections than `limits.max_detections`.
    TooLarge,
    /// A NaN or infinite value.
    NonFinite,
    /// A quaternion that is not unit length.
    NonUnitQuaternion,
    /// A position or score out of range.
    OutOfRange,
    /// An empty class id or command text.
    Empty,
    /// A class id that is not the phrase of the current query (or no query is current).
    UnknownLabel,
    /// A detection in another frame than the base frame.
    WrongFrame,
    /// A missing, too old or future stamp.
    BadStamp,
    /// A detection without hypotheses.
    NoHypothesis,
    /// The incoming queue was full (a flood).
    QueueFull,
}

impl DropReason {
    /// Every reason, in the order of the counters line.
    pub const ALL: [DropReason; 11] = [
        Self::BadCdr,
        Self::TooLarge,
        Self::NonFinite,
        Self::NonUnitQuaternion,
        Self::OutOfRange,
        Self::Empty,
        Self::UnknownLabel,
        Self::WrongFrame,
        Self::BadStamp,
        Self::NoHypothesis,
        Self::QueueFull,
    ];

    /// The counter's name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::BadCdr => "bad_cdr",
            Self::TooLarge => "too_large",
            Self::NonFinite => "non_finite",
            Self::NonUnitQuaternion => "non_unit_quaternion",
            Self::OutOfRange => "out_of_range",
            Self::Empty => "empty",
            Self::UnknownLabel => "unknown_label",
            Self::WrongFrame => "wrong_frame",
            Self::BadStamp => "bad_stamp",
            Self::NoHypothesis => "no_hypothesis",
            Self::QueueFull => "queue_full",
        }
    }
}

impl From<&DecodeError> for DropReason {
    fn from(e: &DecodeError) -> Self {
        match e {
            DecodeError::StringTooLong { .. }
            | DecodeError::SequenceTooLong { .. }
            | DecodeError::SequenceExceedsPayload { .. } => Self::TooLarge,
            _ => Self::BadCdr,
        }
    }
}

impl From<MsgError> for DropReason {
    fn from(e: MsgError) -> Self {
        match e {
            MsgError::NonFinite(_) => Self::NonFinite,
            MsgError::NotUnitQuaternion(_) => Self::NonUnitQuaternion,
            MsgError::EmptyString => Self::Empty,
            MsgError::StringTooLong { .. } => Self::TooLarge,
            _ => Self::OutOfRange,
        }
    }
}

/// The text of a command sample.
///
/// # Errors
/// [`DropReason::BadCdr`], [`DropReason::TooLarge`] (over 255 bytes) or [`DropReason::Empty`].
pub fn command_text(payload: &[u8]) -> Result<String, DropReason> {
    let limits = Limits {
        max_sequence_len: 0,
        max_string_len: u32::try_from(COMMAND_MAX).unwrap_or(u32::MAX),
    };
    let msg: StringMsg = decode(payload, limits).map_err(|e| DropReason::from(&e))?;
    let text = msg.data.trim();
    if text.is_empty() {
        return Err(DropReason::Empty);
    }
    // Checked here so that the caller's PlannerCommand::new cannot fail on the text.
    PlannerCommand::new(1, text).map_err(DropReason::from)?;
    Ok(text.to_owned())
}

/// What a detection is checked against.
#[derive(Debug, Clone, Copy)]
pub struct DetectionContext<'a> {
    /// The query being answered (`None`: nothing is asked, every label is unknown).
    pub query: Option<&'a VisionQuery>,
    /// The frame detections must be in.
    pub base_frame: &'a str,
    /// UTC ↔ monotonic mapping.
    pub clock: &'a UtcClock,
    /// Now on CLOCK_MONOTONIC.
    pub now: MonoNs,
    /// Largest accepted stamp lead over `now`, ns.
    pub max_lead_ns: u64,
    /// Largest accepted stamp age, ns.
    pub max_age_ns: u64,
    /// Largest accepted number of detections in one array.
    pub max_detections: u32,
}

/// The CDR caps for a detection array: strings no longer than a phrase could be (frame ids
/// and tracking ids included), at most `max_detections` elements per sequence.
#[must_use]
pub fn detection_limits(max_detections: u32) -> Limits {
    Limits {
        max_sequence_len: max_detections,
        max_string_len: 255,
    }
}

/// Decodes one array; `Err` drops the whole sample.
///
/// # Errors
/// [`DropReason::BadCdr`] or [`DropReason::TooLarge`].
pub fn decode_detections(
    payload: &[u8],
    max_detections: u32,
) -> Result<Detection3DArray, DropReason> {
    decode::<Detection3DArray>(payload, detection_limits(max_detections))
        .map_err(|e| DropReason::from(&e))
}

/// The poses of a decoded array and the reason for every detection that was dropped.
#[must_use]
pub fn detections_to_poses(
    array: &Detection3DArray,
    ctx: &DetectionContext<'_>,
) -> (Vec<ObjectPose>, Vec<DropReason>) {
    let mut poses = Vec::new();
    let mut drops = Vec::new();
    for d in &array.detections {
        match detection_to_pose(array, d, ctx) {
            Ok(p) => poses.push(p),
            Err(e) => drops.push(e),
        }
    }
    (poses, drops)
}

fn best_hypothesis(d: &Detection3D) -> Option<&ObjectHypothesisWithPose> {
    d.results.iter().fold(None, |best, h| match best {
        Some(b) if b.hypothesis.score >= h.hypothesis.score => Some(b),
        _ => Some(h),
    })
}

fn detection_to_pose(
    array: &Detection3DArray,
    d: &Detection3D,
    ctx: &DetectionContext<'_>,
) -> Result<ObjectPose, DropReason> {
    let h = best_hypothesis(d).ok_or(DropReason::NoHypothesis)?;
    let label = h.hypothesis.class_id.as_str();
    if label.is_empty() {
        return Err(DropReason::Empty);
    }
    if label.len() > PHRASE_MAX {
        return Err(DropReason::TooLarge);
    }
    let query = ctx
        .query
        .filter(|q| q.action == VisionQuery::ACTION_TRACK)
        .filter(|q| q.phrase.as_str().is_ok_and(|p| p == label))
        .ok_or(DropReason::UnknownLabel)?;
    let header = if d.header.stamp == Time::default() {
        &array.header
    } else {
        &d.header
    };
    let frame = if d.header.frame_id.is_empty() {
        &array.header.frame_id
    } else {
        &d.header.frame_id
    };
    if frame != ctx.base_frame {
        return Err(DropReason::WrongFrame);
    }
    let capture = capture_time(header.stamp, ctx)?;
    let p = h.pose.pose;
    let pose = ObjectPose {
        query_id: query.query_id,
        capture_ns: capture.as_nanos(),
        position: [p.position.x, p.position.y, p.position.z],
        orientation: [
            p.orientation.w,
            p.orientation.x,
            p.orientation.y,
            p.orientation.z,
        ],
        confidence: h.hypothesis.score,
        label: Phrase::new(label).map_err(DropReason::from)?,
    };
    pose.validate()?;
    Ok(pose)
}

/// The monotonic capture time of a stamp, within the accepted window around now.
fn capture_time(stamp: Time, ctx: &DetectionContext<'_>) -> Result<MonoNs, DropReason> {
    if stamp == Time::default() || !stamp.is_normalized() {
        return Err(DropReason::BadStamp);
    }
    let t = ctx
        .clock
        .monotonic(stamp.as_nanos())
        .ok_or(DropReason::BadStamp)?;
    let lead_ok = t.as_nanos() <= ctx.now.as_nanos().saturating_add(ctx.max_lead_ns);
    let age_ok = ctx.now.as_nanos().saturating_sub(t.as_nanos()) <= ctx.max_age_ns;
    if lead_ok && age_ok {
        Ok(t)
    } else {
        Err(DropReason::BadStamp)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros2::msg::encode;
    use crate::ros2::msg::geometry_msgs::{Point, Pose, PoseWithCovariance, Quaternion};
    use crate::ros2::msg::std_msgs::Header;
    use crate::ros2::msg::vision_msgs::ObjectHypothesis;

    const NOW: MonoNs = MonoNs(100_000_000_000);
    const OFFSET: i128 = 1_700_000_000_000_000_000;

    fn detection(label: &str, score: f64, x: f64) -> Detection3D {
        Detection3D {
            results: vec![ObjectHypothesisWithPose {
                hypothesis: ObjectHypothesis {
                    class_id: label.into(),
                    score,
                },
                pose: PoseWithCovariance {
                    pose: Pose {
                        position: Point { x, y: 0.1, z: 0.2 },
                        orientation: Quaternion::default(),
                    },
                    covariance: [0.0; 36],
                },
            }],
            ..Detection3D::default()
        }
    }

    fn array(dets: Vec<Detection3D>) -> Detection3DArray {
        let stamp = Time::from_nanos(i64::try_from(i128::from(NOW.0) + OFFSET).unwrap()).unwrap();
        Detection3DArray {
            header: Header {
                stamp,
                frame_id: "lbr_link_0".into(),
            },
            detections: dets,
        }
    }

    fn run(a: &Detection3DArray) -> (Vec<ObjectPose>, Vec<DropReason>) {
        let clock = UtcClock::with_offset(OFFSET);
        let q = VisionQuery::track(5, "orange drill").unwrap();
        let ctx = DetectionContext {
            query: Some(&q),
            base_frame: "lbr_link_0",
            clock: &clock,
            now: NOW,
            max_lead_ns: 1_000_000_000,
            max_age_ns: 10_000_000_000,
            max_detections: 64,
        };
        detections_to_poses(a, &ctx)
    }

    #[test]
    fn a_good_detection_maps_label_pose_score_and_stamp() {
        let (poses, drops) = run(&array(vec![detection("orange drill", 0.9, 0.5)]));
        assert!(drops.is_empty(), "{drops:?}");
        let p = poses[0];
        assert_eq!(p.label.as_str(), Ok("orange drill"));
        assert_eq!(p.query_id, 5);
        assert_eq!(p.capture_ns, NOW.0);
        assert_eq!(p.position, [0.5, 0.1, 0.2]);
        assert_eq!(p.orientation, [1.0, 0.0, 0.0, 0.0]);
        assert_eq!(p.confidence, 0.9);
    }

    #[test]
    fn bad_detections_are_dropped_with_their_reason() {
        let mut nan = detection("orange drill", 0.9, f64::NAN);
        let mut skew = detection("orange drill", 0.9, 0.5);
        skew.results[0].pose.pose.orientation.w = 0.5;
        let mut other_frame = detection("orange drill", 0.9, 0.5);
        other_frame.header.frame_id = "camera".into();
        let mut old = detection("orange drill", 0.9, 0.5);
        old.header.stamp = Time { sec: 1, nanosec: 0 };
        nan.id = "nan".into();
        let (poses, drops) = run(&array(vec![
            nan,
            skew,
            detection("", 0.9, 0.5),
            detection("blue plier", 0.9, 0.5),
            detection("orange drill", 1.5, 0.5),
            other_frame,
            old,
            Detection3D::default(),
        ]));
        assert!(poses.is_empty(), "{poses:?}");
        assert_eq!(
            drops,
            [
                DropReason::NonFinite,
                DropReason::NonUnitQuaternion,
                DropReason::Empty,
                DropReason::UnknownLabel,
                DropReason::OutOfRange,
                DropReason::WrongFrame,
                DropReason::BadStamp,
                DropReason::NoHypothesis,
            ]
        );
    }

    #[test]
    fn truncated_and_huge_payloads_are_refused_whole() {
        let bytes = encode(&array(vec![detection("orange drill", 0.9, 0.5)]));
        for cut in 0..bytes.len() - 1 {
            assert!(decode_detections(&bytes[..cut], 64).is_err(), "cut {cut}");
        }
        let many = encode(&array(vec![detection("orange drill", 0.9, 0.5); 65]));
        assert_eq!(decode_detections(&many, 64), Err(DropReason::TooLarge));
        assert!(decode_detections(&bytes, 64).is_ok());
    }

    #[test]
    fn commands_must_be_text_of_a_command() {
        let ok = encode(&StringMsg {
            data: " Please grasp the orange drill ".into(),
        });
        assert_eq!(
            command_text(&ok).as_deref(),
            Ok("Please grasp the orange drill")
        );
        let empty = encode(&StringMsg { data: "  ".into() });
        assert_eq!(command_text(&empty), Err(DropReason::Empty));
        let long = encode(&StringMsg {
            data: "x".repeat(300),
        });
        assert_eq!(command_text(&long), Err(DropReason::TooLarge));
        assert_eq!(command_text(&ok[..ok.len() - 3]), Err(DropReason::BadCdr));
    }
}
