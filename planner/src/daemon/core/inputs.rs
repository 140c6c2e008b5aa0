//! What arrives at the core: commands, object poses, gripper and controller states, and the
//! vision queries that ask for poses.

use super::{Core, Outbox};
use crate::daemon::Optimizer;
use crate::filter::{MonoNs, UpdateOutcome};
use crate::language::{self, Command};
use crate::task::{FailReason, Kinematics};
use lbrgrasp_shared::model::JointVector;
use lbrgrasp_shared::msg::{
    self, ControllerState, FailureCode, ObjectPose, Phrase, PlannerCommand, VisionQuery,
};
use nalgebra::{UnitQuaternion, Vector3};

impl<O: Optimizer, K: Kinematics> Core<O, K> {
    /// A command from `planner/command`; the reply goes to `out.status`.
    pub fn on_command(&mut self, cmd: &PlannerCommand, now: MonoNs, out: &mut Outbox) {
        let text = match cmd.validate() {
            Ok(t) => t.to_string(),
            Err(e) => {
                self.counters.invalid_input += 1;
                let s = self.status(
                    now,
                    cmd.seq,
                    FailureCode::NotUnderstood,
                    &format!("invalid command: {e}"),
                );
                out.status.push(s);
                return;
            }
        };
        let reply = match language::parse(&text) {
            Err(e) => self.status(now, cmd.seq, FailureCode::NotUnderstood, &e.to_string()),
            Ok(Command::Stop) => {
                let q = self.hold_q();
                self.task.stop(&q, now);
                self.query_id += 1;
                out.query = Some(VisionQuery {
                    query_id: self.query_id,
                    action: VisionQuery::ACTION_STOP,
                    reserved: 0,
                    phrase: Phrase::empty(),
                });
                self.status(now, cmd.seq, FailureCode::Cancelled, "stopped; holding")
            }
            Ok(Command::Grasp { object, place }) => {
                let place_name = place.unwrap_or_else(|| self.cfg.default_place.clone());
                match self.cfg.places.get(&place_name).copied() {
                    None => {
                        let known: Vec<&str> = self.cfg.places.keys().map(String::as_str).collect();
                        self.status(
                            now,
                            cmd.seq,
                            FailureCode::NotUnderstood,
                            &format!(
                                "unknown place \"{place_name}\"; known: {}",
                                known.join(", ")
                            ),
                        )
                    }
                    Some(p) => match self.task.start(&object, p, now) {
                        Err(e) => self.status(now, cmd.seq, FailureCode::Rejected, &e.to_string()),
                        Ok(()) => {
                            match self.next_track_query(&object, now) {
                                Err(e) => self.status(
                                    now,
                                    cmd.seq,
                                    FailureCode::NotUnderstood,
                                    &e.to_string(),
                                ),
                                Ok(q) => {
                                    self.filter.reset();
                                    self.untracked_since = None;
                                    out.query = Some(q);
                                    self.status(
                                    now,
                                    cmd.seq,
                                    FailureCode::None,
                                    &format!("ok: grasping \"{object}\", placing at \"{place_name}\""),
                                )
                                }
                            }
                        }
                    },
                }
            }
        };
        out.status.push(reply);
    }

    /// A pose from `vision/object_pose`.
    pub fn on_pose(&mut self, pose: &ObjectPose) {
        if pose.validate().is_err() {
            self.counters.invalid_input += 1;
            return;
        }
        let label_ok = pose.label.as_str().is_ok_and(|l| l == self.task.object());
        let query_ok = pose.query_id == 0 || pose.query_id == self.query_id;
        if !label_ok || !query_ok || self.task.state().is_terminal() {
            self.counters.poses_ignored += 1;
            return;
        }
        let [w, x, y, z] = pose.orientation;
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        match self
            .filter
            .update(MonoNs(pose.capture_ns), &Vector3::from(pose.position), &q)
        {
            Ok(UpdateOutcome::Rejected { .. }) => self.counters.poses_rejected += 1,
            Ok(outcome) => {
                if matches!(outcome, UpdateOutcome::Manoeuvre { .. }) {
                    self.counters.manoeuvres += 1;
                }
                self.last_pose_capture = pose.capture_ns;
                self.fresh_pose = true;
            }
            Err(_) => self.counters.invalid_input += 1,
        }
    }

    /// A report from `gripper/state`; an invalid one is counted and dropped.
    pub fn on_gripper_state(&mut self, g: &msg::GripperState) {
        if g.validate().is_err() {
            self.counters.invalid_input += 1;
            return;
        }
        // An older report than the one we have (a restarted driver starts again at 1: taken).
        if self
            .gripper_state
            .is_some_and(|p| g.seq <= p.seq && g.seq > 1)
        {
            return;
        }
        self.gripper_state = Some(*g);
    }

    /// A state from `controller/state`, received at host time `now`.
    pub fn on_controller_state(&mut self, s: &ControllerState, now: MonoNs) {
        if s.validate().is_err() {
            self.counters.invalid_input += 1;
            return;
        }
        if self.ctrl.is_some_and(|c| s.t_ns < c.t_ns) {
            // Out of order or a restarted controller: take it, but re-plan from scratch.
            self.started = false;
            self.pending = None;
        }
        if let Some(prev) = self.ctrl.filter(|c| s.rejections > c.rejections) {
            self.counters.controller_rejections = self
                .counters
                .controller_rejections
                .saturating_add(s.rejections - prev.rejections);
            // A rejection while the controller holds our last segment (pending or active) was
            // someone else's segment: ours stands, nothing to rewind.
            let ours_accepted = self.segment_id != 0
                && (s.pending_segment_id == self.segment_id
                    || s.active_segment_id == self.segment_id);
            // Otherwise the controller refused our pending segment and runs on with the active
            // one: plan that t0 again from the state before the rejected plan, if the
            // optimiser can rewind.
            if let Some(p) = self.pending.take_if(|_| !ours_accepted) {
                match p.base {
                    Some(b) => {
                        self.opt.restore(&b);
                        self.opt_version = p.base_version;
                    }
                    None => self.resync = true,
                }
            }
        }
        let newly_faulted = s.is_faulted() && self.ctrl.is_none_or(|c| !c.is_faulted());
        // Segment ids must exceed every id the controller has seen: a restarted planner (or a
        // restarted chain) continues above the controller's, never from 1.
        let seen = s.active_segment_id.max(s.pending_segment_id);
        if seen >= self.next_id {
            self.next_id = seen.saturating_add(1);
        }
        self.ctrl = Some(*s);
        self.ctrl_rx = now;
        if newly_faulted && !self.task.state().is_terminal() {
            // The controller holds where the fault caught it and refuses nothing, but the task
            // cannot go on: say so now instead of waiting for a motion that will not happen.
            let q = JointVector::from(s.q_d);
            self.task
                .fail(FailReason::ControllerFault(s.supervisor_flags), &q, now);
        }
    }

    /// A track query for `object` with the next query id, sent at `now` (the id and the time
    /// advance only for a valid query).
    pub(super) fn next_track_query(
        &mut self,
        object: &str,
        now: MonoNs,
    ) -> Result<VisionQuery, msg::MsgError> {
        let q = VisionQuery::track(self.query_id + 1, object)?;
        self.query_id += 1;
        self.query_sent = now;
        Ok(q)
    }

    /// Sends the task's phrase to `vision/query` again (new query id) once the object has been
    /// needed and untracked for `daemon.vision_requery_s`, counted from the later of the last
    /// query and the loss of the track.
    pub(super) fn requery_if_untracked(&mut self, tracking: bool, now: MonoNs, out: &mut Outbox) {
        let period = self.cfg.daemon.vision_requery_s;
        let needed = matches!(
            self.task.state(),
            crate::task::TaskState::Searching | crate::task::TaskState::Approach
        );
        if tracking || !needed || period <= 0.0 {
            self.untracked_since = None;
            return;
        }
        let since = *self.untracked_since.get_or_insert(now);
        let from = MonoNs(since.0.max(self.query_sent.0));
        if now.secs_since(from) < period {
            return;
        }
        let object = self.task.object().to_string();
        let Ok(q) = self.next_track_query(&object, now) else {
            return;
        };
        self.counters.requeries += 1;
        out.query = Some(q);
        let note = format!(
            "no pose of \"{object}\" for {:.1} s: asked vision again (query {})",
            now.secs_since(since),
            self.query_id
        );
        out.status
            .push(self.status(now, 0, FailureCode::None, &note));
    }
}
