//! MP-TrajOpt (Beck et al., RA-L 2024, "wMPC"): receding-horizon trajectory optimisation with a
//! split horizon at a waypoint, solved with Clarabel every `h`.
//!
//! Follows `docs/mp-trajopt.md` §1: triple-integrator FOH model (§1.1), the OCP of §1.2 with the
//! smooth-L1 costs `l1`, `l2` (γ = 0.1) as exact second-order cones, weights
//! `w1 = σ / max(‖q_w − q_init‖, d_min)`, `w2 = σ / max(‖q_g − q_w‖, d_min)`, the initial
//! condition from the previous plan (`x_{0|n} = x_{1|n−1}`, `u_{0|n} = u_{1|n−1}`), terminal
//! equilibrium, box limits, tolerance boxes `Q_w`, `Q_g` imposed once the reachability check of
//! §1.3 (Algorithm 2, on the shifted previous plan) says the point is reachable, after which the
//! waypoint index and N shrink by one per step; N ← max(N, 5) the first time the goal is
//! reachable; goal promotion when the waypoint is passed. Symbols: `n` (N), `k_w` (= N_s − 1, the
//! waypoint index), `w1`, `w2`, `sigma`, `gamma`, `epsilon`.
//!
//! Per-joint separation (mp-trajopt.md §6): without the table constraint every cost and
//! constraint is per joint, so the step is solved as seven one-joint SOCPs — the same optimum as
//! the coupled SOCP at a fraction of the cost — on the calling thread plus, with
//! [`Params::threads`] > 1, one persistent worker thread (module `pool`: no spawn per step, joints
//! claimed longest-first). A joint at rest on all its targets is not solved: its optimum is the
//! rest trajectory, exactly (see `rest_is_optimal`).
//! The table plane (TCP height `z(q) ≥ z_min`, linearised around the shifted previous plan with a
//! penalised slack) couples the joints. It is switched on only where it can matter: when the
//! linearisation trajectory comes within `activation_margin` of the plane, or when the decoupled
//! solution would cross it; then the coupled SOCP (all joints and the table rows) is solved. Far
//! from the table the per-joint solution is exact for the full problem because the constraint is
//! inactive there.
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
//! Guarantees: [`Planner::step`] never panics on its inputs; a failed or infeasible solve is
//! reported as [`MpcError::Solve`] with its [`Outcome`] and the previous plan (which ends at rest)
//! is kept.

mod pool;
mod problem;
pub mod profile;

pub use problem::SolverSettings;

use crate::ik;
use clarabel::solver::SolverStatus;
use lbrgrasp_shared::model::{JointVector, Model, DOF};
use lbrgrasp_shared::traj::{Sample, Segment, SegmentError, SEGMENT_CAPACITY};
use nalgebra::Vector3;
use pool::JointPool;
use problem::{assemble, joint_values, JointData, Structure, StructuredSolver, TableData};
use std::time::Instant;

/// Slack in rad on the goal box when deciding that the motion is complete: the box holds to the
/// solver's tolerance, and the re-integration moves the end by solver-residual size (~1e-8).
const AT_GOAL_SLACK: f64 = 1e-6;

/// The table plane as an obstacle: the TCP point must stay at least `z_min` above the base plane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Table {
    /// Minimum height in m (base frame) of the TCP point (table top plus clearance).
    pub z_min: f64,
    /// TCP point in the flange frame, m.
    pub tcp_offset: Vector3<f64>,
    /// The coupled problem is used when the linearisation trajectory comes within this distance
    /// (m) of `z_min`.
    pub activation_margin: f64,
    /// Penalty on the slack, per m (exact-penalty weight, large).
    pub slack_weight: f64,
}

/// Parameters of the planner (mp-trajopt.md §1.4 defaults). Validated by [`Planner::new`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// Sampling time h in s (rounded to whole ns).
    pub h_s: f64,
    /// Maximum horizon N_max in samples (2..=SEGMENT_CAPACITY).
    pub n_max: usize,
    /// Aggressiveness σ of the weights.
    pub sigma: f64,
    /// Distance floor d_min of the weights in rad.
    pub d_min: f64,
    /// Smoothing γ of the smooth-L1 cost in rad.
    pub gamma: f64,
    /// Half-width ε of the tolerance boxes in rad.
    pub epsilon: f64,
    /// Minimum horizon the first time the goal is reachable (paper: 5).
    pub n_goal_min: usize,
    /// Lower position limits in rad.
    pub q_lower: JointVector,
    /// Upper position limits in rad.
    pub q_upper: JointVector,
    /// Velocity limits (symmetric) in rad/s.
    pub qd_max: JointVector,
    /// Acceleration limits (symmetric) in rad/s².
    pub qdd_max: JointVector,
    /// Fraction of the velocity/acceleration limits the optimiser may use at the samples; the
    /// rest is headroom for the motion between samples, which the controller also checks.
    pub limit_scale: f64,
    /// Position-limit margin in rad, for the same reason.
    pub q_margin: f64,
    /// Optional table plane.
    pub table: Option<Table>,
    /// Clarabel settings.
    pub solver: SolverSettings,
    /// Threads for the per-joint solves (1 or 2 on the target machine).
    pub threads: usize,
}

impl Params {
    /// The paper's parameters on the iiwa 14 datasheet limits, q̈ ≤ 5 rad/s², no table.
    pub fn iiwa14() -> Params {
        let m = Model::iiwa14();
        Params {
            h_s: 0.1,
            n_max: 20,
            sigma: 20.0,
            d_min: 0.01,
            gamma: 0.1,
            epsilon: 5e-4,
            n_goal_min: 5,
            q_lower: m.position_lower(),
            q_upper: m.position_upper(),
            qd_max: m.velocity_limits(),
            qdd_max: m.acceleration_limits(),
            limit_scale: 0.98,
            q_margin: 1e-3,
            table: None,
            solver: SolverSettings::default(),
            threads: 2,
        }
    }

    fn validate(&self) -> Result<(), MpcError> {
        let pos = |x: f64| x.is_finite() && x > 0.0;
        if !(pos(self.h_s) && self.h_s < 10.0) {
            return Err(MpcError::Params("h_s must be in (0, 10) s"));
        }
        if !(2..=SEGMENT_CAPACITY).contains(&self.n_max) {
            return Err(MpcError::Params("n_max must be in 2..=SEGMENT_CAPACITY"));
        }
        if !(pos(self.sigma) && pos(self.d_min) && pos(self.gamma) && pos(self.epsilon)) {
            return Err(MpcError::Params(
                "sigma, d_min, gamma, epsilon must be positive",
            ));
        }
        if !(self.n_goal_min >= 2 && self.n_goal_min <= self.n_max) {
            return Err(MpcError::Params("n_goal_min must be in 2..=n_max"));
        }
        if !((self.limit_scale > 0.0 && self.limit_scale <= 1.0) && self.q_margin >= 0.0) {
            return Err(MpcError::Params("limit_scale in (0, 1], q_margin ≥ 0"));
        }
        let ok = self
            .q_lower
            .iter()
            .zip(self.q_upper.iter())
            .all(|(l, u)| l.is_finite() && u.is_finite() && l + 2.0 * self.q_margin < *u)
            && self
                .qd_max
                .iter()
                .chain(self.qdd_max.iter())
                .all(|v| pos(*v));
        if !ok {
            return Err(MpcError::Params(
                "joint limits must be finite, ordered and positive",
            ));
        }
        if let Some(t) = &self.table {
            if !(t.z_min.is_finite()
                && t.tcp_offset.iter().all(|v| v.is_finite())
                && t.activation_margin >= 0.0
                && pos(t.slack_weight))
            {
                return Err(MpcError::Params(
                    "table parameters must be finite, slack weight positive",
                ));
            }
        }
        if !(1..=8).contains(&self.threads) {
            return Err(MpcError::Params("threads must be in 1..=8"));
        }
        if !(self.solver.max_iter > 0
            && pos(self.solver.time_limit_s)
            && pos(self.solver.tol_gap)
            && pos(self.solver.tol_feas))
        {
            return Err(MpcError::Params("solver settings must be positive"));
        }
        Ok(())
    }

    fn h_ns(&self) -> u64 {
        // Validated to (0, 10) s, so the product fits in u64.
        (self.h_s * 1e9).round() as u64
    }
}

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
    fn of(s: SolverStatus) -> Outcome {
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
    fn rank(self) -> u8 {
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
    Setup(String),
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
    /// Horizon N of the new plan.
    pub n: usize,
    /// Waypoint index of the new plan (N_s − 1), if the waypoint box is imposed.
    pub waypoint_index: Option<usize>,
    /// Whether the goal box is imposed.
    pub goal_box: bool,
    /// Whether the coupled (table) form was solved.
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

/// Points of a [`TargetMotion`] table.
pub const MOTION_POINTS: usize = 16;

/// Targets that move on during the horizon: an object on a conveyor, a turntable or in a hand.
///
/// With static targets MP-TrajOpt plans to arrive at rest at the goal, and re-targeted at every
/// step it trails a goal moving at a constant rate by 0.7–0.9 s (`examples/track_lag.rs`): the
/// terminal rest pulls every plan back. With a motion, the cost target of sample `k` is the
/// table's value at `τ = t_k − t_ref` (linear interpolation between points `dt_s` apart; before
/// the first point the first, after the last the last: the target stands still from then on),
/// clamped to the position box, for waypoint and goal alike. The table holds IK solutions of
/// the object's predicted poses, so the target follows the object's Cartesian path exactly, not
/// a joint-space extrapolation of it. The plan then follows the target with matched velocity
/// over its first part and still ends at rest (the terminal steady state and every box limit
/// stay: each plan remains a safe, complete stop). Tolerance boxes `Q_w`, `Q_g` and the horizon
/// shrinking of §1.3 are off while the targets move (they pin a static point to a fixed
/// sample); the task decides when the waypoint is passed and when to close.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TargetMotion {
    /// Controller time in ns of the tables' first point.
    pub t_ref_ns: u64,
    /// Spacing of the points in s (> 0).
    pub dt_s: f64,
    /// Valid points (1..=MOTION_POINTS).
    pub len: usize,
    /// Waypoint (rad) at `t_ref + i·dt`.
    pub waypoint: [JointVector; MOTION_POINTS],
    /// Goal (rad) at `t_ref + i·dt`.
    pub goal: [JointVector; MOTION_POINTS],
}

impl TargetMotion {
    /// Joint `j` of `table` at controller time `t_ns` (rad).
    fn at(&self, table: &[JointVector; MOTION_POINTS], j: usize, t_ns: u64) -> f64 {
        let tau = (t_ns as f64 - self.t_ref_ns as f64) / 1e9;
        let x = (tau / self.dt_s).max(0.0);
        let last = self.len.clamp(1, MOTION_POINTS) - 1;
        // Validated finite and positive, so `x` is finite and ≥ 0.
        let i = (x.floor() as usize).min(last);
        let f = if i == last { 0.0 } else { x - i as f64 };
        let v = |i: usize| table.get(i).and_then(|q| q.get(j)).copied().unwrap_or(0.0);
        v(i) + f * (v((i + 1).min(last)) - v(i))
    }

    fn validate(&self) -> bool {
        let used = self.len.clamp(1, MOTION_POINTS);
        self.dt_s.is_finite()
            && self.dt_s > 0.0
            && (1..=MOTION_POINTS).contains(&self.len)
            && self.waypoint[..used]
                .iter()
                .chain(&self.goal[..used])
                .all(|q| q.iter().all(|v| v.is_finite()))
    }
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
}

/// Per-joint rows `(q, q̇, q̈, u)` of a solution, its worst outcome and its iterations.
type Solved = (Vec<Vec<[f64; 4]>>, Outcome, u32);

/// Placeholder data for building a structure (any consistent values; everything is updated).
fn dummy_joint(n: usize) -> JointData {
    JointData {
        x0: [0.0; 3],
        u0: 0.0,
        q_lo: vec![-1.0; n],
        q_hi: vec![1.0; n],
        v_max: 1.0,
        a_max: 1.0,
        target: vec![0.0; n],
        weight: vec![1.0; n],
    }
}

fn dummy_table(n: usize) -> TableData {
    TableData {
        grad: vec![[0.1; DOF]; n - 1],
        rhs: vec![0.0; n - 1],
        slack_weight: 1.0,
    }
}

fn rest_sample(q: &JointVector) -> Sample {
    let mut s = Sample::default();
    for (d, v) in s.q.iter_mut().zip(q.iter()) {
        *d = *v;
    }
    s
}

/// Joint `j`'s share of the paper's cost for the samples of `seg` (see [`StepReport::cost`]).
fn plan_cost(d: &JointData, seg: &Segment, j: usize, gamma: f64) -> f64 {
    let used = seg.used();
    let track: f64 = used
        .iter()
        .zip(d.target.iter().zip(&d.weight))
        .skip(1)
        .map(|(s, (t, w))| {
            let e = s.q.get(j).copied().unwrap_or(0.0) - t;
            w * ((e * e + gamma * gamma).sqrt() - gamma)
        })
        .sum();
    let jerk: f64 = used
        .iter()
        .map(|s| s.jerk.get(j).copied().unwrap_or(0.0).powi(2))
        .sum();
    track + jerk
}

/// Whether staying at rest at `q_0` is the exact optimum of this joint's problem: the joint starts
/// at rest (`q̇_0 = q̈_0 = u_0 = 0`), every weighted cost target equals `q_0` and every position box
/// contains `q_0`. Then the rest trajectory is feasible and attains the minimum of every cost term
/// separately (`s_k = γ`, `u_k = 0`), so it is optimal, and it is the unique optimum because the
/// cost is strictly convex in the jerks, which determine the trajectory. Exact comparisons on
/// purpose: anything else moves the joint.
fn rest_is_optimal(d: &JointData) -> bool {
    let q0 = d.x0[0];
    d.x0[1] == 0.0
        && d.x0[2] == 0.0
        && d.u0 == 0.0
        && d.target
            .iter()
            .zip(&d.weight)
            .skip(1)
            .all(|(t, w)| *t == q0 || *w == 0.0)
        && d.q_lo
            .iter()
            .zip(&d.q_hi)
            .skip(1)
            .all(|(lo, hi)| *lo <= q0 && q0 <= *hi)
}

/// First index `i ≥ start` of `guess` at which every joint has been within `eps` of `target` or
/// crossed it (sign change of `q − target` between consecutive samples): Algorithm 2 of the paper.
fn first_reached(guess: &[Sample], target: &JointVector, eps: f64, start: usize) -> Option<usize> {
    let mut marked = [false; DOF];
    let mut prev: Option<&Sample> = None;
    for (i, s) in guess.iter().enumerate() {
        if i >= start {
            for (j, m) in marked.iter_mut().enumerate() {
                let e = s.q[j] - target[j];
                let crossed = prev.is_some_and(|p| (p.q[j] - target[j]).signum() != e.signum());
                if e.abs() < eps || crossed {
                    *m = true;
                }
            }
            if marked.iter().all(|m| *m) {
                return Some(i);
            }
        }
        prev = Some(s);
    }
    None
}

impl Planner {
    /// Validates `params` and builds every solver structure (all horizons 2..=N_max, per joint,
    /// and the coupled one if a table is configured). Allocation happens here, not per step.
    pub fn new(params: Params) -> Result<Planner, MpcError> {
        params.validate()?;
        let h_ns = params.h_ns();
        let h = h_ns as f64 / 1e9;
        let mut joint_solvers = Vec::new();
        let mut coupled = Vec::new();
        for n in 2..=params.n_max {
            let s = Structure {
                n,
                joints: 1,
                table: false,
            };
            let data = assemble(s, &[dummy_joint(n)], None, h, params.gamma);
            let row = (0..DOF)
                .map(|_| StructuredSolver::new(s, &data, &params.solver))
                .collect::<Result<Vec<_>, _>>()
                .map_err(MpcError::Setup)?;
            joint_solvers.push(row);
            if params.table.is_some() {
                let s = Structure {
                    n,
                    joints: DOF,
                    table: true,
                };
                let joints: Vec<_> = (0..DOF).map(|_| dummy_joint(n)).collect();
                let data = assemble(s, &joints, Some(&dummy_table(n)), h, params.gamma);
                coupled.push(
                    StructuredSolver::new(s, &data, &params.solver).map_err(MpcError::Setup)?,
                );
            }
        }
        let q0 = JointVector::zeros();
        let mut planner = Planner {
            params,
            h_ns,
            joints: JointPool::new(joint_solvers, params.threads).map_err(MpcError::Setup)?,
            coupled,
            plan: Plan {
                segment: Segment::hold(1, 0, [0.0; DOF]),
                waypoint_index: None,
                goal_box: false,
            },
            next_t0_ns: 0,
            next_id: 1,
            horizon: None,
        };
        planner.reset(&q0, 0)?;
        Ok(planner)
    }

    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// Forgets plan and targets: the robot is at rest at `q` (rad); the next plan starts at
    /// controller time `t0_ns` (ns).
    pub fn reset(&mut self, q: &JointVector, t0_ns: u64) -> Result<(), MpcError> {
        self.check_config(q)?;
        let rest = rest_sample(q);
        let seg = Segment::from_samples(
            self.take_id(),
            t0_ns.saturating_sub(self.h_ns),
            self.h_ns,
            &[rest, rest],
        )
        .map_err(MpcError::Segment)?;
        self.plan = Plan {
            segment: seg,
            waypoint_index: None,
            goal_box: false,
        };
        self.next_t0_ns = t0_ns;
        self.horizon = None;
        Ok(())
    }

    fn take_id(&mut self) -> u64 {
        let id = self.next_id;
        self.next_id = self.next_id.saturating_add(1);
        id
    }

    fn check_config(&self, q: &JointVector) -> Result<(), MpcError> {
        if !q.iter().all(|v| v.is_finite()) {
            return Err(MpcError::NonFinite);
        }
        let m = self.params.q_margin;
        match q
            .iter()
            .zip(self.params.q_lower.iter().zip(self.params.q_upper.iter()))
            .position(|(v, (lo, hi))| *v < lo + m || *v > hi - m)
        {
            Some(j) => Err(MpcError::OutsideLimits(j)),
            None => Ok(()),
        }
    }

    /// The current plan (the last successful one, or the rest plan after `reset`).
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// The current targets `(waypoint, goal)` in rad (the waypoint is `None` once passed), or
    /// `None` before `set_targets`.
    pub fn targets(&self) -> Option<(Option<JointVector>, JointVector)> {
        self.horizon.map(|h| (h.waypoint, h.goal))
    }

    /// Controller time (ns) at which the next plan will start.
    pub fn next_t0_ns(&self) -> u64 {
        self.next_t0_ns
    }

    /// Index of the current plan's sample at the next plan's start (clamped to its last sample,
    /// which is at rest).
    fn start_index(&self) -> usize {
        let seg = &self.plan.segment;
        let k = self.next_t0_ns.saturating_sub(seg.t0_ns) / self.h_ns.max(1);
        usize::try_from(k)
            .unwrap_or(usize::MAX)
            .min(seg.used().len().saturating_sub(1))
    }

    /// Moves the next plan's start to the later controller time `t0_ns` (ns) on the current
    /// plan's sample grid: the next plan then starts from the current plan's state at `t0_ns`
    /// (what the controller runs then, at rest after the plan's end), so a late planner skips
    /// steps instead of losing the chain. The reachability indices are in the current plan's
    /// coordinates and stay valid; `step` shifts them by the new start index.
    pub fn rebase(&mut self, t0_ns: u64) -> Result<(), MpcError> {
        if t0_ns < self.next_t0_ns {
            return Err(MpcError::Params("re-base start before the next start"));
        }
        if !(t0_ns - self.next_t0_ns).is_multiple_of(self.h_ns.max(1)) {
            return Err(MpcError::Params("re-base start off the plan's sample grid"));
        }
        self.next_t0_ns = t0_ns;
        Ok(())
    }

    /// The state the next plan starts from (the current plan at the next t0).
    pub fn next_initial_state(&self) -> Sample {
        self.plan
            .samples()
            .get(self.start_index())
            .copied()
            .unwrap_or_default()
    }

    /// New waypoint (optional) and goal (rad): resets N_s = N = N_max and the reachability, and
    /// computes the weights from the state the next plan starts at (the paper's remark on
    /// changing scenes).
    pub fn set_targets(
        &mut self,
        waypoint: Option<&JointVector>,
        goal: &JointVector,
    ) -> Result<(), MpcError> {
        if let Some(w) = waypoint {
            self.check_config(w)?;
        }
        self.check_config(goal)?;
        let x0 = self.next_initial_state();
        let q_init = JointVector::from(x0.q);
        let p = &self.params;
        let w = |a: &JointVector, b: &JointVector| p.sigma / (a - b).norm().max(p.d_min);
        let (w1, w2) = match waypoint {
            Some(wp) => (w(wp, &q_init), w(goal, wp)),
            None => (0.0, w(goal, &q_init)),
        };
        self.horizon = Some(Horizon {
            waypoint: waypoint.copied(),
            goal: *goal,
            w1,
            w2,
            k_w: None,
            k_g: None,
            motion: None,
        });
        Ok(())
    }

    /// Makes the current targets move ([`TargetMotion`]) or stand still (`None`). Call after
    /// [`Planner::set_targets`], which resets to still targets.
    pub fn set_target_motion(&mut self, motion: Option<TargetMotion>) -> Result<(), MpcError> {
        let hz = self.horizon.as_mut().ok_or(MpcError::NoTargets)?;
        if let Some(m) = &motion {
            if !m.validate() {
                return Err(MpcError::Params(
                    "target motion: dt_s > 0, len in 1..=MOTION_POINTS, finite tables",
                ));
            }
            // Moving targets have no tolerance boxes and no shrinking horizon.
            hz.k_w = None;
            hz.k_g = None;
        }
        hz.motion = motion;
        Ok(())
    }

    /// Decides N, the waypoint index and the boxes of the next plan from the shifted current plan.
    fn split(&self, hz: &mut Horizon, t0_ns: u64, shift: usize, guess: &[Sample]) -> (Split, bool) {
        let p = &self.params;
        if hz.motion.is_some() {
            // Moving targets: full horizon, no boxes (see `TargetMotion`).
            let split = Split {
                t0_ns,
                n: p.n_max,
                k_w: None,
                goal_box: false,
                fresh_w: false,
                fresh_g: false,
            };
            return (split, false);
        }
        let mut promoted = false;
        let mut fresh_w = false;
        let mut fresh_g = false;
        // Shrink: indices move by the number of elapsed steps.
        if let Some(k) = hz.k_w {
            match k.checked_sub(shift) {
                Some(k) => hz.k_w = Some(k),
                None => {
                    // N_s reached 0: the waypoint is passed; the goal is the only target now.
                    hz.waypoint = None;
                    hz.k_w = None;
                    promoted = true;
                }
            }
        }
        if let Some(k) = hz.k_g {
            hz.k_g = Some(k.saturating_sub(shift).max(1));
        }
        if hz.waypoint.is_some() && hz.k_w.is_none() {
            if let Some(wp) = hz.waypoint {
                if let Some(i) =
                    first_reached(guess, &wp, p.epsilon, 0).filter(|i| *i + 2 < p.n_max)
                {
                    hz.k_w = Some(i);
                    fresh_w = true;
                }
            }
        }
        let goal_may_be_checked = hz.waypoint.is_none() || hz.k_w.is_some();
        if goal_may_be_checked && hz.k_g.is_none() {
            let start = hz.k_w.map_or(0, |k| k + 1);
            if let Some(i) = first_reached(guess, &hz.goal, p.epsilon, start) {
                let lo = hz.k_w.map_or(1, |k| k + 1).max(p.n_goal_min - 1);
                hz.k_g = Some(i.max(lo).min(p.n_max - 1));
                fresh_g = true;
            }
        }
        let n = hz.k_g.map_or(p.n_max, |k| k + 1);
        (
            Split {
                t0_ns,
                n,
                k_w: hz.k_w,
                goal_box: hz.k_g.is_some(),
                fresh_w,
                fresh_g,
            },
            promoted,
        )
    }

    fn joint_data(&self, hz: &Horizon, split: &Split, x0: &Sample, j: usize) -> JointData {
        let p = &self.params;
        let n = split.n;
        let lo = p.q_lower[j] + p.q_margin;
        let hi = p.q_upper[j] - p.q_margin;
        let mut q_lo = vec![lo; n];
        let mut q_hi = vec![hi; n];
        let mut target = vec![hz.goal[j]; n];
        let mut weight = vec![hz.w2; n];
        if let Some(wp) = hz.waypoint {
            // Before the split (k ≤ k_w, or the whole horizon while the waypoint is not yet
            // reachable) the cost pulls to the waypoint with w1.
            let last_w = split.k_w.unwrap_or(n - 1);
            for k in 0..=last_w.min(n - 1) {
                target[k] = wp[j];
                weight[k] = hz.w1;
            }
            if let Some(k) = split.k_w {
                if let (Some(l), Some(h)) = (q_lo.get_mut(k), q_hi.get_mut(k)) {
                    *l = l.max(wp[j] - p.epsilon);
                    *h = h.min(wp[j] + p.epsilon);
                }
            }
        }
        if split.goal_box {
            if let (Some(l), Some(h)) = (q_lo.last_mut(), q_hi.last_mut()) {
                *l = l.max(hz.goal[j] - p.epsilon);
                *h = h.min(hz.goal[j] + p.epsilon);
            }
        }
        if let Some(m) = &hz.motion {
            // Moving targets: each sample's target moves on with its time (no boxes, so the
            // waypoint, while set, is the target of the whole horizon).
            let table = if hz.waypoint.is_some() {
                &m.waypoint
            } else {
                &m.goal
            };
            for (k, t) in target.iter_mut().enumerate() {
                let t_k = split.t0_ns.saturating_add(k as u64 * self.h_ns);
                *t = m.at(table, j, t_k).clamp(lo, hi);
            }
        }
        JointData {
            x0: [x0.q[j], x0.qd[j], x0.qdd[j]],
            u0: x0.jerk[j],
            q_lo,
            q_hi,
            v_max: p.qd_max[j] * p.limit_scale,
            a_max: p.qdd_max[j] * p.limit_scale,
            target,
            weight,
        }
    }

    /// Solves the seven one-joint problems of horizon `n`; returns per-joint (q, q̇, q̈, u) rows.
    /// A joint whose rest trajectory is provably the optimum ([`rest_is_optimal`]) is not sent to
    /// the solver.
    fn solve_decoupled(&mut self, n: usize, data: &[JointData]) -> Result<Solved, MpcError> {
        let h = self.h_ns as f64 / 1e9;
        let gamma = self.params.gamma;
        let mut solve = [true; DOF];
        for (s, d) in solve.iter_mut().zip(data) {
            *s = !rest_is_optimal(d);
        }
        let results = self
            .joints
            .solve(n, data, &solve, h, gamma)
            .map_err(MpcError::Setup)?;
        let mut out = Vec::with_capacity(DOF);
        let mut worst = Outcome::Solved;
        let mut iters = 0;
        for (j, (r, d)) in results.into_iter().zip(data).enumerate() {
            let Some(r) = r else {
                // Exact optimum without a solve: at rest at q_0 for the whole horizon.
                out.push(vec![[d.x0[0], 0.0, 0.0, 0.0]; n]);
                continue;
            };
            let r = r.map_err(MpcError::Setup)?;
            if !r.outcome.is_usable() {
                return Err(MpcError::Solve {
                    outcome: r.outcome,
                    joint: Some(j),
                });
            }
            if r.outcome.rank() > worst.rank() {
                worst = r.outcome;
            }
            iters = iters.max(r.iterations);
            out.push(r.rows);
        }
        Ok((out, worst, iters))
    }

    /// Solves the coupled problem of horizon `n` with the table linearised around `lin` (rad).
    fn solve_coupled(
        &mut self,
        n: usize,
        data: &[JointData],
        lin: &[JointVector],
        table: &Table,
    ) -> Result<Solved, MpcError> {
        let h = self.h_ns as f64 / 1e9;
        let mut grad = Vec::with_capacity(n - 1);
        let mut rhs = Vec::with_capacity(n - 1);
        for k in 1..n {
            let qb = lin
                .get(k)
                .or(lin.last())
                .copied()
                .unwrap_or_else(JointVector::zeros);
            let (z, g) = ik::point_height_and_gradient(&qb, &table.tcp_offset);
            let mut ga = [0.0; DOF];
            for (d, v) in ga.iter_mut().zip(g.iter()) {
                *d = *v;
            }
            grad.push(ga);
            rhs.push(table.z_min - z + g.dot(&qb));
        }
        let td = TableData {
            grad,
            rhs,
            slack_weight: table.slack_weight,
        };
        let gamma = self.params.gamma;
        let solver = self
            .coupled
            .get_mut(n - 2)
            .ok_or(MpcError::Params("no coupled solver for this horizon"))?;
        let a = assemble(solver.structure, data, Some(&td), h, gamma);
        let st = Outcome::of(solver.update_and_solve(&a, true).map_err(MpcError::Setup)?);
        if !st.is_usable() {
            return Err(MpcError::Solve {
                outcome: st,
                joint: None,
            });
        }
        let x = &solver.solver.solution.x;
        Ok((
            (0..DOF)
                .map(|j| joint_values(solver.structure, x, j))
                .collect(),
            st,
            solver.solver.solution.iterations,
        ))
    }

    /// One MPC iteration: plan from the current plan's state at the next t0 towards the targets.
    /// On success the new plan replaces the current one; on failure the current plan is kept (it
    /// ends at rest) and the error says why. Either way the clock advances by h.
    pub fn step(&mut self) -> Result<StepReport, MpcError> {
        let mut hz = self.horizon.ok_or(MpcError::NoTargets)?;
        let start = self.start_index();
        let x0 = self.next_initial_state();
        let t0 = self.next_t0_ns;
        self.next_t0_ns = self.next_t0_ns.saturating_add(self.h_ns);
        let guess: Vec<Sample> = self
            .plan
            .samples()
            .get(start..)
            .map(<[Sample]>::to_vec)
            .unwrap_or_default();
        let before = hz;
        let (split, promoted) = self.split(&mut hz, t0, start, &guess);
        let timer = Instant::now();
        let mut result = self.solve_split(&hz, &split, &x0, &guess);
        let mut retried = false;
        let mut used_split = split;
        if result.is_err() && (split.fresh_w || split.fresh_g) {
            // A newly imposed tolerance box may be unreachable after all (the crossing test of
            // Algorithm 2 is optimistic): solve again without the new boxes.
            retried = true;
            if split.fresh_w {
                hz.k_w = None;
            }
            if split.fresh_g {
                hz.k_g = None;
            }
            used_split = Split {
                t0_ns: t0,
                n: hz.k_g.map_or(self.params.n_max, |k| k + 1),
                k_w: hz.k_w,
                goal_box: hz.k_g.is_some(),
                fresh_w: false,
                fresh_g: false,
            };
            result = self.solve_split(&hz, &used_split, &x0, &guess);
        }
        let solve_time_s = timer.elapsed().as_secs_f64();
        let (rows, outcome, iterations, coupled) = match result {
            Ok(r) => r,
            Err(e) => {
                // Keep the previous plan and the previous bookkeeping shifted by the elapsed step.
                self.horizon = Some(Horizon {
                    k_w: before.k_w.and_then(|k| k.checked_sub(1)),
                    k_g: before.k_g.map(|k| k.saturating_sub(1).max(1)),
                    ..before
                });
                return Err(e);
            }
        };
        let data: Vec<JointData> = (0..DOF)
            .map(|j| self.joint_data(&hz, &used_split, &x0, j))
            .collect();
        let segment = self.integrate_plan(t0, &x0, &rows, &data)?;
        let cost = data
            .iter()
            .enumerate()
            .map(|(j, d)| plan_cost(d, &segment, j, self.params.gamma))
            .sum();
        self.plan = Plan {
            segment,
            waypoint_index: used_split.k_w,
            goal_box: used_split.goal_box,
        };
        // From now on indices are in the new plan's coordinates.
        self.horizon = Some(hz);
        let p = &self.params;
        let at_goal = hz.waypoint.is_none()
            && x0
                .q
                .iter()
                .zip(hz.goal.iter())
                .all(|(q, g)| (q - g).abs() <= p.epsilon + AT_GOAL_SLACK)
            && x0.qd.iter().chain(x0.qdd.iter()).all(|v| v.abs() < 1e-6);
        Ok(StepReport {
            outcome,
            solve_time_s,
            iterations,
            n: used_split.n,
            waypoint_index: used_split.k_w,
            goal_box: used_split.goal_box,
            coupled,
            retried,
            promoted,
            at_goal,
            cost,
        })
    }

    #[allow(clippy::type_complexity)]
    fn solve_split(
        &mut self,
        hz: &Horizon,
        split: &Split,
        x0: &Sample,
        guess: &[Sample],
    ) -> Result<(Vec<Vec<[f64; 4]>>, Outcome, u32, bool), MpcError> {
        let data: Vec<JointData> = (0..DOF)
            .map(|j| self.joint_data(hz, split, x0, j))
            .collect();
        let Some(table) = self.params.table else {
            let (r, o, i) = self.solve_decoupled(split.n, &data)?;
            return Ok((r, o, i, false));
        };
        let lin: Vec<JointVector> = (0..split.n)
            .map(|k| JointVector::from(guess.get(k).or(guess.last()).copied().unwrap_or(*x0).q))
            .collect();
        let near = lin.iter().any(|q| {
            ik::point_height_and_gradient(q, &table.tcp_offset).0
                < table.z_min + table.activation_margin
        });
        if !near {
            let (r, o, i) = self.solve_decoupled(split.n, &data)?;
            let sol: Vec<JointVector> = (0..split.n)
                .map(|k| {
                    JointVector::from_iterator(r.iter().map(|row| row.get(k).map_or(0.0, |v| v[0])))
                })
                .collect();
            let crosses = sol
                .iter()
                .any(|q| ik::point_height_and_gradient(q, &table.tcp_offset).0 < table.z_min);
            if !crosses {
                return Ok((r, o, i, false));
            }
            let (r, o, i) = self.solve_coupled(split.n, &data, &sol, &table)?;
            return Ok((r, o, i, true));
        }
        let (r, o, i) = self.solve_coupled(split.n, &data, &lin, &table)?;
        Ok((r, o, i, true))
    }

    /// Re-integrates the solver's jerks with the exact FOH model after restoring the terminal
    /// rest and the position boxes of `data` by a minimum-norm correction of the free jerks
    /// u_1..u_{N−2} (solver-residual size, [`correct_plan`]).
    fn integrate_plan(
        &mut self,
        t0: u64,
        x0: &Sample,
        rows: &[Vec<[f64; 4]>],
        data: &[JointData],
    ) -> Result<Segment, MpcError> {
        let h = self.h_ns as f64 / 1e9;
        let n = rows.first().map_or(0, Vec::len);
        let mut jerks = vec![[0.0; DOF]; n];
        for (j, row) in rows.iter().enumerate() {
            let mut u: Vec<f64> = row.iter().map(|v| v[3]).collect();
            if let Some(first) = u.first_mut() {
                *first = x0.jerk[j];
            }
            if let Some(last) = u.last_mut() {
                *last = 0.0;
            }
            if let Some(d) = data.get(j) {
                correct_plan(&mut u, [x0.q[j], x0.qd[j], x0.qdd[j]], h, &d.q_lo, &d.q_hi);
            }
            for (dst, v) in jerks.iter_mut().zip(u) {
                dst[j] = v;
            }
        }
        if jerks.iter().flatten().any(|v| !v.is_finite()) {
            return Err(MpcError::Solve {
                outcome: Outcome::NumericalError,
                joint: None,
            });
        }
        let id = self.take_id();
        Segment::integrate(id, t0, self.h_ns, x0, &jerks).map_err(MpcError::Segment)
    }
}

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

impl Planner {
    /// A copy of the state between steps.
    pub fn state(&self) -> PlannerState {
        PlannerState {
            plan: self.plan.clone(),
            next_t0_ns: self.next_t0_ns,
            next_id: self.next_id,
            horizon: self.horizon,
        }
    }

    /// Restores a state taken with [`Planner::state`] (of a planner with the same parameters).
    pub fn set_state(&mut self, s: &PlannerState) {
        self.plan = s.plan.clone();
        self.next_t0_ns = s.next_t0_ns;
        self.next_id = s.next_id;
        self.horizon = s.horizon;
    }
}

/// Result of [`Planner::preview`]: the receding-horizon loop run offline under ideal tracking.
#[derive(Clone, Debug, PartialEq)]
pub struct Preview {
    /// Whether a plan started at rest inside the goal box within the step limit.
    pub reached: bool,
    /// Time in s from the first plan's start to the start of the first plan at the goal.
    pub duration_s: f64,
    /// Every successful plan's segment, in order (consecutive ones splice at `t0 + h`).
    pub segments: Vec<Segment>,
    /// Per step: its report or the error (a failed step keeps the previous plan running).
    pub steps: Vec<Result<StepReport, MpcError>>,
}

impl Preview {
    /// The executed reference at time `t_ns` (ns): the latest segment that has started.
    pub fn eval(&self, t_ns: u64) -> Option<lbrgrasp_shared::traj::Reference> {
        let seg = self
            .segments
            .iter()
            .rev()
            .find(|s| s.t0_ns <= t_ns)
            .or(self.segments.first())?;
        Some(seg.eval(t_ns))
    }
}

impl Planner {
    /// Runs `step` until a plan starts at rest in the goal box or `max_steps` steps have run,
    /// assuming ideal tracking (each plan starts where the previous one is after h).
    pub fn preview(&mut self, max_steps: usize) -> Preview {
        let t_start = self.next_t0_ns;
        let mut out = Preview {
            reached: false,
            duration_s: 0.0,
            segments: Vec::new(),
            steps: Vec::new(),
        };
        for _ in 0..max_steps {
            let r = self.step();
            let done = matches!(r, Ok(rep) if rep.at_goal);
            if r.is_ok() {
                out.segments.push(self.plan.segment);
            }
            out.steps.push(r);
            if done {
                out.reached = true;
                out.duration_s = self.plan.segment.t0_ns.saturating_sub(t_start) as f64 / 1e9;
                break;
            }
        }
        if !out.reached {
            out.duration_s = self.next_t0_ns.saturating_sub(t_start) as f64 / 1e9;
        }
        out
    }
}

/// `(q, q̇, q̈)` after the FOH roll-out of jerks `u` from `x0`.
#[cfg(test)]
fn rollout_end(x0: [f64; 3], u: &[f64], h: f64) -> [f64; 3] {
    let mut last = x0;
    rollout(x0, u, h, |_, x| last = x);
    last
}

/// FOH roll-out of jerks `u` from `x0`: calls `visit(k, (q_k, q̇_k, q̈_k))` for k = 1..len(u)−1.
fn rollout(x0: [f64; 3], u: &[f64], h: f64, mut visit: impl FnMut(usize, [f64; 3])) {
    let [mut q, mut v, mut a] = x0;
    for (k, w) in u.windows(2).enumerate() {
        let (u0, u1) = (
            w.first().copied().unwrap_or(0.0),
            w.last().copied().unwrap_or(0.0),
        );
        q += h * v + 0.5 * h * h * a + h * h * h / 8.0 * u0 + h * h * h / 24.0 * u1;
        v += h * a + h * h / 3.0 * u0 + h * h / 6.0 * u1;
        a += 0.5 * h * (u0 + u1);
        visit(k + 1, [q, v, a]);
    }
}

/// Most position rows [`correct_plan`] restores besides the terminal rest (more violated boxes
/// than this mean something other than solver residuals; then only the rest is restored).
const MAX_BOX_ROWS: usize = 4;
/// Largest box violation (rad) taken for a solver residual and restored.
const MAX_BOX_FIX_RAD: f64 = 1e-4;

/// Minimum-norm change of the free jerks `u[1..n−1]` (`u_0` is fixed by the previous plan,
/// `u_{N−1} = 0`) after which the roll-out from `x0` ends with `q̇ = q̈ = 0` and every sample
/// `q_k` (k ≥ 1) that leaves its box `[q_lo[k], q_hi[k]]` by solver-residual size sits on the
/// violated bound. Everything is linear in the jerks, so this is one small least-norm solve
/// `Δu = Gᵀ (G Gᵀ)⁻¹ r` per joint; if `G Gᵀ` is singular (too few free jerks) the rows are
/// dropped from the last until it is not.
///
/// Why: the solver meets the tolerance boxes only to its feasibility tolerance in its own scaling,
/// and the re-integrated samples inherit the dynamics residual; with iterative refinement off
/// (see [`SolverSettings::refine_max_iter`]) that is up to ~1e-6 rad, so the box is restored
/// here exactly instead.
fn correct_plan(u: &mut [f64], x0: [f64; 3], h: f64, q_lo: &[f64], q_hi: &[f64]) {
    let n = u.len();
    if n < 3 {
        return;
    }
    // Rows: terminal q̈, terminal q̇, then violated position boxes (k, target change). Rows are
    // dropped from the last when too few jerks are free (N = 3: q̈ only, the rest by the solver).
    let mut end = [0.0; 3];
    let mut boxes: [(usize, f64); MAX_BOX_ROWS] = [(0, 0.0); MAX_BOX_ROWS];
    let mut nb = 0;
    let mut too_many = false;
    rollout(x0, u, h, |k, x| {
        end = x;
        let (lo, hi) = (
            q_lo.get(k).copied().unwrap_or(f64::NEG_INFINITY),
            q_hi.get(k).copied().unwrap_or(f64::INFINITY),
        );
        let fix = if x[0] > hi {
            hi - x[0]
        } else if x[0] < lo {
            lo - x[0]
        } else {
            return;
        };
        if fix.abs() > MAX_BOX_FIX_RAD {
            return;
        }
        match boxes.get_mut(nb) {
            Some(slot) => {
                *slot = (k, fix);
                nb += 1;
            }
            None => too_many = true,
        }
    });
    if too_many {
        nb = 0;
    }
    let [_, v, a] = end;
    if v == 0.0 && a == 0.0 && nb == 0 {
        return;
    }
    const M: usize = 2 + MAX_BOX_ROWS;
    let m = 2 + nb;
    let mut r = [0.0; M];
    r[0] = -a;
    r[1] = -v;
    for (ri, (_, fix)) in r.iter_mut().skip(2).zip(&boxes[..nb]) {
        *ri = *fix;
    }
    // G[row][i]: effect of a unit change of free jerk u_{i+1} on each row quantity.
    let free = n - 2;
    let mut g = vec![[0.0; M]; free];
    let mut unit = vec![0.0; n];
    for (i, col) in g.iter_mut().enumerate() {
        unit.iter_mut().for_each(|x| *x = 0.0);
        if let Some(x) = unit.get_mut(i + 1) {
            *x = 1.0;
        }
        rollout([0.0; 3], &unit, h, |k, x| {
            if k == n - 1 {
                col[0] = x[2];
                col[1] = x[1];
            }
            for (c, (bk, _)) in col.iter_mut().skip(2).zip(&boxes[..nb]) {
                if *bk == k {
                    *c = x[0];
                }
            }
        });
    }
    let mut rows = m;
    while rows > 0 {
        if let Some(lambda) = solve_gram(&g, &r, rows) {
            for (x, col) in u.iter_mut().skip(1).zip(&g) {
                *x += col
                    .iter()
                    .zip(&lambda)
                    .take(rows)
                    .map(|(c, l)| c * l)
                    .sum::<f64>();
            }
            return;
        }
        rows -= 1;
    }
}

/// `λ` with `(G Gᵀ) λ = r` on the first `m` rows of `G` (columns of `g` are the free jerks), by
/// Gaussian elimination with partial pivoting; `None` if the Gram matrix is (numerically)
/// singular.
// Dense elimination on a matrix of at most M × M, every index below `m ≤ M`.
#[allow(clippy::indexing_slicing)]
fn solve_gram<const M: usize>(g: &[[f64; M]], r: &[f64; M], m: usize) -> Option<[f64; M]> {
    let m = m.min(M);
    let mut a = [[0.0; M]; M];
    for col in g {
        for (i, ai) in a.iter_mut().enumerate().take(m) {
            for (j, aij) in ai.iter_mut().enumerate().take(m) {
                *aij += col[i] * col[j];
            }
        }
    }
    let scale = (0..m).map(|i| a[i][i]).fold(0.0, f64::max);
    if scale.is_nan() || scale <= 0.0 {
        return None;
    }
    let mut b = *r;
    for c in 0..m {
        let p = (c..m).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[p][c].abs() <= 1e-12 * scale {
            return None;
        }
        a.swap(c, p);
        b.swap(c, p);
        let pivot = a[c];
        for i in c + 1..m {
            let f = a[i][c] / pivot[c];
            for (aij, pj) in a[i].iter_mut().zip(&pivot).take(m).skip(c) {
                *aij -= f * pj;
            }
            b[i] -= f * b[c];
        }
    }
    let mut x = [0.0; M];
    for c in (0..m).rev() {
        let s: f64 = (c + 1..m).map(|j| a[c][j] * x[j]).sum();
        x[c] = (b[c] - s) / a[c][c];
    }
    Some(x)
}

#[cfg(test)]
mod tests;
