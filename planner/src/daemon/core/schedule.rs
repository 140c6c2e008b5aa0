//! The planning cycle: one tick supervises the controller and the task, and plans, re-solves
//! or re-bases the next segment on the controller's clock.

use super::{gripper_msg, Core, Outbox, Pending, SolveClock};
use crate::daemon::{Optimizer, RobotTime, StepOut};
use crate::filter::MonoNs;
use crate::task::{FailReason, GripperFeedback, Kinematics, TaskInput};
use lbrgrasp_shared::model::JointVector;
use lbrgrasp_shared::msg::FailureCode;

/// Why a plan is not published: the optimiser failed, or it finished too late for its t0.
#[derive(Debug, thiserror::Error)]
enum PlanError<E: std::error::Error> {
    /// The optimiser's step failed.
    #[error(transparent)]
    Optimizer(E),
    /// The plan for this t0 (ns, controller clock) finished too late to be published.
    #[error("plan for t0 = {0} ns finished too late")]
    TooLate(u64),
}

/// The clocks of one tick: host time, controller time, the publish lead, the sample time h and
/// the replanning period (ns).
#[derive(Clone, Copy, Debug)]
struct Tick {
    now: MonoNs,
    t_ctrl: RobotTime,
    lead: u64,
    h: u64,
    period: u64,
}

/// Where a plan starts: the optimiser state it is planned from (kept for later re-solves) and,
/// for a re-solve, the pending segment it replaces.
struct PlanStart<S> {
    base: Option<S>,
    base_version: u64,
    /// The replaced pending segment: its t0, the optimiser state after it, its goal version.
    replaced: Option<(RobotTime, Option<S>, u64)>,
}

impl<O: Optimizer, K: Kinematics> Core<O, K> {
    /// Plans and publishes: a re-solve of the pending t0 from its base when a segment is pending,
    /// else the next segment of the chain (re-based if late).
    fn plan(&mut self, goal: crate::task::MotionGoal, tick: Tick, out: &mut Outbox) {
        let Tick {
            now, lead, period, ..
        } = tick;
        let Some(start) = self.plan_start(tick, out) else {
            return;
        };
        if !self.apply_goal(&goal, now, out) {
            return;
        }
        let (t0, late, result) = self.solve_in_time(lead, now);
        if late && start.replaced.is_some() {
            // Dropped re-solve: the published pending plan stays; continue after it. Marked as
            // planned for the current goal so the next tick does not retry a re-solve that
            // cannot make it; the next advance plans to the new goal.
            self.counters.late_dropped += 1;
            self.keep_pending(start, Some(goal.version));
            return;
        }
        match result {
            Ok(s) => self.publish_plan(s, t0, start, goal.version, now, out),
            Err(e) if late => {
                // Unpublished advance: rewind so the chain continues from what the controller
                // runs; an optimiser that cannot rewind has lost the chain.
                self.counters.late_dropped += 1;
                match &start.base {
                    Some(b) => {
                        self.opt.restore(b);
                        self.opt_version = start.base_version;
                    }
                    None => self.fail_task(FailReason::PlannerError(e.to_string()), now, out),
                }
            }
            Err(e) => self.solve_failed(e, start, period, now, out),
        }
    }

    /// The start of the next plan: rewound to the pending segment's base for a re-solve, else
    /// the optimiser's next t0, re-based (or reset at rest) to the first sample at least `lead`
    /// ahead of the controller when late. `None` (task failed) if it cannot re-base.
    fn plan_start(&mut self, tick: Tick, out: &mut Outbox) -> Option<PlanStart<O::Snapshot>> {
        let Tick {
            now,
            t_ctrl,
            lead,
            h,
            ..
        } = tick;
        if let Some(p) = self.pending.take() {
            // Only reached with a base (see `tick`): rewind to before the pending plan.
            if let Some(b) = &p.base {
                self.opt.restore(b);
            }
            self.opt_version = p.base_version;
            return Some(PlanStart {
                replaced: Some((p.t0, p.after, p.planned_version)),
                base: p.base,
                base_version: p.base_version,
            });
        }
        let next = self.opt.next_t0();
        if next.as_nanos() < t_ctrl.as_nanos() + lead {
            let k = (t_ctrl.as_nanos() + lead - next.as_nanos()).div_ceil(h);
            let t0 = RobotTime::from_nanos(next.as_nanos() + k * h);
            let rebased = if self.opt.plan_end() <= next {
                // The plan has ended at rest: any later start is continuous with it.
                let q = self.opt.next_q();
                self.opt_version = 0;
                self.opt.reset(&q, t0)
            } else {
                self.opt.rebase(t0)
            };
            if let Err(e) = rebased {
                self.fail_task(
                    FailReason::PlannerError(format!("late and cannot re-base: {e}")),
                    now,
                    out,
                );
                return None;
            }
            self.counters.rebased += 1;
        }
        Some(PlanStart {
            base: self.opt.snapshot(),
            base_version: self.opt_version,
            replaced: None,
        })
    }

    /// Hands a new goal version to the optimiser; `false` (task failed) if it refuses it.
    fn apply_goal(
        &mut self,
        goal: &crate::task::MotionGoal,
        now: MonoNs,
        out: &mut Outbox,
    ) -> bool {
        if goal.version != self.opt_version {
            // A moving goal's reference time on the controller clock (no clock yet: still).
            let motion = goal.motion.and_then(|m| {
                self.robot_now(m.stamp)
                    .map(|t| m.to_target_motion(t.as_nanos()))
            });
            if let Err(e) =
                self.opt
                    .set_targets(goal.waypoint.as_ref(), &goal.goal, motion.as_ref())
            {
                self.fail_task(FailReason::Unreachable(e.to_string()), now, out);
                return false;
            }
            self.opt_version = goal.version;
        }
        true
    }

    /// One optimiser step, with its t0 and whether it finished too late to be published.
    fn solve_in_time(
        &mut self,
        lead: u64,
        now: MonoNs,
    ) -> (RobotTime, bool, Result<StepOut, PlanError<O::Error>>) {
        let started_at = self.tick_started;
        let t0 = self.opt.next_t0();
        let result = self.opt.step();
        self.counters.solves += 1;
        // A segment that would reach the controller after (or too close to) its t0 is rejected
        // there; never publish one. `lead / 2` leaves room for the IPC hop.
        // `now` plus the wall time spent since: the same clock in the daemon and in tests; in
        // simulated time the solve's simulated duration instead.
        let spent = match self.solve_clock {
            SolveClock::Wall => u64::try_from(started_at.elapsed().as_nanos()).unwrap_or(u64::MAX),
            SolveClock::Simulated(ns) => ns,
        };
        let late = self
            .robot_now(MonoNs(now.0.saturating_add(spent)))
            .is_some_and(|t| t0.as_nanos() < t.as_nanos() + lead / 2);
        let result = match result {
            Ok(_) if late => Err(PlanError::TooLate(t0.as_nanos())),
            r => r.map_err(PlanError::Optimizer),
        };
        (t0, late, result)
    }

    /// After a re-solve that is not published: back to the state after the replaced pending
    /// segment, which stays pending (with `planned_version` if given, else its own).
    fn keep_pending(&mut self, start: PlanStart<O::Snapshot>, planned_version: Option<u64>) {
        if let Some((t0_prev, after, planned)) = start.replaced {
            if let Some(a) = &after {
                self.opt.restore(a);
                self.opt_version = planned;
            }
            self.pending = Some(Pending {
                t0: t0_prev,
                base: start.base,
                base_version: start.base_version,
                planned_version: planned_version.unwrap_or(planned),
                after,
            });
        }
    }

    /// Publishes a solved plan as the next segment (pending until its t0), with a status.
    fn publish_plan(
        &mut self,
        s: StepOut,
        t0: RobotTime,
        start: PlanStart<O::Snapshot>,
        goal_version: u64,
        now: MonoNs,
        out: &mut Outbox,
    ) {
        self.solve_failures = 0;
        let mut seg = s.segment;
        seg.id = self.next_id;
        seg.t0_ns = t0.as_nanos();
        self.next_id += 1;
        self.segment_id = seg.id;
        // The pose behind this segment's goal, if one is waiting to be served.
        self.segment_capture = std::mem::take(&mut self.goal_capture);
        self.last_solve_s = s.solve_time_s;
        self.horizon = (
            u32::try_from(s.n).unwrap_or(u32::MAX),
            u32::try_from(s.n_s.unwrap_or(0)).unwrap_or(u32::MAX),
        );
        self.counters.segments += 1;
        if start.replaced.is_some() {
            self.counters.resolves += 1;
        }
        out.segment = Some(seg);
        self.pending = Some(Pending {
            t0,
            base: start.base,
            base_version: start.base_version,
            planned_version: goal_version,
            after: self.opt.snapshot(),
        });
        // A status per segment carries the latency stamp.
        let st = self.status(now, 0, FailureCode::None, "");
        out.status.push(st);
        self.last_status = now;
    }

    /// A failed solve: counted, retried after half a replanning period; a replaced pending segment stays
    /// valid; the task fails after `max_solve_failures` away from the goal.
    fn solve_failed(
        &mut self,
        e: PlanError<O::Error>,
        start: PlanStart<O::Snapshot>,
        period: u64,
        now: MonoNs,
        out: &mut Outbox,
    ) {
        self.counters.solve_failures += 1;
        self.retry_after = Some(MonoNs(now.0.saturating_add(period / 2)));
        // At rest at the goal the kept plan already holds there: a failed step there
        // changes nothing (it is counted, not fatal).
        if !self.at_goal() {
            self.solve_failures += 1;
        }
        // The published pending plan stays valid: go back to the state after it, so the chain
        // continues from what the controller will run.
        self.keep_pending(start, None);
        if self.solve_failures >= self.cfg.daemon.max_solve_failures {
            self.fail_task(FailReason::PlannerError(e.to_string()), now, out);
        }
    }

    /// One loop iteration at host time `now`: task, planning, periodic status.
    pub fn tick(&mut self, now: MonoNs, out: &mut Outbox) {
        // Wall time spent in this tick counts against the deadline (IK, solves).
        self.tick_started = std::time::Instant::now();
        let Some(t_ctrl) = self.robot_now(now) else {
            return;
        };
        let lead = (self.cfg.daemon.publish_lead_s * 1e9) as u64;
        let h = self.opt.h_ns().max(1);
        let period = self.opt.replan_ns().clamp(1, h);
        let tick = Tick {
            now,
            t_ctrl,
            lead,
            h,
            period,
        };
        if !self.supervise(tick, out) {
            return;
        }
        self.step_task(now, out);
        if let Some(goal) = self.task.goal().copied() {
            self.schedule(goal, tick, out);
        }
        if now.secs_since(self.last_status) >= self.cfg.daemon.status_period_s {
            self.last_status = now;
            out.status.push(self.status(now, 0, FailureCode::None, ""));
        }
    }

    /// The controller side of a tick: a lost controller fails the task and stops the chain, a
    /// rejected segment fails the task and restarts the chain, and a chain starts only from
    /// rest. `false`: nothing to plan in this tick.
    fn supervise(&mut self, tick: Tick, out: &mut Outbox) -> bool {
        let Tick {
            now,
            t_ctrl,
            lead,
            period,
            ..
        } = tick;
        if now.secs_since(self.ctrl_rx) > self.cfg.daemon.controller_timeout_s {
            if !self.task.state().is_terminal() {
                let q = self.hold_q();
                self.task.fail(FailReason::ControllerLost, &q, now);
                out.status.push(self.status(now, 0, FailureCode::None, ""));
            }
            // Nothing can be planned on a clock we no longer see.
            self.started = false;
            self.pending = None;
            return false;
        }
        if self.resync {
            self.resync = false;
            if !self.task.state().is_terminal() {
                self.fail_task(
                    FailReason::PlannerError("controller rejected a segment".into()),
                    now,
                    out,
                );
            }
            // Re-start the chain from the controller's reference (the active segment runs to
            // its end at rest; the new chain starts after it).
            self.started = false;
        }
        if !self.ctrl.is_some_and(|c| c.is_commanding_active()) {
            // Only a commanding controller holds the reference a chain must start from: before
            // COMMANDING_ACTIVE its reference follows the measured pose or the robot's
            // interpolator, and the hold it takes when commanding begins may differ from both.
            self.started = false;
            self.pending = None;
            return false;
        }
        if !self.started {
            let Some(c) = self.ctrl else { return false };
            if c.qd_d
                .iter()
                .any(|v| v.abs() > self.cfg.daemon.at_rest_tol_rad_s)
            {
                // A chain can only start from rest: wait until the active segment has ended.
                return false;
            }
            let q = JointVector::from(c.q_d);
            // First plan one replanning period (at least the lead) ahead.
            let t0 = RobotTime::from_nanos(t_ctrl.as_nanos() + lead + period);
            match self.opt.reset(&q, t0) {
                Ok(()) => {
                    self.started = true;
                    self.opt_version = 0;
                    self.pending = None;
                }
                Err(e) => {
                    self.task
                        .fail(FailReason::PlannerError(e.to_string()), &q, now);
                    return false;
                }
            }
        }
        true
    }

    /// One task step on the latest estimate and controller state; its gripper action and state
    /// change go out.
    fn step_task(&mut self, now: MonoNs, out: &mut Outbox) {
        let est = if self.filter.is_tracking(now) {
            self.filter.estimate_at(now)
        } else {
            None
        };
        self.requery_if_untracked(est.is_some(), now, out);
        let input = TaskInput {
            now,
            object: est.as_ref(),
            fresh: self.fresh_pose,
            q: self.opt.next_q(),
            at_goal: self.at_goal(),
            q_ref: self
                .ctrl
                .map(|c| JointVector::from(c.q_d))
                .unwrap_or_else(|| self.opt.next_q()),
            qd_ref: self
                .ctrl
                .map(|c| JointVector::from(c.qd_d))
                .unwrap_or_else(JointVector::zeros),
            // Only a report on our latest command says anything about it.
            gripper: self
                .gripper_state
                .filter(|g| g.command_seq == self.gripper_seq && self.gripper_seq != 0)
                .and_then(|g| GripperFeedback::from_status(g.status)),
        };
        let step = self.task.step(&mut self.kin, &input);
        if let Some(a) = step.gripper {
            self.gripper_seq += 1;
            out.gripper = Some(gripper_msg(self.gripper_seq, a));
        }
        if step.goal_changed {
            // Attributed to a pose only if that pose arrived since the last tick; a re-target
            // from the prediction alone (the object keeps moving between frames) has none.
            // The oldest such pose not yet served is kept, so a wait is never hidden.
            if self.fresh_pose && self.goal_capture == 0 {
                self.goal_capture = self.last_pose_capture;
            }
        }
        self.fresh_pose = false;
        if step.state_changed {
            out.status.push(self.status(now, 0, FailureCode::None, ""));
        }
    }

    /// Plans when due: after the pending segment has become active (advance), or for a new
    /// goal version while the pending one is still far enough ahead (re-solve); not while
    /// backing off after a failed solve.
    fn schedule(&mut self, goal: crate::task::MotionGoal, tick: Tick, out: &mut Outbox) {
        let Tick {
            now, t_ctrl, lead, ..
        } = tick;
        // The pending segment became active: the next one can be planned.
        if self.pending.as_ref().is_some_and(|p| t_ctrl >= p.t0) {
            self.pending = None;
        }
        let backing_off = self.retry_after.is_some_and(|t| now < t);
        let plan_now = match &self.pending {
            None => !backing_off,
            Some(p) => {
                !backing_off
                    && goal.version != p.planned_version
                    && p.base.is_some()
                    && p.t0.as_nanos() > t_ctrl.as_nanos() + lead
            }
        };
        if plan_now {
            self.plan(goal, tick, out);
        }
    }
}
