//! MP-TrajOpt limits in continuous time: every plan stays inside the controller's limits (and
//! the planner's own tightened ones) over every whole interval, by closed-form extrema of every
//! piece and by 1 kHz sampling; motions built to make the former sample-only formulation leave a
//! bound between samples show that it does, that the check before publishing refuses such a
//! plan, and that the Bernstein formulation keeps the same motion inside.

use lbrgrasp_planner::mpc::{CheckFailure, LimitFormulation, MpcError, Params, Planner};
use lbrgrasp_shared::model::{JointVector, DOF};
use lbrgrasp_shared::traj::{Segment, SegmentError, SegmentLimits};
use std::time::Instant;

mod rng_support;
use rng_support::Lcg;

fn q(v: [f64; 7]) -> JointVector {
    JointVector::from(v)
}

fn params(sigma: f64, limits: LimitFormulation) -> Params {
    let mut p = Params::iiwa14();
    p.sigma = sigma;
    p.limits = limits;
    // No wall-clock limits: a debug build on a loaded host must not change the results.
    p.solver.time_limit_s = f64::INFINITY;
    p.handoff_timeout_s = f64::INFINITY;
    p
}

/// The planner's own bounds (joint limits less the margin, scaled velocity, acceleration, jerk).
fn internal_limits(p: &Params) -> SegmentLimits {
    let mut l = p.segment_limits();
    for j in 0..DOF {
        l.q_min[j] += p.q_margin;
        l.q_max[j] -= p.q_margin;
        l.qd_max[j] *= p.limit_scale;
        l.qdd_max[j] *= p.limit_scale;
        l.jerk_max[j] *= p.limit_scale;
    }
    l
}

/// Largest excess of a segment over `l` (≤ 0: none), per quantity `[q, q̇, q̈, u]`.
type Excess = [f64; 4];

fn worse(a: Excess, b: Excess) -> Excess {
    [
        a[0].max(b[0]),
        a[1].max(b[1]),
        a[2].max(b[2]),
        a[3].max(b[3]),
    ]
}

/// The excess by the closed-form extrema of every piece.
fn exact_excess(s: &Segment, l: &SegmentLimits) -> Excess {
    let mut e = [f64::NEG_INFINITY; 4];
    for k in 0..s.n as usize - 1 {
        let x = s.interval_extrema(k).unwrap();
        for j in 0..DOF {
            e = worse(
                e,
                [
                    (x.q[j].max - l.q_max[j]).max(l.q_min[j] - x.q[j].min),
                    x.qd[j].max.max(-x.qd[j].min) - l.qd_max[j],
                    x.qdd[j].max.max(-x.qdd[j].min) - l.qdd_max[j],
                    x.jerk[j].max.max(-x.jerk[j].min) - l.jerk_max[j],
                ],
            );
        }
    }
    e
}

/// The excess on a 1 kHz grid.
fn sampled_excess(s: &Segment, l: &SegmentLimits) -> Excess {
    let mut e = [f64::NEG_INFINITY; 4];
    let mut t = s.t0_ns;
    while t <= s.end_ns() {
        let r = s.eval(t);
        for j in 0..DOF {
            e = worse(
                e,
                [
                    (r.q[j] - l.q_max[j]).max(l.q_min[j] - r.q[j]),
                    r.qd[j].abs() - l.qd_max[j],
                    r.qdd[j].abs() - l.qdd_max[j],
                    r.jerk[j].abs() - l.jerk_max[j],
                ],
            );
        }
        t += 1_000_000;
    }
    e
}

/// What a motion's steps produced.
#[derive(Default, Debug)]
struct Motion {
    /// Plans made (published or refused by the check).
    plans: usize,
    /// Refused by the check before publishing, with the reason.
    refused: Vec<CheckFailure>,
    /// Other failed steps.
    failed: usize,
    /// Their errors.
    errors: Vec<MpcError>,
    /// Worst excess over the controller's limits of any plan: closed form, 1 kHz.
    exact: Excess,
    sampled: Excess,
    /// The same over the planner's own bounds.
    exact_internal: Excess,
    sampled_internal: Excess,
    reached: bool,
}

/// Up to `steps` receding-horizon steps from rest at `from` through `wp` to `goal`; every plan
/// (also a refused one) is measured.
fn motion(
    p: Params,
    from: JointVector,
    wp: Option<JointVector>,
    goal: JointVector,
    steps: usize,
) -> Motion {
    let ctrl = p.segment_limits();
    let own = internal_limits(&p);
    let mut planner = Planner::new(p).unwrap();
    planner.reset(&from, 0).unwrap();
    planner.set_targets(wp.as_ref(), &goal).unwrap();
    let mut m = Motion {
        exact: [f64::NEG_INFINITY; 4],
        sampled: [f64::NEG_INFINITY; 4],
        exact_internal: [f64::NEG_INFINITY; 4],
        sampled_internal: [f64::NEG_INFINITY; 4],
        ..Motion::default()
    };
    for _ in 0..steps {
        let seg = match planner.step() {
            Ok(r) => {
                if r.at_goal {
                    m.reached = true;
                    break;
                }
                planner.plan().segment
            }
            Err(MpcError::Check(why)) => {
                m.refused.push(why);
                *planner.refused_plan().unwrap()
            }
            Err(e) => {
                m.failed += 1;
                m.errors.push(e);
                continue;
            }
        };
        m.plans += 1;
        m.exact = worse(m.exact, exact_excess(&seg, &ctrl));
        m.sampled = worse(m.sampled, sampled_excess(&seg, &ctrl));
        m.exact_internal = worse(m.exact_internal, exact_excess(&seg, &own));
        m.sampled_internal = worse(m.sampled_internal, sampled_excess(&seg, &own));
    }
    m
}

/// Solver residual allowed on the planner's own bounds (rad, rad/s, rad/s², rad/s³): the
/// solver meets a bound to its feasibility tolerance in its own scaling (~1e-6 rad/s on the
/// velocity), three orders of magnitude inside the headroom to the controller's limits.
const RESIDUAL: [f64; 4] = [1e-6, 1e-5, 1e-4, 1e-3];

fn within(e: Excess, tol: [f64; 4]) -> bool {
    e.iter().zip(tol).all(|(x, t)| *x <= t)
}

/// A motion through a waypoint next to joint A4's upper limit and back, at σ = 2000: the joint
/// arrives at speed and reverses at the waypoint, which the former formulation (position bounded
/// at the samples only) does between samples, beyond the bound.
fn reversal_case() -> (JointVector, JointVector, JointVector) {
    let p = Params::iiwa14();
    let from = q([0.0, 0.3, 0.0, -0.2, 0.0, 0.8, 0.0]);
    let mut wp = q([0.2, 0.5, 0.1, 0.0, 0.2, 0.9, 0.3]);
    wp[3] = p.q_upper[3] - p.q_margin - 1e-4;
    let goal = q([0.4, 0.6, 0.2, 0.2, 0.4, 1.0, 0.6]);
    (from, wp, goal)
}

/// A waypoint in the middle of a long motion of every joint: the slowest joint (A4, 75°/s) passes
/// it at the velocity bound.
fn speed_case() -> (JointVector, JointVector, JointVector) {
    let from = q([-1.0, 0.3, -1.0, -1.9, -1.0, 0.8, -1.5]);
    let wp = q([0.0, 0.5, 0.0, 0.0, 0.0, 0.9, 0.0]);
    let goal = q([1.0, 0.6, 1.0, 1.9, 1.0, 1.0, 1.5]);
    (from, wp, goal)
}

/// The former formulation with no headroom (`limit_scale = 1`, `q_margin = 0`): its bounds are
/// the controller's.
fn former_without_headroom(sigma: f64) -> Params {
    let mut p = params(sigma, LimitFormulation::Samples);
    p.limit_scale = 1.0;
    p.q_margin = 0.0;
    p
}

#[test]
fn former_formulation_leaves_its_bounds_between_samples_and_the_check_refuses_it() {
    let (from, wp, goal) = reversal_case();
    let old = motion(
        params(2000.0, LimitFormulation::Samples),
        from,
        Some(wp),
        goal,
        60,
    );
    println!("reversal, former formulation: {old:?}");
    assert!(
        old.exact_internal[0] > 0.0 && old.sampled_internal[0] > 0.0,
        "the former formulation must leave its position bound between samples: {old:?}"
    );
    let (from, wp, goal) = speed_case();
    let old = motion(
        params(2000.0, LimitFormulation::Samples),
        from,
        Some(wp),
        goal,
        80,
    );
    println!("speed, former formulation: {old:?}");
    assert!(
        old.exact_internal[1] > 0.0 && old.sampled_internal[1] > 0.0,
        "the former formulation must leave its velocity bound between samples: {old:?}"
    );
    // Without the headroom its bounds are the controller's: the check refuses those plans.
    for (name, (from, wp, goal)) in [("reversal", reversal_case()), ("speed", speed_case())] {
        let old = motion(former_without_headroom(2000.0), from, Some(wp), goal, 80);
        println!("{name}, former formulation without headroom: {old:?}");
        assert!(
            old.exact.iter().any(|x| *x > 0.0) && old.sampled.iter().any(|x| *x > 0.0),
            "{name}: {old:?}"
        );
        assert!(
            old.refused.iter().any(|r| matches!(
                r,
                CheckFailure::Limits(
                    SegmentError::PositionLimit { .. } | SegmentError::VelocityLimit { .. }
                )
            )),
            "{name}: refused before publishing: {:?}",
            old.refused
        );
    }
}

#[test]
fn bernstein_formulation_keeps_the_same_motions_inside() {
    for (name, (from, wp, goal)) in [("reversal", reversal_case()), ("speed", speed_case())] {
        let p = params(2000.0, LimitFormulation::Bernstein);
        let own = internal_limits(&p);
        let new = motion(p, from, Some(wp), goal, 80);
        println!("{name}, Bernstein formulation: {new:?}");
        assert!(
            new.reached && new.refused.is_empty() && new.failed == 0,
            "{name}: {new:?}"
        );
        assert!(within(new.exact_internal, RESIDUAL), "{name}: {new:?}");
        assert!(within(new.sampled_internal, RESIDUAL), "{name}: {new:?}");
        // The bounds are used, not avoided: position within 10 mrad, velocity within 2 %.
        match name {
            "reversal" => assert!(new.exact_internal[0] > -0.01, "{new:?}"),
            _ => assert!(new.exact_internal[1] > -0.02 * own.qd_max[3], "{new:?}"),
        }
    }
}

#[test]
fn jerk_bound_binds_on_near_time_optimal_plans() {
    // σ = 2000 plans use jerks of ~30 rad/s³ here; a 20 rad/s³ bound binds.
    let (from, wp, goal) = speed_case();
    let with_bound = |limits| {
        let mut p = params(2000.0, limits);
        p.jerk_max = JointVector::repeat(20.0);
        p
    };
    let old = motion(
        with_bound(LimitFormulation::Samples),
        from,
        Some(wp),
        goal,
        80,
    );
    println!("former formulation (no jerk bound): {old:?}");
    assert!(
        old.exact_internal[3] > 1.0 && old.sampled_internal[3] > 1.0,
        "{old:?}"
    );
    let new = motion(
        with_bound(LimitFormulation::Bernstein),
        from,
        Some(wp),
        goal,
        120,
    );
    println!("Bernstein formulation, 20 rad/s³: {new:?}");
    assert!(
        new.reached && new.refused.is_empty() && new.failed == 0,
        "{new:?}"
    );
    assert!(within(new.exact_internal, RESIDUAL), "{new:?}");
    assert!(within(new.sampled_internal, RESIDUAL), "{new:?}");
    assert!(
        new.exact_internal[3] > -1.0,
        "the jerk bound is used: {new:?}"
    );
}

/// A random configuration; each joint with probability 0.3 within 0.02 rad of a limit (less the
/// margin), to make the position bounds bind.
fn random_config(rng: &mut Lcg, p: &Params) -> JointVector {
    JointVector::from_iterator((0..DOF).map(|j| {
        let (lo, hi) = (p.q_lower[j] + p.q_margin, p.q_upper[j] - p.q_margin);
        if rng.next() < 0.3 {
            let d = 0.02 * rng.next();
            if rng.next() < 0.5 {
                lo + d
            } else {
                hi - d
            }
        } else {
            lo + 0.05 + (hi - lo - 0.1) * rng.next()
        }
    }))
}

/// `plans` plans of random motions (random starts, waypoints, goals, σ log-uniform in
/// [20, 2000], up to 30 steps each): none leaves a limit, by closed form and by 1 kHz sampling.
fn random_plans(plans: usize, seed: u64) {
    let started = Instant::now();
    let mut rng = Lcg(seed);
    let (mut made, mut motions, mut failed, mut reached) = (0, 0, 0, 0);
    let mut worst = [f64::NEG_INFINITY; 4];
    while made < plans {
        let sigma = 20.0 * 100f64.powf(rng.next());
        let p = params(sigma, LimitFormulation::Bernstein);
        let from = random_config(&mut rng, &p);
        let wp = (rng.next() < 0.5).then(|| random_config(&mut rng, &p));
        let goal = random_config(&mut rng, &p);
        let steps = 30.min(plans - made);
        let m = motion(p, from, wp, goal, steps);
        assert!(
            m.refused.is_empty(),
            "motion {motions} (σ {sigma:.0}): refused {:?}",
            m.refused
        );
        assert!(
            m.exact.iter().chain(&m.sampled).all(|x| *x <= 0.0),
            "motion {motions} (σ {sigma:.0}) leaves a controller limit: {m:?}"
        );
        assert!(
            within(m.exact_internal, RESIDUAL) && within(m.sampled_internal, RESIDUAL),
            "motion {motions} (σ {sigma:.0}) leaves the planner's bounds: {m:?}"
        );
        worst = worse(worst, m.exact_internal);
        made += m.plans;
        failed += m.failed;
        if m.failed > 0 {
            println!(
                "motion {motions} (σ {sigma:.0}, waypoint {}): {:?}",
                wp.is_some(),
                m.errors
            );
        }
        reached += usize::from(m.reached);
        motions += 1;
        if m.plans == 0 {
            // Every step failed: count them so a broken planner cannot loop here forever.
            made += m.failed.max(1);
        }
    }
    println!(
        "{made} plans of {motions} random motions ({reached} reached their goal within the steps, \
         {failed} failed solves, previous plan kept) in {:.1} s: 0 violations; worst margin to the planner's own bounds \
         [q, q̇, q̈, u] = {worst:?}",
        started.elapsed().as_secs_f64()
    );
    // A failed solve keeps the previous plan (it ends at rest) and is no limit violation; the
    // solver may fail now and then near the goal, when the shrinking horizon is short.
    assert!(
        failed * 1000 <= made,
        "{failed} failed steps in {made} plans"
    );
}

#[test]
fn random_plans_stay_inside_the_limits() {
    random_plans(300, 1);
}

/// The long run: `cargo test --release -p lbrgrasp-planner --test continuous_limits -- --ignored`.
#[test]
#[ignore = "10 000 plans: about a minute in release"]
fn ten_thousand_random_plans_stay_inside_the_limits() {
    random_plans(10_000, 2);
}
