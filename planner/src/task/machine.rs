//! The state machine: starting, stopping and failing a task, and one step of it per state.

use super::predict::yaw_ahead;
use super::{fold_yaw, tcp_yaw};
use super::{
    FailReason, GoalMotion, GripperAction, GripperFeedback, Kinematics, MotionGoal, ObjectGrip,
    Place, Task, TaskConfig, TaskError, TaskInput, TaskOutput, TaskState,
};
use crate::filter::{MonoNs, PoseEstimate};
use crate::language::canonical_phrase;
use lbrgrasp_shared::model::JointVector;
use nalgebra::Vector3;

/// TCP speed in m/s below which the TCP counts as waiting at rest for an intercepted object.
const TCP_AT_REST_MPS: f64 = 0.02;

impl Task {
    /// An idle task.
    pub fn new(cfg: TaskConfig, default_place: Place) -> Self {
        Self {
            cfg,
            state: TaskState::Idle,
            object: String::new(),
            place: default_place,
            goal: None,
            version: 0,
            target: None,
            grasp_yaw: None,
            q_pre: None,
            descending: false,
            note: String::new(),
            intercept: None,
            extra_lead_s: 0.0,
            lead_updated: None,
            since: MonoNs(0),
            lost_since: None,
            unreachable_since: None,
            a7_limits: {
                let m = lbrgrasp_shared::model::Model::iiwa14();
                (m.position_lower()[6], m.position_upper()[6])
            },
            tcp_floor_z_m: f64::NEG_INFINITY,
            attempts: 0,
            reopened: None,
            unexplained_accel: 0.0,
            accel_updated: None,
            velocity_history: std::collections::VecDeque::new(),
            objects: std::collections::BTreeMap::new(),
            grip: None,
        }
    }

    /// Sets the grasp geometry of the objects the detector knows, by phrase (config
    /// `[objects]`); a task on a listed object closes within what the jaws capture on it.
    /// Takes effect from the next [`Task::start`].
    pub fn set_objects(&mut self, objects: std::collections::BTreeMap<String, ObjectGrip>) {
        self.objects = objects
            .into_iter()
            .map(|(k, v)| (canonical_phrase(&k), v))
            .collect();
    }

    /// The closing tolerances in m (across the jaws, along them, vertical): the configured
    /// ones, narrowed for a listed object to `grasp_close_margin_m` inside what the jaws
    /// capture on it (across: the pads' half-width plus its handle; along: half the free
    /// opening), never below 2 mm.
    pub fn close_tolerances(&self) -> (f64, f64, f64) {
        const MIN_TOL_M: f64 = 0.002;
        let c = &self.cfg;
        let (mut across, mut along) = (c.grasp_close_tol_m, c.grasp_close_along_tol_m);
        if let Some(g) = self.grip {
            let m = c.grasp_close_margin_m;
            let across_capture = c.gripper_pad_half_width_m + g.handle_half_length_m;
            let along_capture = 0.5 * (c.gripper_open_width_m - g.grasp_width_m);
            across = across.min(across_capture - m).max(MIN_TOL_M);
            if along > 0.0 {
                along = along.min(along_capture - m).max(MIN_TOL_M);
            }
        }
        (across, along, c.grasp_close_tol_m)
    }

    /// Sets the lowest TCP height (m, base frame) of every grasp target: the planner's table
    /// floor (`daemon.table_tcp_z_min_m`). A flat object seen a few mm low by vision would
    /// otherwise put its grasp point below the floor, and MP-TrajOpt would trade the table's
    /// penalised row against the tracking pull until the check before publishing refuses the
    /// plan. None (−∞) until set.
    pub fn set_tcp_floor(&mut self, z_m: f64) {
        self.tcp_floor_z_m = z_m;
    }

    /// The grasp point (m) for an object point `aim`: `grasp_height_m` above it, not below the
    /// TCP floor.
    pub(super) fn grasp_point(&self, aim: &Vector3<f64>) -> Vector3<f64> {
        let mut p = aim + Vector3::new(0.0, 0.0, self.cfg.grasp_height_m);
        p.z = p.z.max(self.tcp_floor_z_m);
        p
    }

    /// Current state.
    pub fn state(&self) -> &TaskState {
        &self.state
    }

    /// Current object phrase ("" when none).
    pub fn object(&self) -> &str {
        &self.object
    }

    /// Current motion goal.
    pub fn goal(&self) -> Option<&MotionGoal> {
        self.goal.as_ref()
    }

    /// Object position (m) and gripper yaw (rad) of the current grasp target.
    pub fn target(&self) -> Option<(Vector3<f64>, f64)> {
        self.target.map(|(p, _)| (p, self.grasp_yaw.unwrap_or(0.0)))
    }

    /// Whether the robot is hovering at the pre-grasp because the object is lost.
    pub fn hovering(&self) -> bool {
        self.state == TaskState::Approach && self.lost_since.is_some()
    }

    /// Starts a task for `object`, placed at `place`. Refused while the object is held.
    pub fn start(&mut self, object: &str, place: Place, now: MonoNs) -> Result<(), TaskError> {
        if matches!(
            self.state,
            TaskState::Grasp | TaskState::Transport | TaskState::Release | TaskState::Retreat
        ) {
            return Err(TaskError::Busy {
                state: self.state.code(),
                object: self.object.clone(),
            });
        }
        self.object = object.to_string();
        self.grip = self.objects.get(&canonical_phrase(object)).copied();
        self.place = place;
        self.target = None;
        self.grasp_yaw = None;
        self.q_pre = None;
        self.descending = false;
        self.extra_lead_s = 0.0;
        self.lead_updated = None;
        self.intercept = None;
        self.lost_since = None;
        self.unreachable_since = None;
        self.attempts = 0;
        self.reopened = None;
        self.unexplained_accel = 0.0;
        self.accel_updated = None;
        self.velocity_history.clear();
        self.enter(TaskState::Searching, now);
        Ok(())
    }

    /// Stops: hold at `q` (rad) and end as `Failed(Cancelled)`.
    pub fn stop(&mut self, q: &JointVector, now: MonoNs) {
        self.set_goal(None, *q);
        self.enter(TaskState::Failed(FailReason::Cancelled), now);
    }

    /// Fails from outside (planner error, controller lost); the robot holds at `q` (rad).
    pub fn fail(&mut self, reason: FailReason, q: &JointVector, now: MonoNs) {
        if !self.state.is_terminal() {
            self.set_goal(None, *q);
            self.enter(TaskState::Failed(reason), now);
        }
    }

    pub(super) fn enter(&mut self, s: TaskState, now: MonoNs) {
        if s != TaskState::Grasp {
            self.note.clear();
        }
        self.state = s;
        self.since = now;
    }

    pub(super) fn set_goal(&mut self, waypoint: Option<JointVector>, goal: JointVector) {
        self.set_moving_goal(waypoint, goal, None);
    }

    pub(super) fn set_moving_goal(
        &mut self,
        waypoint: Option<JointVector>,
        goal: JointVector,
        motion: Option<GoalMotion>,
    ) {
        self.version += 1;
        self.goal = Some(MotionGoal {
            waypoint,
            goal,
            version: self.version,
            motion,
        });
    }

    pub(super) fn fail_now(&mut self, reason: FailReason, out: &mut TaskOutput, now: MonoNs) {
        // The current goal stays: every segment ends at rest, so the robot stops where the
        // last plan ends; the daemon additionally re-plans to hold (`fail` sets the hold goal).
        self.enter(TaskState::Failed(reason), now);
        out.state_changed = true;
    }

    /// Whether to close now: the TCP of the controller reference and the grasp point, both
    /// predicted [`Task::close_lead_s`] ahead (constant velocity), are within `grasp_close_tol_m`,
    /// their relative speed is below `grasp_close_speed_mps` and the yaw is within
    /// `grasp_close_yaw_rad` (mod π for a symmetric gripper). This closes on a moving object while
    /// the arm moves with it, where `at_goal` (at rest at a goal) never holds.
    pub(super) fn ready_to_close<K: Kinematics + ?Sized>(
        &mut self,
        kin: &mut K,
        obj: &PoseEstimate,
        input: &TaskInput<'_>,
    ) -> bool {
        if self.grasp_yaw.is_none() {
            return false;
        }
        // TCP velocity by a forward difference of the reference over 10 ms (m/s).
        const DT_S: f64 = 0.01;
        let tcp = kin.fk(&input.q_ref);
        let tcp_ahead = kin.fk(&(input.q_ref + input.qd_ref * DT_S));
        let v_tcp = (tcp_ahead.translation.vector - tcp.translation.vector) / DT_S;
        let lead = self.close_lead_s();
        let grasp = self.grasp_point(&obj.position);
        let err = (tcp.translation.vector + v_tcp * lead) - (grasp + obj.velocity * lead);
        let rel = v_tcp - obj.velocity;
        // Against the object's yaw at contact (not the last target's: a turning object has
        // moved on since).
        let yaw_at_contact = yaw_ahead(obj, lead) + self.cfg.grasp_yaw_offset_rad;
        let yaw_err =
            fold_yaw(tcp_yaw(&tcp), yaw_at_contact, self.cfg.symmetric_gripper) - yaw_at_contact;
        // Now and predicted: a TCP still catching up would satisfy the prediction alone (it
        // decelerates before it gets there).
        let err_now = tcp.translation.vector - grasp;
        // Matched motion (following), or a TCP at rest that the object runs into (intercept:
        // the object's own speed at contact stays below the gripper's limit).
        let at_rest = v_tcp.norm() <= TCP_AT_REST_MPS;
        let yaw = tcp_yaw(&tcp);
        let inside = |e: &Vector3<f64>, k: f64| self.in_capture(yaw, e, k);
        let following = inside(&err_now, self.cfg.grasp_close_now_factor)
            && rel.norm() <= self.cfg.grasp_close_speed_mps;
        // Only when intercepting: a TCP that merely paused above a slow object is not meeting it.
        let meeting = self.intercept.is_some()
            && at_rest
            && obj.velocity.norm() <= self.cfg.intercept_close_speed_mps;
        let ok = inside(&err, 1.0)
            && (following || meeting)
            && yaw_err.abs() <= self.cfg.grasp_close_yaw_rad;
        if ok {
            let (t, o) = (tcp.translation.vector, obj.position);
            self.note = format!(
                "closing ({}): TCP [{:.3}, {:.3}, {:.3}] object [{:.3}, {:.3}, {:.3}] m, error \
                 {:.1} mm now, {:.1} mm predicted {:.2} s ahead, relative speed {:.3} m/s, yaw \
                 error {:.3} rad, aim lead {:.2} s",
                if following { "following" } else { "meeting" },
                t.x,
                t.y,
                t.z,
                o.x,
                o.y,
                o.z,
                err_now.norm() * 1e3,
                err.norm() * 1e3,
                lead,
                rel.norm(),
                yaw_err,
                self.lead_s(obj)
            );
        }
        ok
    }

    /// Time in s from the close command to jaw contact: the jaws' travel from the open width to
    /// a listed object's grasp width at `gripper_close_speed_mps`, else `grasp_close_lead_s`.
    pub fn close_lead_s(&self) -> f64 {
        let c = &self.cfg;
        match self.grip {
            Some(g) if c.gripper_close_speed_mps > 0.0 => {
                (c.gripper_open_width_m - g.grasp_width_m).max(0.0) / c.gripper_close_speed_mps
            }
            _ => c.grasp_close_lead_s,
        }
    }

    /// Whether the TCP-to-grasp error `e` (m, base frame) lies in the closing region scaled by
    /// `k`, for a TCP at yaw `tcp_yaw` (rad): a box of [`Task::close_tolerances`] aligned with
    /// the jaws, or a ball of `grasp_close_tol_m` (narrowed across for a listed object) when
    /// `grasp_close_along_tol_m` is 0.
    fn in_capture(&self, tcp_yaw: f64, e: &Vector3<f64>, k: f64) -> bool {
        let (across_tol, along_tol, z_tol) = self.close_tolerances();
        if along_tol > 0.0 {
            let (sy, cy) = tcp_yaw.sin_cos();
            let along = -sy * e.x + cy * e.y;
            let across = cy * e.x + sy * e.y;
            across.abs() <= k * across_tol && along.abs() <= k * along_tol && e.z.abs() <= k * z_tol
        } else {
            e.norm() <= k * across_tol
        }
    }

    /// Whether the arm at rest may close on `obj`: a target is set and reachable, and the TCP
    /// of the reference is at the object's grasp point (the closing region, as now). A goal
    /// kept while the object is out of reach, or left from a missed attempt, ends at rest
    /// elsewhere: closing there would close on nothing, attempt after attempt.
    fn at_grasp_at_rest<K: Kinematics + ?Sized>(
        &self,
        kin: &mut K,
        obj: &PoseEstimate,
        input: &TaskInput<'_>,
    ) -> bool {
        if self.target.is_none() || self.unreachable_since.is_some() {
            return false;
        }
        let tcp = kin.fk(&input.q_ref);
        let e = tcp.translation.vector - self.grasp_point(&obj.position);
        self.in_capture(tcp_yaw(&tcp), &e, 1.0)
    }

    /// Why the last transition happened, for `planner/status` ("" when nothing to add).
    pub fn note(&self) -> &str {
        &self.note
    }

    pub(super) fn moved(&self, obj: &PoseEstimate) -> bool {
        match self.target {
            None => true,
            Some((p, yaw)) => {
                (obj.position - p).norm() > self.cfg.retarget_position_m
                    || crate::filter::wrap_angle(obj.euler.x - yaw).abs()
                        > self.cfg.retarget_yaw_rad
            }
        }
    }

    /// Whether the gripper may close: not before it has opened again after a missed grasp
    /// (`release_wait_s`, and no longer moving if it reports).
    pub(super) fn may_close(&self, input: &TaskInput<'_>) -> bool {
        self.reopened.is_none_or(|t| {
            input.now.secs_since(t) >= self.cfg.release_wait_s
                && input.gripper != Some(GripperFeedback::Moving)
        })
    }

    /// A grasp attempt failed (the gripper reports nothing between its jaws): open and approach
    /// the object again from the pre-grasp, or fail after `max_grasp_attempts`.
    pub(super) fn missed<K: Kinematics + ?Sized>(
        &mut self,
        kin: &mut K,
        input: &TaskInput<'_>,
        out: &mut TaskOutput,
        what: &str,
    ) {
        let now = input.now;
        if self.attempts >= self.cfg.max_grasp_attempts {
            self.fail_now(FailReason::GraspFailed(self.attempts), out, now);
            return;
        }
        out.gripper = Some(GripperAction::Open {
            width_m: self.cfg.gripper_open_width_m,
        });
        self.reopened = Some(now);
        // Back up: the next goal goes through the pre-grasp again.
        self.descending = false;
        self.target = None;
        self.intercept = None;
        self.enter(TaskState::Approach, now);
        out.state_changed = true;
        if let Some(obj) = input.object {
            self.retarget(kin, obj, &input.q, &input.q_ref, out, now);
        }
        self.note = format!(
            "{what}: attempt {} of {} missed, approaching again from the pre-grasp",
            self.attempts, self.cfg.max_grasp_attempts
        );
    }

    /// Grasp attempts so far in this task.
    pub fn attempts(&self) -> u32 {
        self.attempts
    }

    /// Advances the machine by one step.
    pub fn step<K: Kinematics + ?Sized>(
        &mut self,
        kin: &mut K,
        input: &TaskInput<'_>,
    ) -> TaskOutput {
        let mut out = TaskOutput::default();
        let now = input.now;
        let in_state_s = now.secs_since(self.since);
        match self.state.clone() {
            TaskState::Idle | TaskState::Done | TaskState::Failed(_) => {}
            TaskState::Searching => self.step_searching(kin, input, in_state_s, &mut out),
            TaskState::Approach => match input.object {
                Some(obj) => self.step_approach_seen(kin, obj, input, &mut out),
                None => self.step_approach_lost(now, &mut out),
            },
            TaskState::Grasp if input.gripper == Some(GripperFeedback::Empty) => {
                self.missed(kin, input, &mut out, "the gripper closed on nothing");
            }
            TaskState::Transport if input.gripper == Some(GripperFeedback::Empty) => {
                self.missed(kin, input, &mut out, "the object was lost while carried");
            }
            TaskState::Grasp => self.step_grasp(kin, input, in_state_s, &mut out),
            TaskState::Transport => {
                if input.at_goal {
                    out.gripper = Some(GripperAction::Open {
                        width_m: self.cfg.gripper_open_width_m,
                    });
                    self.enter(TaskState::Release, now);
                    out.state_changed = true;
                }
            }
            TaskState::Release => self.step_release(kin, input, in_state_s, &mut out),
            TaskState::Retreat => {
                if input.at_goal {
                    self.enter(TaskState::Done, now);
                    out.state_changed = true;
                }
            }
        }
        out
    }

    /// Searching: the first sighting of the object sets the Approach goal; none within
    /// `search_timeout_s` fails.
    fn step_searching<K: Kinematics + ?Sized>(
        &mut self,
        kin: &mut K,
        input: &TaskInput<'_>,
        in_state_s: f64,
        out: &mut TaskOutput,
    ) {
        let now = input.now;
        if let Some(obj) = input.object {
            if self.retarget(kin, obj, &input.q, &input.q_ref, out, now) {
                self.enter(TaskState::Approach, now);
                out.state_changed = true;
            }
        } else if in_state_s > self.cfg.search_timeout_s {
            self.fail_now(FailReason::NotFound, out, now);
        }
    }

    /// Approach with the object in sight: close when ready (moving object) or at rest at the
    /// grasp, else re-target when it moved or was re-acquired.
    fn step_approach_seen<K: Kinematics + ?Sized>(
        &mut self,
        kin: &mut K,
        obj: &PoseEstimate,
        input: &TaskInput<'_>,
        out: &mut TaskOutput,
    ) {
        let now = input.now;
        let reacquired = self.lost_since.take().is_some();
        if input.fresh {
            self.adapt_lead(kin, obj, input);
            self.observe_motion(obj, now);
        }
        let may_close = self.may_close(input);
        if may_close && self.ready_to_close(kin, obj, input) {
            // Close before any re-target: the grasp goal follows in Grasp.
            if input.fresh && self.moved(obj) && self.track(kin, obj, &input.q, now) {
                out.goal_changed = true;
            }
            self.close(out, now);
        } else if reacquired || (input.fresh && self.moved(obj)) {
            self.retarget(kin, obj, &input.q, &input.q_ref, out, now);
        } else if input.at_goal && may_close && self.at_grasp_at_rest(kin, obj, input) {
            self.note = "closing at rest at the grasp".into();
            self.close(out, now);
        }
    }

    /// Commands the gripper to close: one more grasp attempt, the task enters Grasp.
    fn close(&mut self, out: &mut TaskOutput, now: MonoNs) {
        out.gripper = Some(GripperAction::Close {
            force_n: self.cfg.gripper_force_n,
        });
        self.attempts += 1;
        self.enter(TaskState::Grasp, now);
        out.state_changed = true;
    }

    /// Approach with the object out of sight: hover at the last pre-grasp, fail after
    /// `lost_timeout_s`.
    fn step_approach_lost(&mut self, now: MonoNs, out: &mut TaskOutput) {
        match self.lost_since {
            None => {
                self.lost_since = Some(now);
                // Back up to the pre-grasp: the descent starts again on re-acquire.
                self.descending = false;
                if let Some(q_pre) = self.q_pre {
                    // Hover at the last pre-grasp until the object is seen again.
                    self.set_goal(None, q_pre);
                    out.goal_changed = true;
                }
            }
            Some(t) if now.secs_since(t) > self.cfg.lost_timeout_s => {
                self.fail_now(FailReason::ObjectLost, out, now);
            }
            Some(_) => {}
        }
    }

    /// Grasp: track a moving object while the jaws close, then head for the place.
    fn step_grasp<K: Kinematics + ?Sized>(
        &mut self,
        kin: &mut K,
        input: &TaskInput<'_>,
        in_state_s: f64,
        out: &mut TaskOutput,
    ) {
        let now = input.now;
        if in_state_s < self.cfg.grasp_wait_s {
            // Keep tracking a moving object while the jaws close.
            if let Some(obj) = input.object {
                if input.fresh && self.moved(obj) && self.track(kin, obj, &input.q, now) {
                    out.goal_changed = true;
                }
            }
        } else {
            let pre = self.cfg.pre_place_height_m;
            self.head_for_place(kin, input, Some(pre), 0.0, TaskState::Transport, out);
        }
    }

    /// Sets the place-side goal ([`Task::place_goal`]) and enters `next`; fails if it is out of
    /// reach.
    fn head_for_place<K: Kinematics + ?Sized>(
        &mut self,
        kin: &mut K,
        input: &TaskInput<'_>,
        waypoint_height: Option<f64>,
        goal_height: f64,
        next: TaskState,
        out: &mut TaskOutput,
    ) {
        let now = input.now;
        match self.place_goal(kin, &input.q, waypoint_height, goal_height) {
            Ok((q_w, q_g)) => {
                self.set_goal(q_w, q_g);
                out.goal_changed = true;
                self.enter(next, now);
                out.state_changed = true;
            }
            Err(e) => self.fail_now(FailReason::Unreachable(e.to_string()), out, now),
        }
    }

    /// Release: once the gripper has had `release_wait_s` to open, retreat above the place.
    fn step_release<K: Kinematics + ?Sized>(
        &mut self,
        kin: &mut K,
        input: &TaskInput<'_>,
        in_state_s: f64,
        out: &mut TaskOutput,
    ) {
        if in_state_s >= self.cfg.release_wait_s {
            // Without a waypoint height there is no waypoint: straight up to the retreat.
            let h = self.cfg.retreat_height_m;
            self.head_for_place(kin, input, None, h, TaskState::Retreat, out);
        }
    }
}
