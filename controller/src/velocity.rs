//! Joint velocity estimate from measured positions over robot time (FRI sends no velocity,
//! DESIGN.md "Controller details").
//!
//! Backward difference `v_raw = (q_k − q_{k−1}) / Δt` followed by a first-order low-pass with
//! time constant `τ = 1/(2π f_c)`: `v_k = v_{k−1} + α (v_raw − v_{k−1})`, `α = Δt/(τ + Δt)`.
//!
//! Delay: the difference lags by `Δt/2`, the filter by `≈ τ` at low frequency, so the total group
//! delay is `≈ Δt/2 + τ` (f_c = 100 Hz, Δt = 1 ms: ≈ 2.1 ms).
//! Noise: white position noise σ_q enters as `α/Δt (n_k − α Σ_{i≥1} (1−α)^{i−1} n_{k−i})`, so
//! `σ_v = σ_q/Δt · α √(2/(2 − α))` (f_c = 100 Hz, Δt = 1 ms: α ≈ 0.386, σ_v ≈ 0.43 σ_q/Δt;
//! σ_q = 1e-6 rad → ≈ 4.3e-4 rad/s). Both figures are checked by the unit
//! tests below (delay from a 2 Hz sine: best-fit lag within 0.2 ms of 2.1 ms; noise within 5 % of
//! the formula). The HIL mock reports exact positions (no encoder noise), so on the mock the
//! estimate's error is the delay alone.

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
    fn delay_is_half_a_step_plus_tau() {
        let (dt, fc, w, a) = (1e-3, 100.0, 2.0 * core::f64::consts::PI * 2.0, 0.1);
        let mut e = VelocityEstimator::new(fc);
        let est: Vec<(f64, f64)> = (0..3000u64)
            .map(|k| {
                let t = k as f64 * dt;
                let v = e.update(
                    RobotTime::from_nanos(k * 1_000_000),
                    &[a * libm::sin(w * t); 7],
                );
                (t, v[0])
            })
            .skip(500)
            .collect();
        let err = |lag: f64| -> f64 {
            est.iter()
                .map(|(t, v)| (v - a * w * libm::cos(w * (t - lag))).powi(2))
                .sum()
        };
        let best = (0..=50)
            .map(|i| i as f64 * 1e-4)
            .min_by(|x, y| err(*x).total_cmp(&err(*y)))
            .unwrap();
        let predicted = dt / 2.0 + 1.0 / (2.0 * core::f64::consts::PI * fc);
        assert!(
            (best - predicted).abs() <= 2e-4,
            "lag {best} s vs {predicted} s"
        );
    }

    #[test]
    fn noise_matches_the_formula() {
        let (dt, fc) = (1e-3, 100.0);
        let mut e = VelocityEstimator::new(fc);
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let amp = 1e-6 * 3f64.sqrt(); // uniform on ±amp: σ_q = 1e-6 rad
        let n = 200_000u64;
        let mut sum2 = 0.0;
        for k in 0..n {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let u = (x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0;
            let v = e.update(RobotTime::from_nanos(k * 1_000_000), &[amp * u; 7]);
            if k > 1000 {
                sum2 += v[0] * v[0];
            }
        }
        let sigma = (sum2 / (n - 1001) as f64).sqrt();
        let tau = 1.0 / (2.0 * core::f64::consts::PI * fc);
        let alpha = dt / (tau + dt);
        let predicted = 1e-6 / dt * alpha * (2.0 / (2.0 - alpha)).sqrt();
        assert!(
            (sigma / predicted - 1.0).abs() < 0.05,
            "σ_v {sigma} vs {predicted} rad/s"
        );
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
