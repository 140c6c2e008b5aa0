//! Property tests of the dynamics identities: random q within the joint
//! limits, random q̇ up to 1.5× the velocity limits, random q̈ up to ±10 rad/s².

use lbrgrasp_shared::dynamics::{
    coriolis, coriolis_matrix, flange_pose, forward_dynamics, gravity, jacobian, mass_matrix, rnea,
};
use lbrgrasp_shared::{JointMatrix, JointVector, Model};
use nalgebra::Vector3;
use proptest::prelude::*;

fn unit() -> impl Strategy<Value = [f64; 7]> {
    proptest::array::uniform7(-1.0f64..1.0)
}

fn state() -> impl Strategy<Value = (JointVector, JointVector, JointVector)> {
    (unit(), unit(), unit()).prop_map(|(a, b, c)| {
        let m = Model::iiwa14();
        let q = JointVector::from_row_slice(&a).component_mul(&m.position_upper());
        let qd = JointVector::from_row_slice(&b).component_mul(&m.velocity_limits()) * 1.5;
        let qdd = JointVector::from_row_slice(&c) * 10.0;
        (q, qd, qdd)
    })
}

/// Max |x| over the entries.
fn max_abs<'a>(it: impl IntoIterator<Item = &'a f64>) -> f64 {
    it.into_iter().fold(0.0, |a, b| a.max(b.abs()))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    #[test]
    fn mass_matrix_is_symmetric_positive_definite((q, _, _) in state()) {
        let mm = mass_matrix(&Model::iiwa14(), &q);
        prop_assert!(max_abs((mm - mm.transpose()).iter()) < 1e-12);
        let eig = mm.symmetric_eigen().eigenvalues;
        prop_assert!(eig.min() > 1e-6, "eigenvalues {eig}");
        prop_assert!(mm.cholesky().is_some());
    }

    #[test]
    fn rnea_equals_m_qdd_plus_c_qd_plus_g((q, qd, qdd) in state()) {
        let m = Model::iiwa14();
        let tau = rnea(&m, &q, &qd, &qdd);
        let sum = mass_matrix(&m, &q) * qdd + coriolis(&m, &q, &qd) + gravity(&m, &q);
        prop_assert!(max_abs((tau - sum).iter()) < 1e-10, "{}", tau - sum);
        // The matrix form of the Coriolis term agrees with the vector.
        let cqd = coriolis_matrix(&m, &q, &qd) * qd;
        prop_assert!(max_abs((cqd - coriolis(&m, &q, &qd)).iter()) < 1e-10);
    }

    #[test]
    fn rnea_at_rest_is_gravity((q, _, _) in state()) {
        let m = Model::iiwa14();
        let z = JointVector::zeros();
        let d = rnea(&m, &q, &z, &z) - gravity(&m, &q);
        prop_assert!(max_abs(d.iter()) < 1e-10);
    }

    #[test]
    fn mdot_minus_2c_is_skew((q, qd, _) in state()) {
        let m = Model::iiwa14();
        // Ṁ along the motion by central differences: (M(q + h q̇) − M(q − h q̇)) / 2h.
        let h = 1e-6;
        let mdot: JointMatrix =
            (mass_matrix(&m, &(q + qd * h)) - mass_matrix(&m, &(q - qd * h))) / (2.0 * h);
        let n = mdot - coriolis_matrix(&m, &q, &qd) * 2.0;
        let quad = qd.dot(&(n * qd));
        prop_assert!(quad.abs() < 1e-6, "q̇ᵀ(Ṁ−2C)q̇ = {quad}");
        // Stronger: the whole matrix is skew (the Christoffel-consistent property).
        prop_assert!(max_abs((n + n.transpose()).iter()) < 1e-6, "{}", n + n.transpose());
    }

    #[test]
    fn jacobian_matches_finite_differences_of_fk((q, _, _) in state()) {
        let m = Model::iiwa14();
        let jac = jacobian(&m, &q);
        let h = 1e-6;
        for i in 0..7 {
            let mut e = JointVector::zeros();
            e[i] = h;
            let tp = flange_pose(&m, &(q + e));
            let tm = flange_pose(&m, &(q - e));
            let v = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
            let w: Vector3<f64> = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
            for r in 0..3 {
                prop_assert!((jac[(r, i)] - v[r]).abs() < 1e-7, "v col {i}");
                prop_assert!((jac[(r + 3, i)] - w[r]).abs() < 1e-7, "ω col {i}");
            }
        }
    }

    #[test]
    fn forward_dynamics_inverts_rnea((q, qd, qdd) in state()) {
        let m = Model::iiwa14();
        let tau = rnea(&m, &q, &qd, &qdd);
        let back = forward_dynamics(&m, &q, &qd, &tau);
        prop_assert!(max_abs((back - qdd).iter()) < 1e-7, "{}", back - qdd);
    }
}
