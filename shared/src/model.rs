//! Robot model of the KUKA LBR iiwa 14 R820 (filled in by the model issue).

/// Number of joints of the iiwa.
pub const DOF: usize = 7;
/// A joint-space vector (rad, rad/s, rad/s², N·m depending on use).
pub type JointVector = nalgebra::SVector<f64, DOF>;
/// A joint-space matrix (e.g. the mass matrix in kg·m²).
pub type JointMatrix = nalgebra::SMatrix<f64, DOF, DOF>;

/// Placeholder; replaced by the full model.
#[derive(Clone, Copy, Debug)]
pub struct Model;
