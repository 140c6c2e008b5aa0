//! Computed-torque control law (seed, eqs. "computed torque"; DESIGN.md "Controller details"):
//! `u = q̈_d − K_v (q̇ − q̇_d) − K_d (q − q_d)`, `τ = M(q) u + C(q, q̇) q̇ (+ g(q))`.
//!
//! `M(q) u + C(q, q̇) q̇ (+ g)` is evaluated with one recursive Newton–Euler pass
//! (`shared::dynamics::rnea(q, q̇, u)`, the identity `RNEA(q, q̇, q̈) = M q̈ + C q̇ + g`) on a copy of
//! the model whose gravity is zero when the robot compensates gravity itself
//! (`gravity_compensated_by_robot = true`, the iiwa in FRI torque mode and the mock) — cheaper than
//! forming `M` and `C` and identical up to rounding (`tests` below compare both).
//! With `K_d = ω²`, `K_v = 2ζω` each joint's error obeys `ë + K_v ė + K_d e = 0`
//! (critically damped for ζ = 1).
//!
//! Feedback inertia: the feedback part of `u` (`u − q̈_d`) is additionally applied through a
//! diagonal inertia `I_fb` (kg·m², per joint): `τ += I_fb (u − q̈_d)`. The model's wrist is
//! light (A7 alone has 3·10⁻⁴ kg·m², so its stiffness at ω = 25 rad/s is 0.19 N·m/rad), and a
//! grasped tool the model does not know (a 1.3 kg drill 2 cm off the A7 axis: 5·10⁻⁴ kg·m² and
//! newtons of inertial force on that lever) would make that joint track by centimetres. `I_fb`
//! is a floor of stiffness and damping for such unmodelled loads; 0 gives the pure law. Keep
//! `K_v I_fb / I_link · dt` well below 2 (discrete stability of the damping at 1 kHz).

use crate::Joints;
use lbrgrasp_shared::dynamics::rnea;
use lbrgrasp_shared::traj::Reference;
use lbrgrasp_shared::{JointVector, Model};
use nalgebra::Vector3;

/// Per-joint feedback gains.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gains {
    /// Position gain `K_d` in 1/s².
    pub k_d: Joints,
    /// Velocity gain `K_v` in 1/s.
    pub k_v: Joints,
}

impl Gains {
    /// `K_d = ω²`, `K_v = 2ζω` from the natural frequency `omega` (rad/s) per joint and the
    /// damping ratio `zeta` (1 = critically damped).
    pub fn from_omega(omega: &Joints, zeta: f64) -> Self {
        let mut g = Self {
            k_d: [0.0; 7],
            k_v: [0.0; 7],
        };
        for ((kd, kv), w) in g.k_d.iter_mut().zip(g.k_v.iter_mut()).zip(omega.iter()) {
            *kd = w * w;
            *kv = 2.0 * zeta * w;
        }
        g
    }
}

/// The law with its model. Never allocates; one RNEA (≈ 1 µs).
#[derive(Clone, Copy, Debug)]
pub struct ComputedTorque {
    model: Model,
    gains: Gains,
    /// Feedback inertia `I_fb` in kg·m² per joint (see the module doc).
    feedback_inertia: Joints,
}

impl ComputedTorque {
    /// `model` with gravity; `add_gravity = false` drops `g(q)` (robot compensates gravity).
    pub fn new(model: &Model, gains: Gains, add_gravity: bool) -> Self {
        let mut model = *model;
        if !add_gravity {
            model.gravity = Vector3::zeros();
        }
        Self {
            model,
            gains,
            feedback_inertia: [0.0; 7],
        }
    }

    /// The same law with the feedback inertia `I_fb` (kg·m² per joint, see the module doc).
    pub fn with_feedback_inertia(mut self, inertia: Joints) -> Self {
        self.feedback_inertia = inertia;
        self
    }

    /// The commanded acceleration `u` in rad/s² for measured `q` (rad), estimated `qd` (rad/s)
    /// and the reference `r`.
    pub fn acceleration(&self, q: &Joints, qd: &Joints, r: &Reference) -> Joints {
        let mut u = [0.0; 7];
        let g = &self.gains;
        let rows = u.iter_mut().zip(q.iter().zip(qd.iter()));
        let refs = r.q.iter().zip(r.qd.iter()).zip(r.qdd.iter());
        let gains = g.k_d.iter().zip(g.k_v.iter());
        for (((ui, (qi, vi)), ((qdi, vdi), adi)), (kd, kv)) in rows.zip(refs).zip(gains) {
            *ui = adi - kv * (vi - vdi) - kd * (qi - qdi);
        }
        u
    }

    /// Joint torque τ in N·m.
    pub fn torque(&self, q: &Joints, qd: &Joints, r: &Reference) -> Joints {
        let u = self.acceleration(q, qd, r);
        let t = rnea(
            &self.model,
            &JointVector::from(*q),
            &JointVector::from(*qd),
            &JointVector::from(u),
        );
        let mut tau: Joints = t.into();
        let extra = self.feedback_inertia.iter().zip(u.iter().zip(r.qdd.iter()));
        for (ti, (i_fb, (ui, adi))) in tau.iter_mut().zip(extra) {
            *ti += i_fb * (ui - adi);
        }
        tau
    }

    /// The gains in use.
    pub fn gains(&self) -> &Gains {
        &self.gains
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lbrgrasp_shared::dynamics::{coriolis, gravity, mass_matrix};

    /// A pose, velocity and reference near it, away from any symmetry.
    fn state_and_reference() -> (Joints, Joints, Reference) {
        let q = [0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2];
        let qd = [0.1, -0.2, 0.3, -0.1, 0.2, 0.05, -0.3];
        let r = Reference {
            q: [0.31, -0.49, 0.69, 1.01, -0.41, 0.79, -0.19],
            qd: [0.0, 0.1, 0.0, 0.2, 0.0, 0.0, 0.1],
            qdd: [1.0, -1.0, 0.5, 0.0, 0.2, 0.1, -0.3],
            jerk: [0.0; 7],
        };
        (q, qd, r)
    }

    #[test]
    fn equals_m_u_plus_c_qd_plus_optional_g() {
        let m = Model::iiwa14();
        let gains = Gains::from_omega(&[20.0; 7], 1.0);
        let (q, qd, r) = state_and_reference();
        for add_g in [false, true] {
            let law = ComputedTorque::new(&m, gains, add_g);
            let u = JointVector::from(law.acceleration(&q, &qd, &r));
            let qv = JointVector::from(q);
            let vv = JointVector::from(qd);
            let mut want = mass_matrix(&m, &qv) * u + coriolis(&m, &qv, &vv);
            if add_g {
                want += gravity(&m, &qv);
            }
            let got = JointVector::from(law.torque(&q, &qd, &r));
            assert!((got - want).norm() < 1e-9, "{got} vs {want}");
        }
    }

    #[test]
    fn feedback_inertia_adds_only_feedback_torque() {
        let m = Model::iiwa14();
        let gains = Gains::from_omega(&[20.0; 7], 1.0);
        let base = ComputedTorque::new(&m, gains, false);
        let i_fb = [0.0, 0.0, 0.0, 0.0, 0.001, 0.002, 0.003];
        let law = base.with_feedback_inertia(i_fb);
        let (q, qd, r) = state_and_reference();
        let u = base.acceleration(&q, &qd, &r);
        let (t0, t1) = (base.torque(&q, &qd, &r), law.torque(&q, &qd, &r));
        for j in 0..7 {
            let want = t0[j] + i_fb[j] * (u[j] - r.qdd[j]);
            assert!(
                (t1[j] - want).abs() < 1e-12,
                "joint {j}: {} vs {want}",
                t1[j]
            );
        }
        // On the reference, nothing is added: the feed-forward stays the model's.
        let on = Reference { q, qd, ..r };
        assert_eq!(law.torque(&q, &qd, &on), base.torque(&q, &qd, &on));
    }

    #[test]
    fn zero_error_gives_feedforward_only() {
        let g = Gains::from_omega(&[10.0; 7], 1.0);
        assert_eq!(g.k_d[0], 100.0);
        assert_eq!(g.k_v[0], 20.0);
        let law = ComputedTorque::new(&Model::iiwa14(), g, false);
        let r = Reference {
            q: [0.2; 7],
            qd: [0.1; 7],
            qdd: [0.5; 7],
            jerk: [0.0; 7],
        };
        assert_eq!(law.acceleration(&r.q, &r.qd, &r), [0.5; 7]);
    }
}
