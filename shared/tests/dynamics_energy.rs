//! A free, unactuated 2 s motion conserves total energy: ties [`forward_dynamics`] (used to
//! integrate) to [`mass_matrix`] and the potential (used to measure), i.e. forward and inverse
//! dynamics must describe the same mechanics.

use lbrgrasp_shared::dynamics::{forward_dynamics, kinetic_energy, potential_energy};
use lbrgrasp_shared::{JointVector, Model};

/// One classical Runge–Kutta 4 step of `(q, q̇)' = (q̇, FD(q, q̇, 0))` with step `dt` in s.
fn rk4(m: &Model, q: &mut JointVector, qd: &mut JointVector, dt: f64) {
    let z = JointVector::zeros();
    let f = |q: &JointVector, qd: &JointVector| forward_dynamics(m, q, qd, &z);
    let (k1q, k1v) = (*qd, f(q, qd));
    let (k2q, k2v) = {
        let (qq, vv) = (*q + k1q * (dt / 2.0), *qd + k1v * (dt / 2.0));
        (vv, f(&qq, &vv))
    };
    let (k3q, k3v) = {
        let (qq, vv) = (*q + k2q * (dt / 2.0), *qd + k2v * (dt / 2.0));
        (vv, f(&qq, &vv))
    };
    let (k4q, k4v) = {
        let (qq, vv) = (*q + k3q * dt, *qd + k3v * dt);
        (vv, f(&qq, &vv))
    };
    *q += (k1q + k2q * 2.0 + k3q * 2.0 + k4q) * (dt / 6.0);
    *qd += (k1v + k2v * 2.0 + k3v * 2.0 + k4v) * (dt / 6.0);
}

#[test]
fn free_motion_conserves_energy_for_2_s() {
    let m = Model::iiwa14();
    let mut q = JointVector::from_row_slice(&[0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2]);
    let mut qd = JointVector::from_row_slice(&[0.8, -0.6, 1.0, -0.8, 1.2, -1.0, 1.5]);
    let energy =
        |q: &JointVector, qd: &JointVector| kinetic_energy(&m, q, qd) + potential_energy(&m, q);
    let e0 = energy(&q, &qd);
    let (q0, dt) = (q, 1e-3);
    let (mut worst, mut ke_max): (f64, f64) = (0.0, 0.0);
    for _ in 0..2000 {
        rk4(&m, &mut q, &mut qd, dt);
        worst = worst.max((energy(&q, &qd) - e0).abs());
        ke_max = ke_max.max(kinetic_energy(&m, &q, &qd));
    }
    // The arm falls and swings through a large motion: the test is not trivially at rest.
    assert!((q - q0).norm() > 0.5, "moved only {}", (q - q0).norm());
    // Relative to the largest kinetic energy reached (the potential's zero is arbitrary, so |E0|
    // would be a softer scale): 2 s of free fall converts tens of J.
    let rel = worst / ke_max;
    println!("E0 = {e0} J, max KE = {ke_max} J, worst |ΔE| = {worst:e} J, relative {rel:e}");
    assert!(rel < 1e-6, "relative energy drift {rel:e}");
}
