//! The planner's collision configuration: `[collision]` (clearance, margins, the table top as an
//! obstacle of the arm) and the cell's static obstacles `[[obstacles]]` (boxes, capsules,
//! planes), validated into `mpc::Collision`.

use crate::mpc::{
    Body, Collision, Obstacle, Shape, MAX_OBSTACLES, MAX_PAIR_ROWS, MAX_RELINEARISATIONS,
};
use lbrgrasp_shared::model::DOF;
use nalgebra::Vector3;

/// `[collision]`: collision avoidance of the arm's bodies against the table top and the
/// `[[obstacles]]`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct CollisionConfig {
    /// Collision avoidance on (off: only the TCP's table-plane bound).
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Clearance in m every body keeps from every obstacle.
    #[serde(default = "default_clearance_m")]
    pub clearance_m: f64,
    /// Extra distance in m asked of the linearised rows at the samples (motion between samples).
    #[serde(default = "default_solve_margin_m")]
    pub solve_margin_m: f64,
    /// A pair enters the coupled solve within this distance in m of its row target.
    #[serde(default = "default_activation_margin_m")]
    pub activation_margin_m: f64,
    /// A plan closer than `clearance_m − check_margin_m` anywhere (every h/8) is refused.
    #[serde(default = "default_check_margin_m")]
    pub check_margin_m: f64,
    /// Most pair rows per sample in the coupled solve.
    #[serde(default = "default_rows_per_sample")]
    pub rows_per_sample: usize,
    /// Most re-linearised coupled solves per step while a sample is inside the clearance.
    #[serde(default = "default_relinearisations")]
    pub relinearisations: usize,
    /// The table top (the plane `z = table_z_m`) is an obstacle of the arm's bodies (not of the
    /// fingers: the TCP's own bound, `daemon.table_tcp_z_min_m`, keeps them above it).
    #[serde(default = "yes")]
    pub table: bool,
    /// Height of the table top in m (base frame).
    #[serde(default)]
    pub table_z_m: f64,
    /// A held object as a sphere of this radius (m; 0 = none) around a point `held_object_drop_m`
    /// beyond the TCP along the tool axis: a tool body at every step (the planner does not know
    /// when the gripper holds something), so it must cover the largest object the cell handles.
    #[serde(default)]
    pub held_object_radius_m: f64,
    /// Where that sphere's centre lies beyond the TCP along the tool axis, m.
    #[serde(default)]
    pub held_object_drop_m: f64,
}

fn yes() -> bool {
    true
}
fn default_clearance_m() -> f64 {
    0.02
}
fn default_solve_margin_m() -> f64 {
    0.01
}
fn default_activation_margin_m() -> f64 {
    0.05
}
fn default_check_margin_m() -> f64 {
    0.002
}
fn default_rows_per_sample() -> usize {
    6
}
fn default_relinearisations() -> usize {
    2
}

impl Default for CollisionConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            clearance_m: default_clearance_m(),
            solve_margin_m: default_solve_margin_m(),
            activation_margin_m: default_activation_margin_m(),
            check_margin_m: default_check_margin_m(),
            rows_per_sample: default_rows_per_sample(),
            relinearisations: default_relinearisations(),
            table: true,
            table_z_m: 0.0,
            held_object_radius_m: 0.0,
            held_object_drop_m: 0.0,
        }
    }
}

/// What an `[[obstacles]]` entry is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ObstacleKind {
    /// Axis-aligned box: `center_m`, `half_extent_m`.
    Box,
    /// Capsule: `a_m`, `b_m`, `radius_m`.
    Capsule,
    /// Half-space below a plane: `normal` (unit, towards free space), `offset_m`.
    Plane,
}

/// One `[[obstacles]]` entry (m, base frame).
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleConfig {
    /// Name, for messages.
    pub name: String,
    /// Shape.
    pub kind: ObstacleKind,
    /// Box centre.
    pub center_m: Option<[f64; 3]>,
    /// Box half-extents.
    pub half_extent_m: Option<[f64; 3]>,
    /// Capsule axis end.
    pub a_m: Option<[f64; 3]>,
    /// Capsule axis, other end.
    pub b_m: Option<[f64; 3]>,
    /// Capsule radius.
    pub radius_m: Option<f64>,
    /// Plane normal (unit).
    pub normal: Option<[f64; 3]>,
    /// Plane offset along the normal.
    pub offset_m: Option<f64>,
    /// Whether the fingers and a held object keep clear of it too (default true).
    #[serde(default = "yes")]
    pub tool: bool,
}

/// An invalid `[collision]` section or `[[obstacles]]` entry.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ObstacleConfigError {
    /// More obstacles than the planner has slots for (the table top counts as one).
    #[error("at most {MAX_OBSTACLES} obstacles (the table top counts as one), got {0}")]
    TooMany(usize),
    /// An entry lacks a field its kind needs.
    #[error("obstacle \"{name}\" ({kind:?}) needs `{field}`")]
    Missing {
        /// The entry's name.
        name: String,
        /// Its kind.
        kind: ObstacleKind,
        /// The missing field.
        field: &'static str,
    },
    /// An entry has a field its kind does not use.
    #[error("obstacle \"{name}\" ({kind:?}) does not take `{field}`")]
    Unused {
        /// The entry's name.
        name: String,
        /// Its kind.
        kind: ObstacleKind,
        /// The field.
        field: &'static str,
    },
    /// The shape is not well formed (non-finite, a half-extent ≤ 0, a negative radius, a normal
    /// that is not unit length).
    #[error("obstacle \"{0}\": not finite or not well formed (half-extents > 0, radius ≥ 0, unit normal)")]
    Shape(String),
    /// A `[collision]` value is out of range.
    #[error("collision.{0}")]
    Range(&'static str),
}

impl ObstacleConfig {
    /// The obstacle this entry describes.
    pub fn obstacle(&self) -> Result<Obstacle, ObstacleConfigError> {
        let need = |v: Option<[f64; 3]>, field: &'static str| {
            v.map(Vector3::from)
                .ok_or_else(|| ObstacleConfigError::Missing {
                    name: self.name.clone(),
                    kind: self.kind,
                    field,
                })
        };
        let none = |present: bool, field: &'static str| {
            if present {
                Err(ObstacleConfigError::Unused {
                    name: self.name.clone(),
                    kind: self.kind,
                    field,
                })
            } else {
                Ok(())
            }
        };
        let missing = |field: &'static str| ObstacleConfigError::Missing {
            name: self.name.clone(),
            kind: self.kind,
            field,
        };
        let box_fields = self.center_m.is_some() || self.half_extent_m.is_some();
        let capsule_fields = self.a_m.is_some() || self.b_m.is_some() || self.radius_m.is_some();
        let plane_fields = self.normal.is_some() || self.offset_m.is_some();
        let shape = match self.kind {
            ObstacleKind::Box => {
                none(capsule_fields, "a_m/b_m/radius_m")?;
                none(plane_fields, "normal/offset_m")?;
                Shape::Box {
                    center_m: need(self.center_m, "center_m")?,
                    half_extent_m: need(self.half_extent_m, "half_extent_m")?,
                }
            }
            ObstacleKind::Capsule => {
                none(box_fields, "center_m/half_extent_m")?;
                none(plane_fields, "normal/offset_m")?;
                Shape::Capsule {
                    a_m: need(self.a_m, "a_m")?,
                    b_m: need(self.b_m, "b_m")?,
                    radius_m: self.radius_m.ok_or_else(|| missing("radius_m"))?,
                }
            }
            ObstacleKind::Plane => {
                none(box_fields, "center_m/half_extent_m")?;
                none(capsule_fields, "a_m/b_m/radius_m")?;
                Shape::Plane {
                    normal: need(self.normal, "normal")?,
                    offset_m: self.offset_m.ok_or_else(|| missing("offset_m"))?,
                }
            }
        };
        if !shape.is_valid() {
            return Err(ObstacleConfigError::Shape(self.name.clone()));
        }
        Ok(Obstacle {
            shape,
            tool: self.tool,
        })
    }
}

impl CollisionConfig {
    /// The planner's collision parameters for a TCP `tcp_m` (flange frame) and the cell's
    /// obstacles, or `None` when collision avoidance is off.
    pub fn collision(
        &self,
        tcp_m: &Vector3<f64>,
        obstacles: &[ObstacleConfig],
    ) -> Result<Option<Collision>, ObstacleConfigError> {
        self.validate()?;
        let mut list = Vec::with_capacity(obstacles.len() + 1);
        if self.table {
            list.push(Obstacle {
                shape: Shape::Plane {
                    normal: Vector3::z(),
                    offset_m: self.table_z_m,
                },
                tool: false,
            });
        }
        for o in obstacles {
            list.push(o.obstacle()?);
        }
        if list.len() > MAX_OBSTACLES {
            return Err(ObstacleConfigError::TooMany(list.len()));
        }
        if !self.enabled {
            return Ok(None);
        }
        let mut c = Collision::iiwa14(tcp_m, &list);
        c.clearance_m = self.clearance_m;
        c.solve_margin_m = self.solve_margin_m;
        c.activation_margin_m = self.activation_margin_m;
        c.check_margin_m = self.check_margin_m;
        c.rows_per_sample = self.rows_per_sample;
        c.relinearisations = self.relinearisations;
        if self.held_object_radius_m > 0.0 {
            let axis = tcp_m.try_normalize(1e-9).unwrap_or_else(Vector3::z);
            let held = Body {
                frame: DOF,
                center_m: tcp_m + axis * self.held_object_drop_m,
                radius_m: self.held_object_radius_m,
                tool: true,
            };
            let slot =
                c.bodies
                    .iter_mut()
                    .find(|b| b.is_none())
                    .ok_or(ObstacleConfigError::Range(
                        "no body slot left for the held object",
                    ))?;
            *slot = Some(held);
        }
        Ok(Some(c))
    }

    fn validate(&self) -> Result<(), ObstacleConfigError> {
        let nonneg = |x: f64| x.is_finite() && x >= 0.0;
        if !nonneg(self.clearance_m) {
            return Err(ObstacleConfigError::Range(
                "clearance_m must be finite and ≥ 0",
            ));
        }
        if !nonneg(self.solve_margin_m) {
            return Err(ObstacleConfigError::Range(
                "solve_margin_m must be finite and ≥ 0",
            ));
        }
        if !nonneg(self.activation_margin_m) {
            return Err(ObstacleConfigError::Range(
                "activation_margin_m must be finite and ≥ 0",
            ));
        }
        if !(nonneg(self.check_margin_m) && self.check_margin_m <= self.clearance_m.max(0.0) + 0.01)
        {
            return Err(ObstacleConfigError::Range(
                "check_margin_m must be finite, ≥ 0 and at most clearance_m + 0.01",
            ));
        }
        if !(1..=MAX_PAIR_ROWS).contains(&self.rows_per_sample) {
            return Err(ObstacleConfigError::Range(
                "rows_per_sample must be in 1..=12",
            ));
        }
        if self.relinearisations > MAX_RELINEARISATIONS {
            return Err(ObstacleConfigError::Range(
                "relinearisations must be in 0..=4",
            ));
        }
        if !(nonneg(self.held_object_radius_m) && self.held_object_drop_m.is_finite()) {
            return Err(ObstacleConfigError::Range(
                "held_object_radius_m must be finite and ≥ 0, held_object_drop_m finite",
            ));
        }
        if !self.table_z_m.is_finite() {
            return Err(ObstacleConfigError::Range("table_z_m must be finite"));
        }
        Ok(())
    }
}
