//! Moving targets with the real analytic IK and the real MP-TrajOpt: the canonical grasp
//! posture, the motion table of a moving object, the wrist fold of a turning one, and the task
//! closing on a conveyor and a turntable object under ideal tracking (perfect estimates; the
//! rig adds the vision noise).

use lbrgrasp_planner::daemon::{AnalyticIk, TcpConfig};
use lbrgrasp_planner::filter::{from_euler_zyx, MonoNs, PoseEstimate};
use lbrgrasp_planner::mpc::{Params, Planner, Table, MOTION_POINTS};
use lbrgrasp_planner::task::{
    posture_seed, top_down, GripperAction, Kinematics, Place, Task, TaskConfig, TaskInput,
    TaskState,
};
use lbrgrasp_shared::model::JointVector;
use nalgebra::Vector3;

const PLACE: Place = Place {
    position: [0.35, -0.45, 0.10],
    yaw: 0.0,
};

fn kin() -> AnalyticIk {
    AnalyticIk::new(&TcpConfig::default(), 0.05)
}

fn estimate(p: Vector3<f64>, v: Vector3<f64>, a: Vector3<f64>, yaw: f64, w: f64) -> PoseEstimate {
    let euler = Vector3::new(yaw, 0.0, 0.0);
    PoseEstimate {
        position: p,
        velocity: v,
        acceleration: a,
        euler,
        euler_rate: Vector3::new(w, 0.0, 0.0),
        orientation: from_euler_zyx(&euler),
        age_s: 0.0,
        std_position: 0.002,
    }
}

fn home() -> JointVector {
    JointVector::from_column_slice(&[0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0])
}

/// The task's input with the controller's reference at rest at `q` (rad), no gripper feedback.
fn at_rest<'a>(
    now: MonoNs,
    o: &'a PoseEstimate,
    fresh: bool,
    q: JointVector,
    at_goal: bool,
) -> TaskInput<'a> {
    TaskInput {
        now,
        object: Some(o),
        fresh,
        q,
        at_goal,
        q_ref: q,
        qd_ref: JointVector::zeros(),
        gripper: None,
    }
}

fn first_goal(o: &PoseEstimate) -> lbrgrasp_planner::task::MotionGoal {
    let mut task = Task::new(TaskConfig::default(), PLACE);
    task.start("block", PLACE, MonoNs(0)).unwrap();
    task.step(
        &mut kin(),
        &at_rest(MonoNs(1_000_000), o, true, home(), false),
    );
    assert_eq!(*task.state(), TaskState::Approach);
    *task.goal().expect("a goal")
}

#[test]
fn grasps_use_the_canonical_posture() {
    let mut k = kin();
    // (A7 = A1 − yaw − π must be within its limits for the posture to exist.)
    for (x, y, yaw) in [(0.5, 0.2, 1.3), (0.6, -0.25, -1.2), (0.45, 0.0, 2.0)] {
        let p = Vector3::new(x, y, 0.03);
        let q = k
            .ik(&top_down(&p, yaw), &posture_seed(&p, yaw, 0.0))
            .unwrap();
        assert!(q[2].abs() < 1e-6 && q[4].abs() < 1e-6, "A3, A5 = 0: {q:?}");
        assert!(
            (q[0] - y.atan2(x)).abs() < 1e-6,
            "A1 towards the point: {q:?}"
        );
        let back = k.fk(&q).translation.vector;
        assert!((back - p).norm() < 1e-9);
    }
    // The task's goal for a still object is that posture too.
    let g = first_goal(&estimate(
        Vector3::new(0.55, 0.1, 0.03),
        Vector3::zeros(),
        Vector3::zeros(),
        0.4,
        0.0,
    ));
    assert!(g.motion.is_none(), "still object: still targets");
    assert!(
        g.goal[2].abs() < 1e-6 && g.goal[4].abs() < 1e-6,
        "{:?}",
        g.goal
    );
}

#[test]
fn moving_object_targets_follow_its_path() {
    let p0 = Vector3::new(0.5, -0.1, 0.03);
    let v = Vector3::new(0.0, 0.08, 0.0);
    let g = first_goal(&estimate(p0, v, Vector3::zeros(), 0.2, 0.0));
    let m = g.motion.expect("a moving object has a motion table");
    assert_eq!(m.len, MOTION_POINTS);
    let mut k = kin();
    for i in 0..m.len {
        let tau = i as f64 * m.dt_s;
        let tcp = k.fk(&m.goal[i]).translation.vector;
        let want = p0 + v * tau;
        assert!((tcp - want).norm() < 1e-6, "point {i}: {tcp:?} vs {want:?}");
        let pre = k.fk(&m.waypoint[i]).translation.vector;
        let d = pre - want - Vector3::new(0.0, 0.0, 0.05);
        assert!(
            d.norm() < 1e-6,
            "pre-grasp point {i} off by {d:?}: {:?} {:?}",
            m.waypoint[i],
            m.goal[i]
        );
    }
    // On a turntable the table stays on the circle (constant turn rate), not on the tangent.
    let (c, r, w) = (Vector3::new(0.55, 0.0, 0.03), 0.1, 0.8);
    let g = first_goal(&estimate(
        c + Vector3::new(r, 0.0, 0.0),
        Vector3::new(0.0, r * w, 0.0),
        Vector3::new(-r * w * w, 0.0, 0.0),
        0.0,
        w,
    ));
    let m = g.motion.expect("motion table");
    for i in 0..m.len {
        let tcp = k.fk(&m.goal[i]).translation.vector;
        assert!(
            ((tcp - c).xy().norm() - r).abs() < 1e-6,
            "point {i} off the circle"
        );
    }
}

#[test]
fn turning_object_gets_the_fold_with_wrist_travel() {
    // A7 turns down at 0.8 rad/s for this object; the first target must leave A7 at least
    // 1.5 s of travel in that direction.
    let w = 0.8;
    for yaw in [-2.5, -1.0, 0.0, 1.0, 2.5] {
        let g = first_goal(&estimate(
            Vector3::new(0.55, 0.05, 0.03),
            Vector3::new(0.0, 0.02, 0.0),
            Vector3::zeros(),
            yaw,
            w,
        ));
        let m = g.motion.expect("motion table");
        let a7_now = m.goal[0][6];
        let a7_later = m.goal[m.len - 1][6];
        let lo = -175f64.to_radians();
        let hi = 175f64.to_radians();
        let room = if a7_later > a7_now {
            hi - a7_now
        } else {
            a7_now - lo
        };
        assert!(
            room >= 1.5 * w,
            "yaw {yaw}: A7 {a7_now:.2} has {room:.2} rad left"
        );
    }
}

#[test]
fn a_slowly_turning_object_never_winds_the_wrist_into_its_limit() {
    // A hand turns the object slower than the turntable branch notices; each re-target keeps
    // the fold nearest the last one, so a long chase winds A7 up until the grasp is out of
    // reach. Near the limit the fold with the most travel is taken instead.
    let lo = -175f64.to_radians();
    let hi = 175f64.to_radians();
    let mut k = kin();
    let mut task = Task::new(TaskConfig::default(), PLACE);
    task.start("block", PLACE, MonoNs(0)).unwrap();
    let (w, dt) = (0.15, 0.1);
    let mut switches = 0;
    let mut last_a7: Option<f64> = None;
    // Two and a half turns of the object.
    for i in 0..((5.0 * std::f64::consts::PI / w / dt) as u64) {
        let t = i as f64 * dt;
        let yaw = (w * t + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
            - std::f64::consts::PI;
        let o = estimate(
            Vector3::new(0.55, 0.05, 0.03),
            Vector3::zeros(),
            Vector3::zeros(),
            yaw,
            w,
        );
        task.step(
            &mut k,
            &at_rest(MonoNs(1_000_000 + i * 100_000_000), &o, true, home(), false),
        );
        assert_eq!(
            *task.state(),
            TaskState::Approach,
            "at {t:.1} s: {}",
            task.note()
        );
        let a7 = task.goal().expect("a goal").goal[6];
        let room = (hi - a7).min(a7 - lo);
        assert!(
            room >= 0.5,
            "at {t:.1} s, yaw {yaw:.2}: A7 {a7:.2} has {room:.2} rad left"
        );
        if last_a7.is_some_and(|l| (a7 - l).abs() > 2.0) {
            switches += 1;
        }
        last_a7 = Some(a7);
    }
    assert!(switches >= 1, "the chase never changed fold");
}

/// Runs the task and MP-TrajOpt on a perfect estimate of `object(t)` under ideal tracking;
/// returns the time of the close command, if any within `seconds`.
fn closes_within(object: impl Fn(f64) -> PoseEstimate, seconds: f64) -> Option<(f64, TaskState)> {
    let mut k = kin();
    let mut p = Params::iiwa14();
    p.q_margin = 0.05;
    p.table = Some(Table {
        z_min: 0.003,
        tcp_offset: Vector3::new(0.0, 0.0, 0.15),
        activation_margin: 0.02,
        slack_weight: 1e4,
        check_margin: 2e-3,
    });
    p.solver.time_limit_s = 10.0;
    let mut pl = Planner::new(p).unwrap();
    pl.reset(&home(), 0).unwrap();
    let mut task = Task::new(TaskConfig::default(), PLACE);
    task.start("block", PLACE, MonoNs(0)).unwrap();
    let mut version = 0;
    for step in 0..(seconds / 0.1) as usize {
        let t = step as f64 * 0.1;
        let est = object(t);
        let x = pl.next_initial_state();
        let (q, qd) = (JointVector::from(x.q), JointVector::from(x.qd));
        let input = TaskInput::fresh_sighting(MonoNs((t * 1e9) as u64), &est, q, qd);
        let out = task.step(&mut k, &input);
        if let Some(GripperAction::Close { .. }) = out.gripper {
            return Some((t, task.state().clone()));
        }
        let g = *task.goal()?;
        if g.version != version {
            version = g.version;
            pl.set_targets(g.waypoint.as_ref(), &g.goal).unwrap();
            pl.set_target_motion(g.motion.map(|m| m.to_target_motion(m.stamp.0)))
                .unwrap();
        }
        pl.step().unwrap();
    }
    None
}

#[test]
fn closes_on_a_conveyor_and_a_turntable_object_while_moving_with_it() {
    let z = 0.035;
    let line = |t: f64| {
        estimate(
            Vector3::new(0.5, -0.25 + 0.07 * t, z),
            Vector3::new(0.0, 0.07, 0.0),
            Vector3::zeros(),
            0.3,
            0.0,
        )
    };
    let (t, s) = closes_within(line, 8.0).expect("closes on the conveyor");
    assert_eq!(s, TaskState::Grasp);
    assert!(t > 1.0, "closed at {t} s, before it could have got there");
    let (c, r, w) = (Vector3::new(0.55, 0.0, z), 0.1, 0.8);
    let circle = |t: f64| {
        let a = w * t;
        estimate(
            c + Vector3::new(r * a.cos(), r * a.sin(), 0.0),
            Vector3::new(-r * w * a.sin(), r * w * a.cos(), 0.0),
            Vector3::new(-r * w * w * a.cos(), -r * w * w * a.sin(), 0.0),
            a,
            w,
        )
    };
    closes_within(circle, 10.0).expect("closes on the turntable");
}

/// Regression: the flange rotation of a top-down pose is a rotation by about π; the forward
/// kinematics converted it with an iterative method that converged to a wrong rotation for a
/// 1e-16 rad change of A3 and A5 (flange z axis up, TCP 0.3 m off).
#[test]
fn forward_kinematics_is_right_for_rotations_by_pi() {
    let mut k = kin();
    for (a3, a5) in [(0.0, 0.0), (-5.170141319804215e-17, 3.5053809212300073e-16)] {
        for a7 in [-0.22399539359187023, 2.9176, 0.0, 1.0] {
            let q = JointVector::from_column_slice(&[
                -0.02399539359186982,
                0.6953119780329069,
                a3,
                -1.8303680714602197,
                a5,
                0.6159126040966666,
                a7,
            ]);
            let f = lbrgrasp_planner::ik::fk(&q);
            let z = f.rotation * Vector3::z();
            assert!(
                (z + Vector3::z()).norm() < 1e-3,
                "flange z {z:?} for A7 {a7}"
            );
            let tcp = k.fk(&q).translation.vector;
            assert!((tcp.z - 0.08).abs() < 1e-3, "TCP z {} for A7 {a7}", tcp.z);
        }
    }
}

/// The way to the box keeps the canonical posture whatever wrist fold the grasp took: after
/// grasping a turning object (the fold with the most A7 travel, A7 near a limit) the place goal
/// takes the fold whose pre-place solution has A3 ≈ A5 ≈ 0. The fold nearest the grasp yaw had
/// swung A3 and A5 by 1.2–1.4 rad on the rig and swept the carried drill low and wide.
#[test]
fn the_place_goal_keeps_the_canonical_posture_after_a_turntable_grasp() {
    let place = Place {
        position: [0.30, -0.55, 0.0345],
        yaw: 0.0,
    };
    let mut worst: f64 = 0.0;
    for (x, y) in [(0.55, 0.0), (0.50, 0.2), (0.60, -0.2)] {
        for k in 0..12 {
            let yaw = -3.0 + 0.5 * k as f64;
            for w in [0.7, -0.7] {
                let o = estimate(
                    Vector3::new(x, y, 0.03),
                    Vector3::zeros(),
                    Vector3::zeros(),
                    yaw,
                    w,
                );
                let mut task = Task::new(TaskConfig::default(), place);
                task.start("block", place, MonoNs(0)).unwrap();
                let mut k = kin();
                let step = |task: &mut Task, k: &mut AnalyticIk, t_ms: u64, q: JointVector| {
                    task.step(k, &at_rest(MonoNs(t_ms * 1_000_000), &o, false, q, true))
                };
                task.step(&mut k, &at_rest(MonoNs(1_000_000), &o, true, home(), false));
                let Some(g) = task.goal().copied() else {
                    continue; // out of reach at this yaw: nothing to carry
                };
                // At the grasp, at rest: close; after the wait, on to the box.
                step(&mut task, &mut k, 10, g.goal);
                assert_eq!(*task.state(), TaskState::Grasp, "yaw {yaw} w {w}");
                step(&mut task, &mut k, 2000, g.goal);
                assert_eq!(*task.state(), TaskState::Transport, "yaw {yaw} w {w}");
                let t = task.goal().copied().expect("transport goal");
                for q in [t.waypoint.expect("pre-place"), t.goal] {
                    worst = worst.max(q[2].abs() + q[4].abs());
                }
            }
        }
    }
    assert!(
        worst < 0.2,
        "|A3| + |A5| on the way to the box up to {worst:.2} rad"
    );
}
