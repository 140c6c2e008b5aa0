//! Fixed-size dense kernels of the banded factorisation: Cholesky of a `K × K` block (5 for a
//! stage's Hessian, 3 for a block of the Schur complement) and its triangular solves. Matrices
//! are row-major `m[row][col]`; only the lower triangle is read and written.

/// In-place lower Cholesky factor `L` with `A = L Lᵀ` of the symmetric matrix whose lower
/// triangle is `a`, with the reciprocals `1/L_jj` stored on the diagonal (the solves multiply);
/// `false` if a pivot is not positive and finite (not positive definite to working precision).
pub(super) fn chol<const K: usize>(a: &mut [[f64; K]; K]) -> bool {
    for j in 0..K {
        let mut d = a[j][j];
        for k in 0..j {
            d -= a[j][k] * a[j][k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let inv = 1.0 / d.sqrt();
        a[j][j] = inv;
        for i in j + 1..K {
            let mut v = a[i][j];
            for k in 0..j {
                v -= a[i][k] * a[j][k];
            }
            a[i][j] = v * inv;
        }
    }
    true
}

/// `b ← L⁻¹ b` (forward substitution with the lower factor).
pub(super) fn forward<const K: usize>(l: &[[f64; K]; K], b: &mut [f64; K]) {
    for i in 0..K {
        let mut v = b[i];
        for k in 0..i {
            v -= l[i][k] * b[k];
        }
        b[i] = v * l[i][i];
    }
}

/// `b ← L⁻ᵀ b` (backward substitution with the transposed lower factor).
pub(super) fn backward<const K: usize>(l: &[[f64; K]; K], b: &mut [f64; K]) {
    for i in (0..K).rev() {
        let mut v = b[i];
        for k in i + 1..K {
            v -= l[k][i] * b[k];
        }
        b[i] = v * l[i][i];
    }
}

/// `b ← (L Lᵀ)⁻¹ b`.
#[cfg(test)]
pub(super) fn chol_solve<const K: usize>(l: &[[f64; K]; K], b: &mut [f64; K]) {
    forward(l, b);
    backward(l, b);
}

/// `a · b` for two vectors.
pub(super) fn dot<const K: usize>(a: &[f64; K], b: &[f64; K]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `m v` for a row-major `R × C` matrix.
pub(super) fn mat_vec<const R: usize, const C: usize>(m: &[[f64; C]; R], v: &[f64; C]) -> [f64; R] {
    let mut out = [0.0; R];
    for (o, row) in out.iter_mut().zip(m) {
        *o = dot(row, v);
    }
    out
}

/// `mᵀ v` for a row-major `R × C` matrix.
pub(super) fn mat_t_vec<const R: usize, const C: usize>(
    m: &[[f64; C]; R],
    v: &[f64; R],
) -> [f64; C] {
    let mut out = [0.0; C];
    for (row, vi) in m.iter().zip(v) {
        for (o, mij) in out.iter_mut().zip(row) {
            *o += mij * vi;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_solves_a_spd_system() {
        let a = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]];
        let mut l = a;
        assert!(chol(&mut l));
        let mut x = [1.0, -2.0, 0.5];
        let b = x;
        chol_solve(&l, &mut x);
        let back = mat_vec(&a, &x);
        for (u, v) in back.iter().zip(b) {
            assert!((u - v).abs() < 1e-14);
        }
        let mut not_pd = [[1.0, 0.0], [2.0, 1.0]];
        assert!(!chol(&mut not_pd));
    }
}
