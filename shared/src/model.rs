//! Robot model of the KUKA LBR iiwa 14 R820: a fixed-size serial chain of [`DOF`] revolute joints.
//!
//! Follows `docs/iiwa14-model.md` of the shared folder: kinematics and CAD inertials of the
//! lbr-stack description (§1a), datasheet torque/velocity/position limits (§1c), and the paper's
//! planning acceleration limit of 5 rad/s² on every joint.
//!
//! Frame convention (URDF): joint `i` sits at `joints[i].origin` in the frame of link `i`
//! (link 0 is the fixed base); at angle `q_i` the frame of link `i + 1` is
//! `origin · Rot(axis, q_i)`, so the joint axis passes through the link frame's origin. Link
//! inertials are given in the frame of the link that the joint moves. The flange is a fixed
//! transform of the last link frame.
//!
//! Guarantees: everything here is `Copy`, fixed-size, `no_std` and allocation-free.
//! [`Model::iiwa14`] holds the same numbers as `models/iiwa14.urdf` (a test loads the file and
//! compares).

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

/// Number of joints of the iiwa.
pub const DOF: usize = 7;
/// A joint-space vector (rad, rad/s, rad/s², N·m depending on use).
pub type JointVector = nalgebra::SVector<f64, DOF>;
/// A joint-space matrix (e.g. the mass matrix in kg·m²).
pub type JointMatrix = nalgebra::SMatrix<f64, DOF, DOF>;

/// Default planning acceleration limit in rad/s² (the paper's value, every joint).
pub const DEFAULT_ACCELERATION_LIMIT: f64 = 5.0;

/// Standard gravity in m/s² (the magnitude used by the reference values).
pub const STANDARD_GRAVITY: f64 = 9.81;

/// One revolute joint with its limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Joint {
    /// Pose of the joint frame in the parent link frame at `q = 0` (translation in m, rotation).
    pub origin: Isometry3<f64>,
    /// Rotation axis in the joint (child link) frame, unit length.
    pub axis: Vector3<f64>,
    /// Lower position limit in rad.
    pub lower: f64,
    /// Upper position limit in rad.
    pub upper: f64,
    /// Velocity limit (symmetric) in rad/s.
    pub velocity: f64,
    /// Torque limit (symmetric) in N·m.
    pub effort: f64,
    /// Acceleration limit (symmetric) for planning in rad/s²; defaults to 5.
    pub acceleration: f64,
}

/// Rigid-body parameters of one moving link.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Link {
    /// Mass in kg.
    pub mass: f64,
    /// Centre of mass in m, in the link frame.
    pub com: Vector3<f64>,
    /// Rotational inertia in kg·m² about the centre of mass, in link-frame axes.
    pub inertia: Matrix3<f64>,
}

impl Link {
    /// This link and `other` (given in the same frame) as one rigid body: masses add, the COM is
    /// the mass-weighted mean, inertias are shifted to it by the parallel-axis theorem. `other`
    /// may have a negative mass (and negated inertia) to remove a body lumped in before. `None`
    /// if the total mass is not positive or an input is not finite (no physical body).
    pub fn lumped_with(&self, other: &Link) -> Option<Link> {
        let finite = |l: &Link| {
            l.mass.is_finite() && l.com.iter().chain(l.inertia.iter()).all(|v| v.is_finite())
        };
        let mass = self.mass + other.mass;
        if !finite(self) || !finite(other) || mass <= 0.0 {
            return None;
        }
        let com = (self.com * self.mass + other.com * other.mass) / mass;
        let shift = |l: &Link| {
            let d = l.com - com;
            (Matrix3::identity() * d.dot(&d) - d * d.transpose()) * l.mass
        };
        Some(Link {
            mass,
            com,
            inertia: self.inertia + shift(self) + other.inertia + shift(other),
        })
    }
}

/// The serial chain: joints, the links they move, the flange and gravity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Model {
    /// Joints from base to tip; `joints[i]` moves `links[i]`.
    pub joints: [Joint; DOF],
    /// Moving links; `links[i]` is rigidly attached to the frame after `joints[i]`.
    pub links: [Link; DOF],
    /// Pose of the flange in the last joint frame (translation in m).
    pub flange: Isometry3<f64>,
    /// Gravitational acceleration in m/s², in the base frame (e.g. `(0, 0, −9.81)`).
    pub gravity: Vector3<f64>,
}

/// Degrees to rad, as a `const fn` so the built-in tables stay literal.
const fn deg(d: f64) -> f64 {
    d * (core::f64::consts::PI / 180.0)
}

/// A joint with identity origin rotation, origin translation `xyz` (m), `axis`, symmetric range
/// `range_deg` (°), velocity `vel_deg` (°/s) and torque `effort` (N·m).
fn iiwa_joint(xyz: [f64; 3], axis: [f64; 3], range_deg: f64, vel_deg: f64, effort: f64) -> Joint {
    let [x, y, z] = xyz;
    let [ax, ay, az] = axis;
    Joint {
        origin: Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::identity()),
        axis: Vector3::new(ax, ay, az),
        lower: -deg(range_deg),
        upper: deg(range_deg),
        velocity: deg(vel_deg),
        effort,
        acceleration: DEFAULT_ACCELERATION_LIMIT,
    }
}

/// A link from mass (kg), COM (m) and the URDF inertia entries (kg·m²) about the COM.
fn iiwa_link(mass: f64, com: [f64; 3], i: [f64; 6]) -> Link {
    let [cx, cy, cz] = com;
    let [ixx, ixy, ixz, iyy, iyz, izz] = i;
    Link {
        mass,
        com: Vector3::new(cx, cy, cz),
        inertia: Matrix3::new(ixx, ixy, ixz, ixy, iyy, iyz, ixz, iyz, izz),
    }
}

impl Model {
    /// The built-in KUKA LBR iiwa 14 R820: lbr-stack kinematics and CAD inertials
    /// (iiwa14-model.md §1a), datasheet limits (§1c), gravity `(0, 0, −9.81)` m/s².
    /// Base frame = `lbr_link_0`, flange = `lbr_link_ee` (1.306 m above the base at `q = 0`).
    pub fn iiwa14() -> Model {
        const Z: [f64; 3] = [0.0, 0.0, 1.0];
        const Y: [f64; 3] = [0.0, 1.0, 0.0];
        const NEG_Y: [f64; 3] = [0.0, -1.0, 0.0];
        Model {
            joints: [
                iiwa_joint([0.0, 0.0, 0.1475], Z, 170.0, 85.0, 320.0),
                iiwa_joint([0.0, -0.01, 0.2125], Y, 120.0, 85.0, 320.0),
                iiwa_joint([0.0, 0.01, 0.228], Z, 170.0, 100.0, 176.0),
                iiwa_joint([0.0, 0.0105, 0.192], NEG_Y, 120.0, 75.0, 176.0),
                iiwa_joint([0.0, -0.0105, 0.2075], Z, 170.0, 130.0, 110.0),
                iiwa_joint([0.0, -0.0707, 0.1925], Y, 120.0, 135.0, 40.0),
                iiwa_joint([0.0, 0.0707, 0.091], Z, 175.0, 135.0, 40.0),
            ],
            links: [
                iiwa_link(
                    5.289529,
                    [0.0, -0.033795, 0.132404],
                    [0.042462, 0.0, 0.0, 0.042838, 0.006341, 0.01587],
                ),
                iiwa_link(
                    5.688888,
                    [0.000136, 0.047548, 0.076322],
                    [0.055182, -3.3e-5, 5.6e-5, 0.053983, 0.010034, 0.016523],
                ),
                iiwa_link(
                    3.461245,
                    [0.0, 0.034913, 0.123108],
                    [0.02172, 0.0, 0.0, 0.02073, -0.003845, 0.007701],
                ),
                iiwa_link(
                    4.122995,
                    [0.0, -0.039793, 0.086944],
                    [0.03241, 0.0, 0.0, 0.030758, -0.006022, 0.009883],
                ),
                iiwa_link(
                    1.563756,
                    [0.0, -0.029824, 0.076267],
                    [0.008677, 0.0, 0.0, 0.007297, 0.002869, 0.003935],
                ),
                iiwa_link(
                    2.457878,
                    [0.0, 0.07102, 0.00495],
                    [0.007227, 0.0, 0.0, 0.006958, 0.000318, 0.004734],
                ),
                iiwa_link(
                    0.265331,
                    [3e-6, -2e-6, 0.013782],
                    [0.000175, 0.0, 0.0, 0.000175, 0.0, 0.000306],
                ),
            ],
            flange: Isometry3::from_parts(
                Translation3::new(0.0, 0.0, 0.035),
                UnitQuaternion::identity(),
            ),
            gravity: Vector3::new(0.0, 0.0, -STANDARD_GRAVITY),
        }
    }

    /// Lower position limits in rad.
    pub fn position_lower(&self) -> JointVector {
        JointVector::from_iterator(self.joints.iter().map(|j| j.lower))
    }

    /// Upper position limits in rad.
    pub fn position_upper(&self) -> JointVector {
        JointVector::from_iterator(self.joints.iter().map(|j| j.upper))
    }

    /// Velocity limits (symmetric) in rad/s.
    pub fn velocity_limits(&self) -> JointVector {
        JointVector::from_iterator(self.joints.iter().map(|j| j.velocity))
    }

    /// Torque limits (symmetric) in N·m.
    pub fn torque_limits(&self) -> JointVector {
        JointVector::from_iterator(self.joints.iter().map(|j| j.effort))
    }

    /// Planning acceleration limits (symmetric) in rad/s².
    pub fn acceleration_limits(&self) -> JointVector {
        JointVector::from_iterator(self.joints.iter().map(|j| j.acceleration))
    }

    /// The model with a payload rigidly attached to the flange (e.g. a grasped object).
    ///
    /// `mass_kg` in kg, `com_in_flange` in m in the flange frame, `inertia` in kg·m² about the
    /// payload's COM in flange axes. The payload is lumped into the last link (parallel-axis
    /// theorem). A negative mass removes a payload added before with the same arguments; if the
    /// last link's mass would not stay positive, or an input is not finite, the model is returned
    /// unchanged (it would not be a physical body).
    pub fn with_payload(
        &self,
        mass_kg: f64,
        com_in_flange: Vector3<f64>,
        inertia: Matrix3<f64>,
    ) -> Model {
        let mut out = *self;
        let Some(last) = out.links.last_mut() else {
            return out;
        };
        let r = self.flange.rotation.to_rotation_matrix();
        let payload = Link {
            mass: mass_kg,
            com: (self.flange * nalgebra::Point3::from(com_in_flange)).coords,
            // Removing a payload subtracts its inertia as well as its mass.
            inertia: r.matrix() * inertia * r.matrix().transpose() * mass_kg.signum(),
        };
        if let Some(l) = last.lumped_with(&payload) {
            *last = l;
        }
        out
    }
}

/// The shipped URDF of the iiwa 14 (`models/iiwa14.urdf` of the repository), embedded in every
/// binary so it works from any working directory.
#[cfg(feature = "std")]
pub const DEFAULT_URDF: &str = include_str!("../../models/iiwa14.urdf");

/// Where [`DEFAULT_URDF`] comes from, for help texts.
#[cfg(feature = "std")]
pub const DEFAULT_URDF_SOURCE: &str = "models/iiwa14.urdf, embedded in the binary";

/// The robot model from the embedded URDF (chain `lbr_link_0` → `lbr_link_ee`).
#[cfg(feature = "std")]
pub fn load_default() -> Result<Model, crate::urdf::UrdfError> {
    crate::urdf::load_str(
        DEFAULT_URDF,
        crate::urdf::DEFAULT_BASE_LINK,
        crate::urdf::DEFAULT_TIP_LINK,
    )
}

/// The robot model from the URDF file `path` when one is given (it wins), else from the
/// embedded default; chain `base_link` → `tip_link` either way.
#[cfg(feature = "std")]
pub fn load(
    path: Option<&std::path::Path>,
    base_link: &str,
    tip_link: &str,
) -> Result<Model, crate::urdf::UrdfError> {
    match path {
        Some(p) => crate::urdf::load_file(p, base_link, tip_link),
        None => crate::urdf::load_str(DEFAULT_URDF, base_link, tip_link),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iiwa14_limits_are_the_datasheet_values() {
        let m = Model::iiwa14();
        let tau = m.torque_limits();
        assert_eq!(
            tau.as_slice(),
            &[320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0]
        );
        assert!((m.velocity_limits()[0] - 1.48353).abs() < 1e-5);
        assert!((m.velocity_limits()[6] - 2.35619).abs() < 1e-5);
        assert!((m.position_upper()[6] - 3.05433).abs() < 1e-5);
        assert_eq!(m.position_lower(), -m.position_upper());
        assert_eq!(m.acceleration_limits(), JointVector::repeat(5.0));
        let total: f64 = m.links.iter().map(|l| l.mass).sum();
        // 29.90 kg with link_0 (7.050378 kg), which a fixed base does not need.
        assert!((total + 7.050378 - 29.90).abs() < 0.01, "{total}");
    }

    #[test]
    fn payload_adds_and_removes() {
        let m = Model::iiwa14();
        let i = Matrix3::from_diagonal(&Vector3::new(0.01, 0.02, 0.03));
        let c = Vector3::new(0.01, 0.0, 0.1);
        let p = m.with_payload(2.0, c, i);
        let last = p.links[6];
        assert!((last.mass - (0.265331 + 2.0)).abs() < 1e-12);
        // COM of the payload is at z = 0.035 + 0.1 in link 7.
        let expect_z = (0.265331 * 0.013782 + 2.0 * 0.135) / last.mass;
        assert!((last.com.z - expect_z).abs() < 1e-12);
        let back = p.with_payload(-2.0, c, i);
        assert!((back.links[6].inertia - m.links[6].inertia).norm() < 1e-12);
        assert!((back.links[6].com - m.links[6].com).norm() < 1e-12);
        assert_eq!(m.with_payload(f64::NAN, c, i), m);
        assert_eq!(m.with_payload(-5.0, c, i), m);
    }

    #[cfg(feature = "std")]
    #[test]
    fn embedded_urdf_is_the_shipped_file() {
        let file = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/iiwa14.urdf");
        let from_file = crate::urdf::load_file(
            file,
            crate::urdf::DEFAULT_BASE_LINK,
            crate::urdf::DEFAULT_TIP_LINK,
        )
        .unwrap();
        assert_eq!(load_default().unwrap(), from_file);
        let given = load(
            Some(std::path::Path::new(file)),
            crate::urdf::DEFAULT_BASE_LINK,
            crate::urdf::DEFAULT_TIP_LINK,
        )
        .unwrap();
        assert_eq!(given, from_file);
        assert!(load(
            Some(std::path::Path::new("no/such.urdf")),
            crate::urdf::DEFAULT_BASE_LINK,
            crate::urdf::DEFAULT_TIP_LINK
        )
        .is_err());
    }
}
