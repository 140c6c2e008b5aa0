//! URDF loader (feature `std`, urdf-rs): builds a [`Model`] from the serial chain between a base
//! link and a tip link.
//!
//! Follows the URDF XML spec (joint `origin` = parent link → joint frame, `rpy` = fixed-axis
//! roll-pitch-yaw, inertia about the `<inertial>` origin). Rules:
//! - the chain from `base_link` to `tip_link` must hold exactly [`DOF`] `revolute` joints; `fixed`
//!   joints on it are folded in: before a revolute joint into its origin, after the last one into
//!   the flange (so the tip link is the flange); any other joint type is an error;
//! - the link moved by each revolute joint needs an `<inertial>`; links attached by fixed joints on
//!   the chain are lumped into the moving link before them (links without an inertial are taken
//!   as massless frames); the base link and anything below the first joint are the fixed base;
//! - every revolute joint needs `<limit>` with `lower < upper`, `velocity > 0` and `effort > 0`;
//!   `acceleration` (URDF 1.2) is used when given, otherwise 5 rad/s²;
//! - inertias must be positive definite and satisfy the triangle inequality of principal moments;
//!   masses positive; nothing may be NaN or infinite.
//!
//! Guarantees: every failure returns a [`UrdfError`]; nothing here panics on input. Gravity is
//! set to `(0, 0, −9.81)` m/s² in the base frame.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::model::{Joint, Link, Model, DEFAULT_ACCELERATION_LIMIT, DOF, STANDARD_GRAVITY};

/// Base link of `models/iiwa14.urdf` (the fixed robot base).
pub const DEFAULT_BASE_LINK: &str = "lbr_link_0";
/// Tip link of `models/iiwa14.urdf` (the flange).
pub const DEFAULT_TIP_LINK: &str = "lbr_link_ee";

/// Why a URDF could not be turned into a [`Model`].
#[derive(Debug, thiserror::Error)]
pub enum UrdfError {
    /// The file could not be read.
    #[error("cannot read URDF file {path}: {source}")]
    Io {
        /// Path as given.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The text is not a parseable URDF document.
    #[error("URDF does not parse: {0}")]
    Parse(String),
    /// The base or tip link does not exist.
    #[error("link `{0}` not found in the URDF")]
    LinkNotFound(String),
    /// The links are not connected as a serial chain from base to tip.
    #[error("not a serial chain from base to tip: {0}")]
    NotSerialChain(String),
    /// A joint on the chain is neither revolute nor fixed.
    #[error("joint `{joint}` has type {kind}; only revolute and fixed joints are supported")]
    UnsupportedJoint {
        /// Joint name.
        joint: String,
        /// Its URDF type.
        kind: String,
    },
    /// The chain has the wrong number of revolute joints.
    #[error("the chain has {found} revolute joints, expected {DOF}")]
    JointCount {
        /// Revolute joints found between base and tip.
        found: usize,
    },
    /// A link moved by a revolute joint has no `<inertial>`.
    #[error("link `{0}` has no inertial")]
    MissingInertial(String),
    /// A link has zero or negative mass.
    #[error("link `{link}` has non-positive mass {mass} kg")]
    NonPositiveMass {
        /// Link name.
        link: String,
        /// The mass in kg.
        mass: f64,
    },
    /// An inertia tensor is not positive definite.
    #[error("inertia of link `{0}` is not positive definite")]
    InertiaNotPositiveDefinite(String),
    /// The principal moments violate `I_a + I_b ≥ I_c`.
    #[error("inertia of link `{0}` violates the triangle inequality of principal moments")]
    TriangleInequality(String),
    /// A number is NaN or infinite.
    #[error("non-finite value in {0}")]
    NonFinite(String),
    /// A revolute joint lacks usable position, velocity or effort limits.
    #[error("joint `{0}` lacks limits (need lower < upper, velocity > 0, effort > 0)")]
    MissingLimits(String),
    /// A revolute joint's axis has zero length.
    #[error("joint `{0}` has a zero axis")]
    ZeroAxis(String),
}

/// Reads and loads a URDF file; see [`load_str`].
pub fn load_file(
    path: impl AsRef<Path>,
    base_link: &str,
    tip_link: &str,
) -> Result<Model, UrdfError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|source| UrdfError::Io {
        path: path.display().to_string(),
        source,
    })?;
    load_str(&text, base_link, tip_link)
}

/// Loads the chain from `base_link` to `tip_link` of a URDF document.
pub fn load_str(text: &str, base_link: &str, tip_link: &str) -> Result<Model, UrdfError> {
    let robot = urdf_rs::read_from_string(text).map_err(|e| UrdfError::Parse(e.to_string()))?;
    let links: HashMap<&str, &urdf_rs::Link> =
        robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
    for name in [base_link, tip_link] {
        if !links.contains_key(name) {
            return Err(UrdfError::LinkNotFound(name.to_owned()));
        }
    }
    let chain = serial_chain(&robot, base_link, tip_link)?;

    let mut joints = Vec::with_capacity(DOF);
    let mut bodies: Vec<Link> = Vec::with_capacity(DOF);
    // Fixed transform from the current moving frame (or the base) to the current link frame.
    let mut acc = Isometry3::identity();
    for j in chain {
        let origin = pose(&j.origin, &format!("origin of joint `{}`", j.name))?;
        let child = links
            .get(j.child.link.as_str())
            .ok_or_else(|| UrdfError::LinkNotFound(j.child.link.clone()))?;
        match j.joint_type {
            urdf_rs::JointType::Fixed => {
                acc *= origin;
                // Lump the rigidly attached link into the moving body it hangs on.
                if let (Some(body), Some(l)) = (bodies.last_mut(), inertial(child, false)?) {
                    let moved = transformed(&l, &acc);
                    *body = body
                        .lumped_with(&moved)
                        .ok_or_else(|| UrdfError::NonPositiveMass {
                            link: child.name.clone(),
                            mass: l.mass,
                        })?;
                }
            }
            urdf_rs::JointType::Revolute => {
                joints.push(joint(j, acc * origin)?);
                let l = inertial(child, true)?
                    .ok_or_else(|| UrdfError::MissingInertial(child.name.clone()))?;
                bodies.push(l);
                acc = Isometry3::identity();
            }
            ref other => {
                return Err(UrdfError::UnsupportedJoint {
                    joint: j.name.clone(),
                    kind: format!("{other:?}").to_lowercase(),
                })
            }
        }
    }
    let found = joints.len();
    let joints: [Joint; DOF] = joints
        .try_into()
        .map_err(|_| UrdfError::JointCount { found })?;
    let links: [Link; DOF] = bodies
        .try_into()
        .map_err(|_| UrdfError::JointCount { found })?;
    Ok(Model {
        joints,
        links,
        flange: acc,
        gravity: Vector3::new(0.0, 0.0, -STANDARD_GRAVITY),
    })
}

/// The joints from `base_link` down to `tip_link`, base first; every link must have at most one
/// parent joint.
fn serial_chain<'a>(
    robot: &'a urdf_rs::Robot,
    base_link: &str,
    tip_link: &str,
) -> Result<Vec<&'a urdf_rs::Joint>, UrdfError> {
    let mut parent_joint: HashMap<&str, &urdf_rs::Joint> = HashMap::new();
    for j in &robot.joints {
        if parent_joint.insert(j.child.link.as_str(), j).is_some() {
            return Err(UrdfError::NotSerialChain(format!(
                "link `{}` has more than one parent joint",
                j.child.link
            )));
        }
    }
    // Walk up from the tip; a chain can't be longer than the number of joints (cycle guard).
    let mut chain = Vec::new();
    let mut cur = tip_link;
    while cur != base_link {
        let j = parent_joint.get(cur).ok_or_else(|| {
            UrdfError::NotSerialChain(format!(
                "`{tip_link}` is not below `{base_link}` (link `{cur}` has no parent joint)"
            ))
        })?;
        if chain.len() >= robot.joints.len() {
            return Err(UrdfError::NotSerialChain("the joints form a cycle".into()));
        }
        chain.push(*j);
        cur = j.parent.link.as_str();
    }
    chain.reverse();
    Ok(chain)
}

fn finite(values: &[f64], what: &str) -> Result<(), UrdfError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(UrdfError::NonFinite(what.to_owned()))
    }
}

/// URDF `<origin xyz rpy>` as an isometry.
fn pose(p: &urdf_rs::Pose, what: &str) -> Result<Isometry3<f64>, UrdfError> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    finite(&[x, y, z, r, pi, ya], what)?;
    Ok(Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_euler_angles(r, pi, ya)),
    ))
}

fn joint(j: &urdf_rs::Joint, origin: Isometry3<f64>) -> Result<Joint, UrdfError> {
    let [ax, ay, az] = j.axis.xyz.0;
    finite(&[ax, ay, az], &format!("axis of joint `{}`", j.name))?;
    let axis = Vector3::new(ax, ay, az);
    let norm = axis.norm();
    if norm < 1e-9 {
        return Err(UrdfError::ZeroAxis(j.name.clone()));
    }
    let l = &j.limit;
    let values = [l.lower, l.upper, l.velocity, l.effort, l.acceleration];
    if values.iter().any(|v| v.is_nan()) {
        return Err(UrdfError::NonFinite(format!("limit of joint `{}`", j.name)));
    }
    // urdf-rs reports an absent <limit> as zeros and (URDF ≥ 1.2) absent attributes as ±inf.
    let usable = l.lower.is_finite()
        && l.upper.is_finite()
        && l.velocity.is_finite()
        && l.effort.is_finite()
        && l.lower < l.upper
        && l.velocity > 0.0
        && l.effort > 0.0;
    if !usable {
        return Err(UrdfError::MissingLimits(j.name.clone()));
    }
    let acceleration = if l.acceleration.is_finite() && l.acceleration > 0.0 {
        l.acceleration
    } else {
        DEFAULT_ACCELERATION_LIMIT
    };
    Ok(Joint {
        origin,
        axis: axis / norm,
        lower: l.lower,
        upper: l.upper,
        velocity: l.velocity,
        effort: l.effort,
        acceleration,
    })
}

/// The link's inertial in its own frame, validated. `None` for a link without an inertial
/// (urdf-rs gives all zeros then), which is an error only if `required`.
fn inertial(link: &urdf_rs::Link, required: bool) -> Result<Option<Link>, UrdfError> {
    let name = &link.name;
    let i = &link.inertial;
    let t = &i.inertia;
    let entries = [t.ixx, t.ixy, t.ixz, t.iyy, t.iyz, t.izz];
    finite(&entries, &format!("inertia of link `{name}`"))?;
    finite(&[i.mass.value], &format!("mass of link `{name}`"))?;
    let frame = pose(&i.origin, &format!("inertial origin of link `{name}`"))?;
    if i.mass.value == 0.0 && entries.iter().all(|v| *v == 0.0) {
        return if required {
            Err(UrdfError::MissingInertial(name.clone()))
        } else {
            Ok(None)
        };
    }
    if i.mass.value <= 0.0 {
        return Err(UrdfError::NonPositiveMass {
            link: name.clone(),
            mass: i.mass.value,
        });
    }
    let inertia = Matrix3::new(
        t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz,
    );
    // Cholesky decides definiteness without iterating; the eigen-solver is capped so absurd
    // magnitudes (overflow to inf inside it) end in an error instead of a hang.
    let eig = match (
        inertia.cholesky(),
        inertia.try_symmetric_eigen(f64::EPSILON, 1000),
    ) {
        (Some(_), Some(e)) if e.eigenvalues.iter().all(|v| v.is_finite() && *v > 0.0) => {
            e.eigenvalues
        }
        _ => return Err(UrdfError::InertiaNotPositiveDefinite(name.clone())),
    };
    // Principal moments: each at most the sum of the other two (relative slack for rounding
    // of published tables).
    let (a, b, c) = (eig.x, eig.y, eig.z);
    let slack = 1e-9 * (a + b + c);
    if a + b + slack < c || a + c + slack < b || b + c + slack < a {
        return Err(UrdfError::TriangleInequality(name.clone()));
    }
    Ok(Some(transformed(
        &Link {
            mass: i.mass.value,
            com: Vector3::zeros(),
            inertia,
        },
        &frame,
    )))
}

/// A link's inertial expressed in another frame, `x` = its frame in that frame.
fn transformed(l: &Link, x: &Isometry3<f64>) -> Link {
    let r = x.rotation.to_rotation_matrix();
    Link {
        mass: l.mass,
        com: (x * Point3::from(l.com)).coords,
        inertia: r.matrix() * l.inertia * r.matrix().transpose(),
    }
}
