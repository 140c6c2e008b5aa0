//! One full controller cycle without I/O: decode a full 7-joint monitoring datagram (the 468-byte
//! layout of fri-protocol.md §2.8) → session state → clock → velocity estimate → reference
//! evaluation mid-segment → computed torque (RNEA) → supervisor → encode the torque command.
//! Target (DESIGN.md): ≤ 5 µs median. Run: `cargo bench -p lbrgrasp-controller --bench cycle`.
use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use lbrgrasp_controller::{Controller, ControllerConfig};
use lbrgrasp_shared::fri::{
    encode_monitoring, testing, Monitoring, SessionState, MAX_DATAGRAM_LEN,
};
use lbrgrasp_shared::traj::{Sample, Segment};
use lbrgrasp_shared::Model;
use std::hint::black_box;

const Q0: [f64; 7] = [0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2];

/// The full 468-byte message at cycle `k`, joints at `q`.
fn monitoring(k: u64, state: SessionState, q: [f64; 7]) -> Monitoring {
    let t = 1_700_000_000_000_000_000u64 + k * 1_000_000;
    let torque_mode = testing::torque_monitoring(k as u32, state, t, q);
    Monitoring {
        sequence_counter: torque_mode.sequence_counter,
        reflected_sequence_counter: k as u32,
        session_state: state,
        measured_position: Some(q),
        measured_torque: Some([1.0; 7]),
        commanded_position: Some(q),
        commanded_torque: Some([0.5; 7]),
        external_torque: Some([0.1; 7]),
        timestamp: torque_mode.timestamp,
        ipo_position: Some(q),
        ..testing::full_monitoring()
    }
}

fn bench(c: &mut Criterion) {
    let model = Model::iiwa14();
    let cfg = ControllerConfig::iiwa14(&model);
    let mut ctrl = Controller::new(&cfg, &model);
    let mut rx = [0u8; MAX_DATAGRAM_LEN];
    let mut tx = [0u8; MAX_DATAGRAM_LEN];
    let mut k = 0u64;
    let mut run = |ctrl: &mut Controller, state, q, seg: Option<&Segment>, k: &mut u64| {
        let n = encode_monitoring(&monitoring(*k, state, q), &mut rx).unwrap();
        *k += 1;
        ctrl.on_datagram(&rx[..n], seg, &mut tx).unwrap();
    };
    for _ in 0..10 {
        run(&mut ctrl, SessionState::CommandingWait, Q0, None, &mut k);
    }
    run(&mut ctrl, SessionState::CommandingActive, Q0, None, &mut k);
    let jerks = [
        [0.0; 7], [20.0; 7], [-20.0; 7], [-20.0; 7], [20.0; 7], [0.0; 7],
    ];
    let x0 = Sample {
        q: Q0,
        ..Sample::default()
    };
    let t0 = ctrl.now().as_nanos() + 2_000_000;
    let seg = Segment::integrate(1, t0, 100_000_000, &x0, &jerks).unwrap();
    run(
        &mut ctrl,
        SessionState::CommandingActive,
        Q0,
        Some(&seg),
        &mut k,
    );
    // Run into the middle of the segment, with the robot following the reference.
    for _ in 0..150 {
        let q = ctrl.reference().q;
        run(&mut ctrl, SessionState::CommandingActive, q, None, &mut k);
    }
    assert_eq!(ctrl.state().active_segment_id, 1);
    assert!(
        ctrl.reference().qd.iter().any(|v| v.abs() > 1e-3),
        "mid-motion"
    );
    let q = ctrl.reference().q;
    let n = encode_monitoring(&monitoring(k, SessionState::CommandingActive, q), &mut rx).unwrap();
    println!("monitoring datagram: {n} bytes");
    let datagram = rx;

    c.bench_function("controller_cycle_full", |b| {
        b.iter_batched_ref(
            || ctrl.clone(),
            |c| {
                let r = c.on_datagram(black_box(&datagram[..n]), None, &mut tx);
                black_box(r)
            },
            BatchSize::SmallInput,
        )
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
