//! Criterion benches of every dynamics algorithm on the built-in iiwa 14 at a generic state
//! (q_a of iiwa14-model.md with non-zero q̇, q̈). Run: `make bench` or
//! `cargo bench -p lbrgrasp-shared --bench dynamics`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use lbrgrasp_shared::dynamics::{
    coriolis, coriolis_matrix, flange_pose, forward_dynamics, forward_kinematics, gravity,
    jacobian, mass_matrix, rnea,
};
use lbrgrasp_shared::{JointVector, Model};

fn benches(c: &mut Criterion) {
    let m = Model::iiwa14();
    let q = JointVector::from_row_slice(&[0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2]);
    let qd = JointVector::from_row_slice(&[0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7]);
    let qdd = JointVector::from_row_slice(&[0.5, -0.4, 0.3, -0.2, 0.1, 0.0, -0.1]);
    let mut g = c.benchmark_group("dynamics");
    g.bench_function("rnea", |b| {
        b.iter(|| {
            rnea(
                black_box(&m),
                black_box(&q),
                black_box(&qd),
                black_box(&qdd),
            )
        })
    });
    g.bench_function("crba", |b| {
        b.iter(|| mass_matrix(black_box(&m), black_box(&q)))
    });
    g.bench_function("gravity", |b| {
        b.iter(|| gravity(black_box(&m), black_box(&q)))
    });
    g.bench_function("coriolis", |b| {
        b.iter(|| coriolis(black_box(&m), black_box(&q), black_box(&qd)))
    });
    g.bench_function("coriolis_matrix", |b| {
        b.iter(|| coriolis_matrix(black_box(&m), black_box(&q), black_box(&qd)))
    });
    g.bench_function("forward_dynamics", |b| {
        b.iter(|| {
            forward_dynamics(
                black_box(&m),
                black_box(&q),
                black_box(&qd),
                black_box(&qdd),
            )
        })
    });
    g.bench_function("forward_kinematics", |b| {
        b.iter(|| forward_kinematics(black_box(&m), black_box(&q)))
    });
    g.bench_function("flange_pose", |b| {
        b.iter(|| flange_pose(black_box(&m), black_box(&q)))
    });
    g.bench_function("jacobian", |b| {
        b.iter(|| jacobian(black_box(&m), black_box(&q)))
    });
    g.finish();
}

criterion_group!(dynamics, benches);
criterion_main!(dynamics);
