//! The planner's interface: construction, reset, targets, re-basing and one receding-horizon
//! step; its state for snapshots.

use super::*;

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
                contacts: 0,
                limits: params.limits,
            };
            let data = assemble(s, &[dummy_joint(n)], None, h, params.gamma);
            let banded = params.joint_solver == JointSolver::Banded
                && params.limits == LimitFormulation::Bernstein
                && n >= BANDED_MIN_HORIZON;
            let row = (0..DOF)
                .map(|_| {
                    let c = StructuredSolver::new(s, &data, &params.solver)?;
                    Ok((c, banded.then(|| BandedSolver::new(n))))
                })
                .collect::<Result<Vec<_>, _>>()
                .map_err(MpcError::Setup)?;
            joint_solvers.push(row);
            if params.coupled_rows() > 0 {
                let s = Structure {
                    n,
                    joints: DOF,
                    contacts: params.coupled_rows(),
                    limits: params.limits,
                };
                let joints: Vec<_> = (0..DOF).map(|_| dummy_joint(n)).collect();
                let data = assemble(
                    s,
                    &joints,
                    Some(&dummy_table(n, params.coupled_rows())),
                    h,
                    params.gamma,
                );
                coupled.push(
                    StructuredSolver::new(s, &data, &params.solver).map_err(MpcError::Setup)?,
                );
            }
        }
        let q0 = JointVector::zeros();
        let mut planner = Planner {
            params,
            h_ns,
            joints: JointPool::new(
                joint_solvers,
                params.threads,
                params.handoff_timeout_s,
                params.solver,
            )
            .map_err(MpcError::Setup)?,
            coupled,
            plan: Plan {
                segment: Segment::hold(1, 0, [0.0; DOF]),
                waypoint_index: None,
                goal_box: false,
            },
            next_t0_ns: 0,
            next_id: 1,
            horizon: None,
            check_limits: params.segment_limits(),
            refused: None,
            fallbacks: 0,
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

    pub(super) fn take_id(&mut self) -> u64 {
        let id = self.next_id;
        self.next_id = self.next_id.saturating_add(1);
        id
    }

    pub(super) fn check_config(&self, q: &JointVector) -> Result<(), MpcError> {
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

    /// Whether a tolerance box is imposed: then the next plan starts on a sample of the current
    /// one (the box's index is a sample of the current plan) and the step advances by h.
    fn boxes_imposed(hz: Option<&Horizon>) -> bool {
        hz.is_some_and(|h| h.k_w.is_some() || h.k_g.is_some())
    }

    /// How far a step with the horizon `hz` in effect advances the next start (ns):
    /// [`Params::replan_s`], or h while a tolerance box is imposed.
    fn advance_ns(&self, hz: Option<&Horizon>) -> u64 {
        if Self::boxes_imposed(hz) {
            self.h_ns
        } else {
            self.params.replan_ns()
        }
    }

    /// Number of whole sample intervals of the current plan before the next plan's start (the
    /// elapsed steps the reachability indices shift by; exact while a box is imposed, when
    /// starts are on the plan's grid).
    pub(super) fn elapsed_samples(&self) -> usize {
        let seg = &self.plan.segment;
        let k = self.next_t0_ns.saturating_sub(seg.t0_ns) / self.h_ns.max(1);
        usize::try_from(k).unwrap_or(usize::MAX)
    }

    /// The current plan sampled on the next plan's grid: its exact FOH state at `next_t0 + k h`
    /// up to and including the first of those times at or after its end, where it is at rest
    /// (the shifted previous plan, on which the reachability check and the linearisations run).
    /// On the plan's own grid these are its samples, bit for bit.
    pub(super) fn shifted_plan(&self) -> Vec<Sample> {
        let seg = &self.plan.segment;
        let end = seg.end_ns();
        let h = self.h_ns.max(1);
        let mut out = Vec::with_capacity(self.params.n_max + 1);
        let mut t = self.next_t0_ns;
        loop {
            out.push(seg.eval(t));
            if t >= end || out.len() > SEGMENT_CAPACITY {
                break;
            }
            t = t.saturating_add(h);
        }
        out
    }

    /// Moves the next plan's start to the later controller time `t0_ns` (ns): the next plan then
    /// starts from the current plan's state at `t0_ns` (what the controller runs then, at rest
    /// after the plan's end), so a late planner skips steps instead of losing the chain. Any
    /// later time is accepted, except that while a tolerance box is imposed it must be on the
    /// current plan's sample grid (the reachability indices are in that plan's coordinates;
    /// `step` shifts them by the elapsed samples).
    pub fn rebase(&mut self, t0_ns: u64) -> Result<(), MpcError> {
        if t0_ns < self.next_t0_ns {
            return Err(MpcError::Params("re-base start before the next start"));
        }
        let on_grid = t0_ns
            .saturating_sub(self.plan.segment.t0_ns)
            .is_multiple_of(self.h_ns.max(1));
        if Self::boxes_imposed(self.horizon.as_ref()) && !on_grid {
            return Err(MpcError::Params(
                "re-base start off the plan's sample grid while a tolerance box is imposed",
            ));
        }
        self.next_t0_ns = t0_ns;
        Ok(())
    }

    /// The state the next plan starts from: the current plan's exact state and jerk at the next
    /// t0 (a sample of it on its grid, the FOH interpolation between samples).
    pub fn next_initial_state(&self) -> Sample {
        self.plan.segment.eval(self.next_t0_ns)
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
        // The weights scale with σ: σ_moving while the targets move, σ when they stand still.
        let sigma = |m: &Option<TargetMotion>| {
            if m.is_some() {
                self.params.sigma_moving
            } else {
                self.params.sigma
            }
        };
        let scale = sigma(&motion) / sigma(&hz.motion);
        hz.w1 *= scale;
        hz.w2 *= scale;
        hz.motion = motion;
        Ok(())
    }

    /// One MPC iteration: plan from the current plan's state at the next t0 towards the targets.
    /// On success the new plan replaces the current one; on failure the current plan is kept (it
    /// ends at rest) and the error says why. Either way the clock advances, by
    /// [`Params::replan_s`] (by h while a tolerance box is imposed).
    pub fn step(&mut self) -> Result<StepReport, MpcError> {
        let mut hz = self.horizon.ok_or(MpcError::NoTargets)?;
        let start = self.elapsed_samples();
        let x0 = self.next_initial_state();
        let t0 = self.next_t0_ns;
        let guess = self.shifted_plan();
        let before = hz;
        // The advance if this step fails (the kept horizon stays in effect).
        self.next_t0_ns = t0.saturating_add(self.advance_ns(Some(&before)));
        let (split, promoted) = self.split(&mut hz, t0, start, &guess);
        let timer = Instant::now();
        self.fallbacks = 0;
        let (result, retried, used_split) = self.solve_or_retry(&mut hz, split, t0, &x0, &guess);
        let solve_time_s = timer.elapsed().as_secs_f64();
        let (rows, outcome, iterations, coupled) = match result {
            Ok(r) => r,
            Err(e) => return Err(self.keep_previous(&before, e)),
        };
        let data: Vec<JointData> = (0..DOF)
            .map(|j| self.joint_data(&hz, &used_split, &x0, j))
            .collect();
        let segment = match self.integrate_plan(t0, &x0, &rows, &data) {
            Ok(s) => s,
            Err(e) => return Err(self.keep_previous(&before, e)),
        };
        if let Err(why) = self.check_plan(&segment) {
            self.refused = Some(Box::new(segment));
            return Err(self.keep_previous(&before, MpcError::Check(why)));
        }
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
        self.next_t0_ns = t0.saturating_add(self.advance_ns(Some(&hz)));
        Ok(StepReport {
            outcome,
            solve_time_s,
            iterations,
            fallbacks: self.fallbacks,
            n: used_split.n,
            waypoint_index: used_split.k_w,
            goal_box: used_split.goal_box,
            coupled,
            retried,
            promoted,
            at_goal: self.at_goal(&hz, &x0),
            cost,
        })
    }

    /// A failed step: keeps the previous plan and the bookkeeping `before` the step, which is in
    /// that plan's coordinates; returns `e`. The next step shifts the indices by its start index
    /// in the kept plan (`split`), which counts the elapsed steps: shifting here as well would
    /// count this step twice and impose the goal box a step early, where the kept plan does not
    /// reach it (the retries then failed as infeasible).
    fn keep_previous(&mut self, before: &Horizon, e: MpcError) -> MpcError {
        self.horizon = Some(*before);
        e
    }

    /// The last plan the check before publishing refused ([`MpcError::Check`]), if any.
    pub fn refused_plan(&self) -> Option<&Segment> {
        self.refused.as_deref()
    }

    /// Solves the step's split; if that fails with a newly imposed tolerance box, once more
    /// without the new boxes. Returns the result, whether it retried, and the split it used.
    fn solve_or_retry(
        &mut self,
        hz: &mut Horizon,
        split: Split,
        t0: u64,
        x0: &Sample,
        guess: &[Sample],
    ) -> (Result<Solution, MpcError>, bool, Split) {
        let result = self.solve_split(hz, &split, x0, guess);
        if !(result.is_err() && (split.fresh_w || split.fresh_g)) {
            return (result, false, split);
        }
        // A newly imposed tolerance box may be unreachable after all (the crossing test of
        // Algorithm 2 is optimistic): solve again without the new boxes.
        if split.fresh_w {
            hz.k_w = None;
        }
        if split.fresh_g {
            hz.k_g = None;
        }
        let used_split = Split {
            t0_ns: t0,
            n: hz.k_g.map_or(self.params.n_max, |k| k + 1),
            k_w: hz.k_w,
            goal_box: hz.k_g.is_some(),
            fresh_w: false,
            fresh_g: false,
        };
        let result = self.solve_split(hz, &used_split, x0, guess);
        (result, true, used_split)
    }

    /// Whether the plan started at the goal, at rest: no waypoint left, every joint within its
    /// goal box (plus the slack of the re-integration), no velocity or acceleration.
    fn at_goal(&self, hz: &Horizon, x0: &Sample) -> bool {
        let p = &self.params;
        hz.waypoint.is_none()
            && x0
                .q
                .iter()
                .zip(hz.goal.iter())
                .all(|(q, g)| (q - g).abs() <= p.epsilon + AT_GOAL_SLACK)
            && x0.qd.iter().chain(x0.qdd.iter()).all(|v| v.abs() < 1e-6)
    }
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
