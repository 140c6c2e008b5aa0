//! The planner's parameters (mp-trajopt.md §1.4 defaults) and their validation.

use super::*;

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
    /// The check before a plan is published refuses a TCP height below `z_min − check_margin`
    /// (m) anywhere along the plan (every h/8): the plane is a penalised, linearised constraint
    /// at the samples in the solve, so the exact height may dip below `z_min` by a little.
    pub check_margin: f64,
}

/// Collision avoidance (the paper's `w3·l_col`, mp-trajopt.md §6, as linearised rows with an
/// exact penalty): robot bodies (spheres on the DH frames) against obstacles (half-spaces, boxes,
/// capsules), module `collision`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Collision {
    /// The robot's bodies (`None` = unused slot), e.g. [`iiwa14_bodies`].
    pub bodies: [Option<Body>; MAX_BODIES],
    /// The cell's obstacles (`None` = unused slot).
    pub obstacles: [Option<Obstacle>; MAX_OBSTACLES],
    /// Clearance in m every body keeps from every obstacle it is paired with.
    pub clearance_m: f64,
    /// The linearised rows at the samples ask for `clearance_m + solve_margin_m` (m): between
    /// samples a body moves up to ~0.1 m, and its distance there can dip below the samples'.
    pub solve_margin_m: f64,
    /// A pair enters the (coupled) solve when its distance along the linearisation trajectory
    /// comes within this (m) of `clearance_m + solve_margin_m`.
    pub activation_margin_m: f64,
    /// Penalty on each slack, per m (exact-penalty weight, large).
    pub slack_weight: f64,
    /// The check before publishing refuses a plan on which any pair comes closer than
    /// `clearance_m − check_margin_m` (m), every h/8.
    pub check_margin_m: f64,
    /// Most pair rows per sample (the closest active pairs; 1..=MAX_PAIR_ROWS).
    pub rows_per_sample: usize,
    /// Further coupled solves, each re-linearised around the previous one, while a sample is
    /// closer than the clearance (0..=MAX_RELINEARISATIONS): sequential convex programming
    /// within one step.
    pub relinearisations: usize,
}

/// Most pair rows per sample ([`Collision::rows_per_sample`]).
pub const MAX_PAIR_ROWS: usize = 12;
/// Most re-linearisations per step ([`Collision::relinearisations`]).
pub const MAX_RELINEARISATIONS: usize = 4;

impl Collision {
    /// The iiwa 14 with a parallel gripper of TCP `tcp_m` (flange frame), the given obstacles,
    /// 2 cm clearance.
    pub fn iiwa14(tcp_m: &Vector3<f64>, obstacles: &[Obstacle]) -> Collision {
        let mut slots = [None; MAX_OBSTACLES];
        for (d, o) in slots.iter_mut().zip(obstacles) {
            *d = Some(*o);
        }
        Collision {
            bodies: iiwa14_bodies(tcp_m),
            obstacles: slots,
            clearance_m: 0.02,
            solve_margin_m: 0.01,
            activation_margin_m: 0.05,
            slack_weight: 1e4,
            check_margin_m: 2e-3,
            rows_per_sample: 6,
            relinearisations: 2,
        }
    }

    pub(super) fn validate(&self) -> Result<(), MpcError> {
        let nonneg = |x: f64| x.is_finite() && x >= 0.0;
        if !(self.bodies.iter().flatten().all(Body::is_valid)
            && self.obstacles.iter().flatten().all(|o| o.shape.is_valid()))
        {
            return Err(MpcError::Params(
                "collision bodies and obstacles must be finite and well formed",
            ));
        }
        if !(nonneg(self.clearance_m)
            && nonneg(self.solve_margin_m)
            && nonneg(self.activation_margin_m)
            && nonneg(self.check_margin_m)
            && self.slack_weight.is_finite()
            && self.slack_weight > 0.0)
        {
            return Err(MpcError::Params(
                "collision distances must be finite and ≥ 0, slack weight positive",
            ));
        }
        if !(1..=MAX_PAIR_ROWS).contains(&self.rows_per_sample)
            || self.relinearisations > MAX_RELINEARISATIONS
        {
            return Err(MpcError::Params(
                "collision rows_per_sample in 1..=12, relinearisations in 0..=4",
            ));
        }
        Ok(())
    }
}

/// The solver of the per-joint problems (the coupled problem is always Clarabel's).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum JointSolver {
    /// The banded interior-point solver (module `ipm`), Clarabel as the fallback for a joint it
    /// does not report solved. Needs [`LimitFormulation::Bernstein`] (the former rows couple
    /// neighbouring samples); with [`LimitFormulation::Samples`] every joint goes to Clarabel,
    /// and so do the horizons N < 5 at the end of a motion (their equalities leave no interior).
    #[default]
    Banded,
    /// Clarabel only (the reference).
    Clarabel,
}

/// Parameters of the planner (mp-trajopt.md §1.4 defaults). Validated by [`Planner::new`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// Sampling time h in s (rounded to whole ns).
    pub h_s: f64,
    /// Replanning period in s (rounded to whole ns), in `[1 ms, h]`: how far [`Planner::step`]
    /// advances the next plan's start. A plan may start at any controller time, from the state
    /// and jerk of the running plan there; it needs not be a sample of that plan. While a
    /// tolerance box is imposed (still targets near the waypoint or goal) steps stay on the
    /// plan's grid and advance by h (the box is on a sample of the plan).
    pub replan_s: f64,
    /// Maximum horizon N_max in samples (2..=SEGMENT_CAPACITY).
    pub n_max: usize,
    /// Aggressiveness σ of the weights.
    pub sigma: f64,
    /// σ while the targets move ([`Planner::set_target_motion`]): following a moving object
    /// needs tracking weights that the jerk cost does not hold back (with the paper's σ = 20 the
    /// plan trails a turntable object at 0.15 m/s by 9 cm); still targets keep [`Params::sigma`].
    pub sigma_moving: f64,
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
    /// Jerk limits (symmetric) in rad/s³ (the datasheet has none: [`JERK_MAX`]).
    pub jerk_max: JointVector,
    /// Fraction of the velocity, acceleration and jerk limits the optimiser may use; the rest is
    /// headroom for solver residuals and the plan correction, so that a plan passes the
    /// controller's check of the full limits.
    pub limit_scale: f64,
    /// Position-limit margin in rad, for the same reason (and kept off the limits by IK).
    pub q_margin: f64,
    /// How the limits are imposed between samples (default: Bernstein control points, exact in
    /// continuous time).
    pub limits: LimitFormulation,
    /// Optional table plane.
    pub table: Option<Table>,
    /// Optional collision avoidance.
    pub collision: Option<Collision>,
    /// Clarabel settings.
    pub solver: SolverSettings,
    /// Threads for the per-joint solves, the caller included (`1..=DOF`: one per joint at most,
    /// more would have nothing to claim; 1 or 2 on the target machine).
    pub threads: usize,
    /// The solver of the per-joint problems.
    pub joint_solver: JointSolver,
    /// Longest wait in s for the worker thread's joints once the calling thread has solved its
    /// own; past it the step fails with [`MpcError::WorkerTimeout`] (`f64::INFINITY` = no limit).
    pub handoff_timeout_s: f64,
}

impl Params {
    /// The paper's parameters on the iiwa 14 datasheet limits, q̈ ≤ 5 rad/s², no table.
    pub fn iiwa14() -> Params {
        let m = Model::iiwa14();
        Params {
            h_s: 0.1,
            replan_s: 0.1,
            n_max: 20,
            sigma: 20.0,
            sigma_moving: 20.0,
            d_min: 0.01,
            gamma: 0.1,
            epsilon: 5e-4,
            n_goal_min: 5,
            q_lower: m.position_lower(),
            q_upper: m.position_upper(),
            qd_max: m.velocity_limits(),
            qdd_max: m.acceleration_limits(),
            jerk_max: JointVector::repeat(JERK_MAX),
            limit_scale: 0.98,
            q_margin: 1e-3,
            limits: LimitFormulation::Bernstein,
            table: None,
            collision: None,
            solver: SolverSettings::default(),
            threads: 2,
            joint_solver: JointSolver::Banded,
            // One planning period: a later plan is not published anyway.
            handoff_timeout_s: 0.1,
        }
    }

    /// The limits the controller checks a segment against, from these (unscaled, no margin)
    /// limits and the controller's default tolerances: the check before publishing.
    pub fn segment_limits(&self) -> SegmentLimits {
        let arr = |v: &JointVector| {
            let mut a = [0.0; DOF];
            for (d, s) in a.iter_mut().zip(v.iter()) {
                *d = *s;
            }
            a
        };
        SegmentLimits {
            q_min: arr(&self.q_lower),
            q_max: arr(&self.q_upper),
            qd_max: arr(&self.qd_max),
            qdd_max: arr(&self.qdd_max),
            jerk_max: arr(&self.jerk_max),
            ..SegmentLimits::iiwa14()
        }
    }

    pub(super) fn validate(&self) -> Result<(), MpcError> {
        let pos = |x: f64| x.is_finite() && x > 0.0;
        if !(pos(self.h_s) && self.h_s < 10.0) {
            return Err(MpcError::Params("h_s must be in (0, 10) s"));
        }
        if !(self.replan_s.is_finite() && self.replan_s >= 1e-3 && self.replan_ns() <= self.h_ns())
        {
            return Err(MpcError::Params("replan_s must be in [1 ms, h_s]"));
        }
        if !(2..=SEGMENT_CAPACITY).contains(&self.n_max) {
            return Err(MpcError::Params("n_max must be in 2..=SEGMENT_CAPACITY"));
        }
        if !(pos(self.sigma)
            && pos(self.sigma_moving)
            && pos(self.d_min)
            && pos(self.gamma)
            && pos(self.epsilon))
        {
            return Err(MpcError::Params(
                "sigma, sigma_moving, d_min, gamma, epsilon must be positive",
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
                .chain(self.jerk_max.iter())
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
                && pos(t.slack_weight)
                && t.check_margin.is_finite()
                && t.check_margin >= 0.0)
            {
                return Err(MpcError::Params(
                    "table parameters must be finite, slack weight positive",
                ));
            }
        }
        if let Some(c) = &self.collision {
            c.validate()?;
        }
        if !(1..=DOF).contains(&self.threads) {
            return Err(MpcError::Params(
                "threads must be in 1..=7 (one per joint at most)",
            ));
        }
        // +∞: no limit (the test rig's lockstep clock, as for the solver's time limit).
        if self.handoff_timeout_s.is_nan() || self.handoff_timeout_s <= 0.0 {
            return Err(MpcError::Params("handoff_timeout_s must be positive"));
        }
        if !(self.solver.max_iter > 0
            // +∞: no wall-clock limit (results independent of the host; iterations still capped).
            && self.solver.time_limit_s > 0.0
            && pos(self.solver.tol_gap)
            && pos(self.solver.tol_feas))
        {
            return Err(MpcError::Params("solver settings must be positive"));
        }
        Ok(())
    }

    /// Linearised rows per sample of the coupled form: one for the table plane, the collision
    /// pairs' rows; 0 = no coupled form.
    pub(super) fn coupled_rows(&self) -> usize {
        usize::from(self.table.is_some()) + self.collision.map_or(0, |c| c.rows_per_sample)
    }

    pub(super) fn h_ns(&self) -> u64 {
        // Validated to (0, 10) s, so the product fits in u64.
        (self.h_s * 1e9).round() as u64
    }

    /// [`Params::replan_s`] in ns (validated to `[1 ms, h]` before use; saturating otherwise).
    pub(super) fn replan_ns(&self) -> u64 {
        (self.replan_s * 1e9).round() as u64
    }
}
