use super::*;

#[test]
fn terminal_correction_restores_rest() {
    let mut u = vec![0.3, 1.0, -2.0, 0.5, 0.2, 0.0];
    correct_terminal(&mut u, [0.0, 0.1, -0.2], 0.1);
    let [_, v, a] = rollout_end([0.0, 0.1, -0.2], &u, 0.1);
    assert!(v.abs() < 1e-12 && a.abs() < 1e-12, "{v} {a}");
    assert_eq!(u[0], 0.3);
    assert_eq!(*u.last().unwrap(), 0.0);
}

#[test]
fn reachability_marks_crossings() {
    let mk = |x: f64| {
        let mut s = Sample::default();
        s.q = [x; DOF];
        s
    };
    let guess: Vec<Sample> = [0.0, 0.4, 0.8, 1.2, 1.2].into_iter().map(mk).collect();
    let t = JointVector::repeat(1.0);
    assert_eq!(first_reached(&guess, &t, 1e-3, 0), Some(3));
    assert_eq!(
        first_reached(&guess, &JointVector::repeat(2.0), 1e-3, 0),
        None
    );
    assert_eq!(
        first_reached(&guess, &JointVector::repeat(0.8), 1e-3, 0),
        Some(2)
    );
}

#[test]
fn params_are_validated() {
    let mut p = Params::iiwa14();
    p.h_s = f64::NAN;
    assert!(matches!(Planner::new(p), Err(MpcError::Params(_))));
    let mut p = Params::iiwa14();
    p.n_max = 40;
    assert!(matches!(Planner::new(p), Err(MpcError::Params(_))));
}
