//! MP-TrajOpt collision avoidance: motions from random starts to random goals with an obstacle
//! (a rod or a block, at a body's mid-way position a few cm beside its path) placed on the way keep every robot body at least the clearance
//! (less the check margin the planner's check before publishing allows) from every obstacle,
//! checked densely (every h/32) on the exact, nonlinear geometry of every published plan; the same
//! motions without the collision term run into the obstacle; signed distances and their joint
//! gradients agree with numeric differences.

use lbrgrasp_planner::mpc::{
    iiwa14_bodies, Body, CheckFailure, Collision, MpcError, Obstacle, Params, Planner, Shape,
    Table, MAX_OBSTACLES,
};
use lbrgrasp_shared::collision::{dh_frames, min_distance};
use lbrgrasp_shared::model::{JointVector, DOF};
use lbrgrasp_shared::traj::Segment;
use nalgebra::Vector3;
use std::time::Instant;

mod rng_support;
use rng_support::Lcg;

/// TCP in the flange frame, m (the planner's default).
fn tcp() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, 0.15)
}

/// Dense check points per interval (the planner's own check uses 8).
const DENSE: u64 = 32;

/// Between the planner's check points (every h/8) the distance can dip below both neighbours by
/// a second-order term: `|d̈| (h/16)² / 2` is below 0.3 mm for `|d̈|` ≤ 15 m/s² (a body at 1 m/s
/// passing 0.07 m from a post's axis). The dense check allows 1 mm.
const DENSE_TOL_M: f64 = 1e-3;

fn params(collision: Option<Collision>) -> Params {
    let mut p = Params::iiwa14();
    p.q_margin = 0.05;
    p.table = Some(Table {
        z_min: 0.003,
        tcp_offset: tcp(),
        activation_margin: 0.02,
        slack_weight: 1e4,
        check_margin: 2e-3,
    });
    p.collision = collision;
    // No wall-clock limits: a debug build on a loaded host must not change the results.
    p.solver.time_limit_s = f64::INFINITY;
    p.handoff_timeout_s = f64::INFINITY;
    p
}

fn table_plane() -> Obstacle {
    Obstacle {
        shape: Shape::Plane {
            normal: Vector3::z(),
            offset_m: 0.0,
        },
        tool: false,
    }
}

/// A configuration of the arm above the table, the TCP pointing roughly down, A1 near `a1`.
fn above_table(rng: &mut Lcg, a1: f64) -> JointVector {
    JointVector::from([
        a1 + rng.range(-0.3, 0.3),
        rng.range(0.2, 0.9),
        rng.range(-0.4, 0.4),
        rng.range(-1.9, -0.9),
        rng.range(-0.4, 0.4),
        rng.range(0.5, 1.3),
        rng.range(-0.5, 0.5),
    ])
}

/// One random case: start, goal and an obstacle near the wrist's, the flange's or the gripper's
/// position half-way between them in joint space.
struct Case {
    from: JointVector,
    goal: JointVector,
    obstacle: Obstacle,
}

fn random_case(rng: &mut Lcg, clear: &Collision) -> Case {
    loop {
        let a1 = rng.range(0.5, 1.0);
        let from = above_table(rng, -a1);
        let goal = above_table(rng, a1);
        let mid = (from + goal) * 0.5;
        let frames = dh_frames(&mid);
        // Beside the path, not dead centre: a few cm across the wrist's way from start to goal
        // (a head-on obstacle is a saddle no local method leaves reliably).
        let way = dh_frames(&goal)[6].1 - dh_frames(&from)[6].1;
        let across = Vector3::new(-way.y, way.x, 0.0)
            .try_normalize(1e-9)
            .unwrap_or(Vector3::x());
        let side = if rng.next() < 0.5 { -1.0 } else { 1.0 };
        let shift = across * side * rng.range(0.03, 0.08);
        // A body's mid-way position (the wrist, the flange or the gripper housing), shifted.
        let (r, o) = frames[if rng.next() < 0.5 { 6 } else { 7 }];
        let p = o + r * (tcp() * rng.range(0.0, 0.5)) + shift;
        let obstacle = if rng.next() < 0.5 {
            // A stub 4-10 cm long in a random direction.
            let dir = Vector3::new(
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            )
            .try_normalize(1e-6)
            .unwrap_or(Vector3::z());
            let half = dir * rng.range(0.02, 0.05);
            Obstacle {
                shape: Shape::Capsule {
                    a_m: p - half,
                    b_m: p + half,
                    radius_m: rng.range(0.02, 0.03),
                },
                tool: true,
            }
        } else {
            // A block 5-8 cm across.
            Obstacle {
                shape: Shape::Box {
                    center_m: p,
                    half_extent_m: Vector3::new(
                        rng.range(0.025, 0.04),
                        rng.range(0.025, 0.04),
                        rng.range(0.025, 0.04),
                    ),
                },
                tool: true,
            }
        };
        let obstacles = [Some(table_plane()), Some(obstacle)];
        let ok = |q: &JointVector| {
            let (d, _) = min_distance(q, &clear.bodies, &obstacles);
            let tcp_z = (frames_tcp(q)).z;
            d > clear.clearance_m + clear.solve_margin_m + 0.02 && tcp_z > 0.05
        };
        if ok(&from) && ok(&goal) {
            return Case {
                from,
                goal,
                obstacle,
            };
        }
    }
}

fn frames_tcp(q: &JointVector) -> Vector3<f64> {
    let (r, o) = dh_frames(q)[7];
    o + r * tcp()
}

/// The smallest exact distance over every body–obstacle pair along a plan, every h/`DENSE`.
fn dense_min(seg: &Segment, bodies: &[Option<Body>], obstacles: &[Option<Obstacle>]) -> f64 {
    let points = u64::from(seg.n - 1) * DENSE;
    (0..=points)
        .map(|i| {
            let q = JointVector::from(seg.eval(seg.t0_ns + seg.h_ns * i / DENSE).q);
            min_distance(&q, bodies, obstacles).0
        })
        .fold(f64::INFINITY, f64::min)
}

/// What one motion did.
#[derive(Debug, Default)]
struct Run {
    /// Smallest dense distance over every published plan.
    min_m: f64,
    reached: bool,
    steps: usize,
    coupled: usize,
    refused: usize,
    failed: usize,
    /// Solve times of the coupled steps, s.
    coupled_s: Vec<f64>,
}

/// Runs a planner from `from` to `goal` for at most `steps` steps and measures every published
/// plan against `bodies`/`obstacles` (the collision model, whether or not the planner has it).
fn run(
    p: Params,
    from: JointVector,
    goal: JointVector,
    steps: usize,
    bodies: &[Option<Body>],
    obstacles: &[Option<Obstacle>],
) -> Run {
    let mut planner = Planner::new(p).unwrap();
    planner.reset(&from, 0).unwrap();
    planner.set_targets(None, &goal).unwrap();
    let mut r = Run {
        min_m: f64::INFINITY,
        ..Run::default()
    };
    for _ in 0..steps {
        r.steps += 1;
        match planner.step() {
            Ok(rep) => {
                r.min_m = r
                    .min_m
                    .min(dense_min(&planner.plan().segment, bodies, obstacles));
                if rep.coupled {
                    r.coupled += 1;
                    r.coupled_s.push(rep.solve_time_s);
                }
                if rep.at_goal {
                    r.reached = true;
                    break;
                }
            }
            Err(MpcError::Check(CheckFailure::Collision { .. })) => r.refused += 1,
            Err(e) => {
                r.failed += 1;
                println!("step error: {e}");
            }
        }
    }
    r
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// `cases` random motions: with the collision term every published plan keeps the clearance
/// (less the check margin and the dense tolerance) from every obstacle; without it most of the
/// same motions come closer than the clearance, and some run into the obstacle.
fn random_motions(cases: usize, seed: u64) {
    let started = Instant::now();
    let mut rng = Lcg(seed);
    let template = Collision::iiwa14(&tcp(), &[table_plane()]);
    let floor = template.clearance_m - template.check_margin_m - DENSE_TOL_M;
    let (mut reached, mut base_short, mut base_contact, mut refused) = (0, 0, 0, 0);
    let mut worst = f64::INFINITY;
    let mut times = Vec::new();
    for i in 0..cases {
        let case = random_case(&mut rng, &template);
        let c = Collision::iiwa14(&tcp(), &[table_plane(), case.obstacle]);
        let on = run(
            params(Some(c)),
            case.from,
            case.goal,
            80,
            &c.bodies,
            &c.obstacles,
        );
        let off = run(
            params(None),
            case.from,
            case.goal,
            80,
            &c.bodies,
            &c.obstacles,
        );
        println!(
            "case {i}: with the term min {:.4} m (reached {}, {} steps, {} coupled, {} refused, \
             {} failed), without {:.4} m",
            on.min_m, on.reached, on.steps, on.coupled, on.refused, on.failed, off.min_m
        );
        assert!(
            on.min_m >= floor,
            "case {i}: a published plan comes {:.4} m from an obstacle (floor {floor:.4} m); \
             {:?} -> {:?}, {:?}",
            on.min_m,
            case.from,
            case.goal,
            case.obstacle
        );
        worst = worst.min(on.min_m);
        reached += usize::from(on.reached);
        refused += on.refused;
        base_short += usize::from(off.min_m < template.clearance_m);
        base_contact += usize::from(off.min_m < 0.0);
        times.extend(on.coupled_s);
    }
    let n_coupled = times.len();
    let med = median(&mut times);
    println!(
        "{cases} motions in {:.1} s: with the term worst distance {worst:.4} m (floor {floor:.4}), \
         {reached} reached the goal, {refused} plans refused by the check; without it {base_short} \
         came inside the clearance, {base_contact} into the obstacle; coupled steps {n_coupled}, \
         median solve {:.1} ms (this build)",
        started.elapsed().as_secs_f64(),
        med * 1e3
    );
    // The obstacle is on the way: without the term most motions come too close.
    assert!(
        base_short * 2 >= cases,
        "only {base_short} of {cases} motions come close without the term: the test is weak"
    );
    assert!(
        base_contact >= 1,
        "no motion runs into the obstacle without the term"
    );
    // Going round the obstacle is a local method's work (an obstacle that spans the way, a bar
    // across it, can hold the arm in front of it for good, with every plan clear): most of these
    // motions get there (64 of the long run's 100).
    assert!(
        reached * 5 >= cases * 3,
        "only {reached} of {cases} motions reached the goal"
    );
}

#[test]
fn random_motions_keep_clear_of_an_obstacle_on_the_way() {
    random_motions(3, 1);
}

/// The long run: `cargo test --release -p lbrgrasp-planner --test collision -- --ignored`.
#[test]
#[ignore = "100 motions: a few minutes in release"]
fn hundred_random_motions_keep_clear_of_an_obstacle_on_the_way() {
    random_motions(100, 2);
}

/// Numeric gradient of one pair's distance against the analytic one.
fn gradient_error(q: &JointVector, body: &Body, obstacle: &Obstacle) -> (f64, f64) {
    let (d, g) = body.distance(&dh_frames(q), obstacle);
    let eps = 1e-6;
    let mut worst: f64 = 0.0;
    for j in 0..DOF {
        let mut qp = *q;
        let mut qm = *q;
        qp[j] += eps;
        qm[j] -= eps;
        let dp = body.distance(&dh_frames(&qp), obstacle).0;
        let dm = body.distance(&dh_frames(&qm), obstacle).0;
        worst = worst.max(((dp - dm) / (2.0 * eps) - g[j]).abs());
    }
    (d, worst)
}

#[test]
fn signed_distance_gradients_match_numeric_differences() {
    let mut rng = Lcg(7);
    let obstacles = [
        table_plane(),
        Obstacle {
            shape: Shape::Box {
                center_m: Vector3::new(0.5, -0.2, 0.1),
                half_extent_m: Vector3::new(0.1, 0.05, 0.1),
            },
            tool: true,
        },
        Obstacle {
            shape: Shape::Capsule {
                a_m: Vector3::new(0.45, 0.25, 0.0),
                b_m: Vector3::new(0.45, 0.25, 0.4),
                radius_m: 0.03,
            },
            tool: true,
        },
        Obstacle {
            shape: Shape::Plane {
                normal: Vector3::new(0.6, 0.0, 0.8),
                offset_m: 0.3,
            },
            tool: true,
        },
    ];
    let bodies = iiwa14_bodies(&tcp());
    let mut checked = 0;
    for _ in 0..200 {
        let q = JointVector::from_iterator((0..DOF).map(|_| rng.range(-2.0, 2.0)));
        for b in bodies.iter().flatten() {
            for o in &obstacles {
                let (d, err) = gradient_error(&q, b, o);
                // Away from the kinks (a box's medial planes, a capsule's axis) the distance is
                // smooth; right at them a numeric difference straddles two pieces.
                let p = b.center(&dh_frames(&q));
                let near_kink = match o.shape {
                    Shape::Capsule { a_m, .. } => {
                        (p.xy() - a_m.xy()).norm() < 1e-3 || (p.z - 0.4).abs() < 1e-3
                    }
                    Shape::Box {
                        center_m,
                        half_extent_m,
                    } => {
                        let e = (p - center_m).abs() - half_extent_m;
                        let inside = e.max() < 0.0;
                        (p - center_m).abs().min() < 1e-3
                            || (inside && {
                                let mut s = [e.x, e.y, e.z];
                                s.sort_by(|a, b| b.total_cmp(a));
                                s[0] - s[1] < 1e-3
                            })
                            || e.iter().any(|v| v.abs() < 1e-3)
                    }
                    Shape::Plane { .. } => false,
                };
                if near_kink {
                    continue;
                }
                assert!(d.is_finite());
                assert!(
                    err < 1e-6,
                    "gradient error {err} for {b:?} vs {o:?} at {q:?}"
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 5000, "{checked} pairs checked");
}

#[test]
fn signed_distances_of_simple_shapes() {
    let boxed = Shape::Box {
        center_m: Vector3::new(1.0, 0.0, 0.0),
        half_extent_m: Vector3::new(0.1, 0.2, 0.3),
    };
    // Outside a face, an edge; inside.
    let (d, g) = boxed.distance(&Vector3::new(1.3, 0.0, 0.0));
    assert!((d - 0.2).abs() < 1e-12 && (g - Vector3::x()).norm() < 1e-12);
    let (d, _) = boxed.distance(&Vector3::new(1.4, 0.6, 0.0));
    assert!((d - 0.5).abs() < 1e-12);
    let (d, g) = boxed.distance(&Vector3::new(1.0, 0.15, 0.0));
    assert!((d + 0.05).abs() < 1e-12 && (g - Vector3::y()).norm() < 1e-12);
    let capsule = Shape::Capsule {
        a_m: Vector3::zeros(),
        b_m: Vector3::new(0.0, 0.0, 1.0),
        radius_m: 0.1,
    };
    let (d, _) = capsule.distance(&Vector3::new(0.3, 0.0, 0.5));
    assert!((d - 0.2).abs() < 1e-12);
    let (d, g) = capsule.distance(&Vector3::new(0.0, 0.0, 1.5));
    assert!((d - 0.4).abs() < 1e-12 && (g - Vector3::z()).norm() < 1e-12);
    // On the axis: finite, a unit direction across it.
    let (d, g) = capsule.distance(&Vector3::new(0.0, 0.0, 0.5));
    assert!((d + 0.1).abs() < 1e-12 && (g.norm() - 1.0).abs() < 1e-12 && g.z.abs() < 1e-12);
    // Non-finite input: a non-finite distance, never "clear".
    let (d, _) = capsule.distance(&Vector3::new(f64::NAN, 0.0, 0.0));
    assert!(d.is_nan());
    let q = JointVector::repeat(f64::NAN);
    let (d, _) = min_distance(
        &q,
        &iiwa14_bodies(&tcp()),
        &[Some(Obstacle {
            shape: capsule,
            tool: true,
        })],
    );
    assert!(d.is_nan());
}

#[test]
fn shared_dh_frames_equal_the_planners() {
    let mut rng = Lcg(3);
    for _ in 0..100 {
        let q = JointVector::from_iterator((0..DOF).map(|_| rng.range(-3.0, 3.0)));
        let a = dh_frames(&q);
        let b = lbrgrasp_planner::ik::dh_frames(&q);
        for (x, y) in a.iter().zip(b.iter()) {
            assert!((x.0 - y.0).norm() < 1e-12 && (x.1 - y.1).norm() < 1e-12);
        }
    }
}

#[test]
fn invalid_collision_parameters_are_refused() {
    let mut c = Collision::iiwa14(&tcp(), &[table_plane()]);
    c.obstacles[1] = Some(Obstacle {
        shape: Shape::Capsule {
            a_m: Vector3::zeros(),
            b_m: Vector3::z(),
            radius_m: -0.1,
        },
        tool: true,
    });
    assert!(matches!(
        Planner::new(params(Some(c))),
        Err(MpcError::Params(_))
    ));
    let mut c = Collision::iiwa14(&tcp(), &[table_plane()]);
    c.rows_per_sample = 0;
    assert!(matches!(
        Planner::new(params(Some(c))),
        Err(MpcError::Params(_))
    ));
    let mut c = Collision::iiwa14(&tcp(), &[table_plane()]);
    c.clearance_m = f64::NAN;
    assert!(matches!(
        Planner::new(params(Some(c))),
        Err(MpcError::Params(_))
    ));
    assert_eq!(MAX_OBSTACLES, c.obstacles.len());
}
