//! One MP-TrajOpt step at N = 20: criterion median, plus p50/p99 from a plain loop
//! (criterion reports central estimates only), plus the levers of mp-trajopt.md §6.
//!
//! Cases: `first` = first step from rest (N = 20, no tolerance boxes); `mid` = a step in the
//! middle of a waypoint motion (N = 20, waypoint box imposed); `mid_coupled` = the same step
//! forced through the coupled 7-joint SOCP (table constraint active); `mid_collision` = the same
//! motion's ninth step with the table plane and collision avoidance as the daemon runs them and
//! a post 0.12 m beside the flange's position at the waypoint (collision rows active, coupled);
//! `mid` and `first` solve the joints with the banded interior-point solver (the default,
//! `JointSolver::Banded`), `mid_clarabel` with Clarabel; `*_1thread` on one thread (the process
//! CPU time is then the CPU time of the step on one core); the other `mid_*` cases are
//! single levers (loose tolerances, Clarabel's iterative refinement back on, no
//! equilibration).
//!
//! `MPC_CASES=mid,mid_clarabel` restricts the run to the named cases. `MPC_REPEAT=k` replays each
//! case's step `k` times without criterion (for instruction counts: run it under
//! `valgrind --tool=callgrind` for two `k` and take the difference).
//!
//! Lever table: with `MPC_LEVERS='k=v,k=v;k=v…'` set (keys `gap`, `feas`, `rabs`, `rrel`, `rit`,
//! `reg`, `eq`, `thr`: see `levers`), the bench instead replays every step of whole motions (the
//! case above plus `MPC_MOTIONS` random ones, σ = `MPC_SIGMA`) for the defaults and each variant,
//! and prints CPU per step, iterations, failures, the largest plan deviation and cost excess over a
//! tight reference (gap 1e-10, refinement on) and the waypoint-box excess of the re-integrated
//! plans.

use criterion::{criterion_group, Criterion};
use lbrgrasp_planner::mpc::{
    Collision, JointSolver, Obstacle, Params, Planner, PlannerState, Shape, Table,
};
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
    if mid && params.collision.is_some() {
        // Mid-motion beside the post: the state after 8 steps (the post slows the approach, so
        // the waypoint box comes later).
        for _ in 0..8 {
            let _ = p.step();
        }
        let s = p.state();
        return (p, s);
    }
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

/// (wall p50, wall p99, CPU p50, CPU p99, failed steps) over `n` replays of the same step, in
/// ms.
fn percentiles(p: &mut Planner, s: &PlannerState, n: usize) -> (f64, f64, f64, f64, usize) {
    let mut wall = Vec::with_capacity(n);
    let mut cpu = Vec::with_capacity(n);
    let mut failed = 0;
    let mut solve = Vec::with_capacity(n);
    for _ in 0..n {
        p.set_state(s);
        let c0 = process_cpu_ms();
        let t0 = Instant::now();
        // A solve can hit the time cap on a loaded machine; it is counted, not fatal.
        let r = black_box(p.step());
        failed += usize::from(r.is_err());
        solve.push(r.map_or(f64::NAN, |r| r.solve_time_s * 1e3));
        wall.push(t0.elapsed().as_secs_f64() * 1e3);
        cpu.push(process_cpu_ms() - c0);
    }
    wall.sort_by(f64::total_cmp);
    cpu.sort_by(f64::total_cmp);
    solve.sort_by(f64::total_cmp);
    println!(
        "  solves (wall, StepReport::solve_time_s) p50 {:.3} ms",
        solve[n / 2]
    );
    (
        wall[n / 2],
        wall[(n * 99) / 100],
        cpu[n / 2],
        cpu[(n * 99) / 100],
        failed,
    )
}

fn variants() -> Vec<(&'static str, Params, bool)> {
    let base = Params::iiwa14();
    let mut one_thread = base;
    one_thread.threads = 1;
    let mut loose = base;
    loose.solver.tol_gap = 1e-5;
    loose.solver.tol_feas = 1e-6;
    let mut refine = base;
    refine.solver.refine_max_iter = 10;
    let mut no_equil = base;
    no_equil.solver.equilibrate = false;
    let mut clarabel = base;
    clarabel.joint_solver = JointSolver::Clarabel;
    let mut clarabel_1thread = one_thread;
    clarabel_1thread.joint_solver = JointSolver::Clarabel;
    let mut coupled = base;
    coupled.table = Some(Table {
        z_min: -10.0,
        tcp_offset: Vector3::zeros(),
        activation_margin: 100.0,
        slack_weight: 1e3,
        check_margin: 2e-3,
    });
    vec![
        ("mid_collision", collision_params(), true),
        ("first", base, false),
        ("mid", base, true),
        ("mid_1thread", one_thread, true),
        ("mid_clarabel", clarabel, true),
        ("mid_clarabel_1thread", clarabel_1thread, true),
        ("mid_loose_tol", loose, true),
        ("mid_refinement", refine, true),
        ("mid_no_equilibration", no_equil, true),
        ("mid_coupled", coupled, true),
    ]
}

/// The daemon's table plane and collision model, with a post beside the path (module doc).
fn collision_params() -> Params {
    let mut p = Params::iiwa14();
    p.q_margin = 0.05;
    let tcp = Vector3::new(0.0, 0.0, 0.15);
    p.table = Some(Table {
        z_min: 0.003,
        tcp_offset: tcp,
        activation_margin: 0.02,
        slack_weight: 1e4,
        check_margin: 2e-3,
    });
    let (_, wp, _) = targets();
    let f = lbrgrasp_shared::collision::dh_frames(&wp)[7].1;
    let table = Obstacle {
        shape: Shape::Plane {
            normal: Vector3::z(),
            offset_m: 0.0,
        },
        tool: false,
    };
    let post = Obstacle {
        shape: Shape::Capsule {
            a_m: Vector3::new(f.x + 0.12, f.y, 0.0),
            b_m: Vector3::new(f.x + 0.12, f.y, f.z + 0.2),
            radius_m: 0.03,
        },
        tool: true,
    };
    p.collision = Some(Collision::iiwa14(&tcp, &[table, post]));
    // Measured, not cut: a loaded machine must not fail the set-up's steps on the 50 ms cap.
    p.solver.time_limit_s = f64::INFINITY;
    p
}

/// The cases of [`variants`] that `MPC_CASES=a,b` names (all without it).
fn selected_variants() -> Vec<(&'static str, Params, bool)> {
    let only = std::env::var("MPC_CASES").ok();
    variants()
        .into_iter()
        .filter(|(name, ..)| {
            only.as_deref()
                .is_none_or(|o| o.split(',').any(|c| c == *name))
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("mpc_step_n20");
    g.sample_size(50);
    for (name, params, mid) in selected_variants() {
        let (mut p, s) = setup(params, mid);
        let (p50, p99, cpu50, cpu99, failed) = percentiles(&mut p, &s, 300);
        let r = {
            p.set_state(&s);
            p.step().expect("step")
        };
        println!("mpc step {name}: wall p50 {p50:.3} ms, p99 {p99:.3} ms, process CPU p50 {cpu50:.3} ms, p99 {cpu99:.3} ms, {failed} failed (300 runs); N = {}, iterations {}, coupled {}, fallbacks {}", r.n, r.iterations, r.coupled, r.fallbacks);
        g.bench_function(name, |b| {
            b.iter(|| {
                p.set_state(&s);
                let _ = black_box(p.step());
            })
        });
    }
    g.finish();
}

/// Every state of a whole motion (from, waypoint, goal of [`targets`]) under `params`, and the plan
/// each step made from it.
type Replay = (
    PlannerState,
    Vec<lbrgrasp_shared::traj::Sample>,
    Result<lbrgrasp_planner::mpc::StepReport, lbrgrasp_planner::mpc::MpcError>,
);

fn motion(params: Params, (from, wp, goal): Case) -> Vec<Replay> {
    let mut p = Planner::new(params).expect("planner");
    p.reset(&from, 0).expect("reset");
    p.set_targets(wp.as_ref(), &goal).expect("targets");
    let mut out = Vec::new();
    for _ in 0..400 {
        let s = p.state();
        let r = p.step();
        out.push((s, p.plan().samples().to_vec(), r.clone()));
        if matches!(r, Ok(rep) if rep.at_goal) {
            break;
        }
    }
    out
}

/// A motion to replay: from, waypoint, goal (rad).
type Case = (JointVector, Option<JointVector>, JointVector);

/// Lever table (run with `MPC_LEVERS` set, see the module docs; `MPC_REPS` replays every step that
/// many times, `MPC_DEVS` lists the steps that deviate): per variant, CPU per step (one thread),
/// iterations, failures and the deviation of its plans from the tight reference plans.
fn levers() {
    let mut reference = Params::iiwa14();
    reference.threads = 1;
    reference.solver.time_limit_s = 10.0;
    let mut tight = reference;
    tight.solver.tol_gap = 1e-10;
    tight.solver.tol_feas = 1e-10;
    tight.solver.refine_max_iter = 10;
    let cases = lever_cases(&reference);
    let sigma: f64 = std::env::var("MPC_SIGMA")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20.0);
    tight.sigma = sigma;
    reference.sigma = sigma;
    let states: Vec<Replay> = cases.into_iter().flat_map(|c| motion(tight, c)).collect();
    println!("motions: {} steps", states.len());
    for (name, params) in lever_variants(reference) {
        measure_lever(&name, params, &states);
    }
}

/// The motion of [`targets`] plus `MPC_MOTIONS` random ones (every other with a waypoint).
fn lever_cases(reference: &Params) -> Vec<Case> {
    let (from, wp, goal) = targets();
    let mut cases = vec![(from, Some(wp), goal)];
    let extra: usize = std::env::var("MPC_MOTIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    let mut seed = 7u64;
    let mut next = move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    for i in 0..extra {
        let mut cfg = || {
            JointVector::from_iterator((0..7).map(|j| {
                let (lo, hi) = (reference.q_lower[j] + 0.3, reference.q_upper[j] - 0.3);
                lo + (hi - lo) * next()
            }))
        };
        let (a, b, c) = (cfg(), cfg(), cfg());
        cases.push((a, (i % 2 == 0).then_some(b), c));
    }
    cases
}

/// The defaults and every variant of `MPC_LEVERS`, named by their settings.
fn lever_variants(reference: Params) -> Vec<(String, Params)> {
    let mut variants: Vec<(String, Params)> = vec![("default".into(), reference)];
    for spec in std::env::var("MPC_LEVERS").unwrap_or_default().split(';') {
        let mut v = reference;
        let mut name = String::new();
        for kv in spec.split(',').filter(|s| !s.is_empty()) {
            let (k, val) = kv.split_once('=').expect("key=value");
            let x: f64 = val.parse().expect("number");
            match k {
                "gap" => v.solver.tol_gap = x,
                "feas" => v.solver.tol_feas = x,
                "rabs" => v.solver.refine_abstol = x,
                "rrel" => v.solver.refine_reltol = x,
                "rit" => v.solver.refine_max_iter = x as u32,
                "reg" => v.solver.static_reg = x,
                "eq" => v.solver.equilibrate = x != 0.0,
                "thr" => v.threads = x as usize,
                _ => panic!("unknown lever {k}"),
            }
            name.push_str(kv);
            name.push(' ');
        }
        if !name.is_empty() {
            variants.push((name, v));
        }
    }
    variants
}

/// What the replay of one variant measured.
struct LeverStats {
    cpu: Vec<f64>,
    wall: Vec<f64>,
    dev: f64,
    it_sum: u64,
    it_max: u32,
    failed: usize,
    devs: Vec<f64>,
    cost_dev: f64,
    box_excess: f64,
}

/// Replays every step of `states` (`MPC_REPS` times) under `params` and prints one table row.
fn measure_lever(name: &str, params: Params, states: &[Replay]) {
    let mut p = Planner::new(params).expect("planner");
    let mut st = LeverStats {
        cpu: Vec::new(),
        wall: Vec::new(),
        dev: 0.0,
        it_sum: 0,
        it_max: 0,
        failed: 0,
        devs: Vec::new(),
        cost_dev: 0.0,
        box_excess: f64::NEG_INFINITY,
    };
    let reps: usize = std::env::var("MPC_REPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    for (s, plan, ref_rep) in states.iter().cycle().take(reps * states.len()) {
        let dev_before = st.dev;
        st.dev = 0.0;
        replay_step(&mut p, &params, &mut st, s, plan, ref_rep);
        st.devs.push(st.dev);
        st.dev = st.dev.max(dev_before);
    }
    print_lever(name, &mut st, states.len());
}

/// One replayed step: its CPU and wall time, iterations, and how far its plan and cost are from
/// the tight reference's.
fn replay_step(
    p: &mut Planner,
    params: &Params,
    st: &mut LeverStats,
    s: &PlannerState,
    plan: &[lbrgrasp_shared::traj::Sample],
    ref_rep: &Result<lbrgrasp_planner::mpc::StepReport, lbrgrasp_planner::mpc::MpcError>,
) {
    let ref_cost = ref_rep.as_ref().map_or(f64::NAN, |r| r.cost);
    p.set_state(s);
    let wp = p.targets().and_then(|t| t.0);
    let c0 = process_cpu_ms();
    let t0 = Instant::now();
    let r = p.step();
    st.wall.push(t0.elapsed().as_secs_f64() * 1e3);
    st.cpu.push(process_cpu_ms() - c0);
    let Ok(rep) = r else {
        st.failed += 1;
        return;
    };
    let excess = (rep.cost - ref_cost) / ref_cost.abs().max(1e-9);
    if excess > 2e-7 && std::env::var_os("MPC_DEVS").is_some() {
        println!("  excess {excess:.1e}: {rep:?}\n   vs ref {ref_rep:?}");
    }
    st.cost_dev = st.cost_dev.max(excess);
    if let (Some(k), Some(w)) = (rep.waypoint_index, wp) {
        if let Some(smp) = p.plan().samples().get(k) {
            for (q, w) in smp.q.iter().zip(w.iter()) {
                st.box_excess = st.box_excess.max((q - w).abs() - params.epsilon);
            }
        }
    }
    st.it_sum += u64::from(rep.iterations);
    st.it_max = st.it_max.max(rep.iterations);
    for (a, b) in p.plan().samples().iter().zip(plan) {
        for j in 0..7 {
            st.dev = st.dev.max((a.q[j] - b.q[j]).abs());
        }
    }
    if p.plan().samples().len() != plan.len() {
        st.dev = f64::INFINITY;
    }
}

/// Prints a variant's row (and with `MPC_DEVS` the steps that deviate).
fn print_lever(name: &str, st: &mut LeverStats, steps: usize) {
    if std::env::var_os("MPC_DEVS").is_some() {
        let top: Vec<String> = st
            .devs
            .iter()
            .take(steps)
            .enumerate()
            .filter(|(_, d)| **d > 2e-5)
            .map(|(i, d)| format!("{i}:{d:.1e}"))
            .collect();
        println!("  steps deviating > 2e-5 rad: {}", top.join(" "));
    }
    st.cpu.sort_by(f64::total_cmp);
    st.wall.sort_by(f64::total_cmp);
    let (cpu, wall) = (&st.cpu, &st.wall);
    let n = cpu.len();
    println!(
        "{name:40} cpu p50 {:.3} ms mean {:.3} ms, wall p50 {:.3}, iters mean {:.2} max {}, max |dq| vs tight {:.2e} rad, cost excess {:.1e}, waypoint box excess {:.1e} rad, {} failed",
        cpu[n / 2],
        cpu.iter().sum::<f64>() / n as f64,
        wall[n / 2],
        st.it_sum as f64 / n as f64,
        st.it_max,
        st.dev,
        st.cost_dev,
        st.box_excess,
        st.failed
    );
}

criterion_group!(benches, bench);

/// Fixed-count mode (`MPC_REPEAT=k`, for instruction counts under callgrind): sets up every case
/// of `MPC_CASES` (all by default) and replays its step `k` times, without criterion. The counts
/// of two runs with different `k` differ by the steps alone.
fn repeat(k: usize) {
    for (name, params, mid) in selected_variants() {
        let (mut p, s) = setup(params, mid);
        let mut iterations = 0;
        for _ in 0..k {
            p.set_state(&s);
            if let Ok(r) = black_box(p.step()) {
                iterations = r.iterations;
            }
        }
        println!("mpc step {name}: {k} replays, iterations {iterations}");
    }
}

fn main() {
    if let Some(k) = std::env::var("MPC_REPEAT")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        repeat(k);
        return;
    }
    if std::env::var_os("MPC_LEVERS").is_some() {
        levers();
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
