//! IPC payloads: fixed-size strings, validation of outside input, and the byte layout that Python
//! `ctypes` peers mirror (examples/vision_node.py pins the same offsets).
// One validation test per payload reads best as a single list of cases.
#![allow(clippy::too_many_lines)]

use core::mem::{align_of, offset_of, size_of};
use lbrgrasp_shared::msg::*;

fn pose() -> ObjectPose {
    ObjectPose {
        query_id: 3,
        capture_ns: 1_000,
        position: [0.5, -0.1, 0.05],
        orientation: [1.0, 0.0, 0.0, 0.0],
        confidence: 0.9,
        label: Phrase::new("orange drill").unwrap(),
    }
}

#[test]
fn fixed_str_round_trip_and_capacity() {
    let s = Phrase::new("orange drill").unwrap();
    assert_eq!(s.as_str().unwrap(), "orange drill");
    assert_eq!(s.len, 12);
    // NUL-terminated: every byte after len is zero.
    assert!(s.bytes[12..].iter().all(|b| *b == 0));

    let max = "x".repeat(PHRASE_MAX);
    assert_eq!(Phrase::new(&max).unwrap().as_str().unwrap(), max);
    let over = "x".repeat(PHRASE_MAX + 1);
    assert_eq!(
        Phrase::new(&over),
        Err(MsgError::StringTooLong {
            len: 64,
            max: PHRASE_MAX
        })
    );
    assert_eq!(Phrase::new("a\0b"), Err(MsgError::InteriorNul));

    let long_cmd = "y".repeat(COMMAND_MAX);
    assert!(CommandText::new(&long_cmd).is_ok());
    assert!(CommandText::new(&(long_cmd + "y")).is_err());

    // Multi-byte UTF-8 survives; truncation stays on a character boundary.
    let u = Phrase::new("grüner Würfel").unwrap();
    assert_eq!(u.as_str().unwrap(), "grüner Würfel");
    let t = Phrase::new_truncated(&"ü".repeat(40));
    assert_eq!(t.as_str().unwrap(), "ü".repeat(31));
}

#[test]
fn fixed_str_rejects_corrupt_input() {
    let mut s = Phrase::new("abc").unwrap();
    s.len = 64;
    assert!(matches!(s.as_str(), Err(MsgError::StringTooLong { .. })));
    s.len = u32::MAX;
    assert!(matches!(s.as_str(), Err(MsgError::StringTooLong { .. })));
    let mut s = Phrase::new("abc").unwrap();
    s.bytes[1] = 0xFF;
    assert_eq!(s.as_str(), Err(MsgError::InvalidUtf8));
    s.bytes[1] = 0;
    assert_eq!(s.as_str(), Err(MsgError::InteriorNul));
    assert_eq!(
        Phrase::new("  ").unwrap().validate_non_empty(),
        Err(MsgError::EmptyString)
    );
}

#[test]
fn object_pose_validation() {
    assert_eq!(pose().validate(), Ok(()));
    let mut p = pose();
    p.position[1] = f64::NAN;
    assert_eq!(p.validate(), Err(MsgError::NonFinite("position")));
    let mut p = pose();
    p.orientation[3] = f64::INFINITY;
    assert_eq!(p.validate(), Err(MsgError::NonFinite("orientation")));
    let mut p = pose();
    p.orientation = [0.9, 0.0, 0.0, 0.0];
    assert!(matches!(p.validate(), Err(MsgError::NotUnitQuaternion(_))));
    let mut p = pose();
    p.orientation = [0.0; 4];
    assert!(matches!(p.validate(), Err(MsgError::NotUnitQuaternion(_))));
    let mut p = pose();
    p.confidence = 1.5;
    assert_eq!(p.validate(), Err(MsgError::OutOfRange("confidence")));
    let mut p = pose();
    p.position[0] = 11.0;
    assert_eq!(p.validate(), Err(MsgError::OutOfRange("position")));
    let mut p = pose();
    p.label = Phrase::empty();
    assert_eq!(p.validate(), Err(MsgError::EmptyString));
    // A slightly denormalised quaternion from a float pipeline is accepted.
    let mut p = pose();
    let a = 0.3_f64;
    p.orientation = [a.cos() * 1.0004, 0.0, 0.0, a.sin() * 1.0004];
    assert_eq!(p.validate(), Ok(()));
}

#[test]
fn query_command_status_gripper_validation() {
    let q = VisionQuery::track(7, "blue block").unwrap();
    assert_eq!(q.validate(), Ok(()));
    assert_eq!(q.phrase.as_str().unwrap(), "blue block");
    let mut bad = q;
    bad.action = 9;
    assert_eq!(bad.validate(), Err(MsgError::UnknownCode("action", 9)));
    let mut bad = q;
    bad.reserved = 1;
    assert_eq!(bad.validate(), Err(MsgError::ReservedNotZero));
    let mut stop = q;
    stop.action = VisionQuery::ACTION_STOP;
    stop.phrase = Phrase::empty();
    assert_eq!(stop.validate(), Ok(()));
    let mut empty = q;
    empty.phrase = Phrase::empty();
    assert_eq!(empty.validate(), Err(MsgError::EmptyString));

    let c = PlannerCommand::new(1, "Please grasp the orange drill").unwrap();
    assert_eq!(c.validate(), Ok("Please grasp the orange drill"));
    assert_eq!(
        PlannerCommand::new(0, "x").unwrap().validate(),
        Err(MsgError::OutOfRange("seq"))
    );

    let mut s = PlannerStatus {
        state: TaskStateCode::Failed as u32,
        failure: FailureCode::Unreachable as u32,
        ..Default::default()
    };
    assert_eq!(
        s.validate(),
        Ok((TaskStateCode::Failed, FailureCode::Unreachable))
    );
    s.state = 42;
    assert_eq!(s.validate(), Err(MsgError::UnknownCode("state", 42)));
    s.state = 0;
    s.failure = 99;
    assert_eq!(s.validate(), Err(MsgError::UnknownCode("failure", 99)));
    for c in 0..=8 {
        assert_eq!(TaskStateCode::try_from(c).unwrap() as u32, c);
    }
    for c in 0..=9 {
        assert_eq!(FailureCode::try_from(c).unwrap() as u32, c);
    }
    assert!(FailureCode::try_from(10).is_err());

    let g = GripperCommand {
        seq: 1,
        action: GripperCommand::CLOSE,
        reserved: 0,
        width_m: 0.04,
        force_n: 40.0,
    };
    assert_eq!(g.validate(), Ok(()));
    assert!(GripperCommand { action: 2, ..g }.validate().is_err());
    assert!(GripperCommand { width_m: -0.1, ..g }.validate().is_err());
    assert!(GripperCommand {
        force_n: f64::NAN,
        ..g
    }
    .validate()
    .is_err());

    let gs = GripperState {
        seq: 3,
        command_seq: 1,
        status: GripperState::EMPTY,
        reserved: 0,
        width_m: 0.0,
    };
    assert_eq!(gs.validate(), Ok(()));
    assert_eq!(
        GripperState { status: 4, ..gs }.validate(),
        Err(MsgError::UnknownCode("status", 4))
    );
    assert!(GripperState { reserved: 1, ..gs }.validate().is_err());
    assert!(GripperState {
        width_m: f64::NAN,
        ..gs
    }
    .validate()
    .is_err());
    assert!(GripperState { width_m: 0.6, ..gs }.validate().is_err());

    let mut cs = ControllerState::default();
    assert_eq!(cs.validate(), Ok(()));
    cs.qd[6] = f64::NEG_INFINITY;
    assert_eq!(cs.validate(), Err(MsgError::NonFinite("qd")));
}

/// The byte layout is the cross-language contract (Python ctypes in examples/vision_node.py).
#[test]
fn layout_is_pinned() {
    assert_eq!(size_of::<Phrase>(), 68);
    assert_eq!(align_of::<Phrase>(), 4);
    assert_eq!(offset_of!(VisionQuery, query_id), 0);
    assert_eq!(offset_of!(VisionQuery, action), 8);
    assert_eq!(offset_of!(VisionQuery, phrase), 16);
    assert_eq!(size_of::<VisionQuery>(), 88);
    assert_eq!(offset_of!(ObjectPose, capture_ns), 8);
    assert_eq!(offset_of!(ObjectPose, position), 16);
    assert_eq!(offset_of!(ObjectPose, orientation), 40);
    assert_eq!(offset_of!(ObjectPose, confidence), 72);
    assert_eq!(offset_of!(ObjectPose, label), 80);
    assert_eq!(size_of::<ObjectPose>(), 152);
    assert_eq!(align_of::<ObjectPose>(), 8);
    assert_eq!(size_of::<PlannerCommand>(), 272);
    assert_eq!(size_of::<GripperCommand>(), 32);
    assert_eq!(offset_of!(GripperState, status), 16);
    assert_eq!(offset_of!(GripperState, width_m), 24);
    assert_eq!(size_of::<GripperState>(), 32);
}

#[test]
fn payloads_round_trip_through_bytes() {
    // What iceoryx2 does: the receiver reads the sender's bytes in place. A copy through a byte
    // buffer must reproduce the value exactly and keep it valid.
    let p = pose();
    let mut buf = [0u8; size_of::<ObjectPose>()];
    // SAFETY: ObjectPose is repr(C), Copy and made only of integers/floats/byte arrays.
    unsafe {
        core::ptr::copy_nonoverlapping(
            (&p as *const ObjectPose).cast::<u8>(),
            buf.as_mut_ptr(),
            buf.len(),
        );
    }
    // SAFETY: buf holds the bytes of a valid ObjectPose; read_unaligned tolerates alignment.
    let back: ObjectPose = unsafe { core::ptr::read_unaligned(buf.as_ptr().cast()) };
    assert_eq!(back, p);
    assert_eq!(back.validate(), Ok(()));
    assert_eq!(back.label.as_str().unwrap(), "orange drill");
}
