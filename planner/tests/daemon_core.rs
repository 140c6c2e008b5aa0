//! Daemon logic without IPC: command replies, the segment chain on the controller clock
//! (advance, same-t0 re-solve, re-base after lateness, rejection), controller loss.

use lbrgrasp_planner::daemon::{Core, Outbox, PlannerConfig};
use lbrgrasp_planner::filter::MonoNs;
use lbrgrasp_planner::task::{tcp_yaw, top_down, FailReason, Kinematics, TaskState};
use lbrgrasp_shared::fri::SessionState;
use lbrgrasp_shared::model::JointVector;
use lbrgrasp_shared::msg::*;
use lbrgrasp_shared::traj::{Segment, SpliceTolerance};
use nalgebra::{Isometry3, Vector3};

mod daemon_support;
use daemon_support::{TestOptimizer, H_NS, Q0};

/// Joint vector = (x, y, z, yaw) of the TCP added to Q0: smooth, reachable, invertible.
struct FakeKin;

/// The fake kinematics' only refusal.
#[derive(Debug, thiserror::Error)]
#[error("beyond reach")]
struct BeyondReach;

impl Kinematics for FakeKin {
    type Error = BeyondReach;

    fn ik(&mut self, pose: &Isometry3<f64>, _q: &JointVector) -> Result<JointVector, BeyondReach> {
        let p = pose.translation.vector;
        if p.norm() > 0.9 {
            return Err(BeyondReach);
        }
        let mut q = JointVector::from(Q0);
        q[0] += p.x * 0.1;
        q[1] += p.y * 0.1;
        q[2] += p.z * 0.1;
        q[6] += tcp_yaw(pose) * 0.1;
        Ok(q)
    }
    /// The inverse of `ik` (a top-down TCP where `ik` put it).
    fn fk(&mut self, q: &JointVector) -> Isometry3<f64> {
        let d = |i: usize| (q[i] - Q0[i]) * 10.0;
        top_down(&Vector3::new(d(0), d(1), d(2)), d(6))
    }
}

const MS: u64 = 1_000_000;
/// Robot clock = host clock + 3 s (different time domains on purpose).
const OFFSET: u64 = 3_000_000_000;

struct Rig {
    core: Core<TestOptimizer, FakeKin>,
    active: Option<Segment>,
    pending: Option<Segment>,
    rejections: u64,
    flags: u32,
    seen: Vec<Segment>,
    status: Vec<PlannerStatus>,
    grippers: Vec<GripperCommand>,
    queries: Vec<VisionQuery>,
    /// The controller's FRI session state.
    session: SessionState,
    /// The controller's reference outside COMMANDING_ACTIVE (the measured pose), rad.
    idle_q: [f64; 7],
}

fn cfg() -> PlannerConfig {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/planner.toml"
    ))
    .unwrap();
    let mut c = PlannerConfig::from_toml(&text).unwrap();
    // The test double steps by h.
    c.daemon.replan_period_s = c.daemon.sample_period_s;
    c
}

impl Rig {
    fn new() -> Self {
        Self {
            core: Core::new(cfg(), TestOptimizer::new(), FakeKin).unwrap(),
            active: None,
            pending: None,
            rejections: 0,
            flags: 0,
            seen: vec![],
            status: vec![],
            grippers: vec![],
            queries: vec![],
            session: SessionState::CommandingActive,
            idle_q: Q0,
        }
    }

    /// Controller state at host time `now_ns`, then one daemon tick; returns the new segment.
    fn tick(&mut self, now_ns: u64) -> Option<Segment> {
        let t = now_ns + OFFSET;
        if let Some(p) = self.pending.filter(|p| p.t0_ns <= t) {
            self.active = Some(p);
            self.pending = None;
        }
        let r = self.active.map(|s| s.eval(t));
        let rest = if self.session == SessionState::CommandingActive {
            Q0
        } else {
            self.idle_q
        };
        let q = r.map_or(rest, |r| r.q);
        let qd = r.map_or([0.0; 7], |r| r.qd);
        self.core.on_controller_state(
            &ControllerState {
                t_ns: t,
                monotonic_ns: now_ns,
                q,
                qd,
                q_d: q,
                qd_d: qd,
                rejections: self.rejections,
                active_segment_id: self.active.map_or(0, |s| s.id),
                pending_segment_id: self.pending.map_or(0, |s| s.id),
                supervisor_flags: self.flags,
                session_state: self.session.to_wire() as u32,
                ..ControllerState::default()
            },
            MonoNs(now_ns),
        );
        let mut out = Outbox::default();
        self.core.tick(MonoNs(now_ns), &mut out);
        self.status.extend(out.status);
        self.grippers.extend(out.gripper);
        self.queries.extend(out.query);
        let s = out.segment?;
        self.seen.push(s);
        Some(s)
    }

    /// Accepts a segment like the controller: checks order, lateness and the splice.
    fn accept(&mut self, s: Segment, now_ns: u64) {
        let t = now_ns + OFFSET;
        assert!(s.t0_ns >= t, "late segment {}", s.id);
        let base = match (self.pending, self.active) {
            (Some(p), _) if p.t0_ns < s.t0_ns => Some(p),
            (_, a) => a,
        };
        if let Some(b) = base {
            s.check_splice(&b.eval(s.t0_ns), &SpliceTolerance::default())
                .unwrap_or_else(|e| panic!("segment {} splice: {e:?}", s.id));
        }
        self.pending = Some(s);
    }

    fn command(&mut self, seq: u64, text: &str, now_ns: u64) -> PlannerStatus {
        let mut out = Outbox::default();
        self.core.on_command(
            &PlannerCommand::new(seq, text).unwrap(),
            MonoNs(now_ns),
            &mut out,
        );
        out.status
            .into_iter()
            .find(|s| s.in_reply_to == seq)
            .unwrap()
    }

    fn pose(&mut self, now_ns: u64, x: f64, y: f64) {
        self.pose_for(1, now_ns, x, y);
    }

    fn pose_for(&mut self, query_id: u64, now_ns: u64, x: f64, y: f64) {
        self.core.on_pose(&ObjectPose {
            query_id,
            capture_ns: now_ns,
            position: [x, y, 0.05],
            orientation: [1.0, 0.0, 0.0, 0.0],
            confidence: 0.9,
            label: Phrase::new("plier").unwrap(),
        });
    }
}

#[test]
fn replies_to_commands() {
    let mut r = Rig::new();
    let s = r.command(1, "make coffee", 0);
    assert_eq!(s.failure, FailureCode::NotUnderstood as u32);
    assert!(s.message.as_str().unwrap().contains("grasp the <object>"));
    let s = r.command(2, "grasp the plier and put it in the sink", 0);
    assert_eq!(s.failure, FailureCode::NotUnderstood as u32);
    assert!(s.message.as_str().unwrap().contains("sink"));
    let s = r.command(3, "grasp the plier and put it in the tray", 0);
    assert_eq!(s.failure, FailureCode::None as u32);
    assert_eq!(s.state, TaskStateCode::Searching as u32);
    assert_eq!(s.target.as_str().unwrap(), "plier");
    let s = r.command(4, "stop", 0);
    assert_eq!(s.failure, FailureCode::Cancelled as u32);
    let mut bad = PlannerCommand::new(5, "x").unwrap();
    bad.text.len = 999;
    let mut out = Outbox::default();
    r.core.on_command(&bad, MonoNs(0), &mut out);
    assert_eq!(out.status[0].failure, FailureCode::NotUnderstood as u32);
    assert_eq!(r.core.counters().invalid_input, 1);
}

/// Drives the rig: the controller takes every segment; returns the final time.
fn run_until(
    r: &mut Rig,
    from_ns: u64,
    to_ns: u64,
    step_ns: u64,
    mut each: impl FnMut(&mut Rig, u64),
) {
    let mut t = from_ns;
    while t < to_ns {
        each(r, t);
        if let Some(s) = r.tick(t) {
            r.accept(s, t);
        }
        t += step_ns;
    }
}

#[test]
fn chain_advances_one_segment_per_period_on_the_controller_clock() {
    let mut r = Rig::new();
    r.command(1, "grasp the plier", 0);
    run_until(&mut r, 0, 2_000 * MS, 5 * MS, |r, t| {
        if t % (33 * MS) == 0 {
            r.pose(t, 0.5, 0.1);
        }
    });
    assert!(r.seen.len() >= 18, "{} segments", r.seen.len());
    for w in r.seen.windows(2) {
        assert!(w[1].id > w[0].id);
        assert_eq!(w[1].t0_ns - w[0].t0_ns, H_NS, "one period apart");
    }
    // Each segment was out well before its t0 (advance right after activation).
    assert_eq!(r.core.counters().resolves, 0);
    assert_eq!(r.core.counters().rebased, 0);
}

#[test]
fn retarget_resolves_the_pending_t0_from_the_same_base() {
    let mut r = Rig::new();
    r.command(1, "grasp the plier", 0);
    run_until(&mut r, 0, 1_000 * MS, 5 * MS, |r, t| {
        if t % (33 * MS) == 0 {
            r.pose(t, 0.5, 0.1);
        }
    });
    let before = r.seen.len();
    let pending = r.pending.unwrap();
    // The object jumps 5 cm (beyond the 1 cm tolerance) — repeatedly, so the filter re-inits.
    let t = 1_000 * MS;
    let mut resolved = None;
    for k in 0..8 {
        let tk = t + k * 5 * MS;
        r.pose(tk, 0.5, 0.15);
        if let Some(s) = r.tick(tk) {
            r.accept(s, tk);
            resolved.get_or_insert((s, tk));
        }
    }
    let (s, _) = resolved.expect("a re-solved segment");
    assert!(r.seen.len() > before);
    if s.t0_ns == pending.t0_ns {
        // Same start as the pending one, new id: it replaces it (splice checked in accept()).
        assert!(s.id > pending.id);
        assert!(r.core.counters().resolves >= 1);
    }
    let g = r.core.task().goal().unwrap();
    assert!(
        (g.goal[1] - (Q0[1] + 0.015)).abs() < 1e-9,
        "goal follows the object"
    );
}

#[test]
fn late_daemon_rebases_onto_the_active_grid() {
    let mut r = Rig::new();
    r.command(1, "grasp the plier", 0);
    run_until(&mut r, 0, 1_000 * MS, 5 * MS, |r, t| {
        if t % (33 * MS) == 0 {
            r.pose(t, 0.5, 0.1);
        }
    });
    let last = *r.seen.last().unwrap();
    // The daemon stalls for 350 ms (3.5 periods): the controller swaps the pending one in and
    // runs on; the next plan must start on the active segment's grid, after now + lead.
    let t_late = 1_000 * MS + 350 * MS;
    r.pose(t_late, 0.5, 0.1);
    let s = r.tick(t_late).expect("a plan after the stall");
    assert!(
        s.t0_ns >= t_late + OFFSET + 10 * MS,
        "starts after now + lead"
    );
    assert_eq!((s.t0_ns - last.t0_ns) % H_NS, 0, "on the sample grid");
    assert!(s.t0_ns - last.t0_ns >= 4 * H_NS);
    r.accept(s, t_late);
    assert_eq!(r.core.counters().rebased, 1);
}

#[test]
fn rejection_replans_the_same_t0() {
    let mut r = Rig::new();
    r.command(1, "grasp the plier", 0);
    run_until(&mut r, 0, 600 * MS, 5 * MS, |r, t| {
        if t % (33 * MS) == 0 {
            r.pose(t, 0.5, 0.1);
        }
    });
    // Run on until a fresh segment is published, then the controller rejects it (e.g. a limit)
    // 5 ms later: it is dropped there and the daemon must plan that t0 again from the base.
    let mut t = 600 * MS;
    loop {
        if let Some(s) = r.tick(t) {
            r.accept(s, t);
            break;
        }
        t += 5 * MS;
    }
    let rejected = r.pending.take().unwrap();
    r.rejections += 1;
    let t = t + 5 * MS;
    let s = r.tick(t).expect("re-planned");
    assert_eq!(s.t0_ns, rejected.t0_ns);
    assert!(s.id > rejected.id);
    r.accept(s, t);
    assert_eq!(r.core.counters().controller_rejections, 1);
}

/// A rejection counted while the controller holds our last segment was someone else's (a
/// second publisher on controller/segment): nothing is re-planned, the chain goes on.
#[test]
fn foreign_rejection_does_not_rewind() {
    let mut r = Rig::new();
    r.command(1, "grasp the plier", 0);
    let mut t = 0;
    let accepted = loop {
        if t % (33 * MS) == 0 {
            r.pose(t, 0.5, 0.1);
        }
        if let Some(s) = r.tick(t) {
            r.accept(s, t);
            if t > 300 * MS {
                break s;
            }
        }
        t += 5 * MS;
    };
    r.rejections += 1;
    let t = t + 5 * MS;
    let next = r.tick(t);
    assert!(
        next.is_none_or(|s| s.t0_ns != accepted.t0_ns),
        "re-planned an accepted t0"
    );
    assert_eq!(r.pending.map(|s| s.id), Some(accepted.id));
    assert_eq!(r.core.counters().controller_rejections, 1);
}

/// A planner (re)started next to a controller that already ran segments numbers its own above
/// the controller's ids (the controller refuses ids that do not increase).
#[test]
fn segment_ids_continue_above_the_controllers() {
    let mut r = Rig::new();
    r.active = Some(Segment::hold(500, 0, Q0));
    r.command(1, "grasp the plier", 0);
    let mut t = 0;
    let first = loop {
        if t % (33 * MS) == 0 {
            r.pose(t, 0.5, 0.1);
        }
        if let Some(s) = r.tick(t) {
            break s;
        }
        t += 5 * MS;
        assert!(t < 2_000 * MS, "no segment");
    };
    assert!(first.id > 500, "id {}", first.id);
}

/// A failed solve (MaxTime under load) is retried half a period later, not at the next tick:
/// three failures in a row fail the task only after they have spanned ~0.1 s.
#[test]
fn failed_solves_back_off_before_the_task_fails() {
    let fail = std::sync::Arc::new(std::sync::atomic::AtomicU32::new(0));
    let mut opt = TestOptimizer::new();
    opt.fail_next = fail.clone();
    let mut r = Rig::new();
    r.core = Core::new(cfg(), opt, FakeKin).unwrap();
    r.command(1, "grasp the plier", 0);
    run_until(&mut r, 0, 300 * MS, 5 * MS, |r, t| {
        if t % (33 * MS) == 0 {
            r.pose(t, 0.5, 0.1);
        }
    });
    fail.store(3, std::sync::atomic::Ordering::Relaxed);
    let mut t = 300 * MS;
    // Until the first failure.
    while r.core.counters().solve_failures == 0 {
        if let Some(s) = r.tick(t) {
            r.accept(s, t);
        }
        t += 5 * MS;
        assert!(t < 1_000 * MS, "no solve attempted");
    }
    let first = t;
    while t < first + 30 * MS {
        r.tick(t);
        t += 5 * MS;
    }
    assert_eq!(r.core.counters().solve_failures, 1, "retried within 30 ms");
    assert!(!r.core.task().state().is_terminal());
    while t < first + 200 * MS {
        r.tick(t);
        t += 5 * MS;
    }
    assert_eq!(r.core.counters().solve_failures, 3);
    assert!(matches!(
        r.core.task().state(),
        TaskState::Failed(FailReason::PlannerError(_))
    ));
}

/// The lateness check counts the wall time a solve takes: a plan finished after its t0 (less
/// the IPC margin) is never published. Under simulated time (`Core::set_simulated_time`, the
/// offline trials, where `now` is not the wall clock) the same slow solve is published, so such
/// a run depends on its inputs alone.
#[test]
fn a_slow_solve_is_late_unless_time_is_simulated() {
    for simulated in [false, true] {
        let sleep = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let mut opt = TestOptimizer::new();
        opt.step_sleep_ms = sleep.clone();
        let mut r = Rig::new();
        r.core = Core::new(cfg(), opt, FakeKin).unwrap();
        if simulated {
            r.core.set_simulated_time();
        }
        r.command(1, "grasp the plier", 0);
        let pose = |r: &mut Rig, t: u64| {
            if t.is_multiple_of(33 * MS) {
                r.pose(t, 0.5, 0.1);
            }
        };
        run_until(&mut r, 0, 300 * MS, 5 * MS, pose);
        assert!(!r.seen.is_empty(), "plans before the slow solves");
        let (published, before) = (r.seen.len(), r.core.counters());
        // Every solve now takes 0.25 s of wall time, longer than any segment's lead (at most
        // one h = 0.1 s ahead of the controller clock).
        sleep.store(250, std::sync::atomic::Ordering::Relaxed);
        run_until(&mut r, 300 * MS, 400 * MS, 5 * MS, pose);
        let after = r.core.counters();
        let late = (after.solve_failures + after.late_dropped)
            - (before.solve_failures + before.late_dropped);
        if simulated {
            assert_eq!(late, 0, "simulated time: no solve is late");
            assert!(
                r.seen.len() > published,
                "simulated time: slow plans published"
            );
        } else {
            assert!(late > 0, "wall time: slow solves counted late");
            assert_eq!(r.seen.len(), published, "wall time: no late plan published");
        }
    }
}

/// A latched supervisor fault in controller/state fails the task at once with the flags in
/// the reason (the controller holds, damped), instead of waiting for a motion that never comes.
#[test]
fn controller_fault_fails_the_task_with_its_flags() {
    let mut r = Rig::new();
    r.command(1, "grasp the plier", 0);
    run_until(&mut r, 0, 300 * MS, 5 * MS, |r, t| {
        if t % (33 * MS) == 0 {
            r.pose(t, 0.5, 0.1);
        }
    });
    assert!(!r.core.task().state().is_terminal());
    r.flags = supervisor_flags::FAULTED | supervisor_flags::TRACKING_ERROR;
    r.tick(300 * MS);
    match r.core.task().state() {
        TaskState::Failed(FailReason::ControllerFault(f)) => assert_eq!(*f, r.flags),
        s => panic!("{s:?}"),
    }
}

#[test]
fn controller_loss_fails_the_task() {
    let mut r = Rig::new();
    r.command(1, "grasp the plier", 0);
    r.tick(0);
    let mut out = Outbox::default();
    r.core.tick(MonoNs(600 * MS), &mut out);
    let st = out.status.last().expect("a status");
    assert_eq!(st.state, TaskStateCode::Failed as u32);
    assert_eq!(st.failure, FailureCode::ControllerLost as u32);
    assert!(out.segment.is_none());
}

#[test]
fn config_is_validated() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/planner.toml"
    ))
    .unwrap();
    assert!(PlannerConfig::from_toml(&text).is_ok());
    let bad = text.replace("default_place = \"box\"", "default_place = \"sink\"");
    assert!(PlannerConfig::from_toml(&bad)
        .unwrap_err()
        .to_string()
        .contains("sink"));
    let bad = text.replace("replan_period_s = 0.1", "replan_period_s = -1.0");
    assert!(PlannerConfig::from_toml(&bad).is_err());
    let bad = text.replace("gate_nis = 22.46", "gate_nis = 22.46\nbogus = 1");
    assert!(PlannerConfig::from_toml(&bad).is_err());
    // Task values: a negative distance or timeout is refused, naming the key.
    for (from, to, key) in [
        (
            "retarget_position_m = 0.005",
            "retarget_position_m = -0.01",
            "task.retarget_position_m",
        ),
        (
            "lost_timeout_s = 3.0",
            "lost_timeout_s = 0.0",
            "task.lost_timeout_s",
        ),
        (
            "approach_lead_s = 0.78",
            "approach_lead_s = -1.0",
            "task.approach_lead_s",
        ),
        (
            "joint_limit_margin_rad = 0.05",
            "joint_limit_margin_rad = -0.05",
            "daemon.joint_limit_margin_rad",
        ),
        (
            "vision_requery_s = 2.0",
            "vision_requery_s = -2.0",
            "daemon.vision_requery_s",
        ),
        // Replanning slower than the sample time: plans would not overlap their successor.
        (
            "replan_period_s = 0.1",
            "replan_period_s = 0.2",
            "daemon.replan_period_s",
        ),
        (
            "sigma_moving = 200.0",
            "sigma_moving = 0.0",
            "mpc.sigma_moving",
        ),
        ("sigma = 20.0", "sigma = -20.0", "mpc.sigma"),
    ] {
        assert!(text.contains(from), "{from}");
        let e = PlannerConfig::from_toml(&text.replace(from, to))
            .unwrap_err()
            .to_string();
        assert!(e.contains(key), "{to}: {e}");
    }
    // The optimiser's replanning period must match the configured one.
    let mut c = cfg();
    c.daemon.replan_period_s = 0.05;
    c.daemon.publish_lead_s = 0.01;
    assert!(Core::new(c, TestOptimizer::new(), FakeKin).is_err());
}

/// `gripper/state`: an invalid report is counted and dropped; a report on an older command says
/// nothing; EMPTY on the close command re-opens the gripper and the task approaches again.
#[test]
fn gripper_state_on_the_close_command_drives_the_retry() {
    let mut r = Rig::new();
    r.command(1, "grasp the plier", 0);
    let mut bad = GripperState {
        seq: 1,
        status: 7,
        ..GripperState::default()
    };
    r.core.on_gripper_state(&bad);
    assert_eq!(r.core.counters().invalid_input, 1);
    bad.status = GripperState::OPENED;
    bad.width_m = f64::NAN;
    r.core.on_gripper_state(&bad);
    assert_eq!(r.core.counters().invalid_input, 2);

    // Approach a still object until the task closes the gripper.
    let mut t = 0;
    while t < 20_000 * MS && r.grippers.is_empty() {
        if t % (33 * MS) == 0 {
            r.pose(t, 0.5, 0.1);
        }
        if let Some(s) = r.tick(t) {
            r.accept(s, t);
        }
        t += 5 * MS;
    }
    let close = *r.grippers.first().expect("the task closes the gripper");
    assert_eq!(close.action, GripperCommand::CLOSE);
    let close_seq = close.seq;
    assert_eq!(*r.core.task().state(), TaskState::Grasp);
    // A report still on the command before (none here: 0) changes nothing.
    r.core.on_gripper_state(&GripperState {
        seq: 2,
        command_seq: close_seq - 1,
        status: GripperState::EMPTY,
        ..GripperState::default()
    });
    r.tick(t);
    assert_eq!(*r.core.task().state(), TaskState::Grasp);
    // Closed on nothing: open, approach again.
    r.core.on_gripper_state(&GripperState {
        seq: 3,
        command_seq: close_seq,
        status: GripperState::EMPTY,
        ..GripperState::default()
    });
    r.pose(t + 5 * MS, 0.5, 0.1);
    r.tick(t + 5 * MS);
    let g = *r.grippers.last().expect("an open command");
    assert_eq!((g.action, g.seq), (GripperCommand::OPEN, close_seq + 1));
    assert_eq!(*r.core.task().state(), TaskState::Approach);
    assert_eq!(r.core.task().attempts(), 1);
}

/// No pose while searching: the phrase goes to `vision/query` again every
/// `daemon.vision_requery_s` (new query id, a status says so) until the search times out; poses
/// of the old query are ignored, the new query's are tracked; a track lost while approaching is
/// asked for again too; 0 turns it off.
#[test]
fn vision_is_asked_again_while_the_object_is_not_seen() {
    let mut r = Rig::new();
    let period = r.core.config().daemon.vision_requery_s;
    assert!(period > 0.6, "above the detector's grounding time");
    let period_ns = (period * 1e9) as u64;
    r.command(1, "grasp the plier", 0);
    run_until(&mut r, 0, period_ns - 50 * MS, 10 * MS, |_, _| {});
    assert_eq!(r.core.counters().requeries, 0);
    run_until(
        &mut r,
        period_ns - 50 * MS,
        period_ns + 50 * MS,
        10 * MS,
        |_, _| {},
    );
    assert_eq!(r.core.counters().requeries, 1);
    let q = r.queries.last().expect("a re-query");
    assert_eq!((q.query_id, q.phrase.as_str().unwrap()), (2, "plier"));
    assert!(r
        .status
        .iter()
        .any(|s| s.message.as_str().unwrap().contains("asked vision again")));

    // The first query's poses no longer count; the second's are tracked.
    let t1 = period_ns + 60 * MS;
    let ignored = r.core.counters().poses_ignored;
    r.pose_for(1, t1, 0.5, 0.1);
    assert_eq!(r.core.counters().poses_ignored, ignored + 1);
    let t2 = t1 + 400 * MS;
    run_until(&mut r, t1, t2, 10 * MS, |r, t| {
        if t % (33 * MS) == 0 {
            r.pose_for(2, t, 0.5, 0.1);
        }
    });
    assert_eq!(r.core.task().state(), &TaskState::Approach);
    assert_eq!(r.core.counters().requeries, 1);

    // Lost while approaching: asked again one period after the track is lost (it is lost
    // `filter.lost_after_s` after the last pose), before the task gives up on the object.
    let lost_ns = (r.core.config().filter.lost_after_s * 1e9) as u64;
    let lost_timeout_ns = (r.core.config().task.lost_timeout_s * 1e9) as u64;
    assert!(lost_ns + period_ns < lost_timeout_ns);
    run_until(
        &mut r,
        t2,
        t2 + lost_ns + period_ns + 100 * MS,
        10 * MS,
        |_, _| {},
    );
    assert_eq!(r.core.counters().requeries, 2);
    assert_eq!(r.queries.last().unwrap().query_id, 3);

    // Off.
    let mut c = r.core.config().clone();
    c.daemon.vision_requery_s = 0.0;
    r.core = Core::new(c, TestOptimizer::new(), FakeKin).unwrap();
    r.queries.clear();
    r.command(2, "grasp the plier", 0);
    run_until(&mut r, 0, 3 * period_ns, 10 * MS, |_, _| {});
    assert_eq!(r.core.counters().requeries, 0);
    assert!(r.queries.is_empty());
}

/// The search still ends: re-queries every period, then Failed(NotFound) at the search
/// timeout, and none after.
#[test]
fn re_queries_stop_when_the_search_times_out() {
    let mut r = Rig::new();
    let cfg = r.core.config().clone();
    r.command(1, "grasp the plier", 0);
    let end = ((cfg.task.search_timeout_s + 3.0) * 1e9) as u64;
    run_until(&mut r, 0, end, 10 * MS, |_, _| {});
    assert_eq!(
        r.core.task().state(),
        &TaskState::Failed(FailReason::NotFound)
    );
    // One per period; the one due at the timeout itself may or may not go out first.
    let n = cfg.task.search_timeout_s / cfg.daemon.vision_requery_s;
    let (lo, hi) = (n.ceil() as u64 - 1, n.floor() as u64);
    let sent = r.core.counters().requeries;
    assert!(
        (lo..=hi).contains(&sent),
        "{sent} re-queries, expected {lo}..={hi}"
    );
    assert_eq!(r.queries.len() as u64, sent);
}

#[test]
fn a_chain_starts_from_the_hold_of_a_commanding_controller_only() {
    let mut r = Rig::new();
    // Before the overlay the controller's reference is the measured pose, here 0.14 mrad off the
    // hold it will take when commanding begins (an arm that sags under the robot's position hold).
    r.session = SessionState::MonitoringReady;
    r.idle_q = Q0;
    r.idle_q[1] += 1.4e-4;
    r.command(1, "grasp the plier", 0);
    run_until(&mut r, 0, 500 * MS, 5 * MS, |r, t| {
        if t % (33 * MS) == 0 {
            r.pose(t, 0.5, 0.1);
        }
    });
    assert!(
        r.seen.is_empty(),
        "planned before commanding: {}",
        r.seen.len()
    );
    r.session = SessionState::CommandingActive;
    run_until(&mut r, 500 * MS, 1_500 * MS, 5 * MS, |r, t| {
        if t % (33 * MS) == 0 {
            r.pose(t, 0.5, 0.1);
        }
    });
    let first = r.seen.first().expect("segments once commanding");
    assert_eq!(
        first.samples[0].q, Q0,
        "the chain starts at the commanding hold"
    );
}

/// A partition of the vision link, then its backlog in one burst: while the poses are stale
/// the robot hovers at the last pre-grasp and nothing it is sent aims at a stale pose, however
/// many arrive and whatever their query id; fresh poses resume the approach toward the object
/// where it is now.
#[test]
fn a_backlog_of_stale_poses_after_a_partition_moves_nothing() {
    let mut r = Rig::new();
    let lost_ns = (r.core.config().filter.lost_after_s * 1e9) as u64;
    // The object moves along x at 50 mm/s; poses every 33 ms.
    let at = |t: u64| 0.45 + 0.05 * (t as f64 * 1e-9);
    let frame = |t: u64| t.is_multiple_of(33 * MS);
    r.command(1, "grasp the plier", 0);
    let t_cut = 1_500 * MS;
    run_until(&mut r, 0, t_cut, 5 * MS, |r, t| {
        if frame(t) {
            r.pose(t, at(t), 0.1);
        }
    });
    assert_eq!(*r.core.task().state(), TaskState::Approach);
    assert!(!r.core.task().hovering());

    // The link is down for 2 s: no pose arrives.
    let t_back = t_cut + 2_000 * MS;
    run_until(&mut r, t_cut, t_back, 5 * MS, |_, _| {});
    assert!(r.core.task().hovering(), "hovers on stale poses");
    let hover = *r.core.task().goal().expect("a hover goal");
    let segments_before = r.seen.len();

    // The link returns with everything captured during the partition up to `lost_after_s`
    // before now, all at once, with the query id vision is answering now.
    let query = r.queries.last().map_or(1, |q| q.query_id);
    let backlog: Vec<u64> = (t_cut..t_back - lost_ns - 10 * MS)
        .step_by(33 * MS as usize)
        .collect();
    assert!(backlog.len() > 30, "{} stale poses", backlog.len());
    for t in &backlog {
        r.pose_for(query, *t, at(*t), 0.1);
    }
    // Nothing fresh for another 300 ms: still hovering, the goal where it was, and every
    // segment sent heads for the hover configuration.
    let t_fresh = t_back + 300 * MS;
    run_until(&mut r, t_back, t_fresh, 5 * MS, |_, _| {});
    assert!(
        r.core.task().hovering(),
        "a stale backlog is not a sighting"
    );
    assert_eq!(r.core.task().goal(), Some(&hover), "the goal did not move");
    let hover_q = hover.waypoint.unwrap_or(hover.goal);
    for s in &r.seen[segments_before..] {
        let last = s.used().last().expect("samples");
        let off = last
            .q
            .iter()
            .zip(hover_q.iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            off < 0.05,
            "segment {} heads {off:.3} rad away from the hover",
            s.id
        );
    }

    // Fresh poses: the approach resumes toward the object where it is now.
    run_until(&mut r, t_fresh, t_fresh + 1_000 * MS, 5 * MS, |r, t| {
        if frame(t) {
            r.pose_for(query, t, at(t), 0.1);
        }
    });
    assert!(!r.core.task().hovering(), "resumed on fresh poses");
    let (target, _) = r.core.task().target().expect("a grasp target");
    let now_x = at(t_fresh + 1_000 * MS);
    assert!(
        (target.x - now_x).abs() < 0.03,
        "aims at x = {:.3} m, the object is at {now_x:.3} m",
        target.x
    );
}
