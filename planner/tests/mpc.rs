//! MP-TrajOpt integration tests (issue 5, "Must show" MPC items).

use lbrgrasp_planner::mpc::{Params, Planner, Preview};
use lbrgrasp_shared::model::{JointVector, DOF};
use lbrgrasp_shared::traj::{Segment, SegmentLimits, SpliceTolerance};

fn q(v: [f64; 7]) -> JointVector {
    JointVector::from(v)
}

fn check_segment(seg: &Segment, p: &Params) {
    let used = seg.used();
    // Dynamics x_{k+1} = Φ x_k + Γ1 u_k + Γ2 u_{k+1} to 1e-9 (written out here, independent of
    // the shared evaluator).
    let h = seg.h_s();
    for w in used.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        for j in 0..DOF {
            let (u0, u1) = (a.jerk[j], b.jerk[j]);
            let qn = a.q[j]
                + h * a.qd[j]
                + h * h / 2.0 * a.qdd[j]
                + h.powi(3) / 8.0 * u0
                + h.powi(3) / 24.0 * u1;
            let vn = a.qd[j] + h * a.qdd[j] + h * h / 3.0 * u0 + h * h / 6.0 * u1;
            let an = a.qdd[j] + h / 2.0 * (u0 + u1);
            assert!(
                (qn - b.q[j]).abs() < 1e-9
                    && (vn - b.qd[j]).abs() < 1e-9
                    && (an - b.qdd[j]).abs() < 1e-9
            );
        }
    }
    // Limits at the samples (the MPC's own bounds).
    for s in used {
        for j in 0..DOF {
            assert!(s.q[j] >= p.q_lower[j] && s.q[j] <= p.q_upper[j]);
            assert!(
                s.qd[j].abs() <= p.qd_max[j] * p.limit_scale + 1e-7,
                "qd {} joint {j}",
                s.qd[j]
            );
            assert!(
                s.qdd[j].abs() <= p.qdd_max[j] * p.limit_scale + 1e-7,
                "qdd {} joint {j}",
                s.qdd[j]
            );
        }
    }
    // Terminal equilibrium: exactly at rest.
    let last = used.last().unwrap();
    assert!(
        last.qd
            .iter()
            .chain(&last.qdd)
            .chain(&last.jerk)
            .all(|v| v.abs() < 1e-12),
        "{last:?}"
    );
    // The controller's own validation (limits also between samples, FOH consistency, rest).
    seg.validate(&SegmentLimits::iiwa14()).unwrap();
}

fn preview(
    from: JointVector,
    waypoint: Option<JointVector>,
    goal: JointVector,
) -> (Preview, Params) {
    let p = Params::iiwa14();
    let mut planner = Planner::new(p).unwrap();
    planner.reset(&from, 0).unwrap();
    planner.set_targets(waypoint.as_ref(), &goal).unwrap();
    (planner.preview(200), p)
}

#[test]
fn one_step_satisfies_dynamics_limits_initial_and_terminal_conditions() {
    let p = Params::iiwa14();
    let mut planner = Planner::new(p).unwrap();
    let from = q([0.0, 0.3, 0.0, -1.2, 0.0, 0.8, 0.0]);
    planner.reset(&from, 1_000_000_000).unwrap();
    planner
        .set_targets(
            Some(&q([0.5, 0.5, 0.2, -1.0, 0.3, 0.9, 0.5])),
            &q([0.9, 0.6, 0.3, -0.8, 0.5, 1.0, 1.0]),
        )
        .unwrap();
    let r1 = planner.step().unwrap();
    assert!(r1.outcome.is_usable());
    let seg1 = planner.plan().segment;
    check_segment(&seg1, &p);
    assert_eq!(seg1.t0_ns, 1_000_000_000);
    assert_eq!(JointVector::from(seg1.used()[0].q), from);
    assert!(seg1.used()[0].qd.iter().all(|v| *v == 0.0));
    // Second step: x_{0|n} = x_{1|n−1}, u_{0|n} = u_{1|n−1}, t0 advanced by h.
    planner.step().unwrap();
    let seg2 = planner.plan().segment;
    check_segment(&seg2, &p);
    assert_eq!(seg2.t0_ns, seg1.t0_ns + seg1.h_ns);
    assert_eq!(seg2.used()[0], seg1.used()[1]);
    assert!(seg2.id > seg1.id);
    seg2.check_splice(&seg1.eval(seg2.t0_ns), &SpliceTolerance::default())
        .unwrap();
}

#[test]
fn passes_the_waypoint_inside_its_tolerance_without_stopping_and_reaches_the_goal() {
    let from = q([0.0, 0.3, 0.0, -1.2, 0.0, 0.8, 0.0]);
    let wp = q([0.5, 0.5, 0.2, -1.0, 0.3, 0.9, 0.5]);
    let goal = q([0.9, 0.6, 0.3, -0.8, 0.5, 1.0, 1.0]);
    let (pv, p) = preview(from, Some(wp), goal);
    assert!(pv.reached, "{:?}", pv.steps.last());
    let mut closest = (f64::INFINITY, 0.0);
    for seg in &pv.segments {
        check_segment(seg, &p);
        // The executed part of each plan is its first sample (ideal tracking).
        let s = seg.used()[0];
        let err =
            s.q.iter()
                .zip(wp.iter())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
        let speed = s.qd.iter().map(|v| v.abs()).fold(0.0, f64::max);
        if err < closest.0 {
            closest = (err, speed);
        }
    }
    assert!(
        closest.0 <= p.epsilon + 1e-9,
        "closest approach {:?}",
        closest
    );
    assert!(
        closest.1 > 0.05,
        "stopped at the waypoint: speed {}",
        closest.1
    );
    assert!(pv.steps.iter().any(|s| matches!(s, Ok(r) if r.promoted)));
    // Splices are continuous.
    for w in pv.segments.windows(2) {
        w[1].check_splice(&w[0].eval(w[1].t0_ns), &SpliceTolerance::default())
            .unwrap();
        assert_eq!(w[1].used()[0], w[0].used()[1]);
    }
    let end = pv.segments.last().unwrap().used()[0];
    assert!(end
        .q
        .iter()
        .zip(goal.iter())
        .all(|(a, b)| (a - b).abs() <= p.epsilon + 1e-9));
    println!("duration {} s over {} steps", pv.duration_s, pv.steps.len());
}
