//! Grasp-and-place state machine of the seed (§ "Planning", last paragraphs; DESIGN "Task"):
//!
//! ```text
//! Idle → Searching → Approach → Grasp → Transport → Release → Retreat → Done
//!            │           │                   │                    │
//!            └───────────┴──── Failed(reason) ───────────────────┘
//! ```
//!
//! - Approach: waypoint = pre-grasp 0.05 m above the object, goal = grasp; the TCP points down
//!   (top-down grasp), its yaw follows the object's yaw, and because a parallel gripper is
//!   symmetric under a half turn the yaw is folded by kπ to the one nearest the previous one.
//! - Re-targeting: when the filtered pose moves beyond a tolerance, waypoint and goal are
//!   recomputed by IK near the previous solutions and the goal `version` increases, which tells
//!   the MPC to reset `N_s`/`N` (the seed's remark on changing scenes, mp-trajopt.md §1.3).
//! - Object lost during Approach: hover at the last pre-grasp; resume on re-acquire; fail after
//!   `lost_timeout_s`. Not seen while Searching within `search_timeout_s`: fail.
//! - Any IK failure is `Failed(Unreachable(..))` with the reason; nothing is guessed.
//!
//! The machine is pure logic: it sees the world through [`TaskInput`] and the robot's kinematics
//! through the [`Kinematics`] trait (analytic IK in the daemon, fakes in tests), and it hands out a
//! joint-space [`MotionGoal`] and gripper actions. It never blocks and never panics.

use crate::filter::{MonoNs, PoseEstimate};
use crate::mpc::MOTION_POINTS;
use lbrgrasp_shared::model::JointVector;
use lbrgrasp_shared::msg::{FailureCode, TaskStateCode};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::f64::consts::PI;

/// Robot kinematics as the task needs it.
pub trait Kinematics {
    /// Joint solution (rad) for a TCP pose (base frame, m) nearest to `q_near` (rad).
    fn ik(
        &mut self,
        tcp_pose: &Isometry3<f64>,
        q_near: &JointVector,
    ) -> Result<JointVector, String>;
    /// Joint solution (rad) for a TCP pose that continues `q_prev` (rad) along a path: the same
    /// IK branch and arm angle (fast), for poses close to `q_prev`'s. Default: [`Kinematics::ik`]
    /// near `q_prev`.
    fn ik_along(
        &mut self,
        tcp_pose: &Isometry3<f64>,
        q_prev: &JointVector,
    ) -> Result<JointVector, String> {
        self.ik(tcp_pose, q_prev)
    }
    /// TCP pose (base frame, m) of a configuration (rad).
    fn fk(&mut self, q: &JointVector) -> Isometry3<f64>;
}

/// A place to put the object: position of the object origin in m (base frame), yaw in rad.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Place {
    /// Object origin position at the place in m, base frame.
    pub position: [f64; 3],
    /// Object yaw at the place in rad.
    pub yaw: f64,
}

/// Task parameters (config section `[task]`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    /// Height of the pre-grasp waypoint above the grasp pose in m (seed: 0.05).
    pub pre_grasp_height_m: f64,
    /// Height of the TCP at grasp above the object origin in m.
    pub grasp_height_m: f64,
    /// Height of the pre-place waypoint above the place pose in m.
    pub pre_place_height_m: f64,
    /// Height to retreat to above the place pose after release in m.
    pub retreat_height_m: f64,
    /// Yaw of the gripper relative to the object's yaw in rad.
    pub grasp_yaw_offset_rad: f64,
    /// Whether the gripper is symmetric under a half turn (yaw folded by kπ).
    pub symmetric_gripper: bool,
    /// Object motion in m beyond which waypoint and goal are recomputed.
    pub retarget_position_m: f64,
    /// Object yaw change in rad beyond which waypoint and goal are recomputed.
    pub retarget_yaw_rad: f64,
    /// Time in s the object may stay unseen while Searching.
    pub search_timeout_s: f64,
    /// Time in s the object may stay lost during Approach (hovering) before failing.
    pub lost_timeout_s: f64,
    /// Time in s to wait for the gripper to close.
    pub grasp_wait_s: f64,
    /// Time in s to wait for the gripper to open.
    pub release_wait_s: f64,
    /// Gripper width in m when open.
    pub gripper_open_width_m: f64,
    /// Gripper force in N when closing.
    pub gripper_force_n: f64,
    /// Largest distance in m of the TCP from the grasp pose, both predicted
    /// `grasp_close_lead_s` ahead, at which the gripper closes on a moving object (and 1.5
    /// times this now).
    #[serde(default = "default_close_tol_m")]
    pub grasp_close_tol_m: f64,
    /// Largest TCP speed in m/s relative to the object at which the gripper closes on a moving
    /// object (below the gripper's limit, which applies at contact).
    #[serde(default = "default_close_speed_mps")]
    pub grasp_close_speed_mps: f64,
    /// Tolerance in m along the jaws' closing axis (the TCP's y axis), where a parallel gripper
    /// centres the object as it closes and so captures more than across the jaws: with it, the
    /// closing test is `grasp_close_tol_m` across the jaws and vertically and this along them
    /// (1.5 times each now) instead of `grasp_close_tol_m` on the distance. 0 = the distance test.
    #[serde(default = "default_close_along_tol_m")]
    pub grasp_close_along_tol_m: f64,
    /// Largest gripper yaw error in rad (mod π for a symmetric gripper) against the object's yaw
    /// predicted to contact at which the gripper closes on a moving object (below the
    /// gripper's own limit at contact, 0.2 rad in the rig).
    #[serde(default = "default_close_yaw_rad")]
    pub grasp_close_yaw_rad: f64,
    /// Time in s from the close command to jaw contact: the closing decision is taken on the
    /// TCP and the object predicted this far ahead.
    #[serde(default = "default_close_lead_s")]
    pub grasp_close_lead_s: f64,
    /// Time in s ahead of the estimate at which a moving object is aimed at: grasp and
    /// pre-grasp are placed at `p + v·L + a·L²/2` (L = this lead, the acceleration part capped
    /// at 0.04 m), which cancels the lag of a goal that
    /// each plan reaches at rest (0 = aim at the estimate itself).
    #[serde(default = "default_approach_lead_s")]
    pub approach_lead_s: f64,
    /// Once the TCP (controller reference) is within this distance in m horizontally of the
    /// pre-grasp point and no higher than this above it, the pre-grasp has been reached:
    /// re-targets from then on go straight to the grasp, without the waypoint (which would
    /// send the TCP back up on every re-target of a moving object).
    #[serde(default = "default_descend_tol_m")]
    pub descend_tol_m: f64,
    /// Integral time in s of the lead adaptation: while the TCP follows a moving object down
    /// at the grasp, the along-track distance by which it trails the object, divided by the
    /// object's speed, is integrated into an extra lead with this time constant (removes the
    /// remaining lag whatever its source: vision, replanning period, solve time). 0 = off.
    #[serde(default = "default_lead_adapt_time_s")]
    pub lead_adapt_time_s: f64,
    /// Largest extra lead in s (either sign) of the adaptation.
    #[serde(default = "default_lead_adapt_max_s")]
    pub lead_adapt_max_s: f64,
    /// Intercept: an object moving faster than `intercept_min_speed_mps` is met where the
    /// filter predicts it this many s ahead; that grasp point stays the goal (the arm arrives
    /// there at rest, through the pre-grasp without stopping) while the object keeps heading
    /// for it, and the gripper closes as it arrives. 0 = off (follow with the lead instead;
    /// the default — experimental, see the issue notes).
    #[serde(default = "default_intercept_time_s")]
    pub intercept_time_s: f64,
    /// Object speed in m/s from which it is intercepted rather than followed.
    #[serde(default = "default_intercept_min_speed_mps")]
    pub intercept_min_speed_mps: f64,
    /// Distance in m by which the object's predicted path may miss the intercept point (and
    /// it may be past it) before a new intercept point is chosen.
    #[serde(default = "default_intercept_tol_m")]
    pub intercept_tol_m: f64,
    /// Largest object speed in m/s at which the jaws close on it from a TCP at rest (below the
    /// gripper's relative-speed limit at contact).
    #[serde(default = "default_intercept_close_speed_mps")]
    pub intercept_close_speed_mps: f64,
    /// A moving object (speed ≥ `moving_target_min_speed_mps`) is handed to MP-TrajOpt as a
    /// moving target ([`GoalMotion`], `mpc::TargetMotion`): grasp and pre-grasp move on with the
    /// object's predicted motion for this many s of each plan, so the arm follows with matched
    /// velocity instead of trailing a goal it reaches at rest (then no `approach_lead_s`).
    /// 0 = off (aim ahead by `approach_lead_s` instead).
    #[serde(default = "default_moving_target_horizon_s")]
    pub moving_target_horizon_s: f64,
    /// Object speed in m/s from which its targets move (slower: still targets, which end in
    /// the goal box and at rest).
    #[serde(default = "default_moving_target_min_speed_mps")]
    pub moving_target_min_speed_mps: f64,
    /// Grasp attempts before the task fails (`GraspFailed`). A gripper that reports closing on
    /// nothing (`gripper/state` EMPTY) after a close, or losing the object while carrying it,
    /// opens again and the object is approached anew, from the pre-grasp. Without gripper
    /// feedback every close counts as a grasp.
    #[serde(default = "default_max_grasp_attempts")]
    pub max_grasp_attempts: u32,
    /// Shortest moving-target horizon in s. The horizon shrinks from
    /// `moving_target_horizon_s` to this for an object whose motion the constant-speed,
    /// constant-turn prediction does not explain (a hand): linearly as the unexplained
    /// acceleration (averaged change of the velocity estimate beyond the predicted turn) goes
    /// through `moving_target_accel_band_mps2`.
    #[serde(default = "default_moving_target_min_horizon_s")]
    pub moving_target_min_horizon_s: f64,
    /// Unexplained acceleration in m/s² from which the horizon shrinks, and at which it reaches
    /// `moving_target_min_horizon_s`. The lower end sits above the noise floor of the
    /// estimate at the vision's noise (0.05–0.09 m/s² for a conveyor or a turntable on the rig),
    /// the upper end below a hand's (0.15–0.2 m/s²).
    #[serde(default = "default_moving_target_accel_band_mps2")]
    pub moving_target_accel_band_mps2: [f64; 2],
}

fn default_moving_target_min_horizon_s() -> f64 {
    0.3
}
fn default_moving_target_accel_band_mps2() -> [f64; 2] {
    [0.10, 0.15]
}

fn default_max_grasp_attempts() -> u32 {
    5
}

fn default_moving_target_horizon_s() -> f64 {
    1.5
}
fn default_moving_target_min_speed_mps() -> f64 {
    0.02
}
/// Largest joint change in rad between neighbouring points of a moving target's table: more is
/// an IK branch change, not motion, and the table ends there.
const MOTION_MAX_STEP_RAD: f64 = 0.3;
/// Largest yaw turn in rad of a moving target's table (a noisy yaw rate must not swing the
/// wrist far).
const MAX_MOTION_YAW_RAD: f64 = 1.5;
/// Object yaw rate in rad/s from which the wrist branch is chosen for travel (below it: the
/// fold nearest the current yaw).
const TURN_MIN_RATE_RAD_S: f64 = 0.3;
/// Time in s the object's turning must stay followable by A7 on the current fold; less, and
/// the fold with the most travel left is taken (a grasp needs 1–3 s of following).
const A7_ROOM_S: f64 = 1.5;

fn default_close_tol_m() -> f64 {
    // The gripper captures ±15 mm across and ±20 mm along its jaws; the estimate's own error
    // (≈ 10 mm on a hand-held object) is what this leaves room for.
    0.012
}
fn default_close_speed_mps() -> f64 {
    // The gripper's limit at contact is 0.15 m/s.
    0.08
}
fn default_close_along_tol_m() -> f64 {
    // The rig's gripper captures up to half its free opening minus 5 mm along the jaws (about
    // 20 mm for the campaign's objects), 15 mm across.
    0.018
}
fn default_close_yaw_rad() -> f64 {
    0.1
}
fn default_close_lead_s() -> f64 {
    0.2
}
fn default_approach_lead_s() -> f64 {
    // The steady lag of MP-TrajOpt behind a goal moving at 0.08–0.3 rad/s, re-targeted every
    // step under ideal tracking: 0.68–0.91 s (measured with the default parameters).
    0.78
}
fn default_lead_adapt_time_s() -> f64 {
    // Off: moving targets have no lag of their own to cancel, and on a hand-held object the
    // integral winds up to its limit and throws the aim ahead (offline trials, issue 7).
    0.0
}
fn default_lead_adapt_max_s() -> f64 {
    0.6
}
fn default_intercept_time_s() -> f64 {
    // Off: on the rig the meeting point was re-chosen nearly every frame (the filter's
    // velocity direction wanders by more than `intercept_tol_m` over the distance ahead).
    0.0
}
fn default_intercept_min_speed_mps() -> f64 {
    0.03
}
fn default_intercept_tol_m() -> f64 {
    0.01
}
fn default_intercept_close_speed_mps() -> f64 {
    0.12
}
fn default_descend_tol_m() -> f64 {
    0.03
}

/// Largest aim-ahead displacement in m (a bad velocity estimate never throws the goal far).
const MAX_LEAD_DISPLACEMENT_M: f64 = 0.15;
/// The object position (m) the filter predicts `t_s` ahead, horizontally (second-order part
/// capped like the lead's).
fn predict_xy(obj: &PoseEstimate, t_s: f64) -> Vector3<f64> {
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
const MAX_PATH_TURN_RAD_S: f64 = 1.5;
/// How far in rad/s the path's turn rate (from velocity and acceleration) may differ from the
/// object's own yaw rate, plus this fraction of the yaw rate, for the path to count as turning
/// with the object (a turntable).
const TURN_AGREE_RAD_S: f64 = 0.15;
const TURN_AGREE_FRACTION: f64 = 0.5;

/// Turn rate in rad/s of the predicted path of `obj`: the object's own yaw rate when its path
/// turns with it, as on a turntable (the curvature of the path, `(v × a)_z / |v|²`, agrees with
/// the yaw rate), else 0. A hand turns an object independently of where it carries it, and the
/// curvature of a slow, jerky path divided by a small `|v|²` is noise: extrapolated over a
/// second it curls the prediction into a small circle.
fn path_turn_rate(obj: &PoseEstimate) -> f64 {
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
fn predict_path(obj: &PoseEstimate, t_s: f64) -> Vector3<f64> {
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
const ACCEL_AVERAGE_S: f64 = 1.0;
/// Time in s between the two velocity estimates whose difference measures the unexplained
/// acceleration.
const VELOCITY_BASELINE_S: f64 = 0.5;

/// Largest aim-ahead yaw in rad.
const MAX_LEAD_YAW_RAD: f64 = 0.5;
/// TCP speed in m/s below which the TCP counts as waiting at rest for an intercepted object.
const TCP_AT_REST_MPS: f64 = 0.02;
/// The object yaw (rad) the filter predicts `t_s` ahead, the turn capped at
/// `MAX_LEAD_YAW_RAD`.
fn yaw_ahead(obj: &PoseEstimate, t_s: f64) -> f64 {
    obj.euler.x + (obj.euler_rate.x * t_s).clamp(-MAX_LEAD_YAW_RAD, MAX_LEAD_YAW_RAD)
}

/// Largest second-order (acceleration) part of the aim-ahead displacement in m.
const MAX_CURVE_DISPLACEMENT_M: f64 = 0.04;
/// Object speed in m/s below which the lead is not adapted (no direction to trail along).
const LEAD_ADAPT_MIN_SPEED_MPS: f64 = 0.02;
/// Along-track error in m beyond which the lead is not adapted: a transient (the object
/// reversed, or the TCP is still catching up), not a steady lag.
const LEAD_ADAPT_MAX_ERROR_M: f64 = 0.03;

impl TaskConfig {
    /// Checks every value; the error names the key (`task.<field>`).
    pub fn validate(&self) -> Result<(), String> {
        let non_negative = [
            ("pre_grasp_height_m", self.pre_grasp_height_m),
            ("pre_place_height_m", self.pre_place_height_m),
            ("retreat_height_m", self.retreat_height_m),
            ("grasp_close_lead_s", self.grasp_close_lead_s),
            ("approach_lead_s", self.approach_lead_s),
            ("lead_adapt_time_s", self.lead_adapt_time_s),
            ("lead_adapt_max_s", self.lead_adapt_max_s),
            ("intercept_time_s", self.intercept_time_s),
            ("intercept_min_speed_mps", self.intercept_min_speed_mps),
            ("moving_target_horizon_s", self.moving_target_horizon_s),
            (
                "moving_target_min_speed_mps",
                self.moving_target_min_speed_mps,
            ),
        ];
        let positive = [
            ("retarget_position_m", self.retarget_position_m),
            ("retarget_yaw_rad", self.retarget_yaw_rad),
            ("search_timeout_s", self.search_timeout_s),
            ("lost_timeout_s", self.lost_timeout_s),
            ("grasp_wait_s", self.grasp_wait_s),
            ("release_wait_s", self.release_wait_s),
            ("gripper_open_width_m", self.gripper_open_width_m),
            ("gripper_force_n", self.gripper_force_n),
            ("grasp_close_tol_m", self.grasp_close_tol_m),
            ("grasp_close_speed_mps", self.grasp_close_speed_mps),
            ("grasp_close_yaw_rad", self.grasp_close_yaw_rad),
            ("descend_tol_m", self.descend_tol_m),
            ("intercept_tol_m", self.intercept_tol_m),
            ("intercept_close_speed_mps", self.intercept_close_speed_mps),
        ];
        if !(self.grasp_close_along_tol_m.is_finite() && self.grasp_close_along_tol_m >= 0.0) {
            return Err(format!(
                "task.grasp_close_along_tol_m must be finite and >= 0 (got {})",
                self.grasp_close_along_tol_m
            ));
        }
        let [a_lo, a_hi] = self.moving_target_accel_band_mps2;
        if !(a_lo.is_finite() && a_hi.is_finite() && 0.0 <= a_lo && a_lo < a_hi) {
            return Err(format!(
                "task.moving_target_accel_band_mps2 must be [low, high] with 0 <= low < high (got [{a_lo}, {a_hi}])"
            ));
        }
        if !(self.moving_target_min_horizon_s.is_finite()
            && self.moving_target_min_horizon_s >= 0.0
            && self.moving_target_min_horizon_s <= self.moving_target_horizon_s)
        {
            return Err(format!(
                "task.moving_target_min_horizon_s must be in [0, moving_target_horizon_s = {}] (got {})",
                self.moving_target_horizon_s, self.moving_target_min_horizon_s
            ));
        }
        if self.max_grasp_attempts == 0 {
            return Err("task.max_grasp_attempts must be >= 1 (got 0)".into());
        }
        for (k, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("task.{k} must be finite and >= 0 (got {v})"));
            }
        }
        for (k, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("task.{k} must be finite and > 0 (got {v})"));
            }
        }
        for (k, v) in [
            ("grasp_height_m", self.grasp_height_m),
            ("grasp_yaw_offset_rad", self.grasp_yaw_offset_rad),
        ] {
            if !v.is_finite() {
                return Err(format!("task.{k} must be finite (got {v})"));
            }
        }
        Ok(())
    }
}

impl Default for TaskConfig {
    fn default() -> Self {
        Self {
            pre_grasp_height_m: 0.05,
            grasp_height_m: 0.0,
            pre_place_height_m: 0.10,
            retreat_height_m: 0.10,
            grasp_yaw_offset_rad: 0.0,
            symmetric_gripper: true,
            retarget_position_m: 0.005,
            retarget_yaw_rad: 0.1,
            search_timeout_s: 10.0,
            lost_timeout_s: 3.0,
            grasp_wait_s: 0.8,
            release_wait_s: 0.6,
            gripper_open_width_m: 0.08,
            gripper_force_n: 40.0,
            grasp_close_tol_m: default_close_tol_m(),
            grasp_close_speed_mps: default_close_speed_mps(),
            grasp_close_yaw_rad: default_close_yaw_rad(),
            grasp_close_along_tol_m: default_close_along_tol_m(),
            grasp_close_lead_s: default_close_lead_s(),
            approach_lead_s: default_approach_lead_s(),
            descend_tol_m: default_descend_tol_m(),
            lead_adapt_time_s: default_lead_adapt_time_s(),
            lead_adapt_max_s: default_lead_adapt_max_s(),
            intercept_time_s: default_intercept_time_s(),
            intercept_min_speed_mps: default_intercept_min_speed_mps(),
            intercept_tol_m: default_intercept_tol_m(),
            intercept_close_speed_mps: default_intercept_close_speed_mps(),
            max_grasp_attempts: default_max_grasp_attempts(),
            moving_target_min_horizon_s: default_moving_target_min_horizon_s(),
            moving_target_accel_band_mps2: default_moving_target_accel_band_mps2(),
            moving_target_horizon_s: default_moving_target_horizon_s(),
            moving_target_min_speed_mps: default_moving_target_min_speed_mps(),
        }
    }
}

/// Why the task failed.
#[derive(Clone, Debug, PartialEq)]
pub enum FailReason {
    /// Not seen within the search timeout.
    NotFound,
    /// Lost for longer than the lost timeout.
    ObjectLost,
    /// No IK solution for the named pose, with the IK's reason.
    Unreachable(String),
    /// The trajectory optimiser failed, with its reason.
    PlannerError(String),
    /// No controller state.
    ControllerLost,
    /// The controller's supervisor latched a fault (its `supervisor_flags`): it holds, damped.
    ControllerFault(u32),
    /// Stopped by command.
    Cancelled,
    /// Every one of this many grasp attempts closed the gripper on nothing.
    GraspFailed(u32),
}

impl FailReason {
    /// Wire code.
    pub fn code(&self) -> FailureCode {
        match self {
            Self::NotFound => FailureCode::NotFound,
            Self::ObjectLost => FailureCode::ObjectLost,
            Self::Unreachable(_) => FailureCode::Unreachable,
            Self::PlannerError(_) => FailureCode::PlannerError,
            Self::ControllerLost | Self::ControllerFault(_) => FailureCode::ControllerLost,
            Self::Cancelled => FailureCode::Cancelled,
            Self::GraspFailed(_) => FailureCode::GraspFailed,
        }
    }
}

impl std::fmt::Display for FailReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NotFound => f.write_str("object not found"),
            Self::ObjectLost => f.write_str("object lost"),
            Self::Unreachable(w) => write!(f, "unreachable: {w}"),
            Self::PlannerError(w) => write!(f, "planner error: {w}"),
            Self::ControllerLost => f.write_str("no controller state"),
            Self::ControllerFault(flags) => write!(
                f,
                "controller fault (supervisor flags {flags:#010x}): it holds, damped"
            ),
            Self::Cancelled => f.write_str("cancelled"),
            Self::GraspFailed(n) => write!(f, "grasp failed: {n} attempts closed on nothing"),
        }
    }
}

/// Task state.
#[derive(Clone, Debug, PartialEq)]
pub enum TaskState {
    /// No task.
    Idle,
    /// Waiting for the object.
    Searching,
    /// Moving to pre-grasp and grasp (hovering at pre-grasp while the object is lost).
    Approach,
    /// Gripper closing.
    Grasp,
    /// Moving to pre-place and place.
    Transport,
    /// Gripper opening.
    Release,
    /// Moving up from the place.
    Retreat,
    /// Finished.
    Done,
    /// Failed with a reason.
    Failed(FailReason),
}

impl TaskState {
    /// Wire code.
    pub fn code(&self) -> TaskStateCode {
        match self {
            Self::Idle => TaskStateCode::Idle,
            Self::Searching => TaskStateCode::Searching,
            Self::Approach => TaskStateCode::Approach,
            Self::Grasp => TaskStateCode::Grasp,
            Self::Transport => TaskStateCode::Transport,
            Self::Release => TaskStateCode::Release,
            Self::Retreat => TaskStateCode::Retreat,
            Self::Done => TaskStateCode::Done,
            Self::Failed(_) => TaskStateCode::Failed,
        }
    }

    /// Idle, Done or Failed.
    pub fn is_terminal(&self) -> bool {
        matches!(self, Self::Idle | Self::Done | Self::Failed(_))
    }
}

/// Joint-space target for the MPC.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionGoal {
    /// Waypoint `q_w` in rad (pre-grasp / pre-place); `None` = go straight to the goal.
    pub waypoint: Option<JointVector>,
    /// Goal `q_g` in rad.
    pub goal: JointVector,
    /// Increases whenever waypoint or goal change: the MPC resets `N_s`/`N` on a new version.
    pub version: u64,
    /// How waypoint and goal move on (a moving object); `None` = they stand still.
    pub motion: Option<GoalMotion>,
}

/// Motion of a [`MotionGoal`]'s waypoint and goal: their IK solutions (rad) along the object's
/// predicted motion, `dt_s` apart from `stamp` on (the daemon hands them to MP-TrajOpt as
/// `mpc::TargetMotion` in controller time).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GoalMotion {
    /// Host time of the first point.
    pub stamp: MonoNs,
    /// Spacing of the points in s.
    pub dt_s: f64,
    /// Valid points (1..=`mpc::MOTION_POINTS`).
    pub len: usize,
    /// Pre-grasp solutions in rad.
    pub waypoint: [JointVector; MOTION_POINTS],
    /// Grasp solutions in rad.
    pub goal: [JointVector; MOTION_POINTS],
}

impl GoalMotion {
    /// The same tables for MP-TrajOpt, with `stamp` expressed as controller time `t_ref_ns`.
    pub fn to_target_motion(&self, t_ref_ns: u64) -> crate::mpc::TargetMotion {
        crate::mpc::TargetMotion {
            t_ref_ns,
            dt_s: self.dt_s,
            len: self.len,
            waypoint: self.waypoint,
            goal: self.goal,
        }
    }
}

/// An aimed grasp: pre-grasp and grasp solutions and how they move.
struct Aim {
    q_w: JointVector,
    q_g: JointVector,
    yaw: f64,
    pre_p: Vector3<f64>,
    motion: Option<GoalMotion>,
}

/// Gripper action requested by the task.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GripperAction {
    /// Open to this width in m.
    Open {
        /// Width in m.
        width_m: f64,
    },
    /// Close with this force limit in N.
    Close {
        /// Force in N.
        force_n: f64,
    },
}

/// What the task sees at one step.
#[derive(Clone, Copy, Debug)]
pub struct TaskInput<'a> {
    /// Now, host monotonic time.
    pub now: MonoNs,
    /// Filtered object pose predicted to `now`; `None` while the object is not tracked.
    pub object: Option<&'a PoseEstimate>,
    /// A new measurement entered `object` since the last step. Re-targeting is decided only
    /// then: between frames the estimate is a prediction and carries no new information.
    pub fresh: bool,
    /// Joint position in rad the next plan starts from (IK seed).
    pub q: JointVector,
    /// The robot is at rest at the current goal (judged by the daemon from controller state).
    pub at_goal: bool,
    /// The controller's current reference joint position in rad (TCP now).
    pub q_ref: JointVector,
    /// The controller's current reference joint velocity in rad/s (TCP velocity now).
    pub qd_ref: JointVector,
    /// The gripper's report on the latest gripper command of the task; `None` without one
    /// (no gripper feedback, or not yet reported).
    pub gripper: Option<GripperFeedback>,
}

/// The gripper driver's report on the task's latest gripper command (`gripper/state`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GripperFeedback {
    /// The jaws are moving.
    Moving,
    /// Opened.
    Opened,
    /// Stopped on an object: it is held.
    Holding,
    /// Closed to the end of the stroke: nothing between the jaws.
    Empty,
}

impl GripperFeedback {
    /// From `msg::GripperState::status`; `None` for an unknown code.
    pub fn from_status(status: u32) -> Option<Self> {
        use lbrgrasp_shared::msg::GripperState as G;
        match status {
            G::MOVING => Some(Self::Moving),
            G::OPENED => Some(Self::Opened),
            G::HOLDING => Some(Self::Holding),
            G::EMPTY => Some(Self::Empty),
            _ => None,
        }
    }
}

/// What one step changed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TaskOutput {
    /// The state changed during this step.
    pub state_changed: bool,
    /// The motion goal changed (new version).
    pub goal_changed: bool,
    /// A gripper command to send.
    pub gripper: Option<GripperAction>,
}

/// The grasp-and-place task.
#[derive(Clone, Debug)]
pub struct Task {
    cfg: TaskConfig,
    state: TaskState,
    object: String,
    place: Place,
    goal: Option<MotionGoal>,
    version: u64,
    /// Object pose (position m, yaw rad) the current Approach goal was computed from.
    target: Option<(Vector3<f64>, f64)>,
    /// Last gripper yaw in rad (fold reference).
    grasp_yaw: Option<f64>,
    /// Last pre-grasp solution in rad (hover target).
    q_pre: Option<JointVector>,
    /// The pre-grasp was reached: the Approach goes straight to the grasp from now on.
    descending: bool,
    /// Figures behind the last closing decision (status text).
    note: String,
    /// Object position (m) where the current intercept meets it, if intercepting.
    intercept: Option<Vector3<f64>>,
    /// Extra lead in s from the adaptation, and when it was last updated.
    extra_lead_s: f64,
    lead_updated: Option<MonoNs>,
    /// Since when in the current state / since when unseen.
    since: MonoNs,
    lost_since: Option<MonoNs>,
    /// Since when every re-target of a moving object has been out of reach (the goal stays).
    unreachable_since: Option<MonoNs>,
    /// A7's position limits in rad (iiwa 14 datasheet), for the wrist-branch choice.
    a7_limits: (f64, f64),
    /// Grasp attempts so far (closes of the gripper in this task).
    attempts: u32,
    /// Acceleration in m/s² of the object that its path prediction does not explain (averaged
    /// over about a second), and when it was last updated.
    unexplained_accel: f64,
    accel_updated: Option<MonoNs>,
    /// Recent velocity estimates (host time, horizontal velocity m/s, path turn rate rad/s).
    velocity_history: std::collections::VecDeque<(MonoNs, nalgebra::Vector2<f64>, f64)>,
    /// When the gripper was told to open again after a missed grasp (no close before it is).
    reopened: Option<MonoNs>,
}

/// Yaw in rad of a top-down TCP (angle of its x axis in the base xy plane).
pub fn tcp_yaw(pose: &Isometry3<f64>) -> f64 {
    let x = pose.rotation * Vector3::x();
    x.y.atan2(x.x)
}

/// Top-down TCP pose: z axis pointing down, x axis at `yaw` (rad), at `position` (m).
pub fn top_down(position: &Vector3<f64>, yaw: f64) -> Isometry3<f64> {
    let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI);
    Isometry3::from_parts(Translation3::from(*position), r)
}

/// IK seed (rad) of the canonical top-down posture for a TCP at `p` (m, base frame) with yaw
/// `yaw` (rad): A1 towards the point, A3 = A5 = 0, elbow and wrist bent as in the grasps of the
/// workspace, and A7 = A1 − yaw − π, the value that posture needs, taken the 2π-turn nearest
/// `a7_near` (rad). Seeded with it, the nearest-solution IK returns that posture (A3 = A5 = 0)
/// whenever it is within the limits. Seeded with the previous solution instead, a chase drifts
/// along the redundancy: a turning object winds A7 up, the IK shares the turn with A1, A3 and
/// A5, and the arm ends in contorted postures (A5 ≈ 2.3 rad measured on the turntable) from
/// which the next motion is long or out of reach.
pub fn posture_seed(p: &Vector3<f64>, yaw: f64, a7_near: f64) -> JointVector {
    let a1 = p.y.atan2(p.x);
    let a7 = a1 - yaw - PI;
    let a7 = a7 + (2.0 * PI) * ((a7_near - a7) / (2.0 * PI)).round();
    JointVector::from_column_slice(&[a1, 0.8, 0.0, -1.6, 0.0, 0.7, a7])
}

/// `yaw + kπ` (rad) nearest to `reference` when `symmetric`, else `yaw` wrapped near it.
pub fn fold_yaw(yaw: f64, reference: f64, symmetric: bool) -> f64 {
    let period = if symmetric { PI } else { 2.0 * PI };
    let d = (yaw - reference).rem_euclid(period);
    let d = if d > 0.5 * period { d - period } else { d };
    reference + d
}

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
            attempts: 0,
            reopened: None,
            unexplained_accel: 0.0,
            accel_updated: None,
            velocity_history: std::collections::VecDeque::new(),
        }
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
    pub fn start(&mut self, object: &str, place: Place, now: MonoNs) -> Result<(), String> {
        if matches!(
            self.state,
            TaskState::Grasp | TaskState::Transport | TaskState::Release | TaskState::Retreat
        ) {
            return Err(format!(
                "busy: {:?} with \"{}\"; say \"stop\" first",
                self.state.code(),
                self.object
            ));
        }
        self.object = object.to_string();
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

    fn enter(&mut self, s: TaskState, now: MonoNs) {
        if s != TaskState::Grasp {
            self.note.clear();
        }
        self.state = s;
        self.since = now;
    }

    fn set_goal(&mut self, waypoint: Option<JointVector>, goal: JointVector) {
        self.set_moving_goal(waypoint, goal, None);
    }

    fn set_moving_goal(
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

    fn fail_now(&mut self, reason: FailReason, out: &mut TaskOutput, now: MonoNs) {
        // The current goal stays: every segment ends at rest, so the robot stops where the
        // last plan ends; the daemon additionally re-plans to hold (`fail` sets the hold goal).
        self.enter(TaskState::Failed(reason), now);
        out.state_changed = true;
    }

    /// Whether `obj` is handed to MP-TrajOpt as a moving target.
    fn moving(&self, obj: &PoseEstimate) -> bool {
        self.cfg.moving_target_horizon_s > 0.0
            && obj.velocity.xy().norm() >= self.cfg.moving_target_min_speed_mps
    }

    /// Gripper yaw (rad) for the object yaw `yaw_obj` (rad, offset included) at the grasp
    /// point `aim` (m): the fold nearest `reference` (continuity), unless the object turns
    /// (turntable, hand): then the first target takes the fold (±π, ±2π for a symmetric
    /// gripper) with the most A7 travel left in the turning direction, and later ones keep the
    /// fold until A7 would reach its limit within `A7_ROOM_S` at the object's yaw rate. A turning object otherwise drives A7 into its limit,
    /// where the IK jumps to another arm branch mid-chase. `switch = false` keeps continuity
    /// (while the jaws close).
    // Private helper: the inputs are the aimed point's figures, bundling them buys nothing.
    #[allow(clippy::too_many_arguments)]
    fn choose_yaw(
        &self,
        kin: &mut dyn Kinematics,
        obj: &PoseEstimate,
        aim: &Vector3<f64>,
        yaw_obj: f64,
        reference: f64,
        seed: &JointVector,
        switch: bool,
    ) -> f64 {
        let near = fold_yaw(yaw_obj, reference, self.cfg.symmetric_gripper);
        let w = obj.euler_rate.x;
        if !switch || !w.is_finite() || w.abs() < TURN_MIN_RATE_RAD_S {
            return near;
        }
        let grasp_p = aim + Vector3::new(0.0, 0.0, self.cfg.grasp_height_m);
        let a7_near = seed.get(6).copied().unwrap_or(0.0);
        let mut a7 = |y: f64| {
            kin.ik(&top_down(&grasp_p, y), &posture_seed(&grasp_p, y, a7_near))
                .ok()
                .and_then(|q| q.get(6).copied())
        };
        let (Some(q7), Some(q7_turned)) = (a7(near), a7(near + 0.05 * w.signum())) else {
            return near;
        };
        let lo = self.a7_limits.0;
        let hi = self.a7_limits.1;
        let up = q7_turned > q7;
        let room = |q: f64| if up { hi - q } else { q - lo };
        // The first target takes the fold with the most travel; later the fold is kept (a
        // switch swings the wrist by π while the target turns on) until it runs out.
        if self.grasp_yaw.is_some() && room(q7) >= A7_ROOM_S * w.abs() {
            return near;
        }
        let period = if self.cfg.symmetric_gripper {
            PI
        } else {
            2.0 * PI
        };
        let mut best = (room(q7), near);
        for k in [-2.0, -1.0, 1.0, 2.0] {
            let y = near + k * period;
            if let Some(q) = a7(y) {
                if room(q) > best.0 {
                    best = (room(q), y);
                }
            }
        }
        best.1
    }

    /// The IK solutions of pre-grasp and grasp along the predicted path of `obj`
    /// ([`predict_path`]) from the grasp point `first` (m) on, every
    /// `moving_target_horizon_s / (MOTION_POINTS − 1)` s from `lead_s` on, each seeded with the
    /// one before (`q_w`, `q_g` are the first). The yaw turns on at the filter's yaw rate (up
    /// to `MAX_MOTION_YAW_RAD`). The table ends before the first pose out of reach or a joint
    /// jump (an IK branch change); `None` if it would have a single point.
    #[allow(clippy::too_many_arguments)]
    fn motion_table(
        &self,
        kin: &mut dyn Kinematics,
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
            let grasp_p = p + Vector3::new(0.0, 0.0, self.cfg.grasp_height_m);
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

    /// Pre-grasp and grasp solutions (rad) for the grasp point `grasp_xy` (m, on the object's
    /// height) and gripper yaw (rad); IK seeded with `seed_pre` and the pre-grasp solution.
    fn grasp_pair(
        &self,
        kin: &mut dyn Kinematics,
        aim: &Vector3<f64>,
        yaw: f64,
        seed_pre: &JointVector,
    ) -> Result<(JointVector, JointVector, Vector3<f64>), String> {
        let grasp_p = aim + Vector3::new(0.0, 0.0, self.cfg.grasp_height_m);
        let pre_p = grasp_p + Vector3::new(0.0, 0.0, self.cfg.pre_grasp_height_m);
        // The canonical posture, A7 on the turn of the seed (continuity).
        let a7_near = seed_pre.get(6).copied().unwrap_or(0.0);
        let q_w = kin
            .ik(&top_down(&pre_p, yaw), &posture_seed(&pre_p, yaw, a7_near))
            .map_err(|e| format!("pre-grasp {:.3?}: {e}", pre_p.as_slice()))?;
        let q_g = kin
            .ik(&top_down(&grasp_p, yaw), &q_w)
            .map_err(|e| format!("grasp {:.3?}: {e}", grasp_p.as_slice()))?;
        Ok((q_w, q_g, pre_p))
    }

    /// Grasp and pre-grasp for the object estimate (at `now`); IK near `q_near` / the previous
    /// solutions. Aimed `lead_s` ahead, or at `aim` (an intercept point). A moving object's
    /// targets also get their motion ([`GoalMotion`], [`Task::motion_table`]).
    #[allow(clippy::too_many_arguments)]
    fn approach_goal(
        &mut self,
        kin: &mut dyn Kinematics,
        obj: &PoseEstimate,
        q_near: &JointVector,
        lead_s: f64,
        aim: Option<Vector3<f64>>,
        now: MonoNs,
        switch: bool,
    ) -> Result<Aim, String> {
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
    fn at_pre_grasp(
        &self,
        kin: &mut dyn Kinematics,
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
    fn retarget(
        &mut self,
        kin: &mut dyn Kinematics,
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
                    self.fail_now(FailReason::Unreachable(e), out, now);
                }
                false
            }
        }
    }

    /// While closing: follows the object with the grasp pose alone (no pre-grasp waypoint, the
    /// TCP is already down). An IK failure keeps the current goal: the jaws are closing anyway
    /// and the gripper's own check decides the grasp.
    fn track(
        &mut self,
        kin: &mut dyn Kinematics,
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

    /// Whether to close now: the TCP of the controller reference and the grasp point, both
    /// predicted `grasp_close_lead_s` ahead (constant velocity), are within `grasp_close_tol_m`,
    /// their relative speed is below `grasp_close_speed_mps` and the yaw is within
    /// `grasp_close_yaw_rad` (mod π for a symmetric gripper). This closes on a moving object while
    /// the arm moves with it, where `at_goal` (at rest at a goal) never holds.
    fn ready_to_close(
        &mut self,
        kin: &mut dyn Kinematics,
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
        let lead = self.cfg.grasp_close_lead_s;
        let grasp = obj.position + Vector3::new(0.0, 0.0, self.cfg.grasp_height_m);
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
        // Within the capture region, scaled by `k`: a ball, or a box aligned with the jaws.
        let tol = self.cfg.grasp_close_tol_m;
        let along_tol = self.cfg.grasp_close_along_tol_m;
        let (sy, cy) = tcp_yaw(&tcp).sin_cos();
        let inside = |e: &Vector3<f64>, k: f64| {
            if along_tol > 0.0 {
                let along = -sy * e.x + cy * e.y;
                let across = cy * e.x + sy * e.y;
                across.abs() <= k * tol && along.abs() <= k * along_tol && e.z.abs() <= k * tol
            } else {
                e.norm() <= k * tol
            }
        };
        let following = inside(&err_now, 1.5) && rel.norm() <= self.cfg.grasp_close_speed_mps;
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
                 {:.1} mm now, {:.1} mm predicted, relative speed {:.3} m/s, yaw error {:.3} rad, \
                 lead {:.2} s",
                if following { "following" } else { "meeting" },
                t.x,
                t.y,
                t.z,
                o.x,
                o.y,
                o.z,
                err_now.norm() * 1e3,
                err.norm() * 1e3,
                rel.norm(),
                yaw_err,
                self.lead_s(obj)
            );
        }
        ok
    }

    /// Why the last transition happened, for `planner/status` ("" when nothing to add).
    pub fn note(&self) -> &str {
        &self.note
    }

    /// Whether the object, moving on as the filter predicts, passes within `intercept_tol_m`
    /// of the intercept point `pi` (m) and has not passed it by more than that.
    fn heading_for(&self, obj: &PoseEstimate, pi: &Vector3<f64>) -> bool {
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
    fn lead_s(&self, obj: &PoseEstimate) -> f64 {
        if self.moving(obj) {
            self.extra_lead_s
        } else {
            self.cfg.approach_lead_s + self.extra_lead_s
        }
    }

    /// Lead adaptation (see [`TaskConfig::lead_adapt_time_s`]): integrates the time by which
    /// the TCP of the controller reference trails the object along its direction of motion.
    /// Only while descending (the TCP follows the object at the grasp) and in the steady regime.
    fn adapt_lead(&mut self, kin: &mut dyn Kinematics, obj: &PoseEstimate, input: &TaskInput<'_>) {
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
    fn observe_motion(&mut self, obj: &PoseEstimate, now: MonoNs) {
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

    fn moved(&self, obj: &PoseEstimate) -> bool {
        match self.target {
            None => true,
            Some((p, yaw)) => {
                (obj.position - p).norm() > self.cfg.retarget_position_m
                    || crate::filter::wrap_angle(obj.euler.x - yaw).abs()
                        > self.cfg.retarget_yaw_rad
            }
        }
    }

    /// Place-side goal: waypoint above `place` at `pre_height`, goal at the place + `height`.
    fn place_goal(
        &mut self,
        kin: &mut dyn Kinematics,
        q: &JointVector,
        waypoint_height: Option<f64>,
        goal_height: f64,
    ) -> Result<(Option<JointVector>, JointVector), String> {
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
                        .map_err(|e| format!("pre-place {:.3?}: {e}", pw.as_slice()))?,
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
            .map_err(|e| format!("place {:.3?}: {e}", pg.as_slice()))?;
        self.grasp_yaw = Some(yaw);
        Ok((q_w, q_g))
    }

    /// Whether the gripper may close: not before it has opened again after a missed grasp
    /// (`release_wait_s`, and no longer moving if it reports).
    fn may_close(&self, input: &TaskInput<'_>) -> bool {
        self.reopened.is_none_or(|t| {
            input.now.secs_since(t) >= self.cfg.release_wait_s
                && input.gripper != Some(GripperFeedback::Moving)
        })
    }

    /// A grasp attempt failed (the gripper reports nothing between its jaws): open and approach
    /// the object again from the pre-grasp, or fail after `max_grasp_attempts`.
    fn missed(
        &mut self,
        kin: &mut dyn Kinematics,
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
    pub fn step(&mut self, kin: &mut dyn Kinematics, input: &TaskInput<'_>) -> TaskOutput {
        let mut out = TaskOutput::default();
        let now = input.now;
        let in_state_s = now.secs_since(self.since);
        match self.state.clone() {
            TaskState::Idle | TaskState::Done | TaskState::Failed(_) => {}
            TaskState::Searching => {
                if let Some(obj) = input.object {
                    if self.retarget(kin, obj, &input.q, &input.q_ref, &mut out, now) {
                        self.enter(TaskState::Approach, now);
                        out.state_changed = true;
                    }
                } else if in_state_s > self.cfg.search_timeout_s {
                    self.fail_now(FailReason::NotFound, &mut out, now);
                }
            }
            TaskState::Approach => match input.object {
                Some(obj) => {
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
                        out.gripper = Some(GripperAction::Close {
                            force_n: self.cfg.gripper_force_n,
                        });
                        self.attempts += 1;
                        self.enter(TaskState::Grasp, now);
                        out.state_changed = true;
                    } else if reacquired || (input.fresh && self.moved(obj)) {
                        self.retarget(kin, obj, &input.q, &input.q_ref, &mut out, now);
                    } else if input.at_goal && may_close {
                        self.note = "closing at rest at the grasp".into();
                        out.gripper = Some(GripperAction::Close {
                            force_n: self.cfg.gripper_force_n,
                        });
                        self.attempts += 1;
                        self.enter(TaskState::Grasp, now);
                        out.state_changed = true;
                    }
                }
                None => match self.lost_since {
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
                        self.fail_now(FailReason::ObjectLost, &mut out, now);
                    }
                    Some(_) => {}
                },
            },
            TaskState::Grasp if input.gripper == Some(GripperFeedback::Empty) => {
                self.missed(kin, input, &mut out, "the gripper closed on nothing");
            }
            TaskState::Transport if input.gripper == Some(GripperFeedback::Empty) => {
                self.missed(kin, input, &mut out, "the object was lost while carried");
            }
            TaskState::Grasp => {
                if in_state_s < self.cfg.grasp_wait_s {
                    // Keep tracking a moving object while the jaws close.
                    if let Some(obj) = input.object {
                        if input.fresh && self.moved(obj) && self.track(kin, obj, &input.q, now) {
                            out.goal_changed = true;
                        }
                    }
                } else {
                    let pre = self.cfg.pre_place_height_m;
                    match self.place_goal(kin, &input.q, Some(pre), 0.0) {
                        Ok((q_w, q_g)) => {
                            self.set_goal(q_w, q_g);
                            out.goal_changed = true;
                            self.enter(TaskState::Transport, now);
                            out.state_changed = true;
                        }
                        Err(e) => self.fail_now(FailReason::Unreachable(e), &mut out, now),
                    }
                }
            }
            TaskState::Transport => {
                if input.at_goal {
                    out.gripper = Some(GripperAction::Open {
                        width_m: self.cfg.gripper_open_width_m,
                    });
                    self.enter(TaskState::Release, now);
                    out.state_changed = true;
                }
            }
            TaskState::Release => {
                if in_state_s >= self.cfg.release_wait_s {
                    let h = self.cfg.retreat_height_m;
                    match self.place_goal(kin, &input.q, None, h) {
                        Ok((_, q_g)) => {
                            self.set_goal(None, q_g);
                            out.goal_changed = true;
                            self.enter(TaskState::Retreat, now);
                            out.state_changed = true;
                        }
                        Err(e) => self.fail_now(FailReason::Unreachable(e), &mut out, now),
                    }
                }
            }
            TaskState::Retreat => {
                if input.at_goal {
                    self.enter(TaskState::Done, now);
                    out.state_changed = true;
                }
            }
        }
        out
    }
}
