//! The Newton system of one interior-point iteration, factorised by stage.
//!
//! Unknowns: the stage variables `z_k = (q, q̇, q̈, u, s)` of the samples `k = 1..N−1` (sample 0
//! is fixed by the initial condition and eliminated) and the multipliers of the equality blocks
//! `b = 0..N−1` (block `b < N−1`: the FOH dynamics from sample `b` to `b + 1`; block `N − 1`:
//! the terminal rest). Stage `i` (sample `i + 1`) enters block `i` through `R = [I −Γ2 0]` and
//! block `i + 1` through `L = [−Φ −Γ1 0]` (the terminal rows `T` for the last stage), so with the
//! block-diagonal stage Hessians `H_i = P_i + A_iᵀ W_i⁻² A_i` the reduced system
//! `[H Eᵀ; E 0]` has the block-tridiagonal Schur complement `S = E H⁻¹ Eᵀ` (3×3 blocks):
//! `S_bb = R H_b⁻¹ Rᵀ + L_{b−1} H_{b−1}⁻¹ L_{b−1}ᵀ`, `S_{b,b+1} = R H_b⁻¹ L_bᵀ`. It is factorised
//! by a block Cholesky (`S = 𝓛 𝓛ᵀ`, 𝓛 block lower bidiagonal): O(N) work and storage.
//!
//! `H_i⁻¹` is applied through the stage's quasi-definite system
//! `[P + A_nᵀ D A_n, A_cᵀ; A_c, −W_c²]` (8×8 with the cone's multipliers) instead of the
//! condensed 5×5 `H_i`: near the optimum the cone's `W_c⁻²` has eigenvalues ~10¹¹ and ~1, and
//! condensing it (`A_cᵀ W_c⁻² A_c`, and `W_c⁻²` times the right-hand side) loses the small
//! curvature along the cone's surface to rounding, which stalled the iteration short of the
//! tolerances. The 8×8 system is eliminated in a fixed order with closed-form pivots
//! ([`StageFactor`]), down to a 4×4 Cholesky `L₄ L₄ᵀ`. The non-negative rows (`D = z/s`,
//! diagonal) are condensed. The couplings involve `(q, q̇, q̈, u)` only, on which the stage
//! system's inverse is `M = (L₄ L₄ᵀ)⁻¹` (the cone's multipliers and `s` follow from `x₀` alone),
//! so the Schur blocks are the Gram products `(L₄⁻¹ Aᵀ)ᵀ (L₄⁻¹ Bᵀ)` of the coupling rows.

use super::dense::{backward, chol, forward, mat_t_vec, mat_vec};
use super::Problem;

/// Variables per stage: q, q̇, q̈, u, s.
pub(super) const NV: usize = 5;
/// Rows per equality block.
pub(super) const NE: usize = 3;
/// Unknowns of a stage's system: the variables and the cone's three multipliers.
const NK: usize = NV + 3;

type M3 = [[f64; NE]; NE];

/// A stage's system: the condensed non-negative part on `(q, q̇, q̈, u)` (lower triangle,
/// regularised) and the cone's NT scaling point `w̄` and `η` (`W = η W̄(w̄)`).
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct StageHessian {
    pub h4: [[f64; 4]; 4],
    pub wbar: [f64; 3],
    pub eta: f64,
}

/// The elimination of a stage's system
/// `H4 x − ζ₁ e_q = r₄`, `−ζ₀ = r_s`, `−s − (W²ζ)₀ = c₀`, `−q − (W²ζ)₁ = c₁`, `−(W²ζ)₂ = c₂`
/// in the order `ζ₀` (from the `s` row), `ζ₂`, `ζ₁`, then the 4×4 `H4 + e_q e_qᵀ/σ₁` by
/// Cholesky, `s` last. Every pivot and Schur complement is in closed form in `w̄`:
/// `σ₁ = (W²)₁₁ − (W²)₁₂²/(W²)₂₂ = η² (1 + 2w̄₁² + 2w̄₂²)/(1 + 2w̄₂²)`, and the coefficient of
/// `ζ₀` after eliminating `ζ₂`, `τ = (W²)₁₀ − (W²)₁₂(W²)₂₀/(W²)₂₂ = 2η² w̄₀w̄₁/(1 + 2w̄₂²)`.
#[derive(Clone, Copy, Debug, Default)]
struct StageFactor {
    l4: [[f64; 4]; 4],
    w2: [[f64; 3]; 3],
    /// `1/σ₁`.
    inv_sigma1: f64,
    tau: f64,
    /// `(W²)₁₂ / (W²)₂₂`.
    rho: f64,
    /// `1/(W²)₂₂`.
    inv_m22: f64,
    /// `(s, ζ₁, ζ₂)` of the solution for a right-hand side on `(q, q̇, q̈, u)` only, per unit of
    /// its `x₀` (then `κ = 0` and `ζ₀ = 0`).
    tail: [f64; 3],
}

impl StageFactor {
    /// Factorises `h` into `self`; `false` if it is singular.
    fn factor(&mut self, h: &StageHessian) -> bool {
        let [w0, w1, w2] = h.wbar;
        let e2 = h.eta * h.eta;
        let d2 = 1.0 + 2.0 * w2 * w2;
        let mut m = [[0.0; 3]; 3];
        for (r, row) in m.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = e2 * 2.0 * h.wbar[r] * h.wbar[c];
            }
            row[r] += e2;
        }
        m[0][0] = e2 * (1.0 + 2.0 * (w1 * w1 + w2 * w2));
        let sigma1 = e2 * (1.0 + 2.0 * (w1 * w1 + w2 * w2)) / d2;
        if !(sigma1 > 0.0 && sigma1.is_finite()) {
            return false;
        }
        self.l4 = h.h4;
        self.l4[0][0] += 1.0 / sigma1;
        let inv_m22 = 1.0 / m[2][2];
        let inv_sigma1 = 1.0 / sigma1;
        let z1 = -inv_sigma1;
        let z2 = -(m[2][1] * z1) * inv_m22;
        let tail = [-(m[0][1] * z1 + m[0][2] * z2), z1, z2];
        self.w2 = m;
        self.inv_sigma1 = inv_sigma1;
        self.tau = 2.0 * e2 * w0 * w1 / d2;
        self.rho = 2.0 * w1 * w2 / d2;
        self.inv_m22 = inv_m22;
        self.tail = tail;
        chol(&mut self.l4)
    }

    /// `[x; ζ]` with `K [x; ζ] = [r; c]` (the equations of [`StageFactor`]).
    fn solve(&self, r: &[f64; NV], c: &[f64; 3]) -> [f64; NK] {
        let m = &self.w2;
        let z0 = -r[4];
        let kappa = c[1] + self.tau * z0 - self.rho * c[2];
        let mut x = [r[0] - kappa * self.inv_sigma1, r[1], r[2], r[3]];
        forward(&self.l4, &mut x);
        backward(&self.l4, &mut x);
        let z1 = -(x[0] + kappa) * self.inv_sigma1;
        let z2 = -(c[2] + m[2][0] * z0 + m[2][1] * z1) * self.inv_m22;
        let s = -c[0] - (m[0][0] * z0 + m[0][1] * z1 + m[0][2] * z2);
        [x[0], x[1], x[2], x[3], s, z0, z1, z2]
    }
}

/// Right-hand sides of a reduced solve: per stage the variables' and the cone rows', per block
/// the equalities'.
pub(super) type Rhs<'a> = (&'a [[f64; NV]], &'a [[f64; 3]], &'a [[f64; NE]]);

type M4 = [[f64; 4]; 4];
/// A coupling matrix without its (zero) column of `s`.
pub(super) type C4 = [[f64; 4]; NE];

/// The first four columns of a coupling matrix.
pub(super) fn c4(a: &[[f64; NV]; NE]) -> C4 {
    a.map(|r| [r[0], r[1], r[2], r[3]])
}

/// `G = L₄⁻¹ Aᵀ` for a coupling matrix `A` (stored by columns: row `j` is `L₄⁻¹` times row `j`
/// of `A`); then `A M Bᵀ = Gᵀ_A G_B` with `M = (L₄ L₄ᵀ)⁻¹`.
fn l_inv_at(l4: &M4, a: &C4) -> C4 {
    a.map(|mut row| {
        forward(l4, &mut row);
        row
    })
}

/// `Gᵀ_A G_B` from the columns of `G_A` and `G_B`.
fn gram(ga: &C4, gb: &C4) -> M3 {
    let mut out = [[0.0; NE]; NE];
    for (o, a) in out.iter_mut().zip(ga) {
        for (oc, b) in o.iter_mut().zip(gb) {
            *oc = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
        }
    }
    out
}

/// The lower triangle of `Gᵀ G` (the upper one is left zero: only the lower is read).
fn gram_lower(g: &C4) -> M3 {
    let mut out = [[0.0; NE]; NE];
    for (r, (o, a)) in out.iter_mut().zip(g).enumerate() {
        for (oc, b) in o.iter_mut().zip(g).take(r + 1) {
            *oc = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
        }
    }
    out
}

/// `a += b` on the lower triangle.
fn add_lower(a: &mut M3, b: &M3) {
    for (r, (ar, br)) in a.iter_mut().zip(b).enumerate() {
        for (x, y) in ar.iter_mut().zip(br).take(r + 1) {
            *x += y;
        }
    }
}

/// The factorisation of one iteration's reduced system (preallocated for a horizon).
pub(super) struct Kkt {
    lh: Vec<StageFactor>,
    /// Diagonal blocks of `S`, then their Cholesky factors.
    sd: Vec<M3>,
    /// `S_{b,b+1}`, then `C_{b+1}ᵀ = L_b⁻¹ S_{b,b+1}` (the sub-diagonal of 𝓛, transposed).
    so: Vec<M3>,
    /// Work vectors: the stage solution of the right-hand side, the Schur right-hand side.
    v: Vec<[f64; NK]>,
    w: Vec<[f64; NE]>,
}

impl Kkt {
    pub fn new(stages: usize) -> Kkt {
        Kkt {
            lh: vec![StageFactor::default(); stages],
            sd: vec![[[0.0; NE]; NE]; stages + 1],
            so: vec![[[0.0; NE]; NE]; stages],
            v: vec![[0.0; NK]; stages],
            w: vec![[0.0; NE]; stages + 1],
        }
    }

    /// Factorises with the stage systems `hess[i]`. `false` if a stage system is singular or a
    /// Schur block is not positive definite.
    pub fn factor(&mut self, prob: &Problem, hess: &[StageHessian]) -> bool {
        let m = prob.m;
        let r4 = c4(&prob.r);
        let (l4, t4) = (c4(&prob.l), c4(&prob.t));
        self.sd[0] = [[0.0; NE]; NE];
        for (i, h) in hess.iter().enumerate().take(m) {
            let f = &mut self.lh[i];
            if !f.factor(h) {
                return false;
            }
            let lmat = if i + 1 < m { &l4 } else { &t4 };
            let gr = l_inv_at(&f.l4, &r4);
            let gl = l_inv_at(&f.l4, lmat);
            add_lower(&mut self.sd[i], &gram_lower(&gr));
            self.sd[i + 1] = gram_lower(&gl);
            self.so[i] = gram(&gr, &gl);
        }
        self.factor_schur(m)
    }

    /// Block Cholesky of the tridiagonal `S` with `m + 1` blocks.
    fn factor_schur(&mut self, m: usize) -> bool {
        if !chol(&mut self.sd[0]) {
            return false;
        }
        for b in 1..=m {
            // C_bᵀ = L_{b−1}⁻¹ S_{b−1,b}, column by column.
            let lprev = self.sd[b - 1];
            let so = &mut self.so[b - 1];
            for c in 0..NE {
                let mut col = [so[0][c], so[1][c], so[2][c]];
                forward(&lprev, &mut col);
                for (r, v) in col.into_iter().enumerate() {
                    so[r][c] = v;
                }
            }
            // S_bb − C_b C_bᵀ.
            let ct = *so;
            let d = &mut self.sd[b];
            for a in 0..NE {
                for c in 0..=a {
                    d[a][c] -= ct[0][a] * ct[0][c] + ct[1][a] * ct[1][c] + ct[2][a] * ct[2][c];
                }
            }
            if !chol(d) {
                return false;
            }
        }
        true
    }

    /// Solves the Newton system reduced to `[K_i, Eᵀ; E, 0]`: stage right-hand sides `rx`
    /// (variables) and `rc` (the cone rows), equality right-hand side `ry`; writes the variable
    /// steps `dx`, the cone multiplier steps `dc` and the equality multiplier steps `dy`.
    pub fn solve(
        &mut self,
        prob: &Problem,
        (rx, rc, ry): Rhs<'_>,
        dx: &mut [[f64; NV]],
        dc: &mut [[f64; 3]],
        dy: &mut [[f64; NE]],
    ) {
        let m = prob.m;
        for ((v, f), (r, c)) in self.v.iter_mut().zip(&self.lh).zip(rx.iter().zip(rc)) {
            *v = f.solve(r, c);
        }
        let (r4, l4) = (c4(&prob.r), c4(&prob.l));
        // S dy = E H⁻¹ rx − ry, forward through 𝓛.
        for b in 0..=m {
            let mut r = ry[b].map(|v| -v);
            if b < m {
                add_vec(&mut r, &apply_r(&r4, &self.v[b]));
            }
            if b >= 1 {
                let v = &self.v[b - 1];
                let lv = if b < m {
                    apply_l(&l4, v)
                } else {
                    [v[1], v[2], v[3]]
                };
                add_vec(&mut r, &lv);
                let cw = mat_t_vec(&self.so[b - 1], &self.w[b - 1]);
                for (x, c) in r.iter_mut().zip(cw) {
                    *x -= c;
                }
            }
            forward(&self.sd[b], &mut r);
            self.w[b] = r;
        }
        // Backward through 𝓛ᵀ.
        for b in (0..=m).rev() {
            let mut r = self.w[b];
            if b < m {
                let cy = mat_vec(&self.so[b], &dy[b + 1]);
                for (x, c) in r.iter_mut().zip(cy) {
                    *x -= c;
                }
            }
            backward(&self.sd[b], &mut r);
            dy[b] = r;
        }
        // Stage steps: v − K⁻¹ Eᵀ dy, with Eᵀ dy = R₄ᵀ dy_i + L₄ᵀ dy_{i+1} on (q, q̇, q̈, u).
        for i in 0..m {
            let (a, b) = (&dy[i], &dy[i + 1]);
            let lb = if i + 1 < m {
                apply_l_t(&l4, b)
            } else {
                [0.0, b[0], b[1], b[2]]
            };
            let mut u = [
                a[0] + lb[0],
                a[1] + lb[1],
                a[2] + lb[2],
                r4[0][3] * a[0] + r4[1][3] * a[1] + r4[2][3] * a[2] + lb[3],
            ];
            let f = &self.lh[i];
            forward(&f.l4, &mut u);
            backward(&f.l4, &mut u);
            let (mu, tail) = (u, f.tail);
            let v = &self.v[i];
            dx[i] = [
                v[0] - mu[0],
                v[1] - mu[1],
                v[2] - mu[2],
                v[3] - mu[3],
                v[4] - mu[0] * tail[0],
            ];
            dc[i] = [v[5], v[6] - mu[0] * tail[1], v[7] - mu[0] * tail[2]];
        }
    }
}

// The coupling matrices on a stage solution's `(q, q̇, q̈, u)` without their structural zeros
// and ones (set in `BandedSolver::load`; the sums are those of the dense products):
// `R = [I −Γ2]`, `L = [−Φ −Γ1]` with `Φ` unit upper triangular, the terminal `T = [0 I]`.

/// `R v`.
pub(super) fn apply_r<const N: usize>(r: &C4, v: &[f64; N]) -> [f64; NE] {
    [
        v[0] + r[0][3] * v[3],
        v[1] + r[1][3] * v[3],
        v[2] + r[2][3] * v[3],
    ]
}

/// `L v`.
pub(super) fn apply_l<const N: usize>(l: &C4, v: &[f64; N]) -> [f64; NE] {
    [
        -v[0] + l[0][1] * v[1] + l[0][2] * v[2] + l[0][3] * v[3],
        -v[1] + l[1][2] * v[2] + l[1][3] * v[3],
        -v[2] + l[2][3] * v[3],
    ]
}

/// `Lᵀ b`.
pub(super) fn apply_l_t(l: &C4, b: &[f64; NE]) -> [f64; 4] {
    [
        -b[0],
        l[0][1] * b[0] - b[1],
        l[0][2] * b[0] + l[1][2] * b[1] - b[2],
        l[0][3] * b[0] + l[1][3] * b[1] + l[2][3] * b[2],
    ]
}

fn add_vec<const K: usize>(a: &mut [f64; K], b: &[f64; K]) {
    for (x, y) in a.iter_mut().zip(b) {
        *x += y;
    }
}
