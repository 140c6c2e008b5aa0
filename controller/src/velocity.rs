//! Joint velocity estimate from measured positions over robot time (FRI sends no velocity,
//! DESIGN.md "Controller details").
//!
//! Backward difference `v_raw = (q_k − q_{k−1}) / Δt` followed by a first-order low-pass with
//! time constant `τ = 1/(2π f_c)`: `v_k = v_{k−1} + α (v_raw − v_{k−1})`, `α = Δt/(τ + Δt)`.
//!
//! Delay: the difference lags by `Δt/2`, the filter by `≈ τ` at low frequency, so the total group
//! delay is `≈ Δt/2 + τ` (f_c = 100 Hz, Δt = 1 ms: ≈ 2.1 ms).
//! Noise: white position noise σ_q gives `σ_raw = √2 σ_q / Δt`; the filter scales the variance by
//! `α/(2 − α)`, so `σ_v ≈ √2 σ_q/Δt · √(α/(2−α))` (f_c = 100 Hz, Δt = 1 ms: α ≈ 0.386,
//! σ_v ≈ 0.70 σ_q/Δt; σ_q = 1e-6 rad → ≈ 7e-4 rad/s). Measured on the mock: see
//! `tests/velocity_noise.rs`.

use crate::time::RobotTime;
use crate::Joints;

/// The estimator state. Never allocates; ~10 ns per update.
#[derive(Clone, Copy, Debug)]
pub struct VelocityEstimator {
    /// Filter time constant in s.
    tau_s: f64,
    last: Option<(RobotTime, Joints)>,
    qd: Joints,
}

impl VelocityEstimator {
    /// Estimator with cut-off frequency `cutoff_hz` in Hz (> 0).
    pub fn new(cutoff_hz: f64) -> Self {
        Self {
            tau_s: 1.0 / (2.0 * core::f64::consts::PI * cutoff_hz),
            last: None,
            qd: [0.0; lbrgrasp_shared::DOF],
        }
    }

    /// Forgets the history (the next update starts from zero velocity).
    pub fn reset(&mut self) {
        self.last = None;
        self.qd = [0.0; lbrgrasp_shared::DOF];
    }

    /// Feeds the measured position `q` (rad) at time `t`; returns the estimate in rad/s. A sample
    /// with non-increasing time or non-finite values is ignored (estimate unchanged).
    pub fn update(&mut self, t: RobotTime, q: &Joints) -> Joints {
        if !q.iter().all(|x| x.is_finite()) {
            return self.qd;
        }
        if let Some((t0, q0)) = self.last {
            let dt = t.seconds_since(t0);
            if dt <= 0.0 {
                return self.qd;
            }
            let alpha = dt / (self.tau_s + dt);
            for ((v, a), b) in self.qd.iter_mut().zip(q.iter()).zip(q0.iter()) {
                let raw = (a - b) / dt;
                *v += alpha * (raw - *v);
            }
        }
        self.last = Some((t, *q));
        self.qd
    }

    /// The current estimate in rad/s.
    pub fn get(&self) -> Joints {
        self.qd
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn converges_to_a_constant_velocity() {
        let mut e = VelocityEstimator::new(100.0);
        let mut v = [0.0; 7];
        for k in 0..200u64 {
            let t = RobotTime::from_nanos(k * 1_000_000);
            let q = [0.5 * k as f64 * 1e-3; 7];
            v = e.update(t, &q);
        }
        assert!(v.iter().all(|x| (x - 0.5).abs() < 1e-9));
    }

    #[test]
    fn ignores_bad_samples() {
        let mut e = VelocityEstimator::new(100.0);
        e.update(RobotTime::from_nanos(0), &[0.0; 7]);
        let v = e.update(RobotTime::from_nanos(0), &[1.0; 7]);
        assert_eq!(v, [0.0; 7]);
        let v = e.update(RobotTime::from_nanos(1), &[f64::NAN; 7]);
        assert_eq!(v, [0.0; 7]);
    }
}
