//! MP-TrajOpt (Beck et al., RA-L 2024, "wMPC"): receding-horizon trajectory optimisation with a
//! split horizon at a waypoint, solved with Clarabel every `h`.
//!
//! Follows `docs/mp-trajopt.md` §1: triple-integrator FOH model (§1.1), the OCP of §1.2 with the
//! smooth-L1 costs `l1`, `l2` (γ = 0.1) as exact second-order cones, weights
//! `w1 = σ / max(‖q_w − q_init‖, d_min)`, `w2 = σ / max(‖q_g − q_w‖, d_min)`, the initial
//! condition from the previous plan (`x_{0|n} = x_{1|n−1}`, `u_{0|n} = u_{1|n−1}`), terminal
//! equilibrium, box limits (also on the jerk, [`Params::jerk_max`]) that hold over every whole
//! interval, not only at the samples (below), tolerance boxes `Q_w`, `Q_g` imposed once the reachability check of
//! §1.3 (Algorithm 2, on the shifted previous plan) says the point is reachable, after which the
//! waypoint index and N shrink by one per step; N ← max(N, 5) the first time the goal is
//! reachable; goal promotion when the waypoint is passed. Symbols: `n` (N), `k_w` (= N_s − 1, the
//! waypoint index), `w1`, `w2`, `sigma`, `gamma`, `epsilon`.
//!
//! Per-joint separation (mp-trajopt.md §6): without the table and collision rows every cost and
//! constraint is per joint, so the step is solved as seven one-joint SOCPs — the same optimum as
//! the coupled SOCP at a fraction of the cost — on the calling thread plus
//! [`Params::threads`] − 1 persistent worker threads (module `pool`: no spawn per step, joints
//! claimed longest-first). Each one-joint problem is solved by a banded interior-point solver
//! written for its stage structure (module `ipm`, [`JointSolver::Banded`]), with Clarabel as
//! the reference and the fallback for a joint it does not report solved
//! ([`StepReport::fallbacks`]). A joint at rest on all its targets is not solved: its optimum is the
//! rest trajectory, exactly (see `rest_is_optimal`).
//! The table plane (TCP height `z(q) ≥ z_min`) and collision avoidance ([`Collision`], the
//! paper's `w3·l_col`) couple the joints. Both are linearised around the shifted previous plan,
//! one row per sample and term, `∇d(q̄_k)ᵀ(q_k − q̄_k) + d(q̄_k) + ς ≥ c` with a slack `ς ≥ 0` of
//! large cost (an exact penalty: the row holds whenever it can, and a linearisation that cannot
//! be met does not make the solve infeasible). Collision pairs are robot bodies — spheres on the
//! DH frames along the links, the wrist, the flange, the gripper housing, the fingers and, if
//! configured, a held object — against obstacles: half-spaces (the table top), boxes and capsules
//! (`lbrgrasp_shared::collision`: signed distances and their gradients through the position
//! Jacobian of the sphere's centre). Per sample only the closest pairs within
//! [`Collision::activation_margin_m`] of their target get a row, up to
//! [`Collision::rows_per_sample`]; the coupled SOCP has that many rows per sample whether in use
//! or not (unused ones are zero), so its structure is fixed and its solver is built once.
//! Coupling is switched on only where it can matter: when the linearisation trajectory comes
//! within the activation margin of the plane or of a pair's target, or when the decoupled
//! solution would cross either; then the coupled SOCP (all joints and the rows) is solved, and
//! re-linearised around its own solution (at most [`Collision::relinearisations`] more solves)
//! while a sample is still inside the clearance. Far from everything the per-joint solution is
//! exact for the full problem because no row is active there. The rows at the samples ask for the
//! clearance plus [`Collision::solve_margin_m`], for what a body does between samples.
//!
//! Time budget of the coupled case: one coupled solve is one KKT system over all joints (12–14
//! ms under load with the table row; the collision rows add `rows_per_sample` rows and slacks per
//! sample to some 2 600 limit rows, a few per cent), re-linearisation multiplies that by at most
//! `1 + relinearisations` (3 with the defaults), and only in the steps where a linearised
//! solution is still inside the clearance — inside the 100 ms period, and a step that overruns
//! is late like any other (the daemon re-bases). Measured: `benches/mpc.rs`, `mid_collision`.
//!
//! Solvers are built once per structure (one per horizon length N, per joint, plus the coupled
//! one) in [`Planner::new`] with presolve off, and every step only updates `q`, `b` (and `A`'s
//! values for the table rows) in place (mp-trajopt.md §2.3); the per-joint right-hand sides are
//! written into buffers kept from step to step. Clarabel's iterative refinement is off (half the
//! solve time here, see [`SolverSettings::refine_max_iter`]). The returned samples are
//! re-integrated from the solver's jerks with the exact FOH model, after a minimum-norm jerk
//! correction of solver-residual size that restores the terminal rest and puts any sample that
//! left its position box (tolerance box or joint limit) by solver residual back on the bound, so
//! the samples satisfy the discrete model to rounding, end exactly at rest and meet the boxes.
//!
//! Limits in continuous time: between samples the FOH trajectory is a quartic in position per
//! joint and interval, so bounds at the samples (and the midpoints) let it pass a bound in
//! between, by up to `A h²/8` in position for a reversal. Every interval's position, velocity and
//! acceleration are bounded through the Bernstein control points of their polynomial pieces
//! (linear in the variables; the convex hull contains the piece, so the bound is sufficient, and
//! conservative by a second-order term), jerk at the samples (exact: it is linear). Module
//! `problem` has the rows and the argument; [`LimitFormulation::Samples`] keeps the former rows
//! for comparison.
//!
//! Before a plan replaces the current one it is checked (module `check`): the controller's own
//! segment check on the controller's limits ([`Params::segment_limits`]; exact extrema of every
//! piece), with collision avoidance every pair's exact signed distance every h/8 against
//! `clearance − check_margin`, and, with a table, the exact TCP height every h/8. A plan that fails is
//! [`MpcError::Check`] and is not used; the previous plan stays, as for a failed solve.
//!
//! Guarantees: [`Planner::step`] never panics on its inputs; a failed or infeasible solve is
//! reported as [`MpcError::Solve`] with its [`Outcome`], a plan refused by the check as
//! [`MpcError::Check`], a worker thread that misses the hand-off deadline
//! ([`Params::handoff_timeout_s`]) as [`MpcError::WorkerTimeout`]; in every case the previous
//! plan (which ends at rest) is kept.
//!
//! Layout: `params` ([`Params`], [`Table`], [`Collision`]), `collision` (the linearised rows, the
//! coupling tests and the collision check), `outcome` (what a step returns), `target` (moving
//! targets), `planner` ([`Planner`]'s interface and one step), `solve` (the per-step split, the
//! per-joint and coupled solves and the re-integration), `correct` (the plan correction),
//! `check` (the check before publishing), `problem` (the SOCP rows and Clarabel), `ipm` (the
//! banded interior-point solver of the one-joint problem), `pool` (the solver threads),
//! `preview`, `profile`.

mod check;
mod collision;
mod correct;
mod ipm;
mod outcome;
mod params;
mod planner;
mod pool;
mod preview;
mod problem;
pub mod profile;
mod solve;
mod target;

pub use lbrgrasp_shared::collision::{
    iiwa14_bodies, Body, Obstacle, Shape, MAX_BODIES, MAX_OBSTACLES,
};
pub use outcome::{CheckFailure, MpcError, Outcome, Plan, StepReport};
pub use params::{Collision, JointSolver, Params, Table, MAX_PAIR_ROWS, MAX_RELINEARISATIONS};
pub use preview::Preview;
pub use problem::{LimitFormulation, SetupError, SolverSettings};
pub use target::{TargetMotion, MOTION_POINTS};

use correct::correct_plan;
use solve::{dummy_joint, dummy_table, plan_cost, rest_sample};

use crate::ik;
use clarabel::solver::SolverStatus;
use ipm::{BandedSolver, BANDED_MIN_HORIZON};
use lbrgrasp_shared::model::{JointVector, Model, DOF};
use lbrgrasp_shared::traj::{
    Sample, Segment, SegmentError, SegmentLimits, JERK_MAX, SEGMENT_CAPACITY,
};
use nalgebra::Vector3;
use pool::JointPool;
use problem::{assemble, joint_values, JointData, Structure, StructuredSolver, TableData, FUNNEL};
use std::time::Instant;

/// Slack in rad on the goal box when deciding that the motion is complete: the box holds to the
/// solver's tolerance, and the re-integration moves the end by solver-residual size (~1e-8).
const AT_GOAL_SLACK: f64 = 1e-6;

/// Reachability bookkeeping of the current targets (mp-trajopt.md §1.3).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Horizon {
    waypoint: Option<JointVector>,
    goal: JointVector,
    w1: f64,
    w2: f64,
    /// Waypoint index in the coordinates of the current plan, once reachable.
    k_w: Option<usize>,
    /// Goal index (= N − 1) in the coordinates of the current plan, once reachable.
    k_g: Option<usize>,
    /// The targets move (see [`TargetMotion`]); `None` = static targets.
    motion: Option<TargetMotion>,
}

/// Per-step decision of the horizon and the boxes, in the coordinates of the new plan.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Split {
    /// Controller time in ns of the plan's sample 0.
    t0_ns: u64,
    n: usize,
    k_w: Option<usize>,
    goal_box: bool,
    fresh_w: bool,
    fresh_g: bool,
}

/// The MP-TrajOpt planner: solvers built once, the current plan, the targets.
pub struct Planner {
    params: Params,
    h_ns: u64,
    /// The one-joint solvers of every horizon and the worker thread that shares their work.
    joints: JointPool,
    /// `coupled[n − 2]`: the coupled (table) solver of horizon n.
    coupled: Vec<StructuredSolver>,
    plan: Plan,
    next_t0_ns: u64,
    next_id: u64,
    horizon: Option<Horizon>,
    /// The controller's limits, for the check before publishing ([`Params::segment_limits`]).
    check_limits: SegmentLimits,
    /// The last plan the check before publishing refused (diagnostics).
    refused: Option<Box<Segment>>,
    /// Joints of the current step that the banded solver left to Clarabel.
    fallbacks: u32,
}

/// Per-joint rows `(q, q̇, q̈, u)` of a solution, its worst outcome and its iterations.
type Solved = (Vec<Vec<[f64; 4]>>, Outcome, u32);

/// A step's solution: [`Solved`] and whether the coupled (table) problem was solved.
type Solution = (Vec<Vec<[f64; 4]>>, Outcome, u32, bool);

/// Everything a [`Planner`] carries between steps except the solvers: the current plan, the
/// clock, the id counter and the reachability bookkeeping. Restoring it replays a step exactly
/// (benches, what-if previews).
#[derive(Clone, Debug, PartialEq)]
pub struct PlannerState {
    plan: Plan,
    next_t0_ns: u64,
    next_id: u64,
    horizon: Option<Horizon>,
}

#[cfg(test)]
mod tests;
