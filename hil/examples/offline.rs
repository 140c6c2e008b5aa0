//! Grasp trials offline, in simulated time: the planner daemon's core (`daemon::Core`: filter,
//! task, MP-TrajOpt on Clarabel, analytic IK — the code `lbr-planner run` runs) against the rig's
//! scene, vision stand-in and gripper, with a controller that tracks every segment exactly.
//!
//! A development tool for the task's strategy, not the acceptance test: no UDP, no IPC, no
//! dynamics, no controller lag, and a solve takes no simulated time, so it is optimistic where
//! the rig is not. It runs the campaign's trial list (trial `i` has seed `seed + i`, the same
//! object, motion and seed as `lbr-hil campaign`) several times faster than real time.
//!
//! `cargo run --release -p lbrgrasp-hil --example offline -- [--trials N] [--seed S]
//!  [--motion M] [--first K] [--verbose]`
use std::collections::BTreeMap;
use std::path::Path;

use lbrgrasp_hil::campaign::trial_plan;
use lbrgrasp_hil::gripper::{Gripper, GripperCommand, GripperEventKind};
use lbrgrasp_hil::scene::{MotionKind, ObjectKind, Scene, SceneFileConfig};
use lbrgrasp_hil::vision::{QueryOutcome, VisionSim};
use lbrgrasp_planner::daemon::{AnalyticIk, Core, MpcOptimizer, Outbox, PlannerConfig};
use lbrgrasp_planner::filter::MonoNs;
use lbrgrasp_planner::mpc::{Params, Table};
use lbrgrasp_planner::task::{Kinematics, TaskState};
use lbrgrasp_shared::msg::{self, ControllerState, ObjectPose, Phrase, PlannerCommand};
use lbrgrasp_shared::traj::Segment;

const DT_S: f64 = 0.002;
/// Robot clock = host clock + this (separate time domains, as on the rig).
const ROBOT_OFFSET_NS: u64 = 5_000_000_000;
const Q0: [f64; 7] = [0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0];
struct Outcome {
    grasped: bool,
    t_s: f64,
    why: String,
}

fn planner_config(root: &Path, scene: &SceneFileConfig, kind: ObjectKind) -> PlannerConfig {
    let text = std::fs::read_to_string(root.join("config/planner.toml")).expect("planner.toml");
    let mut cfg = PlannerConfig::from_toml(&text).expect("planner config");
    // As the rig writes it (`rig::write_run_configs`): the scene's place box, the object's
    // grasp height.
    let [cx, cy, cz] = scene.scene.place.center_m;
    let z = cz + 0.5 * kind.spec().size_m[2] + 0.01;
    if let Some(p) = cfg.places.get_mut(&cfg.default_place) {
        p.position = [cx, cy, z];
        p.yaw = 0.0;
    }
    cfg.task.grasp_height_m = kind.spec().grasp.offset_m[2];
    cfg
}

fn trial(
    root: &Path,
    scene_cfg: &SceneFileConfig,
    kind: ObjectKind,
    motion: MotionKind,
    seed: u64,
    verbose: bool,
) -> Outcome {
    let cfg = planner_config(root, scene_cfg, kind);
    let mut params = Params::iiwa14();
    params.h_s = cfg.daemon.replan_period_s;
    params.q_margin = cfg.daemon.joint_limit_margin_rad;
    params.table = Some(Table {
        z_min: cfg.daemon.table_tcp_z_min_m,
        tcp_offset: nalgebra::Vector3::from(cfg.tcp.position),
        activation_margin: cfg.daemon.table_activation_margin_m,
        slack_weight: 1e4,
    });
    let mut fk = AnalyticIk::new(&cfg.tcp, cfg.daemon.joint_limit_margin_rad);
    let kin = AnalyticIk::new(&cfg.tcp, cfg.daemon.joint_limit_margin_rad);
    let opt = MpcOptimizer::new(params).expect("optimiser");
    let mut core = Core::new(cfg, opt, kin).expect("core");
    let mut scene = Scene::single(&scene_cfg.scene, kind, motion, None, seed);
    let mut vision = VisionSim::new(scene_cfg.vision, seed);
    let mut gripper = Gripper::new(scene_cfg.gripper);

    let mut active: Option<Segment> = None;
    let mut pending: Option<Segment> = None;
    let mut out = Outbox::default();
    let text = format!("Please grasp the {}", kind.phrase());
    core.on_command(
        &PlannerCommand::new(1, &text).expect("command"),
        MonoNs(1),
        &mut out,
    );
    let mut last_state = String::new();
    let mut t = 0.0;
    while t < 90.0 {
        t += DT_S;
        let host_ns = (t * 1e9) as u64;
        let robot_ns = host_ns + ROBOT_OFFSET_NS;
        if let Some(p) = pending.filter(|p| p.t0_ns <= robot_ns) {
            active = Some(p);
            pending = None;
        }
        let r = active.map(|s| s.eval(robot_ns));
        let q = r.map_or(Q0, |r| r.q);
        let qd = r.map_or([0.0; 7], |r| r.qd);
        core.on_controller_state(
            &ControllerState {
                t_ns: robot_ns,
                monotonic_ns: host_ns,
                q,
                qd,
                q_d: q,
                qd_d: qd,
                active_segment_id: active.map_or(0, |s| s.id),
                pending_segment_id: pending.map_or(0, |s| s.id),
                ..ControllerState::default()
            },
            MonoNs(host_ns),
        );
        while let Some(o) = vision.poll(t, &scene) {
            let qo = o.orientation.quaternion();
            core.on_pose(&ObjectPose {
                query_id: o.query_id,
                capture_ns: (o.capture_time_s * 1e9) as u64,
                position: [o.position_m.x, o.position_m.y, o.position_m.z],
                orientation: [qo.w, qo.i, qo.j, qo.k],
                confidence: f64::from(o.confidence),
                label: Phrase::new_truncated(&o.label),
            });
        }
        core.tick(MonoNs(host_ns), &mut out);
        if let Some(qy) = out.query.take() {
            let phrase = qy.phrase.as_str().unwrap_or("").to_string();
            if qy.action != msg::VisionQuery::ACTION_TRACK {
                vision.cancel();
            } else if let QueryOutcome::NotDetected = vision.query(t, &phrase, qy.query_id, &scene)
            {
                return Outcome {
                    grasped: false,
                    t_s: t,
                    why: "not detected".into(),
                };
            }
        }
        if let Some(s) = out.segment.take() {
            pending = Some(s);
        }
        if let Some(g) = out.gripper.take() {
            gripper.command(if g.action == msg::GripperCommand::CLOSE {
                GripperCommand::Close { force_n: g.force_n }
            } else {
                GripperCommand::Open
            });
        }
        out.status.clear();
        let tcp = fk.fk(&nalgebra::SVector::from(q));
        if let Some(ev) = gripper.step(t, &tcp, &mut scene) {
            match ev.kind {
                GripperEventKind::Grasped { check, .. } => {
                    return Outcome {
                        grasped: true,
                        t_s: t,
                        why: format!(
                            "grasped {:.1} mm, {:.3} m/s",
                            check.position_error_m * 1e3,
                            check.relative_speed_mps
                        ),
                    }
                }
                GripperEventKind::Missed { reason, check, .. } => {
                    return Outcome {
                        grasped: false,
                        t_s: t,
                        why: match check {
                            Some(c) => format!(
                                "missed ({reason:?}) {:.1} mm {:?} mm, yaw {:.3}, {:.3} m/s",
                                c.position_error_m * 1e3,
                                c.offset_in_grasp_m.map(|v| (v * 1e3).round()),
                                c.yaw_error_rad,
                                c.relative_speed_mps
                            ),
                            None => format!("missed ({reason:?})"),
                        },
                    }
                }
                _ => {}
            }
        }
        let st = core.task().state().clone();
        let name = format!("{st:?}");
        if name != last_state {
            if verbose {
                println!("  {t:6.2} s {name} {}", core.task().note());
            }
            last_state = name;
        }
        if let TaskState::Failed(f) = st {
            return Outcome {
                grasped: false,
                t_s: t,
                why: format!("planner failed: {f}"),
            };
        }
    }
    Outcome {
        grasped: false,
        t_s: t,
        why: format!("timeout in {last_state}"),
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let get = |k: &str| {
        args.iter()
            .position(|a| a == k)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let trials: usize = get("--trials").and_then(|v| v.parse().ok()).unwrap_or(50);
    let first: usize = get("--first").and_then(|v| v.parse().ok()).unwrap_or(0);
    let seed: u64 = get("--seed").and_then(|v| v.parse().ok()).unwrap_or(1);
    let only: Option<MotionKind> = get("--motion").and_then(|m| m.parse().ok());
    let verbose = args.iter().any(|a| a == "--verbose");
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let scene_cfg = SceneFileConfig::load(&root.join("config/scene.toml")).expect("scene.toml");
    let mut per: BTreeMap<&str, (u32, u32)> = BTreeMap::new();
    let wall = std::time::Instant::now();
    for i in first..trials {
        let (kind, motion) = trial_plan(i);
        if only.is_some_and(|m| m != motion) {
            continue;
        }
        let s = seed.wrapping_add(i as u64);
        let o = trial(&root, &scene_cfg, kind, motion, s, verbose);
        println!(
            "trial {i:2} seed {s:3} {:12} {:12} {} at {:5.1} s: {}",
            kind.phrase(),
            motion.name(),
            if o.grasped { "OK  " } else { "FAIL" },
            o.t_s,
            o.why
        );
        let e = per.entry(motion.name()).or_default();
        e.1 += 1;
        e.0 += u32::from(o.grasped);
    }
    let (ok, n) = per.values().fold((0, 0), |a, v| (a.0 + v.0, a.1 + v.1));
    for (m, (k, n)) in &per {
        println!("{m:12} {k}/{n}");
    }
    println!(
        "grasped {ok}/{n} in {:.0} s wall",
        wall.elapsed().as_secs_f64()
    );
}
