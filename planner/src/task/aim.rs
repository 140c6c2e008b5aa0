//! Aiming: the pre-grasp and grasp (and place) solutions for an object estimate, the gripper's
//! yaw fold, and re-targeting when the object moves.

use super::predict::{predict_xy, yaw_ahead};
use super::{fold_yaw, posture_seed, tcp_yaw, top_down};
use super::{Aim, FailReason, Kinematics, Task, TaskOutput, TaskState, Unreachable};
use crate::filter::{MonoNs, PoseEstimate};
use lbrgrasp_shared::model::JointVector;
use nalgebra::Vector3;
use std::f64::consts::PI;

/// Object yaw rate in rad/s from which the wrist branch is chosen for travel (below it: the
/// fold nearest the current yaw).
const TURN_MIN_RATE_RAD_S: f64 = 0.3;
/// Time in s the object's turning must stay followable by A7 on the current fold; less, and
/// the fold with the most travel left is taken (a grasp needs 1–3 s of following).
const A7_ROOM_S: f64 = 1.5;
/// Travel in rad A7 must keep to either limit on the nearest fold while the object turns
/// slower than `TURN_MIN_RATE_RAD_S`; less, and the fold with the most travel is taken (a π
/// swing of the wrist, once, instead of a chase that ends at the limit).
const A7_MIN_ROOM_RAD: f64 = 0.5;

/// The gripper yaw among `near` and its folds `near + k·period` (k = ±1, ±2) whose A7 (`a7`,
/// None where the IK has no solution) has the most `room`; `near_room` is `near`'s.
fn fold_with_most_room(
    near: f64,
    near_room: f64,
    period: f64,
    a7: &mut impl FnMut(f64) -> Option<f64>,
    room: impl Fn(f64) -> f64,
) -> f64 {
    let mut best = (near_room, near);
    for k in [-2.0, -1.0, 1.0, 2.0] {
        let y = near + k * period;
        if let Some(r) = a7(y).map(&room) {
            if r > best.0 {
                best = (r, y);
            }
        }
    }
    best.1
}

impl Task {
    /// Gripper yaw (rad) for the object yaw `yaw_obj` (rad, offset included) at the grasp
    /// point `aim` (m): the fold nearest `reference` (continuity), unless the object turns
    /// (turntable, hand): then the first target takes the fold (±π, ±2π for a symmetric
    /// gripper) with the most A7 travel left in the turning direction, and later ones keep the
    /// fold until A7 would reach its limit within `A7_ROOM_S` at the object's yaw rate; slower,
    /// the nearest fold unless A7 would come within `A7_MIN_ROOM_RAD` of a limit. A turning
    /// object otherwise drives A7 into its limit, where the IK jumps to another arm branch
    /// mid-chase. `switch = false` keeps continuity (while the jaws close).
    // Private helper: the inputs are the aimed point's figures, bundling them buys nothing.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn choose_yaw<K: Kinematics + ?Sized>(
        &self,
        kin: &mut K,
        obj: &PoseEstimate,
        aim: &Vector3<f64>,
        yaw_obj: f64,
        reference: f64,
        seed: &JointVector,
        switch: bool,
    ) -> f64 {
        let near = fold_yaw(yaw_obj, reference, self.cfg.symmetric_gripper);
        if !switch {
            return near;
        }
        let w = obj.euler_rate.x;
        let grasp_p = self.grasp_point(aim);
        let a7_near = seed.get(6).copied().unwrap_or(0.0);
        let mut a7 = |y: f64| {
            kin.ik(&top_down(&grasp_p, y), &posture_seed(&grasp_p, y, a7_near))
                .ok()
                .and_then(|q| q.get(6).copied())
        };
        let lo = self.a7_limits.0;
        let hi = self.a7_limits.1;
        let period = if self.cfg.symmetric_gripper {
            PI
        } else {
            2.0 * PI
        };
        if !w.is_finite() || w.abs() < TURN_MIN_RATE_RAD_S {
            // Slow yaw drift (a hand) still winds the wrist up over a long chase: near a limit
            // (or past the IK's reach) the fold with the most travel to either side is taken.
            let room = |q: f64| (hi - q).min(q - lo);
            let near_room = a7(near).map_or(f64::NEG_INFINITY, room);
            if near_room >= A7_MIN_ROOM_RAD {
                return near;
            }
            return fold_with_most_room(near, near_room, period, &mut a7, room);
        }
        let (Some(q7), Some(q7_turned)) = (a7(near), a7(near + 0.05 * w.signum())) else {
            return near;
        };
        let up = q7_turned > q7;
        let room = |q: f64| if up { hi - q } else { q - lo };
        // The first target takes the fold with the most travel; later the fold is kept (a
        // switch swings the wrist by π while the target turns on) until it runs out.
        if self.grasp_yaw.is_some() && room(q7) >= A7_ROOM_S * w.abs() {
            return near;
        }
        fold_with_most_room(near, room(q7), period, &mut a7, room)
    }

    /// Pre-grasp and grasp solutions (rad) for the grasp point `grasp_xy` (m, on the object's
    /// height) and gripper yaw (rad); IK seeded with `seed_pre` and the pre-grasp solution.
    pub(super) fn grasp_pair<K: Kinematics + ?Sized>(
        &self,
        kin: &mut K,
        aim: &Vector3<f64>,
        yaw: f64,
        seed_pre: &JointVector,
    ) -> Result<(JointVector, JointVector, Vector3<f64>), Unreachable> {
        let grasp_p = self.grasp_point(aim);
        let pre_p = grasp_p + Vector3::new(0.0, 0.0, self.cfg.pre_grasp_height_m);
        // The canonical posture, A7 on the turn of the seed (continuity).
        let a7_near = seed_pre.get(6).copied().unwrap_or(0.0);
        let q_w = kin
            .ik(&top_down(&pre_p, yaw), &posture_seed(&pre_p, yaw, a7_near))
            .map_err(|e| Unreachable::new("pre-grasp", &pre_p, &e))?;
        let q_g = kin
            .ik(&top_down(&grasp_p, yaw), &q_w)
            .map_err(|e| Unreachable::new("grasp", &grasp_p, &e))?;
        Ok((q_w, q_g, pre_p))
    }

    /// Grasp and pre-grasp for the object estimate (at `now`); IK near `q_near` / the previous
    /// solutions. Aimed `lead_s` ahead, or at `aim` (an intercept point). A moving object's
    /// targets also get their motion ([`GoalMotion`], [`Task::motion_table`]).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn approach_goal<K: Kinematics + ?Sized>(
        &mut self,
        kin: &mut K,
        obj: &PoseEstimate,
        q_near: &JointVector,
        lead_s: f64,
        aim: Option<Vector3<f64>>,
        now: MonoNs,
        switch: bool,
    ) -> Result<Aim, Unreachable> {
        let reference = match self.grasp_yaw {
            Some(y) => y,
            None => tcp_yaw(&kin.fk(q_near)),
        };
        // Aim ahead horizontally only: the object rides on the table.
        let p0 = aim.unwrap_or_else(|| predict_xy(obj, lead_s));
        let seed_pre = self.q_pre.unwrap_or(*q_near);
        // The yaw aimed ahead like the position (a turntable turns the object as it carries
        // it), capped: a noisy rate must not swing the wrist.
        let yaw = self.choose_yaw(
            kin,
            obj,
            &p0,
            yaw_ahead(obj, lead_s) + self.cfg.grasp_yaw_offset_rad,
            reference,
            &seed_pre,
            switch,
        );
        let (q_w, q_g, pre_p) = self.grasp_pair(kin, &p0, yaw, &seed_pre)?;
        let motion = (aim.is_none() && self.moving(obj))
            .then(|| self.motion_table(kin, obj, lead_s, &p0, yaw, &q_w, &q_g, now))
            .flatten();
        Ok(Aim {
            q_w,
            q_g,
            yaw,
            pre_p,
            motion,
        })
    }

    /// Whether the TCP of the reference `q_ref` (rad) has reached the pre-grasp point `pre_p`
    /// (m): within `descend_tol_m` horizontally and no higher than that above it.
    pub(super) fn at_pre_grasp<K: Kinematics + ?Sized>(
        &self,
        kin: &mut K,
        q_ref: &JointVector,
        pre_p: &Vector3<f64>,
    ) -> bool {
        let tcp = kin.fk(q_ref).translation.vector;
        let d = tcp - pre_p;
        d.xy().norm() <= self.cfg.descend_tol_m && d.z <= self.cfg.descend_tol_m
    }

    /// New Approach goal for `obj`: through the pre-grasp waypoint until the TCP of `q_ref`
    /// has reached it, straight to the grasp after that. Aimed `approach_lead_s` ahead; if that
    /// point is out of reach, at the estimate itself. The first target out of reach fails the
    /// task; later, while a goal is set, a moving object may pass out of reach for a while: the
    /// current goal stays (every plan ends at rest) and the task fails only when it stays out
    /// of reach for `lost_timeout_s`.
    pub(super) fn retarget<K: Kinematics + ?Sized>(
        &mut self,
        kin: &mut K,
        obj: &PoseEstimate,
        q: &JointVector,
        q_ref: &JointVector,
        out: &mut TaskOutput,
        now: MonoNs,
    ) -> bool {
        let speed = obj.velocity.xy().norm();
        let intercepting =
            self.cfg.intercept_time_s > 0.0 && speed >= self.cfg.intercept_min_speed_mps;
        if !intercepting {
            self.intercept = None;
        }
        if intercepting && self.intercept.is_some_and(|pi| self.heading_for(obj, &pi)) {
            // The object is still on its way to the meeting point: the goal stands.
            self.target = Some((obj.position, obj.euler.x));
            return true;
        }
        let meet = intercepting.then(|| predict_xy(obj, self.cfg.intercept_time_s));
        let lead = self.lead_s(obj);
        let aimed = self
            .approach_goal(kin, obj, q, lead, meet, now, true)
            .or_else(|_| self.approach_goal(kin, obj, q, 0.0, None, now, true));
        self.intercept = match (&aimed, meet) {
            (Ok(_), Some(m)) => Some(m),
            _ => None,
        };
        match aimed {
            Ok(a) => {
                self.unreachable_since = None;
                self.q_pre = Some(a.q_w);
                self.grasp_yaw = Some(a.yaw);
                self.target = Some((obj.position, obj.euler.x));
                if !self.descending {
                    self.descending = self.at_pre_grasp(kin, q_ref, &a.pre_p);
                }
                let waypoint = if self.descending { None } else { Some(a.q_w) };
                self.set_moving_goal(waypoint, a.q_g, a.motion);
                out.goal_changed = true;
                true
            }
            Err(e) => {
                let since = *self.unreachable_since.get_or_insert(now);
                if self.state == TaskState::Searching
                    || now.secs_since(since) > self.cfg.lost_timeout_s
                {
                    self.fail_now(FailReason::Unreachable(e.to_string()), out, now);
                }
                false
            }
        }
    }

    /// While closing: follows the object with the grasp pose alone (no pre-grasp waypoint, the
    /// TCP is already down). An IK failure keeps the current goal: the jaws are closing anyway
    /// and the gripper's own check decides the grasp.
    pub(super) fn track<K: Kinematics + ?Sized>(
        &mut self,
        kin: &mut K,
        obj: &PoseEstimate,
        q: &JointVector,
        now: MonoNs,
    ) -> bool {
        let lead = self.lead_s(obj);
        match self.approach_goal(kin, obj, q, lead, self.intercept, now, false) {
            Ok(a) => {
                self.grasp_yaw = Some(a.yaw);
                self.target = Some((obj.position, obj.euler.x));
                self.set_moving_goal(None, a.q_g, a.motion);
                true
            }
            Err(_) => false,
        }
    }

    /// Place-side goal: waypoint above `place` at `pre_height`, goal at the place + `height`.
    pub(super) fn place_goal<K: Kinematics + ?Sized>(
        &mut self,
        kin: &mut K,
        q: &JointVector,
        waypoint_height: Option<f64>,
        goal_height: f64,
    ) -> Result<(Option<JointVector>, JointVector), Unreachable> {
        let p =
            Vector3::from(self.place.position) + Vector3::new(0.0, 0.0, self.cfg.grasp_height_m);
        let reference = self.grasp_yaw.unwrap_or_else(|| tcp_yaw(&kin.fk(q)));
        let near = fold_yaw(
            self.place.yaw + self.cfg.grasp_yaw_offset_rad,
            reference,
            self.cfg.symmetric_gripper,
        );
        let a7_near = q.get(6).copied().unwrap_or(0.0);
        // On the way to the place: the fold whose pre-place solution is nearest the canonical
        // posture (A3 = A5 = 0), A7 travel breaking ties. The fold nearest the grasp yaw can sit
        // A7 against its limit (a turntable grasp turns the wrist far), where the IK swings A3
        // and A5 by a radian and the carried object sweeps a wide path. The retreat keeps the
        // place's fold.
        let period = if self.cfg.symmetric_gripper {
            PI
        } else {
            2.0 * PI
        };
        let yaw = match waypoint_height {
            Some(h) => {
                let pw = p + Vector3::new(0.0, 0.0, h);
                [near, near + period, near - period]
                    .into_iter()
                    .filter_map(|y| {
                        let q = kin
                            .ik(&top_down(&pw, y), &posture_seed(&pw, y, a7_near))
                            .ok()?;
                        let (q3, q5, q7) = (q.get(2)?, q.get(4)?, q.get(6)?);
                        Some((y, q3.abs() + q5.abs() + 0.1 * (q7 - a7_near).abs()))
                    })
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .map_or(near, |(y, _)| y)
            }
            None => near,
        };
        let q_w = match waypoint_height {
            Some(h) => {
                let pw = p + Vector3::new(0.0, 0.0, h);
                Some(
                    kin.ik(&top_down(&pw, yaw), &posture_seed(&pw, yaw, a7_near))
                        .map_err(|e| Unreachable::new("pre-place", &pw, &e))?,
                )
            }
            None => None,
        };
        let pg = p + Vector3::new(0.0, 0.0, goal_height);
        let q_g = kin
            .ik(
                &top_down(&pg, yaw),
                &q_w.unwrap_or_else(|| posture_seed(&pg, yaw, a7_near)),
            )
            .map_err(|e| Unreachable::new("place", &pg, &e))?;
        self.grasp_yaw = Some(yaw);
        Ok((q_w, q_g))
    }
}
