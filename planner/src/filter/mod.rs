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
//!   jerk density of ~500 m²/s⁵, which would let through outliers of 50 mm.) The re-run changes
//!   nothing while the measurements fit the model;
//! - dropouts: no measurement means pure prediction; after `lost_after_s` without an accepted
//!   measurement the track is lost and the next measurement re-initialises it;
//! - [`PoseFilter::estimate_at`] predicts the state to "now" (vision latency compensation) without
//!   changing the filter;
//! - two motion models: a hand jerks far more than a conveyor or a turntable, and one jerk
//!   density cannot serve both (low: the estimate trails a hand by 10–15 mm and coasts past its
//!   turns; high: the turntable's velocity, extrapolated by the task over 1.5 s, turns noisy).
//!   The filter runs the quiet model (`jerk_psd_position`) and, unless
//!   `agile_jerk_psd_position` is 0, an agile one beside it, each with its own gate and
//!   manoeuvre test, and weighs them as a two-state Markov chain (switching with
//!   `model_switch_probability` per measurement) by the Gaussian likelihood of each
//!   measurement under each model's prediction. The estimate is the quiet model's while the
//!   agile weight is low and the agile model's while it is high, blended in between
//!   (`AGILE_BLEND`); the orientation is the likelier model's. The models
//!   do not mix their states (an IMM would; here each stays the optimal filter of its own
//!   hypothesis, and a wrong one cannot drag the other). Each model costs one update (~µs).
//!
//! Update in the Joseph form with a Cholesky solve for `S` (never an explicit inverse). Never
//! allocates; one update is a few 18×18 products (~µs). Known limit of the seed's Euler
//! parametrisation: near pitch ±90° (gimbal lock) yaw and roll are ill-defined; objects on a table
//! stay far from it.

use nalgebra::{UnitQuaternion, Vector3};
use std::f64::consts::PI;

mod track;
use track::Track;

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
    /// Jerk spectral density of the position axes in m²/s⁵ of the agile model (a hand);
    /// 0 = the quiet model alone.
    #[serde(default = "default_agile_jerk_psd_position")]
    pub agile_jerk_psd_position: f64,
    /// Probability per measurement that the object switches between quiet and agile motion.
    #[serde(default = "default_model_switch_probability")]
    pub model_switch_probability: f64,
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

fn default_agile_jerk_psd_position() -> f64 {
    0.3
}

fn default_model_switch_probability() -> f64 {
    0.05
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
            agile_jerk_psd_position: default_agile_jerk_psd_position(),
            model_switch_probability: default_model_switch_probability(),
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
    /// `model_switch_probability` is not in (0, 0.5).
    #[error("filter config `model_switch_probability` = {0} must be in (0, 0.5)")]
    SwitchProbability(f64),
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

/// Log-likelihood gap (nats) at which a model's weight saturates: one measurement can shift the
/// models' odds by at most `e^this` (an outlier must not flip the model on its own).
const MAX_LOG_LIKELIHOOD_STEP: f64 = 6.0;
/// Model weights stay inside `[this, 1 − this]` so either model can take over again.
const MIN_MODEL_WEIGHT: f64 = 1e-4;
/// The estimate is the quiet model's up to this agile weight and the agile model's from the
/// second, blended linearly between. On the vision stand-in (6 mm, correlated over 0.1 s) the
/// agile weight sits at 0.08 / 0.24 (p10 / p50) on a turntable and 0.19 / 0.85 on a hand at
/// 1.5× speed: a plain blend by the weight let a quarter of the agile model's noise into the
/// turntable's velocity, which the task extrapolates over 1.5 s.
const AGILE_BLEND: [f64; 2] = [0.3, 0.7];
/// The same for velocity and acceleration.
const AGILE_RATE_BLEND: [f64; 2] = [0.6, 0.9];

/// The pose filter: the quiet and the agile motion model (module doc) and the weight of the
/// agile one.
#[derive(Clone, Debug)]
pub struct PoseFilter {
    cfg: FilterConfig,
    quiet: Track,
    agile: Option<Track>,
    /// Probability that the agile model holds.
    agile_weight: f64,
}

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
        if !(cfg.agile_jerk_psd_position.is_finite() && cfg.agile_jerk_psd_position >= 0.0) {
            return Err(FilterError::BadConfig("agile_jerk_psd_position"));
        }
        if !(cfg.model_switch_probability > 0.0 && cfg.model_switch_probability < 0.5) {
            return Err(FilterError::SwitchProbability(cfg.model_switch_probability));
        }
        let agile = (cfg.agile_jerk_psd_position > 0.0).then(|| {
            Track::new(FilterConfig {
                jerk_psd_position: cfg.agile_jerk_psd_position,
                ..cfg
            })
        });
        Ok(Self {
            cfg,
            quiet: Track::new(cfg),
            agile,
            agile_weight: 0.5,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &FilterConfig {
        &self.cfg
    }

    /// Drops the track.
    pub fn reset(&mut self) {
        self.quiet.reset();
        if let Some(a) = &mut self.agile {
            a.reset();
        }
        self.agile_weight = 0.5;
    }

    /// Whether a track exists and its last accepted measurement is younger than `lost_after_s`
    /// (in either model).
    pub fn is_tracking(&self, now: MonoNs) -> bool {
        self.quiet.is_tracking(now) || self.agile.as_ref().is_some_and(|a| a.is_tracking(now))
    }

    /// The probability that the agile model holds (0 with one model).
    pub fn agile_weight(&self) -> f64 {
        if self.agile.is_some() {
            self.agile_weight
        } else {
            0.0
        }
    }

    /// Processes one measurement captured at `t` (position in m, orientation, base frame).
    /// With two models the outcome is the more likely model's, unless it rejected the
    /// measurement and the other took it.
    pub fn update(
        &mut self,
        t: MonoNs,
        position: &Vector3<f64>,
        orientation: &UnitQuaternion<f64>,
    ) -> Result<UpdateOutcome, FilterError> {
        let quiet = self.quiet.update(t, position, orientation)?;
        let Some(agile_track) = &mut self.agile else {
            return Ok(quiet);
        };
        let agile = agile_track.update(t, position, orientation)?;
        let s = self.cfg.model_switch_probability;
        let w = self.agile_weight * (1.0 - s) + (1.0 - self.agile_weight) * s;
        self.agile_weight = match (self.quiet.log_likelihood(), agile_track.log_likelihood()) {
            (Some(lq), Some(la)) => {
                let d = (la - lq).clamp(-MAX_LOG_LIKELIHOOD_STEP, MAX_LOG_LIKELIHOOD_STEP);
                w / (w + (1.0 - w) * (-d).exp())
            }
            // A model (re)started: no likelihood to weigh; a fresh track starts undecided.
            (None, None) => 0.5,
            _ => w,
        }
        .clamp(MIN_MODEL_WEIGHT, 1.0 - MIN_MODEL_WEIGHT);
        let rejected = |o: &UpdateOutcome| matches!(o, UpdateOutcome::Rejected { .. });
        let (first, second) = if self.agile_weight > 0.5 {
            (agile, quiet)
        } else {
            (quiet, agile)
        };
        Ok(if rejected(&first) && !rejected(&second) {
            second
        } else {
            first
        })
    }

    /// The filtered pose predicted to `now` (latency compensation); `None` without a track or
    /// when the track is lost. The prediction horizon is capped at `max_predict_s`. With two
    /// models: position, velocity and acceleration blended by the agile weight mapped through
    /// [`AGILE_BLEND`], orientation from the more likely model.
    pub fn estimate_at(&self, now: MonoNs) -> Option<PoseEstimate> {
        let quiet = self.quiet.estimate_at(now);
        let Some(agile_track) = &self.agile else {
            return quiet;
        };
        let agile = agile_track.estimate_at(now);
        let (q, a) = match (quiet, agile) {
            (Some(q), Some(a)) => (q, a),
            (q, a) => return q.or(a),
        };
        // The share of the agile model in a quantity blended over `band`.
        let share =
            |band: [f64; 2]| ((self.agile_weight - band[0]) / (band[1] - band[0])).clamp(0.0, 1.0);
        let mix = |w: f64, x: Vector3<f64>, y: Vector3<f64>| x * (1.0 - w) + y * w;
        let (w, wv) = (share(AGILE_BLEND), share(AGILE_RATE_BLEND));
        let gap = (a.position - q.position).norm_squared() / 3.0;
        let mut out = if w > 0.5 { a } else { q };
        out.position = mix(w, q.position, a.position);
        out.velocity = mix(wv, q.velocity, a.velocity);
        out.acceleration = mix(wv, q.acceleration, a.acceleration);
        out.age_s = q.age_s.min(a.age_s);
        out.std_position =
            ((1.0 - w) * q.std_position.powi(2) + w * a.std_position.powi(2) + w * (1.0 - w) * gap)
                .sqrt();
        Some(out)
    }
}
