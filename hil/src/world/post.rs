//! A post in the cell: a vertical capsule standing on the table between the pick area and the
//! place box, which the robot has to go round, and the rig's contact measurement against it.
//!
//! The robot's collision bodies are the planner's (`lbrgrasp_shared::collision::iiwa14_bodies`:
//! spheres on the DH frames, the fingers down to the TCP) at the measured joint angles; the
//! held object is its bounding box at its simulated pose. Any of them closer than 0 to the post
//! is contact. The same geometry as the planner's, on the simulated arm's measured motion (not
//! the plan), so the figure includes tracking error.

use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};

use lbrgrasp_shared::collision::{dh_frames, iiwa14_bodies, Shape};
use lbrgrasp_shared::model::JointVector;

use crate::world::config_check::{check_positive, invalid, ConfigError};
use crate::world::scene::ObjectSpec;

/// The post (`[scene.post]` in `config/scene.toml`, or `lbr-hil run --obstacle post`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PostConfig {
    /// Axis position on the table in m, base frame `[x, y]`.
    pub xy_m: [f64; 2],
    /// Height of the axis' top above the table top, m (the capsule's cap reaches `radius_m`
    /// higher).
    pub height_m: f64,
    /// Radius in m.
    pub radius_m: f64,
}

impl PostConfig {
    /// The default post: 0.35 m high, 25 mm radius, half-way between the workspace's centre and
    /// the place box's, 4 cm outside the workspace and 9 cm outside the box: on the way of a
    /// transport from the pick area to the box.
    pub const DEFAULT: PostConfig = PostConfig {
        xy_m: [0.40, -0.26],
        height_m: 0.35,
        radius_m: 0.025,
    };

    /// Checks the fields.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !self.xy_m.iter().all(|v| v.is_finite()) {
            return Err(invalid("scene.post.xy_m", "must be finite"));
        }
        check_positive("scene.post.height_m", self.height_m)?;
        check_positive("scene.post.radius_m", self.radius_m)
    }

    /// The capsule on a table top at `top_z_m` (base frame, m).
    pub fn shape(&self, top_z_m: f64) -> Shape {
        let [x, y] = self.xy_m;
        Shape::Capsule {
            a_m: Vector3::new(x, y, top_z_m),
            b_m: Vector3::new(x, y, top_z_m + self.height_m),
            radius_m: self.radius_m,
        }
    }
}

/// Signed distance (m) of the box `half_m` at `pose` from the capsule `a`–`b` of radius `r`:
/// the distance of the axis segment from the box (convex along the segment: a ternary search)
/// less the radius.
fn box_capsule_distance(
    pose: &Isometry3<f64>,
    half_m: &Vector3<f64>,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    r: f64,
) -> f64 {
    let local = Shape::Box {
        center_m: Vector3::zeros(),
        half_extent_m: *half_m,
    };
    let at = |t: f64| {
        let p = a + (b - a) * t;
        let p_local = pose.inverse_transform_point(&p.into()).coords;
        local.distance(&p_local).0
    };
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..60 {
        let m1 = lo + (hi - lo) / 3.0;
        let m2 = hi - (hi - lo) / 3.0;
        if at(m1) <= at(m2) {
            hi = m2;
        } else {
            lo = m1;
        }
    }
    at(0.5 * (lo + hi)).min(at(0.0)).min(at(1.0)) - r
}

/// The smallest signed distance (m) of the robot's bodies at `q` (rad), for the TCP
/// `flange_t_tcp`, and of a held object (`spec` at `pose`) from `post`.
pub fn post_clearance(
    post: &Shape,
    q: &[f64; 7],
    flange_t_tcp: &Isometry3<f64>,
    held: Option<(&ObjectSpec, &Isometry3<f64>)>,
) -> f64 {
    let frames = dh_frames(&JointVector::from(*q));
    let tcp = flange_t_tcp.translation.vector;
    let mut d = iiwa14_bodies(&tcp)
        .iter()
        .flatten()
        .map(|b| post.distance(&b.center(&frames)).0 - b.radius_m)
        .fold(f64::INFINITY, f64::min);
    if let (Some((spec, pose)), Shape::Capsule { a_m, b_m, radius_m }) = (held, post) {
        let half = Vector3::from(spec.size_m) * 0.5;
        d = d.min(box_capsule_distance(pose, &half, a_m, b_m, *radius_m));
    }
    d
}

/// Contact bookkeeping of one trial.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactWatch {
    /// The post.
    pub post: Shape,
    /// Separate contacts (entries into distance < 0).
    pub contacts: u32,
    /// Smallest distance seen, m.
    pub min_clearance_m: f64,
    /// Scene time in s of the smallest distance.
    pub min_at_s: f64,
    in_contact: bool,
}

impl ContactWatch {
    /// A watch on `post`.
    pub fn new(post: Shape) -> Self {
        Self {
            post,
            contacts: 0,
            min_clearance_m: f64::INFINITY,
            min_at_s: 0.0,
            in_contact: false,
        }
    }

    /// One observation at scene time `t_s`: the robot at `q`, the held object, if any.
    pub fn observe(
        &mut self,
        t_s: f64,
        q: &[f64; 7],
        flange_t_tcp: &Isometry3<f64>,
        held: Option<(&ObjectSpec, &Isometry3<f64>)>,
    ) {
        let d = post_clearance(&self.post, q, flange_t_tcp, held);
        // NaN counts as contact: an unknown distance is no clearance.
        let touching = d.is_nan() || d < 0.0;
        if touching && !self.in_contact {
            self.contacts += 1;
        }
        self.in_contact = touching;
        if d < self.min_clearance_m || d.is_nan() {
            self.min_clearance_m = d;
            self.min_at_s = t_s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::scene::{MotionKind, ObjectKind, Scene, SceneConfig};

    #[test]
    fn the_default_post_stands_between_the_workspace_and_the_place_box() {
        let cfg = SceneConfig::default();
        let p = PostConfig::DEFAULT;
        p.validate().unwrap();
        let [x, y] = p.xy_m;
        let w = &cfg.workspace;
        // Outside the workspace (objects never stand on it) and outside the box's walls.
        let out_x = (w.x_m[0] - x).max(x - w.x_m[1]);
        let out_y = (w.y_m[0] - y).max(y - w.y_m[1]);
        assert!(out_x.max(out_y) > p.radius_m, "post in the workspace");
        let [cx, cy, _] = cfg.place.center_m;
        let [hx, hy] = cfg.place.half_extent_m;
        let gap = ((x - cx).abs() - hx).max((y - cy).abs() - hy);
        assert!(gap > p.radius_m, "post in the place box");
        // Between the workspace centre and the box centre (within 0.1 m of the straight line).
        let (ax, ay) = (0.5 * (w.x_m[0] + w.x_m[1]), 0.5 * (w.y_m[0] + w.y_m[1]));
        let (dx, dy) = (cx - ax, cy - ay);
        let t = ((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy);
        let off = ((x - ax) * dy - (y - ay) * dx).abs() / dx.hypot(dy);
        assert!((0.2..0.8).contains(&t) && off < 0.1, "t {t}, off {off}");
        // The orange drill of seed 1 (the rig trial's object) is far enough for the planner's
        // held-object sphere (0.14 m) plus clearance to reach it.
        let s = Scene::single(&cfg, ObjectKind::OrangeDrill, MotionKind::Static, None, 1);
        let o = s.object_pose(0, 0.0).unwrap().translation.vector;
        assert!((o.x - x).hypot(o.y - y) > 0.25, "{o:?}");
    }

    #[test]
    fn contact_is_counted_on_the_robot_and_the_held_object() {
        let tcp = Isometry3::translation(0.0, 0.0, 0.15);
        let q = [0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0];
        let frames = dh_frames(&JointVector::from(q));
        let f = frames[7].1;
        // A post through the flange: contact; one 0.5 m away: none.
        let through = PostConfig {
            xy_m: [f.x, f.y],
            height_m: 1.0,
            radius_m: 0.02,
        };
        let mut w = ContactWatch::new(through.shape(0.0));
        w.observe(0.0, &q, &tcp, None);
        w.observe(0.1, &q, &tcp, None);
        assert_eq!(w.contacts, 1);
        assert!(w.min_clearance_m < 0.0);
        let far = PostConfig {
            xy_m: [f.x, f.y + 0.5],
            ..through
        };
        let mut w = ContactWatch::new(far.shape(0.0));
        w.observe(0.0, &q, &tcp, None);
        assert_eq!(w.contacts, 0);
        assert!(w.min_clearance_m > 0.2);
        // A held object reaching the far post: contact through the object alone.
        let spec = ObjectKind::Hammer.spec();
        let pose = Isometry3::translation(f.x, f.y + 0.5 - 0.015 - 0.5 * spec.size_m[1], 0.1);
        w.observe(0.2, &q, &tcp, Some((spec, &pose)));
        assert_eq!(w.contacts, 1);
        assert!(
            (w.min_clearance_m + 0.005).abs() < 1e-6,
            "{}",
            w.min_clearance_m
        );
    }

    #[test]
    fn box_to_capsule_distance_matches_sampling() {
        let pose = Isometry3::new(Vector3::new(0.3, -0.1, 0.2), Vector3::new(0.1, 0.2, 0.7));
        let half = Vector3::new(0.1, 0.04, 0.03);
        let (a, b) = (Vector3::new(0.5, -0.3, 0.0), Vector3::new(0.45, 0.1, 0.5));
        let d = box_capsule_distance(&pose, &half, &a, &b, 0.02);
        let local = Shape::Box {
            center_m: Vector3::zeros(),
            half_extent_m: half,
        };
        let sampled = (0..=10_000)
            .map(|i| {
                let p = a + (b - a) * (f64::from(i) / 10_000.0);
                local
                    .distance(&pose.inverse_transform_point(&p.into()).coords)
                    .0
            })
            .fold(f64::INFINITY, f64::min)
            - 0.02;
        assert!((d - sampled).abs() < 1e-6, "{d} vs {sampled}");
    }
}
