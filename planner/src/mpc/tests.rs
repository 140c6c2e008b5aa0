use super::*;
use clarabel::solver::IPSolver;
use correct::{rollout, rollout_end};
use problem::Assembled;
use solve::{first_reached, rest_is_optimal};

#[test]
fn terminal_correction_restores_rest() {
    let mut u = vec![0.3, 1.0, -2.0, 0.5, 0.2, 0.0];
    correct_plan(&mut u, [0.0, 0.1, -0.2], 0.1, &[], &[]);
    let [_, v, a] = rollout_end([0.0, 0.1, -0.2], &u, 0.1);
    assert!(v.abs() < 1e-12 && a.abs() < 1e-12, "{v} {a}");
    assert_eq!(u[0], 0.3);
    assert_eq!(*u.last().unwrap(), 0.0);
}

#[test]
fn reachability_marks_crossings() {
    let mk = |x: f64| Sample {
        q: [x; DOF],
        ..Sample::default()
    };
    let guess: Vec<Sample> = [0.0, 0.4, 0.8, 1.2, 1.2].into_iter().map(mk).collect();
    let t = JointVector::repeat(1.0);
    assert_eq!(first_reached(&guess, &t, 1e-3, 0), Some(3));
    assert_eq!(
        first_reached(&guess, &JointVector::repeat(2.0), 1e-3, 0),
        None
    );
    assert_eq!(
        first_reached(&guess, &JointVector::repeat(0.8), 1e-3, 0),
        Some(2)
    );
}

#[test]
fn params_are_validated() {
    let mut p = test_params();
    p.h_s = f64::NAN;
    assert!(matches!(Planner::new(p), Err(MpcError::Params(_))));
    let mut p = test_params();
    p.n_max = 40;
    assert!(matches!(Planner::new(p), Err(MpcError::Params(_))));
}

fn some_joint(n: usize, j: usize) -> JointData {
    let jf = j as f64;
    let mut q_lo = vec![-2.0; n];
    let mut q_hi = vec![2.0; n];
    q_lo[n - 1] = 0.6 - 5e-4;
    q_hi[n - 1] = 0.6 + 5e-4;
    JointData {
        x0: [0.1 * jf, 0.05, -0.1],
        u0: 0.2,
        q_lo,
        q_hi,
        q_box: (-2.0, 2.0),
        v_max: 1.4,
        a_max: 4.9,
        j_max: 98.0,
        target: vec![0.6; n],
        weight: (0..n).map(|k| 10.0 + k as f64).collect(),
    }
}

/// Largest difference of the two solvers' solutions.
fn max_difference(a: &StructuredSolver, b: &StructuredSolver) -> f64 {
    a.solver
        .solution
        .x
        .iter()
        .zip(&b.solver.solution.x)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
}

/// Clarabel updated in place must give what a freshly built solver gives (Clarabel's own
/// `tests/data_updating.rs` habit), for the per-joint and the coupled structure.
#[test]
// One scenario compared step by step: the per-joint and the coupled structure in one place.
#[allow(clippy::too_many_lines)]
fn warm_updated_solver_matches_a_fresh_one() {
    // No wall-clock limit here: a debug build on a loaded 2-core host can exceed the deployed 50 ms
    // and this test is about equality of the solutions, not speed (the benches measure speed).
    let settings = SolverSettings {
        time_limit_s: 10.0,
        ..SolverSettings::default()
    };
    let n = 12;
    let h = 0.1;
    // Per joint.
    let s = Structure {
        n,
        joints: 1,
        contacts: 0,
        limits: LimitFormulation::Bernstein,
    };
    let mut warm =
        StructuredSolver::new(s, &assemble(s, &[dummy_joint(n)], None, h, 0.1), &settings).unwrap();
    warm.solver.solve();
    let data = assemble(s, &[some_joint(n, 3)], None, h, 0.1);
    let st = warm.update_and_solve(&data, false).unwrap();
    let mut fresh = StructuredSolver::new(s, &data, &settings).unwrap();
    fresh.solver.solve();
    assert_eq!(st, SolverStatus::Solved);
    assert_eq!(fresh.solver.solution.status, SolverStatus::Solved);
    let dx = max_difference(&warm, &fresh);
    // Clarabel's cost scaling comes from the data at build time, so the iterates differ slightly:
    // both are optimal to the solver tolerance (1e-7 gap), not bit-identical.
    assert!(dx < 1e-5, "per-joint warm vs fresh {dx}");
    let (ow, of) = (warm.solver.solution.obj_val, fresh.solver.solution.obj_val);
    assert!(
        (ow - of).abs() <= 1e-6 * of.abs().max(1.0),
        "objective {ow} vs {of}"
    );
    // Coupled, with table rows whose A values change.
    let s = Structure {
        n,
        joints: DOF,
        contacts: 1,
        limits: LimitFormulation::Bernstein,
    };
    let dummies: Vec<_> = (0..DOF).map(|_| dummy_joint(n)).collect();
    let mut warm = StructuredSolver::new(
        s,
        &assemble(s, &dummies, Some(&dummy_table(n, 1)), h, 0.1),
        &settings,
    )
    .unwrap();
    warm.solver.solve();
    let joints: Vec<_> = (0..DOF).map(|j| some_joint(n, j)).collect();
    let table = TableData {
        grad: (0..n - 1)
            .map(|k| [0.1, -0.2, 0.05 * k as f64, 0.3, 0.0, -0.1, 0.02])
            .collect(),
        rhs: vec![0.2; n - 1],
        slack_weight: vec![100.0; n - 1],
    };
    let data = assemble(s, &joints, Some(&table), h, 0.1);
    let st = warm.update_and_solve(&data, true).unwrap();
    let mut fresh = StructuredSolver::new(s, &data, &settings).unwrap();
    fresh.solver.solve();
    assert_eq!(st, fresh.solver.solution.status);
    assert!(st == SolverStatus::Solved, "{st:?}");
    let dx = max_difference(&warm, &fresh);
    assert!(dx < 1e-5, "coupled warm vs fresh {dx}");
    // And the per-joint form equals the coupled one when the table rows are slack.
    let loose = TableData {
        rhs: vec![-100.0; n - 1],
        ..table
    };
    let coupled = {
        let d = assemble(s, &joints, Some(&loose), h, 0.1);
        warm.update_and_solve(&d, true).unwrap();
        joint_values(s, &warm.solver.solution.x, 3)
    };
    let s1 = Structure {
        n,
        joints: 1,
        contacts: 0,
        limits: LimitFormulation::Bernstein,
    };
    let single = joint_values(
        s1,
        &fresh_solution(s1, &assemble(s1, &[some_joint(n, 3)], None, h, 0.1)),
        0,
    );
    let d = coupled
        .iter()
        .flatten()
        .zip(single.iter().flatten())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(d < 1e-5, "separation: coupled vs per-joint {d}");
}

fn fresh_solution(s: Structure, data: &Assembled) -> Vec<f64> {
    let mut f = StructuredSolver::new(s, data, &test_params().solver).unwrap();
    f.solver.solve();
    f.solver.solution.x.clone()
}

/// The deployed parameters with no practical wall-clock limit per solve (see `tests/mpc.rs`).
fn test_params() -> Params {
    let mut p = Params::iiwa14();
    p.solver.time_limit_s = 10.0;
    p
}

/// The per-step right-hand side written in place is exactly the assembled one (same row order).
#[test]
fn in_place_rhs_equals_the_assembled_rhs() {
    for n in [2, 3, 12, 20] {
        let s = Structure {
            n,
            joints: 1,
            contacts: 0,
            limits: LimitFormulation::Bernstein,
        };
        let d = some_joint(n, 5);
        let a = assemble(s, std::slice::from_ref(&d), None, 0.1, 0.1);
        // Buffers of the wrong length and content are resized and overwritten.
        let (mut q, mut b) = (vec![7.0; 3], vec![-1.0; 1000]);
        problem::fill_rhs(s, std::slice::from_ref(&d), 0.1, 0.1, &mut q, &mut b);
        assert_eq!(q, a.q, "n = {n}");
        assert_eq!(b, a.b, "n = {n}");
    }
}

/// A joint at rest on its target is skipped, and the skipped joint's plan equals what the solver
/// gives for it (the rest trajectory), to solver tolerance.
#[test]
fn rest_joint_is_skipped_and_matches_the_solver() {
    let n = 20;
    let mut d = some_joint(n, 0);
    d.x0 = [0.6, 0.0, 0.0];
    d.u0 = 0.0;
    assert!(rest_is_optimal(&d));
    let s = Structure {
        n,
        joints: 1,
        contacts: 0,
        limits: LimitFormulation::Bernstein,
    };
    let x = fresh_solution(s, &assemble(s, std::slice::from_ref(&d), None, 0.1, 0.1));
    let rows = joint_values(s, &x, 0);
    let worst = rows
        .iter()
        .map(|r| {
            (r[0] - 0.6)
                .abs()
                .max(r[1].abs())
                .max(r[2].abs())
                .max(r[3].abs() * 1e-3)
        })
        .fold(0.0, f64::max);
    // Solver tolerance: near its minimum the smooth-L1 cost is flat (a 1e-6 rad offset costs
    // w e²/2γ ≈ 1e-10, below the 1e-7 gap), so the interior point stops within a few µrad.
    assert!(
        worst < 5e-6,
        "solver moves a joint at rest on its target: {worst}"
    );
    // Any deviation from the conditions means the joint must be solved.
    let mut moving = d.clone();
    moving.x0[1] = 1e-12;
    assert!(!rest_is_optimal(&moving));
    let mut off = d.clone();
    off.target[7] = 0.6 + 1e-9;
    assert!(!rest_is_optimal(&off));
    let mut boxed = d.clone();
    boxed.q_lo[n - 1] = 0.7;
    boxed.q_hi[n - 1] = 0.8;
    assert!(!rest_is_optimal(&boxed));
    // Zero weight: the target does not matter.
    let mut free = d;
    free.target[7] = 5.0;
    free.weight[7] = 0.0;
    assert!(rest_is_optimal(&free));
}

/// A planner whose joints are all at rest on the goal plans the rest trajectory without a solve.
#[test]
fn hold_at_the_goal_needs_no_solve() {
    let mut p = Planner::new(test_params()).unwrap();
    let q = JointVector::from([0.1, 0.2, 0.3, -1.0, 0.5, 0.6, 0.7]);
    p.reset(&q, 0).unwrap();
    p.set_targets(None, &q).unwrap();
    let r = p.step().unwrap();
    assert_eq!(r.iterations, 0);
    assert!(r.at_goal);
    for s in p.plan().samples() {
        assert_eq!(JointVector::from(s.q), q);
        assert!(s.qd.iter().chain(&s.qdd).chain(&s.jerk).all(|v| *v == 0.0));
    }
}

/// The post-solve correction puts a sample that left its box by solver-residual size back on the
/// bound, keeps the terminal rest, leaves u_0 and u_{N−1}, and changes the jerks only a little.
#[test]
fn correction_restores_a_slightly_violated_box() {
    let (h, n) = (0.1, 12);
    let x0 = [0.2, 0.3, -0.5];
    let mut u: Vec<f64> = (0..n).map(|k| 2.0 * (k as f64 * 0.7).sin()).collect();
    u[n - 1] = 0.0;
    correct_plan(&mut u, x0, h, &[], &[]);
    let mut q = Vec::new();
    rollout(x0, &u, h, |_, x| q.push(x[0]));
    // Boxes 1e-6 rad inside the current samples 1 and 6 (one from above, one from below).
    let mut lo = vec![-10.0; n];
    let mut hi = vec![10.0; n];
    hi[1] = q[0] - 1e-6;
    lo[6] = q[5] + 1e-6;
    let before = u.clone();
    correct_plan(&mut u, x0, h, &lo, &hi);
    let mut states = Vec::new();
    rollout(x0, &u, h, |_, x| states.push(x));
    assert!(
        (states[0][0] - hi[1]).abs() < 1e-12,
        "{} vs {}",
        states[0][0],
        hi[1]
    );
    assert!(
        (states[5][0] - lo[6]).abs() < 1e-12,
        "{} vs {}",
        states[5][0],
        lo[6]
    );
    let last = states.last().unwrap();
    assert!(last[1].abs() < 1e-12 && last[2].abs() < 1e-12, "{last:?}");
    assert_eq!(u[0], before[0]);
    assert_eq!(u[n - 1], 0.0);
    let du = u
        .iter()
        .zip(&before)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(du < 0.1, "jerk change {du}");
    // A violation far beyond solver residuals is not "repaired".
    let mut far = u.clone();
    let mut hi_far = vec![10.0; n];
    hi_far[3] = states[2][0] - 1e-2;
    correct_plan(&mut far, x0, h, &lo, &hi_far);
    let d = far
        .iter()
        .zip(&u)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(d < 1e-9, "{d}");
}

/// A goal moving at a constant joint rate, handed over as a moving target and re-targeted as
/// it moves, is followed with matched velocity and a lag of a few ms (a still goal re-targeted
/// the same way trails by 0.7–0.9 s); every plan still ends at rest.
#[test]
fn moving_target_is_followed_with_matched_velocity() {
    let rate = 0.15; // rad/s on A1 and A7
    let q0 = JointVector::from_column_slice(&[0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0]);
    let goal_at = |t: f64| {
        let mut g = q0;
        g[0] += rate * t;
        g[6] -= rate * t;
        g
    };
    let mut p = Planner::new(test_params()).unwrap();
    p.reset(&q0, 0).unwrap();
    let dt = 0.1;
    for k in 0..60 {
        let t = k as f64 * 0.1;
        if k % 2 == 0 {
            let table: [JointVector; MOTION_POINTS] =
                std::array::from_fn(|i| goal_at(t + i as f64 * dt));
            p.set_targets(None, &goal_at(t)).unwrap();
            p.set_target_motion(Some(TargetMotion::same_table((t * 1e9) as u64, dt, table)))
                .unwrap();
        }
        let r = p.step().unwrap();
        assert!(
            !r.goal_box && r.n == p.params().n_max,
            "moving: full horizon, no box"
        );
        let last = p.plan().samples().last().copied().unwrap();
        assert!(
            last.qd
                .iter()
                .chain(last.qdd.iter())
                .all(|v| v.abs() < 1e-9),
            "ends at rest"
        );
    }
    let x = p.next_initial_state();
    let t = 6.0;
    let g = goal_at(t);
    assert!(
        (x.q[0] - g[0]).abs() < 0.003,
        "A1 lag {} rad",
        g[0] - x.q[0]
    );
    assert!(
        (x.q[6] - g[6]).abs() < 0.003,
        "A7 lag {} rad",
        x.q[6] - g[6]
    );
    assert!(
        (x.qd[0] - rate).abs() < 0.01 && (x.qd[6] + rate).abs() < 0.01,
        "{:?}",
        x.qd
    );
}

#[test]
fn bad_target_motion_is_refused() {
    let q0 = JointVector::from_column_slice(&[0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0]);
    let mut p = Planner::new(test_params()).unwrap();
    p.reset(&q0, 0).unwrap();
    let m = TargetMotion {
        t_ref_ns: 0,
        dt_s: 0.1,
        len: MOTION_POINTS,
        waypoint: [q0; MOTION_POINTS],
        goal: [q0; MOTION_POINTS],
    };
    assert!(matches!(
        p.set_target_motion(Some(m)),
        Err(MpcError::NoTargets)
    ));
    p.set_targets(None, &q0).unwrap();
    for bad in [
        TargetMotion { len: 0, ..m },
        TargetMotion { dt_s: 0.0, ..m },
        TargetMotion {
            dt_s: f64::NAN,
            ..m
        },
        TargetMotion {
            goal: [JointVector::repeat(f64::NAN); MOTION_POINTS],
            ..m
        },
    ] {
        assert!(matches!(
            p.set_target_motion(Some(bad)),
            Err(MpcError::Params(_))
        ));
    }
    p.set_target_motion(Some(m)).unwrap();
    p.set_target_motion(None).unwrap();
}

/// With a hand-off deadline far below a solve's time, a step whose worker still solves a joint
/// when the caller is done fails with the typed timeout (never waits, never another error), and
/// the planner keeps working: the next steps wait for that solver no longer than the deadline.
#[test]
fn missed_hand_off_deadline_is_a_typed_failure() {
    let mut p = test_params();
    p.handoff_timeout_s = 0.0;
    assert!(matches!(Planner::new(p), Err(MpcError::Params(_))));
    p.handoff_timeout_s = 1e-9;
    p.threads = 2;
    let mut planner = Planner::new(p).unwrap();
    let from = JointVector::from([0.0, 0.3, 0.0, -1.2, 0.0, 0.8, 0.0]);
    planner.reset(&from, 0).unwrap();
    planner
        .set_targets(
            None,
            &JointVector::from([0.9, 0.6, 0.3, -0.8, 0.5, 1.0, 1.0]),
        )
        .unwrap();
    let mut timeouts = 0;
    for _ in 0..30 {
        match planner.step() {
            Ok(_) => {}
            Err(MpcError::WorkerTimeout(j)) => {
                assert!(j < DOF);
                timeouts += 1;
            }
            Err(e) => panic!("unexpected {e}"),
        }
    }
    println!("{timeouts} of 30 steps missed the hand-off deadline");
    // The kept plan is still valid for the controller.
    planner
        .plan()
        .segment
        .validate(&test_params().segment_limits())
        .unwrap();
}
