//! Grasp trials offline, in simulated time: the planner daemon's core (`daemon::Core`: filter,
//! task, MP-TrajOpt on Clarabel, analytic IK — the code `lbr-planner run` runs) against the rig's
//! scene, vision stand-in and gripper, with a controller that tracks every segment exactly.
//!
//! A development tool for the task's strategy, not the acceptance test: no UDP, no IPC, no
//! dynamics, no controller lag, and a solve takes no simulated time, so it is optimistic where
//! the rig is not. The core runs in simulated time (`Core::set_simulated_time`, no solver time
//! limit), so a trial's result depends on its seed alone, not on the host's load. It runs the
//! campaign's trial list (trial `i` has seed `seed + i`, the same object, motion and seed as
//! `lbr-hil campaign`) several times faster than real time.
//!
//! `cargo run --release -p lbrgrasp-hil --example offline -- [--trials N] [--seed S]
//!  [--motion M] [--first K] [--planner-config FILE] [--no-gripper-state] [--verbose|--trace]`
use std::collections::BTreeMap;
use std::path::Path;

use lbrgrasp_hil::rig::{run_grasp_height_m, run_place_m};
use lbrgrasp_hil::runs::campaign::trial_plan;
use lbrgrasp_hil::world::gripper::{Gripper, GripperCommand, GripperEventKind};
use lbrgrasp_hil::world::scene::{MotionKind, ObjectKind, ObjectMotion, Scene};
use lbrgrasp_hil::world::vision::{QueryOutcome, VisionSim};
use lbrgrasp_hil::world::SceneFileConfig;
use lbrgrasp_planner::daemon::{AnalyticIk, Core, MpcOptimizer, Outbox, PlannerConfig};
use lbrgrasp_planner::filter::MonoNs;
use lbrgrasp_planner::task::{Kinematics, TaskState};
use lbrgrasp_shared::msg::{self, ControllerState, ObjectPose, Phrase, PlannerCommand};
use lbrgrasp_shared::traj::Segment;

const DT_S: f64 = 0.002;
/// Robot clock = host clock + this (separate time domains, as on the rig).
const ROBOT_OFFSET_NS: u64 = 5_000_000_000;
const Q0: [f64; 7] = [0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0];
/// Options: MP-TrajOpt parameters to try (not in planner.toml) and what to print.
#[derive(Default)]
struct Tune {
    sigma: Option<f64>,
    sigma_moving: Option<f64>,
    gamma: Option<f64>,
    d_min: Option<f64>,
    /// The vision stand-in's frames carry the true pose (timing, dropouts kept).
    perfect_vision: bool,
    /// Print state changes and per-trial figures; `trace`: also the signals every 0.1 s.
    verbose: bool,
    trace: bool,
    /// Feed `gripper/state` to the planner (else a miss ends the trial).
    feedback: bool,
    /// Replanning period in s instead of the configuration's.
    replan_period_s: Option<f64>,
    /// The drawn object speed times this.
    speed_scale: f64,
}

struct Stat {
    e: f64,
    v: f64,
    ok: bool,
    fe: f64,
    fv: f64,
    h: f64,
    dz: f64,
    /// Aimed goal (now) to the truth, horizontal, m.
    ae: f64,
    /// TCP to the aimed goal (now), horizontal, m.
    te: f64,
    /// The task's unexplained acceleration, m/s².
    accel: f64,
    /// The pose filter's weight of its agile model.
    agile: f64,
}

struct Outcome {
    grasped: bool,
    t_s: f64,
    why: String,
}

/// Horizontal TCP-to-object distance (m) from which on the arm counts as following the object.
const FOLLOWING_M: f64 = 0.1;

/// What a trial measured for the replanning-rate comparison.
#[derive(Default)]
struct Follow {
    /// TCP to the grasp pose, horizontal, m, every step of Approach once the TCP has first come
    /// within [`FOLLOWING_M`] of it (following, not the transit from afar).
    tcp_to_object_m: Vec<f64>,
    following: bool,
    /// Closes that grasped and that missed.
    hits: u32,
    misses: u32,
    /// Optimiser steps run.
    solves: u64,
    /// Poses the filter gated out, and runs of them it took as a manoeuvre.
    rejected: u64,
    manoeuvres: u64,
}

fn planner_config(path: &Path, scene: &SceneFileConfig, kind: ObjectKind) -> PlannerConfig {
    let text = std::fs::read_to_string(path).expect("planner config");
    let mut cfg = PlannerConfig::from_toml(&text).expect("planner config");
    // As the rig writes it for a run: the scene's place box, the object's grasp height.
    if let Some(p) = cfg.places.get_mut(&cfg.default_place) {
        p.position = run_place_m(scene, kind);
        p.yaw = 0.0;
    }
    cfg.task.grasp_height_m = run_grasp_height_m(kind);
    cfg
}

/// One offline trial in progress: the planner core and the world it acts on.
struct Sim {
    core: Core<MpcOptimizer, AnalyticIk>,
    fk: AnalyticIk,
    scene: Scene,
    vision: VisionSim,
    gripper: Gripper,
    active: Option<Segment>,
    pending: Option<Segment>,
    out: Outbox,
    last_state: String,
    gripper_cmd_seq: u64,
    gripper_state_seq: u64,
    misses: u32,
    stats: Vec<Stat>,
    follow: Follow,
}

impl Sim {
    /// Copies the planner's optimiser and filter counters into the trial's figures.
    fn count_solves(&mut self) {
        let c = self.core.counters();
        self.follow.solves = c.solves;
        self.follow.rejected = c.poses_rejected;
        self.follow.manoeuvres = c.manoeuvres;
    }

    /// Steps the trial to its outcome, or to the 90 s time limit.
    fn run(mut self, tune: &Tune) -> (Outcome, Follow) {
        let mut t = 0.0;
        while t < 90.0 {
            t += DT_S;
            if let Some(o) = self.step(t, tune) {
                self.count_solves();
                return (o, self.follow);
            }
        }
        summary(&mut self.stats);
        self.count_solves();
        let o = Outcome {
            grasped: false,
            t_s: t,
            why: format!("timeout in {}", self.last_state),
        };
        (o, self.follow)
    }

    /// The planner core on the shipped configuration (with the tuning applied) in simulated
    /// time, the scene, the vision stand-in and the gripper; the grasp command sent.
    fn new(
        planner_toml: &Path,
        scene_cfg: &SceneFileConfig,
        kind: ObjectKind,
        motion: MotionKind,
        seed: u64,
        tune: &Tune,
    ) -> Self {
        let mut cfg = planner_config(planner_toml, scene_cfg, kind);
        if let Some(p) = tune.replan_period_s {
            cfg.daemon.replan_period_s = p;
            // The lockstep solve time is not used offline (a solve takes no simulated time) but
            // must fit the period for the configuration to validate.
            let budget = p - cfg.daemon.publish_lead_s;
            cfg.lockstep.solve_s = cfg.lockstep.solve_s.min(0.5 * budget);
        }
        let mut params = cfg.mpc_params();
        // Simulated time has no solve budget: Clarabel's wall-clock limit would make a loaded
        // host change the result (MaxTime). With it lifted, a trial depends on its seed alone.
        params.solver.time_limit_s = 10.0;
        if let Some(v) = tune.sigma {
            params.sigma = v;
        }
        if let Some(v) = tune.sigma_moving {
            params.sigma_moving = v;
        }
        if let Some(v) = tune.d_min {
            params.d_min = v;
        }
        if let Some(v) = tune.gamma {
            params.gamma = v;
        }
        let fk = AnalyticIk::new(&cfg.tcp, cfg.daemon.joint_limit_margin_rad);
        let kin = AnalyticIk::new(&cfg.tcp, cfg.daemon.joint_limit_margin_rad);
        let opt = MpcOptimizer::new(params).expect("optimiser");
        let mut core = Core::new(cfg, opt, kin).expect("core");
        // A solve takes no simulated time: the run depends on its seed alone.
        core.set_simulated_time();
        // As the rig draws it: the drawn speed times the scale.
        let speed = (tune.speed_scale != 1.0).then(|| {
            ObjectMotion::new(&scene_cfg.scene, kind.spec(), motion, None, seed).speed_mps()
                * tune.speed_scale
        });
        let scene = Scene::single(&scene_cfg.scene, kind, motion, speed, seed);
        let vision = VisionSim::new(scene_cfg.vision, seed);
        let gripper = Gripper::new(scene_cfg.gripper);
        let mut out = Outbox::default();
        let text = format!("Please grasp the {}", kind.phrase());
        core.on_command(
            &PlannerCommand::new(1, &text).expect("command"),
            MonoNs(1),
            &mut out,
        );
        Self {
            core,
            fk,
            scene,
            vision,
            gripper,
            active: None,
            pending: None,
            out,
            last_state: String::new(),
            gripper_cmd_seq: 0,
            gripper_state_seq: 0,
            misses: 0,
            stats: Vec::new(),
            follow: Follow::default(),
        }
    }

    /// One step of `DT_S` at scene time `t`; `Some` ends the trial.
    fn step(&mut self, t: f64, tune: &Tune) -> Option<Outcome> {
        let host_ns = (t * 1e9) as u64;
        let (q, qd) = self.track(host_ns);
        self.feed_vision(t, tune);
        if tune.feedback {
            self.feed_gripper_state();
        }
        self.core.tick(MonoNs(host_ns), &mut self.out);
        if let Some(o) = self.route_outbox(t) {
            return Some(o);
        }
        let tcp = self.fk.fk(&nalgebra::SVector::from(q));
        if self.last_state == "Approach" {
            if let Some(g) = self.scene.grasp_pose(0, t) {
                let d = (tcp.translation.vector - g.translation.vector).xy().norm();
                self.follow.following |= d < FOLLOWING_M;
                if self.follow.following {
                    self.follow.tcp_to_object_m.push(d);
                }
            }
        }
        if tune.verbose && self.last_state == "Approach" {
            self.measure(t, host_ns, &tcp, q, qd, tune.trace);
        }
        if let Some(o) = self.gripper_step(t, &tcp, tune) {
            return Some(o);
        }
        self.follow_task(t, tune.verbose)
    }

    /// The controller that tracks every segment exactly: the active segment at robot time,
    /// reported to the core as `controller/state`. Returns the measured q and q̇.
    fn track(&mut self, host_ns: u64) -> ([f64; 7], [f64; 7]) {
        let robot_ns = host_ns + ROBOT_OFFSET_NS;
        if let Some(p) = self.pending.filter(|p| p.t0_ns <= robot_ns) {
            self.active = Some(p);
            self.pending = None;
        }
        let r = self.active.map(|s| s.eval(robot_ns));
        let q = r.map_or(Q0, |r| r.q);
        let qd = r.map_or([0.0; 7], |r| r.qd);
        self.core.on_controller_state(
            &ControllerState {
                t_ns: robot_ns,
                monotonic_ns: host_ns,
                q,
                qd,
                q_d: q,
                qd_d: qd,
                active_segment_id: self.active.map_or(0, |s| s.id),
                pending_segment_id: self.pending.map_or(0, |s| s.id),
                session_state: lbrgrasp_shared::fri::SessionState::CommandingActive.to_wire()
                    as u32,
                ..ControllerState::default()
            },
            MonoNs(host_ns),
        );
        (q, qd)
    }

    /// The vision stand-in's observations due by `t`, to the core.
    fn feed_vision(&mut self, t: f64, tune: &Tune) {
        while let Some(mut o) = self.vision.poll(t, &self.scene) {
            if tune.perfect_vision {
                o.position_m = o.truth.translation.vector;
                o.orientation = o.truth.rotation;
            }
            let qo = o.orientation.quaternion();
            self.core.on_pose(&ObjectPose {
                query_id: o.query_id,
                capture_ns: (o.capture_time_s * 1e9) as u64,
                position: [o.position_m.x, o.position_m.y, o.position_m.z],
                orientation: [qo.w, qo.i, qo.j, qo.k],
                confidence: f64::from(o.confidence),
                label: Phrase::new_truncated(&o.label),
            });
        }
    }

    /// The gripper's state, to the core.
    fn feed_gripper_state(&mut self) {
        self.gripper_state_seq += 1;
        self.core.on_gripper_state(&msg::GripperState {
            seq: self.gripper_state_seq,
            command_seq: self.gripper_cmd_seq,
            status: self.gripper.status(),
            reserved: 0,
            width_m: self.gripper.width_m(),
        });
    }

    /// What the core sent: a vision query, a segment, a gripper command.
    fn route_outbox(&mut self, t: f64) -> Option<Outcome> {
        if let Some(qy) = self.out.query.take() {
            let phrase = qy.phrase.as_str().unwrap_or("").to_string();
            if qy.action != msg::VisionQuery::ACTION_TRACK {
                self.vision.cancel();
            } else if let QueryOutcome::NotDetected =
                self.vision.query(t, &phrase, qy.query_id, &self.scene)
            {
                return Some(Outcome {
                    grasped: false,
                    t_s: t,
                    why: "not detected".into(),
                });
            }
        }
        if let Some(s) = self.out.segment.take() {
            self.pending = Some(s);
        }
        if let Some(g) = self.out.gripper.take() {
            self.gripper_cmd_seq = g.seq;
            self.gripper
                .command(if g.action == msg::GripperCommand::CLOSE {
                    GripperCommand::Close { force_n: g.force_n }
                } else {
                    GripperCommand::Open
                });
        }
        self.out.status.clear();
        None
    }

    /// The approach figures of this step (verbose runs): grasp errors, filter and aim errors.
    fn measure(
        &mut self,
        t: f64,
        host_ns: u64,
        tcp: &nalgebra::Isometry3<f64>,
        q: [f64; 7],
        qd: [f64; 7],
        trace: bool,
    ) {
        let Some(c) = self.gripper.check_grasp(&self.scene, 0, t, tcp) else {
            return;
        };
        let (core, fk, scene, gripper) = (&self.core, &mut self.fk, &self.scene, &self.gripper);
        let g = gripper.config();
        let spec = &scene.objects[0].spec.grasp;
        let [ex, ey, ez] = c.offset_in_grasp_m;
        let ok = ex.abs() <= c.across_allowance_m
            && ey.abs() <= 0.5 * (gripper.width_m() - spec.width_m) - g.closing_margin_m
            && ez.abs() <= g.height_tolerance_m
            && c.yaw_error_rad.abs() <= g.yaw_tolerance_rad
            && c.relative_speed_mps <= g.relative_speed_tolerance_mps;
        let truth = scene.objects[0].motion.pose_at(t).translation.vector;
        let v_true = scene.objects[0].motion.velocity_at(t).linear_mps;
        let (fe, fv) = core
            .filter()
            .estimate_at(MonoNs(host_ns))
            .map_or((0.0, 0.0), |e| {
                (
                    (e.position - truth).xy().norm(),
                    (e.velocity - v_true).xy().norm(),
                )
            });
        let aim_q = aim_now(core, t);
        let grasp_z = scene.objects[0].spec.grasp.offset_m[2];
        let (ae, te) = aim_q.map_or((0.0, 0.0), |aq| {
            let a = fk.fk(&aq).translation.vector;
            let truth_g = truth + nalgebra::Vector3::new(0.0, 0.0, grasp_z);
            (
                (a - truth_g).xy().norm(),
                (tcp.translation.vector - a).xy().norm(),
            )
        });
        if trace && ((t / DT_S).round() as u64).is_multiple_of(50) {
            print_trace(core, fk, t, host_ns, [truth, v_true], aim_q, tcp, q, qd);
        }
        let gp = scene
            .grasp_pose(0, t)
            .map_or(tcp.translation.vector, |g| g.translation.vector);
        let d = tcp.translation.vector - gp;
        let accel = core.task().unexplained_accel_mps2();
        self.stats.push(Stat {
            e: c.position_error_m,
            v: c.relative_speed_mps,
            ok,
            fe,
            fv,
            h: d.xy().norm(),
            dz: d.z,
            ae,
            te,
            accel,
            agile: core.filter().agile_weight(),
        });
    }

    /// The gripper at the TCP; a grasp ends the trial, and so does a miss without feedback.
    fn gripper_step(
        &mut self,
        t: f64,
        tcp: &nalgebra::Isometry3<f64>,
        tune: &Tune,
    ) -> Option<Outcome> {
        let ev = self.gripper.step(t, tcp, &mut self.scene)?;
        summary(&mut self.stats);
        match ev.kind {
            GripperEventKind::Grasped { .. } => self.follow.hits += 1,
            GripperEventKind::Missed { .. } => self.follow.misses += 1,
            _ => {}
        }
        match ev.kind {
            GripperEventKind::Grasped { check, .. } => Some(Outcome {
                grasped: true,
                t_s: t,
                why: format!(
                    "grasped {:.1} mm, {:.3} m/s after {} misses",
                    check.position_error_m * 1e3,
                    check.relative_speed_mps,
                    self.misses
                ),
            }),
            GripperEventKind::Missed { reason, check, .. } => {
                let why = match check {
                    Some(c) => format!(
                        "missed ({reason:?}) {:.1} mm {:?} mm, yaw {:.3}, {:.3} m/s",
                        c.position_error_m * 1e3,
                        c.offset_in_grasp_m.map(|v| (v * 1e3).round()),
                        c.yaw_error_rad,
                        c.relative_speed_mps
                    ),
                    None => format!("missed ({reason:?})"),
                };
                self.misses += 1;
                if tune.verbose || !tune.feedback {
                    println!("  {t:6.2} s {why}");
                }
                (!tune.feedback).then_some(Outcome {
                    grasped: false,
                    t_s: t,
                    why,
                })
            }
            _ => None,
        }
    }

    /// The task's state: its changes (verbose), and a failure ends the trial.
    fn follow_task(&mut self, t: f64, verbose: bool) -> Option<Outcome> {
        let st = self.core.task().state().clone();
        let name = format!("{st:?}");
        if name != self.last_state {
            if verbose {
                println!("  {t:6.2} s {name} {}", self.core.task().note());
            }
            self.last_state = name;
        }
        if let TaskState::Failed(f) = st {
            summary(&mut self.stats);
            return Some(Outcome {
                grasped: false,
                t_s: t,
                why: format!("planner failed: {f}"),
            });
        }
        None
    }
}

/// The goal the MPC chases now: the motion table interpolated at `t`.
fn aim_now(core: &Core<MpcOptimizer, AnalyticIk>, t: f64) -> Option<nalgebra::SVector<f64, 7>> {
    core.task().goal().map(|g| match g.motion {
        Some(m) => {
            let x = (t - m.stamp.0 as f64 * 1e-9) / m.dt_s;
            let i = (x.max(0.0).floor() as usize).min(m.len - 1);
            let j = (i + 1).min(m.len - 1);
            let f = (x - i as f64).clamp(0.0, 1.0);
            m.goal[i] * (1.0 - f) + m.goal[j] * f
        }
        None => g.goal,
    })
}

/// The signals of one step (`--trace`): truth, estimate, aim, TCP, lead, and q against the aim.
#[allow(clippy::too_many_arguments)]
fn print_trace(
    core: &Core<MpcOptimizer, AnalyticIk>,
    fk: &mut AnalyticIk,
    t: f64,
    host_ns: u64,
    [truth, v_true]: [nalgebra::Vector3<f64>; 2],
    aim_q: Option<nalgebra::SVector<f64, 7>>,
    tcp: &nalgebra::Isometry3<f64>,
    q: [f64; 7],
    qd: [f64; 7],
) {
    let e = core.filter().estimate_at(MonoNs(host_ns));
    let a = aim_q.map(|aq| fk.fk(&aq).translation.vector);
    let g = core.task().goal();
    println!(
        "    t {t:6.2} truth [{:.3} {:.3}] v [{:.3} {:.3}] est [{:.3} {:.3}] v [{:.3} {:.3}] aim [{:.3} {:.3}] tcp [{:.3} {:.3} {:.3}] lead {:.2} table {} wp {}",
        truth.x, truth.y, v_true.x, v_true.y,
        e.map_or(0.0, |e| e.position.x), e.map_or(0.0, |e| e.position.y),
        e.map_or(0.0, |e| e.velocity.x), e.map_or(0.0, |e| e.velocity.y),
        a.map_or(0.0, |a| a.x), a.map_or(0.0, |a| a.y),
        tcp.translation.x, tcp.translation.y, tcp.translation.z,
        core.task().extra_lead_s(),
        g.and_then(|g| g.motion).map_or(0, |m| m.len),
        g.is_some_and(|g| g.waypoint.is_some()),
    );
    if let Some(aq) = aim_q {
        let dq = nalgebra::SVector::<f64, 7>::from(q) - aq;
        println!(
            "           q - aim [{:.3} {:.3} {:.3} {:.3} {:.3} {:.3} {:.3}] rad, qd [{:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2}]",
            dq[0], dq[1], dq[2], dq[3], dq[4], dq[5], dq[6],
            qd[0], qd[1], qd[2], qd[3], qd[4], qd[5], qd[6]
        );
    }
}

/// Prints the approach's p10/p50 figures (verbose runs) and clears them.
fn summary(stats: &mut Vec<Stat>) {
    if stats.is_empty() {
        return;
    }
    let n = stats.len();
    let ok = stats.iter().filter(|s| s.ok).count();
    let pct = |f: &dyn Fn(&Stat) -> f64| {
        let mut v: Vec<f64> = stats.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        (v[n / 10], v[n / 2])
    };
    let e = pct(&|s| s.e * 1e3);
    let h = pct(&|s| s.h * 1e3);
    let dz = pct(&|s| s.dz * 1e3);
    let v = pct(&|s| s.v);
    let fe = pct(&|s| s.fe * 1e3);
    let fv = pct(&|s| s.fv);
    let ae = pct(&|s| s.ae * 1e3);
    let te = pct(&|s| s.te * 1e3);
    let accel = pct(&|s| s.accel);
    let agile = pct(&|s| s.agile);
    println!(
        "  approach {:.1} s, p10/p50: error {:.1}/{:.1} mm (horizontal {:.1}/{:.1}, height {:.1}/{:.1}), relative speed {:.3}/{:.3} m/s, filter error {:.1}/{:.1} mm {:.3}/{:.3} m/s, aim error {:.1}/{:.1} mm, TCP to aim {:.1}/{:.1} mm, unexplained accel {:.3}/{:.3} m/s², agile weight {:.2}/{:.2}; graspable {:.1} %",
        n as f64 * DT_S,
        e.0, e.1, h.0, h.1, dz.0, dz.1, v.0, v.1, fe.0, fe.1, fv.0, fv.1, ae.0, ae.1, te.0, te.1, accel.0, accel.1, agile.0, agile.1,
        100.0 * ok as f64 / n as f64
    );
    stats.clear();
}

/// Offline grasp trials (see the module documentation).
#[derive(Debug, clap::Parser)]
struct Args {
    /// Trials of the campaign's list to run, from `--first` (trial `i` has seed `seed + i`).
    #[arg(long, default_value_t = 50)]
    trials: usize,
    /// First trial.
    #[arg(long, default_value_t = 0)]
    first: usize,
    /// Campaign seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Only trials of this motion (static, linear, circular, random_walk, moved_once).
    #[arg(long)]
    motion: Option<MotionKind>,
    /// Planner configuration (default: the repository's config/planner.toml).
    #[arg(long)]
    planner_config: Option<std::path::PathBuf>,
    /// MP-TrajOpt σ instead of the paper's.
    #[arg(long)]
    sigma: Option<f64>,
    /// MP-TrajOpt σ while the targets move instead of the configuration's.
    #[arg(long)]
    sigma_moving: Option<f64>,
    /// MP-TrajOpt γ instead of the paper's.
    #[arg(long)]
    gamma: Option<f64>,
    /// MP-TrajOpt d_min instead of the paper's.
    #[arg(long)]
    d_min: Option<f64>,
    /// The vision frames carry the true pose (timing and dropouts kept).
    #[arg(long)]
    perfect_vision: bool,
    /// No `gripper/state` (a gripper without feedback): a miss ends the trial.
    #[arg(long)]
    no_gripper_state: bool,
    /// Print state changes and per-trial medians.
    #[arg(long)]
    verbose: bool,
    /// Also print the signals every 0.1 s.
    #[arg(long)]
    trace: bool,
    /// Replanning period in s instead of the configuration's `daemon.replan_period_s`
    /// (0.1 = 10 Hz, 0.04 = 25 Hz, 0.02 = 50 Hz).
    #[arg(long)]
    replan_period_s: Option<f64>,
    /// Object speed: the drawn speed times this (as `lbr-hil campaign --speed-scale`).
    #[arg(long, default_value_t = 1.0)]
    speed_scale: f64,
}

/// The replanning-rate figures over all trials of a run.
#[derive(Default)]
struct Totals {
    moving_dist: Vec<f64>,
    sim_s: f64,
    solves: u64,
    hand_hits: u32,
    hand_closes: u32,
    rejected: u64,
    manoeuvres: u64,
}

impl Totals {
    fn add(&mut self, motion: MotionKind, t_s: f64, f: &Follow) {
        self.sim_s += t_s;
        self.solves += f.solves;
        self.rejected += f.rejected;
        self.manoeuvres += f.manoeuvres;
        if motion != MotionKind::Static {
            self.moving_dist.extend_from_slice(&f.tcp_to_object_m);
        }
        if motion == MotionKind::RandomWalk {
            self.hand_hits += f.hits;
            self.hand_closes += f.hits + f.misses;
        }
    }

    fn print(mut self, cpu_s: f64) {
        let sim_s = self.sim_s.max(1e-9);
        println!(
            "following (moving objects, Approach): TCP to object p50 {:.1} mm, p90 {:.1} mm; \
             hand-held closes hit {}/{}; {} solves, {:.1} per simulated s; \
             CPU {:.1} s for {:.0} simulated s ({:.1} % of one core); \
             poses rejected {}, manoeuvres {}",
            quantile(&mut self.moving_dist, 0.5) * 1e3,
            quantile(&mut self.moving_dist, 0.9) * 1e3,
            self.hand_hits,
            self.hand_closes,
            self.solves,
            self.solves as f64 / sim_s,
            cpu_s,
            self.sim_s,
            100.0 * cpu_s / sim_s,
            self.rejected,
            self.manoeuvres
        );
    }
}

/// CPU time of this process in s (all threads; the planner's solves dominate it).
fn process_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the call only writes it.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return 0.0;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// The share of `v` (sorted in place) at fraction `f`, or 0 for none.
fn quantile(v: &mut [f64], f: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * f).round() as usize]
}

fn main() {
    let args = <Args as clap::Parser>::parse();
    let (trials, first, seed, only) = (args.trials, args.first, args.seed, args.motion);
    let tune = Tune {
        sigma: args.sigma,
        sigma_moving: args.sigma_moving,
        gamma: args.gamma,
        d_min: args.d_min,
        perfect_vision: args.perfect_vision,
        verbose: args.verbose || args.trace,
        trace: args.trace,
        feedback: !args.no_gripper_state,
        replan_period_s: args.replan_period_s,
        speed_scale: args.speed_scale,
    };
    if !(tune.speed_scale.is_finite() && tune.speed_scale >= 0.0) {
        eprintln!("offline: --speed-scale must be finite and >= 0");
        std::process::exit(2);
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let scene_cfg = match SceneFileConfig::load(&root.join("config/scene.toml")) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("offline: {e}");
            std::process::exit(2);
        }
    };
    let planner_toml = args
        .planner_config
        .unwrap_or_else(|| root.join("config/planner.toml"));
    // Checked once up front: a bad file is an error with its reason, not a panic per trial.
    if let Err(e) = std::fs::read_to_string(&planner_toml)
        .map_err(|e| e.to_string())
        .and_then(|t| {
            PlannerConfig::from_toml(&t)
                .map(|_| ())
                .map_err(|e| e.to_string())
        })
    {
        eprintln!("offline: {}: {e}", planner_toml.display());
        std::process::exit(2);
    }
    let mut totals = Totals::default();
    let mut per: BTreeMap<&str, (u32, u32)> = BTreeMap::new();
    let wall = std::time::Instant::now();
    let cpu0 = process_cpu_s();
    for i in first..trials {
        let (kind, motion) = trial_plan(i);
        if only.is_some_and(|m| m != motion) {
            continue;
        }
        let s = seed.wrapping_add(i as u64);
        let (mut o, f) = Sim::new(&planner_toml, &scene_cfg, kind, motion, s, &tune).run(&tune);
        totals.add(motion, o.t_s, &f);
        if let Some(f) = VisionSim::new(scene_cfg.vision, s).detection_failure() {
            o.why.push_str(&format!(" (vision stand-in: {f})"));
        }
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
    totals.print(process_cpu_s() - cpu0);
}
