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
//!
//! Layout: this module holds the task's types; `config` its parameters ([`TaskConfig`]),
//! `machine` the state machine ([`Task::step`] one phase per state), `aim` the grasp and place
//! solutions and re-targeting, `predict` where a moving object will be and the moving-target
//! tables.

mod aim;
mod config;
mod machine;
mod predict;

pub use config::{ObjectGrip, Place, TaskConfig, TaskConfigError};

use crate::filter::{MonoNs, PoseEstimate};
use crate::mpc::MOTION_POINTS;
use lbrgrasp_shared::model::JointVector;
use lbrgrasp_shared::msg::{FailureCode, TaskStateCode};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::f64::consts::PI;

/// Robot kinematics as the task needs it.
pub trait Kinematics {
    /// Why a pose has no solution (its text goes into [`FailReason::Unreachable`]).
    type Error: std::error::Error;
    /// Joint solution (rad) for a TCP pose (base frame, m) nearest to `q_near` (rad).
    fn ik(
        &mut self,
        tcp_pose: &Isometry3<f64>,
        q_near: &JointVector,
    ) -> Result<JointVector, Self::Error>;
    /// Joint solution (rad) for a TCP pose that continues `q_prev` (rad) along a path: the same
    /// IK branch and arm angle (fast), for poses close to `q_prev`'s. Default: [`Kinematics::ik`]
    /// near `q_prev`.
    fn ik_along(
        &mut self,
        tcp_pose: &Isometry3<f64>,
        q_prev: &JointVector,
    ) -> Result<JointVector, Self::Error> {
        self.ik(tcp_pose, q_prev)
    }
    /// TCP pose (base frame, m) of a configuration (rad).
    fn fk(&mut self, q: &JointVector) -> Isometry3<f64>;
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

/// No solution for a pose the task needs: which pose (`pre-grasp`, `grasp`, `pre-place`,
/// `place`), where (TCP position in m, base frame) and the kinematics' reason.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{what} {at:.3?}: {why}")]
pub struct Unreachable {
    /// Which pose.
    pub what: &'static str,
    /// TCP position in m (base frame).
    pub at: [f64; 3],
    /// The kinematics' reason.
    pub why: String,
}

impl Unreachable {
    fn new(what: &'static str, at: &Vector3<f64>, why: &impl std::fmt::Display) -> Self {
        Self {
            what,
            at: [at.x, at.y, at.z],
            why: why.to_string(),
        }
    }
}

/// A task command refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TaskError {
    /// The object is held (Grasp, Transport, Release, Retreat): a new task would drop it.
    #[error("busy: {state:?} with \"{object}\"; say \"stop\" first")]
    Busy {
        /// The current state.
        state: TaskStateCode,
        /// The current object phrase.
        object: String,
    },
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

impl<'a> TaskInput<'a> {
    /// A step on a fresh sighting of `object` while the arm follows its plan: the next plan
    /// starts from `q`, the controller's reference is at `q` with velocity `qd`, no goal reached,
    /// no gripper feedback.
    pub fn fresh_sighting(
        now: MonoNs,
        object: &'a PoseEstimate,
        q: JointVector,
        qd: JointVector,
    ) -> Self {
        TaskInput {
            now,
            object: Some(object),
            fresh: true,
            q,
            at_goal: false,
            q_ref: q,
            qd_ref: qd,
            gripper: None,
        }
    }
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
    /// Lowest TCP height in m a grasp target may have ([`Task::set_tcp_floor`]).
    tcp_floor_z_m: f64,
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
    /// Grasp geometry of the objects known by phrase ([`Task::set_objects`]), and that of the
    /// current task's object, if listed.
    objects: std::collections::BTreeMap<String, ObjectGrip>,
    grip: Option<ObjectGrip>,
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
