//! Property tests of the analytic IK: reach, limits, singularities, nearest solution.
// The figures 3.141/3.142 are interval ends copied from srs-ik-check.txt (3 decimals), not π.
#![allow(clippy::approx_constant)]

use lbrgrasp_planner::ik::{self, Gc, IkError, Limits, PsiInterval};
use lbrgrasp_shared::model::JointVector;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use proptest::strategy::ValueTree;

fn pose_err(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    (a.to_homogeneous() - b.to_homogeneous()).abs().max()
}

fn q_strategy() -> impl Strategy<Value = JointVector> {
    let l = Limits::iiwa14();
    let ranges: Vec<_> = (0..7).map(|i| l.lower[i]..l.upper[i]).collect();
    ranges.prop_map(JointVector::from_iterator)
}

fn tcp() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 0.2),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3),
    )
}

/// Away from the singularities that make ψ (or its branch) ill-conditioned.
fn regular(q: &JointVector) -> bool {
    q[1].abs() > 0.05 && q[3].abs() > 0.05 && q[5].abs() > 0.05 && {
        let f = ik::dh_frames(q);
        let w = f[5].1;
        w.x.hypot(w.y) > 0.05
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]

    #[test]
    fn every_solution_reaches_the_pose_and_respects_limits(q in q_strategy(), psi in -3.14f64..3.14) {
        let pose = ik::fk(&q) * tcp();
        let limits = Limits::iiwa14();
        if let Ok(all) = ik::solve_all(&pose, &tcp(), psi) {
            for s in &all {
                prop_assert!(limits.contains(&s.q));
                prop_assert!(pose_err(&(ik::fk(&s.q) * tcp()), &pose) < 1e-10, "{:?}", s);
            }
        }
    }

    #[test]
    fn round_trip_q_gc_psi_q(q in q_strategy()) {
        prop_assume!(q[3].abs() > 1e-3);
        let (gc, psi) = ik::arm_angle(&q).unwrap();
        let back = ik::solve(&ik::fk(&q), &Isometry3::identity(), gc, psi).unwrap();
        prop_assert!((back - q).abs().max() < 1e-9, "{} vs {}", back, q);
    }
}

#[test]
fn nearest_recovers_q_for_99_percent() {
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let strat = q_strategy();
    let (mut total, mut ok) = (0, 0);
    while total < 1000 {
        let q = strat.new_tree(&mut runner).unwrap().current();
        if !regular(&q) {
            continue;
        }
        total += 1;
        let pose = ik::fk(&q) * tcp();
        if let Ok(sol) = ik::nearest(&pose, &tcp(), &q) {
            if (sol.q - q).abs().max() < 1e-8 {
                ok += 1;
            }
        }
    }
    println!("nearest recovered {ok}/{total}");
    assert!(ok * 100 >= total * 99, "{ok}/{total}");
}

#[test]
fn nearest_from_a_perturbed_seed_is_at_least_as_close_as_the_source() {
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let strat = q_strategy();
    for _ in 0..200 {
        let q = strat.new_tree(&mut runner).unwrap().current();
        if !regular(&q) {
            continue;
        }
        let seed = q + JointVector::repeat(0.05);
        let pose = ik::fk(&q);
        let sol = ik::nearest(&pose, &Isometry3::identity(), &seed).unwrap();
        assert!(pose_err(&ik::fk(&sol.q), &pose) < 1e-10);
        // q itself is a candidate; the search must not do worse (grid + refinement tolerance).
        assert!(
            (sol.q - seed).norm() <= (q - seed).norm() + 1e-6,
            "{} vs {}",
            sol.q,
            q
        );
    }
}

/// Brute-force feasibility scan with the given step (rad), as (lo, hi) runs.
fn brute(pose: &Isometry3<f64>, gc: Gc, step: f64) -> Vec<(f64, f64)> {
    let mut runs = Vec::new();
    let mut start: Option<f64> = None;
    let n = (2.0 * std::f64::consts::PI / step).floor() as usize;
    let mut last = -std::f64::consts::PI;
    for i in 0..=n {
        let psi = -std::f64::consts::PI + i as f64 * step;
        let feasible = ik::solve(pose, &Isometry3::identity(), gc, psi).is_ok();
        match (feasible, start) {
            (true, None) => start = Some(psi),
            (false, Some(s)) => {
                runs.push((s, last));
                start = None;
            }
            _ => {}
        }
        last = psi;
    }
    if let Some(s) = start {
        runs.push((s, last));
    }
    runs
}

/// Every analytic interval wider than 3·step matches a brute-force run to `step` at both ends, and
/// every brute-force run wider than 3·step matches an analytic interval (narrower pieces are below
/// the scan's resolution either way).
fn assert_matches_brute(pose: &Isometry3<f64>, step: f64) {
    let close = |a: &PsiInterval, (lo, hi): (f64, f64)| {
        (a.lo - lo).abs() <= 1.01 * step && (a.hi - hi).abs() <= 1.01 * step
    };
    for gc in Gc::ALL {
        let iv: Vec<PsiInterval> = ik::feasible_psi(pose, &Isometry3::identity(), gc)
            .unwrap()
            .into_iter()
            .collect();
        let bf = brute(pose, gc, step);
        for a in iv.iter().filter(|i| i.width() > 3.0 * step) {
            assert!(
                bf.iter().any(|r| close(a, *r)),
                "{gc:?}: {a:?} not in {bf:?}"
            );
        }
        for r in bf.iter().filter(|(lo, hi)| hi - lo > 3.0 * step) {
            assert!(
                iv.iter().any(|a| close(a, *r)),
                "{gc:?}: {r:?} not in {iv:?}"
            );
        }
        // Midpoints of every analytic interval are feasible.
        for a in &iv {
            assert!(ik::solve(pose, &Isometry3::identity(), gc, 0.5 * (a.lo + a.hi)).is_ok());
        }
    }
}

/// A branch and its expected intervals (rad).
type Case = ([i8; 3], &'static [(f64, f64)]);

#[test]
fn feasible_psi_matches_the_reference_figures() {
    // srs-ik-check.txt, pose of q_a, GC (−1, 1, 1) and (1, −1, 1); 3-decimal figures.
    let qa = JointVector::from([0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2]);
    let pose = ik::fk(&qa);
    let cases: [Case; 3] = [
        (
            [-1, 1, 1],
            &[(-3.142, -0.401), (-0.345, -0.217), (0.217, 3.141)],
        ),
        (
            [1, -1, 1],
            &[
                (-2.925, -0.851),
                (-0.103, 0.604),
                (1.88, 2.596),
                (2.733, 2.741),
                (2.796, 2.924),
            ],
        ),
        ([-1, -1, -1], &[(-3.142, -0.094), (0.219, 3.141)]),
    ];
    for (g, expect) in cases {
        let gc = Gc::new(g[0], g[1], g[2]).unwrap();
        let iv = ik::feasible_psi(&pose, &Isometry3::identity(), gc).unwrap();
        assert_eq!(iv.len(), expect.len(), "{g:?}: {iv:?}");
        for (a, (lo, hi)) in iv.iter().zip(expect) {
            assert!(
                (a.lo - lo).abs() < 2e-3 && (a.hi - hi).abs() < 2e-3,
                "{g:?}: {a:?} vs ({lo}, {hi})"
            );
        }
    }
    let qb = JointVector::from([1.0, 0.5, -0.5, -1.2, 0.3, -0.7, 1.5]);
    let iv = ik::feasible_psi(
        &ik::fk(&qb),
        &Isometry3::identity(),
        Gc::new(-1, -1, -1).unwrap(),
    )
    .unwrap();
    let expect = [
        (-3.142, -1.873),
        (-1.745, -0.091),
        (0.091, 0.519),
        (2.069, 3.141),
    ];
    assert_eq!(iv.len(), 4, "{iv:?}");
    for (a, (lo, hi)) in iv.iter().zip(expect) {
        assert!(
            (a.lo - lo).abs() < 2e-3 && (a.hi - hi).abs() < 2e-3,
            "{a:?} vs ({lo}, {hi})"
        );
    }
}

#[test]
fn feasible_psi_matches_a_brute_force_scan_on_all_branches() {
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let strat = q_strategy();
    let mut n = 0;
    while n < 15 {
        let q = strat.new_tree(&mut runner).unwrap().current();
        if !regular(&q) {
            continue;
        }
        n += 1;
        assert_matches_brute(&ik::fk(&q), 1e-3);
    }
}

#[test]
fn unreachable_and_non_finite_inputs_are_typed() {
    let far = Isometry3::translation(0.0, 0.9, 0.9);
    assert!(matches!(
        ik::nearest(&far, &Isometry3::identity(), &JointVector::zeros()),
        Err(IkError::Unreachable(_))
    ));
    assert_eq!(
        ik::nearest(
            &ik::fk(&JointVector::repeat(0.3)),
            &Isometry3::identity(),
            &JointVector::repeat(f64::NAN)
        ),
        Err(IkError::NonFinite)
    );
    let nan_pose = Isometry3::translation(f64::NAN, 0.0, 0.5);
    assert_eq!(
        ik::feasible_psi(&nan_pose, &Isometry3::identity(), Gc::ALL[0]),
        Err(IkError::NonFinite)
    );
    let _ = Vector3::<f64>::zeros();
}
