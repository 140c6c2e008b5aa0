//! Replanning off the sample grid: with a replanning period shorter than h, every plan starts
//! between two samples of the previous one, from its exact state and jerk there, so the
//! controller's splice check (which evaluates the running segment at the new t0) passes with a
//! tolerance far below the controller's; while a tolerance box is imposed the steps return to
//! the plan's grid.

use lbrgrasp_planner::mpc::{Params, Planner, TargetMotion, MOTION_POINTS};
use lbrgrasp_shared::model::JointVector;
use lbrgrasp_shared::traj::{Segment, SpliceTolerance};

fn home() -> JointVector {
    JointVector::from_column_slice(&[0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0])
}

fn params(replan_s: f64) -> Params {
    let mut p = Params::iiwa14();
    p.replan_s = replan_s;
    p.q_margin = 0.05;
    p.solver.time_limit_s = f64::INFINITY;
    p.handoff_timeout_s = f64::INFINITY;
    p
}

/// Far tighter than the controller's splice tolerance: the new plan starts on the old one.
const TIGHT: SpliceTolerance = SpliceTolerance {
    q: 1e-9,
    qd: 1e-8,
    qdd: 1e-7,
};

/// Checks that `new` starts on `old` at its t0 (state and jerk) and passes the controller's own
/// segment check.
fn assert_spliced(old: &Segment, new: &Segment, limits: &lbrgrasp_shared::traj::SegmentLimits) {
    let at = old.eval(new.t0_ns);
    new.check_splice(&at, &TIGHT)
        .unwrap_or_else(|e| panic!("plan at t0 = {} ns: {e}", new.t0_ns));
    let s0 = new.used()[0];
    for (a, b) in s0.jerk.iter().zip(at.jerk.iter()) {
        assert!((a - b).abs() < 1e-6, "jerk at the start {a} vs {b}");
    }
    new.validate(limits).expect("the controller's check");
}

#[test]
fn plans_start_between_samples_of_the_previous_plan_and_splice_exactly() {
    let p = params(0.04);
    let limits = p.segment_limits();
    let mut pl = Planner::new(p).unwrap();
    pl.reset(&home(), 1_000_000_000).unwrap();
    let goal = JointVector::from_column_slice(&[0.9, 0.2, -0.4, -1.6, 0.5, 1.2, -0.8]);
    pl.set_targets(None, &goal).unwrap();
    let mut old = pl.plan().segment;
    let (mut off_grid, mut on_grid_with_box) = (0, 0);
    let mut arrived = false;
    for _ in 0..200 {
        let t0 = pl.next_t0_ns();
        let r = pl.step().expect("step");
        let new = pl.plan().segment;
        assert_eq!(new.t0_ns, t0);
        assert_spliced(&old, &new, &limits);
        let offset = (t0 - old.t0_ns) % old.h_ns;
        if offset != 0 {
            off_grid += 1;
        }
        // The advance: the replanning period, or h once a box is imposed.
        let advance = pl.next_t0_ns() - t0;
        if r.goal_box || r.waypoint_index.is_some() {
            assert_eq!(advance, 100_000_000);
            on_grid_with_box += 1;
        } else {
            assert_eq!(advance, 40_000_000);
        }
        old = new;
        if r.at_goal {
            arrived = true;
            break;
        }
    }
    assert!(arrived, "did not arrive");
    assert!(off_grid > 10, "only {off_grid} plans started off the grid");
    assert!(on_grid_with_box > 0, "the goal box was never imposed");
    let end = pl.plan().segment.used().last().copied().unwrap();
    for (q, g) in end.q.iter().zip(goal.iter()) {
        assert!((q - g).abs() < 1e-3, "ends at {q}, goal {g}");
    }
}

#[test]
fn a_moving_target_is_followed_at_every_replanning_period() {
    // The goal moves at 0.2 rad/s on joint A1 for 6 s: no boxes, so every step is off the grid
    // at 25 Hz (40 ms) and the plan follows the target.
    for replan_s in [0.1, 0.04, 0.02] {
        let p = params(replan_s);
        let limits = p.segment_limits();
        let mut pl = Planner::new(p).unwrap();
        pl.reset(&home(), 0).unwrap();
        let goal = home();
        pl.set_targets(None, &goal).unwrap();
        let dt_s = 6.0 / (MOTION_POINTS - 1) as f64;
        let table: [JointVector; MOTION_POINTS] = std::array::from_fn(|i| {
            let mut g = goal;
            g[0] += 0.2 * dt_s * i as f64;
            g
        });
        let motion = TargetMotion::same_table(0, dt_s, table);
        pl.set_target_motion(Some(motion)).unwrap();
        let mut old = pl.plan().segment;
        let mut worst_late: f64 = 0.0;
        while pl.next_t0_ns() < 6_000_000_000 {
            pl.step().expect("step");
            let new = pl.plan().segment;
            assert_spliced(&old, &new, &limits);
            old = new;
            let t = new.t0_ns as f64 * 1e-9;
            if t > 2.0 {
                // After the start-up the plan's A1 tracks the target at its start.
                let err = (new.used()[0].q[0] - (goal[0] + 0.2 * t)).abs();
                worst_late = worst_late.max(err);
            }
        }
        assert!(worst_late < 0.05, "{replan_s} s: lags {worst_late} rad");
    }
}

#[test]
fn a_re_base_off_the_grid_is_refused_only_while_a_box_is_imposed() {
    let mut pl = Planner::new(params(0.04)).unwrap();
    pl.reset(&home(), 1_000_000_000).unwrap();
    let mut goal = home();
    goal[0] += 0.02;
    pl.set_targets(None, &goal).unwrap();
    // No box yet: any later start.
    let t = pl.next_t0_ns() + 13_000_000;
    pl.rebase(t).expect("off-grid re-base without a box");
    // Step until the goal box is imposed (a short motion: within a few steps).
    let mut boxed = false;
    for _ in 0..40 {
        if pl.step().expect("step").goal_box {
            boxed = true;
            break;
        }
    }
    assert!(boxed, "the goal box was never imposed");
    let seg = pl.plan().segment;
    assert!(pl.rebase(pl.next_t0_ns() + 7_000_000).is_err());
    let on_grid = pl.next_t0_ns() + seg.h_ns;
    assert_eq!((on_grid - seg.t0_ns) % seg.h_ns, 0);
    pl.rebase(on_grid).expect("on-grid re-base with a box");
}
