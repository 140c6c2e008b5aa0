//! The task and MP-TrajOpt following a moving object offline: a perfect pose estimate of an
//! object on a line (conveyor) or a circle (turntable), re-targeted as the task does, under
//! ideal tracking (the next plan starts from the current plan). Prints TCP-to-object distance,
//! TCP height above the grasp and when the task would close — the measurement behind
//! `task.moving_target_horizon_s`.
//!
//! `cargo run --release -p lbrgrasp-planner --example follow -- [line|circle] [SPEED_MPS] [SECONDS]`
use lbrgrasp_planner::daemon::{AnalyticIk, TcpConfig};
use lbrgrasp_planner::filter::{MonoNs, PoseEstimate};
use lbrgrasp_planner::mpc::{Params, Planner, Table};
use lbrgrasp_planner::task::{Kinematics, Place, Task, TaskConfig, TaskInput, TaskState};
use lbrgrasp_shared::model::JointVector;
use nalgebra::{UnitQuaternion, Vector3};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let circle = args.first().is_some_and(|a| a == "circle");
    let speed: f64 = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(0.07);
    let seconds: f64 = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(20.0);
    let tcp = TcpConfig::default();
    let mut kin = AnalyticIk::new(&tcp, 0.05);
    let mut p = Params::iiwa14();
    p.q_margin = 0.05;
    p.table = Some(Table {
        z_min: 0.003,
        tcp_offset: Vector3::from(tcp.position),
        activation_margin: 0.02,
        slack_weight: 1e4,
    });
    p.solver.time_limit_s = 10.0;
    let mut pl = Planner::new(p).expect("planner");
    let q0 = JointVector::from_column_slice(&[0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0]);
    pl.reset(&q0, 0).expect("reset");
    let place = Place {
        position: [0.35, -0.45, 0.10],
        yaw: 0.0,
    };
    let mut task = Task::new(TaskConfig::default(), place);
    task.start("thing", place, MonoNs(0)).expect("start");
    let (c, r, z) = (Vector3::new(0.55, 0.0, 0.035), 0.10, 0.035);
    // Position, velocity, acceleration, yaw, yaw rate.
    let object = |t: f64| -> (Vector3<f64>, Vector3<f64>, Vector3<f64>, f64, f64) {
        if circle {
            let w = speed / r;
            let a = w * t;
            (
                c + Vector3::new(r * a.cos(), r * a.sin(), 0.0),
                Vector3::new(-r * w * a.sin(), r * w * a.cos(), 0.0),
                Vector3::new(-r * w * w * a.cos(), -r * w * w * a.sin(), 0.0),
                a,
                w,
            )
        } else {
            (
                Vector3::new(0.50, -0.25 + speed * t, z),
                Vector3::new(0.0, speed, 0.0),
                Vector3::zeros(),
                0.3,
                0.0,
            )
        }
    };
    let mut version = 0;
    let steps = (seconds / 0.1) as usize;
    for k in 0..steps {
        let t = k as f64 * 0.1;
        let (pos, vel, acc, yaw, w) = object(t);
        let est = PoseEstimate {
            position: Vector3::new(pos.x, pos.y, z),
            velocity: vel,
            acceleration: acc,
            euler: Vector3::new(yaw, 0.0, 0.0),
            euler_rate: Vector3::new(w, 0.0, 0.0),
            orientation: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
            age_s: 0.0,
            std_position: 0.002,
        };
        let x = pl.next_initial_state();
        let (q, qd) = (JointVector::from(x.q), JointVector::from(x.qd));
        let now = MonoNs((t * 1e9) as u64);
        let input = TaskInput {
            now,
            object: Some(&est),
            fresh: true,
            q,
            at_goal: false,
            q_ref: q,
            qd_ref: qd,
            gripper: None,
        };
        let out = task.step(&mut kin, &input);
        if out.gripper.is_some() {
            println!("t {t:.1}: close ({})", task.note());
            break;
        }
        if let Some(g) = task.goal() {
            if g.version != version {
                version = g.version;
                pl.set_targets(g.waypoint.as_ref(), &g.goal)
                    .expect("targets");
                let m = g.motion.map(|m| m.to_target_motion(m.stamp.0));
                pl.set_target_motion(m).expect("motion");
            }
        }
        if *task.state() != TaskState::Approach && *task.state() != TaskState::Searching {
            println!("t {t:.1}: state {:?}", task.state());
            break;
        }
        pl.step().expect("step");
        let tcp_pose = kin.fk(&q);
        let tcp_p = tcp_pose.translation.vector;
        let tcp_v = (kin.fk(&(q + qd * 0.01)).translation.vector - tcp_p) / 0.01;
        let d = (tcp_p - pos).xy().norm();
        let yaw_err =
            lbrgrasp_planner::task::fold_yaw(lbrgrasp_planner::task::tcp_yaw(&tcp_pose), yaw, true)
                - yaw;
        if k % 5 == 0 {
            println!(
                "t {t:.1} d_xy {:.4} m  dz {:.4} m  rel {:.3} m/s  yaw err {:.3}  A7 {:.2} goal A7 {:.2} table end {:.2}  waypoint {} moving {}",
                d,
                tcp_p.z - z,
                (tcp_v - vel).norm(),
                yaw_err,
                q[6],
                task.goal().map_or(0.0, |g| g.goal[6]),
                task.goal().and_then(|g| g.motion).map_or(0.0, |m| m.goal[m.len - 1][6]),
                task.goal().is_some_and(|g| g.waypoint.is_some()),
                task.goal().is_some_and(|g| g.motion.is_some()),
            );
        }
    }
}
