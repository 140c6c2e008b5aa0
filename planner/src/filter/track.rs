//! One motion model of the pose filter (module doc of `filter`): state, gating, manoeuvre
//! test, prediction.

use super::{
    euler_zyx, from_euler_zyx, wrap_angle, FilterConfig, FilterError, MonoNs, PoseEstimate,
    UpdateOutcome, MAX_MANOEUVRE_RUN,
};
use nalgebra::{SMatrix, SVector, UnitQuaternion, Vector3};

const N: usize = 18;
type Mat = SMatrix<f64, N, N>;
type Vec18 = SVector<f64, N>;
type Mat6 = SMatrix<f64, 6, 6>;
type Vec6 = SVector<f64, 6>;

/// One motion model of the filter: the seed's linear Kalman filter with gating, manoeuvre
/// test, dropouts and latency compensation, at one position jerk density.
#[derive(Clone, Debug)]
pub(super) struct Track {
    cfg: FilterConfig,
    /// State estimate at `t`.
    x: Vec18,
    /// State covariance at `t`.
    p: Mat,
    /// Time of `x` (capture time of the last processed measurement); `None` = no track.
    t: Option<MonoNs>,
    /// Capture time of the last accepted measurement.
    last_accepted: Option<MonoNs>,
    rejects_in_row: u32,
    /// State and covariance right after the last accepted measurement (at `last_accepted`).
    accepted_x: Vec18,
    accepted_p: Mat,
    /// The rejected measurements since then (capture time, `[p, o]` as measured), oldest
    /// first; `run_len` of them valid.
    run: [(MonoNs, Vec6); MAX_MANOEUVRE_RUN],
    run_len: usize,
    /// Log-likelihood of the last measurement under this model's prediction (`None` when it
    /// (re)initialised the track).
    log_likelihood: Option<f64>,
    /// `Q_v`.
    r: Mat6,
}

/// `A(Δt)` of the seed.
fn transition(dt: f64) -> Mat {
    let mut a = Mat::identity();
    for block in [0, 9] {
        for axis in 0..3 {
            let p = block + axis;
            a[(p, p + 3)] = dt;
            a[(p, p + 6)] = 0.5 * dt * dt;
            a[(p + 3, p + 6)] = dt;
        }
    }
    a
}

/// `Q_w(Δt)`: white-jerk discretisation (see module doc).
fn process_noise(cfg: &FilterConfig, dt: f64) -> Mat {
    let (psd_position, psd_orientation) = (cfg.jerk_psd_position, cfg.jerk_psd_orientation);
    let g = [
        [dt.powi(5) / 20.0, dt.powi(4) / 8.0, dt.powi(3) / 6.0],
        [dt.powi(4) / 8.0, dt.powi(3) / 3.0, dt.powi(2) / 2.0],
        [dt.powi(3) / 6.0, dt.powi(2) / 2.0, dt],
    ];
    let mut q = Mat::zeros();
    for (block, s) in [(0, psd_position), (9, psd_orientation)] {
        for axis in 0..3 {
            for (i, row) in g.iter().enumerate() {
                for (j, gij) in row.iter().enumerate() {
                    q[(block + axis + 3 * i, block + axis + 3 * j)] = s * gij;
                }
            }
        }
    }
    q
}

/// What one prediction and update would do.
enum Innovation {
    /// `S` lost definiteness (numerical breakdown).
    Breakdown,
    /// Inside the gate: the updated state.
    Fits {
        nis: f64,
        log_likelihood: f64,
        x: Vec18,
        p: Mat,
    },
    /// Gated out: the prediction only.
    Outlier {
        nis: f64,
        log_likelihood: f64,
        x_pred: Vec18,
        p_pred: Mat,
    },
}

/// Rows of `H`: state indices of p and o.
const H_IDX: [usize; 6] = [0, 1, 2, 9, 10, 11];

impl Track {
    /// A model without a track (the caller has validated `cfg`).
    pub(super) fn new(cfg: FilterConfig) -> Self {
        let mut r = Mat6::zeros();
        for i in 0..3 {
            r[(i, i)] = cfg.meas_std_position.powi(2);
            r[(i + 3, i + 3)] = cfg.meas_std_orientation.powi(2);
        }
        Self {
            cfg,
            x: Vec18::zeros(),
            p: Mat::identity(),
            t: None,
            last_accepted: None,
            rejects_in_row: 0,
            accepted_x: Vec18::zeros(),
            accepted_p: Mat::identity(),
            run: [(MonoNs(0), Vec6::zeros()); MAX_MANOEUVRE_RUN],
            run_len: 0,
            log_likelihood: None,
            r,
        }
    }

    /// Drops the track.
    pub(super) fn reset(&mut self) {
        self.log_likelihood = None;
        self.t = None;
        self.last_accepted = None;
        self.rejects_in_row = 0;
        self.run_len = 0;
    }

    /// Whether a track exists and its last accepted measurement is younger than `lost_after_s`.
    pub(super) fn is_tracking(&self, now: MonoNs) -> bool {
        self.last_accepted
            .is_some_and(|t| now.secs_since(t) <= self.cfg.lost_after_s)
    }

    fn initialise(&mut self, t: MonoNs, z: &Vec6) {
        self.x = Vec18::zeros();
        for (k, idx) in H_IDX.iter().enumerate() {
            self.x[*idx] = z[k];
        }
        self.p = Mat::zeros();
        for block in [0, 9] {
            for axis in 0..3 {
                let (sp, std_meas) = if block == 0 {
                    (block + axis, self.cfg.meas_std_position)
                } else {
                    (block + axis, self.cfg.meas_std_orientation)
                };
                self.p[(sp, sp)] = std_meas.powi(2);
                self.p[(sp + 3, sp + 3)] = self.cfg.init_std_rate.powi(2);
                self.p[(sp + 6, sp + 6)] = self.cfg.init_std_accel.powi(2);
            }
        }
        self.t = Some(t);
        self.last_accepted = Some(t);
        self.rejects_in_row = 0;
        self.run_len = 0;
        self.accepted_x = self.x;
        self.accepted_p = self.p;
        self.log_likelihood = None;
    }

    /// Processes one measurement captured at `t` (position in m, orientation, base frame).
    pub(super) fn update(
        &mut self,
        t: MonoNs,
        position: &Vector3<f64>,
        orientation: &UnitQuaternion<f64>,
    ) -> Result<UpdateOutcome, FilterError> {
        if !(position.iter().all(|v| v.is_finite())
            && orientation.coords.iter().all(|v| v.is_finite()))
        {
            return Err(FilterError::NonFinite);
        }
        let o = euler_zyx(orientation);
        let z = Vec6::new(position.x, position.y, position.z, o.x, o.y, o.z);
        let t_state = match (self.t, self.last_accepted) {
            (Some(ts), Some(la))
                if t.secs_since(la) <= self.cfg.lost_after_s
                    && self.rejects_in_row < self.cfg.max_consecutive_rejects =>
            {
                ts
            }
            _ => {
                // No track, track lost, or the object consistently elsewhere: start afresh.
                self.initialise(t, &z);
                return Ok(UpdateOutcome::Initialised);
            }
        };
        if t < t_state {
            return Err(FilterError::OutOfOrder {
                meas_ns: t.0,
                state_ns: t_state.0,
            });
        }
        let dt = t.secs_since(t_state);
        let (x, p) = (self.x, self.p);
        match self.step(&x, &p, dt, &process_noise(&self.cfg, dt), &z) {
            Innovation::Breakdown => {
                // S is R plus a covariance, so this means numerical breakdown: restart cleanly.
                self.initialise(t, &z);
                Ok(UpdateOutcome::Initialised)
            }
            Innovation::Fits {
                nis,
                log_likelihood,
                x,
                p,
            } => {
                self.accept(t, x, p);
                self.log_likelihood = Some(log_likelihood);
                Ok(UpdateOutcome::Accepted { nis })
            }
            Innovation::Outlier {
                nis,
                log_likelihood,
                x_pred,
                p_pred,
            } => {
                self.log_likelihood = Some(log_likelihood);
                // The prediction to `t` is kept even for a rejected measurement: time moves on.
                self.x = x_pred;
                self.p = p_pred;
                self.t = Some(t);
                self.rejects_in_row += 1;
                self.push_rejected(t, z);
                Ok(self
                    .try_manoeuvre()
                    .unwrap_or(UpdateOutcome::Rejected { nis }))
            }
        }
    }

    /// Predicts `(x, p)` by `dt` with process noise `q` and updates it with `z` (angles are
    /// unwrapped against the prediction); the filter itself is not touched.
    fn step(&self, x: &Vec18, p: &Mat, dt: f64, q: &Mat, z: &Vec6) -> Innovation {
        let a = transition(dt);
        let x_pred = a * x;
        let p_pred = a * p * a.transpose() + q;
        let mut z = *z;
        for k in 3..6 {
            let pred = x_pred[H_IDX[k]];
            z[k] = pred + wrap_angle(z[k] - pred);
        }
        let mut hx = Vec6::zeros();
        let mut s = Mat6::zeros();
        let mut pht = SMatrix::<f64, N, 6>::zeros();
        for (k, ik) in H_IDX.iter().enumerate() {
            hx[k] = x_pred[*ik];
            for (l, il) in H_IDX.iter().enumerate() {
                s[(k, l)] = p_pred[(*ik, *il)];
            }
            for row in 0..N {
                pht[(row, k)] = p_pred[(row, *ik)];
            }
        }
        s += self.r;
        let y = z - hx;
        let Some(chol) = s.cholesky() else {
            return Innovation::Breakdown;
        };
        let nis = y.dot(&chol.solve(&y));
        // Gaussian log-likelihood up to a constant; the NIS capped at twice the gate, so that an
        // outlier both models reject weighs them by their covariances only.
        let log_det: f64 = (0..6).map(|i| 2.0 * chol.l_dirty()[(i, i)].ln()).sum();
        let capped = if nis.is_nan() {
            2.0 * self.cfg.gate_nis
        } else {
            nis.min(2.0 * self.cfg.gate_nis)
        };
        let log_likelihood = -0.5 * (capped + log_det);
        // `nis > gate` written so that a NaN NIS is rejected too.
        if nis.is_nan() || nis > self.cfg.gate_nis {
            return Innovation::Outlier {
                nis,
                log_likelihood,
                x_pred,
                p_pred,
            };
        }
        // K = P Hᵀ S⁻¹  (S symmetric: K = (S⁻¹ H P)ᵀ).
        let k = chol.solve(&pht.transpose()).transpose();
        let mut x = x_pred + k * y;
        let mut kh = Mat::zeros();
        for (c, ic) in H_IDX.iter().enumerate() {
            for row in 0..N {
                kh[(row, *ic)] = k[(row, c)];
            }
        }
        let i_kh = Mat::identity() - kh;
        let kr = k * self.r * k.transpose();
        let p = i_kh * p_pred * i_kh.transpose() + kr;
        for idx in [9, 10, 11] {
            x[idx] = wrap_angle(x[idx]);
        }
        Innovation::Fits {
            nis,
            log_likelihood,
            x,
            p,
        }
    }

    /// Log-likelihood of the last measurement under this model (`None` after a (re)start).
    pub(super) fn log_likelihood(&self) -> Option<f64> {
        self.log_likelihood
    }

    /// Takes the updated `(x, p)` at `t` as the filter state after an accepted measurement.
    fn accept(&mut self, t: MonoNs, x: Vec18, p: Mat) {
        self.x = x;
        self.p = p;
        self.t = Some(t);
        self.accepted_x = x;
        self.accepted_p = p;
        self.last_accepted = Some(t);
        self.rejects_in_row = 0;
        self.run_len = 0;
    }

    /// Keeps a rejected measurement for the manoeuvre test (the oldest is dropped when full).
    fn push_rejected(&mut self, t: MonoNs, z: Vec6) {
        if self.run_len == MAX_MANOEUVRE_RUN {
            self.run.copy_within(1.., 0);
            self.run_len -= 1;
        }
        self.run[self.run_len] = (t, z);
        self.run_len += 1;
    }

    /// The manoeuvre test of the module doc: `Some` when the rejected run was accepted.
    fn try_manoeuvre(&mut self) -> Option<UpdateOutcome> {
        let after = self.cfg.manoeuvre_after_rejects;
        if after == 0 || self.rejects_in_row < after {
            return None;
        }
        let (mut t, mut x, mut p) = (self.last_accepted?, self.accepted_x, self.accepted_p);
        for axis in 0..3 {
            p[(axis + 3, axis + 3)] += self.cfg.manoeuvre_velocity_std.powi(2);
            p[(axis + 6, axis + 6)] += self.cfg.manoeuvre_accel_std.powi(2);
        }
        let mut worst = 0.0f64;
        for (tm, z) in self.run[..self.run_len].iter().copied() {
            let dt = tm.secs_since(t);
            let q = process_noise(&self.cfg, dt);
            let Innovation::Fits {
                nis, x: xu, p: pu, ..
            } = self.step(&x, &p, dt, &q, &z)
            else {
                return None;
            };
            (t, x, p) = (tm, xu, pu);
            worst = worst.max(nis);
        }
        let run = self.run_len as u32;
        self.accept(t, x, p);
        Some(UpdateOutcome::Manoeuvre { run, nis: worst })
    }

    /// The filtered pose predicted to `now` (latency compensation); `None` without a track or
    /// when the track is lost. The prediction horizon is capped at `max_predict_s`.
    pub(super) fn estimate_at(&self, now: MonoNs) -> Option<PoseEstimate> {
        let (t, la) = (self.t?, self.last_accepted?);
        let age_s = now.secs_since(la);
        if age_s > self.cfg.lost_after_s {
            return None;
        }
        let dt = now.secs_since(t).clamp(0.0, self.cfg.max_predict_s);
        let a = transition(dt);
        let x = a * self.x;
        let p = a * self.p * a.transpose() + process_noise(&self.cfg, dt);
        let euler = Vector3::new(wrap_angle(x[9]), wrap_angle(x[10]), wrap_angle(x[11]));
        Some(PoseEstimate {
            position: Vector3::new(x[0], x[1], x[2]),
            velocity: Vector3::new(x[3], x[4], x[5]),
            acceleration: Vector3::new(x[6], x[7], x[8]),
            euler,
            euler_rate: Vector3::new(x[12], x[13], x[14]),
            orientation: from_euler_zyx(&euler),
            age_s: age_s.max(0.0),
            std_position: ((p[(0, 0)] + p[(1, 1)] + p[(2, 2)]) / 3.0).sqrt(),
        })
    }
}
