//! Target prediction: where a moving object will be (position, path, yaw), how far ahead the
//! task aims, how much of the object's motion the prediction explains, and the joint tables of a
//! moving target.

use super::top_down;
use super::{GoalMotion, Kinematics, Task, TaskInput};
use crate::filter::{MonoNs, PoseEstimate};
use crate::mpc::MOTION_POINTS;
use lbrgrasp_shared::model::JointVector;
use nalgebra::Vector3;

/// Largest joint change in rad between neighbouring points of a moving target's table: more is
/// an IK branch change, not motion, and the table ends there.
pub(super) const MOTION_MAX_STEP_RAD: f64 = 0.3;
/// Largest yaw turn in rad of a moving target's table (a noisy yaw rate must not swing the
/// wrist far).
pub(super) const MAX_MOTION_YAW_RAD: f64 = 1.5;
/// Largest aim-ahead displacement in m (a bad velocity estimate never throws the goal far).
pub(super) const MAX_LEAD_DISPLACEMENT_M: f64 = 0.15;
/// The object position (m) the filter predicts `t_s` ahead, horizontally (second-order part
/// capped like the lead's).
pub(super) fn predict_xy(obj: &PoseEstimate, t_s: f64) -> Vector3<f64> {
    let mut curve = obj.acceleration * (0.5 * t_s * t_s);
    curve.z = 0.0;
    if curve.norm() > MAX_CURVE_DISPLACEMENT_M {
        curve *= MAX_CURVE_DISPLACEMENT_M / curve.norm();
    }
    let mut ahead = obj.velocity * t_s + curve;
    ahead.z = 0.0;
    if ahead.norm() > MAX_LEAD_DISPLACEMENT_M {
        ahead *= MAX_LEAD_DISPLACEMENT_M / ahead.norm();
    }
    obj.position + ahead
}

/// Largest turn rate in rad/s of the path prediction of a moving target (the filter's
/// acceleration is noisy; a hand or a turntable turns slower than this).
pub(super) const MAX_PATH_TURN_RAD_S: f64 = 1.5;
/// How far in rad/s the path's turn rate (from velocity and acceleration) may differ from the
/// object's own yaw rate, plus this fraction of the yaw rate, for the path to count as turning
/// with the object (a turntable).
pub(super) const TURN_AGREE_RAD_S: f64 = 0.15;
pub(super) const TURN_AGREE_FRACTION: f64 = 0.5;

/// Turn rate in rad/s of the predicted path of `obj`: the object's own yaw rate when its path
/// turns with it, as on a turntable (the curvature of the path, `(v × a)_z / |v|²`, agrees with
/// the yaw rate), else 0. A hand turns an object independently of where it carries it, and the
/// curvature of a slow, jerky path divided by a small `|v|²` is noise: extrapolated over a
/// second it curls the prediction into a small circle.
pub(super) fn path_turn_rate(obj: &PoseEstimate) -> f64 {
    let v = obj.velocity.xy();
    let a = obj.acceleration.xy();
    let v2 = v.norm_squared();
    let w_yaw = obj.euler_rate.x;
    if v2 <= f64::EPSILON || !w_yaw.is_finite() {
        return 0.0;
    }
    let w_path = (v.x * a.y - v.y * a.x) / v2;
    if (w_path - w_yaw).abs() <= TURN_AGREE_RAD_S + TURN_AGREE_FRACTION * w_yaw.abs() {
        w_yaw.clamp(-MAX_PATH_TURN_RAD_S, MAX_PATH_TURN_RAD_S)
    } else {
        0.0
    }
}

/// The object position (m) `t_s` ahead along its path: constant speed and constant turn rate of
/// the velocity ([`path_turn_rate`]), horizontally. Exact for a turntable and a conveyor, and
/// unlike the second-order prediction it stays on a circle for a long horizon; the speed-up part
/// of the acceleration is left out.
pub(super) fn predict_path(obj: &PoseEstimate, t_s: f64) -> Vector3<f64> {
    let v = obj.velocity.xy();
    if v.norm_squared() <= f64::EPSILON {
        return obj.position;
    }
    let w = path_turn_rate(obj);
    let th = w * t_s;
    // ∫₀ᵗ R(wτ) v dτ = [sin(th)/w, -(1-cos th)/w; (1-cos th)/w, sin(th)/w] v.
    let (s, c) = if th.abs() < 1e-6 {
        (t_s, 0.5 * w * t_s * t_s)
    } else {
        (th.sin() / w, (1.0 - th.cos()) / w)
    };
    let mut ahead = Vector3::new(s * v.x - c * v.y, c * v.x + s * v.y, 0.0);
    if ahead.norm() > MAX_LEAD_DISPLACEMENT_M * 2.0 {
        ahead *= MAX_LEAD_DISPLACEMENT_M * 2.0 / ahead.norm();
    }
    obj.position + ahead
}

/// Time constant in s of the average of the unexplained acceleration.
pub(super) const ACCEL_AVERAGE_S: f64 = 1.0;
/// Time in s between the two velocity estimates whose difference measures the unexplained
/// acceleration.
pub(super) const VELOCITY_BASELINE_S: f64 = 0.5;

/// Largest aim-ahead yaw in rad.
pub(super) const MAX_LEAD_YAW_RAD: f64 = 0.5;
/// The object yaw (rad) the filter predicts `t_s` ahead, the turn capped at
/// `MAX_LEAD_YAW_RAD`.
pub(super) fn yaw_ahead(obj: &PoseEstimate, t_s: f64) -> f64 {
    obj.euler.x + (obj.euler_rate.x * t_s).clamp(-MAX_LEAD_YAW_RAD, MAX_LEAD_YAW_RAD)
}

/// Largest second-order (acceleration) part of the aim-ahead displacement in m.
pub(super) const MAX_CURVE_DISPLACEMENT_M: f64 = 0.04;
/// Object speed in m/s below which the lead is not adapted (no direction to trail along).
pub(super) const LEAD_ADAPT_MIN_SPEED_MPS: f64 = 0.02;
/// Along-track error in m beyond which the lead is not adapted: a transient (the object
/// reversed, or the TCP is still catching up), not a steady lag.
pub(super) const LEAD_ADAPT_MAX_ERROR_M: f64 = 0.03;

impl Task {
    /// Whether `obj` is handed to MP-TrajOpt as a moving target.
    pub(super) fn moving(&self, obj: &PoseEstimate) -> bool {
        self.cfg.moving_target_horizon_s > 0.0
            && obj.velocity.xy().norm() >= self.cfg.moving_target_min_speed_mps
    }

    /// The IK solutions of pre-grasp and grasp along the predicted path of `obj`
    /// ([`predict_path`]) from the grasp point `first` (m) on, every
    /// `moving_target_horizon_s / (MOTION_POINTS − 1)` s from `lead_s` on, each seeded with the
    /// one before (`q_w`, `q_g` are the first). The yaw turns on at the filter's yaw rate (up
    /// to `MAX_MOTION_YAW_RAD`). The table ends before the first pose out of reach or a joint
    /// jump (an IK branch change); `None` if it would have a single point.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn motion_table<K: Kinematics + ?Sized>(
        &self,
        kin: &mut K,
        obj: &PoseEstimate,
        lead_s: f64,
        first: &Vector3<f64>,
        yaw: f64,
        q_w: &JointVector,
        q_g: &JointVector,
        now: MonoNs,
    ) -> Option<GoalMotion> {
        let dt = self.motion_horizon_s() / (MOTION_POINTS - 1) as f64;
        let m_first = *first;
        let mut m = GoalMotion {
            stamp: now,
            dt_s: dt,
            len: 1,
            waypoint: [*q_w; MOTION_POINTS],
            goal: [*q_g; MOTION_POINTS],
        };
        let turn = obj.euler_rate.x;
        let start = predict_path(obj, lead_s);
        for i in 1..MOTION_POINTS {
            let tau = i as f64 * dt;
            // Along the path from the first point (which `approach_goal` aimed like a still
            // target's, so both modes agree on where the object is now).
            let p = m_first + (predict_path(obj, lead_s + tau) - start);
            let y = yaw + (turn * tau).clamp(-MAX_MOTION_YAW_RAD, MAX_MOTION_YAW_RAD);
            let (Some(w_prev), Some(g_prev)) = (m.waypoint.get(i - 1), m.goal.get(i - 1)) else {
                break;
            };
            // Each point continues the one before on its branch (the first is the canonical
            // posture): one analytic solve per pose, not a search.
            let grasp_p = self.grasp_point(&p);
            let pre_p = grasp_p + Vector3::new(0.0, 0.0, self.cfg.pre_grasp_height_m);
            let (Ok(w), Ok(g)) = (
                kin.ik_along(&top_down(&pre_p, y), w_prev),
                kin.ik_along(&top_down(&grasp_p, y), g_prev),
            ) else {
                break;
            };
            if (w - w_prev).amax() > MOTION_MAX_STEP_RAD
                || (g - g_prev).amax() > MOTION_MAX_STEP_RAD
            {
                break;
            }
            if let (Some(ws), Some(gs)) = (m.waypoint.get_mut(i), m.goal.get_mut(i)) {
                *ws = w;
                *gs = g;
            }
            m.len = i + 1;
        }
        (m.len > 1).then_some(m)
    }

    /// Whether the object, moving on as the filter predicts, passes within `intercept_tol_m`
    /// of the intercept point `pi` (m) and has not passed it by more than that.
    pub(super) fn heading_for(&self, obj: &PoseEstimate, pi: &Vector3<f64>) -> bool {
        let v = obj.velocity.xy();
        let speed = v.norm();
        if speed <= f64::EPSILON {
            return false;
        }
        let dir = v / speed;
        let d = (pi - obj.position).xy();
        let along = d.dot(&dir);
        let cross = (d - dir * along).norm();
        let tol = self.cfg.intercept_tol_m;
        cross <= tol && along >= -tol && along <= speed * (self.cfg.intercept_time_s + 1.0)
    }

    /// Aim-ahead time in s for `obj`: the adapted extra lead, plus the configured lead unless
    /// the object is a moving target (which has no lag of its own to cancel).
    pub(super) fn lead_s(&self, obj: &PoseEstimate) -> f64 {
        if self.moving(obj) {
            self.extra_lead_s
        } else {
            self.cfg.approach_lead_s + self.extra_lead_s
        }
    }

    /// Lead adaptation (see [`TaskConfig::lead_adapt_time_s`]): integrates the time by which
    /// the TCP of the controller reference trails the object along its direction of motion.
    /// Only while descending (the TCP follows the object at the grasp) and in the steady regime.
    pub(super) fn adapt_lead<K: Kinematics + ?Sized>(
        &mut self,
        kin: &mut K,
        obj: &PoseEstimate,
        input: &TaskInput<'_>,
    ) {
        let last = self.lead_updated.replace(input.now);
        let ti = self.cfg.lead_adapt_time_s;
        if !self.descending || ti <= 0.0 {
            return;
        }
        let Some(last) = last else { return };
        let dt = input.now.secs_since(last).min(0.2);
        let v = obj.velocity.xy();
        let speed = v.norm();
        if speed < LEAD_ADAPT_MIN_SPEED_MPS {
            return;
        }
        let tcp = kin.fk(&input.q_ref).translation.vector;
        let along = (obj.position - tcp).xy().dot(&(v / speed));
        if along.abs() > LEAD_ADAPT_MAX_ERROR_M {
            return;
        }
        let max = self.cfg.lead_adapt_max_s;
        self.extra_lead_s = (self.extra_lead_s + along / speed * dt / ti).clamp(-max, max);
    }

    /// Averages the acceleration of `obj` that [`predict_path`] does not explain: the change of
    /// the velocity estimate over `VELOCITY_BASELINE_S` beyond the turn the path prediction
    /// made of it then, divided by that time (time constant `ACCEL_AVERAGE_S`). A difference of
    /// velocity estimates half a second apart, not the filter's acceleration, which is noise at
    /// the vision's noise level.
    pub(super) fn observe_motion(&mut self, obj: &PoseEstimate, now: MonoNs) {
        let v = obj.velocity.xy();
        let w = path_turn_rate(obj);
        if !(v.x.is_finite() && v.y.is_finite() && w.is_finite()) {
            return;
        }
        while self
            .velocity_history
            .get(1)
            .is_some_and(|(t, _, _)| now.secs_since(*t) >= VELOCITY_BASELINE_S)
        {
            self.velocity_history.pop_front();
        }
        let baseline = self
            .velocity_history
            .front()
            .copied()
            .filter(|(t, _, _)| now.secs_since(*t) >= VELOCITY_BASELINE_S);
        self.velocity_history.push_back((now, v, w));
        let Some((t0, v0, w0)) = baseline else { return };
        let dt = now.secs_since(t0);
        let (s, c) = (w0 * dt).sin_cos();
        let predicted = nalgebra::Vector2::new(c * v0.x - s * v0.y, s * v0.x + c * v0.y);
        let a = (v - predicted).norm() / dt;
        let last = self.accel_updated.replace(now);
        self.unexplained_accel = match last {
            None => a,
            Some(t) => {
                let k = (now.secs_since(t) / ACCEL_AVERAGE_S).clamp(0.0, 1.0);
                self.unexplained_accel + k * (a - self.unexplained_accel)
            }
        };
    }

    /// The averaged unexplained acceleration in m/s² (diagnostics).
    pub fn unexplained_accel_mps2(&self) -> f64 {
        self.unexplained_accel
    }

    /// Horizon in s of a moving target's table: `moving_target_horizon_s`, shortened linearly
    /// to `moving_target_min_horizon_s` as the unexplained acceleration goes through
    /// `moving_target_accel_band_mps2`. A conveyor or a turntable is predicted far ahead; a hand
    /// only briefly — a long prediction of a velocity that will not last sends the arm where the
    /// object will not be.
    pub fn motion_horizon_s(&self) -> f64 {
        let max = self.cfg.moving_target_horizon_s;
        let min = self.cfg.moving_target_min_horizon_s.min(max);
        let [lo, hi] = self.cfg.moving_target_accel_band_mps2;
        let f = ((self.unexplained_accel - lo) / (hi - lo)).clamp(0.0, 1.0);
        // Exactly `max` at f = 0 and `min` at f = 1.
        if f >= 1.0 {
            min
        } else {
            max - f * (max - min)
        }
    }

    /// Extra lead in s the adaptation has reached (diagnostics).
    pub fn extra_lead_s(&self) -> f64 {
        self.extra_lead_s
    }
}
