//! The plan correction: the minimum-norm jerk change that restores the terminal rest and puts
//! samples that left their position box by solver residual back on the bound.

/// `(q, q̇, q̈)` after the FOH roll-out of jerks `u` from `x0`.
#[cfg(test)]
pub(super) fn rollout_end(x0: [f64; 3], u: &[f64], h: f64) -> [f64; 3] {
    let mut last = x0;
    rollout(x0, u, h, |_, x| last = x);
    last
}

/// FOH roll-out of jerks `u` from `x0`: calls `visit(k, (q_k, q̇_k, q̈_k))` for k = 1..len(u)−1.
pub(super) fn rollout(x0: [f64; 3], u: &[f64], h: f64, mut visit: impl FnMut(usize, [f64; 3])) {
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
pub(super) const MAX_BOX_ROWS: usize = 4;
/// Largest box violation (rad) taken for a solver residual and restored.
pub(super) const MAX_BOX_FIX_RAD: f64 = 1e-4;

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
pub(super) fn correct_plan(u: &mut [f64], x0: [f64; 3], h: f64, q_lo: &[f64], q_hi: &[f64]) {
    let n = u.len();
    if n < 3 {
        return;
    }
    // Rows: terminal q̈, terminal q̇, then violated position boxes (k, target change). Rows are
    // dropped from the last when too few jerks are free (N = 3: q̈ only, the rest by the solver).
    let (end, boxes, nb) = box_violations(u, x0, h, q_lo, q_hi);
    let [_, v, a] = end;
    if v == 0.0 && a == 0.0 && nb == 0 {
        return;
    }
    let m = 2 + nb;
    let mut r = [0.0; ROWS];
    r[0] = -a;
    r[1] = -v;
    for (ri, (_, fix)) in r.iter_mut().skip(2).zip(&boxes[..nb]) {
        *ri = *fix;
    }
    let g = row_gradients(n, h, &boxes[..nb]);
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

/// Most rows of the correction: terminal q̈ and q̇ and the position boxes.
const ROWS: usize = 2 + MAX_BOX_ROWS;

/// The roll-out of `u` from `x0`: its end state `(q, q̇, q̈)` and the samples `k` that left their
/// box by at most `MAX_BOX_FIX_RAD`, with the change back onto the bound (none if more than
/// `MAX_BOX_ROWS` did), and how many.
fn box_violations(
    u: &[f64],
    x0: [f64; 3],
    h: f64,
    q_lo: &[f64],
    q_hi: &[f64],
) -> ([f64; 3], [(usize, f64); MAX_BOX_ROWS], usize) {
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
    (end, boxes, nb)
}

/// `G[i][row]`: effect of a unit change of free jerk `u_{i+1}` (of `n`) on each row quantity:
/// terminal q̈, terminal q̇, then the position at each of `boxes`' samples.
fn row_gradients(n: usize, h: f64, boxes: &[(usize, f64)]) -> Vec<[f64; ROWS]> {
    let free = n - 2;
    let mut g = vec![[0.0; ROWS]; free];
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
            for (c, (bk, _)) in col.iter_mut().skip(2).zip(boxes) {
                if *bk == k {
                    *c = x[0];
                }
            }
        });
    }
    g
}

/// `λ` with `(G Gᵀ) λ = r` on the first `m` rows of `G` (columns of `g` are the free jerks), by
/// Gaussian elimination with partial pivoting; `None` if the Gram matrix is (numerically)
/// singular.
// Dense elimination on a matrix of at most M × M, every index below `m ≤ M`.
#[allow(clippy::indexing_slicing)]
pub(super) fn solve_gram<const M: usize>(
    g: &[[f64; M]],
    r: &[f64; M],
    m: usize,
) -> Option<[f64; M]> {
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
