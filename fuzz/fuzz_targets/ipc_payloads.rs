//! Fuzz target for the IPC payloads of shared::msg as their receivers see them (DESIGN.md "IPC";
//! realtime-and-ipc.md §1.3): any bytes a peer could write into a sample of `vision/query`,
//! `vision/object_pose`, `planner/command`, `planner/status`, `controller/state` and
//! `gripper/command` (trajectory segments have their own target, `segment`).
//!
//! The input is a sequence of messages `[selector][payload bytes …]`, each payload as long as
//! its type (zero-filled at the end of the input). Every payload goes through its `validate`
//! (what the vision side, the rig and the gripper do), and the planner-bound ones also through
//! the planner daemon's own receivers (`Core::on_command`, `on_pose`, `on_controller_state`,
//! with the shipped planner.toml and the analytic IK), in order, so sequences like command →
//! pose → state reach the task logic; selector 7 runs one daemon tick (task step, goal and IK,
//! status). The optimiser here is `NoSolve`: it keeps the daemon's clock bookkeeping but
//! refuses every solve (the daemon's solver-failure path), because one Clarabel set-up and
//! solve per input brought the fuzzer to about one input per second, and the solver is not a
//! decoder of outside input (its inputs are the daemon's own, already validated values).
//!
//! Checks: nothing panics; a text a command validates to parses without panic; and what the
//! daemon publishes in reply (statuses, vision queries, gripper commands) passes the receiving
//! side's validation — the daemon never sends what its peers would refuse.
#![no_main]

use core::mem::size_of;
use std::sync::OnceLock;

use lbrgrasp_fuzz::{from_bytes, Plain};
use lbrgrasp_planner::daemon::{
    AnalyticIk, Core, Optimizer, Outbox, PlannerConfig, RobotNs, StepOut,
};
use lbrgrasp_planner::filter::MonoNs;
use lbrgrasp_planner::language;
use lbrgrasp_shared::msg::{
    ControllerState, GripperCommand, ObjectPose, PlannerCommand, PlannerStatus, VisionQuery,
};
use lbrgrasp_shared::traj::SegmentLimits;
use lbrgrasp_shared::JointVector;
use libfuzzer_sys::fuzz_target;

/// The shipped planner configuration (parsed once; the same file the binary reads).
fn config() -> &'static PlannerConfig {
    static CFG: OnceLock<PlannerConfig> = OnceLock::new();
    CFG.get_or_init(|| {
        PlannerConfig::from_toml(include_str!("../../config/planner.toml"))
            .expect("the shipped planner.toml is valid")
    })
}

/// The daemon's optimiser interface without a solver (see the module documentation): rest at
/// the reset pose, next start moved only by re-basing, every `step` refused.
struct NoSolve {
    h_ns: u64,
    replan_ns: u64,
    q: JointVector,
    t0: RobotNs,
}

impl Optimizer for NoSolve {
    type Snapshot = (JointVector, RobotNs);
    fn h_ns(&self) -> u64 {
        self.h_ns
    }
    fn replan_ns(&self) -> u64 {
        self.replan_ns
    }
    fn reset(&mut self, q: &JointVector, t0: RobotNs) -> Result<(), String> {
        self.q = *q;
        self.t0 = t0;
        Ok(())
    }
    fn set_targets(&mut self, _: Option<&JointVector>, _: &JointVector) -> Result<(), String> {
        Ok(())
    }
    fn next_t0(&self) -> RobotNs {
        self.t0
    }
    fn rebase(&mut self, t0: RobotNs) -> Result<(), String> {
        self.t0 = t0;
        Ok(())
    }
    fn snapshot(&self) -> Option<Self::Snapshot> {
        Some((self.q, self.t0))
    }
    fn restore(&mut self, s: &Self::Snapshot) {
        (self.q, self.t0) = *s;
    }
    fn step(&mut self) -> Result<StepOut, String> {
        Err("no solver in the fuzz target".into())
    }
    fn next_q(&self) -> JointVector {
        self.q
    }
    fn plan_end(&self) -> RobotNs {
        self.t0
    }
}

fn core() -> Core<NoSolve, AnalyticIk> {
    let cfg = config().clone();
    let opt = NoSolve {
        h_ns: (cfg.daemon.sample_period_s * 1e9).round() as u64,
        replan_ns: (cfg.daemon.replan_period_s * 1e9).round() as u64,
        q: JointVector::zeros(),
        t0: RobotNs(0),
    };
    let kin = AnalyticIk::new(&cfg.tcp, cfg.daemon.joint_limit_margin_rad);
    Core::new(cfg, opt, kin).expect("daemon core")
}

fn take<T: Plain>(data: &mut &[u8]) -> T {
    let n = size_of::<T>().min(data.len());
    let (head, tail) = data.split_at(n);
    *data = tail;
    from_bytes(head)
}

/// What the daemon published must be acceptable to its receivers.
fn check_outbox(out: &mut Outbox) {
    for s in out.status.drain(..) {
        if let Err(e) = s.validate() {
            panic!("daemon published an invalid status ({e}): {s:?}");
        }
    }
    if let Some(q) = out.query.take() {
        if let Err(e) = q.validate() {
            panic!("daemon published an invalid vision query ({e}): {q:?}");
        }
    }
    if let Some(g) = out.gripper.take() {
        if let Err(e) = g.validate() {
            panic!("daemon published an invalid gripper command ({e}): {g:?}");
        }
    }
    // A segment planned from a fuzzed controller state (e.g. q outside the joint limits) may
    // be one the controller refuses; that refusal is the designed safe path, so it is only
    // evaluated here, not judged.
    if let Some(seg) = out.segment.take() {
        let _ = seg.validate(&SegmentLimits::iiwa14());
    }
}

fuzz_target!(|data: &[u8]| {
    let mut data = data;
    let mut daemon = None;
    let mut now = MonoNs(1_000_000_000);
    let mut ticks = 0;
    let mut out = Outbox::default();
    while let Some((&sel, rest)) = data.split_first() {
        data = rest;
        // Host time moves forward 1..=256 ms per message, as the daemon loop's clock would.
        now = MonoNs(now.0 + (u64::from(sel >> 3) + 1) * 1_000_000);
        match sel & 7 {
            0 => {
                let q: VisionQuery = take(&mut data);
                if q.validate().is_ok() {
                    q.phrase
                        .as_str()
                        .expect("a validated query has a readable phrase");
                }
                let _ = format!("{q:?}");
            }
            1 => {
                let p: ObjectPose = take(&mut data);
                let _ = p.validate();
                daemon.get_or_insert_with(core).on_pose(&p);
            }
            2 => {
                let c: PlannerCommand = take(&mut data);
                if let Ok(text) = c.validate() {
                    let _ = language::parse(text);
                }
                daemon
                    .get_or_insert_with(core)
                    .on_command(&c, now, &mut out);
            }
            3 => {
                let s: PlannerStatus = take(&mut data);
                if let Ok((state, failure)) = s.validate() {
                    assert_eq!(state as u32, s.state);
                    assert_eq!(failure as u32, s.failure);
                }
            }
            4 => {
                let s: ControllerState = take(&mut data);
                let _ = s.validate();
                daemon.get_or_insert_with(core).on_controller_state(&s, now);
            }
            5 => {
                let g: GripperCommand = take(&mut data);
                if g.validate().is_ok() {
                    assert!(g.width_m.is_finite() && g.force_n.is_finite());
                }
            }
            6 => {
                // A command text straight from the bytes (the language parser's own input).
                let n = usize::from(sel >> 3).min(data.len());
                let (text, rest) = data.split_at(n);
                data = rest;
                let _ = language::parse(&String::from_utf8_lossy(text));
            }
            _ => {
                if ticks < 16 {
                    ticks += 1;
                    daemon.get_or_insert_with(core).tick(now, &mut out);
                }
            }
        }
        check_outbox(&mut out);
    }
});
