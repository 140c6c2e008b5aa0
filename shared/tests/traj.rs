//! Segment evaluation: exact at samples, continuous (q, q̇, q̈) across samples and splices, and
//! validation rejects what the controller must never apply.
use lbrgrasp_shared::traj::{
    Reference, Sample, Segment, SegmentError, SegmentLimits, SpliceTolerance, SEGMENT_CAPACITY,
};
use lbrgrasp_shared::DOF;
use proptest::prelude::*;

const H_NS: u64 = 100_000_000; // 0.1 s, the planner's step

/// A rest-to-rest segment: symmetric jerk pattern with zero integral (q̈ antisymmetric ⇒ ends
/// with q̇ = q̈ = 0), amplitude `a` rad/s³ scaled per joint.
fn rest_to_rest(id: u64, t0: u64, q0: [f64; DOF], a: f64) -> Segment {
    let pattern = [0.0, 1.0, -1.0, -1.0, 1.0, 0.0];
    let jerks: Vec<[f64; DOF]> = pattern
        .iter()
        .map(|p| core::array::from_fn(|j| p * a * (1.0 + 0.1 * j as f64)))
        .collect();
    let x0 = Sample {
        q: q0,
        ..Sample::default()
    };
    Segment::integrate(id, t0, H_NS, &x0, &jerks).unwrap()
}

/// `a` within 1 ns of `b`: at most 2 ns × |next derivative| plus relative rounding.
fn near(a: &[f64; DOF], b: &[f64; DOF], rate: &[f64; DOF]) -> bool {
    a.iter()
        .zip(b)
        .zip(rate)
        .all(|((x, y), d)| (x - y).abs() <= 2e-9 * (d.abs() + 1.0) + 1e-12 * (y.abs() + 1.0))
}

#[test]
fn rest_to_rest_segment_is_valid_and_holds_after_end() {
    let s = rest_to_rest(1, 1_000_000_000, [0.1; DOF], 2.0);
    s.validate(&SegmentLimits::iiwa14()).unwrap();
    let end = s.eval(s.end_ns() + 5);
    assert_eq!(end.qd, [0.0; DOF]);
    assert_eq!(end.q, s.samples[5].q);
    assert!(end.q[0] > 0.1, "it moved");
    assert_eq!(s.eval(0), s.samples[0]);
}

#[test]
fn hold_segment_is_valid() {
    let s = Segment::hold(3, 10, [0.2; DOF]);
    s.validate(&SegmentLimits::iiwa14()).unwrap();
    assert_eq!(s.eval(10_000_000_000).q, [0.2; DOF]);
}

#[test]
fn validation_rejections_have_codes() {
    let l = SegmentLimits::iiwa14();
    let good = rest_to_rest(7, 0, [0.0; DOF], 2.0);
    let mut s = good;
    s.samples[2].qd[3] = f64::NAN;
    assert_eq!(s.validate(&l), Err(SegmentError::NonFinite { sample: 2 }));
    assert_eq!(SegmentError::NonFinite { sample: 2 }.code(), 4);
    let far = rest_to_rest(7, 0, [3.1; DOF], 2.0);
    assert!(matches!(
        far.validate(&l),
        Err(SegmentError::PositionLimit {
            sample: 0,
            joint: 0
        })
    ));
    let fast = rest_to_rest(7, 0, [0.0; DOF], 60.0);
    assert!(matches!(
        fast.validate(&l),
        Err(SegmentError::VelocityLimit { .. } | SegmentError::AccelerationLimit { .. })
    ));
    let mut s = good;
    s.samples[3].q[1] += 1e-3;
    assert!(matches!(
        s.validate(&l),
        Err(SegmentError::Inconsistent { sample: 2 })
    ));
    let mut s = good;
    s.n = 4; // cut mid-motion: not at rest
    assert_eq!(s.validate(&l), Err(SegmentError::NotAtRest));
    let mut s = good;
    s.n = 33;
    assert_eq!(s.validate(&l), Err(SegmentError::BadCount));
    let mut s = good;
    s.id = 0;
    assert_eq!(s.validate(&l), Err(SegmentError::ZeroId));
    let mut s = good;
    s.h_ns = 0;
    assert_eq!(s.validate(&l), Err(SegmentError::BadStep));
    let mut s = good;
    s.h_ns = lbrgrasp_shared::traj::MAX_STEP_NS + 1;
    assert_eq!(s.validate(&l), Err(SegmentError::BadStep));
    assert_eq!(good.check_timing(7, 0), Err(SegmentError::OutOfOrder));
    assert_eq!(good.check_timing(6, 1), Err(SegmentError::Late));
    assert_eq!(good.check_timing(6, 0), Ok(()));
}

/// A segment whose interval evaluation overflows (huge jerk over a long step: jerk·τ³ → ∞,
/// ∞ − ∞ → NaN) is rejected, never accepted with NaN between its samples (found by the
/// `segment` fuzz target).
#[test]
fn overflowing_interval_is_rejected() {
    let l = SegmentLimits::iiwa14();
    for (h_ns, u) in [
        (lbrgrasp_shared::traj::MAX_STEP_NS, 5.5e303),
        (H_NS, f64::MAX),
        (H_NS, -f64::MAX),
    ] {
        let mut s = Segment::hold(9, 0, [0.0; DOF]);
        s.n = 3;
        s.h_ns = h_ns;
        s.samples[0].jerk[3] = u;
        s.samples[1].jerk[3] = -u;
        let r = s.validate(&l);
        assert!(
            matches!(
                r,
                Err(SegmentError::Inconsistent { .. }
                    | SegmentError::PositionLimit { .. }
                    | SegmentError::VelocityLimit { .. }
                    | SegmentError::AccelerationLimit { .. })
            ),
            "h {h_ns} u {u}: {r:?}"
        );
    }
}

#[test]
fn eval_never_panics_on_garbage() {
    let mut s = Segment::default();
    let _ = s.eval(5);
    s.n = 1000;
    s.h_ns = 0;
    let _ = s.eval(u64::MAX);
    s.h_ns = u64::MAX;
    s.t0_ns = u64::MAX - 1;
    let _ = s.eval(u64::MAX);
    let _ = s.validate(&SegmentLimits::iiwa14());
}

#[test]
fn builders_check_count() {
    assert_eq!(
        Segment::from_samples(1, 0, H_NS, &[Sample::default()]),
        Err(SegmentError::BadCount)
    );
    let many = vec![[0.0; DOF]; SEGMENT_CAPACITY + 1];
    assert_eq!(
        Segment::integrate(1, 0, H_NS, &Sample::default(), &many),
        Err(SegmentError::BadCount)
    );
    let two = [Sample::default(); 2];
    assert_eq!(Segment::from_samples(1, 0, H_NS, &two).unwrap().n, 2);
}

fn jerk_seq() -> impl Strategy<Value = Vec<[f64; DOF]>> {
    prop::collection::vec(prop::array::uniform7(-20.0f64..20.0), 2..=SEGMENT_CAPACITY)
}

fn state() -> impl Strategy<Value = Sample> {
    (
        prop::array::uniform7(-1.0f64..1.0),
        prop::array::uniform7(-0.5f64..0.5),
        prop::array::uniform7(-2.0f64..2.0),
    )
        .prop_map(|(q, qd, qdd)| Sample {
            q,
            qd,
            qdd,
            jerk: [0.0; DOF],
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// At every sample time the evaluation returns the stored sample bit for bit, and the model
    /// propagated from sample k reproduces sample k+1 (the discrete x_{k+1} = Φx_k + Γ1u_k + Γ2u_{k+1}).
    #[test]
    fn exact_at_samples(x0 in state(), jerks in jerk_seq(), h_ms in 1u64..200, t0 in 0u64..1_000_000_000) {
        let h = h_ms * 1_000_000;
        let s = Segment::integrate(9, t0, h, &x0, &jerks).unwrap();
        for k in 0..s.n as usize {
            let r = s.eval(t0 + k as u64 * h);
            prop_assert_eq!(r, s.samples[k]);
            if k + 1 == s.n as usize {
                break;
            }
            let p = s.propagate(k).unwrap();
            let b = &s.samples[k + 1];
            prop_assert_eq!(p.q, b.q);
            prop_assert_eq!(p.qd, b.qd);
            prop_assert_eq!(p.qdd, b.qdd);
        }
    }

    /// Continuity at every sample: the value 1 ns before and after sample k differs from sample k
    /// by at most (bound of the next derivative) × 1 ns, plus rounding.
    #[test]
    fn continuous_at_samples(x0 in state(), jerks in jerk_seq(), h_ms in 1u64..200) {
        let h = h_ms * 1_000_000;
        let t0 = 5_000_000_000;
        let s = Segment::integrate(9, t0, h, &x0, &jerks).unwrap();
        for k in 1..s.n as usize - 1 {
            let tk = t0 + k as u64 * h;
            let b = s.samples[k];
            for r in [s.eval(tk - 1), s.eval(tk + 1)] {
                prop_assert!(near(&r.q, &b.q, &b.qd));
                prop_assert!(near(&r.qd, &b.qd, &b.qdd));
                prop_assert!(near(&r.qdd, &b.qdd, &b.jerk));
            }
        }
    }

    /// The paper's hand-over: plan n+1 starts at x_{1|n}, u_{1|n}, t0 + h. It passes the splice
    /// check, and the reference is continuous across the swap; a perturbed successor is rejected.
    #[test]
    fn splice_continuous_and_disagreement_rejected(x0 in state(), j1 in prop::collection::vec(prop::array::uniform7(-20.0f64..20.0), 3..=SEGMENT_CAPACITY), j2 in jerk_seq(), dq in 1e-5f64..1e-2, joint in 0usize..DOF) {
        let t0 = 1_000_000_000;
        let a = Segment::integrate(1, t0, H_NS, &x0, &j1).unwrap();
        let mut jerks2 = j2.clone();
        jerks2[0] = a.samples[1].jerk;
        let b = Segment::integrate(2, t0 + H_NS, H_NS, &a.samples[1], &jerks2).unwrap();
        let at: Reference = a.eval(b.t0_ns);
        prop_assert!(b.check_splice(&at, &SpliceTolerance::default()).is_ok());
        let before = a.eval(b.t0_ns - 1);
        let after = b.eval(b.t0_ns + 1);
        let at_b = b.samples[0];
        for r in [before, after] {
            prop_assert!(near(&r.q, &at_b.q, &at_b.qd));
            prop_assert!(near(&r.qd, &at_b.qd, &at_b.qdd));
            prop_assert!(near(&r.qdd, &at_b.qdd, &at_b.jerk));
        }
        let mut bad = b;
        bad.samples[0].q[joint] += dq;
        prop_assert_eq!(bad.check_splice(&at, &SpliceTolerance::default()), Err(SegmentError::Discontinuous));
    }
}
