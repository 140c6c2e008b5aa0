//! Analytic IK costs: one (GC, ψ) solve, the interval analysis of one branch and of all
//! eight, the forward map q → (GC, ψ), and the nearest-solution search.

use criterion::{criterion_group, criterion_main, Criterion};
use lbrgrasp_planner::ik::{self, Gc};
use lbrgrasp_shared::model::JointVector;
use nalgebra::Isometry3;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let qa = JointVector::from([0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2]);
    let pose = ik::fk(&qa);
    let tcp = Isometry3::identity();
    let (gc, psi) = ik::arm_angle(&qa).expect("regular q");
    let mut g = c.benchmark_group("ik");
    g.bench_function("solve_one_gc_psi", |b| {
        b.iter(|| ik::solve(black_box(&pose), &tcp, gc, black_box(psi)))
    });
    g.bench_function("solve_all_8_gc", |b| {
        b.iter(|| ik::solve_all(black_box(&pose), &tcp, black_box(psi)))
    });
    g.bench_function("feasible_psi_one_gc", |b| {
        b.iter(|| ik::feasible_psi(black_box(&pose), &tcp, Gc::ALL[4]))
    });
    g.bench_function("feasible_psi_all_8_gc", |b| {
        b.iter(|| ik::feasible_psi_all(black_box(&pose), &tcp))
    });
    g.bench_function("arm_angle", |b| b.iter(|| ik::arm_angle(black_box(&qa))));
    g.bench_function("nearest", |b| {
        b.iter(|| ik::nearest(black_box(&pose), &tcp, black_box(&qa)))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
