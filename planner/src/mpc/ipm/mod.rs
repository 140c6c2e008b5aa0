//! A structure-exploiting primal–dual interior-point solver for the one-joint MP-TrajOpt SOCP
//! (module `problem`: the same variables, rows and cost; [`LimitFormulation::Bernstein`] only).
//!
//! Why hand-written: the per-joint problem is tiny (≈ 100 variables, ≈ 450 rows) and banded —
//! every inequality row (the boxes at the samples, the Bernstein control points of an interval,
//! the smooth-L1 cone) involves the variables of one sample only, and the FOH dynamics couple
//! neighbouring samples only. Clarabel solves it through a general sparse LDLᵀ of the whole KKT
//! matrix (symbolic structure, permutations, equilibration, a quasi-definite regularised
//! system), whose fixed cost per iteration dominates at this size (the mid-motion step of seven
//! joints took 6–7 ms, `benches/mpc.rs`). No available crate offers an interior-point method
//! for an SOCP with this stage structure, so the solver is written here: ≈ 600 lines of
//! fixed-size arithmetic, with Clarabel kept as the reference and the fallback.
//!
//! Method: infeasible-start primal–dual path following with Mehrotra's predictor–corrector
//! (affine direction, centring `σ = (1 − α_aff)³`, second-order correction; the residuals of
//! the combined step are reduced by `1 − σ`), step to 99 % of the boundary. Cones: the
//! non-negative orthant (scaling `s/z`) and one SOC(3) per sample (Nesterov–Todd scaling,
//! module `cone`). The Newton system is reduced to `[H Eᵀ; E 0]` with the block-diagonal stage
//! Hessians `H_k = P_k + A_kᵀ W_k⁻² A_k` (5×5) and solved through the block-tridiagonal Schur
//! complement `E H⁻¹ Eᵀ` (3×3 blocks) by a block Cholesky (module `kkt`): O(N) per iteration.
//! The initial point is the usual one of cone QP solvers (the regularised least-squares point
//! with `W = I`, shifted into the cones). All storage is allocated when the solver is built for
//! a horizon; a solve allocates nothing.
//!
//! Termination (the measures of Clarabel's settings, [`SolverSettings`]): primal residual
//! `max(‖Ex − d‖∞, ‖Ax + s − b‖∞) ≤ tol_feas · max(1, ‖b‖∞ + ‖x‖∞ + ‖s‖∞)`, dual residual
//! `‖Px + c + Eᵀy + Aᵀz‖∞ ≤ tol_feas · max(1, ‖c‖∞ + ‖x‖∞ + ‖y‖∞ + ‖z‖∞)`, and the duality gap
//! `|p − d| ≤ tol_gap` absolute or relative to `max(1, min(|p|, |d|))`. Anything else is a
//! [`BandedStatus`] other than `Solved`, and the caller solves the joint with Clarabel.

// Dense fixed-size kernels (Cholesky, triangular solves, the stage loops) index several arrays
// with one loop variable; the index form is the clearest statement of the algebra there.
#![allow(clippy::needless_range_loop)]

mod cone;
mod dense;
mod iterate;
mod kkt;
mod newton;
#[cfg(test)]
mod tests;

use super::problem::{JointData, SolverSettings, FUNNEL};
use cone::{jordan, jordan_div, margin, max_step, Nt};
use dense::{dot, mat_vec};
use kkt::{Kkt, StageHessian, NE, NV};

/// Shortest horizon the banded solver is used for. Below it the equality rows (3 per interval
/// and 3 of terminal rest on 4 variables per sample) fix every variable or are linearly
/// dependent (N = 2, 3), or leave a single point (N = 4): the feasible set has no interior in
/// those variables and the Schur complement `E H⁻¹ Eᵀ` is singular, so those steps (the last
/// ones of a motion, with the goal box imposed) go to Clarabel.
pub(crate) const BANDED_MIN_HORIZON: usize = 5;

/// Inequality pairs `lo ≤ gᵀ(q, q̇, q̈, u) ≤ hi` per sample: six Bernstein control points and
/// four boxes (module `problem`).
const PAIRS: usize = 10;
/// Fraction of the step to the cone boundary.
const STEP_FRACTION: f64 = 0.99;
/// Static regularisation of the stage Hessians, relative to their largest diagonal entry.
const REG: f64 = 1e-14;
/// The tolerances of [`SolverSettings`] are applied this much tighter: Clarabel measures them
/// on its equilibrated problem, this solver on the raw one, whose large tracking weights turn a
/// residual of the same size into a larger objective error.
const TOL_FACTOR: f64 = 0.3;
/// An iterate this large means the problem has no (bounded) solution.
const DIVERGED: f64 = 1e13;

/// How a banded solve ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BandedStatus {
    /// All three tolerances met.
    Solved,
    /// The iteration cap was hit with the primal residual converging.
    MaxIterations,
    /// A factorisation failed, the data was not finite, or the steps stalled.
    NumericalError,
    /// The iterates diverge or the primal residual does not converge: probably infeasible.
    InfeasibleSuspected,
}

#[derive(Clone, Copy, Debug, Default)]
struct Pair {
    g: [f64; 4],
    lo: f64,
    hi: f64,
}

/// One sample's rows: the inequality pairs and the cone `s ≥ sqrt((q − target)² + γ²)`.
#[derive(Clone, Copy, Debug, Default)]
struct Stage {
    pairs: [Pair; PAIRS],
    count: usize,
    target: f64,
    weight: f64,
    /// The right-hand side `b` of the stage's cone rows ([`b_of`]).
    b: Cones,
}

/// The data of one solve: samples `1..N−1` as stages, the coupling matrices of the dynamics.
pub(super) struct Problem {
    stages: Vec<Stage>,
    /// `[I −Γ2 0]`: a stage in the dynamics block into its sample.
    r: [[f64; NV]; NE],
    /// `[−Φ −Γ1 0]`: a stage in the dynamics block out of its sample.
    l: [[f64; NV]; NE],
    /// The terminal rest rows `q̇ = q̈ = u = 0`.
    t: [[f64; NV]; NE],
    /// Right-hand side of block 0: `Φ x_0 + Γ1 u_0`.
    d0: [f64; NE],
    /// Sample 0 `(q, q̇, q̈, u)`, fixed.
    x0: [f64; 4],
    gamma: f64,
    /// `‖b‖∞` (with `d`) and `‖c‖∞` for the termination measures.
    norm_b: f64,
    norm_c: f64,
}

impl Problem {
    /// The matrix through which stage `i` enters block `i + 1`.
    fn coupling(&self, i: usize) -> &[[f64; NV]; NE] {
        if i + 1 < self.stages.len() {
            &self.l
        } else {
            &self.t
        }
    }
}

/// Values per stage of the cone rows: the upper and lower row of every pair, the SOC(3).
#[derive(Clone, Copy, Debug, Default)]
struct Cones {
    hi: [f64; PAIRS],
    lo: [f64; PAIRS],
    soc: [f64; 3],
}

/// Primal–dual point (or direction): stage variables, equality multipliers, slacks, duals.
struct Point {
    x: Vec<[f64; NV]>,
    y: Vec<[f64; NE]>,
    s: Vec<Cones>,
    z: Vec<Cones>,
}

impl Point {
    fn new(m: usize) -> Point {
        Point {
            x: vec![[0.0; NV]; m],
            y: vec![[0.0; NE]; m + 1],
            s: vec![Cones::default(); m],
            z: vec![Cones::default(); m],
        }
    }
}

/// Residuals of the optimality conditions and what termination needs.
struct Residuals {
    rx: Vec<[f64; NV]>,
    ry: Vec<[f64; NE]>,
    rz: Vec<Cones>,
}

/// Per-stage scaling of an iteration: `z/s` of the pair rows and the SOC's NT scaling.
#[derive(Clone, Copy, Debug, Default)]
struct Scaling {
    d_hi: [f64; PAIRS],
    d_lo: [f64; PAIRS],
    /// `1/s` and `1/z` of the pair rows (steps and right-hand sides multiply by them).
    inv_s: Cones,
    inv_z: Cones,
    nt: Nt,
}

/// The banded solver of one horizon N, with all its storage.
pub(crate) struct BandedSolver {
    prob: Problem,
    pt: Point,
    aff: Point,
    dir: Point,
    res: Residuals,
    /// Right-hand sides of a Newton solve: `bx`, `by`, `bz`, `ds`.
    rhs: Residuals,
    ds: Vec<Cones>,
    /// Right-hand side of the reduced system per stage: variables, cone rows; the cone
    /// multipliers' step.
    red: Vec<[f64; NV]>,
    rc: Vec<[f64; 3]>,
    dc: Vec<[f64; 3]>,
    /// `b_z − W (λ \ d_s)` per stage during a Newton solve.
    rzp: Vec<Cones>,
    scal: Vec<Scaling>,
    hess: Vec<StageHessian>,
    kkt: Kkt,
    iterations: u32,
}

/// `A x` of a stage: `(gᵀx, −gᵀx)` per pair and `(−s, −q, 0)` for the cone.
fn a_x(st: &Stage, x: &[f64; NV]) -> Cones {
    let mut out = Cones::default();
    let x4 = [x[0], x[1], x[2], x[3]];
    for (p, pair) in st.pairs.iter().enumerate().take(st.count) {
        let v = dot(&pair.g, &x4);
        out.hi[p] = v;
        out.lo[p] = -v;
    }
    out.soc = [-x[4], -x[0], 0.0];
    out
}

/// `Aᵀ v` of a stage's pair rows only.
fn a_t_pairs(st: &Stage, v: &Cones) -> [f64; NV] {
    let mut out = [0.0; NV];
    for (p, pair) in st.pairs.iter().enumerate().take(st.count) {
        let c = v.hi[p] - v.lo[p];
        for (o, g) in out.iter_mut().zip(&pair.g) {
            *o += g * c;
        }
    }
    out
}

/// `Aᵀ v` of a stage.
fn a_t(st: &Stage, v: &Cones) -> [f64; NV] {
    let mut out = [0.0; NV];
    for (p, pair) in st.pairs.iter().enumerate().take(st.count) {
        let c = v.hi[p] - v.lo[p];
        for (o, g) in out.iter_mut().zip(&pair.g) {
            *o += g * c;
        }
    }
    out[4] -= v.soc[0];
    out[0] -= v.soc[1];
    out
}

/// `b` of a stage: `(hi, −lo)` per pair and `(0, −target, γ)` for the cone.
fn b_of(st: &Stage, gamma: f64) -> Cones {
    let mut out = Cones::default();
    for (p, pair) in st.pairs.iter().enumerate().take(st.count) {
        out.hi[p] = pair.hi;
        out.lo[p] = -pair.lo;
    }
    out.soc = [0.0, -st.target, gamma];
    out
}

/// `x ← x + α d` for cone vectors of `count` pairs.
fn axpy_cones(x: &mut Cones, a: f64, d: &Cones, count: usize) {
    for p in 0..count {
        x.hi[p] += a * d.hi[p];
        x.lo[p] += a * d.lo[p];
    }
    for (v, dv) in x.soc.iter_mut().zip(&d.soc) {
        *v += a * dv;
    }
}

/// Largest step keeping `x + α d` in the cones of a stage, with `inv` the reciprocals of `x`'s
/// pair rows.
fn cone_step(x: &Cones, inv: &Cones, d: &Cones, count: usize) -> f64 {
    let mut rate = 0.0f64;
    for p in 0..count {
        rate = rate.max(-d.hi[p] * inv.hi[p]).max(-d.lo[p] * inv.lo[p]);
    }
    let a = if rate > 0.0 {
        1.0 / rate
    } else {
        f64::INFINITY
    };
    a.min(max_step(&x.soc, &d.soc))
}

/// Largest `max(−x_i)` over the pair rows and `−(x₀ − ‖x₁‖)` of the cone: the shift that puts a
/// point on the boundary.
fn worst_margin(x: &Cones, count: usize) -> f64 {
    let mut w = -margin(&x.soc);
    for p in 0..count {
        w = w.max(-x.hi[p]).max(-x.lo[p]);
    }
    w
}

/// `max |v|` (plain comparisons: a NaN is caught by the divergence test of the caller).
fn max_abs<const K: usize>(v: &[[f64; K]]) -> f64 {
    let mut m = 0.0;
    for x in v.iter().flatten() {
        let a = x.abs();
        if a > m {
            m = a;
        }
    }
    m
}

fn max_abs_cones(v: &[Cones], stages: &[Stage]) -> f64 {
    let mut m = 0.0;
    for (c, st) in v.iter().zip(stages) {
        let n = st.count;
        for x in c.hi[..n].iter().chain(&c.lo[..n]).chain(&c.soc) {
            let a = x.abs();
            if a > m {
                m = a;
            }
        }
    }
    m
}

/// The termination measures of one iterate.
#[derive(Clone, Copy, Debug)]
struct Info {
    res_primal: f64,
    res_dual: f64,
    gap_abs: f64,
    gap_rel: f64,
    size: f64,
    /// No NaN or infinity in the iterate or its residuals.
    finite: bool,
}

impl Info {
    fn converged(&self, s: &SolverSettings) -> bool {
        let (feas, gap) = (s.tol_feas, s.tol_gap * TOL_FACTOR);
        self.res_primal <= feas
            && self.res_dual <= feas
            && (self.gap_abs <= gap || self.gap_rel <= gap)
    }
}

impl BandedSolver {
    /// The solver for horizon `n ≥ 2` (storage for `n − 1` stages).
    pub fn new(n: usize) -> BandedSolver {
        let m = n.max(2) - 1;
        let stage_cones = || vec![Cones::default(); m];
        let residuals = || Residuals {
            rx: vec![[0.0; NV]; m],
            ry: vec![[0.0; NE]; m + 1],
            rz: vec![Cones::default(); m],
        };
        BandedSolver {
            prob: Problem {
                stages: vec![Stage::default(); m],
                r: [[0.0; NV]; NE],
                l: [[0.0; NV]; NE],
                t: [
                    [0.0, 1.0, 0.0, 0.0, 0.0],
                    [0.0, 0.0, 1.0, 0.0, 0.0],
                    [0.0, 0.0, 0.0, 1.0, 0.0],
                ],
                d0: [0.0; NE],
                x0: [0.0; 4],
                gamma: 0.1,
                norm_b: 0.0,
                norm_c: 0.0,
            },
            pt: Point::new(m),
            aff: Point::new(m),
            dir: Point::new(m),
            res: residuals(),
            rhs: residuals(),
            ds: stage_cones(),
            red: vec![[0.0; NV]; m],
            rc: vec![[0.0; 3]; m],
            dc: vec![[0.0; 3]; m],
            rzp: stage_cones(),
            scal: vec![Scaling::default(); m],
            hess: vec![StageHessian::default(); m],
            kkt: Kkt::new(m),
            iterations: 0,
        }
    }

    /// Horizon N of this solver.
    pub fn n(&self) -> usize {
        self.prob.stages.len() + 1
    }

    /// Writes joint data (`problem::JointData`, the Bernstein rows) for sampling time `h` and
    /// smoothing `gamma`; `false` if the data is not finite or not of this horizon.
    pub fn load(&mut self, d: &JointData, h: f64, gamma: f64) -> bool {
        let n = self.n();
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        let lengths = [&d.q_lo, &d.q_hi, &d.target, &d.weight]
            .iter()
            .all(|v| v.len() == n);
        let scalars = [
            d.q_box.0, d.q_box.1, d.v_max, d.a_max, d.j_max, h, gamma, d.u0,
        ];
        if !(lengths
            && finite(&scalars)
            && finite(&d.x0)
            && [&d.q_lo, &d.q_hi, &d.target, &d.weight]
                .iter()
                .all(|v| finite(v)))
        {
            return false;
        }
        let (h2, h3) = (h * h, h * h * h);
        let g1 = [h3 / 8.0, h2 / 3.0, 0.5 * h];
        let g2 = [h3 / 24.0, h2 / 6.0, 0.5 * h];
        let p = &mut self.prob;
        p.r = [
            [1.0, 0.0, 0.0, -g2[0], 0.0],
            [0.0, 1.0, 0.0, -g2[1], 0.0],
            [0.0, 0.0, 1.0, -g2[2], 0.0],
        ];
        p.l = [
            [-1.0, -h, -0.5 * h2, -g1[0], 0.0],
            [0.0, -1.0, -h, -g1[1], 0.0],
            [0.0, 0.0, -1.0, -g1[2], 0.0],
        ];
        let [q0, v0, a0] = d.x0;
        p.x0 = [q0, v0, a0, d.u0];
        p.d0 = [
            q0 + h * v0 + 0.5 * h2 * a0 + g1[0] * d.u0,
            v0 + h * a0 + g1[1] * d.u0,
            a0 + g1[2] * d.u0,
        ];
        p.gamma = gamma;
        p.norm_b = max_abs(&[p.d0]);
        p.norm_c = 0.0;
        for (i, st) in p.stages.iter_mut().enumerate() {
            fill_stage(st, d, i + 1, n, h);
            st.b = b_of(st, gamma);
            p.norm_b = p.norm_b.max(max_abs_cones(
                std::slice::from_ref(&st.b),
                std::slice::from_ref(st),
            ));
            p.norm_c = p.norm_c.max(st.weight.abs());
        }
        true
    }

    /// Iterations of the last solve.
    pub fn iterations(&self) -> u32 {
        self.iterations
    }

    /// `(q, q̇, q̈, u)` per sample `0..N` of the last solve (sample 0: the initial condition).
    pub fn rows(&self) -> Vec<[f64; 4]> {
        std::iter::once(self.prob.x0)
            .chain(self.pt.x.iter().map(|x| [x[0], x[1], x[2], x[3]]))
            .collect()
    }

    /// The objective `Σ w_k s_k + Σ u_k²` of the last solve (with `u_0²`, as Clarabel's).
    #[cfg(test)]
    pub fn objective(&self) -> f64 {
        let u0 = self.prob.x0[3];
        u0 * u0
            + self
                .pt
                .x
                .iter()
                .zip(&self.prob.stages)
                .map(|(x, st)| x[3] * x[3] + st.weight * x[4])
                .sum::<f64>()
    }
}

/// Stage data of sample `k` (`1 ≤ k ≤ N − 1`): the interior Bernstein control points of interval
/// `k` (if `k < N − 1`) and the boxes at the sample, both tightened by the funnel, and the cone.
fn fill_stage(st: &mut Stage, d: &JointData, k: usize, n: usize, h: f64) {
    let (h2, h3) = (h * h, h * h * h);
    let inset = FUNNEL * k as f64;
    let scale = 1.0 - inset;
    let (lo, hi) = (d.q_box.0 + inset, d.q_box.1 - inset);
    let (v, a, j) = (d.v_max * scale, d.a_max * scale, d.j_max * scale);
    let pair = |g: [f64; 4], lo: f64, hi: f64| Pair { g, lo, hi };
    let mut rows = [Pair::default(); PAIRS];
    let mut count = 0;
    if k + 1 < n {
        for p in [
            pair([1.0, h / 4.0, 0.0, 0.0], lo, hi),
            pair([1.0, h / 2.0, h2 / 12.0, 0.0], lo, hi),
            pair([1.0, 0.75 * h, h2 / 4.0, h3 / 24.0], lo, hi),
            pair([0.0, 1.0, h / 3.0, 0.0], -v, v),
            pair([0.0, 1.0, 2.0 * h / 3.0, h2 / 6.0], -v, v),
            pair([0.0, 0.0, 1.0, h / 2.0], -a, a),
        ] {
            rows[count] = p;
            count += 1;
        }
    }
    let q_lo = d.q_lo.get(k).copied().unwrap_or(lo);
    let q_hi = d.q_hi.get(k).copied().unwrap_or(hi);
    for p in [
        pair([1.0, 0.0, 0.0, 0.0], q_lo, q_hi),
        pair([0.0, 1.0, 0.0, 0.0], -v, v),
        pair([0.0, 0.0, 1.0, 0.0], -a, a),
        pair([0.0, 0.0, 0.0, 1.0], -j, j),
    ] {
        rows[count] = p;
        count += 1;
    }
    st.pairs = rows;
    st.count = count;
    st.b = Cones::default();
    st.target = d.target.get(k).copied().unwrap_or(0.0);
    st.weight = d.weight.get(k).copied().unwrap_or(0.0);
}
