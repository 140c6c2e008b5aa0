use super::*;

fn qa() -> JointVector {
    JointVector::from([0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2])
}

#[test]
fn fk_golden_values() {
    let p0 = fk(&JointVector::zeros());
    assert!((p0.translation.vector - Vector3::new(0.0, 0.0, 1.306)).norm() < 1e-12);
    let t = fk(&qa());
    assert!((t.translation.vector - Vector3::new(-0.482971, -0.424034, 0.898208)).norm() < 2e-6);
    let r = t.rotation.to_rotation_matrix().into_inner();
    let expect = Matrix3::new(
        0.706401, -0.633155, -0.316404, 0.459029, 0.750064, -0.476126, 0.538785, 0.191097, 0.820483,
    );
    assert!((r - expect).abs().max() < 2e-6);
}

#[test]
fn virtual_arm_reaches_the_wrist_centre() {
    let q = qa();
    let (_, p_w) = dh_frames(&q)[5];
    let p_sw = p_w - Vector3::new(0.0, 0.0, D_BS);
    let (gc, _) = arm_angle(&q).unwrap();
    let n = p_sw.norm();
    let phi = ((D_SE * D_SE + n * n - D_EW * D_EW) / (2.0 * D_SE * n)).acos();
    let q2v = p_sw.x.hypot(p_sw.y).atan2(p_sw.z) + gc.s4() * phi;
    let qv = JointVector::from([p_sw.y.atan2(p_sw.x), q2v, 0.0, q[3], 0.0, 0.0, 0.0]);
    let (_, p_wv) = dh_frames(&qv)[5];
    assert!((p_wv - p_w).norm() < 1e-12, "{p_wv} vs {p_w}");
}

#[test]
fn qa_arm_angle_and_all_branches_match_reference() {
    let (gc, psi) = arm_angle(&qa()).unwrap();
    assert_eq!(gc.as_array(), [-1, 1, 1]);
    assert!((psi - (-2.7435659153184337)).abs() < 1e-12, "{psi}");
    let pose = fk(&qa());
    let coeffs = PoseCoeffs::new(&pose, &Limits::iiwa14()).unwrap();
    // srs-ik-check.txt: the eight branches at the same ψ (4 decimals).
    let expect: [([i8; 3], [f64; 7]); 8] = [
        ([1, 1, 1], [-2.8416, 0.5, -2.4416, 1.0, -0.4, 0.8, -0.2]),
        (
            [1, 1, -1],
            [-2.8416, 0.5, -2.4416, 1.0, 2.7416, -0.8, 2.9416],
        ),
        (
            [1, -1, 1],
            [-2.2681, 1.3791, -2.8215, -1.0, -2.3088, 0.3872, 1.8607],
        ),
        (
            [1, -1, -1],
            [-2.2681, 1.3791, -2.8215, -1.0, 0.8328, -0.3872, -1.2809],
        ),
        ([-1, 1, 1], [0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2]),
        ([-1, 1, -1], [0.3, -0.5, 0.7, 1.0, 2.7416, -0.8, 2.9416]),
        (
            [-1, -1, 1],
            [0.8735, -1.3791, 0.3201, -1.0, -2.3088, 0.3872, 1.8607],
        ),
        (
            [-1, -1, -1],
            [0.8735, -1.3791, 0.3201, -1.0, 0.8328, -0.3872, -1.2809],
        ),
    ];
    for (g, q) in expect {
        let gc = Gc::new(g[0], g[1], g[2]).unwrap();
        let sol = coeffs.joints(gc, psi).unwrap();
        let err = (sol - JointVector::from(q)).abs().max();
        assert!(err < 6e-5, "{g:?}: {sol} err {err}");
        let back = fk(&sol);
        assert!((back.to_homogeneous() - pose.to_homogeneous()).abs().max() < 1e-12);
        let (gc_b, psi_b) = arm_angle(&sol).unwrap();
        assert_eq!(gc_b, gc);
        assert!((psi_b - psi).abs() < 1e-10);
    }
}

#[test]
fn typed_errors() {
    let far = Isometry3::translation(2.0, 0.0, 0.5);
    assert_eq!(
        solve(&far, &Isometry3::identity(), Gc::ALL[0], 0.0),
        Err(IkError::Unreachable(Reach::TooFar))
    );
    assert_eq!(
        solve(
            &fk(&JointVector::zeros()),
            &Isometry3::identity(),
            Gc::ALL[0],
            0.0
        ),
        Err(IkError::Singular(Singularity::StretchedElbow))
    );
    let on_axis = fk(&JointVector::from([0.0, 0.0, 0.0, 1.0, 0.0, 0.5, 0.0]));
    // q2 = 0 and q3 = 0 with the elbow bent: the wrist centre is off axis, so this is fine...
    assert!(PoseCoeffs::new(&on_axis, &Limits::iiwa14()).is_ok());
    // ... but a wrist centre straight above the shoulder is not.
    let above = Isometry3::translation(0.0, 0.0, D_BS + 0.6 + D_WF);
    assert_eq!(
        solve(&above, &Isometry3::identity(), Gc::ALL[0], 0.0),
        Err(IkError::Singular(Singularity::WristOnA1Axis))
    );
    let close = Isometry3::translation(0.1, 0.0, D_BS + 0.1 + D_WF);
    assert_eq!(
        solve(&close, &Isometry3::identity(), Gc::ALL[0], 0.0),
        Err(IkError::Unreachable(Reach::ElbowLimit))
    );
    assert_eq!(
        solve(&fk(&qa()), &Isometry3::identity(), Gc::ALL[4], f64::NAN),
        Err(IkError::NonFinite)
    );
    assert_eq!(
        arm_angle(&JointVector::repeat(f64::INFINITY)),
        Err(IkError::NonFinite)
    );
}
