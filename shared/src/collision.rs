//! Collision geometry of the cell: the robot as spheres on the frames of the iiwa 14's DH chain,
//! obstacles as half-spaces, axis-aligned boxes and capsules, with signed distances and their
//! gradients (with respect to a point, and with respect to the joint angles through the
//! position Jacobian of a sphere's centre).
//!
//! The planner linearises these distances in its solve and checks them densely before it
//! publishes a plan; the test rig measures the same distances on the simulated arm to report
//! contact. One model for both, so that "clear" means the same thing on either side.
//!
//! Conventions: metres, base frame (z up, table top at `z = 0` in the default cell). The DH chain
//! is the one of `docs/iiwa14-model.md` §2 (`a_i = 0`, `θ_i = q_i`): frame 0 is the base, frame
//! 2's z axis runs along the upper arm (shoulder → elbow, 0.42 m), frame 4's along the forearm
//! (elbow → wrist, 0.40 m), frame 6's from the wrist centre to the flange (0.126 m), frame 7 is
//! the flange (z out of the flange). A body on frame `i` moves with joints `1..=i`.
//!
//! A signed distance is positive outside, negative inside. Its gradient is the unit direction in
//! which it grows fastest (exact where the distance is differentiable; at the kinks — a point on
//! a capsule's axis, a box's medial planes — one valid subgradient). Nothing here panics or
//! allocates; a non-finite input gives a non-finite distance, which every comparison `d ≥ x`
//! treats as a failure.

use crate::model::{JointVector, DOF};
use core::f64::consts::FRAC_PI_2;
use nalgebra::{Matrix3, Vector3};

/// Most robot bodies in one model.
pub const MAX_BODIES: usize = 16;
/// Most obstacles in one cell.
pub const MAX_OBSTACLES: usize = 12;

/// DH twist angles α_i in rad (`docs/iiwa14-model.md` §2).
const DH_ALPHA: [f64; DOF] = [
    -FRAC_PI_2, FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2, 0.0,
];
/// DH offsets d_i in m: base → shoulder, upper arm, forearm, wrist → flange.
const DH_D: [f64; DOF] = [0.36, 0.0, 0.42, 0.0, 0.40, 0.0, 0.126];

/// Pose `(R, o)` of every DH frame in the base frame (frame 0 = base, frame 7 = flange), m.
pub type Frames = [(Matrix3<f64>, Vector3<f64>); DOF + 1];

/// The DH chain's frames at `q` (rad).
pub fn dh_frames(q: &JointVector) -> Frames {
    let mut out = [(Matrix3::identity(), Vector3::zeros()); DOF + 1];
    let mut r = Matrix3::identity();
    let mut p = Vector3::zeros();
    for (i, ((qi, alpha), d)) in q.iter().zip(DH_ALPHA.iter()).zip(DH_D.iter()).enumerate() {
        p += r.column(2) * *d;
        let (s, c) = libm::sincos(*qi);
        let (sa, ca) = libm::sincos(*alpha);
        r *= Matrix3::new(c, -s * ca, s * sa, s, c * ca, -c * sa, 0.0, sa, ca);
        if let Some(slot) = out.get_mut(i + 1) {
            *slot = (r, p);
        }
    }
    out
}

/// An obstacle's shape (base frame, m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// Everything below the plane `n·p = offset_m` (unit `normal` n pointing to the free side).
    Plane {
        /// Unit normal towards free space.
        normal: Vector3<f64>,
        /// Plane offset along the normal, m.
        offset_m: f64,
    },
    /// An axis-aligned solid box.
    Box {
        /// Centre, m.
        center_m: Vector3<f64>,
        /// Half-extents along x, y, z, m (positive).
        half_extent_m: Vector3<f64>,
    },
    /// A capsule: every point within `radius_m` of the segment `a_m`–`b_m`.
    Capsule {
        /// One end of the axis, m.
        a_m: Vector3<f64>,
        /// The other end, m.
        b_m: Vector3<f64>,
        /// Radius, m (≥ 0).
        radius_m: f64,
    },
}

impl Shape {
    /// Whether the shape is well formed: finite, a unit normal, positive half-extents, a
    /// non-negative radius.
    pub fn is_valid(&self) -> bool {
        let fin = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
        match self {
            Shape::Plane { normal, offset_m } => {
                fin(normal) && offset_m.is_finite() && (normal.norm() - 1.0).abs() < 1e-9
            }
            Shape::Box {
                center_m,
                half_extent_m,
            } => fin(center_m) && fin(half_extent_m) && half_extent_m.iter().all(|h| *h > 0.0),
            Shape::Capsule { a_m, b_m, radius_m } => {
                fin(a_m) && fin(b_m) && radius_m.is_finite() && *radius_m >= 0.0
            }
        }
    }

    /// Signed distance (m) of the point `p` from the shape and its gradient with respect to `p`
    /// (unit vector).
    pub fn distance(&self, p: &Vector3<f64>) -> (f64, Vector3<f64>) {
        match self {
            Shape::Plane { normal, offset_m } => (normal.dot(p) - offset_m, *normal),
            Shape::Box {
                center_m,
                half_extent_m,
            } => box_distance(&(p - center_m), half_extent_m),
            Shape::Capsule { a_m, b_m, radius_m } => {
                let ab = b_m - a_m;
                let len2 = ab.norm_squared();
                let t = if len2 > 0.0 {
                    ((p - a_m).dot(&ab) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let v = p - (a_m + ab * t);
                let n = v.norm();
                let grad = if n > 1e-12 {
                    v / n
                } else {
                    // On the axis: any direction across it is a subgradient.
                    any_perpendicular(&ab)
                };
                (n - radius_m, grad)
            }
        }
    }
}

/// A unit vector perpendicular to `v` (or x for a zero `v`).
fn any_perpendicular(v: &Vector3<f64>) -> Vector3<f64> {
    let c = v.cross(&Vector3::x());
    let c = if c.norm() > 1e-9 * v.norm() && c.norm() > 0.0 {
        c
    } else {
        v.cross(&Vector3::y())
    };
    let n = c.norm();
    if n > 0.0 {
        c / n
    } else {
        Vector3::x()
    }
}

/// Signed distance of `d` (relative to the centre) from the box of half-extents `h`.
fn box_distance(d: &Vector3<f64>, h: &Vector3<f64>) -> (f64, Vector3<f64>) {
    let q = d.abs() - h;
    let outside = q.map(|v| v.max(0.0));
    let n = outside.norm();
    if n > 0.0 {
        let g = outside.component_mul(&d.map(|v| if v < 0.0 { -1.0 } else { 1.0 })) / n;
        return (n, g);
    }
    // Inside: the nearest face.
    let (i, m) = q
        .iter()
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |(bi, bm), (i, v)| {
            if *v > bm {
                (i, *v)
            } else {
                (bi, bm)
            }
        });
    let mut g = Vector3::zeros();
    if let Some(slot) = g.get_mut(i) {
        *slot = if d.get(i).copied().unwrap_or(0.0) < 0.0 {
            -1.0
        } else {
            1.0
        };
    }
    (m, g)
}

/// An obstacle of the cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obstacle {
    /// Its shape.
    pub shape: Shape,
    /// Whether the tool bodies (fingers, held object) keep clear of it too. False for the table
    /// plane: the fingers and the held object reach the table at every grasp and place (the TCP
    /// height bound keeps them above it instead).
    pub tool: bool,
}

/// A robot collision body: a sphere fixed in one DH frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Body {
    /// DH frame (0 = base … 7 = flange) the sphere moves with.
    pub frame: usize,
    /// Centre in that frame, m.
    pub center_m: Vector3<f64>,
    /// Radius, m (≥ 0).
    pub radius_m: f64,
    /// Part of the tool (fingers, held object): exempt from obstacles with `tool = false`.
    pub tool: bool,
}

impl Body {
    /// Whether the body is well formed.
    pub fn is_valid(&self) -> bool {
        self.frame <= DOF
            && self.center_m.iter().all(|v| v.is_finite())
            && self.radius_m.is_finite()
            && self.radius_m >= 0.0
    }

    /// The sphere's centre in the base frame, m.
    pub fn center(&self, frames: &Frames) -> Vector3<f64> {
        let (r, o) = frames.get(self.frame).copied().unwrap_or(frames[0]);
        o + r * self.center_m
    }

    /// Whether this body and `obstacle` form a pair that must keep clear.
    pub fn checks(&self, obstacle: &Obstacle) -> bool {
        !self.tool || obstacle.tool
    }

    /// Signed distance (m) between the sphere and `obstacle` at the frames of `q`, and its
    /// gradient with respect to the joint angles (m/rad).
    pub fn distance(&self, frames: &Frames, obstacle: &Obstacle) -> (f64, JointVector) {
        let p = self.center(frames);
        let (d, n) = obstacle.shape.distance(&p);
        let mut grad = JointVector::zeros();
        // Revolute joint j turns about z_{j−1} through o_{j−1}: ∂p/∂q_j = z_{j−1} × (p − o_{j−1}),
        // for the joints before the body's frame.
        for (g, (r, o)) in grad.iter_mut().zip(frames.iter()).take(self.frame) {
            *g = n.dot(&r.column(2).cross(&(p - o)));
        }
        (d - self.radius_m, grad)
    }
}

/// The iiwa 14's links and a parallel gripper as spheres, for a TCP `tcp_m` (m, flange frame, on
/// the flange's z axis for the default gripper): upper arm and forearm three spheres each (the
/// elbow housing among them), the wrist, the media flange, the gripper housing; the fingers (two
/// spheres down to the TCP) are tool bodies. Radii are the link housings' half-widths with a
/// little margin (the iiwa 14's links are 0.13–0.16 m across). The base and the shoulder do not
/// move with respect to anything in the cell (joint 1 turns them about their own axis), so they
/// have no bodies.
pub fn iiwa14_bodies(tcp_m: &Vector3<f64>) -> [Option<Body>; MAX_BODIES] {
    let body = |frame: usize, z: f64, radius_m: f64| {
        Some(Body {
            frame,
            center_m: Vector3::new(0.0, 0.0, z),
            radius_m,
            tool: false,
        })
    };
    let mut out = [None; MAX_BODIES];
    let list = [
        body(2, 0.14, 0.08),
        body(2, 0.28, 0.08),
        body(4, 0.0, 0.08),
        body(4, 0.14, 0.075),
        body(4, 0.27, 0.07),
        body(6, 0.0, 0.07),
        body(7, 0.0, 0.06),
        Some(Body {
            frame: 7,
            center_m: tcp_m * 0.45,
            radius_m: 0.05,
            tool: false,
        }),
        Some(Body {
            frame: 7,
            center_m: tcp_m * 0.75,
            radius_m: 0.04,
            tool: true,
        }),
        Some(Body {
            frame: 7,
            center_m: *tcp_m,
            radius_m: 0.025,
            tool: true,
        }),
    ];
    for (dst, b) in out.iter_mut().zip(list) {
        *dst = b;
    }
    out
}

/// The smallest signed distance (m) over every body–obstacle pair that must keep clear, at `q`,
/// with the indices `(body, obstacle)` of that pair (`None` when there is no pair).
pub fn min_distance(
    q: &JointVector,
    bodies: &[Option<Body>],
    obstacles: &[Option<Obstacle>],
) -> (f64, Option<(usize, usize)>) {
    let frames = dh_frames(q);
    let mut best = (f64::INFINITY, None);
    for (i, b) in bodies.iter().enumerate() {
        let Some(b) = b else { continue };
        for (j, o) in obstacles.iter().enumerate() {
            let Some(o) = o else { continue };
            if !b.checks(o) {
                continue;
            }
            let (d, _) = b.distance(&frames, o);
            // NaN wins, so that a non-finite configuration never counts as clear.
            if d.is_nan() || d < best.0 {
                best = (d, Some((i, j)));
                if d.is_nan() {
                    return best;
                }
            }
        }
    }
    best
}
