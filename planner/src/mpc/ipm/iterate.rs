//! The iteration of [`BandedSolver`]: residuals, scaling, Newton directions, steps.

use super::kkt::{apply_l, apply_l_t, apply_r, c4};
use super::*;

impl BandedSolver {
    /// Solves the loaded problem.
    pub fn solve(&mut self, settings: &SolverSettings) -> BandedStatus {
        self.iterations = 0;
        if !self.initial_point() {
            return BandedStatus::NumericalError;
        }
        let mut stalled = 0;
        let mut last = None;
        for it in 0..=settings.max_iter {
            let info = self.residuals();
            self.iterations = it;
            last = Some(info);
            if info.converged(settings) {
                return BandedStatus::Solved;
            }
            if !(info.size < DIVERGED && info.finite) {
                return BandedStatus::InfeasibleSuspected;
            }
            if it == settings.max_iter {
                break;
            }
            if !self.scale_and_factor() {
                return BandedStatus::NumericalError;
            }
            let alpha = self.predictor_corrector();
            stalled = if alpha < 1e-8 { stalled + 1 } else { 0 };
            if !alpha.is_finite() || stalled >= 3 {
                return BandedStatus::NumericalError;
            }
        }
        match last {
            Some(i) if i.res_primal > 1e3 * settings.tol_feas => BandedStatus::InfeasibleSuspected,
            _ => BandedStatus::MaxIterations,
        }
    }

    /// Residuals of the current point into `self.res`, and the termination measures.
    pub(super) fn residuals(&mut self) -> Info {
        let p = &self.prob;
        let (pt, res) = (&self.pt, &mut self.res);
        let m = p.m;
        let (r4, l4) = (c4(&p.r), c4(&p.l));
        let (mut pcost, mut dcost) = (0.0, 0.0);
        // A NaN anywhere reaches this sum (the norms below skip NaN).
        let mut check = 0.0;
        for i in 0..m {
            let x = &pt.x[i];
            let rows = p.rows(i);
            a_x(&p.bern, x, &mut res.rz[rows.clone()]);
            let (sc, zc, bc) = (&pt.sc[i], &pt.zc[i], p.b_soc(i));
            let ac = a_x_soc(x);
            res.rzc[i] = [
                ac[0] + sc[0] - bc[0],
                ac[1] + sc[1] - bc[1],
                ac[2] + sc[2] - bc[2],
            ];
            let mut rx = a_t(&p.bern, &pt.z[rows]);
            rx[4] -= zc[0];
            rx[0] -= zc[1];
            let (ya, yb) = (&pt.y[i], &pt.y[i + 1]);
            let ety_r = [
                ya[0],
                ya[1],
                ya[2],
                r4[0][3] * ya[0] + r4[1][3] * ya[1] + r4[2][3] * ya[2],
            ];
            let ety_l = if i + 1 < m {
                apply_l_t(&l4, yb)
            } else {
                [0.0, yb[0], yb[1], yb[2]]
            };
            for ((r, a), b) in rx.iter_mut().zip(ety_r).zip(ety_l) {
                *r += a + b;
            }
            rx[3] += 2.0 * x[3];
            rx[4] += p.weight[i];
            check += rx.iter().sum::<f64>() + x.iter().sum::<f64>();
            res.rx[i] = rx;
            let quad = x[3] * x[3];
            pcost += quad + p.weight[i] * x[4];
            dcost -= quad + dot(&bc, zc);
        }
        let mut bz = 0.0;
        for (((r, s), b), z) in res.rz.iter_mut().zip(&pt.s).zip(&p.b).zip(&pt.z) {
            *r = *r + s - b;
            bz += b * z;
        }
        dcost -= bz;
        dcost -= dot(&p.d0, &pt.y[0]);
        for b in 0..=m {
            let mut r = if b == 0 { p.d0.map(|v| -v) } else { [0.0; NE] };
            if b < m {
                r = add3(r, apply_r(&r4, &pt.x[b]));
            }
            if b >= 1 {
                let x = &pt.x[b - 1];
                let lx = if b < m {
                    apply_l(&l4, x)
                } else {
                    [x[1], x[2], x[3]]
                };
                r = add3(r, lx);
            }
            check += r.iter().sum::<f64>();
            res.ry[b] = r;
        }
        let mut info = self.info(pcost, dcost);
        info.finite = (check + pcost + dcost).is_finite();
        info
    }

    fn info(&self, pcost: f64, dcost: f64) -> Info {
        let (pt, res, p) = (&self.pt, &self.res, &self.prob);
        let nx = max_abs(&pt.x);
        let ns = max_abs_flat(&pt.s).max(max_abs(&pt.sc));
        let nz = max_abs_flat(&pt.z).max(max_abs(&pt.zc));
        let ny = max_abs(&pt.y);
        let rp = max_abs(&res.ry)
            .max(max_abs_flat(&res.rz))
            .max(max_abs(&res.rzc));
        let rd = max_abs(&res.rx);
        let gap_abs = (pcost - dcost).abs();
        Info {
            res_primal: rp / (p.norm_b + nx + ns).max(1.0),
            res_dual: rd / (p.norm_c + nx + ny + nz).max(1.0),
            gap_abs,
            gap_rel: gap_abs / pcost.abs().min(dcost.abs()).max(1.0),
            size: nx.max(nz).max(ny).max(ns),
            finite: true,
        }
    }

    /// Scaling at the current point and the stage Hessians `P + Aᵀ W⁻² A`; factorises.
    fn scale_and_factor(&mut self) -> bool {
        let (pt, sc) = (&self.pt, &mut self.scal);
        for ((((d, is), iz), s), z) in
            sc.d.iter_mut()
                .zip(sc.inv_s.iter_mut())
                .zip(sc.inv_z.iter_mut())
                .zip(&pt.s)
                .zip(&pt.z)
        {
            *is = 1.0 / s;
            *iz = 1.0 / z;
            *d = z * *is;
        }
        for ((nt, s), z) in sc.nt.iter_mut().zip(&pt.sc).zip(&pt.zc) {
            let Some(v) = Nt::at(s, z) else {
                return false;
            };
            *nt = v;
        }
        self.build_hessians(false);
        self.kkt.factor(&self.prob, &self.hess)
    }

    /// The stage Hessians from `self.scal` (`identity`: `W = I`).
    pub(super) fn build_hessians(&mut self, identity: bool) {
        let p = &self.prob;
        for (i, h) in self.hess.iter_mut().enumerate() {
            let rows = p.rows(i);
            let d = &self.scal.d[rows];
            let weight = |k: usize, n: usize| if identity { 2.0 } else { d[k] + d[k + n] };
            // Lower triangle row by row: (0,0), (1,0), (1,1), (2,0), …
            let mut t = [0.0; 10];
            t[9] = 2.0;
            if d.len() == FULL {
                let mut w = [0.0; BERN];
                for (pp, wp) in w.iter_mut().enumerate() {
                    *wp = weight(LAST + pp, BERN);
                }
                bern_hessian(&mut t, &w, &p.bern_gg);
            }
            for (k, e) in [0, 2, 5, 9].into_iter().enumerate() {
                t[e] += weight(k, BOXES);
            }
            let big = [t[0], t[2], t[5], t[9]].into_iter().fold(1.0, f64::max);
            for e in [0, 2, 5, 9] {
                t[e] += REG * big;
            }
            let h4 = [
                [t[0], 0.0, 0.0, 0.0],
                [t[1], t[2], 0.0, 0.0],
                [t[3], t[4], t[5], 0.0],
                [t[6], t[7], t[8], t[9]],
            ];
            let (wbar, eta) = if identity {
                ([1.0, 0.0, 0.0], 1.0)
            } else {
                (self.scal.nt[i].wbar, self.scal.nt[i].eta)
            };
            *h = StageHessian { h4, wbar, eta };
        }
    }
}

fn add3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
