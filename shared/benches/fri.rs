//! FRI codec costs (criterion). Target: decode + encode of the full 7-joint monitoring
//! message ≤ 2 µs median with the release/bench profile (fat LTO, codegen-units = 1).
//!
//! Run: `cargo bench -p lbrgrasp-shared --bench fri`.

use criterion::{criterion_group, criterion_main, Criterion};
use lbrgrasp_shared::fri::{
    self, frame27, ClientCommandMode, Command, ConnectionQuality, ControlMode, DriveState,
    Monitoring, OperationMode, OverlayType, SafetyState, SessionState, Timestamp,
};
use std::hint::black_box;

/// The 468-byte monitoring message of docs/fri-protocol.md §2.8.
fn full_monitoring() -> Monitoring {
    let q = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7];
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
        measured_torque: Some(q),
        commanded_position: Some(q),
        commanded_torque: Some(q),
        external_torque: Some(q),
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

fn bench(c: &mut Criterion) {
    let m = full_monitoring();
    let mut buf = [0u8; fri::MAX_DATAGRAM_LEN];
    let n = fri::encode_monitoring(&m, &mut buf).expect("encode");
    assert_eq!(n, 468);
    let wire = buf[..n].to_vec();

    c.bench_function("fri/monitoring_encode_468B", |b| {
        b.iter(|| fri::encode_monitoring(black_box(&m), black_box(&mut buf)))
    });
    c.bench_function("fri/monitoring_decode_468B", |b| {
        b.iter(|| fri::decode_monitoring(black_box(&wire)))
    });
    c.bench_function("fri/monitoring_decode_plus_encode", |b| {
        b.iter(|| {
            let d = fri::decode_monitoring(black_box(&wire)).expect("decode");
            fri::encode_monitoring(black_box(&d), black_box(&mut buf))
        })
    });
    c.bench_function("fri/monitoring_decode_plus_encode_frame27", |b| {
        let mut fb = [0u8; fri::MAX_DATAGRAM_LEN];
        let fnn = frame27::encode_monitoring(&m, &mut fb).expect("encode");
        let framed = fb[..fnn].to_vec();
        b.iter(|| {
            let d = frame27::decode_monitoring(black_box(&framed)).expect("decode");
            frame27::encode_monitoring(black_box(&d), black_box(&mut fb))
        })
    });

    let cmd = Command {
        sequence_counter: 5,
        reflected_sequence_counter: 1000,
        joint_position: Some([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]),
        joint_torque: Some([0.0; 7]),
        wrench: None,
    };
    let cn = fri::encode_command(&cmd, &mut buf).expect("encode");
    let cwire = buf[..cn].to_vec();
    c.bench_function("fri/command_encode_144B", |b| {
        b.iter(|| fri::encode_command(black_box(&cmd), black_box(&mut buf)))
    });
    c.bench_function("fri/command_decode_144B", |b| {
        b.iter(|| fri::decode_command(black_box(&cwire)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
