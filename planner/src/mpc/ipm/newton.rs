//! Newton directions of [`BandedSolver`]: the initial point, the predictor–corrector step.

use super::*;

impl BandedSolver {
    /// The least-squares point with `W = I` (`[P + AᵀA, Eᵀ; E, 0] [x; y] = [−c + Aᵀb; d]`,
    /// `z = Ax − b`, `s = −z`), then `s` and `z` shifted into the cones' interior.
    pub(super) fn initial_point(&mut self) -> bool {
        self.build_hessians(true);
        if !self.kkt.factor(&self.prob, &self.hess) {
            return false;
        }
        let p = &self.prob;
        for i in 0..p.m {
            let mut r = a_t(&p.bern, &p.b[p.rows(i)]);
            r[4] -= p.weight[i];
            self.red[i] = r;
            self.rc[i] = p.b_soc(i);
        }
        for (b, y) in self.by.iter_mut().enumerate() {
            *y = if b == 0 { p.d0 } else { [0.0; NE] };
        }
        let pt = &mut self.pt;
        self.kkt.solve(
            p,
            (&self.red, &self.rc, &self.by),
            &mut pt.x,
            &mut self.dc,
            &mut pt.y,
        );
        let (mut worst_s, mut worst_z) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
        for i in 0..p.m {
            let rows = p.rows(i);
            a_x(&p.bern, &pt.x[i], &mut pt.z[rows]);
            let (ac, bc) = (a_x_soc(&pt.x[i]), p.b_soc(i));
            let zc = [ac[0] - bc[0], ac[1] - bc[1], ac[2] - bc[2]];
            let sc = zc.map(|v| -v);
            worst_s = worst_s.max(-margin(&sc));
            worst_z = worst_z.max(-margin(&zc));
            (pt.sc[i], pt.zc[i]) = (sc, zc);
        }
        for ((z, s), b) in pt.z.iter_mut().zip(pt.s.iter_mut()).zip(&p.b) {
            *z -= b;
            *s = -*z;
            worst_s = worst_s.max(-*s);
            worst_z = worst_z.max(-*z);
        }
        let amount = |w: f64| if w < -1e-3 { 0.0 } else { 1.0 + w };
        let (as_, az) = (amount(worst_s), amount(worst_z));
        for (s, z) in pt.s.iter_mut().zip(pt.z.iter_mut()) {
            *s += as_;
            *z += az;
        }
        for (s, z) in pt.sc.iter_mut().zip(pt.zc.iter_mut()) {
            s[0] += as_;
            z[0] += az;
        }
        worst_s.is_finite() && worst_z.is_finite()
    }

    /// One Mehrotra predictor–corrector step from the factorised point; returns its length.
    pub(super) fn predictor_corrector(&mut self) -> f64 {
        let m = self.prob.m;
        let mut gap = 0.0;
        for ((d, s), z) in self.ds.iter_mut().zip(&self.pt.s).zip(&self.pt.z) {
            *d = -s * z;
            gap -= *d;
        }
        for i in 0..m {
            let lam = &self.scal.nt[i].lambda;
            self.dsc[i] = jordan(lam, lam).map(|v| -v);
            gap += dot(&self.pt.sc[i], &self.pt.zc[i]);
        }
        let degree = self.pt.s.len() + m;
        self.newton(1.0);
        std::mem::swap(&mut self.aff, &mut self.dir);
        let alpha_aff = self.step_length(&self.aff).min(1.0);
        let mu = gap / degree.max(1) as f64;
        let sigma = (1.0 - alpha_aff).clamp(0.0, 1.0).powi(3);
        self.corrector_ds(sigma * mu);
        self.newton(1.0 - sigma);
        let alpha = (STEP_FRACTION * self.step_length(&self.dir)).min(1.0);
        let (pt, d) = (&mut self.pt, &self.dir);
        let flat = |v: &mut [f64], dv: &[f64]| {
            for (v, dv) in v.iter_mut().zip(dv) {
                *v += alpha * dv;
            }
        };
        flat(pt.x.as_flattened_mut(), d.x.as_flattened());
        flat(pt.y.as_flattened_mut(), d.y.as_flattened());
        flat(&mut pt.s, &d.s);
        flat(&mut pt.z, &d.z);
        flat(pt.sc.as_flattened_mut(), d.sc.as_flattened());
        flat(pt.zc.as_flattened_mut(), d.zc.as_flattened());
        alpha
    }

    /// `d_s = −λ∘λ − (W⁻¹Δs_a)∘(WΔz_a) + σμ e` (the affine `−λ∘λ` is already in `self.ds`).
    fn corrector_ds(&mut self, sigma_mu: f64) {
        let aff = &self.aff;
        for ((d, sa), za) in self.ds.iter_mut().zip(&aff.s).zip(&aff.z) {
            *d += sigma_mu - sa * za;
        }
        for (i, ds) in self.dsc.iter_mut().enumerate() {
            let nt = &self.scal.nt[i];
            let corr = jordan(&mat_vec(&nt.w_inv, &aff.sc[i]), &mat_vec(&nt.w, &aff.zc[i]));
            for (v, c) in ds.iter_mut().zip(corr) {
                *v -= c;
            }
            ds[0] += sigma_mu;
        }
    }

    /// Largest step along `d` that keeps `s` and `z` in the cones.
    fn step_length(&self, d: &Point) -> f64 {
        let sc = &self.scal;
        let rate = orthant_rate(&d.s, &sc.inv_s).max(orthant_rate(&d.z, &sc.inv_z));
        let mut a = if rate > 0.0 {
            1.0 / rate
        } else {
            f64::INFINITY
        };
        for i in 0..self.prob.m {
            a = a
                .min(max_step(&self.pt.sc[i], &d.sc[i]))
                .min(max_step(&self.pt.zc[i], &d.zc[i]));
        }
        a
    }

    /// The Newton direction for the right-hand side `−f · (rx, ry, rz)` and `self.ds` at the
    /// factorised point, into `self.dir`.
    fn newton(&mut self, f: f64) {
        self.reduce_rhs(f);
        let d = &mut self.dir;
        let p = &self.prob;
        self.kkt.solve(
            p,
            (&self.red, &self.rc, &self.by),
            &mut d.x,
            &mut self.dc,
            &mut d.y,
        );
        for i in 0..p.m {
            a_x(&p.bern, &d.x[i], &mut self.ax[p.rows(i)]);
            let (ac, rzc) = (a_x_soc(&d.x[i]), &self.res.rzc[i]);
            d.zc[i] = self.dc[i];
            d.sc[i] = [
                -f * rzc[0] - ac[0],
                -f * rzc[1] - ac[1],
                -f * rzc[2] - ac[2],
            ];
        }
        // Δz = W⁻²(AΔx − r'_z) keeps the dual rows exact with the reduced solve, Δs from the
        // linearised primal rows keeps those exact; the complementarity takes the rounding.
        let sc = &self.scal;
        for (((((dz, ds), ax), rzp), dd), rz) in
            d.z.iter_mut()
                .zip(d.s.iter_mut())
                .zip(&self.ax)
                .zip(&self.rzp)
                .zip(&sc.d)
                .zip(&self.res.rz)
        {
            *dz = dd * (ax - rzp);
            *ds = -f * rz - ax;
        }
    }

    /// The reduced right-hand side `bx + Aᵀ W⁻² r'_z` with `r'_z = bz − W (λ \ d_s)`, for
    /// `(bx, by, bz) = −f · (rx, ry, rz)`.
    fn reduce_rhs(&mut self, f: f64) {
        let sc = &self.scal;
        for ((((rzp, wr), rz), ds), (iz, d)) in self
            .rzp
            .iter_mut()
            .zip(self.wr.iter_mut())
            .zip(&self.res.rz)
            .zip(&self.ds)
            .zip(sc.inv_z.iter().zip(&sc.d))
        {
            *rzp = -f * rz - ds * iz;
            *wr = d * *rzp;
        }
        for (b, r) in self.by.iter_mut().zip(&self.res.ry) {
            *b = r.map(|v| -f * v);
        }
        let p = &self.prob;
        for i in 0..p.m {
            let nt = &sc.nt[i];
            let wt = mat_vec(&nt.w, &jordan_div(&nt.lambda, nt.det, &self.dsc[i]));
            let rzc = &self.res.rzc[i];
            self.rc[i] = [
                -f * rzc[0] - wt[0],
                -f * rzc[1] - wt[1],
                -f * rzc[2] - wt[2],
            ];
            let at = a_t(&p.bern, &self.wr[p.rows(i)]);
            let rx = &self.res.rx[i];
            self.red[i] = [
                -f * rx[0] + at[0],
                -f * rx[1] + at[1],
                -f * rx[2] + at[2],
                -f * rx[3] + at[3],
                -f * rx[4] + at[4],
            ];
        }
    }
}
