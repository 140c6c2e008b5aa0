//! What a step returns: the solver outcome, the planner's errors, the plan and the step report.

use super::*;

/// Outcome of one Clarabel solve (exhaustive image of `clarabel::solver::SolverStatus`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// Solved to the requested accuracy.
    Solved,
    /// Solved to the reduced accuracy.
    AlmostSolved,
    /// Iteration cap hit.
    MaxIterations,
    /// Time cap hit.
    MaxTime,
    /// Certificate of primal infeasibility.
    PrimalInfeasible,
    /// Primal infeasible to reduced accuracy.
    AlmostPrimalInfeasible,
    /// Certificate of dual infeasibility (unbounded).
    DualInfeasible,
    /// Dual infeasible to reduced accuracy.
    AlmostDualInfeasible,
    /// Numerical breakdown.
    NumericalError,
    /// Stalled.
    InsufficientProgress,
    /// Stopped by a callback.
    CallbackTerminated,
    /// Not solved (should not be seen after `solve`).
    Unsolved,
}

impl Outcome {
    pub(super) fn of(s: SolverStatus) -> Outcome {
        match s {
            SolverStatus::Solved => Outcome::Solved,
            SolverStatus::AlmostSolved => Outcome::AlmostSolved,
            SolverStatus::MaxIterations => Outcome::MaxIterations,
            SolverStatus::MaxTime => Outcome::MaxTime,
            SolverStatus::PrimalInfeasible => Outcome::PrimalInfeasible,
            SolverStatus::AlmostPrimalInfeasible => Outcome::AlmostPrimalInfeasible,
            SolverStatus::DualInfeasible => Outcome::DualInfeasible,
            SolverStatus::AlmostDualInfeasible => Outcome::AlmostDualInfeasible,
            SolverStatus::NumericalError => Outcome::NumericalError,
            SolverStatus::InsufficientProgress => Outcome::InsufficientProgress,
            SolverStatus::CallbackTerminated => Outcome::CallbackTerminated,
            SolverStatus::Unsolved => Outcome::Unsolved,
        }
    }

    /// Whether the solution may be used as a plan.
    pub fn is_usable(self) -> bool {
        matches!(self, Outcome::Solved | Outcome::AlmostSolved)
    }

    /// Severity for combining per-joint outcomes (higher is worse).
    pub(super) fn rank(self) -> u8 {
        match self {
            Outcome::Solved => 0,
            Outcome::AlmostSolved => 1,
            _ => 2,
        }
    }
}

/// Errors of the planner.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MpcError {
    /// A parameter is invalid.
    #[error("invalid parameter: {0}")]
    Params(&'static str),
    /// Clarabel refused the problem at set-up or an update.
    #[error("solver set-up failed: {0}")]
    Setup(SetupError),
    /// `step` before `set_targets`.
    #[error("no targets set")]
    NoTargets,
    /// An input is NaN or infinite.
    #[error("non-finite input")]
    NonFinite,
    /// A configuration is outside the joint limits (less the margin); 0-based joint index.
    #[error("configuration outside the joint limits at joint A{}", .0 + 1)]
    OutsideLimits(usize),
    /// The solve failed; the previous plan is kept. `joint` is the failing joint of the
    /// per-joint form (None for the coupled form).
    #[error("solve failed ({outcome:?}, joint {joint:?}); previous plan kept")]
    Solve {
        /// Worst solver outcome.
        outcome: Outcome,
        /// Failing joint (0-based) in the per-joint form.
        joint: Option<usize>,
    },
    /// The plan could not be written as a segment.
    #[error("segment: {0}")]
    Segment(SegmentError),
    /// The new plan failed the check before publishing; the previous plan is kept (it ends at
    /// rest, so the arm stops at its end unless a later step succeeds). The refused plan is
    /// [`Planner::refused_plan`].
    #[error("plan refused before publishing ({0}); previous plan kept")]
    Check(CheckFailure),
    /// The worker thread did not report a joint (0-based) within the hand-off timeout; the
    /// previous plan is kept.
    #[error("solver thread missed the hand-off deadline (joint A{}); previous plan kept", .0 + 1)]
    WorkerTimeout(usize),
}

/// Why a plan failed the check before publishing ([`MpcError::Check`]).
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum CheckFailure {
    /// The controller's own check of the segment (the same function, on the controller's
    /// limits) refuses it: a limit left somewhere in an interval, the FOH model, the rest.
    #[error("controller check: {0}")]
    Limits(SegmentError),
    /// The TCP point comes below the table plane less the check margin.
    #[error("TCP {z_m:.4} m below the table floor {floor_m:.4} m at {t_s:.3} s into the plan")]
    Table {
        /// Time into the plan in s.
        t_s: f64,
        /// TCP height there in m.
        z_m: f64,
        /// `z_min − check_margin` in m.
        floor_m: f64,
    },
    /// A robot body comes closer to an obstacle than the clearance less the check margin.
    #[error(
        "body {body} at {distance_m:.4} m from obstacle {obstacle}, below {floor_m:.4} m, at \
         {t_s:.3} s into the plan"
    )]
    Collision {
        /// Time into the plan in s.
        t_s: f64,
        /// The pair's signed distance there in m.
        distance_m: f64,
        /// `clearance − check_margin` in m.
        floor_m: f64,
        /// Index of the body in [`Collision::bodies`].
        body: usize,
        /// Index of the obstacle in [`Collision::obstacles`].
        obstacle: usize,
    },
}

/// One MPC solution: the segment (samples k = 0..N−1 at `t0 + k h`) and its split.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// The trajectory as the controller takes it (id, t0 in ns of the controller clock, h, samples).
    pub segment: Segment,
    /// Index at which the waypoint box `Q_w` was imposed (N_s − 1), if any.
    pub waypoint_index: Option<usize>,
    /// Whether the goal box `Q_g` was imposed at the last sample.
    pub goal_box: bool,
}

impl Plan {
    /// The plan as a segment with another id and start time (ns of the controller clock).
    pub fn to_segment(&self, id: u64, t0_ns: u64) -> Segment {
        Segment {
            id,
            t0_ns,
            ..self.segment
        }
    }

    /// Samples k = 0..N−1.
    pub fn samples(&self) -> &[Sample] {
        self.segment.used()
    }
}

/// What one step did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepReport {
    /// Worst solver outcome of the step.
    pub outcome: Outcome,
    /// Wall time of the solves (incl. data updates) in s.
    pub solve_time_s: f64,
    /// Interior-point iterations (maximum over the joints).
    pub iterations: u32,
    /// Joints the banded solver did not report solved and Clarabel solved instead
    /// ([`JointSolver::Banded`]; 0 with Clarabel selected or in the coupled form).
    pub fallbacks: u32,
    /// Horizon N of the new plan.
    pub n: usize,
    /// Waypoint index of the new plan (N_s − 1), if the waypoint box is imposed.
    pub waypoint_index: Option<usize>,
    /// Whether the goal box is imposed.
    pub goal_box: bool,
    /// Whether the coupled form (table plane, collision pairs) was solved.
    pub coupled: bool,
    /// Whether newly imposed tolerance boxes made the solve fail and it was repeated without them.
    pub retried: bool,
    /// Whether the waypoint was passed and the goal promoted in this step.
    pub promoted: bool,
    /// Whether the new plan starts at rest inside the goal box (the motion is complete).
    pub at_goal: bool,
    /// The paper's cost of the new (re-integrated) plan, `Σ_j Σ_{k≥1} w_k l(q_k) + Σ ‖u_k‖²`
    /// with the smooth-L1 `l` (table slack not included); unit-free (weights in 1/rad, jerk cost
    /// in rad²/s⁶).
    pub cost: f64,
}
