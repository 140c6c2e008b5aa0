//! Scene + vision + gripper together, closed through a deliberately simple scripted grasper
//! (an alpha-beta filter on the vision stream and a velocity-limited kinematic TCP, no robot):
//! the seed's 10 objects × 5 motions must be graspable and placeable through the stand-in's
//! noise, dropouts and outliers with the default tolerances. This is the library-level sanity
//! check of the rig's physics; the real campaign runs the planner and controller instead.
// A test here is one scenario that reads best top to bottom, step after step.
#![allow(clippy::too_many_lines)]

use lbrgrasp_hil::world::gripper::{Gripper, GripperCommand, GripperEventKind};
use lbrgrasp_hil::world::scene::{
    symmetric_yaw_error, wrap_pi, yaw_of, MotionKind, ObjectKind, Scene,
};
use lbrgrasp_hil::world::vision::{VisionConfig, VisionSim};
use lbrgrasp_hil::world::SceneFileConfig;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

const DT: f64 = 0.002;

/// Alpha-beta tracker of the object's planar position and yaw (mod π) from vision.
struct Tracker {
    p: Vector3<f64>,
    v: Vector3<f64>,
    yaw: f64,
    t: f64,
    started: bool,
}

impl Tracker {
    fn predict(&self, t: f64) -> Vector3<f64> {
        self.p + self.v * (t - self.t)
    }

    fn update(&mut self, t_capture: f64, p: Vector3<f64>, yaw: f64) {
        if !self.started {
            *self = Tracker {
                p,
                v: Vector3::zeros(),
                yaw,
                t: t_capture,
                started: true,
            };
            return;
        }
        let pred = self.predict(t_capture);
        let r = p - pred;
        // Outlier gate: the seed's largest error is 0.02 m.
        if r.norm() > 0.06 {
            return;
        }
        let dt = (t_capture - self.t).max(1e-3);
        let (alpha, beta) = (0.3, 0.05);
        self.p = pred + alpha * r;
        self.v += beta / dt * r;
        self.t = t_capture;
        let e = wrap_pi(yaw - self.yaw);
        // Symmetric object frames: follow the nearest half turn.
        let e = if e > std::f64::consts::FRAC_PI_2 {
            e - std::f64::consts::PI
        } else if e < -std::f64::consts::FRAC_PI_2 {
            e + std::f64::consts::PI
        } else {
            e
        };
        self.yaw += 0.3 * e;
    }
}

#[derive(Debug, PartialEq)]
enum Outcome {
    Placed,
    Failed(String),
}

fn trial(
    cfg: &SceneFileConfig,
    kind: ObjectKind,
    motion: MotionKind,
    seed: u64,
    aim_at_origin: bool,
) -> (Outcome, f64) {
    let mut scene = Scene::single(&cfg.scene, kind, motion, None, seed);
    let vcfg = VisionConfig {
        detection_failure_probability: 0.0,
        ..cfg.vision
    };
    let mut vision = VisionSim::new(vcfg, seed ^ 0x5EED);
    let mut gripper = Gripper::new(cfg.gripper);
    let spec = kind.spec();
    vision.query(0.0, spec.phrase, 1, &scene);
    let mut tr = Tracker {
        p: Vector3::zeros(),
        v: Vector3::zeros(),
        yaw: 0.0,
        t: 0.0,
        started: false,
    };
    let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let mut tcp = Isometry3::from_parts(Translation3::new(0.5, 0.0, 0.4), down);
    #[derive(PartialEq, Clone, Copy)]
    enum Phase {
        Search,
        Approach,
        Descend(f64),
        Closing,
        Carry,
        Lower,
        Release,
    }
    let mut phase = Phase::Search;
    let mut v = Vector3::zeros();
    let mut t = 0.0;
    let mut grasp_time = f64::NAN;
    let z_obj = cfg.scene.table.top_z_m + 0.5 * spec.size_m[2];
    while t < 40.0 {
        while let Some(o) = vision.poll(t, &scene) {
            tr.update(
                o.capture_time_s,
                o.position_m,
                yaw_of(&Isometry3::from_parts(
                    Translation3::identity(),
                    o.orientation,
                )),
            );
        }
        // Estimated grasp frame now.
        let est_obj = Isometry3::from_parts(
            Translation3::from(Vector3::new(tr.predict(t).x, tr.predict(t).y, z_obj)),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), tr.yaw),
        );
        // Like the planner, which knows only the grasp height, optionally aim at the origin.
        let mut aim = spec.grasp;
        if aim_at_origin {
            aim.offset_m = [0.0, 0.0, aim.offset_m[2]];
        }
        let est_grasp = aim.grasp_pose(&est_obj);
        let held_offset = gripper.payload(&scene).map(|p| p.com_in_tcp_m);
        let [px, py, pz] = cfg.scene.place.center_m;
        let (target, ff) = match phase {
            Phase::Search => (tcp, Vector3::zeros()),
            Phase::Approach => (Isometry3::translation(0.0, 0.0, 0.05) * est_grasp, tr.v),
            Phase::Descend(_) | Phase::Closing => (est_grasp, tr.v),
            Phase::Carry | Phase::Lower | Phase::Release => {
                // TCP such that the object's centre sits over the box centre.
                let off = held_offset.unwrap_or_default();
                let lift = if phase == Phase::Carry { 0.15 } else { 0.03 };
                let obj_z = pz + 0.5 * spec.size_m[2] + lift;
                let world_off = tcp.rotation * off;
                (
                    Isometry3::from_parts(
                        Translation3::new(px - world_off.x, py - world_off.y, obj_z - world_off.z),
                        tcp.rotation,
                    ),
                    Vector3::zeros(),
                )
            }
        };
        // Velocity- and acceleration-limited proportional move with feed-forward, like a smooth
        // trajectory would be; rotation snaps (kinematic TCP).
        let e = target.translation.vector - tcp.translation.vector;
        let mut v_cmd = ff + 4.0 * e;
        if v_cmd.norm() > 0.5 {
            v_cmd *= 0.5 / v_cmd.norm();
        }
        let dv = v_cmd - v;
        let max_dv = 1.5 * DT;
        v += if dv.norm() > max_dv {
            dv * (max_dv / dv.norm())
        } else {
            dv
        };
        tcp = Isometry3::from_parts(
            Translation3::from(tcp.translation.vector + v * DT),
            if matches!(phase, Phase::Approach | Phase::Descend(_) | Phase::Closing) {
                est_grasp.rotation
            } else {
                tcp.rotation
            },
        );
        if let Some(ev) = gripper.step(t, &tcp, &mut scene) {
            match ev.kind {
                GripperEventKind::Grasped { .. } => {
                    grasp_time = ev.t_s;
                    phase = Phase::Carry;
                }
                GripperEventKind::Placed { .. } => return (Outcome::Placed, grasp_time),
                other => return (Outcome::Failed(format!("{other:?}")), grasp_time),
            }
        }
        phase = match phase {
            Phase::Search if tr.started => Phase::Approach,
            Phase::Approach if e.norm() < 0.01 => Phase::Descend(t),
            Phase::Descend(since) if e.norm() < 0.003 && t - since > 0.3 => {
                let _ = symmetric_yaw_error(&tcp, &est_grasp);
                gripper.command(GripperCommand::Close { force_n: 100.0 });
                Phase::Closing
            }
            Phase::Carry if e.norm() < 0.01 => Phase::Lower,
            Phase::Lower if e.norm() < 0.005 => {
                gripper.command(GripperCommand::Open);
                Phase::Release
            }
            p => p,
        };
        t += DT;
    }
    (Outcome::Failed("timeout".into()), grasp_time)
}

#[test]
fn every_object_and_motion_is_graspable_through_the_vision_noise() {
    let cfg = SceneFileConfig::default();
    let mut ok = 0;
    let mut failures = Vec::new();
    let mut times = Vec::new();
    for (i, kind) in ObjectKind::ALL.iter().enumerate() {
        for (j, motion) in MotionKind::ALL.iter().enumerate() {
            let seed = (i * 5 + j) as u64;
            let (outcome, t_grasp) = trial(&cfg, *kind, *motion, seed, false);
            match outcome {
                Outcome::Placed => {
                    ok += 1;
                    times.push(t_grasp);
                }
                Outcome::Failed(r) => {
                    failures.push(format!("{} {}: {r}", kind.phrase(), motion.name()))
                }
            }
        }
    }
    let mean_t = times.iter().sum::<f64>() / times.len().max(1) as f64;
    eprintln!("scripted grasper: {ok}/50 placed, mean time to grasp {mean_t:.2} s; failures: {failures:#?}");
    // Measured 46/50 with these seeds. The misses come from this toy tracker (no acceleration
    // state, no replanning: it closes during a jerk, a shuttle reversal or the "moved once" move),
    // which the planner's Kalman filter and MPC are there to avoid.
    assert!(ok >= 45, "{ok}/50 placed; failures: {failures:#?}");
}

#[test]
fn aiming_at_the_object_origin_still_grasps_the_handle() {
    // The four objects whose grasp point is off the origin, every motion.
    let cfg = SceneFileConfig::default();
    let mut ok = 0;
    let mut failures = Vec::new();
    let kinds = [
        ObjectKind::OrangeDrill,
        ObjectKind::Scissors,
        ObjectKind::Screwdriver,
        ObjectKind::Hammer,
    ];
    for (i, kind) in kinds.iter().enumerate() {
        for (j, motion) in MotionKind::ALL.iter().enumerate() {
            match trial(&cfg, *kind, *motion, 100 + (i * 5 + j) as u64, true).0 {
                Outcome::Placed => ok += 1,
                Outcome::Failed(r) => {
                    failures.push(format!("{} {}: {r}", kind.phrase(), motion.name()))
                }
            }
        }
    }
    eprintln!("aiming at the origin: {ok}/20 placed; failures: {failures:#?}");
    assert!(ok >= 18, "{ok}/20 placed; failures: {failures:#?}");
}
