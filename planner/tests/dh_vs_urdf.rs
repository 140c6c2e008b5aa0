//! Cross-check of the IK's own DH kinematics (`planner::ik`, iiwa14-model.md §2) against the URDF
//! chain of `lbrgrasp_shared::dynamics` (iiwa14-model.md §1a).
//!
//! The two chains use different link frames in between (the URDF joint origins carry the
//! ±0.01 m, ±0.0105 m, ±0.0707 m y-offsets, which cancel pairwise because each pair sits on
//! either side of a joint turning about that same y axis), but the base (`lbr_link_0`) and the
//! flange (`lbr_link_ee`) frames coincide: no constant transform is needed at either end. Checked
//! here over random q within the limits, for the built-in model and for the repository's URDF file,
//! and for the table-constraint gradient (`ik::point_height_and_gradient`) against the z row of the
//! URDF geometric Jacobian.

use lbrgrasp_planner::ik;
use lbrgrasp_shared::dynamics::{flange_pose, jacobian};
use lbrgrasp_shared::model::{JointVector, Model, DOF};
use lbrgrasp_shared::urdf::{load_file, DEFAULT_BASE_LINK, DEFAULT_TIP_LINK};
use nalgebra::{Isometry3, Vector3};

/// Deterministic pseudo-random configurations uniformly inside the joint limits (rad).
fn random_q(m: &Model, seed: u64, n: usize) -> Vec<JointVector> {
    let (lo, hi) = (m.position_lower(), m.position_upper());
    let mut s = seed;
    let mut next = move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n)
        .map(|_| JointVector::from_iterator((0..DOF).map(|j| lo[j] + (hi[j] - lo[j]) * next())))
        .collect()
}

/// Largest entry of the difference of the homogeneous matrices (m for the translation, unitless
/// for the rotation).
fn pose_diff(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    (a.to_homogeneous() - b.to_homogeneous()).abs().max()
}

fn assert_dh_matches(m: &Model, label: &str) {
    let mut qs = random_q(m, 0x5eed_d4a5, 2000);
    // The configurations with documented golden values (iiwa14-model.md §2), and the limits.
    qs.push(JointVector::zeros());
    qs.push(JointVector::from([0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2]));
    qs.push(m.position_lower());
    qs.push(m.position_upper());
    let mut worst = 0.0f64;
    for q in &qs {
        let d = pose_diff(&ik::fk(q), &flange_pose(m, q));
        assert!(
            d < 1e-9,
            "{label}: DH vs URDF flange pose differ by {d} at q = {q}"
        );
        worst = worst.max(d);
    }
    println!(
        "{label}: DH vs URDF flange pose, worst over {} q: {worst:.2e}",
        qs.len()
    );
}

#[test]
fn dh_flange_pose_equals_the_built_in_urdf_model() {
    assert_dh_matches(&Model::iiwa14(), "Model::iiwa14");
}

#[test]
fn dh_flange_pose_equals_the_repository_urdf_file() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/iiwa14.urdf");
    let m = load_file(path, DEFAULT_BASE_LINK, DEFAULT_TIP_LINK).unwrap();
    assert_dh_matches(&m, "models/iiwa14.urdf");
}

#[test]
fn golden_flange_positions_from_the_model_notes() {
    // iiwa14-model.md §2: flange (0, 0, 1.306) m at q = 0; q_a → (−0.482971, −0.424034, 0.898208) m.
    let m = Model::iiwa14();
    let p0 = flange_pose(&m, &JointVector::zeros()).translation.vector;
    assert!((p0 - Vector3::new(0.0, 0.0, 1.306)).norm() < 1e-12, "{p0}");
    let qa = JointVector::from([0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2]);
    let pa = flange_pose(&m, &qa).translation.vector;
    assert!(
        (pa - Vector3::new(-0.482971, -0.424034, 0.898208)).norm() < 2e-6,
        "{pa}"
    );
}

#[test]
fn table_gradient_equals_the_urdf_jacobian_z_row() {
    // With a zero TCP offset the point is the flange origin, whose height gradient is the z row of
    // the geometric Jacobian (linear part); with an offset r (flange frame) it is the z row of
    // J_v − [R r]× J_ω.
    let m = Model::iiwa14();
    let offsets = [Vector3::zeros(), Vector3::new(0.02, -0.03, 0.2)];
    for q in random_q(&m, 42, 500) {
        let j = jacobian(&m, &q);
        let t = flange_pose(&m, &q);
        for r in &offsets {
            let (z, g) = ik::point_height_and_gradient(&q, r);
            let p = t * nalgebra::Point3::from(*r);
            assert!((z - p.z).abs() < 1e-9, "height {z} vs {}", p.z);
            let rw = t.rotation * r;
            for i in 0..DOF {
                let (v, w) = (
                    Vector3::new(j[(0, i)], j[(1, i)], j[(2, i)]),
                    Vector3::new(j[(3, i)], j[(4, i)], j[(5, i)]),
                );
                let dz = (v + w.cross(&rw)).z;
                assert!(
                    (g[i] - dz).abs() < 1e-9,
                    "joint {i}: gradient {} vs Jacobian {dz} at q = {q}",
                    g[i]
                );
            }
        }
    }
}
