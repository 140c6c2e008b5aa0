//! The iteration of [`BandedSolver`]: residuals, scaling, Newton directions, steps.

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
        let m = p.stages.len();
        let (mut pcost, mut dcost) = (0.0, 0.0);
        // A NaN anywhere reaches this sum (the norms below skip NaN).
        let mut check = 0.0;
        for i in 0..m {
            let st = &p.stages[i];
            let x = &self.pt.x[i];
            let b = &st.b;
            let mut rz = a_x(st, x);
            axpy_cones(&mut rz, 1.0, &self.pt.s[i], st.count);
            axpy_cones(&mut rz, -1.0, b, st.count);
            self.res.rz[i] = rz;
            let mut rx = a_t(st, &self.pt.z[i]);
            let ety_r = dense::mat_t_vec(&p.r, &self.pt.y[i]);
            let ety_l = dense::mat_t_vec(p.coupling(i), &self.pt.y[i + 1]);
            for ((r, a), b) in rx.iter_mut().zip(ety_r).zip(ety_l) {
                *r += a + b;
            }
            rx[3] += 2.0 * x[3];
            rx[4] += st.weight;
            check += rx.iter().sum::<f64>() + x.iter().sum::<f64>();
            self.res.rx[i] = rx;
            let quad = x[3] * x[3];
            pcost += quad + st.weight * x[4];
            let z = &self.pt.z[i];
            let bz: f64 = (0..st.count)
                .map(|k| b.hi[k] * z.hi[k] + b.lo[k] * z.lo[k])
                .sum::<f64>()
                + dot(&b.soc, &z.soc);
            dcost -= quad + bz;
        }
        dcost -= dot(&p.d0, &self.pt.y[0]);
        for b in 0..=m {
            let mut r = if b == 0 { p.d0.map(|v| -v) } else { [0.0; NE] };
            if b < m {
                r = add3(r, mat_vec(&p.r, &self.pt.x[b]));
            }
            if b >= 1 {
                r = add3(r, mat_vec(p.coupling(b - 1), &self.pt.x[b - 1]));
            }
            check += r.iter().sum::<f64>();
            self.res.ry[b] = r;
        }
        let mut info = self.info(pcost, dcost, p.norm_b, p.norm_c);
        info.finite = (check + pcost + dcost).is_finite();
        info
    }

    fn info(&self, pcost: f64, dcost: f64, nb: f64, nc: f64) -> Info {
        let st = &self.prob.stages;
        let nx = max_abs(&self.pt.x);
        let ns = max_abs_cones(&self.pt.s, st);
        let nz = max_abs_cones(&self.pt.z, st);
        let ny = max_abs(&self.pt.y);
        let rp = max_abs(&self.res.ry).max(max_abs_cones(&self.res.rz, st));
        let rd = max_abs(&self.res.rx);
        let gap_abs = (pcost - dcost).abs();
        Info {
            res_primal: rp / (nb + nx + ns).max(1.0),
            res_dual: rd / (nc + nx + ny + nz).max(1.0),
            gap_abs,
            gap_rel: gap_abs / pcost.abs().min(dcost.abs()).max(1.0),
            size: nx.max(nz).max(ny).max(ns),
            finite: true,
        }
    }

    /// Scaling at the current point and the stage Hessians `P + Aᵀ W⁻² A`; factorises.
    fn scale_and_factor(&mut self) -> bool {
        for i in 0..self.prob.stages.len() {
            let st = &self.prob.stages[i];
            let (s, z) = (&self.pt.s[i], &self.pt.z[i]);
            let sc = &mut self.scal[i];
            for p in 0..st.count {
                sc.inv_s.hi[p] = 1.0 / s.hi[p];
                sc.inv_s.lo[p] = 1.0 / s.lo[p];
                sc.inv_z.hi[p] = 1.0 / z.hi[p];
                sc.inv_z.lo[p] = 1.0 / z.lo[p];
                sc.d_hi[p] = z.hi[p] * sc.inv_s.hi[p];
                sc.d_lo[p] = z.lo[p] * sc.inv_s.lo[p];
            }
            let Some(nt) = Nt::at(&s.soc, &z.soc) else {
                return false;
            };
            sc.nt = nt;
        }
        self.build_hessians(false);
        self.kkt.factor(&self.prob, &self.hess)
    }

    /// The stage Hessians from `self.scal` (`identity`: `W = I`).
    pub(super) fn build_hessians(&mut self, identity: bool) {
        for ((h, st), sc) in self.hess.iter_mut().zip(&self.prob.stages).zip(&self.scal) {
            let mut h4 = [[0.0; 4]; 4];
            h4[3][3] = 2.0;
            for (p, pair) in st.pairs.iter().enumerate().take(st.count) {
                let d = if identity {
                    2.0
                } else {
                    sc.d_hi[p] + sc.d_lo[p]
                };
                for r in 0..4 {
                    for c in 0..=r {
                        h4[r][c] += d * pair.g[r] * pair.g[c];
                    }
                }
            }
            let (wbar, eta) = if identity {
                ([1.0, 0.0, 0.0], 1.0)
            } else {
                (sc.nt.wbar, sc.nt.eta)
            };
            let big = (0..4).map(|r| h4[r][r]).fold(1.0, f64::max);
            for (r, row) in h4.iter_mut().enumerate() {
                row[r] += REG * big;
            }
            *h = StageHessian { h4, wbar, eta };
        }
    }
}

fn add3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
