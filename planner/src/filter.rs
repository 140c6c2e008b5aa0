//! Object-pose Kalman filter of the seed (§ "Object pose localization", eqs. of the KF):
//! triple-integrator process model per axis, 18 states `ξ = [p, ṗ, p̈, o, ȯ, ö]` with `o` the ZYX
//! Euler angles `[ψ, φ, θ]` (yaw, pitch, roll), `A = [[1, Δt, Δt²/2], [0, 1, Δt], [0, 0, 1]] ⊗ I₃`
//! for the position and the orientation block, `H` selecting `p` and `o`, process noise `Q_w`
//! and measurement noise `Q_v` from config.
//!
//! Additions a real vision stream needs (mp-trajopt.md §5):
//! - `Δt` varies with the capture times, so `Q_w(Δt)` is the white-jerk discretisation
//!   `s · [[Δt⁵/20, Δt⁴/8, Δt³/6], [Δt⁴/8, Δt³/3, Δt²/2], [Δt³/6, Δt²/2, Δt]] ⊗ I₃` with the jerk
//!   spectral densities `s` from config (at a fixed `Δt` it is the seed's constant `Q_w`);
//! - measured Euler angles are unwrapped against the prediction, `z' = ô⁻ + wrap(z − ô⁻)`, and the
//!   state angles re-wrapped after the update, so crossing ±π is not a 2π jump;
//! - Mahalanobis gating: an innovation with `NIS = yᵀ S⁻¹ y` above the χ²(6) gate is rejected;
//!   after `max_consecutive_rejects` rejections in a row the filter re-initialises on the next
//!   measurement (the object really moved, e.g. was put down elsewhere);
//! - manoeuvres: a hand that turns or reverses leaves the low-jerk model, and its measurements
//!   are gated out one after the other while the estimate coasts on the old velocity. After
//!   `manoeuvre_after_rejects` rejections in a row the filter tests the hypothesis "the object
//!   changed its velocity just after the last accepted measurement" (a bounce, a turn, a push):
//!   it adds an unknown velocity change of standard deviation `manoeuvre_velocity_std` (and an
//!   acceleration change of `manoeuvre_accel_std`) to the last accepted state's covariance and
//!   re-runs the rejected measurements from there. If every one of them passes the same gate
//!   under that hypothesis, the run is accepted and the re-run state kept (it has learnt the
//!   new velocity); if not, they stay rejected. A single outlier, a flipped orientation or a
//!   jump farther than such a velocity change carries the object stays rejected. (The
//!   white-jerk model itself cannot explain a bounce: reversing 0.2 m/s within 0.1 s needs a
//!   jerk density of ~500 m²/s⁵, which would let through outliers of 50 mm.) (A two-model IMM would blend the models on every sample and
//!   make the conveyor's and turntable's velocity noisier; the re-run changes nothing while the
//!   measurements fit the quiet model.)
//! - dropouts: no measurement means pure prediction; after `lost_after_s` without an accepted
//!   measurement the track is lost and the next measurement re-initialises it;
//! - [`PoseFilter::estimate_at`] predicts the state to "now" (vision latency compensation) without
//!   changing the filter.
//!
//! Update in the Joseph form with a Cholesky solve for `S` (never an explicit inverse). Never
//! allocates; one update is a few 18×18 products (~µs). Known limit of the seed's Euler
//! parametrisation: near pitch ±90° (gimbal lock) yaw and roll are ill-defined; objects on a table
//! stay far from it.

use nalgebra::{SMatrix, SVector, UnitQuaternion, Vector3};
use std::f64::consts::PI;

/// Host CLOCK_MONOTONIC time in ns (the vision capture clock after mapping): the workspace's
/// one monotonic clock type, re-exported here.
pub use lbrgrasp_shared::time::MonoNs;

/// Filter parameters (config section `[filter]`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct FilterConfig {
    /// Jerk spectral density of the position axes in m²/s⁵ (`Q_w`, position block).
    pub jerk_psd_position: f64,
    /// Jerk spectral density of the Euler angles in rad²/s⁵ (`Q_w`, orientation block).
    pub jerk_psd_orientation: f64,
    /// Measurement standard deviation of the position in m (`Q_v`).
    pub meas_std_position: f64,
    /// Measurement standard deviation of each Euler angle in rad (`Q_v`).
    pub meas_std_orientation: f64,
    /// Initial standard deviation of velocity (m/s) and angular rate (rad/s).
    pub init_std_rate: f64,
    /// Initial standard deviation of acceleration (m/s²) and angular acceleration (rad/s²).
    pub init_std_accel: f64,
    /// Gate on the normalised innovation squared, χ²(6) (22.46 = 99.9 %).
    pub gate_nis: f64,
    /// Rejections in a row after which the next measurement re-initialises.
    pub max_consecutive_rejects: u32,
    /// Rejections in a row after which they are re-run under the manoeuvre model
    /// (`0` = never; at most [`MAX_MANOEUVRE_RUN`]).
    #[serde(default = "default_manoeuvre_after_rejects")]
    pub manoeuvre_after_rejects: u32,
    /// Standard deviation in m/s of the velocity change per axis a manoeuvre may bring.
    #[serde(default = "default_manoeuvre_velocity_std")]
    pub manoeuvre_velocity_std: f64,
    /// Standard deviation in m/s² of the acceleration change per axis a manoeuvre may bring.
    #[serde(default = "default_manoeuvre_accel_std")]
    pub manoeuvre_accel_std: f64,
    /// Time in s without an accepted measurement after which the track is lost.
    pub lost_after_s: f64,
    /// Longest prediction horizon in s for [`PoseFilter::estimate_at`] (caps extrapolation).
    pub max_predict_s: f64,
}

/// Longest run of rejected measurements the manoeuvre test re-runs.
pub const MAX_MANOEUVRE_RUN: usize = 8;

fn default_manoeuvre_after_rejects() -> u32 {
    2
}

fn default_manoeuvre_velocity_std() -> f64 {
    0.3
}

fn default_manoeuvre_accel_std() -> f64 {
    1.0
}

impl Default for FilterConfig {
    /// Tuned to the vision stand-in in motion (see config/planner.toml `[filter]`).
    fn default() -> Self {
        Self {
            jerk_psd_position: 0.005,
            jerk_psd_orientation: 0.02,
            meas_std_position: 0.006,
            meas_std_orientation: 0.05,
            init_std_rate: 0.3,
            init_std_accel: 1.0,
            gate_nis: 22.46,
            max_consecutive_rejects: 5,
            manoeuvre_after_rejects: default_manoeuvre_after_rejects(),
            manoeuvre_velocity_std: default_manoeuvre_velocity_std(),
            manoeuvre_accel_std: default_manoeuvre_accel_std(),
            lost_after_s: 0.5,
            max_predict_s: 0.5,
        }
    }
}

/// Invalid configuration or measurement.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FilterError {
    /// A config value is not positive and finite.
    #[error("filter config `{0}` must be positive and finite")]
    BadConfig(&'static str),
    /// `manoeuvre_after_rejects` is larger than the run the filter keeps.
    #[error("filter config `manoeuvre_after_rejects` = {0} must be at most {MAX_MANOEUVRE_RUN}")]
    ManoeuvreRunTooLong(u32),
    /// The measurement is older than the filter state.
    #[error("measurement at {meas_ns} ns is older than the filter state at {state_ns} ns")]
    OutOfOrder {
        /// Capture time of the measurement in ns.
        meas_ns: u64,
        /// Time of the filter state in ns.
        state_ns: u64,
    },
    /// NaN or infinity in the measurement.
    #[error("measurement is not finite")]
    NonFinite,
}

/// What an update did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum UpdateOutcome {
    /// First measurement of a track (or re-acquired after loss / repeated rejections).
    Initialised,
    /// Measurement accepted with this normalised innovation squared.
    Accepted {
        /// NIS of the innovation.
        nis: f64,
    },
    /// The measurement and the rejected ones before it were accepted as a manoeuvre (module
    /// doc): the state was re-run from the last accepted one under the manoeuvre model.
    Manoeuvre {
        /// Measurements re-run, this one included.
        run: u32,
        /// Largest NIS of the re-run (under the manoeuvre model).
        nis: f64,
    },
    /// Measurement gated out as an outlier.
    Rejected {
        /// NIS of the innovation.
        nis: f64,
    },
}

/// Filtered pose at some time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseEstimate {
    /// Position in m, base frame.
    pub position: Vector3<f64>,
    /// Velocity in m/s.
    pub velocity: Vector3<f64>,
    /// Acceleration in m/s².
    pub acceleration: Vector3<f64>,
    /// ZYX Euler angles `[ψ, φ, θ]` (yaw, pitch, roll) in rad, each wrapped to (−π, π].
    pub euler: Vector3<f64>,
    /// Rates of the Euler angles in rad/s.
    pub euler_rate: Vector3<f64>,
    /// Orientation as unit quaternion.
    pub orientation: UnitQuaternion<f64>,
    /// Time in s since the last accepted measurement's capture.
    pub age_s: f64,
    /// Position standard deviation in m (root of the mean diagonal of the position covariance).
    pub std_position: f64,
}

const N: usize = 18;
type Mat = SMatrix<f64, N, N>;
type Vec18 = SVector<f64, N>;
type Mat6 = SMatrix<f64, 6, 6>;
type Vec6 = SVector<f64, 6>;

/// Wraps an angle to (−π, π] in rad.
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI {
        w + 2.0 * PI
    } else {
        w
    }
}

/// ZYX Euler angles `[ψ, φ, θ]` (yaw, pitch, roll) of a rotation in rad.
pub fn euler_zyx(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let (roll, pitch, yaw) = q.euler_angles();
    Vector3::new(yaw, pitch, roll)
}

/// Rotation from ZYX Euler angles `[ψ, φ, θ]` in rad: `Rz(ψ) Ry(φ) Rx(θ)`.
pub fn from_euler_zyx(o: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(o.z, o.y, o.x)
}

/// The seed's linear Kalman filter with gating, dropouts and latency compensation.
#[derive(Clone, Debug)]
pub struct PoseFilter {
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
    Fits { nis: f64, x: Vec18, p: Mat },
    /// Gated out: the prediction only.
    Outlier {
        nis: f64,
        x_pred: Vec18,
        p_pred: Mat,
    },
}

/// Rows of `H`: state indices of p and o.
const H_IDX: [usize; 6] = [0, 1, 2, 9, 10, 11];

impl PoseFilter {
    /// A filter without a track.
    pub fn new(cfg: FilterConfig) -> Result<Self, FilterError> {
        let checks = [
            ("jerk_psd_position", cfg.jerk_psd_position),
            ("jerk_psd_orientation", cfg.jerk_psd_orientation),
            ("meas_std_position", cfg.meas_std_position),
            ("meas_std_orientation", cfg.meas_std_orientation),
            ("init_std_rate", cfg.init_std_rate),
            ("init_std_accel", cfg.init_std_accel),
            ("gate_nis", cfg.gate_nis),
            ("manoeuvre_velocity_std", cfg.manoeuvre_velocity_std),
            ("manoeuvre_accel_std", cfg.manoeuvre_accel_std),
            ("lost_after_s", cfg.lost_after_s),
            ("max_predict_s", cfg.max_predict_s),
        ];
        if let Some((name, _)) = checks.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
            return Err(FilterError::BadConfig(name));
        }
        if cfg.manoeuvre_after_rejects as usize > MAX_MANOEUVRE_RUN {
            return Err(FilterError::ManoeuvreRunTooLong(
                cfg.manoeuvre_after_rejects,
            ));
        }
        let mut r = Mat6::zeros();
        for i in 0..3 {
            r[(i, i)] = cfg.meas_std_position.powi(2);
            r[(i + 3, i + 3)] = cfg.meas_std_orientation.powi(2);
        }
        Ok(Self {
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
            r,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &FilterConfig {
        &self.cfg
    }

    /// Drops the track.
    pub fn reset(&mut self) {
        self.t = None;
        self.last_accepted = None;
        self.rejects_in_row = 0;
        self.run_len = 0;
    }

    /// Whether a track exists and its last accepted measurement is younger than `lost_after_s`.
    pub fn is_tracking(&self, now: MonoNs) -> bool {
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
    }

    /// Processes one measurement captured at `t` (position in m, orientation, base frame).
    pub fn update(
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
            Innovation::Fits { nis, x, p } => {
                self.accept(t, x, p);
                Ok(UpdateOutcome::Accepted { nis })
            }
            Innovation::Outlier {
                nis,
                x_pred,
                p_pred,
            } => {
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
        // `nis > gate` written so that a NaN NIS is rejected too.
        if nis.is_nan() || nis > self.cfg.gate_nis {
            return Innovation::Outlier {
                nis,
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
        Innovation::Fits { nis, x, p }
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
            let Innovation::Fits { nis, x: xu, p: pu } = self.step(&x, &p, dt, &q, &z) else {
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
    pub fn estimate_at(&self, now: MonoNs) -> Option<PoseEstimate> {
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
