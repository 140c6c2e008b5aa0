//! Newton directions of [`BandedSolver`]: the initial point, the predictor–corrector step.

use super::*;

/// The Jordan identity of a stage's cones, times `a`.
fn shift(x: &mut Cones, a: f64, count: usize) {
    for p in 0..count {
        x.hi[p] += a;
        x.lo[p] += a;
    }
    x.soc[0] += a;
}

impl BandedSolver {
    /// The least-squares point with `W = I` (`[P + AᵀA, Eᵀ; E, 0] [x; y] = [−c + Aᵀb; d]`,
    /// `z = Ax − b`, `s = −z`), then `s` and `z` shifted into the cones' interior.
    pub(super) fn initial_point(&mut self) -> bool {
        self.build_hessians(true);
        if !self.kkt.factor(&self.prob, &self.hess) {
            return false;
        }
        let p = &self.prob;
        for (i, st) in p.stages.iter().enumerate() {
            let b = st.b;
            let mut r = a_t_pairs(st, &b);
            r[4] -= st.weight;
            self.red[i] = r;
            self.rc[i] = b.soc;
        }
        for (b, y) in self.rhs.ry.iter_mut().enumerate() {
            *y = if b == 0 { p.d0 } else { [0.0; NE] };
        }
        self.kkt.solve(
            p,
            (&self.red, &self.rc, &self.rhs.ry),
            &mut self.pt.x,
            &mut self.dc,
            &mut self.pt.y,
        );
        let (mut worst_s, mut worst_z) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
        for (i, st) in p.stages.iter().enumerate() {
            let mut z = a_x(st, &self.pt.x[i]);
            axpy_cones(&mut z, -1.0, &st.b, st.count);
            let mut s = Cones::default();
            axpy_cones(&mut s, -1.0, &z, st.count);
            worst_s = worst_s.max(worst_margin(&s, st.count));
            worst_z = worst_z.max(worst_margin(&z, st.count));
            self.pt.s[i] = s;
            self.pt.z[i] = z;
        }
        let amount = |w: f64| if w < -1e-3 { 0.0 } else { 1.0 + w };
        let (as_, az) = (amount(worst_s), amount(worst_z));
        for (i, st) in p.stages.iter().enumerate() {
            shift(&mut self.pt.s[i], as_, st.count);
            shift(&mut self.pt.z[i], az, st.count);
        }
        worst_s.is_finite() && worst_z.is_finite()
    }

    /// One Mehrotra predictor–corrector step from the factorised point; returns its length.
    pub(super) fn predictor_corrector(&mut self) -> f64 {
        let m = self.prob.stages.len();
        let mut gap = 0.0;
        let mut degree = 0usize;
        for i in 0..m {
            let count = self.prob.stages[i].count;
            let (s, z) = (&self.pt.s[i], &self.pt.z[i]);
            let lam = &self.scal[i].nt.lambda;
            let mut ds = Cones::default();
            for p in 0..count {
                ds.hi[p] = -s.hi[p] * z.hi[p];
                ds.lo[p] = -s.lo[p] * z.lo[p];
                gap -= ds.hi[p] + ds.lo[p];
            }
            ds.soc = jordan(lam, lam).map(|v| -v);
            gap += dot(&s.soc, &z.soc);
            degree += 2 * count + 1;
            self.ds[i] = ds;
        }
        self.residual_rhs(1.0);
        self.newton();
        std::mem::swap(&mut self.aff, &mut self.dir);
        let alpha_aff = self.step_length(&self.aff).min(1.0);
        let mu = gap / degree.max(1) as f64;
        let sigma = (1.0 - alpha_aff).clamp(0.0, 1.0).powi(3);
        self.corrector_ds(sigma * mu);
        self.residual_rhs(1.0 - sigma);
        self.newton();
        let alpha = (STEP_FRACTION * self.step_length(&self.dir)).min(1.0);
        let (pt, d) = (&mut self.pt, &self.dir);
        for (x, dx) in pt.x.iter_mut().zip(&d.x) {
            for (v, dv) in x.iter_mut().zip(dx) {
                *v += alpha * dv;
            }
        }
        for (y, dy) in pt.y.iter_mut().zip(&d.y) {
            for (v, dv) in y.iter_mut().zip(dy) {
                *v += alpha * dv;
            }
        }
        for (i, st) in self.prob.stages.iter().enumerate() {
            axpy_cones(&mut pt.s[i], alpha, &d.s[i], st.count);
            axpy_cones(&mut pt.z[i], alpha, &d.z[i], st.count);
        }
        alpha
    }

    /// `d_s = −λ∘λ − (W⁻¹Δs_a)∘(WΔz_a) + σμ e` (the affine `−λ∘λ` is already in `self.ds`).
    fn corrector_ds(&mut self, sigma_mu: f64) {
        for (i, st) in self.prob.stages.iter().enumerate() {
            let ds = &mut self.ds[i];
            let (dsa, dza) = (&self.aff.s[i], &self.aff.z[i]);
            for p in 0..st.count {
                ds.hi[p] += sigma_mu - dsa.hi[p] * dza.hi[p];
                ds.lo[p] += sigma_mu - dsa.lo[p] * dza.lo[p];
            }
            let nt = &self.scal[i].nt;
            let corr = jordan(&mat_vec(&nt.w_inv, &dsa.soc), &mat_vec(&nt.w, &dza.soc));
            for (v, c) in ds.soc.iter_mut().zip(corr) {
                *v -= c;
            }
            ds.soc[0] += sigma_mu;
        }
    }

    /// `(bx, by, bz) = −f · (rx, ry, rz)`.
    fn residual_rhs(&mut self, f: f64) {
        for (b, r) in self.rhs.rx.iter_mut().zip(&self.res.rx) {
            *b = r.map(|v| -f * v);
        }
        for (b, r) in self.rhs.ry.iter_mut().zip(&self.res.ry) {
            *b = r.map(|v| -f * v);
        }
        for (b, r) in self.rhs.rz.iter_mut().zip(&self.res.rz) {
            b.hi = r.hi.map(|v| -f * v);
            b.lo = r.lo.map(|v| -f * v);
            b.soc = r.soc.map(|v| -f * v);
        }
    }

    /// Largest step along `d` that keeps `s` and `z` in the cones.
    fn step_length(&self, d: &Point) -> f64 {
        let mut a = f64::INFINITY;
        for (i, st) in self.prob.stages.iter().enumerate() {
            let sc = &self.scal[i];
            a = a.min(cone_step(&self.pt.s[i], &sc.inv_s, &d.s[i], st.count));
            a = a.min(cone_step(&self.pt.z[i], &sc.inv_z, &d.z[i], st.count));
        }
        a
    }

    /// The Newton direction for `self.rhs` and `self.ds` at the factorised point, into
    /// `self.dir`.
    fn newton(&mut self) {
        self.reduce_rhs();
        let d = &mut self.dir;
        self.kkt.solve(
            &self.prob,
            (&self.red, &self.rc, &self.rhs.ry),
            &mut d.x,
            &mut self.dc,
            &mut d.y,
        );
        for i in 0..self.prob.stages.len() {
            let st = &self.prob.stages[i];
            let sc = &self.scal[i];
            let (bz, rzp) = (&self.rhs.rz[i], &self.rzp[i]);
            let ax = a_x(st, &d.x[i]);
            let (dz, dsv) = (&mut d.z[i], &mut d.s[i]);
            // Δz = W⁻²(AΔx − r'_z) keeps the dual rows exact with the reduced solve, Δs from the
            // linearised primal rows keeps those exact; the complementarity takes the rounding.
            for p in 0..st.count {
                dz.hi[p] = sc.d_hi[p] * (ax.hi[p] - rzp.hi[p]);
                dz.lo[p] = sc.d_lo[p] * (ax.lo[p] - rzp.lo[p]);
                dsv.hi[p] = bz.hi[p] - ax.hi[p];
                dsv.lo[p] = bz.lo[p] - ax.lo[p];
            }
            dz.soc = self.dc[i];
            dsv.soc = [
                bz.soc[0] - ax.soc[0],
                bz.soc[1] - ax.soc[1],
                bz.soc[2] - ax.soc[2],
            ];
        }
    }

    /// The reduced right-hand side `bx + Aᵀ W⁻² r'_z` with `r'_z = bz − W (λ \ d_s)`.
    fn reduce_rhs(&mut self) {
        for i in 0..self.prob.stages.len() {
            let st = &self.prob.stages[i];
            let sc = &self.scal[i];
            let (bz, ds) = (&self.rhs.rz[i], &self.ds[i]);
            let (rzp, mut v) = (&mut self.rzp[i], Cones::default());
            for p in 0..st.count {
                rzp.hi[p] = bz.hi[p] - ds.hi[p] * sc.inv_z.hi[p];
                rzp.lo[p] = bz.lo[p] - ds.lo[p] * sc.inv_z.lo[p];
                v.hi[p] = sc.d_hi[p] * rzp.hi[p];
                v.lo[p] = sc.d_lo[p] * rzp.lo[p];
            }
            let wt = mat_vec(&sc.nt.w, &jordan_div(&sc.nt.lambda, sc.nt.det, &ds.soc));
            rzp.soc = [bz.soc[0] - wt[0], bz.soc[1] - wt[1], bz.soc[2] - wt[2]];
            self.rc[i] = rzp.soc;
            let at = a_t_pairs(st, &v);
            let bx = &self.rhs.rx[i];
            self.red[i] = [
                bx[0] + at[0],
                bx[1] + at[1],
                bx[2] + at[2],
                bx[3] + at[3],
                bx[4] + at[4],
            ];
        }
    }
}
