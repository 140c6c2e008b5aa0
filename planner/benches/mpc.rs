//! One MP-TrajOpt step at N = 20 (issue 5): criterion median, plus p50/p99 from a plain loop
//! (criterion reports central estimates only), plus the levers of mp-trajopt.md §6.
//!
//! Cases: `first` = first step from rest (N = 20, no tolerance boxes); `mid` = a step in the
//! middle of a waypoint motion (N = 20, waypoint box imposed); `mid_coupled` = the same step
//! forced through the coupled 7-joint SOCP (table constraint active).

use criterion::{criterion_group, criterion_main, Criterion};
use lbrgrasp_planner::mpc::{Params, Planner, PlannerState, Table};
use lbrgrasp_shared::model::JointVector;
use nalgebra::Vector3;
use std::hint::black_box;
use std::time::Instant;

fn targets() -> (JointVector, JointVector, JointVector) {
    (
        JointVector::from([0.0, 0.3, 0.0, -1.2, 0.0, 0.8, 0.0]),
        JointVector::from([0.5, 0.5, 0.2, -1.0, 0.3, 0.9, 0.5]),
        JointVector::from([0.9, 0.6, 0.3, -0.8, 0.5, 1.0, 1.0]),
    )
}

/// A planner and the state before the step to measure.
fn setup(params: Params, mid: bool) -> (Planner, PlannerState) {
    let (from, wp, goal) = targets();
    let mut p = Planner::new(params).expect("planner");
    p.reset(&from, 0).expect("reset");
    p.set_targets(Some(&wp), &goal).expect("targets");
    if mid {
        // Step until the waypoint box is imposed while N is still N_max.
        for _ in 0..40 {
            let before = p.state();
            let r = p.step().expect("step");
            if r.waypoint_index.is_some() {
                return (p, before);
            }
        }
        panic!("waypoint box never imposed");
    }
    let s = p.state();
    (p, s)
}

/// CPU time of the whole process (all threads) in ms: independent of how busy the machine is.
fn process_cpu_ms() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant Linux supports.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 * 1e-6
}

/// (wall p50, wall p99, CPU p50, failed steps) over `n` replays of the same step, in ms.
fn percentiles(p: &mut Planner, s: &PlannerState, n: usize) -> (f64, f64, f64, usize) {
    let mut wall = Vec::with_capacity(n);
    let mut cpu = Vec::with_capacity(n);
    let mut failed = 0;
    for _ in 0..n {
        p.set_state(s);
        let c0 = process_cpu_ms();
        let t0 = Instant::now();
        // A solve can hit the time cap on a loaded machine; it is counted, not fatal.
        failed += usize::from(black_box(p.step()).is_err());
        wall.push(t0.elapsed().as_secs_f64() * 1e3);
        cpu.push(process_cpu_ms() - c0);
    }
    wall.sort_by(f64::total_cmp);
    cpu.sort_by(f64::total_cmp);
    (wall[n / 2], wall[(n * 99) / 100], cpu[n / 2], failed)
}

fn variants() -> Vec<(&'static str, Params, bool)> {
    let base = Params::iiwa14();
    let mut one_thread = base;
    one_thread.threads = 1;
    let mut loose = base;
    loose.solver.tol_gap = 1e-5;
    loose.solver.tol_feas = 1e-6;
    let mut no_equil = base;
    no_equil.solver.equilibrate = false;
    let mut coupled = base;
    coupled.table = Some(Table {
        z_min: -10.0,
        tcp_offset: Vector3::zeros(),
        activation_margin: 100.0,
        slack_weight: 1e3,
    });
    vec![
        ("first", base, false),
        ("mid", base, true),
        ("mid_1thread", one_thread, true),
        ("mid_loose_tol", loose, true),
        ("mid_no_equilibration", no_equil, true),
        ("mid_coupled", coupled, true),
    ]
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("mpc_step_n20");
    g.sample_size(50);
    for (name, params, mid) in variants() {
        let (mut p, s) = setup(params, mid);
        let (p50, p99, cpu50, failed) = percentiles(&mut p, &s, 300);
        let r = {
            p.set_state(&s);
            p.step().expect("step")
        };
        println!("mpc step {name}: wall p50 {p50:.3} ms, p99 {p99:.3} ms, process CPU p50 {cpu50:.3} ms, {failed} failed (300 runs); N = {}, iterations {}, coupled {}", r.n, r.iterations, r.coupled);
        g.bench_function(name, |b| {
            b.iter(|| {
                p.set_state(&s);
                let _ = black_box(p.step());
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
