//! Controller parameters (the binary reads them from `config/controller.toml`, every field
//! documented there). [`ControllerConfig::validate`] is called once at start-up.

use crate::supervisor::SupervisorConfig;
use crate::Joints;
use lbrgrasp_shared::traj::{SegmentLimits, SpliceTolerance};
use lbrgrasp_shared::Model;

/// Default contact limits on the robot's external-torque estimate, N·m per joint (see
/// `config/controller.toml`, `[supervisor] external_torque_limit`).
pub const EXTERNAL_TORQUE_LIMIT: Joints = [30.0, 30.0, 20.0, 20.0, 10.0, 10.0, 10.0];

/// Default bound on the overlay torque, N·m per joint: half the datasheet torque (see
/// `config/controller.toml`, `[supervisor] overlay_torque_limit`).
pub const OVERLAY_TORQUE_LIMIT: Joints = [160.0, 160.0, 88.0, 88.0, 55.0, 20.0, 20.0];

/// Largest default torque rate, N·m/s (libfranka's limit for a comparable arm).
pub const MAX_DEFAULT_TORQUE_RATE: f64 = 1000.0;

/// Everything the cycle needs besides the model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControllerConfig {
    /// Closed-loop natural frequency per joint in rad/s (`K_d = ω²`, `K_v = 2ζω`).
    pub omega: Joints,
    /// Damping ratio ζ (1 = critically damped).
    pub zeta: f64,
    /// Feedback inertia per joint in kg·m²: a stiffness/damping floor for unmodelled loads on
    /// the light wrist joints (`law` module doc).
    pub feedback_inertia: Joints,
    /// True when the robot compensates gravity itself (iiwa FRI torque mode, the mock): `g(q)`
    /// is then not added.
    pub gravity_compensated_by_robot: bool,
    /// Velocity-estimate low-pass cut-off in Hz.
    pub velocity_cutoff_hz: f64,
    /// Largest robot time-stamp increment accepted as real, in ns; larger or non-positive steps
    /// advance the clock by one send period and are counted as jumps.
    pub max_clock_step_ns: u64,
    /// Speed below which a stop is considered complete, in rad/s (every joint).
    pub rest_velocity: f64,
    /// Supervisor limits.
    pub supervisor: SupervisorConfig,
    /// Limits and tolerances a segment must satisfy.
    pub segment_limits: SegmentLimits,
    /// Allowed disagreement at a splice.
    pub splice: SpliceTolerance,
}

/// A configuration value out of range, naming the field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConfigError {
    /// The offending field, as named in the TOML file.
    pub field: &'static str,
    /// What is wrong.
    pub reason: &'static str,
}

impl core::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "config field `{}`: {}", self.field, self.reason)
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ConfigError {}

fn positive(field: &'static str, xs: &[f64]) -> Result<(), ConfigError> {
    if xs.iter().all(|x| x.is_finite() && *x > 0.0) {
        Ok(())
    } else {
        Err(ConfigError {
            field,
            reason: "must be finite and > 0",
        })
    }
}

impl ControllerConfig {
    /// Defaults for the iiwa 14 R820: ω = 25 rad/s, ζ = 1, gravity compensated by the robot,
    /// 100 Hz velocity filter, datasheet torque/velocity/position limits from the model, overlay
    /// bound [`OVERLAY_TORQUE_LIMIT`], torque rate `min(1000 N·m/s, 10 × limit per second)`, 2°
    /// position margin, tracking bound 0.05 rad, stale after 20 ms.
    pub fn iiwa14(model: &Model) -> Self {
        let torque: Joints = model.torque_limits().into();
        let mut rate = torque;
        rate.iter_mut()
            .for_each(|x| *x = (*x * 10.0).min(MAX_DEFAULT_TORQUE_RATE));
        Self {
            omega: [25.0; 7],
            zeta: 1.0,
            // A grasped tool (the 1.3 kg drill, 0.15 m beyond the flange) adds about 0.03 kg·m²
            // about A6 and 0.05 about A4 that the model does not know: without this floor its
            // weight held A6 0.049 rad off (fault at 0.05); with it 0.024 rad (HIL, drill trial).
            feedback_inertia: [0.0, 0.0, 0.0, 0.15, 0.08, 0.1, 0.005],
            gravity_compensated_by_robot: true,
            velocity_cutoff_hz: 100.0,
            max_clock_step_ns: 20_000_000,
            rest_velocity: 1e-3,
            supervisor: SupervisorConfig {
                torque_limit: torque,
                overlay_torque_limit: OVERLAY_TORQUE_LIMIT,
                torque_rate_limit: rate,
                q_min: model.position_lower().into(),
                q_max: model.position_upper().into(),
                position_margin: 2.0f64.to_radians(),
                velocity_limit: model.velocity_limits().into(),
                tracking_error_max: 0.05,
                stale_timeout_ns: 20_000_000,
                external_torque_limit: EXTERNAL_TORQUE_LIMIT,
                external_torque_debounce_s: 0.005,
            },
            segment_limits: SegmentLimits::iiwa14(),
            splice: SpliceTolerance::default(),
        }
    }

    /// Checks every value; the error names the TOML field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("gains.omega", &self.omega)?;
        positive("gains.zeta", &[self.zeta])?;
        if !self
            .feedback_inertia
            .iter()
            .all(|v| v.is_finite() && (0.0..=1.0).contains(v))
        {
            return Err(ConfigError {
                field: "gains.feedback_inertia",
                reason: "must be in [0, 1] kg·m²",
            });
        }
        positive("velocity.cutoff_hz", &[self.velocity_cutoff_hz])?;
        if self.max_clock_step_ns == 0 {
            return Err(ConfigError {
                field: "clock.max_step_ms",
                reason: "must be > 0",
            });
        }
        positive("stop.rest_velocity", &[self.rest_velocity])?;
        let s = &self.supervisor;
        positive("supervisor.torque_limit", &s.torque_limit)?;
        positive("supervisor.overlay_torque_limit", &s.overlay_torque_limit)?;
        positive("supervisor.torque_rate_limit", &s.torque_rate_limit)?;
        positive("supervisor.velocity_limit", &s.velocity_limit)?;
        positive("supervisor.tracking_error_max", &[s.tracking_error_max])?;
        if !(s.position_margin.is_finite() && s.position_margin >= 0.0) {
            return Err(ConfigError {
                field: "supervisor.position_margin_deg",
                reason: "must be finite and >= 0",
            });
        }
        positive("supervisor.external_torque_limit", &s.external_torque_limit)?;
        if !(s.external_torque_debounce_s.is_finite()
            && (0.0..=1.0).contains(&s.external_torque_debounce_s))
        {
            return Err(ConfigError {
                field: "supervisor.external_torque_debounce_ms",
                reason: "must be in [0, 1000] ms",
            });
        }
        if s.stale_timeout_ns == 0 {
            return Err(ConfigError {
                field: "supervisor.stale_timeout_ms",
                reason: "must be > 0",
            });
        }
        let ordered =
            s.q_min.iter().zip(s.q_max.iter()).all(|(lo, hi)| {
                lo.is_finite() && hi.is_finite() && lo + 2.0 * s.position_margin < *hi
            });
        if !ordered {
            return Err(ConfigError {
                field: "supervisor.position_margin_deg",
                reason: "limits minus margin leave no range",
            });
        }
        let sp = &self.splice;
        positive("segments.splice_tol", &[sp.q, sp.qd, sp.qdd])?;
        let l = &self.segment_limits;
        positive("segments.qd_max", &l.qd_max)?;
        positive("segments.qdd_max", &l.qdd_max)?;
        positive("segments.tolerances", &[l.consistency_tol, l.rest_tol])?;
        Ok(())
    }
}
