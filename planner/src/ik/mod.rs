//! Analytic inverse kinematics of the KUKA LBR iiwa 14 R820 (a spherical–revolute–spherical arm)
//! parametrised by the arm angle ψ and the global configuration flags (GC2, GC4, GC6).
//!
//! Follows `docs/iiwa14-model.md` §2 (classic DH table, link lengths) and §3 (Shimizu 2008 /
//! Faria 2018: wrist centre, elbow, virtual reference arm with `q3 = 0`, shoulder and wrist
//! coefficient matrices `R03 = As sinψ + Bs cosψ + Cs`, `R47 = Aw sinψ + Bw cosψ + Cw`).
//! Symbols follow that section (`p_sw`, `as_`, `bs`, `cs`, `aw`, `bw`, `cw`).
//!
//! Guarantees:
//! - [`solve`] returns a configuration whose DH flange pose equals the requested pose to ~1e-12
//!   (tested to 1e-10 over random q) and that lies inside the joint limits, or a typed
//!   [`IkError`]; nothing here panics on input (non-finite input gives [`IkError::NonFinite`]).
//! - [`arm_angle`] is the exact inverse of [`solve`]: `solve(fk(q), Gc::of(q), arm_angle(q).1)`
//!   gives back `q` (tested to 1e-9).
//! - [`feasible_psi`] returns the joint-limit-feasible ψ intervals of one GC branch (module
//!   [`psi`]); [`nearest`] the least-squares nearest solution over all branches (module
//!   [`nearest`](mod@nearest)).
//!
//! Cost (release, 2-core VM, see `benches/ik.rs`): one `(GC, ψ)` solve well under 1 µs.
//! Nothing in this module allocates.

mod nearest;
mod psi;

pub use nearest::{nearest, IkSolution};
pub use psi::{feasible_psi, feasible_psi_all, PsiInterval, PsiIntervals, PSI_INTERVALS_CAPACITY};

use core::f64::consts::{FRAC_PI_2, PI};
use lbrgrasp_shared::model::{JointVector, Model, DOF};
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

/// Base → shoulder (A1 base to the A2 axis) in m.
pub const D_BS: f64 = 0.36;
/// Shoulder → elbow in m.
pub const D_SE: f64 = 0.42;
/// Elbow → wrist in m.
pub const D_EW: f64 = 0.40;
/// Wrist → flange in m.
pub const D_WF: f64 = 0.126;

/// DH twist angles α_i in rad (iiwa14-model.md §2, `a_i = 0`, `θ_i = q_i`).
const DH_ALPHA: [f64; DOF] = [
    -FRAC_PI_2, FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2, 0.0,
];
/// DH offsets d_i in m.
const DH_D: [f64; DOF] = [D_BS, 0.0, D_SE, 0.0, D_EW, 0.0, D_WF];

/// Below this |q4| (rad) the elbow counts as stretched: the arm angle is undefined.
const ELBOW_SINGULAR_RAD: f64 = 1e-7;
/// Below this distance (m) of the wrist centre from the A1 axis the reference plane degenerates.
const SHOULDER_SINGULAR_M: f64 = 1e-9;
/// Tolerance on `cos q4` beyond ±1 that is still taken as the boundary of the workspace.
const REACH_TOL: f64 = 1e-12;

/// Why a pose is out of reach.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Reach {
    /// The wrist centre is farther from the shoulder than `d_se + d_ew`.
    #[error("wrist centre beyond the stretched arm")]
    TooFar,
    /// The elbow angle this pose needs exceeds the A4 limit.
    #[error("elbow angle beyond the A4 limit")]
    ElbowLimit,
}

/// Which singularity makes a pose or ψ unusable.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Singularity {
    /// The wrist centre lies on the A1 axis: the reference plane (and ψ) is undefined.
    #[error("wrist centre on the A1 axis")]
    WristOnA1Axis,
    /// `q4 = 0`: the arm is stretched, the S-E-W plane is undefined.
    #[error("stretched elbow (q4 = 0)")]
    StretchedElbow,
    /// `q2 = 0` at this ψ: A1 and A3 align, q1 and q3 are not separable.
    #[error("shoulder singular (q2 = 0) at this arm angle")]
    Shoulder,
    /// `q6 = 0` at this ψ: A5 and A7 align, q5 and q7 are not separable.
    #[error("wrist singular (q6 = 0) at this arm angle")]
    Wrist,
}

/// Typed failure of the IK.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum IkError {
    /// The pose cannot be reached by any configuration.
    #[error("pose unreachable: {0}")]
    Unreachable(Reach),
    /// The pose (or this ψ) is singular.
    #[error("singular: {0}")]
    Singular(Singularity),
    /// No arm angle of any allowed branch keeps all joints inside their limits.
    #[error("no joint-limit-feasible arm angle")]
    NoFeasiblePsi,
    /// The solution at this (GC, ψ) violates the limit of the joint with this 0-based index.
    #[error("joint A{} outside its limits", .0 + 1)]
    JointLimit(usize),
    /// An input (pose, TCP, ψ or seed) is NaN or infinite.
    #[error("non-finite input")]
    NonFinite,
}

/// Global configuration flags `GC_k = sign(q_k)` for k = 2, 4, 6 (each +1 or −1; `q_k = 0`
/// counts as +1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Gc {
    gc2: i8,
    gc4: i8,
    gc6: i8,
}

impl Gc {
    /// All eight branches, in the order (+,+,+), (+,+,−), (+,−,+), … of `srs-ik-check.txt`.
    pub const ALL: [Gc; 8] = [
        Gc::from_bits(1, 1, 1),
        Gc::from_bits(1, 1, -1),
        Gc::from_bits(1, -1, 1),
        Gc::from_bits(1, -1, -1),
        Gc::from_bits(-1, 1, 1),
        Gc::from_bits(-1, 1, -1),
        Gc::from_bits(-1, -1, 1),
        Gc::from_bits(-1, -1, -1),
    ];

    const fn from_bits(gc2: i8, gc4: i8, gc6: i8) -> Gc {
        Gc { gc2, gc4, gc6 }
    }

    /// The flags from three signs; `None` unless each is +1 or −1.
    pub fn new(gc2: i8, gc4: i8, gc6: i8) -> Option<Gc> {
        let ok = |s: i8| s == 1 || s == -1;
        (ok(gc2) && ok(gc4) && ok(gc6)).then_some(Gc { gc2, gc4, gc6 })
    }

    /// The branch of configuration `q` (rad).
    pub fn of(q: &JointVector) -> Gc {
        let s = |v: f64| if v < 0.0 { -1 } else { 1 };
        Gc {
            gc2: s(q[1]),
            gc4: s(q[3]),
            gc6: s(q[5]),
        }
    }

    /// `[GC2, GC4, GC6]`.
    pub fn as_array(self) -> [i8; 3] {
        [self.gc2, self.gc4, self.gc6]
    }

    fn s2(self) -> f64 {
        f64::from(self.gc2)
    }
    fn s4(self) -> f64 {
        f64::from(self.gc4)
    }
    fn s6(self) -> f64 {
        f64::from(self.gc6)
    }
}

/// Joint position limits used by the IK, in rad.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Lower limits in rad.
    pub lower: JointVector,
    /// Upper limits in rad.
    pub upper: JointVector,
}

impl Limits {
    /// The datasheet ranges of [`Model::iiwa14`].
    pub fn iiwa14() -> Limits {
        // Built once: the model constructor is far more expensive than one IK solve.
        static LIMITS: std::sync::OnceLock<Limits> = std::sync::OnceLock::new();
        *LIMITS.get_or_init(|| {
            let m = Model::iiwa14();
            Limits {
                lower: m.position_lower(),
                upper: m.position_upper(),
            }
        })
    }

    /// Whether every joint of `q` is inside `[lower, upper]`.
    pub fn contains(&self, q: &JointVector) -> bool {
        q.iter()
            .zip(self.lower.iter().zip(self.upper.iter()))
            .all(|(v, (lo, hi))| *v >= *lo && *v <= *hi)
    }
}

/// Rotation of one DH link `Rot_z(θ) · Rot_x(α)`.
#[inline]
fn rot_dh(theta: f64, alpha: f64) -> Matrix3<f64> {
    let (s, c) = theta.sin_cos();
    let (sa, ca) = alpha.sin_cos();
    Matrix3::new(c, -s * ca, s * sa, s, c * ca, -c * sa, 0.0, sa, ca)
}

/// Frames of the DH chain: `frames[i]` is the pose of DH frame `i` in the base (frame 0 = base,
/// frame 7 = flange). Positions in m.
pub fn dh_frames(q: &JointVector) -> [(Matrix3<f64>, Vector3<f64>); DOF + 1] {
    let mut out = [(Matrix3::identity(), Vector3::zeros()); DOF + 1];
    let mut r = Matrix3::identity();
    let mut p = Vector3::zeros();
    for (i, ((qi, alpha), d)) in q.iter().zip(DH_ALPHA.iter()).zip(DH_D.iter()).enumerate() {
        // A_i = Rot_z(θ) Trans_z(d) Rot_x(α): the offset d is along the new z before the twist.
        p += r.column(2) * *d;
        r *= rot_dh(*qi, *alpha);
        if let Some(slot) = out.get_mut(i + 1) {
            *slot = (r, p);
        }
    }
    out
}

/// Flange pose of the DH chain (the same frame as the URDF flange `lbr_link_ee`), m.
pub fn fk(q: &JointVector) -> Isometry3<f64> {
    let (r, p) = dh_frames(q)[DOF];
    iso(&r, &p)
}

fn iso(r: &Matrix3<f64>, p: &Vector3<f64>) -> Isometry3<f64> {
    // `r` is a product of exact rotations, orthonormal to rounding: the closed-form conversion.
    // (`UnitQuaternion::from_matrix` iterates from the identity and, for rotations by about π —
    // every top-down TCP is one — can converge to a wrong rotation: a 1e-16 rad change of A3
    // and A5 flipped the flange z axis up, the TCP 0.3 m off.)
    let rot = UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(*r));
    Isometry3::from_parts(Translation3::from(*p), rot)
}

/// Height (base z, m) of the point `offset` (m, flange frame) and its gradient with respect to q
/// (m/rad), from the DH chain. Used for the table-plane constraint of the MPC.
pub fn point_height_and_gradient(q: &JointVector, offset: &Vector3<f64>) -> (f64, JointVector) {
    let frames = dh_frames(q);
    let (r7, p7) = frames[DOF];
    let p = p7 + r7 * offset;
    let mut grad = JointVector::zeros();
    // Revolute joint i turns about z_{i-1} through o_{i-1}: ∂p/∂q_i = z_{i-1} × (p − o_{i-1}).
    for (g, (r, o)) in grad.iter_mut().zip(frames.iter()) {
        *g = r.column(2).cross(&(p - o)).z;
    }
    (p.z, grad)
}

fn skew(u: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -u.z, u.y, u.z, 0.0, -u.x, -u.y, u.x, 0.0)
}

/// `a sinψ + b cosψ + c`: the form every shoulder/wrist quantity takes in ψ.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Trig {
    pub a: f64,
    pub b: f64,
    pub c: f64,
}

impl Trig {
    #[inline]
    pub fn eval(&self, s: f64, c: f64) -> f64 {
        self.a * s + self.b * c + self.c
    }
    fn of(a: &Matrix3<f64>, b: &Matrix3<f64>, c: &Matrix3<f64>, i: usize, j: usize) -> Trig {
        Trig {
            a: a[(i, j)],
            b: b[(i, j)],
            c: c[(i, j)],
        }
    }
    fn scaled(self, k: f64) -> Trig {
        Trig {
            a: self.a * k,
            b: self.b * k,
            c: self.c * k,
        }
    }
}

/// The ψ-independent part of the IK of one pose for one elbow sign (GC4): `q4` and the entries
/// of the shoulder/wrist coefficient matrices the joint formulas use.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ElbowBranch {
    pub q4: f64,
    /// R03[1,1], R03[0,1], R03[2,1], R03[2,2], R03[2,0].
    pub sh: [Trig; 5],
    /// R47[1,2], R47[0,2], R47[2,2], R47[2,1], R47[2,0].
    pub wr: [Trig; 5],
}

/// One joint as a function of ψ for a fixed GC (iiwa14-model.md §3, "tan-type", "cos-type").
#[derive(Clone, Copy, Debug)]
pub(crate) enum JointFn {
    /// `θ = atan2(n(ψ), d(ψ))`.
    Tan { n: Trig, d: Trig },
    /// `θ = sign · acos(k(ψ))`.
    Cos { k: Trig, sign: f64 },
}

impl JointFn {
    #[inline]
    pub fn eval(&self, s: f64, c: f64) -> f64 {
        match self {
            JointFn::Tan { n, d } => n.eval(s, c).atan2(d.eval(s, c)),
            JointFn::Cos { k, sign } => sign * k.eval(s, c).clamp(-1.0, 1.0).acos(),
        }
    }
}

impl ElbowBranch {
    /// The six ψ-dependent joints (A1, A2, A3, A5, A6, A7) of branch `gc`.
    pub fn joint_fns(&self, gc: Gc) -> [JointFn; 6] {
        let (g2, g6) = (gc.s2(), gc.s6());
        let [r11, r01, r21, r22, r20] = self.sh;
        let [w12, w02, w22, w21, w20] = self.wr;
        [
            JointFn::Tan {
                n: r11.scaled(g2),
                d: r01.scaled(g2),
            },
            JointFn::Cos { k: r21, sign: g2 },
            JointFn::Tan {
                n: r22.scaled(-g2),
                d: r20.scaled(-g2),
            },
            JointFn::Tan {
                n: w12.scaled(g6),
                d: w02.scaled(g6),
            },
            JointFn::Cos { k: w22, sign: g6 },
            JointFn::Tan {
                n: w21.scaled(g6),
                d: w20.scaled(-g6),
            },
        ]
    }
}

/// The ψ-independent IK data of one flange pose: both elbow branches.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PoseCoeffs {
    /// Index 0: GC4 = +1, index 1: GC4 = −1.
    pub elbow: [ElbowBranch; 2],
}

impl PoseCoeffs {
    pub fn branch(&self, gc: Gc) -> &ElbowBranch {
        if gc.gc4 > 0 {
            &self.elbow[0]
        } else {
            &self.elbow[1]
        }
    }

    /// Steps 1–6 of iiwa14-model.md §3 for a flange pose (m).
    pub fn new(flange: &Isometry3<f64>, limits: &Limits) -> Result<PoseCoeffs, IkError> {
        let r07 = flange.rotation.to_rotation_matrix().into_inner();
        let p07 = flange.translation.vector;
        if !(r07.iter().all(|v| v.is_finite()) && p07.iter().all(|v| v.is_finite())) {
            return Err(IkError::NonFinite);
        }
        let p_sw = p07 - Vector3::new(0.0, 0.0, D_BS) - r07.column(2) * D_WF;
        let n2 = p_sw.norm_squared();
        let n = n2.sqrt();
        let cos4 = (n2 - D_SE * D_SE - D_EW * D_EW) / (2.0 * D_SE * D_EW);
        if cos4 > 1.0 + REACH_TOL {
            return Err(IkError::Unreachable(Reach::TooFar));
        }
        let q4abs = cos4.clamp(-1.0, 1.0).acos();
        if q4abs < ELBOW_SINGULAR_RAD {
            return Err(IkError::Singular(Singularity::StretchedElbow));
        }
        let rxy = p_sw.x.hypot(p_sw.y);
        if rxy < SHOULDER_SINGULAR_M {
            return Err(IkError::Singular(Singularity::WristOnA1Axis));
        }
        // Both signs of q4 must be inside the (symmetric) A4 range for either branch to exist.
        if q4abs > limits.upper[3] && -q4abs < limits.lower[3] {
            return Err(IkError::Unreachable(Reach::ElbowLimit));
        }
        let u = p_sw / n;
        let ux = skew(&u);
        let q1v = p_sw.y.atan2(p_sw.x);
        let phi = ((D_SE * D_SE + n2 - D_EW * D_EW) / (2.0 * D_SE * n))
            .clamp(-1.0, 1.0)
            .acos();
        let elbow = |gc4: f64| {
            let q4 = gc4 * q4abs;
            // The virtual arm (q3 = 0) puts the wrist on p_sw: tilt by the S-W direction and
            // back by the shoulder angle of the S-E-W triangle on the side of the elbow sign.
            let q2v = rxy.atan2(p_sw.z) + gc4 * phi;
            let r03v =
                rot_dh(q1v, DH_ALPHA[0]) * rot_dh(q2v, DH_ALPHA[1]) * rot_dh(0.0, DH_ALPHA[2]);
            let as_ = ux * r03v;
            let bs = -(ux * ux) * r03v;
            let cs = u * u.transpose() * r03v;
            let r34t = rot_dh(q4, DH_ALPHA[3]).transpose();
            let aw = r34t * as_.transpose() * r07;
            let bw = r34t * bs.transpose() * r07;
            let cw = r34t * cs.transpose() * r07;
            let sh = [(1, 1), (0, 1), (2, 1), (2, 2), (2, 0)]
                .map(|(i, j)| Trig::of(&as_, &bs, &cs, i, j));
            let wr = [(1, 2), (0, 2), (2, 2), (2, 1), (2, 0)]
                .map(|(i, j)| Trig::of(&aw, &bw, &cw, i, j));
            ElbowBranch { q4, sh, wr }
        };
        Ok(PoseCoeffs {
            elbow: [elbow(1.0), elbow(-1.0)],
        })
    }

    /// Step 5 and 7: the configuration of branch `gc` at arm angle `psi` (rad), limits unchecked.
    pub fn joints(&self, gc: Gc, psi: f64) -> Result<JointVector, IkError> {
        let br = self.branch(gc);
        let (s, c) = psi.sin_cos();
        let (g2, g6) = (gc.s2(), gc.s6());
        let [r11, r01, r21, r22, r20] = br.sh.map(|t| t.eval(s, c));
        let [w12, w02, w22, w21, w20] = br.wr.map(|t| t.eval(s, c));
        // With q2 = 0 (q6 = 0) the pair (q1, q3) ((q5, q7)) is indeterminate: both atan2 arguments vanish.
        if r22.hypot(r20) < 1e-10 || r11.hypot(r01) < 1e-10 {
            return Err(IkError::Singular(Singularity::Shoulder));
        }
        if w12.hypot(w02) < 1e-10 || w21.hypot(w20) < 1e-10 {
            return Err(IkError::Singular(Singularity::Wrist));
        }
        Ok(JointVector::from([
            (g2 * r11).atan2(g2 * r01),
            g2 * r21.clamp(-1.0, 1.0).acos(),
            (-g2 * r22).atan2(-g2 * r20),
            br.q4,
            (g6 * w12).atan2(g6 * w02),
            g6 * w22.clamp(-1.0, 1.0).acos(),
            (g6 * w21).atan2(-g6 * w20),
        ]))
    }
}

/// The flange pose of a TCP pose: `flange = pose · tcp⁻¹` (tcp = TCP in the flange frame, m).
fn flange_of(pose: &Isometry3<f64>, tcp: &Isometry3<f64>) -> Isometry3<f64> {
    pose * tcp.inverse()
}

/// The configuration of branch `gc` at arm angle `psi` (rad) that puts the TCP (`tcp` = TCP pose
/// in the flange frame) at `pose` (base frame, m). Errors if unreachable, singular, non-finite or
/// outside `limits`. Never allocates; ~0.3 µs.
pub fn solve_with(
    pose: &Isometry3<f64>,
    tcp: &Isometry3<f64>,
    gc: Gc,
    psi: f64,
    limits: &Limits,
) -> Result<JointVector, IkError> {
    if !psi.is_finite() {
        return Err(IkError::NonFinite);
    }
    let coeffs = PoseCoeffs::new(&flange_of(pose, tcp), limits)?;
    let q = coeffs.joints(gc, psi)?;
    check_limits(&q, limits)?;
    Ok(q)
}

/// [`solve_with`] under the datasheet limits.
pub fn solve(
    pose: &Isometry3<f64>,
    tcp: &Isometry3<f64>,
    gc: Gc,
    psi: f64,
) -> Result<JointVector, IkError> {
    solve_with(pose, tcp, gc, psi, &Limits::iiwa14())
}

pub(crate) fn check_limits(q: &JointVector, limits: &Limits) -> Result<(), IkError> {
    match q
        .iter()
        .zip(limits.lower.iter().zip(limits.upper.iter()))
        .position(|(v, (lo, hi))| !(*v >= *lo && *v <= *hi))
    {
        Some(j) => Err(IkError::JointLimit(j)),
        None => Ok(()),
    }
}

/// All solutions (up to one per GC) at arm angle `psi` (rad) that respect the datasheet limits.
/// Errors only if the pose itself is unreachable, singular or non-finite.
pub fn solve_all(
    pose: &Isometry3<f64>,
    tcp: &Isometry3<f64>,
    psi: f64,
) -> Result<heapless::Vec<IkSolution, 8>, IkError> {
    if !psi.is_finite() {
        return Err(IkError::NonFinite);
    }
    let limits = Limits::iiwa14();
    let coeffs = PoseCoeffs::new(&flange_of(pose, tcp), &limits)?;
    let mut out = heapless::Vec::new();
    for gc in Gc::ALL {
        if let Ok(q) = coeffs.joints(gc, psi) {
            if limits.contains(&q) {
                // Capacity 8 = |Gc::ALL|, so the push cannot fail.
                let _ = out.push(IkSolution { q, gc, psi });
            }
        }
    }
    Ok(out)
}

/// The forward map `q → (GC, ψ)` (iiwa14-model.md §3 step 8): the branch and the rotation `ψ`
/// (rad, in (−π, π]) of the S-E-W plane about the shoulder→wrist axis, measured from the
/// reference arm with `q3 = 0`. Errors at the stretched elbow and with the wrist on the A1 axis.
pub fn arm_angle(q: &JointVector) -> Result<(Gc, f64), IkError> {
    if !q.iter().all(|v| v.is_finite()) {
        return Err(IkError::NonFinite);
    }
    let gc = Gc::of(q);
    let frames = dh_frames(q);
    let (r3, _) = frames[3];
    let (_, p_w) = frames[5];
    let p_sw = p_w - Vector3::new(0.0, 0.0, D_BS);
    if q[3].abs() < ELBOW_SINGULAR_RAD {
        return Err(IkError::Singular(Singularity::StretchedElbow));
    }
    let rxy = p_sw.x.hypot(p_sw.y);
    if rxy < SHOULDER_SINGULAR_M {
        return Err(IkError::Singular(Singularity::WristOnA1Axis));
    }
    let n2 = p_sw.norm_squared();
    let n = n2.sqrt();
    let u = p_sw / n;
    let phi = ((D_SE * D_SE + n2 - D_EW * D_EW) / (2.0 * D_SE * n))
        .clamp(-1.0, 1.0)
        .acos();
    let q2v = rxy.atan2(p_sw.z) + gc.s4() * phi;
    let r03v = rot_dh(p_sw.y.atan2(p_sw.x), DH_ALPHA[0])
        * rot_dh(q2v, DH_ALPHA[1])
        * rot_dh(0.0, DH_ALPHA[2]);
    // R03 = Rot_u(ψ) R03v, so Rot_u(ψ) = R03 R03vᵀ: read ψ off its trace and its axial vector.
    let rot = r3 * r03v.transpose();
    let cos_psi = 0.5 * (rot.trace() - 1.0);
    let axial = Vector3::new(
        rot[(2, 1)] - rot[(1, 2)],
        rot[(0, 2)] - rot[(2, 0)],
        rot[(1, 0)] - rot[(0, 1)],
    );
    let sin_psi = 0.5 * axial.dot(&u);
    Ok((gc, sin_psi.atan2(cos_psi)))
}

/// Wrap an angle (rad) into [−π, π).
pub(crate) fn wrap(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w >= PI {
        w - 2.0 * PI
    } else {
        w
    }
}

#[cfg(test)]
mod tests;
