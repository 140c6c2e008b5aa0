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
//! `H_i⁻¹` is applied through the stage's 8×8 quasi-definite system
//! `[P + A_nᵀ D A_n, A_cᵀ; A_c, −W_c²]` (LU with partial pivoting) instead of the condensed
//! 5×5 `H_i`: near the optimum the cone's `W_c⁻²` has eigenvalues ~10¹¹ and ~1, and condensing
//! it (`A_cᵀ W_c⁻² A_c`, and `W_c⁻²` times the right-hand side) loses the small curvature
//! along the cone's surface to rounding, which stalled the iteration short of the tolerances.
//! The non-negative rows (`D = z/s`, diagonal) are condensed.

use super::dense::{backward, chol, forward, lu, lu_solve, mat_t_vec, mat_vec};
use super::Problem;

/// Variables per stage: q, q̇, q̈, u, s.
pub(super) const NV: usize = 5;
/// Rows per equality block.
pub(super) const NE: usize = 3;
/// Unknowns of a stage's system: the variables and the cone's three multipliers.
const NK: usize = NV + 3;

type M3 = [[f64; NE]; NE];
type MK = [[f64; NK]; NK];
/// Three stage solutions: the stage system applied to the three rows of a coupling matrix.
type Y = [[f64; NK]; NE];

/// A stage's system: the condensed non-negative part on `(q, q̇, q̈, u)` (lower triangle) and
/// the cone's `W²`.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct StageHessian {
    pub h4: [[f64; 4]; 4],
    pub w2: [[f64; 3]; 3],
    /// Regularisation of the `s` diagonal and of `−W²`.
    pub reg: f64,
}

impl StageHessian {
    /// The 8×8 matrix in the order `(q, q̇, q̈, u, s, ζ₀, ζ₁, ζ₂)`; cone rows `(−s, −q, 0)`.
    fn matrix(&self) -> MK {
        let mut k = [[0.0; NK]; NK];
        for r in 0..4 {
            for c in 0..=r {
                k[r][c] = self.h4[r][c];
                k[c][r] = self.h4[r][c];
            }
        }
        k[4][4] = self.reg;
        // A_c: ζ₀ row −e_s, ζ₁ row −e_q.
        for (r, var) in [(5, 4), (6, 0)] {
            k[r][var] = -1.0;
            k[var][r] = -1.0;
        }
        for r in 0..3 {
            for c in 0..3 {
                k[5 + r][5 + c] = -self.w2[r][c];
            }
            k[5 + r][5 + r] -= self.reg;
        }
        k
    }
}

#[derive(Clone, Copy, Debug, Default)]
struct StageFactor {
    lu: MK,
    perm: [usize; NK],
}

impl StageFactor {
    fn of(h: &StageHessian) -> Option<StageFactor> {
        let mut f = StageFactor {
            lu: h.matrix(),
            perm: [0; NK],
        };
        lu(&mut f.lu, &mut f.perm).then_some(f)
    }

    /// `[x; ζ]` with `K [x; ζ] = [r; c]`.
    fn solve(&self, r: &[f64; NV], c: &[f64; 3]) -> [f64; NK] {
        let mut b = [r[0], r[1], r[2], r[3], r[4], c[0], c[1], c[2]];
        lu_solve(&self.lu, &self.perm, &mut b);
        b
    }
}

fn head(v: &[f64; NK]) -> [f64; NV] {
    [v[0], v[1], v[2], v[3], v[4]]
}

/// The factorisation of one iteration's reduced system (preallocated for a horizon).
pub(super) struct Kkt {
    lh: Vec<StageFactor>,
    /// The stage system applied to `[Rᵀ; 0]` (row `j`: row `j` of `R`).
    yr: Vec<Y>,
    /// The stage system applied to `[Lᵀ; 0]` (or `[Tᵀ; 0]` for the last stage).
    yl: Vec<Y>,
    /// Diagonal blocks of `S`, then their Cholesky factors.
    sd: Vec<M3>,
    /// `S_{b,b+1}`, then `C_{b+1}ᵀ = L_b⁻¹ S_{b,b+1}` (the sub-diagonal of 𝓛, transposed).
    so: Vec<M3>,
    /// Work vectors: the stage solution of the right-hand side, the Schur right-hand side.
    v: Vec<[f64; NK]>,
    w: Vec<[f64; NE]>,
}

/// The 3×3 block `A H⁻¹ Bᵀ` from `A` and `Y = H⁻¹ Bᵀ` (variable part).
fn couple(a: &[[f64; NV]; NE], y: &Y) -> M3 {
    let mut out = [[0.0; NE]; NE];
    for (o, ar) in out.iter_mut().zip(a) {
        for (oc, yc) in o.iter_mut().zip(y) {
            *oc = ar.iter().zip(yc).map(|(p, q)| p * q).sum();
        }
    }
    out
}

impl Kkt {
    pub fn new(stages: usize) -> Kkt {
        Kkt {
            lh: vec![StageFactor::default(); stages],
            yr: vec![[[0.0; NK]; NE]; stages],
            yl: vec![[[0.0; NK]; NE]; stages],
            sd: vec![[[0.0; NE]; NE]; stages + 1],
            so: vec![[[0.0; NE]; NE]; stages],
            v: vec![[0.0; NK]; stages],
            w: vec![[0.0; NE]; stages + 1],
        }
    }

    /// Factorises with the stage systems `hess[i]`. `false` if a stage system is singular or a
    /// Schur block is not positive definite.
    pub fn factor(&mut self, prob: &Problem, hess: &[StageHessian]) -> bool {
        let m = prob.stages.len();
        for s in self.sd.iter_mut() {
            *s = [[0.0; NE]; NE];
        }
        for i in 0..m {
            let Some(h) = StageFactor::of(&hess[i]) else {
                return false;
            };
            let lmat = prob.coupling(i);
            for (yj, rj) in self.yr[i].iter_mut().zip(&prob.r) {
                *yj = h.solve(rj, &[0.0; 3]);
            }
            for (yj, lj) in self.yl[i].iter_mut().zip(lmat) {
                *yj = h.solve(lj, &[0.0; 3]);
            }
            self.lh[i] = h;
            add(&mut self.sd[i], &couple(&prob.r, &self.yr[i]));
            add(&mut self.sd[i + 1], &couple(lmat, &self.yl[i]));
            self.so[i] = couple(&prob.r, &self.yl[i]);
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
                    d[a][c] -= (0..NE).map(|k| ct[k][a] * ct[k][c]).sum::<f64>();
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
        (rx, rc, ry): (&[[f64; NV]], &[[f64; 3]], &[[f64; NE]]),
        dx: &mut [[f64; NV]],
        dc: &mut [[f64; 3]],
        dy: &mut [[f64; NE]],
    ) {
        let m = prob.stages.len();
        for i in 0..m {
            self.v[i] = self.lh[i].solve(&rx[i], &rc[i]);
        }
        // S dy = E H⁻¹ rx − ry, forward through 𝓛.
        for b in 0..=m {
            let mut r = ry[b].map(|v| -v);
            if b < m {
                add_vec(&mut r, &mat_vec(&prob.r, &head(&self.v[b])));
            }
            if b >= 1 {
                add_vec(&mut r, &mat_vec(prob.coupling(b - 1), &head(&self.v[b - 1])));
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
        for i in 0..m {
            let mut x = self.v[i];
            for (yj, d) in self.yr[i].iter().zip(&dy[i]) {
                for (xv, yv) in x.iter_mut().zip(yj) {
                    *xv -= yv * d;
                }
            }
            for (yj, d) in self.yl[i].iter().zip(&dy[i + 1]) {
                for (xv, yv) in x.iter_mut().zip(yj) {
                    *xv -= yv * d;
                }
            }
            dx[i] = head(&x);
            dc[i] = [x[5], x[6], x[7]];
        }
    }
}

fn add(a: &mut M3, b: &M3) {
    for (ar, br) in a.iter_mut().zip(b) {
        add_vec(ar, br);
    }
}

fn add_vec<const K: usize>(a: &mut [f64; K], b: &[f64; K]) {
    for (x, y) in a.iter_mut().zip(b) {
        *x += y;
    }
}
