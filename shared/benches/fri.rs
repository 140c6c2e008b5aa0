//! FRI codec costs (criterion). Target: decode + encode of the full 7-joint monitoring
//! message ≤ 2 µs median with the release/bench profile (fat LTO, codegen-units = 1).
//!
//! Run: `cargo bench -p lbrgrasp-shared --bench fri`.

use criterion::{criterion_group, criterion_main, Criterion};
use lbrgrasp_shared::fri::testing::full_monitoring;
use lbrgrasp_shared::fri::{self, frame27, Command};
use std::hint::black_box;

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
