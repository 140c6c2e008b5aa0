//! The task's parameters (config section `[task]`), their defaults and their validation.

#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Place {
    /// Object origin position at the place in m, base frame.
    pub position: [f64; 3],
    /// Object yaw at the place in rad.
    pub yaw: f64,
}

/// Grasp geometry of one object the detector knows (config `[objects]`, by phrase), as its
/// model gives it: the closing test narrows to what the jaws capture on it.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectGrip {
    /// Width in m of the part the jaws close on (below `task.gripper_open_width_m`).
    pub grasp_width_m: f64,
    /// Half-length in m of that part across the jaws (a handle): the TCP may sit this much
    /// farther off across the jaws and still close on it. 0 for compact objects.
    #[serde(default)]
    pub handle_half_length_m: f64,
}

impl ObjectGrip {
    /// Checks the figures against the gripper's opening `open_width_m` (m); the error names
    /// the object.
    pub fn validate(&self, name: &str, open_width_m: f64) -> Result<(), String> {
        if !(self.grasp_width_m.is_finite()
            && self.grasp_width_m > 0.0
            && self.grasp_width_m < open_width_m)
        {
            return Err(format!(
                "objects.\"{name}\".grasp_width_m must be in (0, task.gripper_open_width_m = \
                 {open_width_m}) m (got {})",
                self.grasp_width_m
            ));
        }
        if !(self.handle_half_length_m.is_finite() && self.handle_half_length_m >= 0.0) {
            return Err(format!(
                "objects.\"{name}\".handle_half_length_m must be >= 0 m (got {})",
                self.handle_half_length_m
            ));
        }
        Ok(())
    }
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
    /// `grasp_close_lead_s` ahead, at which the gripper closes on a moving object
    /// (`grasp_close_now_factor` times this now); across the jaws at most
    /// `grasp_close_margin_m` inside a listed object's capture.
    #[serde(default = "default_close_tol_m")]
    pub grasp_close_tol_m: f64,
    /// Largest TCP speed in m/s relative to the object at which the gripper closes on a moving
    /// object (below the gripper's limit, which applies at contact).
    #[serde(default = "default_close_speed_mps")]
    pub grasp_close_speed_mps: f64,
    /// Tolerance in m along the jaws' closing axis (the TCP's y axis), where a parallel gripper
    /// centres the object as it closes and so captures more than across the jaws: with it, the
    /// closing test is `grasp_close_tol_m` across the jaws and vertically and this along them
    /// (`grasp_close_now_factor` times each now) instead of `grasp_close_tol_m` on the
    /// distance; at most `grasp_close_margin_m` inside half a listed object's free opening.
    /// 0 = the distance test.
    #[serde(default = "default_close_along_tol_m")]
    pub grasp_close_along_tol_m: f64,
    /// Factor on the closing tolerances for the TCP's error now (the predicted error at contact
    /// takes them as they are): 1 asks the TCP to be inside the capture region now and at
    /// contact, and so (relative motion over the lead being nearly straight, the region
    /// convex) all the way in between; above 1 lets a TCP still closing in decide.
    #[serde(default = "default_close_now_factor")]
    pub grasp_close_now_factor: f64,
    /// Half the finger pads' width in m: an object this far off-centre across the jaws is
    /// still held (plus its handle, [`ObjectGrip`]). With the object's grasp width, this bounds
    /// the closing tolerances of a listed object (`grasp_close_margin_m` inside its capture).
    #[serde(default = "default_pad_half_width_m")]
    pub gripper_pad_half_width_m: f64,
    /// Closing speed of the jaws in m/s (stroke over closing time): for a listed object the
    /// closing decision looks ahead by the time the jaws take from the open width to its grasp
    /// width, instead of `grasp_close_lead_s`. 0 = `grasp_close_lead_s` for every object.
    #[serde(default)]
    pub gripper_close_speed_mps: f64,
    /// Margin in m kept inside a listed object's capture region by the closing tolerances:
    /// the error of the object estimate at contact (the vision's error on a moving object is
    /// ~6 mm per axis, correlated over ~0.1 s, so the filter cannot average it away).
    #[serde(default = "default_close_margin_m")]
    pub grasp_close_margin_m: f64,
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
    /// the default: on the rig the meeting point was re-chosen nearly every frame).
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
fn default_pad_half_width_m() -> f64 {
    0.015
}
fn default_close_margin_m() -> f64 {
    0.006
}
fn default_close_now_factor() -> f64 {
    1.5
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
    // integral winds up to its limit and throws the aim ahead (offline trials).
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

/// A `[task]` value out of range; the text names the key (`task.<field>`).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TaskConfigError {
    /// Negative or not finite.
    #[error("task.{key} must be finite and >= 0 (got {value})")]
    Negative {
        /// Field name.
        key: &'static str,
        /// Its value.
        value: f64,
    },
    /// Not positive or not finite.
    #[error("task.{key} must be finite and > 0 (got {value})")]
    NotPositive {
        /// Field name.
        key: &'static str,
        /// Its value.
        value: f64,
    },
    /// Not finite.
    #[error("task.{key} must be finite (got {value})")]
    NotFinite {
        /// Field name.
        key: &'static str,
        /// Its value.
        value: f64,
    },
    /// `moving_target_accel_band_mps2` is not `[low, high]` with `0 <= low < high`.
    #[error(
        "task.moving_target_accel_band_mps2 must be [low, high] with 0 <= low < high (got [{low}, {high}])"
    )]
    AccelBand {
        /// Lower end in m/s².
        low: f64,
        /// Upper end in m/s².
        high: f64,
    },
    /// `moving_target_min_horizon_s` is outside `[0, moving_target_horizon_s]`.
    #[error("task.moving_target_min_horizon_s must be in [0, moving_target_horizon_s = {max}] (got {value})")]
    MinHorizon {
        /// `moving_target_horizon_s`.
        max: f64,
        /// `moving_target_min_horizon_s`.
        value: f64,
    },
    /// `max_grasp_attempts` is 0.
    #[error("task.max_grasp_attempts must be >= 1 (got 0)")]
    NoGraspAttempts,
}

impl TaskConfig {
    /// Checks every value; the error names the key (`task.<field>`).
    pub fn validate(&self) -> Result<(), TaskConfigError> {
        let non_negative = [
            ("pre_grasp_height_m", self.pre_grasp_height_m),
            ("pre_place_height_m", self.pre_place_height_m),
            ("retreat_height_m", self.retreat_height_m),
            ("grasp_close_lead_s", self.grasp_close_lead_s),
            ("grasp_close_margin_m", self.grasp_close_margin_m),
            ("gripper_close_speed_mps", self.gripper_close_speed_mps),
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
            ("grasp_close_now_factor", self.grasp_close_now_factor),
            ("gripper_pad_half_width_m", self.gripper_pad_half_width_m),
            ("descend_tol_m", self.descend_tol_m),
            ("intercept_tol_m", self.intercept_tol_m),
            ("intercept_close_speed_mps", self.intercept_close_speed_mps),
        ];
        if !(self.grasp_close_along_tol_m.is_finite() && self.grasp_close_along_tol_m >= 0.0) {
            return Err(TaskConfigError::Negative {
                key: "grasp_close_along_tol_m",
                value: self.grasp_close_along_tol_m,
            });
        }
        let [a_lo, a_hi] = self.moving_target_accel_band_mps2;
        if !(a_lo.is_finite() && a_hi.is_finite() && 0.0 <= a_lo && a_lo < a_hi) {
            return Err(TaskConfigError::AccelBand {
                low: a_lo,
                high: a_hi,
            });
        }
        if !(self.moving_target_min_horizon_s.is_finite()
            && self.moving_target_min_horizon_s >= 0.0
            && self.moving_target_min_horizon_s <= self.moving_target_horizon_s)
        {
            return Err(TaskConfigError::MinHorizon {
                max: self.moving_target_horizon_s,
                value: self.moving_target_min_horizon_s,
            });
        }
        if self.max_grasp_attempts == 0 {
            return Err(TaskConfigError::NoGraspAttempts);
        }
        for (k, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(TaskConfigError::Negative { key: k, value: v });
            }
        }
        for (k, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(TaskConfigError::NotPositive { key: k, value: v });
            }
        }
        for (k, v) in [
            ("grasp_height_m", self.grasp_height_m),
            ("grasp_yaw_offset_rad", self.grasp_yaw_offset_rad),
        ] {
            if !v.is_finite() {
                return Err(TaskConfigError::NotFinite { key: k, value: v });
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
            grasp_close_now_factor: default_close_now_factor(),
            gripper_pad_half_width_m: default_pad_half_width_m(),
            grasp_close_margin_m: default_close_margin_m(),
            gripper_close_speed_mps: 0.0,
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
