//! The simulated world in front of the robot: a table, a place box, optionally a post (module
//! [`post`](crate::world::post)), the seed's ten objects and how the target object moves.
//!
//! Follows the seed paper's experiment (`seed/…tex`, §V "Experimental results": ten novel objects,
//! prompt `"Please grasp the [object]"`, five trials each, moving objects, top-down grasp through a
//! pre-grasp waypoint 0.05 m above the object) and DESIGN.md "hil". The seed gives no object
//! dimensions or masses; the figures in [`CATALOGUE`] are estimates for ordinary objects of those
//! names and are documented as such.
//!
//! # Frames and conventions
//! * All positions are in metres in the **robot base frame**: x forward, y left, z up. The robot
//!   base is mounted on the table top, so the table surface is at `z = table.top_z_m` (default
//!   0.0 m).
//! * An object frame sits at the centre of the object's bounding box, z up, x along the object's
//!   long side. A resting object has `z = top_z_m + size_z / 2` and only a yaw about z.
//! * The TCP frame (gripper tool centre point, between the finger pads) has z pointing out of the
//!   gripper along the approach direction and the jaws closing along its y axis. A top-down grasp
//!   frame therefore has z pointing down (`Rx(π)` after the object's yaw), see
//!   [`GraspSpec::grasp_pose`]. A parallel gripper is symmetric under a half turn about its
//!   approach axis, so yaw errors are compared modulo π ([`symmetric_yaw_error`]).
//! * Time is scene time in seconds from the start of the trial (`t_s`), the same clock for the
//!   scene, the gripper and the vision stand-in.
//!
//! # Example
//! ```
//! use lbrgrasp_hil::world::gripper::{Gripper, GripperCommand, GripperEventKind};
//! use lbrgrasp_hil::world::scene::{MotionKind, ObjectKind, Scene};
//! use lbrgrasp_hil::world::SceneFileConfig;
//!
//! let cfg = SceneFileConfig::default();
//! let mut scene = Scene::single(&cfg.scene, ObjectKind::Hammer, MotionKind::Static, None, 7);
//! let mut gripper = Gripper::new(cfg.gripper);
//! let tcp = scene.grasp_pose(0, 0.0).expect("object 0 exists");
//! gripper.command(GripperCommand::Close { force_n: 60.0 });
//! let mut grasped = false;
//! for k in 0..=500 {
//!     // 1 ms steps with the TCP held at the grasp frame.
//!     if let Some(e) = gripper.step(k as f64 * 1e-3, &tcp, &mut scene) {
//!         grasped = matches!(e.kind, GripperEventKind::Grasped { .. });
//!     }
//! }
//! assert!(grasped);
//! assert_eq!(gripper.payload(&scene).map(|p| p.mass_kg), Some(0.60));
//! ```
//!
//! # Guarantees
//! * Every motion is a pure function of `(config, kind, speed, seed)`: the same inputs give the
//!   same `pose_at(t)` bit for bit, whatever order `t` is queried in.
//! * Every object's grasp point stays inside the configured workspace rectangle for all
//!   `t ≥ 0` (the object centre keeps the grasp offset's horizontal length from the edges, so
//!   this holds for every yaw).
//! * `velocity_at(t)` is the time derivative of `pose_at(t)` (exact where the motion is smooth,
//!   the forward difference of the sampled path for the random walk).

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::world::config_check::{
    check_non_negative, check_positive, check_range, invalid, ConfigError,
};
pub use crate::world::post::PostConfig;

/// The table the objects rest on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableConfig {
    /// Height of the table surface in m (base frame z). The robot base sits on the table top.
    pub top_z_m: f64,
    /// Extent of the table top along base x in m, `[min, max]`.
    pub x_m: [f64; 2],
    /// Extent of the table top along base y in m, `[min, max]`.
    pub y_m: [f64; 2],
}

/// The rectangle on the table in which the objects' grasp points stay: reachable for a top-down
/// grasp by the iiwa 14 in front of it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkspaceConfig {
    /// Grasp-point range along base x in m, `[min, max]`.
    pub x_m: [f64; 2],
    /// Grasp-point range along base y in m, `[min, max]`.
    pub y_m: [f64; 2],
}

/// The place box: an open box standing on the table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlaceConfig {
    /// Centre of the box floor in m, base frame `[x, y, z]`.
    pub center_m: [f64; 3],
    /// Inner half-extent of the box in m, `[x, y]`.
    pub half_extent_m: [f64; 2],
    /// Height of the box walls in m above its floor.
    pub wall_height_m: f64,
    /// Largest horizontal distance in m of the released object's centre from `center_m` that
    /// still counts as placed (also bounded by the box's inner extent).
    pub tolerance_m: f64,
    /// Largest height in m of the released object's underside above the box floor that still
    /// counts as placed (a higher drop may bounce out).
    pub max_drop_height_m: f64,
}

/// Parameters of the object motions ([`MotionKind`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionConfig {
    /// Speed range in m/s from which a trial's speed is drawn (seeded, uniform) for the linear
    /// conveyor, the circular motion and the mean speed of the hand-held random walk. Default
    /// 0.05–0.10 m/s.
    pub speed_mps: [f64; 2],
    /// Radius in m of the circular motion.
    pub circular_radius_m: f64,
    /// Time constant in s of the random walk's velocity (Ornstein–Uhlenbeck correlation time).
    pub random_walk_tau_s: f64,
    /// Mean rate in 1/s of sudden hand jerks during the random walk (Poisson).
    pub random_walk_jerk_rate_hz: f64,
    /// Velocity change in m/s of one hand jerk (random direction in the table plane).
    pub random_walk_jerk_mps: f64,
    /// RMS yaw rate in rad/s of the random walk.
    pub random_walk_yaw_rate_rad_s: f64,
    /// Time in s after the start of the trial at which the "moved once" object is moved (chosen
    /// to fall in the approach phase).
    pub moved_once_at_s: f64,
    /// Distance in m the "moved once" object is moved (direction drawn from the seed).
    pub moved_once_distance_m: f64,
    /// Duration in s of that move (minimum-jerk profile).
    pub moved_once_duration_s: f64,
    /// Yaw change in rad of that move (sign drawn from the seed).
    pub moved_once_yaw_rad: f64,
}

/// Table, workspace, place box and motion parameters (`[scene]` in `config/scene.toml`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    /// The table.
    pub table: TableConfig,
    /// Where objects appear and move.
    pub workspace: WorkspaceConfig,
    /// The place box.
    pub place: PlaceConfig,
    /// Object motions.
    pub motion: MotionConfig,
    /// A post standing on the table (`[scene.post]`; none by default, `lbr-hil run --obstacle
    /// post` adds [`PostConfig::DEFAULT`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub post: Option<PostConfig>,
}

impl Default for SceneConfig {
    fn default() -> Self {
        Self {
            table: TableConfig {
                top_z_m: 0.0,
                x_m: [-0.3, 1.0],
                y_m: [-0.8, 0.8],
            },
            workspace: WorkspaceConfig {
                x_m: [0.44, 0.66],
                y_m: [-0.30, 0.30],
            },
            place: PlaceConfig {
                center_m: [0.30, -0.55, 0.0],
                half_extent_m: [0.20, 0.20],
                wall_height_m: 0.08,
                tolerance_m: 0.08,
                max_drop_height_m: 0.12,
            },
            motion: MotionConfig {
                speed_mps: [0.05, 0.10],
                circular_radius_m: 0.10,
                random_walk_tau_s: 1.0,
                random_walk_jerk_rate_hz: 0.3,
                random_walk_jerk_mps: 0.10,
                random_walk_yaw_rate_rad_s: 0.2,
                moved_once_at_s: 2.0,
                moved_once_distance_m: 0.10,
                moved_once_duration_s: 0.8,
                moved_once_yaw_rad: 0.4,
            },
            post: None,
        }
    }
}

impl SceneConfig {
    /// Checks every field's physical range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let t = &self.table;
        if !t.top_z_m.is_finite() {
            return Err(invalid("scene.table.top_z_m", "must be finite"));
        }
        check_range("scene.table.x_m", t.x_m)?;
        check_range("scene.table.y_m", t.y_m)?;
        let w = &self.workspace;
        check_range("scene.workspace.x_m", w.x_m)?;
        check_range("scene.workspace.y_m", w.y_m)?;
        if w.x_m[0] < t.x_m[0] || w.x_m[1] > t.x_m[1] || w.y_m[0] < t.y_m[0] || w.y_m[1] > t.y_m[1]
        {
            return Err(invalid("scene.workspace", "must lie on the table"));
        }
        let p = &self.place;
        if !p.center_m.iter().all(|v| v.is_finite()) {
            return Err(invalid("scene.place.center_m", "must be finite"));
        }
        check_positive("scene.place.half_extent_m[0]", p.half_extent_m[0])?;
        check_positive("scene.place.half_extent_m[1]", p.half_extent_m[1])?;
        check_non_negative("scene.place.wall_height_m", p.wall_height_m)?;
        check_positive("scene.place.tolerance_m", p.tolerance_m)?;
        check_positive("scene.place.max_drop_height_m", p.max_drop_height_m)?;
        let m = &self.motion;
        check_range("scene.motion.speed_mps", m.speed_mps)?;
        check_non_negative("scene.motion.speed_mps[0]", m.speed_mps[0])?;
        check_positive("scene.motion.circular_radius_m", m.circular_radius_m)?;
        let half_w = 0.5 * (w.x_m[1] - w.x_m[0]).min(w.y_m[1] - w.y_m[0]);
        if m.circular_radius_m >= half_w {
            return Err(invalid(
                "scene.motion.circular_radius_m",
                format!("must be smaller than half the workspace width ({half_w} m)"),
            ));
        }
        check_positive("scene.motion.random_walk_tau_s", m.random_walk_tau_s)?;
        check_non_negative(
            "scene.motion.random_walk_jerk_rate_hz",
            m.random_walk_jerk_rate_hz,
        )?;
        check_non_negative("scene.motion.random_walk_jerk_mps", m.random_walk_jerk_mps)?;
        check_non_negative(
            "scene.motion.random_walk_yaw_rate_rad_s",
            m.random_walk_yaw_rate_rad_s,
        )?;
        check_non_negative("scene.motion.moved_once_at_s", m.moved_once_at_s)?;
        check_non_negative(
            "scene.motion.moved_once_distance_m",
            m.moved_once_distance_m,
        )?;
        check_positive(
            "scene.motion.moved_once_duration_s",
            m.moved_once_duration_s,
        )?;
        if !m.moved_once_yaw_rad.is_finite() {
            return Err(invalid("scene.motion.moved_once_yaw_rad", "must be finite"));
        }
        if let Some(post) = &self.post {
            post.validate()?;
        }
        Ok(())
    }
}

/// The seed's ten objects (§V, Fig. "Set of ten objects").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectKind {
    /// Cordless drill, orange, lying on its side.
    OrangeDrill,
    /// Blue toy building block (the seed's OptiTrack accuracy test object).
    BlueBlock,
    /// Orange toy building block.
    OrangeBlock,
    /// Green toy building block.
    GreenBlock,
    /// Combination pliers.
    Plier,
    /// Scissors.
    Scissors,
    /// Screwdriver.
    Screwdriver,
    /// Claw hammer.
    Hammer,
    /// A black hand tool (utility knife sized).
    BlackTool,
    /// A small digital scale.
    Scale,
}

/// A top-down grasp relative to the object frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspSpec {
    /// Grasp point (TCP target) in m, in the object frame.
    pub offset_m: [f64; 3],
    /// Yaw in rad of the jaw closing axis (TCP y) relative to the object's y axis.
    pub yaw_rad: f64,
    /// Object width in m between the jaws at the grasp.
    pub width_m: f64,
    /// Half-length in m of the graspable part along the object's x axis around the grasp point
    /// (a handle): an offset this long across the jaws still grasps it. 0 for compact objects.
    pub handle_half_length_m: f64,
}

impl GraspSpec {
    /// The grasp frame (target TCP pose) in the base frame for an object at `object`: the grasp
    /// point, approach axis (TCP z) pointing down, jaws closing along the object's y axis rotated
    /// by `yaw_rad`.
    pub fn grasp_pose(&self, object: &Isometry3<f64>) -> Isometry3<f64> {
        let [x, y, z] = self.offset_m;
        let local = Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw_rad)
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI),
        );
        object * local
    }
}

/// Fixed properties of one object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectSpec {
    /// Which object.
    pub kind: ObjectKind,
    /// The phrase the seed's prompt uses (`"Please grasp the <phrase>"`).
    pub phrase: &'static str,
    /// Bounding box in m `[x, y, z]` in the object frame (z is the height when resting).
    pub size_m: [f64; 3],
    /// Mass in kg.
    pub mass_kg: f64,
    /// The top-down grasp.
    pub grasp: GraspSpec,
}

impl ObjectSpec {
    /// Half the diagonal of the footprint in m: the margin kept to the workspace edge.
    pub fn footprint_radius_m(&self) -> f64 {
        0.5 * self.size_m[0].hypot(self.size_m[1])
    }
}

#[allow(clippy::too_many_arguments)] // one row of the catalogue table below
const fn spec(
    kind: ObjectKind,
    phrase: &'static str,
    size_m: [f64; 3],
    mass_kg: f64,
    offset_m: [f64; 3],
    width_m: f64,
    handle_half_length_m: f64,
) -> ObjectSpec {
    ObjectSpec {
        kind,
        phrase,
        size_m,
        mass_kg,
        grasp: GraspSpec {
            offset_m,
            yaw_rad: 0.0,
            width_m,
            handle_half_length_m,
        },
    }
}

use ObjectKind as K;

/// The ten objects. Sizes and masses are estimates for ordinary objects of those names (the
/// seed gives none); each grasp point sits at the part a person would pinch top-down (the
/// drill's and hammer's handles, the pliers' and scissors' pivots, 5–10 mm below the top), and
/// every grasp width fits the 0.085 m stroke of the default gripper with room to spare. Every
/// horizontal grasp offset lies at least 15 mm inside its handle, so a grasp aimed at the object
/// origin (at the grasp height) still closes on the handle; the across-jaw allowance is
/// `gripper.across_jaw_tolerance_m` plus the handle half-length.
///
/// Columns: kind, phrase, size `[x, y, z]` m, mass kg, grasp offset m, grasp width m, handle
/// half-length m.
#[rustfmt::skip] // a table reads better one object per row
pub const CATALOGUE: [ObjectSpec; 10] = [
    spec(K::OrangeDrill, "orange drill", [0.22, 0.08, 0.07], 1.30, [-0.02, 0.0, 0.025], 0.045, 0.04),
    spec(K::BlueBlock, "blue block", [0.064, 0.032, 0.029], 0.025, [0.0, 0.0, 0.0045], 0.032, 0.016),
    spec(K::OrangeBlock, "orange block", [0.032, 0.032, 0.029], 0.013, [0.0, 0.0, 0.0045], 0.032, 0.0),
    spec(K::GreenBlock, "green block", [0.048, 0.048, 0.029], 0.035, [0.0, 0.0, 0.0045], 0.048, 0.0),
    spec(K::Plier, "plier", [0.20, 0.06, 0.02], 0.25, [0.0, 0.0, 0.0], 0.018, 0.03),
    spec(K::Scissors, "scissors", [0.21, 0.08, 0.012], 0.09, [0.01, 0.0, 0.0], 0.012, 0.02),
    spec(K::Screwdriver, "screwdriver", [0.20, 0.03, 0.03], 0.08, [-0.03, 0.0, 0.005], 0.026, 0.04),
    spec(K::Hammer, "hammer", [0.30, 0.11, 0.03], 0.60, [-0.03, 0.0, 0.005], 0.028, 0.06),
    spec(K::BlackTool, "black tool", [0.16, 0.05, 0.025], 0.20, [0.0, 0.0, 0.0025], 0.025, 0.04),
    spec(K::Scale, "scale", [0.10, 0.05, 0.02], 0.12, [0.0, 0.0, 0.0], 0.05, 0.0),
];

impl ObjectKind {
    /// All ten, in the seed's order.
    pub const ALL: [ObjectKind; 10] = [
        ObjectKind::OrangeDrill,
        ObjectKind::BlueBlock,
        ObjectKind::OrangeBlock,
        ObjectKind::GreenBlock,
        ObjectKind::Plier,
        ObjectKind::Scissors,
        ObjectKind::Screwdriver,
        ObjectKind::Hammer,
        ObjectKind::BlackTool,
        ObjectKind::Scale,
    ];

    /// The object's fixed properties.
    pub fn spec(self) -> &'static ObjectSpec {
        // The catalogue holds every kind once; the fallback is never taken (checked by a test).
        CATALOGUE
            .iter()
            .find(|s| s.kind == self)
            .unwrap_or(&CATALOGUE[0])
    }

    /// The prompt phrase, e.g. "orange drill".
    pub fn phrase(self) -> &'static str {
        self.spec().phrase
    }

    /// Looks a phrase up (case-insensitive, surrounding whitespace and a leading "the " ignored).
    pub fn from_phrase(phrase: &str) -> Option<ObjectKind> {
        let p = phrase.trim().to_lowercase();
        let p = p.strip_prefix("the ").unwrap_or(&p).trim();
        CATALOGUE.iter().find(|s| s.phrase == p).map(|s| s.kind)
    }
}

/// How the target object moves during a trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotionKind {
    /// Lies still.
    Static,
    /// Conveyor across the robot's front (along base y) at constant speed, reversing at the
    /// workspace edges (a shuttle conveyor: the object never leaves the reachable area).
    Linear,
    /// Turntable: a circle of `circular_radius_m`, the yaw turning with the angle.
    Circular,
    /// Held and carried by a person: a correlated random walk in the table plane with sudden
    /// jerks and a drifting yaw, reflected at the workspace edges.
    RandomWalk,
    /// Still, then moved once by `moved_once_distance_m` at `moved_once_at_s` (mid-approach).
    MovedOnce,
}

impl MotionKind {
    /// All five.
    pub const ALL: [MotionKind; 5] = [
        MotionKind::Static,
        MotionKind::Linear,
        MotionKind::Circular,
        MotionKind::RandomWalk,
        MotionKind::MovedOnce,
    ];

    /// The name used on the command line and in reports (`linear`, `random_walk`, …).
    pub fn name(self) -> &'static str {
        match self {
            MotionKind::Static => "static",
            MotionKind::Linear => "linear",
            MotionKind::Circular => "circular",
            MotionKind::RandomWalk => "random_walk",
            MotionKind::MovedOnce => "moved_once",
        }
    }

    /// Whether the object moves at some time during the trial.
    pub fn is_moving(self) -> bool {
        self != MotionKind::Static
    }
}

impl std::str::FromStr for MotionKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let s = s.trim().to_lowercase().replace('-', "_");
        MotionKind::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                format!("unknown motion `{s}` (static, linear, circular, random_walk, moved_once)")
            })
    }
}

/// Velocity of an object frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectVelocity {
    /// Linear velocity of the object frame origin in m/s (base frame).
    pub linear_mps: Vector3<f64>,
    /// Yaw rate about base z in rad/s.
    pub yaw_rate_rad_s: f64,
}

impl ObjectVelocity {
    /// At rest.
    pub const ZERO: Self = Self {
        linear_mps: Vector3::new(0.0, 0.0, 0.0),
        yaw_rate_rad_s: 0.0,
    };

    /// Velocity in m/s of a point at `offset` (m, base-frame vector from the object origin).
    pub fn point_velocity(&self, offset: &Vector3<f64>) -> Vector3<f64> {
        self.linear_mps + Vector3::new(0.0, 0.0, self.yaw_rate_rad_s).cross(offset)
    }
}

/// Planar state of a motion: position in the table plane (m), yaw (rad) and their rates.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Planar {
    x: f64,
    y: f64,
    yaw: f64,
    vx: f64,
    vy: f64,
    yaw_rate: f64,
}

/// Sample period in s of the precomputed random-walk path.
const WALK_DT_S: f64 = 0.01;
/// Length in s of the precomputed random-walk path (a trial lasts well under it); after it the
/// object rests where the walk ended.
const WALK_HORIZON_S: f64 = 120.0;

#[derive(Debug, Clone, PartialEq)]
enum Path2 {
    Static {
        x: f64,
        y: f64,
        yaw: f64,
    },
    /// Shuttle along a unit direction `(dx, dy)` through `(x0, y0)`, arc length `s` in
    /// `[s_min, s_max]`, starting at `s = 0` moving in `+` at `speed` m/s.
    Linear {
        x0: f64,
        y0: f64,
        dx: f64,
        dy: f64,
        s_min: f64,
        s_max: f64,
        speed: f64,
        yaw: f64,
    },
    Circular {
        cx: f64,
        cy: f64,
        radius: f64,
        phase0: f64,
        omega: f64,
        yaw0: f64,
    },
    /// Samples `(x, y, yaw)` every `WALK_DT_S`.
    Walk {
        samples: Vec<[f64; 3]>,
    },
    MovedOnce {
        from: [f64; 3],
        to: [f64; 3],
        at: f64,
        duration: f64,
    },
}

/// Minimum-jerk blend `s(τ) = 10τ³ − 15τ⁴ + 6τ⁵` and its derivative in 1/τ, τ ∈ [0, 1].
fn min_jerk(tau: f64) -> (f64, f64) {
    let t = tau.clamp(0.0, 1.0);
    let s = t * t * t * (10.0 + t * (-15.0 + 6.0 * t));
    let ds = 30.0 * t * t * (1.0 - t) * (1.0 - t);
    (s, ds)
}

/// Reflects `v` into `[lo, hi]` (mirror at the edges) and says whether the velocity flips.
fn reflect(v: f64, lo: f64, hi: f64) -> (f64, bool) {
    let len = hi - lo;
    if len <= 0.0 {
        return (lo, false);
    }
    let m = (v - lo).rem_euclid(2.0 * len);
    if m <= len {
        (lo + m, false)
    } else {
        (lo + 2.0 * len - m, true)
    }
}

impl Path2 {
    fn state(&self, t: f64) -> Planar {
        let t = t.max(0.0);
        match *self {
            Path2::Static { x, y, yaw } => Planar {
                x,
                y,
                yaw,
                vx: 0.0,
                vy: 0.0,
                yaw_rate: 0.0,
            },
            Path2::Linear {
                x0,
                y0,
                dx,
                dy,
                s_min,
                s_max,
                speed,
                yaw,
            } => {
                let (s, flipped) = reflect(speed * t, s_min, s_max);
                let v = if flipped { -speed } else { speed };
                Planar {
                    x: x0 + s * dx,
                    y: y0 + s * dy,
                    yaw,
                    vx: v * dx,
                    vy: v * dy,
                    yaw_rate: 0.0,
                }
            }
            Path2::Circular {
                cx,
                cy,
                radius,
                phase0,
                omega,
                yaw0,
            } => {
                let a = phase0 + omega * t;
                Planar {
                    x: cx + radius * a.cos(),
                    y: cy + radius * a.sin(),
                    yaw: yaw0 + omega * t,
                    vx: -radius * omega * a.sin(),
                    vy: radius * omega * a.cos(),
                    yaw_rate: omega,
                }
            }
            Path2::Walk { ref samples } => walk_state(samples, t),
            Path2::MovedOnce {
                from,
                to,
                at,
                duration,
            } => moved_once_state(from, to, at, duration, t),
        }
    }
}

/// The random walk at `t`: linear between its samples, at rest on the last one after them.
fn walk_state(samples: &[[f64; 3]], t: f64) -> Planar {
    let k = t / WALK_DT_S;
    let i = k.floor() as usize;
    match (samples.get(i), samples.get(i + 1)) {
        (Some(a), Some(b)) => {
            let f = k - i as f64;
            let lerp = |j: usize| a[j] + f * (b[j] - a[j]);
            Planar {
                x: lerp(0),
                y: lerp(1),
                yaw: lerp(2),
                vx: (b[0] - a[0]) / WALK_DT_S,
                vy: (b[1] - a[1]) / WALK_DT_S,
                yaw_rate: (b[2] - a[2]) / WALK_DT_S,
            }
        }
        _ => {
            let last = samples.last().copied().unwrap_or([0.0; 3]);
            Planar {
                x: last[0],
                y: last[1],
                yaw: last[2],
                vx: 0.0,
                vy: 0.0,
                yaw_rate: 0.0,
            }
        }
    }
}

/// The "moved once" object at `t`: a minimum-jerk move from `from` to `to` (`[x, y, yaw]`)
/// starting at `at` and lasting `duration` s.
fn moved_once_state(from: [f64; 3], to: [f64; 3], at: f64, duration: f64, t: f64) -> Planar {
    let (s, ds) = min_jerk((t - at) / duration);
    let moving = t > at && t < at + duration;
    let rate = if moving { ds / duration } else { 0.0 };
    // Exactly the end pose once the move is over (no rounding drift).
    let p = |j: usize| {
        if t >= at + duration {
            to[j]
        } else {
            from[j] + s * (to[j] - from[j])
        }
    };
    let v = |j: usize| rate * (to[j] - from[j]);
    Planar {
        x: p(0),
        y: p(1),
        yaw: p(2),
        vx: v(0),
        vy: v(1),
        yaw_rate: v(2),
    }
}

/// A seeded, deterministic trajectory of one object resting on the table.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectMotion {
    kind: MotionKind,
    speed_mps: f64,
    z_m: f64,
    path: Path2,
}

impl ObjectMotion {
    /// Builds the motion of `object` from the seed. `speed_mps` overrides the speed drawn from
    /// `cfg.motion.speed_mps` (for linear, circular and the random walk's RMS speed).
    pub fn new(
        cfg: &SceneConfig,
        object: &ObjectSpec,
        kind: MotionKind,
        speed_mps: Option<f64>,
        seed: u64,
    ) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let m = &cfg.motion;
        // Keep the grasp point inside the workspace whatever the yaw.
        let margin = object.grasp.offset_m[0].hypot(object.grasp.offset_m[1]);
        let shrink = |r: [f64; 2]| {
            let c = 0.5 * (r[0] + r[1]);
            let lo = (r[0] + margin).min(c);
            let hi = (r[1] - margin).max(c);
            [lo, hi]
        };
        let bx = shrink(cfg.workspace.x_m);
        let by = shrink(cfg.workspace.y_m);
        // Drawn even when overridden, so that the rest of the stream does not depend on it.
        let drawn_speed = uniform(&mut rng, m.speed_mps);
        let speed = speed_mps.unwrap_or(drawn_speed).max(0.0);
        let x = uniform(&mut rng, bx);
        let y = uniform(&mut rng, by);
        let yaw = rng.random_range(-FRAC_PI_2..FRAC_PI_2);
        let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
        let path = draw_path(&mut rng, m, kind, speed, [x, y, yaw], sign, [bx, by]);
        Self {
            kind,
            speed_mps: match &path {
                Path2::Static { .. } => 0.0,
                // The move's mean speed (its peak is 1.875 times that).
                Path2::MovedOnce {
                    from, to, duration, ..
                } => (to[0] - from[0]).hypot(to[1] - from[1]) / duration,
                _ => speed,
            },
            z_m: cfg.table.top_z_m + 0.5 * object.size_m[2],
            path,
        }
    }

    /// Which motion this is.
    pub fn kind(&self) -> MotionKind {
        self.kind
    }

    /// The nominal speed in m/s of this trial: 0 for static, the mean speed of the move for
    /// "moved once", else the drawn (or given) speed.
    pub fn speed_mps(&self) -> f64 {
        self.speed_mps
    }

    /// Object pose (base frame) at scene time `t_s` (s; negative times give the start pose).
    pub fn pose_at(&self, t_s: f64) -> Isometry3<f64> {
        let p = self.path.state(t_s);
        Isometry3::from_parts(
            Translation3::new(p.x, p.y, self.z_m),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), p.yaw),
        )
    }

    /// Object velocity at scene time `t_s` (s).
    pub fn velocity_at(&self, t_s: f64) -> ObjectVelocity {
        let p = self.path.state(t_s);
        ObjectVelocity {
            linear_mps: Vector3::new(p.vx, p.vy, 0.0),
            yaw_rate_rad_s: p.yaw_rate,
        }
    }
}

/// A uniform draw from `[lo, hi]`, or `lo` for an empty range.
fn uniform(rng: &mut ChaCha8Rng, r: [f64; 2]) -> f64 {
    if r[1] > r[0] {
        rng.random_range(r[0]..=r[1])
    } else {
        r[0]
    }
}

/// The planar path of one motion from its start `[x, y, yaw]`, drawing what it needs next from
/// `rng`; `[bx, by]` are the grasp-point bounds.
fn draw_path(
    rng: &mut ChaCha8Rng,
    m: &MotionConfig,
    kind: MotionKind,
    speed: f64,
    [x, y, yaw]: [f64; 3],
    sign: f64,
    [bx, by]: [[f64; 2]; 2],
) -> Path2 {
    match kind {
        MotionKind::Static => Path2::Static { x, y, yaw },
        MotionKind::Linear => {
            // Conveyor along base y through the drawn start; arc length s is measured from
            // the start along the drawn direction.
            let (s_min, s_max) = if sign > 0.0 {
                (by[0] - y, by[1] - y)
            } else {
                (y - by[1], y - by[0])
            };
            Path2::Linear {
                x0: x,
                y0: y,
                dx: 0.0,
                dy: sign,
                s_min,
                s_max,
                speed,
                yaw,
            }
        }
        MotionKind::Circular => {
            // A large radius on a narrow band shrinks to fit.
            let r = m
                .circular_radius_m
                .min(0.5 * (bx[1] - bx[0]))
                .min(0.5 * (by[1] - by[0]))
                .max(1e-3);
            let cx = uniform(rng, [bx[0] + r, (bx[1] - r).max(bx[0] + r)]);
            let cy = uniform(rng, [by[0] + r, (by[1] - r).max(by[0] + r)]);
            Path2::Circular {
                cx,
                cy,
                radius: r,
                phase0: rng.random_range(0.0..TAU),
                omega: sign * speed / r,
                yaw0: yaw,
            }
        }
        MotionKind::RandomWalk => Path2::Walk {
            samples: random_walk(rng, m, speed, [x, y, yaw], bx, by),
        },
        MotionKind::MovedOnce => {
            let dir = rng.random_range(0.0..TAU);
            let tx = (x + m.moved_once_distance_m * dir.cos()).clamp(bx[0], bx[1]);
            let ty = (y + m.moved_once_distance_m * dir.sin()).clamp(by[0], by[1]);
            Path2::MovedOnce {
                from: [x, y, yaw],
                to: [tx, ty, yaw + sign * m.moved_once_yaw_rad],
                at: m.moved_once_at_s,
                duration: m.moved_once_duration_s,
            }
        }
    }
}

/// Ornstein–Uhlenbeck velocity with Poisson jerks, integrated and reflected at the bounds.
fn random_walk(
    rng: &mut ChaCha8Rng,
    m: &MotionConfig,
    speed: f64,
    start: [f64; 3],
    bx: [f64; 2],
    by: [f64; 2],
) -> Vec<[f64; 3]> {
    let n = (WALK_HORIZON_S / WALK_DT_S) as usize + 1;
    let dt = WALK_DT_S;
    let tau = m.random_walk_tau_s;
    // Stationary per-axis std of an OU process is sigma * sqrt(tau / 2); per axis speed/sqrt(2)
    // gives an RMS planar speed of `speed`.
    let sigma_v = speed / std::f64::consts::SQRT_2 * (2.0 / tau).sqrt();
    let sigma_w = m.random_walk_yaw_rate_rad_s * (2.0 / tau).sqrt();
    let decay = (-dt / tau).exp();
    let p_jerk = 1.0 - (-m.random_walk_jerk_rate_hz * dt).exp();
    let noise = |rng: &mut ChaCha8Rng| -> f64 { StandardNormal.sample(rng) };
    let [mut x, mut y, mut yaw] = start;
    let start_v = Normal::new(0.0, speed / std::f64::consts::SQRT_2).ok();
    let mut vx = start_v.map_or(0.0, |d| d.sample(rng));
    let mut vy = start_v.map_or(0.0, |d| d.sample(rng));
    let mut w = 0.0;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        out.push([x, y, yaw]);
        vx = vx * decay + sigma_v * dt.sqrt() * noise(rng);
        vy = vy * decay + sigma_v * dt.sqrt() * noise(rng);
        w = w * decay + sigma_w * dt.sqrt() * noise(rng);
        if rng.random::<f64>() < p_jerk {
            let dir = rng.random_range(0.0..TAU);
            vx += m.random_walk_jerk_mps * dir.cos();
            vy += m.random_walk_jerk_mps * dir.sin();
        }
        let (nx, fx) = reflect(x + vx * dt, bx[0], bx[1]);
        let (ny, fy) = reflect(y + vy * dt, by[0], by[1]);
        if fx {
            vx = -vx;
        }
        if fy {
            vy = -vy;
        }
        x = nx;
        y = ny;
        yaw += w * dt;
    }
    out
}

/// Wraps an angle to `(-π, π]` in rad.
pub fn wrap_pi(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI {
        w + TAU
    } else {
        w
    }
}

/// Yaw in rad of a frame about base z: the heading of its x axis projected on the table plane.
pub fn yaw_of(pose: &Isometry3<f64>) -> f64 {
    let x = pose.rotation * Vector3::x();
    x.y.atan2(x.x)
}

/// Yaw error in rad between two top-down frames, modulo the parallel gripper's half-turn
/// symmetry: in `[-π/2, π/2]`.
pub fn symmetric_yaw_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    let e = wrap_pi(yaw_of(a) - yaw_of(b));
    if e > FRAC_PI_2 {
        e - PI
    } else if e < -FRAC_PI_2 {
        e + PI
    } else {
        e
    }
}

/// Where an object is.
#[derive(Debug, Clone, PartialEq)]
pub enum ObjectState {
    /// Follows its motion.
    Free,
    /// In the gripper: follows the TCP.
    Held {
        /// Object pose relative to the TCP, fixed at the grasp.
        tcp_t_object: Isometry3<f64>,
        /// Last pose (base frame), updated by the gripper each step.
        pose: Isometry3<f64>,
        /// Last velocity, updated by the gripper each step.
        velocity: ObjectVelocity,
    },
    /// Lies still after release: in the place box or dropped elsewhere.
    Resting {
        /// Final pose (base frame).
        pose: Isometry3<f64>,
        /// Whether it came to rest in the place box within tolerance.
        placed: bool,
    },
}

/// One object in the scene.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneObject {
    /// Fixed properties.
    pub spec: &'static ObjectSpec,
    /// Free motion.
    pub motion: ObjectMotion,
    /// Current state.
    pub state: ObjectState,
}

/// The place box's release test (see [`PlaceConfig`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaceCheck {
    /// Horizontal distance in m of the object centre from the box centre.
    pub horizontal_error_m: f64,
    /// Height in m of the object's underside above the box floor.
    pub drop_height_m: f64,
    /// Whether both are within tolerance and the object fits inside the walls.
    pub placed: bool,
}

/// A trial's world: table, place box and objects (the first one is the target).
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Configuration it was built from.
    pub cfg: SceneConfig,
    /// Objects; index 0 is the trial's target.
    pub objects: Vec<SceneObject>,
}

impl Scene {
    /// A scene with the single target `kind` moving as `motion` (seeded).
    pub fn single(
        cfg: &SceneConfig,
        kind: ObjectKind,
        motion: MotionKind,
        speed_mps: Option<f64>,
        seed: u64,
    ) -> Self {
        let spec = kind.spec();
        Self {
            cfg: *cfg,
            objects: vec![SceneObject {
                spec,
                motion: ObjectMotion::new(cfg, spec, motion, speed_mps, seed),
                state: ObjectState::Free,
            }],
        }
    }

    /// Adds a static distractor object at a seeded place in the workspace; returns its index.
    pub fn add_static(&mut self, kind: ObjectKind, seed: u64) -> usize {
        let spec = kind.spec();
        self.objects.push(SceneObject {
            spec,
            motion: ObjectMotion::new(&self.cfg, spec, MotionKind::Static, None, seed),
            state: ObjectState::Free,
        });
        self.objects.len() - 1
    }

    /// Index of the object the phrase names, if it is in the scene.
    pub fn find(&self, phrase: &str) -> Option<usize> {
        let kind = ObjectKind::from_phrase(phrase)?;
        self.objects.iter().position(|o| o.spec.kind == kind)
    }

    /// Pose (base frame) of object `i` at scene time `t_s` (s). A held object is where the
    /// gripper last put it; `None` for an unknown index.
    pub fn object_pose(&self, i: usize, t_s: f64) -> Option<Isometry3<f64>> {
        let o = self.objects.get(i)?;
        Some(match &o.state {
            ObjectState::Free => o.motion.pose_at(t_s),
            ObjectState::Held { pose, .. } | ObjectState::Resting { pose, .. } => *pose,
        })
    }

    /// Velocity of object `i` at scene time `t_s` (s).
    pub fn object_velocity(&self, i: usize, t_s: f64) -> Option<ObjectVelocity> {
        let o = self.objects.get(i)?;
        Some(match &o.state {
            ObjectState::Free => o.motion.velocity_at(t_s),
            ObjectState::Held { velocity, .. } => *velocity,
            ObjectState::Resting { .. } => ObjectVelocity::ZERO,
        })
    }

    /// Grasp frame (target TCP pose, base frame) of object `i` at `t_s` (s).
    pub fn grasp_pose(&self, i: usize, t_s: f64) -> Option<Isometry3<f64>> {
        let o = self.objects.get(i)?;
        Some(o.spec.grasp.grasp_pose(&self.object_pose(i, t_s)?))
    }

    /// The post's capsule (base frame), if the scene has one.
    pub fn post(&self) -> Option<lbrgrasp_shared::collision::Shape> {
        self.cfg.post.map(|p| p.shape(self.cfg.table.top_z_m))
    }

    /// The held object (`spec` and pose, base frame), if the gripper holds one.
    pub fn held_object(&self) -> Option<(&'static ObjectSpec, Isometry3<f64>)> {
        self.objects.iter().find_map(|o| match &o.state {
            ObjectState::Held { pose, .. } => Some((o.spec, *pose)),
            _ => None,
        })
    }

    /// The place box centre as a pose (floor centre, yaw 0), base frame.
    pub fn place_pose(&self) -> Isometry3<f64> {
        let [x, y, z] = self.cfg.place.center_m;
        Isometry3::translation(x, y, z)
    }

    /// Would an object `spec` released at `pose` land in the place box within tolerance?
    pub fn check_place(&self, spec: &ObjectSpec, pose: &Isometry3<f64>) -> PlaceCheck {
        let p = &self.cfg.place;
        let c = pose.translation.vector;
        let dx = c.x - p.center_m[0];
        let dy = c.y - p.center_m[1];
        let horizontal = dx.hypot(dy);
        let drop = c.z - 0.5 * spec.size_m[2] - p.center_m[2];
        // Half-extents of the object's footprint along the box axes at its yaw.
        let (s, co) = yaw_of(pose).sin_cos();
        let (hx, hy) = (0.5 * spec.size_m[0], 0.5 * spec.size_m[1]);
        let ex = co.abs() * hx + s.abs() * hy;
        let ey = s.abs() * hx + co.abs() * hy;
        let inside = dx.abs() + ex <= p.half_extent_m[0] + 1e-9
            && dy.abs() + ey <= p.half_extent_m[1] + 1e-9;
        PlaceCheck {
            horizontal_error_m: horizontal,
            drop_height_m: drop,
            placed: inside
                && horizontal <= p.tolerance_m
                && (0.0..=p.max_drop_height_m).contains(&drop),
        }
    }

    /// Where a released object comes to rest: flat on the box floor when placed, else flat on
    /// the table at the release point (base frame).
    pub fn rest_pose(
        &self,
        spec: &ObjectSpec,
        pose: &Isometry3<f64>,
        placed: bool,
    ) -> Isometry3<f64> {
        let c = pose.translation.vector;
        let floor = if placed {
            self.cfg.place.center_m[2]
        } else {
            self.cfg.table.top_z_m
        };
        Isometry3::from_parts(
            Translation3::new(c.x, c.y, floor + 0.5 * spec.size_m[2]),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_of(pose)),
        )
    }
}
