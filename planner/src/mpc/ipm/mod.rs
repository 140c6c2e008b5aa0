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
//! a horizon; a solve allocates nothing. The non-negative rows of all stages are stored flat in
//! a fixed layout (boxes, then the interval's Bernstein pairs), so the element-wise work of an
//! iteration (scaling, complementarity, steps) runs as plain loops over all rows, and the rows'
//! matrices (`g` of the pairs, the couplings `R`, `L`, `T`) are applied without their structural
//! zeros.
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

/// Box pairs per sample (`q`, `q̇`, `q̈`, `u` at the sample) and Bernstein pairs per interval
/// (three position, two velocity and one acceleration control point, module `problem`).
const BOXES: usize = 4;
const BERN: usize = 6;
/// Non-negative rows of a stage with its interval's Bernstein pairs (every stage but the last)
/// and without. Layout of a stage's rows: the upper rows `gᵀx ≤ hi` of the boxes, their lower
/// rows `−gᵀx ≤ −lo`, then the same for the Bernstein pairs.
const FULL: usize = 2 * (BOXES + BERN);
const LAST: usize = 2 * BOXES;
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

/// The data of one solve: samples `1..N−1` as stages, the coupling matrices of the dynamics.
/// The non-negative rows of all stages are stored flat (stage `i` at `FULL · i`, layout at
/// [`FULL`]); each stage has one SOC(3) `s ≥ sqrt((q − target)² + γ²)` with the rows
/// `(−s, −q, 0) + s_c = (0, −target, γ)`.
pub(super) struct Problem {
    /// Stages (samples 1..N−1).
    m: usize,
    /// The Bernstein rows `g` of an interval (the same for every interval).
    bern: [[f64; 4]; BERN],
    /// `g gᵀ` of the Bernstein rows, lower triangle row by row.
    bern_gg: [[f64; 10]; BERN],
    /// `b` of the non-negative rows.
    b: Vec<f64>,
    target: Vec<f64>,
    weight: Vec<f64>,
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
    /// The non-negative rows of stage `i`.
    fn rows(&self, i: usize) -> std::ops::Range<usize> {
        let o = FULL * i;
        o..o + if i + 1 < self.m { FULL } else { LAST }
    }

    /// `b` of stage `i`'s cone rows.
    fn b_soc(&self, i: usize) -> [f64; 3] {
        [0.0, -self.target[i], self.gamma]
    }
}

/// Non-negative rows of `m` stages.
fn row_count(m: usize) -> usize {
    FULL * m.saturating_sub(1) + LAST
}

/// Primal–dual point (or direction): stage variables, equality multipliers, slacks and duals of
/// the non-negative rows (flat) and of the cones.
struct Point {
    x: Vec<[f64; NV]>,
    y: Vec<[f64; NE]>,
    s: Vec<f64>,
    z: Vec<f64>,
    sc: Vec<[f64; 3]>,
    zc: Vec<[f64; 3]>,
}

impl Point {
    fn new(m: usize) -> Point {
        Point {
            x: vec![[0.0; NV]; m],
            y: vec![[0.0; NE]; m + 1],
            s: vec![0.0; row_count(m)],
            z: vec![0.0; row_count(m)],
            sc: vec![[0.0; 3]; m],
            zc: vec![[0.0; 3]; m],
        }
    }
}

/// Residuals of the optimality conditions.
struct Residuals {
    rx: Vec<[f64; NV]>,
    ry: Vec<[f64; NE]>,
    rz: Vec<f64>,
    rzc: Vec<[f64; 3]>,
}

/// The scaling of an iteration: `z/s`, `1/s` and `1/z` of the non-negative rows (steps and
/// right-hand sides multiply by them) and each cone's NT scaling.
struct Scaling {
    d: Vec<f64>,
    inv_s: Vec<f64>,
    inv_z: Vec<f64>,
    nt: Vec<Nt>,
}

/// The banded solver of one horizon N, with all its storage.
pub(crate) struct BandedSolver {
    prob: Problem,
    pt: Point,
    aff: Point,
    dir: Point,
    res: Residuals,
    /// Equality right-hand side of a Newton solve.
    by: Vec<[f64; NE]>,
    /// `d_s` of a Newton solve (non-negative rows, cones).
    ds: Vec<f64>,
    dsc: Vec<[f64; 3]>,
    /// Work rows: `A Δx`, `W⁻² r'_z`.
    ax: Vec<f64>,
    wr: Vec<f64>,
    /// Right-hand side of the reduced system per stage: variables, cone rows; the cone
    /// multipliers' step.
    red: Vec<[f64; NV]>,
    rc: Vec<[f64; 3]>,
    dc: Vec<[f64; 3]>,
    /// `b_z − W (λ \ d_s)` of the non-negative rows during a Newton solve (the cones': `rc`).
    rzp: Vec<f64>,
    scal: Scaling,
    hess: Vec<StageHessian>,
    kkt: Kkt,
    iterations: u32,
}

// The Bernstein rows `g` (set in `BandedSolver::load`) have the zero pattern
// `[1 · 0 0] [1 · · 0] [1 · · ·] [0 1 · 0] [0 1 · ·] [0 0 1 ·]`: the products below skip the
// zeros and ones (which leaves every sum exactly as the dense one).

/// `A x` of a stage's non-negative rows (`out`: `FULL` or `LAST` rows).
fn a_x(g: &[[f64; 4]; BERN], x: &[f64; NV], out: &mut [f64]) {
    let (bx, rest) = out.split_at_mut(LAST);
    for k in 0..BOXES {
        bx[k] = x[k];
        bx[BOXES + k] = -x[k];
    }
    if rest.len() == 2 * BERN {
        let v = [
            x[0] + g[0][1] * x[1],
            x[0] + g[1][1] * x[1] + g[1][2] * x[2],
            x[0] + g[2][1] * x[1] + g[2][2] * x[2] + g[2][3] * x[3],
            x[1] + g[3][2] * x[2],
            x[1] + g[4][2] * x[2] + g[4][3] * x[3],
            x[2] + g[5][3] * x[3],
        ];
        for (p, v) in v.into_iter().enumerate() {
            rest[p] = v;
            rest[BERN + p] = -v;
        }
    }
}

/// `Aᵀ v` of a stage's non-negative rows (`v`: `FULL` or `LAST` rows).
fn a_t(g: &[[f64; 4]; BERN], v: &[f64]) -> [f64; NV] {
    let mut out = [0.0; NV];
    let (bx, rest) = v.split_at(LAST);
    if rest.len() == 2 * BERN {
        let mut c = [0.0; BERN];
        for (p, cp) in c.iter_mut().enumerate() {
            *cp = rest[p] - rest[BERN + p];
        }
        out[0] = c[0] + c[1] + c[2];
        out[1] = g[0][1] * c[0] + g[1][1] * c[1] + g[2][1] * c[2] + c[3] + c[4];
        out[2] = g[1][2] * c[1] + g[2][2] * c[2] + g[3][2] * c[3] + g[4][2] * c[4] + c[5];
        out[3] = g[2][3] * c[2] + g[4][3] * c[4] + g[5][3] * c[5];
    }
    for k in 0..BOXES {
        out[k] += bx[k] - bx[BOXES + k];
    }
    out
}

/// `t₀ + Σ_{p ∈ ps} w_p (g_p g_pᵀ)_e` over the pairs `ps` whose entry `e` is not zero.
fn hess_entry<const K: usize>(
    t0: f64,
    w: &[f64; BERN],
    gg: &[[f64; 10]; BERN],
    e: usize,
    ps: [usize; K],
) -> f64 {
    ps.iter().fold(t0, |t, &p| t + w[p] * gg[p][e])
}

/// The lower triangle (row by row) of `Σ_p w_p g_p g_pᵀ` over the Bernstein rows, plus `t`.
fn bern_hessian(t: &mut [f64; 10], w: &[f64; BERN], gg: &[[f64; 10]; BERN]) {
    *t = [
        hess_entry(t[0], w, gg, 0, [0, 1, 2]),
        hess_entry(t[1], w, gg, 1, [0, 1, 2]),
        hess_entry(t[2], w, gg, 2, [0, 1, 2, 3, 4]),
        hess_entry(t[3], w, gg, 3, [1, 2]),
        hess_entry(t[4], w, gg, 4, [1, 2, 3, 4]),
        hess_entry(t[5], w, gg, 5, [1, 2, 3, 4, 5]),
        hess_entry(t[6], w, gg, 6, [2]),
        hess_entry(t[7], w, gg, 7, [2, 4]),
        hess_entry(t[8], w, gg, 8, [2, 4, 5]),
        hess_entry(t[9], w, gg, 9, [2, 4, 5]),
    ];
}

/// `A x` of a stage's cone rows.
fn a_x_soc(x: &[f64; NV]) -> [f64; 3] {
    [-x[4], -x[0], 0.0]
}

/// `max(0, max −d/x)` over the rows, from the reciprocals `inv` of `x > 0`: the largest step
/// keeping `x + α d ≥ 0` is its reciprocal. (Four lanes: the row count is a multiple of four.)
fn orthant_rate(d: &[f64], inv: &[f64]) -> f64 {
    let mut lanes = [0.0f64; 4];
    for (dc, ic) in d.chunks_exact(4).zip(inv.chunks_exact(4)) {
        for ((l, dv), iv) in lanes.iter_mut().zip(dc).zip(ic) {
            let r = -dv * iv;
            if r > *l {
                *l = r;
            }
        }
    }
    let mut rate = lanes[0].max(lanes[1]).max(lanes[2].max(lanes[3]));
    for (dv, iv) in d
        .chunks_exact(4)
        .remainder()
        .iter()
        .zip(inv.chunks_exact(4).remainder())
    {
        rate = rate.max(-dv * iv);
    }
    rate
}

/// `max |v|` (plain comparisons: a NaN is caught by the divergence test of the caller; four
/// lanes).
fn max_abs_flat(v: &[f64]) -> f64 {
    let mut lanes = [0.0f64; 4];
    let chunks = v.chunks_exact(4);
    let rest = chunks.remainder();
    for c in chunks {
        for (l, x) in lanes.iter_mut().zip(c) {
            let a = x.abs();
            if a > *l {
                *l = a;
            }
        }
    }
    let mut m = lanes[0].max(lanes[1]).max(lanes[2].max(lanes[3]));
    for x in rest {
        let a = x.abs();
        if a > m {
            m = a;
        }
    }
    m
}

fn max_abs<const K: usize>(v: &[[f64; K]]) -> f64 {
    max_abs_flat(v.as_flattened())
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
        let rows = || vec![0.0; row_count(m)];
        BandedSolver {
            prob: Problem {
                m,
                bern: [[0.0; 4]; BERN],
                bern_gg: [[0.0; 10]; BERN],
                b: rows(),
                target: vec![0.0; m],
                weight: vec![0.0; m],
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
            res: Residuals {
                rx: vec![[0.0; NV]; m],
                ry: vec![[0.0; NE]; m + 1],
                rz: rows(),
                rzc: vec![[0.0; 3]; m],
            },
            by: vec![[0.0; NE]; m + 1],
            ds: rows(),
            dsc: vec![[0.0; 3]; m],
            ax: rows(),
            wr: rows(),
            red: vec![[0.0; NV]; m],
            rc: vec![[0.0; 3]; m],
            dc: vec![[0.0; 3]; m],
            rzp: rows(),
            scal: Scaling {
                d: rows(),
                inv_s: rows(),
                inv_z: rows(),
                nt: vec![Nt::default(); m],
            },
            hess: vec![StageHessian::default(); m],
            kkt: Kkt::new(m),
            iterations: 0,
        }
    }

    /// Horizon N of this solver.
    pub fn n(&self) -> usize {
        self.prob.m + 1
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
        p.bern = [
            [1.0, h / 4.0, 0.0, 0.0],
            [1.0, h / 2.0, h2 / 12.0, 0.0],
            [1.0, 0.75 * h, h2 / 4.0, h3 / 24.0],
            [0.0, 1.0, h / 3.0, 0.0],
            [0.0, 1.0, 2.0 * h / 3.0, h2 / 6.0],
            [0.0, 0.0, 1.0, h / 2.0],
        ];
        for (gg, g) in p.bern_gg.iter_mut().zip(&p.bern) {
            let mut e = 0;
            for r in 0..4 {
                for c in 0..=r {
                    gg[e] = g[r] * g[c];
                    e += 1;
                }
            }
        }
        let [q0, v0, a0] = d.x0;
        p.x0 = [q0, v0, a0, d.u0];
        p.d0 = [
            q0 + h * v0 + 0.5 * h2 * a0 + g1[0] * d.u0,
            v0 + h * a0 + g1[1] * d.u0,
            a0 + g1[2] * d.u0,
        ];
        p.gamma = gamma;
        for i in 0..p.m {
            let rows = p.rows(i);
            fill_stage(&mut p.b[rows], d, i + 1);
            p.target[i] = d.target[i + 1];
            p.weight[i] = d.weight[i + 1];
        }
        p.norm_b = max_abs(&[p.d0])
            .max(max_abs_flat(&p.b))
            .max(max_abs_flat(&p.target))
            .max(gamma.abs());
        p.norm_c = max_abs_flat(&p.weight);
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
                .zip(&self.prob.weight)
                .map(|(x, w)| x[3] * x[3] + w * x[4])
                .sum::<f64>()
    }
}

/// `b` of the non-negative rows of sample `k` (`1 ≤ k ≤ N − 1`, `b`: `FULL` or `LAST` rows):
/// the boxes at the sample and the interior Bernstein control points of interval `k` (if it is
/// not the last sample), both tightened by the funnel.
fn fill_stage(b: &mut [f64], d: &JointData, k: usize) {
    let inset = FUNNEL * k as f64;
    let scale = 1.0 - inset;
    let (lo, hi) = (d.q_box.0 + inset, d.q_box.1 - inset);
    let (v, a, j) = (d.v_max * scale, d.a_max * scale, d.j_max * scale);
    let (bx, rest) = b.split_at_mut(LAST);
    let q_lo = d.q_lo.get(k).copied().unwrap_or(lo);
    let q_hi = d.q_hi.get(k).copied().unwrap_or(hi);
    bx.copy_from_slice(&[q_hi, v, a, j, -q_lo, v, a, j]);
    if rest.len() == 2 * BERN {
        rest.copy_from_slice(&[hi, hi, hi, v, v, a, -lo, -lo, -lo, v, v, a]);
    }
}
