//! The second-order cone `K = {(t, x) ∈ R × R² : t ≥ ‖x‖}` of the smooth-L1 epigraph: Jordan
//! algebra, Nesterov–Todd scaling and the longest step inside the cone. (The non-negative rows
//! need none of this: their scaling is the diagonal `s / z`, written out where it is used.)

use super::dense::{dot, mat_vec};

/// A 3×3 row-major matrix.
pub(super) type M3 = [[f64; 3]; 3];

/// `sqrt(v₀² − ‖v₁‖²)`, or `None` if `v` is not in the interior of `K`.
fn j_norm(v: &[f64; 3]) -> Option<f64> {
    // No overflow to guard against: the iterates are bounded far below 1e150 (`DIVERGED`).
    let r = (v[1] * v[1] + v[2] * v[2]).sqrt();
    let d = (v[0] - r) * (v[0] + r);
    (v[0] > r && d > 0.0 && d.is_finite()).then(|| d.sqrt())
}

/// Distance of `v` from the boundary in the cone's own sense, `v₀ − ‖v₁‖` (negative outside).
pub(super) fn margin(v: &[f64; 3]) -> f64 {
    v[0] - v[1].hypot(v[2])
}

/// Jordan product `u ∘ v = (uᵀv, u₀ v₁ + v₀ u₁)`.
pub(super) fn jordan(u: &[f64; 3], v: &[f64; 3]) -> [f64; 3] {
    [
        dot(u, v),
        u[0] * v[1] + v[0] * u[1],
        u[0] * v[2] + v[0] * u[2],
    ]
}

/// `x` with `λ ∘ x = r` (the arrow matrix of `λ ∈ int K` inverted in closed form); `det` is
/// `λ₀² − ‖λ₁‖²`, passed in because near the boundary it is known more accurately than the
/// difference (for `λ = W z`: `‖s‖_J ‖z‖_J`).
pub(super) fn jordan_div(lambda: &[f64; 3], det: f64, r: &[f64; 3]) -> [f64; 3] {
    let [l0, l1, l2] = *lambda;
    let x0 = (l0 * r[0] - l1 * r[1] - l2 * r[2]) / det;
    [x0, (r[1] - x0 * l1) / l0, (r[2] - x0 * l2) / l0]
}

/// Nesterov–Todd scaling of one cone at a primal–dual pair `(s, z)`: the symmetric positive
/// definite `W` with `W z = W⁻¹ s = λ` and its inverse.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Nt {
    pub w: M3,
    pub w_inv: M3,
    pub lambda: [f64; 3],
    /// `λ₀² − ‖λ₁‖² = ‖s‖_J ‖z‖_J`.
    pub det: f64,
    /// The scaling point `w̄` (`w̄₀² − ‖w̄₁‖² = 1`) and `η`: `W = η W̄(w̄)`.
    pub wbar: [f64; 3],
    pub eta: f64,
}

#[cfg(test)]
fn mat_mul(a: &M3, b: &M3) -> M3 {
    let mut out = [[0.0; 3]; 3];
    for (o, ar) in out.iter_mut().zip(a) {
        for (c, oc) in o.iter_mut().enumerate() {
            *oc = ar[0] * b[0][c] + ar[1] * b[1][c] + ar[2] * b[2][c];
        }
    }
    out
}

impl Nt {
    /// `W² = η² (2 w̄w̄ᵀ − J)`, with `w̄₀²` written as `1 + ‖w̄₁‖²` (no cancellation; the
    /// stage elimination of module `kkt` uses the same formula).
    #[cfg(test)]
    pub fn w_squared(&self) -> M3 {
        let w = self.wbar;
        let e2 = self.eta * self.eta;
        let mut out = [[0.0; 3]; 3];
        for (r, row) in out.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = e2 * 2.0 * w[r] * w[c];
            }
            row[r] += e2;
        }
        out[0][0] = e2 * (1.0 + 2.0 * (w[1] * w[1] + w[2] * w[2]));
        out
    }

    /// The scaling at `(s, z)`, both in the interior of `K`; `None` otherwise.
    pub fn at(s: &[f64; 3], z: &[f64; 3]) -> Option<Nt> {
        let (sn, zn) = (j_norm(s)?, j_norm(z)?);
        let sb = s.map(|v| v / sn);
        let zb = z.map(|v| v / zn);
        let g = (0.5 * (1.0 + dot(&sb, &zb))).sqrt();
        let w = [
            (sb[0] + zb[0]) / (2.0 * g),
            (sb[1] - zb[1]) / (2.0 * g),
            (sb[2] - zb[2]) / (2.0 * g),
        ];
        let eta = (sn / zn).sqrt();
        // W̄ = [w₀ w₁ᵀ; w₁ I + w₁w₁ᵀ/(1 + w₀)] (a hyperbolic rotation, W̄ J W̄ = J), W = η W̄,
        // W⁻¹ = J W̄ J / η.
        let c = 1.0 / (1.0 + w[0]);
        let bar = [
            [w[0], w[1], w[2]],
            [w[1], 1.0 + c * w[1] * w[1], c * w[1] * w[2]],
            [w[2], c * w[1] * w[2], 1.0 + c * w[2] * w[2]],
        ];
        let mut wm = bar;
        let mut wi = bar;
        for (r, (wr, ir)) in wm.iter_mut().zip(wi.iter_mut()).enumerate() {
            for (col, (a, b)) in wr.iter_mut().zip(ir.iter_mut()).enumerate() {
                *a *= eta;
                let sign = if (r == 0) != (col == 0) { -1.0 } else { 1.0 };
                *b *= sign / eta;
            }
        }
        let lambda = mat_vec(&wm, z);
        let nt = Nt {
            w: wm,
            w_inv: wi,
            lambda,
            det: sn * zn,
            wbar: w,
            eta,
        };
        nt.lambda.iter().all(|v| v.is_finite()).then_some(nt)
    }
}

/// Largest `α ≥ 0` with `x + α d ∈ K` for `x ∈ int K` (`+∞` if the ray stays inside).
pub(super) fn max_step(x: &[f64; 3], d: &[f64; 3]) -> f64 {
    if d[0] >= 0.0 && d[0] * d[0] >= d[1] * d[1] + d[2] * d[2] {
        // `d ∈ K`: the ray stays inside (the cone is convex).
        return f64::INFINITY;
    }
    let a = d[0] * d[0] - d[1] * d[1] - d[2] * d[2];
    let b = 2.0 * (x[0] * d[0] - x[1] * d[1] - x[2] * d[2]);
    let c = (x[0] * x[0] - x[1] * x[1] - x[2] * x[2]).max(0.0);
    let mut best = f64::INFINITY;
    if d[0] < 0.0 {
        best = -x[0] / d[0];
    }
    let mut take = |r: f64| {
        if r > 0.0 && r < best {
            best = r;
        }
    };
    if a == 0.0 {
        if b < 0.0 {
            take(-c / b);
        }
    } else {
        let disc = b * b - 4.0 * a * c;
        if disc >= 0.0 {
            let q = -0.5 * (b + b.signum() * disc.sqrt());
            if q != 0.0 {
                take(q / a);
                take(c / q);
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nt_scaling_maps_z_and_s_to_the_same_point() {
        let s = [2.0, 0.5, -1.2];
        let z = [3.0, -2.0, 1.0];
        let nt = Nt::at(&s, &z).unwrap();
        let wz = mat_vec(&nt.w, &z);
        let wis = mat_vec(&nt.w_inv, &s);
        for (a, b) in wz.iter().zip(wis) {
            assert!((a - b).abs() < 1e-12, "{wz:?} {wis:?}");
        }
        let id = mat_mul(&nt.w, &nt.w_inv);
        for (r, row) in id.iter().enumerate() {
            for (c, v) in row.iter().enumerate() {
                assert!((v - f64::from(u8::from(r == c))).abs() < 1e-12);
            }
        }
        let x = jordan_div(&nt.lambda, nt.det, &[0.3, 0.1, -0.2]);
        let back = jordan(&nt.lambda, &x);
        assert!((back[0] - 0.3).abs() < 1e-12 && (back[2] + 0.2).abs() < 1e-12);
    }

    #[test]
    fn w_squared_is_the_square_of_the_scaling() {
        let nt = Nt::at(&[1.0, 0.9, 0.1], &[3.0, -2.5, 0.5]).unwrap();
        let direct = mat_mul(&nt.w, &nt.w);
        for (a, b) in nt.w_squared().iter().flatten().zip(direct.iter().flatten()) {
            assert!((a - b).abs() < 1e-12 * direct[0][0], "{a} {b}");
        }
    }

    #[test]
    fn max_step_stops_on_the_boundary() {
        let x = [2.0, 0.5, 0.0];
        let d = [-1.0, 1.0, 0.5];
        let a = max_step(&x, &d);
        let y = [x[0] + a * d[0], x[1] + a * d[1], x[2] + a * d[2]];
        assert!(margin(&y).abs() < 1e-12, "{a} {y:?}");
        assert!(max_step(&x, &[1.0, 0.0, 0.0]).is_infinite());
    }
}
