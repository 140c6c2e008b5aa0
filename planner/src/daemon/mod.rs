//! The planner daemon: command text → phrase → `vision/query`; `vision/object_pose` →
//! [`PoseFilter`](crate::filter::PoseFilter) → [`Task`](crate::task::Task) → IK → trajectory
//! optimiser → `controller/segment`, with replies and state on `planner/status`
//! and gripper actions on `gripper/command`; the driver's `gripper/state` on the latest command
//! (closed on nothing → the task re-opens and approaches again) when a driver publishes it.
//!
//! Timing (all on the controller's clock, [`RobotTime`], mapped from host time with the latest
//! `controller/state` pair `(t, monotonic)`):
//! - the chain: plan n+1 starts at `t0_{n+1} = t0_n + h` from plan n's sample there (the
//!   optimiser does that from its current plan);
//! - *advance*: as soon as the pending segment has become active (controller time ≥ its t0),
//!   the next one is planned and published, so it is out nearly a whole period before its t0;
//! - *re-solve*: while a segment is still pending and more than `publish_lead_s` ahead, a new
//!   motion goal (re-target after the object moved) is planned again for the same t0 from the
//!   same base (optimiser snapshot/restore) and replaces it — this is what makes pose → segment
//!   latency a solve time, not a period;
//! - *re-base*: if the next t0 is already closer than `publish_lead_s` (the daemon was late),
//!   the start moves forward on the active segment's sample grid to the first sample at least
//!   `publish_lead_s` ahead; the splice there is exact because the optimiser starts from the
//!   active plan's own sample.
//!
//! [`Core`] is the whole logic without IPC (unit-testable with fakes); [`run`] wires it to
//! iceoryx2 through [`crate::ipc`] on the host clock; [`run_lockstep`] does the same in the test
//! rig's simulated clock (`lbr-planner run --lockstep`, never on a real robot).
//!
//! Layout: `config` (the whole `config/planner.toml`, built in as [`EMBEDDED_TOML`]), `core` (the
//! logic: its inputs in `core::inputs`, the planning cycle in `core::schedule`), `ports` (the
//! iceoryx2 ports and [`run`]), `lockstep` ([`run_lockstep`]), `adapters` (the analytic IK as [`crate::task::Kinematics`] and
//! MP-TrajOpt as [`Optimizer`]).

mod adapters;
mod collision_config;
mod config;
mod core;
mod lockstep;
mod ports;

pub use self::core::{Core, Counters, Outbox};
pub use adapters::{AnalyticIk, AnalyticIkError, MpcOptimizer};
pub use config::{
    CollisionConfig, ConfigError, DaemonConfig, LockstepConfig, LockstepConfigError, MpcConfig,
    ObstacleConfig, ObstacleConfigError, ObstacleKind, PlannerConfig, TcpConfig, EMBEDDED_TOML,
};
pub use lockstep::{run_lockstep, LockstepRunError};
pub use ports::{run, Ports};

use lbrgrasp_shared::model::JointVector;
use lbrgrasp_shared::traj::Segment;

/// Controller trajectory time in ns (robot clock): the workspace's one robot-time type.
pub use lbrgrasp_shared::time::RobotTime;

/// What one optimiser step produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOut {
    /// The plan as a segment (id and t0 are set by the daemon / optimiser).
    pub segment: Segment,
    /// Wall time of the solve in s.
    pub solve_time_s: f64,
    /// Horizon N.
    pub n: usize,
    /// Split N_s (waypoint index + 1), if the waypoint box is imposed.
    pub n_s: Option<usize>,
}

/// The trajectory optimiser as the daemon drives it (MP-TrajOpt in production, fakes in tests).
pub trait Optimizer {
    /// Opaque saved state (plan, clock, horizon bookkeeping).
    type Snapshot;
    /// Why a reset, a target, a re-base or a step was refused (its text goes into
    /// `FailReason::PlannerError` / `FailReason::Unreachable`).
    type Error: std::error::Error;
    /// Sample spacing h in ns.
    fn h_ns(&self) -> u64;
    /// How far a step advances the next start in ns (the replanning period; h by default).
    fn replan_ns(&self) -> u64 {
        self.h_ns()
    }
    /// At rest at `q` (rad); the first plan starts at `t0` (controller clock).
    fn reset(&mut self, q: &JointVector, t0: RobotTime) -> Result<(), Self::Error>;
    /// New waypoint/goal (rad); resets N_s and N. `motion`: how they move on (a moving object).
    fn set_targets(
        &mut self,
        waypoint: Option<&JointVector>,
        goal: &JointVector,
        motion: Option<&crate::mpc::TargetMotion>,
    ) -> Result<(), Self::Error>;
    /// Controller time at which the next plan starts.
    fn next_t0(&self) -> RobotTime;
    /// Moves the next start forward to `t0` (the daemon passes a whole number of h after the
    /// next start, which every optimiser accepts).
    /// `Err` if the optimiser cannot re-base.
    fn rebase(&mut self, t0: RobotTime) -> Result<(), Self::Error>;
    /// Saves the state; `None` if the optimiser cannot rewind (then no same-t0 re-solve).
    fn snapshot(&self) -> Option<Self::Snapshot>;
    /// Restores a saved state.
    fn restore(&mut self, s: &Self::Snapshot);
    /// Plans from the current plan at `next_t0`, advances `next_t0` by the replanning period.
    fn step(&mut self) -> Result<StepOut, Self::Error>;
    /// The joint position (rad) the next plan starts from.
    fn next_q(&self) -> JointVector;
    /// Controller time at which the current plan ends (at rest from then on).
    fn plan_end(&self) -> RobotTime;
}
