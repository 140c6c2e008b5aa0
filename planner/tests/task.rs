//! Grasp task: every transition and every failure path, with a fake kinematics whose joint
//! vector is just (x, y, z, yaw, 0, 0, 0) of a top-down TCP and whose reach is a 0.9 m sphere.

use lbrgrasp_planner::filter::{from_euler_zyx, MonoNs, PoseEstimate};
use lbrgrasp_planner::task::{
    fold_yaw, posture_seed, tcp_yaw, top_down, FailReason, GripperAction, GripperFeedback,
    Kinematics, ObjectGrip, Place, Task, TaskConfig, TaskInput, TaskState,
};
use lbrgrasp_shared::model::JointVector;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::f64::consts::PI;

/// Why the fake kinematics has no solution.
#[derive(Debug, thiserror::Error)]
enum FakeIkError {
    /// Farther than 0.9 m from the base (m).
    #[error("|p| = {0:.2} m beyond reach")]
    BeyondReach(f64),
    /// The TCP z axis does not point down.
    #[error("not top-down")]
    NotTopDown,
}

#[derive(Default)]
struct FakeKin {
    /// Every pose asked for, with its seed.
    asked: Vec<(Isometry3<f64>, JointVector)>,
}

impl Kinematics for FakeKin {
    type Error = FakeIkError;

    fn ik(
        &mut self,
        pose: &Isometry3<f64>,
        q_near: &JointVector,
    ) -> Result<JointVector, FakeIkError> {
        self.asked.push((*pose, *q_near));
        let p = pose.translation.vector;
        if p.norm() > 0.9 {
            return Err(FakeIkError::BeyondReach(p.norm()));
        }
        // Top-down only: the TCP z axis must point down.
        let z = pose.rotation * Vector3::z();
        if (z + Vector3::z()).norm() > 1e-9 {
            return Err(FakeIkError::NotTopDown);
        }
        Ok(JointVector::from_column_slice(&[
            p.x,
            p.y,
            p.z,
            tcp_yaw(pose),
            0.0,
            0.0,
            0.0,
        ]))
    }
    fn fk(&mut self, q: &JointVector) -> Isometry3<f64> {
        top_down(&Vector3::new(q[0], q[1], q[2]), q[3])
    }
}

fn obj(x: f64, y: f64, yaw: f64) -> PoseEstimate {
    let euler = Vector3::new(yaw, 0.0, 0.0);
    PoseEstimate {
        position: Vector3::new(x, y, 0.02),
        velocity: Vector3::zeros(),
        acceleration: Vector3::zeros(),
        euler,
        euler_rate: Vector3::zeros(),
        orientation: from_euler_zyx(&euler),
        age_s: 0.0,
        std_position: 0.001,
    }
}

const PLACE: Place = Place {
    position: [0.3, -0.4, 0.05],
    yaw: 0.0,
};

fn ms(t: u64) -> MonoNs {
    MonoNs(t * 1_000_000)
}

fn home() -> JointVector {
    JointVector::from_column_slice(&[0.4, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0])
}

fn input(now: MonoNs, o: Option<&PoseEstimate>, at_goal: bool) -> TaskInput<'_> {
    TaskInput {
        now,
        object: o,
        fresh: true,
        q: home(),
        at_goal,
        q_ref: home(),
        qd_ref: JointVector::zeros(),
        gripper: None,
    }
}

/// The input of a step with the arm at rest at the task's current goal (the reference there).
fn resting<'a>(t: &Task, now: MonoNs, o: Option<&'a PoseEstimate>) -> TaskInput<'a> {
    let q = t.goal().map_or_else(home, |g| g.goal);
    TaskInput {
        q,
        q_ref: q,
        ..input(now, o, true)
    }
}

fn started() -> (Task, FakeKin) {
    let mut t = Task::new(TaskConfig::default(), PLACE);
    t.start("orange drill", PLACE, ms(0)).unwrap();
    (t, FakeKin::default())
}

#[test]
fn happy_path_through_every_state() {
    let (mut t, mut k) = started();
    assert_eq!(*t.state(), TaskState::Searching);
    assert_eq!(t.object(), "orange drill");
    let o = obj(0.5, 0.1, 0.3);
    // Nothing seen yet: still searching, no goal.
    let out = t.step(&mut k, &input(ms(100), None, false));
    assert!(!out.state_changed && t.goal().is_none());

    // Seen: Approach with waypoint = pre-grasp 0.05 m above grasp, both top-down at the yaw.
    let out = t.step(&mut k, &input(ms(200), Some(&o), false));
    assert!(out.state_changed && out.goal_changed);
    assert_eq!(*t.state(), TaskState::Approach);
    let g = *t.goal().unwrap();
    let qw = g.waypoint.unwrap();
    assert!(
        (qw[2] - (0.02 + 0.05)).abs() < 1e-12,
        "pre-grasp z {}",
        qw[2]
    );
    assert!((g.goal[2] - 0.02).abs() < 1e-12);
    assert!((qw[0] - 0.5).abs() < 1e-12 && (g.goal[1] - 0.1).abs() < 1e-12);
    assert!((g.goal[3] - 0.3).abs() < 1e-12, "yaw {}", g.goal[3]);
    // The grasp IK is seeded with the pre-grasp solution (nearest to the previous one).
    assert_eq!(k.asked.last().unwrap().1, qw);

    // Not at the goal yet: stays.
    let out = t.step(&mut k, &input(ms(300), Some(&o), false));
    assert_eq!(out, Default::default());
    // At the grasp: close the gripper.
    let out = t.step(&mut k, &resting(&t, ms(400), Some(&o)));
    assert_eq!(*t.state(), TaskState::Grasp);
    assert!(matches!(out.gripper, Some(GripperAction::Close { force_n }) if force_n > 0.0));
    // Waits for the gripper (0.8 s), object pose no longer matters.
    t.step(&mut k, &input(ms(900), None, true));
    assert_eq!(*t.state(), TaskState::Grasp);
    let out = t.step(&mut k, &input(ms(1300), None, true));
    assert_eq!(*t.state(), TaskState::Transport);
    assert!(out.goal_changed);
    let g = *t.goal().unwrap();
    assert!(
        (g.waypoint.unwrap()[2] - (0.05 + 0.10)).abs() < 1e-12,
        "pre-place"
    );
    assert!((g.goal[0] - 0.3).abs() < 1e-12 && (g.goal[2] - 0.05).abs() < 1e-12);
    // Placed: open.
    let out = t.step(&mut k, &input(ms(3000), None, true));
    assert_eq!(*t.state(), TaskState::Release);
    assert!(matches!(out.gripper, Some(GripperAction::Open { .. })));
    t.step(&mut k, &input(ms(3700), None, true));
    assert_eq!(*t.state(), TaskState::Retreat);
    let g = *t.goal().unwrap();
    assert!(g.waypoint.is_none() && (g.goal[2] - 0.15).abs() < 1e-12);
    t.step(&mut k, &input(ms(3800), None, false));
    assert_eq!(*t.state(), TaskState::Retreat);
    t.step(&mut k, &input(ms(4500), None, true));
    assert_eq!(*t.state(), TaskState::Done);
    // A new task may start after Done.
    assert!(t.start("plier", PLACE, ms(5000)).is_ok());
}

#[test]
fn symmetric_gripper_yaw_folds_to_the_nearer_one() {
    assert!((fold_yaw(3.0, 0.0, true) - (3.0 - PI)).abs() < 1e-12);
    assert!((fold_yaw(-3.0, 0.0, true) - (PI - 3.0)).abs() < 1e-12);
    assert!((fold_yaw(3.0, 0.0, false) - 3.0).abs() < 1e-12);
    assert!((fold_yaw(0.1 + 2.0 * PI, 0.0, false) - 0.1).abs() < 1e-12);
    // In the task: object yaw 3.0 rad with the TCP at yaw 0 → grasp at 3.0 − π.
    let (mut t, mut k) = started();
    let o = obj(0.5, 0.1, 3.0);
    t.step(&mut k, &input(ms(10), Some(&o), false));
    assert!((t.goal().unwrap().goal[3] - (3.0 - PI)).abs() < 1e-9);
    // The object turns through π: the fold follows continuously (no half-turn jump).
    let o2 = obj(0.5, 0.1, -3.1);
    t.step(&mut k, &input(ms(20), Some(&o2), false));
    let y = t.goal().unwrap().goal[3];
    assert!((y - (-3.1 + PI)).abs() < 1e-9, "{y}");
    assert!((y - (3.0 - PI)).abs() < 0.2);
}

#[test]
fn retargets_only_beyond_tolerance_with_the_posture_seed() {
    let (mut t, mut k) = started();
    let o = obj(0.5, 0.1, 0.3);
    t.step(&mut k, &input(ms(10), Some(&o), false));
    let v1 = t.goal().unwrap().version;
    let qw1 = t.goal().unwrap().waypoint.unwrap();
    // 3 mm and 0.05 rad: inside the tolerances (5 mm, 0.1 rad) → no new goal.
    let small = obj(0.503, 0.1, 0.35);
    let out = t.step(&mut k, &input(ms(20), Some(&small), false));
    assert!(!out.goal_changed);
    assert_eq!(t.goal().unwrap().version, v1);
    // 3 cm: re-target, new version (MPC resets N_s/N), pre-grasp IK seeded with the canonical
    // posture for the new point, A7 on the turn of the old pre-grasp.
    let n_asked = k.asked.len();
    let moved = obj(0.53, 0.1, 0.3);
    let out = t.step(&mut k, &input(ms(30), Some(&moved), false));
    assert!(out.goal_changed && !out.state_changed);
    let g = *t.goal().unwrap();
    assert!(g.version > v1);
    assert!((g.goal[0] - 0.53).abs() < 1e-12);
    let (pose, seed) = k.asked[n_asked];
    let want = posture_seed(&pose.translation.vector, tcp_yaw(&pose), qw1[6]);
    assert_eq!(seed, want);
    // Yaw beyond tolerance also re-targets.
    let turned = obj(0.53, 0.1, 0.5);
    assert!(
        t.step(&mut k, &input(ms(40), Some(&turned), false))
            .goal_changed
    );
    // at_goal together with a move: the move wins (no grasp on a stale goal).
    let moved2 = obj(0.56, 0.1, 0.5);
    let out = t.step(&mut k, &input(ms(50), Some(&moved2), true));
    assert!(out.goal_changed && out.gripper.is_none());
    assert_eq!(*t.state(), TaskState::Approach);
}

#[test]
fn lost_object_hovers_at_pre_grasp_and_resumes() {
    let (mut t, mut k) = started();
    let o = obj(0.5, 0.1, 0.3);
    t.step(&mut k, &input(ms(10), Some(&o), false));
    let qw = t.goal().unwrap().waypoint.unwrap();
    let out = t.step(&mut k, &input(ms(20), None, false));
    assert!(out.goal_changed && t.hovering());
    let g = *t.goal().unwrap();
    assert_eq!(g.goal, qw);
    assert!(g.waypoint.is_none());
    // While hovering, reaching the hover point does not grasp.
    let out = t.step(&mut k, &input(ms(1000), None, true));
    assert!(out.gripper.is_none() && t.hovering());
    // Re-acquired (even unmoved): approach resumes with waypoint and goal.
    let v = t.goal().unwrap().version;
    let out = t.step(&mut k, &input(ms(1500), Some(&o), false));
    assert!(out.goal_changed && !t.hovering());
    assert!(t.goal().unwrap().version > v && t.goal().unwrap().waypoint.is_some());
    assert_eq!(*t.state(), TaskState::Approach);
}

#[test]
fn lost_too_long_fails() {
    let (mut t, mut k) = started();
    let o = obj(0.5, 0.1, 0.3);
    t.step(&mut k, &input(ms(10), Some(&o), false));
    t.step(&mut k, &input(ms(20), None, false));
    t.step(&mut k, &input(ms(3000), None, false));
    assert_eq!(*t.state(), TaskState::Approach);
    let out = t.step(&mut k, &input(ms(3100), None, false));
    assert!(out.state_changed);
    assert_eq!(*t.state(), TaskState::Failed(FailReason::ObjectLost));
    // Terminal: nothing more happens.
    assert_eq!(
        t.step(&mut k, &input(ms(4000), Some(&o), true)),
        Default::default()
    );
}

#[test]
fn not_found_fails_after_search_timeout() {
    let (mut t, mut k) = started();
    t.step(&mut k, &input(ms(9_999), None, false));
    assert_eq!(*t.state(), TaskState::Searching);
    t.step(&mut k, &input(ms(10_001), None, false));
    assert_eq!(*t.state(), TaskState::Failed(FailReason::NotFound));
    assert_eq!(t.state().code() as u32, 8);
}

#[test]
fn unreachable_object_fails_with_reason() {
    let (mut t, mut k) = started();
    let far = obj(1.2, 0.0, 0.0);
    t.step(&mut k, &input(ms(10), Some(&far), false));
    match t.state() {
        TaskState::Failed(FailReason::Unreachable(why)) => {
            assert!(
                why.contains("pre-grasp") && why.contains("beyond reach"),
                "{why}"
            )
        }
        s => panic!("{s:?}"),
    }
    // Moving out of reach during Approach: the goal stays while it may come back, and the
    // task fails once it has stayed out of reach for lost_timeout_s.
    let (mut t, mut k) = started();
    t.step(&mut k, &input(ms(10), Some(&obj(0.5, 0.0, 0.0)), false));
    let g = *t.goal().unwrap();
    let out = t.step(&mut k, &input(ms(20), Some(&far), false));
    assert!(!out.goal_changed && !out.state_changed);
    assert_eq!(*t.state(), TaskState::Approach);
    assert_eq!(*t.goal().unwrap(), g);
    t.step(&mut k, &input(ms(2000), Some(&far), false));
    assert_eq!(*t.state(), TaskState::Approach);
    // Back in reach in time: re-targeted, the out-of-reach clock restarts.
    let out = t.step(&mut k, &input(ms(2500), Some(&obj(0.51, 0.0, 0.0)), false));
    assert!(out.goal_changed);
    t.step(&mut k, &input(ms(3000), Some(&far), false));
    t.step(&mut k, &input(ms(5500), Some(&far), false));
    assert_eq!(*t.state(), TaskState::Approach);
    t.step(&mut k, &input(ms(6100), Some(&far), false));
    match t.state() {
        TaskState::Failed(FailReason::Unreachable(why)) => assert!(why.contains("beyond reach")),
        s => panic!("{s:?}"),
    }
}

/// A moving object is aimed at `p + v·approach_lead_s` (horizontally), the lead is capped at
/// 0.15 m, and an aimed point out of reach falls back to the estimate itself.
#[test]
fn moving_object_is_a_moving_target() {
    let (mut t, mut k) = started();
    let mut o = obj(0.5, 0.1, 0.0);
    o.velocity = Vector3::new(0.0, 0.08, 0.0);
    t.step(&mut k, &input(ms(10), Some(&o), false));
    let g = *t.goal().unwrap();
    // Aimed at the estimate itself; the table runs along the object's path.
    assert!((g.goal[1] - 0.1).abs() < 1e-12, "y {}", g.goal[1]);
    let m = g.motion.expect("motion table");
    assert_eq!(m.stamp, ms(10));
    for i in 0..m.len {
        let y = 0.1 + 0.08 * i as f64 * m.dt_s;
        assert!((m.goal[i][1] - y).abs() < 1e-12 && (m.waypoint[i][1] - y).abs() < 1e-12);
        assert!((m.waypoint[i][2] - m.goal[i][2] - 0.05).abs() < 1e-12);
    }
    // Slower than moving_target_min_speed_mps: a still target.
    o.velocity = Vector3::new(0.0, 0.01, 0.0);
    o.position.y = 0.2;
    t.step(&mut k, &input(ms(20), Some(&o), false));
    assert!(t.goal().unwrap().motion.is_none());
    // Beyond reach along the way (0.9 m in the fake): the table ends before it.
    let mut edge = obj(0.0, 0.85, 0.0);
    edge.velocity = Vector3::new(0.0, 0.1, 0.0);
    t.step(&mut k, &input(ms(30), Some(&edge), false));
    let m = t.goal().unwrap().motion.expect("table up to the edge");
    assert!(m.len < lbrgrasp_planner::mpc::MOTION_POINTS);
    assert!(m.goal[..m.len].iter().all(|q| q[1] <= 0.9));
}

#[test]
fn moving_object_is_aimed_ahead_with_still_targets() {
    // Following with still targets (moving targets off, intercept off).
    let cfg = TaskConfig {
        moving_target_horizon_s: 0.0,
        ..TaskConfig::default()
    };
    let mut t = Task::new(cfg, PLACE);
    t.start("orange drill", PLACE, ms(0)).unwrap();
    let mut k = FakeKin::default();
    let mut o = obj(0.5, 0.1, 0.0);
    o.velocity = Vector3::new(0.0, 0.08, 0.01);
    t.step(&mut k, &input(ms(10), Some(&o), false));
    let lead = TaskConfig::default().approach_lead_s;
    let g = t.goal().unwrap().goal;
    assert!((g[1] - (0.1 + 0.08 * lead)).abs() < 1e-12, "y {}", g[1]);
    assert!((g[0] - 0.5).abs() < 1e-12 && (g[2] - 0.02).abs() < 1e-12);
    // A wild velocity estimate moves the aim by at most 0.15 m.
    o.velocity = Vector3::new(2.0, 0.0, 0.0);
    o.position.x = 0.52;
    t.step(&mut k, &input(ms(20), Some(&o), false));
    assert!((t.goal().unwrap().goal[0] - 0.67).abs() < 1e-12);
    // Aimed beyond reach (0.9 m in the fake): aimed at the estimate instead.
    let mut edge = obj(0.0, 0.88, 0.0);
    edge.velocity = Vector3::new(0.0, 0.1, 0.0);
    t.step(&mut k, &input(ms(30), Some(&edge), false));
    assert_eq!(*t.state(), TaskState::Approach);
    assert!((t.goal().unwrap().goal[1] - 0.88).abs() < 1e-12);
}

/// Once the TCP has reached the pre-grasp, re-targets go straight to the grasp (no waypoint,
/// which would send it back up); losing the object brings the waypoint back.
#[test]
fn descent_drops_the_waypoint_until_the_object_is_lost() {
    let (mut t, mut k) = started();
    let o = obj(0.5, 0.1, 0.0);
    t.step(&mut k, &input(ms(10), Some(&o), false));
    assert!(t.goal().unwrap().waypoint.is_some());
    // TCP far above: a re-target keeps the waypoint.
    let o2 = obj(0.51, 0.1, 0.0);
    t.step(&mut k, &input(ms(20), Some(&o2), false));
    assert!(t.goal().unwrap().waypoint.is_some());
    // TCP at the pre-grasp of the new target (2 cm off horizontally, 1 cm above): descending.
    let at_pre =
        JointVector::from_column_slice(&[0.53, 0.11, 0.02 + 0.05 + 0.01, 0.0, 0.0, 0.0, 0.0]);
    let o3 = obj(0.52, 0.1, 0.0);
    let mut inp = input(ms(30), Some(&o3), false);
    inp.q_ref = at_pre;
    t.step(&mut k, &inp);
    let g = *t.goal().unwrap();
    assert!(g.waypoint.is_none(), "{g:?}");
    // Further re-targets stay without waypoint even with the TCP elsewhere.
    let out = t.step(&mut k, &input(ms(40), Some(&obj(0.53, 0.1, 0.0)), false));
    assert!(out.goal_changed && t.goal().unwrap().waypoint.is_none());
    // Lost: hover at the pre-grasp; re-acquired with the TCP up there: waypoint again.
    t.step(&mut k, &input(ms(50), None, false));
    assert!(t.hovering());
    let out = t.step(&mut k, &input(ms(60), Some(&obj(0.53, 0.1, 0.0)), false));
    assert!(out.goal_changed && t.goal().unwrap().waypoint.is_some());
}

/// Closing on a moving object: the TCP moving with the object at the grasp point closes;
/// too far, too fast relative to it, or turned beyond the yaw tolerance does not.
#[test]
fn closes_on_a_moving_object_only_when_matched() {
    let v = Vector3::new(0.0, 0.07, 0.0);
    let mut o = obj(0.5, 0.1, 0.0);
    o.velocity = v;
    let qd_with = |vy: f64| JointVector::from_column_slice(&[0.0, vy, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let tcp_at = |x: f64, y: f64, yaw: f64| {
        JointVector::from_column_slice(&[x, y, 0.02, yaw, 0.0, 0.0, 0.0])
    };
    // Sees `o`, then steps once with the controller's reference at `q_ref`, `qd_ref`.
    let run_with = |o: &PoseEstimate, q_ref: JointVector, qd_ref: JointVector| {
        let (mut t, mut k) = started();
        t.step(&mut k, &input(ms(10), Some(o), false));
        let mut inp = input(ms(20), Some(o), false);
        inp.fresh = false;
        inp.q_ref = q_ref;
        inp.qd_ref = qd_ref;
        let out = t.step(&mut k, &inp);
        (out, t.state().clone())
    };
    let run = |q_ref: JointVector, qd_ref: JointVector| run_with(&o, q_ref, qd_ref);
    // Matched: 3 mm behind, same speed → close (not at rest, not at the goal).
    let (out, s) = run(tcp_at(0.5, 0.097, 0.0), qd_with(0.07));
    assert_eq!(s, TaskState::Grasp);
    assert!(matches!(out.gripper, Some(GripperAction::Close { .. })));
    // 2 cm behind at the same speed: no.
    assert_eq!(
        run(tcp_at(0.5, 0.08, 0.0), qd_with(0.07)).1,
        TaskState::Approach
    );
    // At the point but at rest while the object moves at 0.07 m/s: the predicted points
    // 0.2 s ahead are 14 mm apart, along the jaws' closing axis (TCP y at yaw 0), within the
    // 18 mm there (the jaws centre the object) → close.
    assert_eq!(run(tcp_at(0.5, 0.1, 0.0), qd_with(0.0)).1, TaskState::Grasp);
    // The same 14 mm across the jaws (object and gripper turned by π/2) exceeds the 12 mm
    // there → no.
    let mut turned = obj(0.5, 0.1, PI / 2.0);
    turned.velocity = v;
    let across = |q_ref: JointVector, qd_ref: JointVector| run_with(&turned, q_ref, qd_ref).1;
    assert_eq!(
        across(tcp_at(0.5, 0.1, PI / 2.0), qd_with(0.0)),
        TaskState::Approach
    );
    // ... but matched there: close.
    assert_eq!(
        across(tcp_at(0.5, 0.097, PI / 2.0), qd_with(0.07)),
        TaskState::Grasp
    );
    // With the distance test (grasp_close_along_tol_m = 0) the at-rest case does not close.
    let (mut t, mut k) = {
        let cfg = TaskConfig {
            grasp_close_along_tol_m: 0.0,
            ..TaskConfig::default()
        };
        let mut t = Task::new(cfg, PLACE);
        t.start("orange drill", PLACE, ms(0)).unwrap();
        (t, FakeKin::default())
    };
    t.step(&mut k, &input(ms(10), Some(&o), false));
    let mut inp = input(ms(20), Some(&o), false);
    inp.fresh = false;
    inp.q_ref = tcp_at(0.5, 0.1, 0.0);
    inp.qd_ref = qd_with(0.0);
    t.step(&mut k, &inp);
    assert_eq!(*t.state(), TaskState::Approach);
    // Matched position and speed but the yaw 0.3 rad off: no.
    assert_eq!(
        run(tcp_at(0.5, 0.097, 0.3), qd_with(0.07)).1,
        TaskState::Approach
    );
}

#[test]
fn unreachable_place_fails_after_grasp() {
    let far = Place {
        position: [0.0, 0.95, 0.05],
        yaw: 0.0,
    };
    let mut t = Task::new(TaskConfig::default(), PLACE);
    let mut k = FakeKin::default();
    t.start("blue block", far, ms(0)).unwrap();
    let o = obj(0.5, 0.1, 0.3);
    t.step(&mut k, &input(ms(10), Some(&o), false));
    t.step(&mut k, &resting(&t, ms(20), Some(&o)));
    assert_eq!(*t.state(), TaskState::Grasp);
    t.step(&mut k, &input(ms(1000), None, true));
    match t.state() {
        TaskState::Failed(FailReason::Unreachable(why)) => {
            assert!(why.contains("pre-place"), "{why}")
        }
        s => panic!("{s:?}"),
    }
    // Retreat unreachable (place reachable, retreat point not).
    let edge = Place {
        position: [0.0, 0.0, 0.82],
        yaw: 0.0,
    };
    let cfg = TaskConfig {
        pre_place_height_m: 0.0,
        ..TaskConfig::default()
    };
    let mut t = Task::new(cfg, edge);
    t.start("blue block", edge, ms(0)).unwrap();
    t.step(&mut k, &input(ms(10), Some(&o), false));
    t.step(&mut k, &resting(&t, ms(20), Some(&o)));
    t.step(&mut k, &input(ms(1000), None, true));
    assert_eq!(*t.state(), TaskState::Transport);
    t.step(&mut k, &input(ms(2000), None, true));
    t.step(&mut k, &input(ms(3000), None, true));
    assert!(
        matches!(t.state(), TaskState::Failed(FailReason::Unreachable(w)) if w.contains("place"))
    );
}

#[test]
fn stop_holds_and_busy_refuses_a_new_task() {
    let (mut t, mut k) = started();
    let o = obj(0.5, 0.1, 0.3);
    t.step(&mut k, &input(ms(10), Some(&o), false));
    t.step(&mut k, &resting(&t, ms(20), Some(&o)));
    assert_eq!(*t.state(), TaskState::Grasp);
    let err = t.start("plier", PLACE, ms(30)).unwrap_err().to_string();
    assert!(err.contains("busy"), "{err}");
    let q = home();
    t.stop(&q, ms(40));
    assert_eq!(*t.state(), TaskState::Failed(FailReason::Cancelled));
    let g = *t.goal().unwrap();
    assert_eq!(g.goal, q);
    assert!(g.waypoint.is_none());
    // Restart is allowed after a failure; during Searching/Approach a new command re-targets.
    assert!(t.start("plier", PLACE, ms(50)).is_ok());
    t.step(&mut k, &input(ms(60), Some(&o), false));
    assert!(t.start("black tool", PLACE, ms(70)).is_ok());
    assert_eq!(*t.state(), TaskState::Searching);
}

#[test]
fn outside_failures_hold_the_robot() {
    let (mut t, mut k) = started();
    t.step(&mut k, &input(ms(10), Some(&obj(0.5, 0.1, 0.3)), false));
    let q = home();
    t.fail(
        FailReason::PlannerError("solver diverged".into()),
        &q,
        ms(20),
    );
    assert!(matches!(
        t.state(),
        TaskState::Failed(FailReason::PlannerError(_))
    ));
    assert_eq!(t.goal().unwrap().goal, q);
    assert_eq!(t.state().code() as u32, 8);
    // fail() on a terminal task changes nothing.
    let v = t.goal().unwrap().version;
    t.fail(FailReason::ControllerLost, &q, ms(30));
    assert_eq!(t.goal().unwrap().version, v);
}

#[test]
fn top_down_pose_points_down_at_yaw() {
    let p = top_down(&Vector3::new(0.1, 0.2, 0.3), 0.7);
    assert!((p.rotation * Vector3::z() + Vector3::z()).norm() < 1e-12);
    assert!((tcp_yaw(&p) - 0.7).abs() < 1e-12);
    let q = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 0.0),
        UnitQuaternion::from_euler_angles(PI, 0.0, -2.0),
    );
    assert!((tcp_yaw(&q) + 2.0).abs() < 1e-12);
}

#[test]
fn retarget_only_on_a_fresh_measurement() {
    let (mut t, mut k) = started();
    t.step(&mut k, &input(ms(10), Some(&obj(0.5, 0.1, 0.3)), false));
    let v = t.goal().unwrap().version;
    // The prediction drifted 3 cm but no new frame arrived: the goal stays.
    let drifted = obj(0.53, 0.1, 0.3);
    let stale = TaskInput {
        fresh: false,
        ..input(ms(20), Some(&drifted), false)
    };
    assert!(!t.step(&mut k, &stale).goal_changed);
    assert_eq!(t.goal().unwrap().version, v);
    // The next frame confirms it: re-target.
    assert!(
        t.step(&mut k, &input(ms(30), Some(&drifted), false))
            .goal_changed
    );
}

/// Intercept: a moving object is met where it will be `intercept_time_s` ahead; that goal
/// stands while the object heads for it, a new one is chosen when it deviates, and the jaws
/// close from a TCP at rest as the object arrives.
#[test]
fn moving_object_is_intercepted() {
    let cfg = TaskConfig {
        intercept_time_s: 1.5,
        ..TaskConfig::default()
    };
    let lead = cfg.intercept_time_s;
    let mut t = Task::new(cfg, PLACE);
    t.start("orange drill", PLACE, ms(0)).unwrap();
    let mut k = FakeKin::default();
    let mut o = obj(0.5, 0.0, 0.0);
    o.velocity = Vector3::new(0.0, 0.08, 0.0);
    t.step(&mut k, &input(ms(10), Some(&o), false));
    let g = *t.goal().unwrap();
    assert!((g.goal[1] - 0.08 * lead).abs() < 1e-12, "{g:?}");
    assert!(g.waypoint.is_some());
    // Moved 2 cm along its path: still heading for the meeting point → same goal.
    let mut o2 = obj(0.5, 0.02, 0.0);
    o2.velocity = o.velocity;
    let out = t.step(&mut k, &input(ms(260), Some(&o2), false));
    assert!(!out.goal_changed);
    assert_eq!(t.goal().unwrap().version, g.version);
    // Off its path by 3 cm: a new meeting point.
    let mut o3 = obj(0.53, 0.04, 0.0);
    o3.velocity = o.velocity;
    let out = t.step(&mut k, &input(ms(510), Some(&o3), false));
    assert!(out.goal_changed);
    let g3 = t.goal().unwrap().goal;
    assert!((g3[0] - 0.53).abs() < 1e-12 && (g3[1] - (0.04 + 0.08 * lead)).abs() < 1e-12);
    // TCP at rest at the meeting point, the object 0.2 s × 0.08 m/s short of it: close.
    let meet = JointVector::from_column_slice(&[g3[0], g3[1], g3[2], 0.0, 0.0, 0.0, 0.0]);
    let mut o4 = obj(0.53, g3[1] - 0.08 * 0.2, 0.0);
    o4.velocity = o.velocity;
    let mut inp = input(ms(2000), Some(&o4), false);
    inp.fresh = false;
    inp.q_ref = meet;
    let out = t.step(&mut k, &inp);
    assert_eq!(*t.state(), TaskState::Grasp, "{}", t.note());
    assert!(matches!(out.gripper, Some(GripperAction::Close { .. })));
}

/// Gripper feedback (`gripper/state`): a close that ends on nothing opens again and the object is
/// approached anew from the pre-grasp; a held object goes on to the place; after
/// `max_grasp_attempts` empty closes the task fails with `GraspFailed`.
#[test]
fn an_empty_close_re_approaches_and_the_attempts_are_bounded() {
    let cfg = TaskConfig {
        max_grasp_attempts: 2,
        ..TaskConfig::default()
    };
    let mut t = Task::new(cfg, PLACE);
    t.start("orange drill", PLACE, ms(0)).unwrap();
    let mut k = FakeKin::default();
    let o = obj(0.5, 0.1, 0.3);
    t.step(&mut k, &input(ms(100), Some(&o), false));
    assert_eq!(*t.state(), TaskState::Approach);
    let out = t.step(&mut k, &resting(&t, ms(200), Some(&o)));
    assert!(matches!(out.gripper, Some(GripperAction::Close { .. })));
    assert_eq!((t.state().clone(), t.attempts()), (TaskState::Grasp, 1));

    // Still closing, then closed on nothing: open, back to Approach through the pre-grasp.
    let mut inp = TaskInput {
        gripper: Some(GripperFeedback::Moving),
        ..input(ms(300), None, true)
    };
    inp.object = Some(&o);
    t.step(&mut k, &inp);
    assert_eq!(*t.state(), TaskState::Grasp);
    let mut inp = TaskInput {
        gripper: Some(GripperFeedback::Empty),
        ..input(ms(500), None, true)
    };
    inp.object = Some(&o);
    let out = t.step(&mut k, &inp);
    assert!(matches!(out.gripper, Some(GripperAction::Open { .. })));
    assert_eq!(*t.state(), TaskState::Approach);
    assert!(t.note().contains("attempt 1 of 2"), "{}", t.note());
    let g = *t.goal().unwrap();
    assert!(
        g.waypoint.is_some(),
        "the re-approach goes through the pre-grasp"
    );

    // At the grasp again, but the jaws have not opened yet: no close.
    let mut inp = TaskInput {
        gripper: Some(GripperFeedback::Moving),
        ..resting(&t, ms(700), None)
    };
    inp.object = Some(&o);
    inp.fresh = false;
    let out = t.step(&mut k, &inp);
    assert!(out.gripper.is_none() && *t.state() == TaskState::Approach);
    // Opened and the release time passed: the second attempt.
    let mut inp = TaskInput {
        gripper: Some(GripperFeedback::Opened),
        ..resting(&t, ms(1200), None)
    };
    inp.object = Some(&o);
    inp.fresh = false;
    let out = t.step(&mut k, &inp);
    assert!(matches!(out.gripper, Some(GripperAction::Close { .. })));
    assert_eq!(t.attempts(), 2);
    // Empty again: attempts exhausted.
    let out = t.step(
        &mut k,
        &TaskInput {
            gripper: Some(GripperFeedback::Empty),
            ..resting(&t, ms(1500), None)
        },
    );
    assert!(out.state_changed);
    assert_eq!(*t.state(), TaskState::Failed(FailReason::GraspFailed(2)));
}

#[test]
fn a_held_object_goes_on_and_one_lost_while_carried_is_approached_again() {
    let (mut t, mut k) = started();
    let o = obj(0.5, 0.1, 0.3);
    t.step(&mut k, &input(ms(100), Some(&o), false));
    t.step(&mut k, &resting(&t, ms(200), Some(&o)));
    assert_eq!(*t.state(), TaskState::Grasp);
    let held = |now| TaskInput {
        gripper: Some(GripperFeedback::Holding),
        ..input(now, None, true)
    };
    t.step(&mut k, &held(ms(600)));
    assert_eq!(*t.state(), TaskState::Grasp);
    t.step(&mut k, &held(ms(1100)));
    assert_eq!(*t.state(), TaskState::Transport);
    // Slipped out on the way (the jaws closed on nothing): approach it where it is seen.
    let fallen = obj(0.45, 0.0, 0.0);
    let out = t.step(
        &mut k,
        &TaskInput {
            gripper: Some(GripperFeedback::Empty),
            ..input(ms(1500), Some(&fallen), false)
        },
    );
    assert!(matches!(out.gripper, Some(GripperAction::Open { .. })));
    assert_eq!(*t.state(), TaskState::Approach);
    let g = *t.goal().unwrap();
    assert!((g.goal[0] - 0.45).abs() < 1e-12 && g.waypoint.is_some());
    assert!(t.note().contains("lost while carried"), "{}", t.note());
}

#[test]
fn max_grasp_attempts_zero_is_refused() {
    let cfg = TaskConfig {
        max_grasp_attempts: 0,
        ..TaskConfig::default()
    };
    assert!(cfg
        .validate()
        .unwrap_err()
        .to_string()
        .contains("max_grasp_attempts"));
}

/// The predicted path turns only when the object turns with it (a turntable: the path's
/// curvature agrees with the object's yaw rate); a hand turns the object independently of
/// where it carries it, and its path is predicted straight.
#[test]
fn the_path_turns_with_a_turntable_not_with_a_hand() {
    let last_x = |yaw_rate: f64| {
        let (mut t, mut k) = started();
        // On a circle about (0.4, 0.1) of radius 0.1 m at 0.07 m/s: centripetal acceleration
        // v²/r towards the centre.
        let mut o = obj(0.5, 0.1, 0.0);
        o.velocity = Vector3::new(0.0, 0.07, 0.0);
        o.acceleration = Vector3::new(-0.049, 0.0, 0.0);
        o.euler_rate = Vector3::new(yaw_rate, 0.0, 0.0);
        t.step(&mut k, &input(ms(10), Some(&o), false));
        let m = t.goal().unwrap().motion.expect("motion table");
        m.goal[m.len - 1][0]
    };
    // Turntable (yaw rate v/r = 0.7 rad/s): the path bends towards the centre.
    assert!(last_x(0.7) < 0.5 - 0.02, "turntable {}", last_x(0.7));
    // Hand (yaw rate 0.1 rad/s, independent of the path): straight on.
    assert!((last_x(0.1) - 0.5).abs() < 1e-9, "hand {}", last_x(0.1));
}

/// The moving-target horizon stays long for a constant velocity and shrinks to
/// `moving_target_min_horizon_s` for a velocity that keeps changing (a hand).
#[test]
fn the_moving_target_horizon_shrinks_for_unpredictable_motion() {
    let run = |wobble: f64| {
        let (mut t, mut k) = started();
        for i in 0..90u64 {
            let ts = i as f64 * 0.033;
            let mut o = obj(0.5, 0.1 + 0.05 * ts, 0.0);
            // Velocity swinging ±wobble m/s across the path with a 1 s period.
            let vx = wobble * (2.0 * PI * ts).sin();
            o.velocity = Vector3::new(vx, 0.05, 0.0);
            t.step(&mut k, &input(MonoNs(i * 33_000_000), Some(&o), false));
        }
        t.motion_horizon_s()
    };
    let cfg = TaskConfig::default();
    assert_eq!(run(0.0), cfg.moving_target_horizon_s);
    // 0.1 m/s swings once a second: ~0.4 m/s² of unexplained acceleration.
    assert_eq!(run(0.1), cfg.moving_target_min_horizon_s);
}

/// An object seen below the table floor (a flat object, vision a few mm low) gets its grasp
/// point on the floor, the pre-grasp above that; one above the floor keeps its own height.
#[test]
fn the_grasp_point_never_lies_below_the_tcp_floor() {
    let (mut t, mut k) = started();
    t.set_tcp_floor(0.003);
    let mut low = obj(0.5, 0.1, 0.3);
    low.position.z = -0.004;
    t.step(&mut k, &input(ms(200), Some(&low), false));
    let g = *t.goal().expect("an approach goal");
    assert!((g.goal[2] - 0.003).abs() < 1e-12, "grasp z {}", g.goal[2]);
    let qw = g.waypoint.expect("a pre-grasp");
    assert!((qw[2] - 0.053).abs() < 1e-12, "pre-grasp z {}", qw[2]);

    let (mut t, mut k) = started();
    t.set_tcp_floor(0.003);
    t.step(&mut k, &input(ms(200), Some(&obj(0.5, 0.1, 0.3)), false));
    assert!((t.goal().expect("a goal").goal[2] - 0.02).abs() < 1e-12);
}

#[test]
fn no_close_at_rest_away_from_the_object() {
    let (mut t, mut k) = started();
    let o = obj(0.5, 0.1, 0.3);
    t.step(&mut k, &input(ms(100), Some(&o), false));
    assert_eq!(*t.state(), TaskState::Approach);
    // The object goes out of reach: the goal stays and the arm comes to rest at it.
    let far = obj(0.95, 0.1, 0.3);
    t.step(&mut k, &resting(&t, ms(200), Some(&far)));
    let mut inp = resting(&t, ms(300), Some(&far));
    inp.fresh = false;
    let out = t.step(&mut k, &inp);
    assert!(
        out.gripper.is_none() && *t.state() == TaskState::Approach,
        "closed at rest on nothing: {}",
        t.note()
    );
    // Seen again within reach, at the arm's grasp: it closes.
    let back = obj(0.505, 0.1, 0.3);
    let out = t.step(&mut k, &resting(&t, ms(400), Some(&back)));
    assert!(
        matches!(out.gripper, Some(GripperAction::Close { .. })),
        "{}",
        t.note()
    );
}

/// Whether the task on `object` closes at rest with the TCP `off_m` across the jaws from the
/// grasp of a still object.
fn closes_at_rest_off_across(object: &str, off_m: f64) -> bool {
    let mut t = Task::new(TaskConfig::default(), PLACE);
    let objects = [
        (
            "plier",
            ObjectGrip {
                grasp_width_m: 0.018,
                handle_half_length_m: 0.03,
            },
        ),
        (
            "Scale",
            ObjectGrip {
                grasp_width_m: 0.05,
                handle_half_length_m: 0.0,
            },
        ),
    ];
    t.set_objects(
        objects
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect(),
    );
    t.start(object, PLACE, ms(0)).unwrap();
    let mut k = FakeKin::default();
    let yaw = 0.3;
    let o = obj(0.5, 0.1, yaw);
    t.step(&mut k, &input(ms(100), Some(&o), false));
    let mut inp = resting(&t, ms(200), Some(&o));
    inp.fresh = false;
    // Across the jaws is the TCP's x axis (at the gripper's yaw).
    inp.q_ref[0] += off_m * yaw.cos();
    inp.q_ref[1] += off_m * yaw.sin();
    t.step(&mut k, &inp).gripper.is_some()
}

#[test]
fn a_listed_object_closes_within_what_the_jaws_capture_on_it() {
    let cfg = TaskConfig::default();
    let mut t = Task::new(cfg, PLACE);
    let scale = ObjectGrip {
        grasp_width_m: 0.05,
        handle_half_length_m: 0.0,
    };
    t.set_objects([("the scale".to_string(), scale)].into_iter().collect());
    // Unlisted: the [task] tolerances.
    t.start("plier", PLACE, ms(0)).unwrap();
    let (across, along, z) = t.close_tolerances();
    assert_eq!(
        (across, along, z),
        (
            cfg.grasp_close_tol_m,
            cfg.grasp_close_along_tol_m,
            cfg.grasp_close_tol_m
        )
    );
    // Listed (the phrase as a command gives it): margin inside the pads' half-width across,
    // inside half the free opening along.
    t.start("The Scale", PLACE, ms(0)).unwrap();
    let (across, along, z) = t.close_tolerances();
    let m = cfg.grasp_close_margin_m;
    assert!((across - (cfg.gripper_pad_half_width_m - m)).abs() < 1e-12);
    assert!((along - (0.5 * (cfg.gripper_open_width_m - 0.05) - m)).abs() < 1e-12);
    assert_eq!(z, cfg.grasp_close_tol_m);
    assert!(across < cfg.grasp_close_tol_m && along < cfg.grasp_close_along_tol_m);

    // Contact comes when the jaws have travelled from the open width to the grasp width.
    assert_eq!(
        t.close_lead_s(),
        cfg.grasp_close_lead_s,
        "no closing speed set"
    );
    let fast = TaskConfig {
        gripper_close_speed_mps: 0.2,
        ..cfg
    };
    let mut t = Task::new(fast, PLACE);
    t.set_objects([("scale".to_string(), scale)].into_iter().collect());
    t.start("plier", PLACE, ms(0)).unwrap();
    assert_eq!(t.close_lead_s(), cfg.grasp_close_lead_s, "unlisted");
    t.start("scale", PLACE, ms(0)).unwrap();
    assert!((t.close_lead_s() - (cfg.gripper_open_width_m - 0.05) / 0.2).abs() < 1e-12);

    // 10 mm off across the jaws: inside the plier's handle, outside the scale's capture.
    assert!(closes_at_rest_off_across("plier", 0.010));
    assert!(!closes_at_rest_off_across("scale", 0.010));
    assert!(closes_at_rest_off_across("scale", 0.005));

    // Figures the gripper cannot take are refused by name.
    let wide = ObjectGrip {
        grasp_width_m: 0.09,
        handle_half_length_m: 0.0,
    };
    let e = wide
        .validate("crate", cfg.gripper_open_width_m)
        .unwrap_err();
    assert!(
        e.contains("\"crate\"") && e.contains("grasp_width_m"),
        "{e}"
    );
    let bad = ObjectGrip {
        grasp_width_m: 0.02,
        handle_half_length_m: -0.01,
    };
    assert!(bad.validate("x", 0.08).unwrap_err().contains("handle"));
}
