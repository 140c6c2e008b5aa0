//! The daemon logic without IPC: every input goes in through a `Core::on_*` call, every output
//! comes out in an [`Outbox`]; unit-testable with fake optimisers and kinematics.

mod inputs;
mod schedule;

use super::{ConfigError, Optimizer, PlannerConfig, RobotTime};
use crate::filter::{MonoNs, PoseFilter};
use crate::task::{FailReason, GripperAction, Kinematics, Task};
use lbrgrasp_shared::model::JointVector;
use lbrgrasp_shared::msg::{
    self, ControllerState, FailureCode, GripperCommand, Phrase, PlannerStatus, StatusText,
    VisionQuery,
};
use lbrgrasp_shared::traj::Segment;

/// What a [`Core`] call asks the IPC side to publish.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Outbox {
    /// Segment for `controller/segment`.
    pub segment: Option<Segment>,
    /// Query for `vision/query`.
    pub query: Option<VisionQuery>,
    /// Command for `gripper/command`.
    pub gripper: Option<GripperCommand>,
    /// Status messages for `planner/status`.
    pub status: Vec<PlannerStatus>,
}

/// Counters for diagnostics and tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Segments published.
    pub segments: u64,
    /// Of which re-solves for a still-pending t0.
    pub resolves: u64,
    /// Of which re-based after being late.
    pub rebased: u64,
    /// Optimiser failures.
    pub solve_failures: u64,
    /// Invalid samples dropped (any service).
    pub invalid_input: u64,
    /// Poses gated out by the filter.
    pub poses_rejected: u64,
    /// Runs of rejected poses the filter accepted as a manoeuvre of the object.
    pub manoeuvres: u64,
    /// Poses with another label or query id.
    pub poses_ignored: u64,
    /// Re-solves dropped because they finished too close to their t0.
    pub late_dropped: u64,
    /// Segments the controller reported as rejected.
    pub controller_rejections: u64,
    /// Queries sent again because no pose came (`daemon.vision_requery_s`).
    pub requeries: u64,
    /// Optimiser steps run (successful or not): a tick that raised it ran the optimiser.
    pub solves: u64,
}

/// How long a solve takes in the lateness check.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum SolveClock {
    /// The wall time spent in the tick so far (the daemon on a real robot).
    Wall,
    /// A fixed simulated time in ns per optimiser step (0 in the offline trials).
    Simulated(u64),
}

/// The pending segment (published, not yet active).
#[derive(Clone, Copy, Debug)]
struct Pending<S> {
    /// Start of the pending segment on the controller clock.
    t0: RobotTime,
    /// Optimiser state before that segment was planned (for re-solves).
    base: Option<S>,
    /// Goal version the optimiser had in `base`.
    base_version: u64,
    /// Goal version the pending segment plans to.
    planned_version: u64,
    /// Optimiser state right after planning it (restored when a re-solve fails).
    after: Option<S>,
}

/// The daemon logic without IPC.
pub struct Core<O: Optimizer, K: Kinematics> {
    cfg: PlannerConfig,
    opt: O,
    kin: K,
    filter: PoseFilter,
    task: Task,
    /// Latest controller state and the host time it was received.
    ctrl: Option<ControllerState>,
    ctrl_rx: MonoNs,
    started: bool,
    /// The optimiser's plan is not what the controller runs (rejected, no rewind).
    resync: bool,
    pending: Option<Pending<O::Snapshot>>,
    /// Goal version the optimiser currently has.
    opt_version: u64,
    next_id: u64,
    query_id: u64,
    status_seq: u64,
    gripper_seq: u64,
    /// Latest `gripper/state` (none on a gripper without feedback).
    gripper_state: Option<msg::GripperState>,
    last_status: MonoNs,
    last_solve_s: f64,
    horizon: (u32, u32),
    solve_failures: u32,
    /// After a failed solve, no new attempt before this host time (one half period later): a
    /// failure under load (MaxTime) is not retried at once, so `max_solve_failures` spans time
    /// rather than a burst of ticks.
    retry_after: Option<MonoNs>,
    segment_id: u64,
    /// Capture time of the latest accepted pose, and of the one behind the current goal.
    last_pose_capture: u64,
    /// Host time of the last query, and since when no track is held (re-query).
    query_sent: MonoNs,
    untracked_since: Option<MonoNs>,
    /// An accepted pose arrived since the last tick.
    fresh_pose: bool,
    /// When the current tick started (wall clock, for the lateness check).
    tick_started: std::time::Instant,
    /// What a solve costs in the lateness check: the wall time spent in the tick, or a fixed
    /// simulated time (see [`Core::set_simulated_time`], [`Core::set_simulated_solve_time`]).
    solve_clock: SolveClock,
    goal_capture: u64,
    segment_capture: u64,
    counters: Counters,
}

fn gripper_msg(seq: u64, a: GripperAction) -> GripperCommand {
    match a {
        GripperAction::Open { width_m } => GripperCommand {
            seq,
            action: GripperCommand::OPEN,
            reserved: 0,
            width_m,
            force_n: 0.0,
        },
        GripperAction::Close { force_n } => GripperCommand {
            seq,
            action: GripperCommand::CLOSE,
            reserved: 0,
            width_m: 0.0,
            force_n,
        },
    }
}

impl<O: Optimizer, K: Kinematics> Core<O, K> {
    /// A daemon core; the optimiser's h must equal `daemon.sample_period_s` and its
    /// replanning period `daemon.replan_period_s`.
    pub fn new(cfg: PlannerConfig, opt: O, kin: K) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let h_s = opt.h_ns() as f64 * 1e-9;
        if (h_s - cfg.daemon.sample_period_s).abs() > 1e-9 {
            return Err(ConfigError::Invalid(format!(
                "daemon.sample_period_s = {} s differs from the optimiser's h = {h_s} s",
                cfg.daemon.sample_period_s
            )));
        }
        let replan_s = opt.replan_ns() as f64 * 1e-9;
        if (replan_s - cfg.daemon.replan_period_s).abs() > 1e-9 {
            return Err(ConfigError::Invalid(format!(
                "daemon.replan_period_s = {} s differs from the optimiser's replanning period \
                 {replan_s} s",
                cfg.daemon.replan_period_s
            )));
        }
        let filter =
            PoseFilter::new(cfg.filter).map_err(|e| ConfigError::Invalid(e.to_string()))?;
        let place = cfg
            .places
            .get(&cfg.default_place)
            .copied()
            .ok_or_else(|| ConfigError::Invalid("default place missing".into()))?;
        let mut task = Task::new(cfg.task, place);
        task.set_tcp_floor(cfg.daemon.table_tcp_z_min_m);
        task.set_objects(cfg.objects.clone());
        Ok(Self {
            task,
            cfg,
            opt,
            kin,
            filter,
            ctrl: None,
            ctrl_rx: MonoNs(0),
            started: false,
            resync: false,
            pending: None,
            opt_version: 0,
            next_id: 1,
            query_id: 0,
            status_seq: 0,
            gripper_seq: 0,
            gripper_state: None,
            last_status: MonoNs(0),
            last_solve_s: 0.0,
            horizon: (0, 0),
            solve_failures: 0,
            retry_after: None,
            segment_id: 0,
            last_pose_capture: 0,
            query_sent: MonoNs(0),
            untracked_since: None,
            fresh_pose: false,
            tick_started: std::time::Instant::now(),
            solve_clock: SolveClock::Wall,
            goal_capture: 0,
            segment_capture: 0,
            counters: Counters::default(),
        })
    }

    /// Counters.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// For a caller that drives `now` in simulated time in which a solve takes none (the
    /// offline trials): the lateness check then ignores the wall time spent in a tick, so a
    /// run depends only on its inputs, not on how fast the host solves. The daemon never calls
    /// it; there a segment that would arrive after its t0 must be dropped.
    pub fn set_simulated_time(&mut self) {
        self.solve_clock = SolveClock::Simulated(0);
    }

    /// For the test rig's lockstep clock (`lbr-planner run --lockstep`): `now` is simulated
    /// time, the wall time spent in a tick no longer counts in the lateness check, and a tick
    /// that ran the optimiser counts `solve_ns` instead (the caller publishes that tick's
    /// outputs that much later in simulated time). Never on a real robot.
    pub fn set_simulated_solve_time(&mut self, solve_ns: u64) {
        self.solve_clock = SolveClock::Simulated(solve_ns);
    }

    /// The configuration it runs with.
    pub fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    /// The task.
    pub fn task(&self) -> &Task {
        &self.task
    }

    /// The pose filter (diagnostics: the estimate the task works with).
    pub fn filter(&self) -> &PoseFilter {
        &self.filter
    }

    /// Controller time at host time `now`, from the latest controller state.
    pub fn robot_now(&self, now: MonoNs) -> Option<RobotTime> {
        let c = self.ctrl.as_ref()?;
        let dt = i128::from(now.0) - i128::from(c.monotonic_ns);
        let t = i128::from(c.t_ns) + dt;
        Some(RobotTime::from_nanos(u64::try_from(t.max(0)).unwrap_or(0)))
    }

    pub(super) fn status(
        &mut self,
        now: MonoNs,
        in_reply_to: u64,
        failure: FailureCode,
        text: &str,
    ) -> PlannerStatus {
        self.status_seq += 1;
        let (pos, yaw) = self
            .task
            .target()
            .map(|(p, y)| ([p.x, p.y, p.z], y))
            .unwrap_or(([0.0; 3], 0.0));
        let state = self.task.state();
        let failure = match (failure, state) {
            (FailureCode::None, crate::task::TaskState::Failed(r)) => r.code(),
            (f, _) => f,
        };
        let text = if text.is_empty() {
            match state {
                crate::task::TaskState::Failed(r) => r.to_string(),
                s if self.task.hovering() => format!("{:?}: object lost, hovering", s.code()),
                s if !self.task.note().is_empty() => {
                    format!("{:?}: {}", s.code(), self.task.note())
                }
                s => format!("{:?}", s.code()),
            }
        } else {
            text.to_string()
        };
        PlannerStatus {
            seq: self.status_seq,
            in_reply_to,
            monotonic_ns: now.0,
            state: state.code() as u32,
            failure: failure as u32,
            segment_id: self.segment_id,
            trigger_capture_ns: self.segment_capture,
            target_position: pos,
            target_yaw: yaw,
            last_solve_s: self.last_solve_s,
            horizon_n: self.horizon.0,
            horizon_ns: self.horizon.1,
            target: Phrase::new_truncated(self.task.object()),
            message: StatusText::new_truncated(&text),
        }
    }

    /// Where to hold: the start of the next plan if planning, else the controller's reference.
    pub(super) fn hold_q(&self) -> JointVector {
        if self.started {
            self.opt.next_q()
        } else {
            self.ctrl
                .map(|c| JointVector::from(c.q_d))
                .unwrap_or_else(JointVector::zeros)
        }
    }

    pub(super) fn at_goal(&self) -> bool {
        let (Some(c), Some(g)) = (self.ctrl.as_ref(), self.task.goal()) else {
            return false;
        };
        let d = &self.cfg.daemon;
        let close = c
            .q_d
            .iter()
            .zip(g.goal.iter())
            .all(|(a, b)| (a - b).abs() <= d.at_goal_tol_rad);
        let rest = c.qd_d.iter().all(|v| v.abs() <= d.at_rest_tol_rad_s);
        close && rest
    }

    pub(super) fn fail_task(&mut self, reason: FailReason, now: MonoNs, out: &mut Outbox) {
        let q = self.hold_q();
        self.task.fail(reason, &q, now);
        let s = self.status(now, 0, FailureCode::None, "");
        out.status.push(s);
    }
}
