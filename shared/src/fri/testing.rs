//! Hand-built FRI messages (feature `std`) for tests, benches and fault injection: the full
//! 468-byte monitoring message, and protobuf wire writers for bytes the codec itself will not
//! produce (wrong joint counts, unknown fields, malformed lengths).

use super::{
    ClientCommandMode, ConnectionQuality, ControlMode, DriveState, Monitoring, OperationMode,
    OverlayType, SafetyState, SessionState, Timestamp,
};
use std::vec::Vec;

/// A torque-mode monitoring message with what the controller reads every cycle: sequence `seq`,
/// `state`, excellent quality, 1 ms period, 7 joints measured and interpolated at `q` (rad),
/// time stamp `t_ns` (ns since the Unix epoch); everything else absent.
pub fn torque_monitoring(seq: u32, state: SessionState, t_ns: u64, q: [f64; 7]) -> Monitoring {
    Monitoring {
        sequence_counter: seq,
        session_state: state,
        quality: ConnectionQuality::Excellent,
        send_period_ms: 1,
        receive_multiplier: 1,
        number_of_joints: Some(7),
        measured_position: Some(q),
        timestamp: Some(Timestamp {
            sec: (t_ns / 1_000_000_000) as u32,
            nanosec: (t_ns % 1_000_000_000) as u32,
        }),
        ipo_position: Some(q),
        client_command_mode: Some(ClientCommandMode::Torque),
        ..Monitoring::default()
    }
}

/// The full 1.15 monitoring message of §2.8/§2.5 (468 B): robotInfo with 7 drive states, five
/// joint arrays, timestamp, connectionInfo with period and multiplier, ipoData with position,
/// mode, overlay and tracking performance. Joint `i` is at `0.1 · (i + 1)` rad.
pub fn full_monitoring() -> Monitoring {
    let q: [f64; 7] = core::array::from_fn(|i| 0.1 * (i as f64 + 1.0));
    Monitoring {
        sequence_counter: 1000,
        reflected_sequence_counter: 999,
        session_state: SessionState::CommandingActive,
        quality: ConnectionQuality::Excellent,
        send_period_ms: 1,
        receive_multiplier: 1,
        number_of_joints: Some(7),
        safety_state: Some(SafetyState::NormalOperation),
        drive_state: Some([DriveState::Active; 7]),
        operation_mode: Some(OperationMode::Automatic),
        control_mode: Some(ControlMode::JointImpedance),
        measured_position: Some(q),
        measured_torque: Some(q.map(|x| 10.0 * x)),
        commanded_position: Some(q),
        commanded_torque: Some(q.map(|x| -x)),
        external_torque: Some(q.map(|x| 0.5 * x)),
        // 5-byte and 4-byte varints, like the SDK vector (monitorData len 338).
        timestamp: Some(Timestamp {
            sec: 1_700_000_000,
            nanosec: 123_456_789,
        }),
        ipo_position: Some(q),
        client_command_mode: Some(ClientCommandMode::Torque),
        overlay_type: Some(OverlayType::Joint),
        tracking_performance: Some(1.0),
    }
}

/// Appends `v` as a protobuf base-128 varint.
pub fn push_varint(out: &mut Vec<u8>, mut v: u64) {
    loop {
        let b = (v & 0x7f) as u8;
        v >>= 7;
        if v == 0 {
            out.push(b);
            return;
        }
        out.push(b | 0x80);
    }
}

/// Appends field `field` as a length-delimited submessage holding `body`.
pub fn push_len_field(out: &mut Vec<u8>, field: u32, body: &[u8]) {
    push_varint(out, u64::from(field) << 3 | 2);
    push_varint(out, body.len() as u64);
    out.extend_from_slice(body);
}

/// Appends field `field` as a varint `v`.
pub fn push_varint_field(out: &mut Vec<u8>, field: u32, v: u64) {
    push_varint(out, u64::from(field) << 3);
    push_varint(out, v);
}
