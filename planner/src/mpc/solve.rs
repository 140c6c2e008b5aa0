//! One step's solves: the split of the horizon, the per-joint data, the decoupled and the
//! coupled (table plane, collision pairs) SOCPs, and the re-integration of their jerks into the plan.

use super::*;

/// Placeholder data for building a structure (any consistent values; everything is updated).
pub(super) fn dummy_joint(n: usize) -> JointData {
    JointData {
        x0: [0.0; 3],
        u0: 0.0,
        q_lo: vec![-1.0; n],
        q_hi: vec![1.0; n],
        q_box: (-1.0, 1.0),
        v_max: 1.0,
        a_max: 1.0,
        j_max: 1.0,
        target: vec![0.0; n],
        weight: vec![1.0; n],
    }
}

pub(super) fn dummy_table(n: usize, rows: usize) -> TableData {
    TableData {
        grad: vec![[0.1; DOF]; (n - 1) * rows],
        rhs: vec![0.0; (n - 1) * rows],
        slack_weight: vec![1.0; (n - 1) * rows],
    }
}

/// The positions of a solution's samples `0..n` (rad), from per-joint rows `(q, q̇, q̈, u)`.
pub(super) fn sample_positions(rows: &[Vec<[f64; 4]>], n: usize) -> Vec<JointVector> {
    (0..n)
        .map(|k| {
            JointVector::from_iterator(rows.iter().map(|row| row.get(k).map_or(0.0, |v| v[0])))
        })
        .collect()
}

pub(super) fn rest_sample(q: &JointVector) -> Sample {
    let mut s = Sample::default();
    for (d, v) in s.q.iter_mut().zip(q.iter()) {
        *d = *v;
    }
    s
}

/// Joint `j`'s share of the paper's cost for the samples of `seg` (see [`StepReport::cost`]).
pub(super) fn plan_cost(d: &JointData, seg: &Segment, j: usize, gamma: f64) -> f64 {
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
pub(super) fn rest_is_optimal(d: &JointData) -> bool {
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
pub(super) fn first_reached(
    guess: &[Sample],
    target: &JointVector,
    eps: f64,
    start: usize,
) -> Option<usize> {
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
    /// Decides N, the waypoint index and the boxes of the next plan from the shifted current plan.
    pub(super) fn split(
        &self,
        hz: &mut Horizon,
        t0_ns: u64,
        shift: usize,
        guess: &[Sample],
    ) -> (Split, bool) {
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

    pub(super) fn joint_data(
        &self,
        hz: &Horizon,
        split: &Split,
        x0: &Sample,
        j: usize,
    ) -> JointData {
        let p = &self.params;
        let n = split.n;
        let lo = p.q_lower[j] + p.q_margin;
        let hi = p.q_upper[j] - p.q_margin;
        // The joint box narrows by the funnel per index (module `problem`).
        let inset = |k: usize| match p.limits {
            LimitFormulation::Bernstein => FUNNEL * k as f64,
            LimitFormulation::Samples => 0.0,
        };
        let mut q_lo: Vec<f64> = (0..n).map(|k| lo + inset(k)).collect();
        let mut q_hi: Vec<f64> = (0..n).map(|k| hi - inset(k)).collect();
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
            q_box: (lo, hi),
            v_max: p.qd_max[j] * p.limit_scale,
            a_max: p.qdd_max[j] * p.limit_scale,
            j_max: p.jerk_max[j] * p.limit_scale,
            target,
            weight,
        }
    }

    /// Solves the seven one-joint problems of horizon `n`; returns per-joint (q, q̇, q̈, u) rows.
    /// A joint whose rest trajectory is provably the optimum ([`rest_is_optimal`]) is not sent to
    /// the solver.
    pub(super) fn solve_decoupled(
        &mut self,
        n: usize,
        data: &[JointData],
    ) -> Result<Solved, MpcError> {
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
            let r = r.map_err(|e| match e {
                SetupError::HandoffTimeout => MpcError::WorkerTimeout(j),
                e => MpcError::Setup(e),
            })?;
            if !r.outcome.is_usable() {
                return Err(MpcError::Solve {
                    outcome: r.outcome,
                    joint: Some(j),
                });
            }
            if r.outcome.rank() > worst.rank() {
                worst = r.outcome;
            }
            self.fallbacks += u32::from(r.fallback);
            iters = iters.max(r.iterations);
            out.push(r.rows);
        }
        Ok((out, worst, iters))
    }

    /// Solves the coupled problem of horizon `n` once, with the table plane and the collision
    /// pairs linearised around `lin` (rad).
    fn solve_coupled_once(
        &mut self,
        n: usize,
        data: &[JointData],
        lin: &[JointVector],
    ) -> Result<Solved, MpcError> {
        let h = self.h_ns as f64 / 1e9;
        let td = self.linear_rows(n, lin);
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

    /// Solves the coupled problem of horizon `n` linearised around `lin` (rad); while a sample
    /// of the result is closer to an obstacle than the clearance (nonlinear distance), solves
    /// again linearised around that result, at most [`Collision::relinearisations`] times
    /// (sequential convex programming). Returns the last solution and the iterations of all.
    pub(super) fn solve_coupled(
        &mut self,
        n: usize,
        data: &[JointData],
        lin: &[JointVector],
    ) -> Result<Solved, MpcError> {
        let (mut rows, mut outcome, mut iters) = self.solve_coupled_once(n, data, lin)?;
        let extra = self.params.collision.map_or(0, |c| c.relinearisations);
        for _ in 0..extra {
            let sol = sample_positions(&rows, n);
            if !self.collision_short(&sol) {
                break;
            }
            let (r, o, i) = self.solve_coupled_once(n, data, &sol)?;
            rows = r;
            if o.rank() > outcome.rank() {
                outcome = o;
            }
            iters = iters.saturating_add(i);
        }
        Ok((rows, outcome, iters))
    }

    #[allow(clippy::type_complexity)]
    pub(super) fn solve_split(
        &mut self,
        hz: &Horizon,
        split: &Split,
        x0: &Sample,
        guess: &[Sample],
    ) -> Result<Solution, MpcError> {
        let data: Vec<JointData> = (0..DOF)
            .map(|j| self.joint_data(hz, split, x0, j))
            .collect();
        if self.params.coupled_rows() == 0 {
            let (r, o, i) = self.solve_decoupled(split.n, &data)?;
            return Ok((r, o, i, false));
        }
        let lin: Vec<JointVector> = (0..split.n)
            .map(|k| JointVector::from(guess.get(k).or(guess.last()).copied().unwrap_or(*x0).q))
            .collect();
        if !self.coupling_near(&lin) {
            let (r, o, i) = self.solve_decoupled(split.n, &data)?;
            let sol = sample_positions(&r, split.n);
            if !self.coupling_violated(&sol) {
                return Ok((r, o, i, false));
            }
            let (r, o, i) = self.solve_coupled(split.n, &data, &sol)?;
            return Ok((r, o, i, true));
        }
        let (r, o, i) = self.solve_coupled(split.n, &data, &lin)?;
        Ok((r, o, i, true))
    }

    /// Re-integrates the solver's jerks with the exact FOH model after restoring the terminal
    /// rest and the position boxes of `data` by a minimum-norm correction of the free jerks
    /// u_1..u_{N−2} (solver-residual size, [`correct_plan`]).
    pub(super) fn integrate_plan(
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
