//! Kinematics and rigid-body dynamics of a serial chain of revolute joints ([`Model`]).
//!
//! Algorithms and references (equations of motion `τ = M(q) q̈ + C(q, q̇) q̇ + g(q)`):
//! - [`forward_kinematics`], [`flange_pose`]: product of the URDF joint transforms
//!   (Siciliano et al., *Robotics*, 2009, §2.9).
//! - [`jacobian`]: geometric Jacobian at the flange origin in the base frame, rows `[v; ω]`,
//!   column `i` = `[z_i × (p − o_i); z_i]` (Siciliano §3.1.3).
//! - [`rnea`], [`coriolis`], [`gravity`]: recursive Newton–Euler in link coordinates with gravity
//!   as a base acceleration (Featherstone, *Rigid Body Dynamics Algorithms*, 2008, §5.3, in the
//!   3+3 vector form of Siciliano §7.5 / Craig §6.5). [`gravity`] is RNEA with `q̇ = q̈ = 0`
//!   specialised: only rotations of `g` and one backward pass.
//! - [`mass_matrix`]: composite-rigid-body algorithm (Featherstone §6.2) in base coordinates,
//!   composite inertias as (mass, first moment, rotational inertia about the base origin)
//!   instead of 6×6 matrices.
//! - [`coriolis_matrix`]: the Christoffel-consistent factorisation of Echeandia & Wensing,
//!   "Numerical methods to compute the Coriolis matrix and Christoffel symbols for rigid-body
//!   systems", J. Comput. Nonlinear Dynam. 16(9), 2021: `C = Σ_k J_kᵀ (I_k J̇_k + B_k J_k)` with
//!   `B(v) = ½ (v×* I + (I v)×̄* − I v×)`, which makes `Ṁ − 2C` skew-symmetric.
//! - [`forward_dynamics`]: `q̈ = M⁻¹ (τ − C q̇ − g)` by Cholesky of the CRBA mass matrix
//!   (Featherstone §6.5).
//!
//! Guarantees: every function is `no_std`, allocation-free (a counting-allocator test proves it)
//! and free of panics and unchecked indexing; all arrays are fixed size. Units: q in rad, q̇ in
//! rad/s, q̈ in rad/s², τ in N·m, positions in m, M in kg·m² (rows of revolute joints).
//! Cost per call on the 2-core development VM (release, best of 400 × 2000 calls on an idle
//! moment; `benches/dynamics.rs` gives criterion medians, which rise 2–3× while other builds
//! share the cores): RNEA ≈ 0.28 µs, CRBA ≈ 0.34 µs, gravity ≈ 0.17 µs, Coriolis vector
//! ≈ 0.28 µs, Coriolis matrix ≈ 1.3 µs, forward dynamics ≈ 0.65 µs, FK ≈ 0.18 µs, Jacobian
//! ≈ 0.25 µs. About a third of RNEA and half of gravity is the seven `sin_cos` calls; a
//! branch-free polynomial `sin_cos` and elementary-rotation special cases were tried and measured
//! slower than these dense fixed-size products.

use nalgebra::{Isometry3, Matrix3, Quaternion, SMatrix, Translation3, UnitQuaternion, Vector3};

use crate::model::{Joint, JointMatrix, JointVector, Link, Model, DOF};

/// `(sin x, cos x)`: the platform's libm with `std`, the portable `libm` crate without.
#[inline(always)]
fn sin_cos(x: f64) -> (f64, f64) {
    #[cfg(feature = "std")]
    {
        x.sin_cos()
    }
    #[cfg(not(feature = "std"))]
    {
        libm::sincos(x)
    }
}

/// Transform of link frame `i + 1` in link frame `i` at joint angle `q`: rotation `r` and
/// translation `p` (m). The joint axis passes through the child frame's origin.
#[derive(Clone, Copy)]
struct Local {
    r: Matrix3<f64>,
    p: Vector3<f64>,
}

/// Rotation by `q` (rad) about the unit axis `a` (Rodrigues: `c 𝟙 + s [a]× + (1 − c) a aᵀ`).
#[inline(always)]
fn axis_rotation(a: &Vector3<f64>, q: f64) -> Matrix3<f64> {
    let (s, c) = sin_cos(q);
    let t = 1.0 - c;
    let (x, y, z) = (a.x, a.y, a.z);
    let (txy, txz, tyz) = (t * x * y, t * x * z, t * y * z);
    Matrix3::new(
        c + t * x * x,
        txy - s * z,
        txz + s * y,
        txy + s * z,
        c + t * y * y,
        tyz - s * x,
        txz - s * y,
        tyz + s * x,
        c + t * z * z,
    )
}

#[inline(always)]
fn local(j: &Joint, q: f64) -> Local {
    let rq = axis_rotation(&j.axis, q);
    let o = &j.origin.rotation;
    // URDF chains usually have unrotated joint frames (the iiwa's all are): skip the product then.
    let r = if o.i == 0.0 && o.j == 0.0 && o.k == 0.0 {
        rq
    } else {
        o.to_rotation_matrix().matrix() * rq
    };
    Local {
        r,
        p: j.origin.translation.vector,
    }
}

#[inline(always)]
fn locals(m: &Model, q: &JointVector) -> [Local; DOF] {
    let mut out = [Local {
        r: Matrix3::identity(),
        p: Vector3::zeros(),
    }; DOF];
    for ((o, j), &qi) in out.iter_mut().zip(m.joints.iter()).zip(q.iter()) {
        *o = local(j, qi);
    }
    out
}

/// The joint rotation as an isometry (quaternion from the half angle).
#[inline(always)]
fn axis_isometry(a: &Vector3<f64>, q: f64) -> Isometry3<f64> {
    let (s, c) = sin_cos(0.5 * q);
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::new_unchecked(Quaternion::new(c, s * a.x, s * a.y, s * a.z)),
    )
}

/// Frames of links 1..=7 in the base frame (at their joints), then the flange.
pub fn forward_kinematics(m: &Model, q: &JointVector) -> [Isometry3<f64>; DOF + 1] {
    let mut out = [Isometry3::identity(); DOF + 1];
    let mut t = Isometry3::identity();
    for ((o, j), &qi) in out.iter_mut().zip(m.joints.iter()).zip(q.iter()) {
        t = t * j.origin * axis_isometry(&j.axis, qi);
        *o = t;
    }
    if let Some(last) = out.last_mut() {
        *last = t * m.flange;
    }
    out
}

/// Pose of the flange in the base frame (translation in m).
pub fn flange_pose(m: &Model, q: &JointVector) -> Isometry3<f64> {
    let mut t = Isometry3::identity();
    for (j, &qi) in m.joints.iter().zip(q.iter()) {
        t = t * j.origin * axis_isometry(&j.axis, qi);
    }
    t * m.flange
}

/// Geometric Jacobian of the flange origin in the base frame: rows `[v (m/s); ω (rad/s)]` per
/// unit joint rate (rad/s).
pub fn jacobian(m: &Model, q: &JointVector) -> SMatrix<f64, 6, DOF> {
    let frames = forward_kinematics(m, q);
    let p = frames
        .last()
        .map_or_else(Vector3::zeros, |f| f.translation.vector);
    let mut jac = SMatrix::<f64, 6, DOF>::zeros();
    for ((mut col, f), j) in jac
        .column_iter_mut()
        .zip(frames.iter())
        .zip(m.joints.iter())
    {
        let z = f.rotation * j.axis;
        let v = z.cross(&(p - f.translation.vector));
        col.copy_from(&nalgebra::Vector6::new(v.x, v.y, v.z, z.x, z.y, z.z));
    }
    jac
}

/// Spatial force on one link in its own frame: force `f` (N) and moment `n` about the link
/// origin (N·m).
#[derive(Clone, Copy)]
struct Wrench {
    f: Vector3<f64>,
    n: Vector3<f64>,
}

const ZERO_WRENCH: Wrench = Wrench {
    f: Vector3::new(0.0, 0.0, 0.0),
    n: Vector3::new(0.0, 0.0, 0.0),
};

/// Backward pass of RNEA: accumulates the link wrenches from the tip and projects on the axes.
#[inline(always)]
fn backward(m: &Model, xf: &[Local; DOF], w: &[Wrench; DOF]) -> JointVector {
    let mut tau = JointVector::zeros();
    // The wrench transmitted by the child joint, already in this link's frame.
    let mut from_child = ZERO_WRENCH;
    // Zip of reversed iterators rather than a reversed zip: the latter goes through
    // `Zip::next_back`, which the compiler did not inline (measured).
    for (((t, j), x), wi) in tau
        .iter_mut()
        .rev()
        .zip(m.joints.iter().rev())
        .zip(xf.iter().rev())
        .zip(w.iter().rev())
    {
        let f = wi.f + from_child.f;
        let n = wi.n + from_child.n;
        *t = j.axis.dot(&n);
        let rf = x.r * f;
        from_child = Wrench {
            f: rf,
            n: x.r * n + x.p.cross(&rf),
        };
    }
    tau
}

/// RNEA with gravity `g` (m/s², base frame); `qdd = None` means zero accelerations.
#[inline(always)]
fn rnea_with(
    m: &Model,
    xf: &[Local; DOF],
    qd: &JointVector,
    qdd: Option<&JointVector>,
    g: &Vector3<f64>,
) -> JointVector {
    let mut w = [ZERO_WRENCH; DOF];
    // Angular velocity (rad/s), angular acceleration (rad/s²) and linear acceleration of the
    // frame origin (m/s², gravity included as a fictitious base acceleration −g), own frame.
    let mut omega = Vector3::zeros();
    let mut alpha = Vector3::zeros();
    let mut acc = -g;
    let zero = JointVector::zeros();
    let qdd = qdd.unwrap_or(&zero);
    for (((((wi, x), j), l), &v), &a) in w
        .iter_mut()
        .zip(xf.iter())
        .zip(m.joints.iter())
        .zip(m.links.iter())
        .zip(qd.iter())
        .zip(qdd.iter())
    {
        let rt = x.r.transpose();
        acc = rt * (acc + alpha.cross(&x.p) + omega.cross(&omega.cross(&x.p)));
        let spin = j.axis * v;
        omega = rt * omega + spin;
        alpha = rt * alpha + j.axis * a + omega.cross(&spin);
        *wi = link_wrench(l, &omega, &alpha, &acc);
    }
    backward(m, xf, &w)
}

/// Newton–Euler of one link: force and moment about the link origin needed for the motion.
#[inline(always)]
fn link_wrench(l: &Link, omega: &Vector3<f64>, alpha: &Vector3<f64>, acc: &Vector3<f64>) -> Wrench {
    let c = &l.com;
    let acc_c = acc + alpha.cross(c) + omega.cross(&omega.cross(c));
    let f = acc_c * l.mass;
    let n = l.inertia * alpha + omega.cross(&(l.inertia * omega)) + c.cross(&f);
    Wrench { f, n }
}

/// Inverse dynamics `τ = M(q) q̈ + C(q, q̇) q̇ + g(q)` in N·m (RNEA). Never allocates; ≈ 0.28 µs.
pub fn rnea(m: &Model, q: &JointVector, qd: &JointVector, qdd: &JointVector) -> JointVector {
    rnea_with(m, &locals(m, q), qd, Some(qdd), &m.gravity)
}

/// Gravity torques `g(q)` in N·m. Never allocates; ≈ 0.17 µs.
pub fn gravity(m: &Model, q: &JointVector) -> JointVector {
    let xf = locals(m, q);
    let mut w = [ZERO_WRENCH; DOF];
    let mut acc = -m.gravity;
    for ((wi, x), l) in w.iter_mut().zip(xf.iter()).zip(m.links.iter()) {
        acc = x.r.tr_mul(&acc);
        let f = acc * l.mass;
        *wi = Wrench {
            f,
            n: l.com.cross(&f),
        };
    }
    backward(m, &xf, &w)
}

/// Coriolis and centrifugal torques `C(q, q̇) q̇` in N·m. Never allocates; ≈ 0.3 µs.
pub fn coriolis(m: &Model, q: &JointVector, qd: &JointVector) -> JointVector {
    rnea_with(m, &locals(m, q), qd, None, &Vector3::zeros())
}

/// Composite rigid body in one frame: mass (kg), first moment `h = m c` (kg·m) and rotational
/// inertia about the frame origin (kg·m²).
#[derive(Clone, Copy)]
struct Body {
    mass: f64,
    h: Vector3<f64>,
    i: Matrix3<f64>,
}

/// `[v]×²` = `v vᵀ − |v|² 𝟙`, symmetric.
#[inline(always)]
fn cross_sq(v: &Vector3<f64>) -> Matrix3<f64> {
    v * v.transpose() - Matrix3::from_diagonal_element(v.norm_squared())
}

impl Body {
    const ZERO: Body = Body {
        mass: 0.0,
        h: Vector3::new(0.0, 0.0, 0.0),
        i: Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    };

    /// Link `l` whose frame has rotation `r` and origin `o` (m) in the base, about the base
    /// origin in base axes (parallel-axis theorem from the COM).
    #[inline(always)]
    fn in_base(l: &Link, r: &Matrix3<f64>, o: &Vector3<f64>) -> Body {
        let c = o + r * l.com;
        Body {
            mass: l.mass,
            h: c * l.mass,
            i: r * l.inertia * r.transpose() - cross_sq(&c) * l.mass,
        }
    }

    #[inline(always)]
    fn add(&self, o: &Body) -> Body {
        Body {
            mass: self.mass + o.mass,
            h: self.h + o.h,
            i: self.i + o.i,
        }
    }
}

/// Joint-space mass matrix `M(q)` in kg·m² (CRBA), symmetric positive definite. Never
/// allocates; ≈ 0.35 µs.
///
/// Works in base coordinates about the base origin: composite inertias are then plain sums, and
/// `M_ij = s_jᵀ I^C_i s_i` (j ≤ i) is one 6-vector dot product per entry instead of carrying a
/// force down the chain for each (Featherstone §6.2 computes the same quantities in link frames).
pub fn mass_matrix(m: &Model, q: &JointVector) -> JointMatrix {
    mass_matrix_with(m, &locals(m, q))
}

#[inline(always)]
fn mass_matrix_with(m: &Model, xf: &[Local; DOF]) -> JointMatrix {
    let mut s = [Spatial::ZERO; DOF];
    let mut comp = [Body::ZERO; DOF];
    let mut r = Matrix3::identity();
    let mut o = Vector3::zeros();
    for (((sk, bk), x), (j, l)) in s
        .iter_mut()
        .zip(comp.iter_mut())
        .zip(xf.iter())
        .zip(m.joints.iter().zip(m.links.iter()))
    {
        o += r * x.p;
        r *= x.r;
        *sk = motion_subspace(&(r * j.axis), &o);
        *bk = Body::in_base(l, &r, &o);
    }
    // Composite inertias from the tip: I^C_i = Σ_{k ≥ i} I_k.
    let mut acc = Body::ZERO;
    for bk in comp.iter_mut().rev() {
        acc = acc.add(bk);
        *bk = acc;
    }
    let mut mm = JointMatrix::zeros();
    for (i, (ci, si)) in comp.iter().zip(s.iter()).enumerate() {
        let f = ci.apply(si);
        for (j, sj) in s.iter().enumerate().take(i + 1) {
            let v = sj.dot(&f);
            if let Some(e) = mm.get_mut((i, j)) {
                *e = v;
            }
            if let Some(e) = mm.get_mut((j, i)) {
                *e = v;
            }
        }
    }
    mm
}

/// A spatial vector in base coordinates about the base origin: angular and linear parts.
/// Motion: `(ω, v_O)` (rad/s, m/s); force: `(n_O, f)` (N·m, N).
#[derive(Clone, Copy)]
struct Spatial {
    ang: Vector3<f64>,
    lin: Vector3<f64>,
}

impl Spatial {
    const ZERO: Spatial = Spatial {
        ang: Vector3::new(0.0, 0.0, 0.0),
        lin: Vector3::new(0.0, 0.0, 0.0),
    };
    #[inline(always)]
    fn add(self, o: Spatial) -> Spatial {
        Spatial {
            ang: self.ang + o.ang,
            lin: self.lin + o.lin,
        }
    }
    #[inline(always)]
    fn scale(self, s: f64) -> Spatial {
        Spatial {
            ang: self.ang * s,
            lin: self.lin * s,
        }
    }
    /// Motion × motion (`v×m`).
    #[inline(always)]
    fn cross_m(&self, m: &Spatial) -> Spatial {
        Spatial {
            ang: self.ang.cross(&m.ang),
            lin: self.ang.cross(&m.lin) + self.lin.cross(&m.ang),
        }
    }
    /// Motion ×* force (`v×*f`).
    #[inline(always)]
    fn cross_f(&self, f: &Spatial) -> Spatial {
        Spatial {
            ang: self.ang.cross(&f.ang) + self.lin.cross(&f.lin),
            lin: self.ang.cross(&f.lin),
        }
    }
    /// Motion · force (power, W per unit rates).
    #[inline(always)]
    fn dot(&self, f: &Spatial) -> f64 {
        self.ang.dot(&f.ang) + self.lin.dot(&f.lin)
    }
}

/// Motion subspace of a revolute joint with axis `z` through `o` (m), base coordinates:
/// `(z, o × z)`.
#[inline(always)]
fn motion_subspace(z: &Vector3<f64>, o: &Vector3<f64>) -> Spatial {
    Spatial {
        ang: *z,
        lin: o.cross(z),
    }
}

impl Body {
    /// Spatial inertia times motion: momentum `(I ω + h × v, m v − h × ω)`.
    #[inline(always)]
    fn apply(&self, v: &Spatial) -> Spatial {
        Spatial {
            ang: self.i * v.ang + self.h.cross(&v.lin),
            lin: v.lin * self.mass - self.h.cross(&v.ang),
        }
    }
}

/// Coriolis matrix `C(q, q̇)` (N·m·s/rad) with `C q̇` = [`coriolis`] and `Ṁ − 2C` skew-symmetric
/// (Christoffel-consistent; Echeandia & Wensing 2021). Never allocates; O(n²) spatial products.
pub fn coriolis_matrix(m: &Model, q: &JointVector, qd: &JointVector) -> JointMatrix {
    let frames = forward_kinematics(m, q);
    // Per link k in base coordinates: motion subspace s_k, body velocity v_k, inertia about the
    // base origin, and ṡ_k = v_k × s_k.
    let mut s = [Spatial::ZERO; DOF];
    let mut sd = [Spatial::ZERO; DOF];
    let mut vel = [Spatial::ZERO; DOF];
    let mut body = [Body::ZERO; DOF];
    let mut v = Spatial::ZERO;
    for (((((sk, sdk), vk), bk), (f, j)), (l, &rate)) in s
        .iter_mut()
        .zip(sd.iter_mut())
        .zip(vel.iter_mut())
        .zip(body.iter_mut())
        .zip(frames.iter().zip(m.joints.iter()))
        .zip(m.links.iter().zip(qd.iter()))
    {
        let r = f.rotation.to_rotation_matrix().into_inner();
        let o = f.translation.vector;
        *sk = motion_subspace(&(r * j.axis), &o);
        v = v.add(sk.scale(rate));
        *vk = v;
        *sdk = v.cross_m(sk);
        *bk = Body::in_base(l, &r, &o);
    }
    let mut cm = JointMatrix::zeros();
    for (jj, (sj, sdj)) in s.iter().zip(sd.iter()).enumerate() {
        // acc = Σ_{k ≥ row} (I_k ṡ_j + B_k s_j), accumulated from the tip.
        let mut acc = Spatial::ZERO;
        for (k, ((bk, vk), sk)) in (0..DOF)
            .rev()
            .zip(body.iter().rev().zip(vel.iter().rev()).zip(s.iter().rev()))
        {
            if k < jj {
                break;
            }
            let iv = bk.apply(vk);
            let is = bk.apply(sj);
            // B s = ½ (v ×* (I s) + s ×* (I v) − I (v × s))
            let b_s = vk
                .cross_f(&is)
                .add(sj.cross_f(&iv))
                .add(bk.apply(&vk.cross_m(sj)).scale(-1.0))
                .scale(0.5);
            acc = acc.add(bk.apply(sdj)).add(b_s);
            if let Some(e) = cm.get_mut((k, jj)) {
                *e = sk.dot(&acc);
            }
        }
        // Rows above j share the sum over k ≥ j.
        for (i, si) in s.iter().enumerate().take(jj) {
            if let Some(e) = cm.get_mut((i, jj)) {
                *e = si.dot(&acc);
            }
        }
    }
    cm
}

/// Forward dynamics `q̈ = M⁻¹ (τ − C q̇ − g)` in rad/s² for joint torques `tau` (N·m), by Cholesky
/// of the CRBA mass matrix. Never allocates. A mass matrix that is not positive definite (not
/// possible for a model with valid inertias) gives NaN in every component instead of panicking.
pub fn forward_dynamics(
    m: &Model,
    q: &JointVector,
    qd: &JointVector,
    tau: &JointVector,
) -> JointVector {
    // One set of joint transforms serves both the bias torques and the mass matrix.
    let xf = locals(m, q);
    let bias = rnea_with(m, &xf, qd, None, &m.gravity);
    let mm = mass_matrix_with(m, &xf);
    match mm.cholesky() {
        Some(ch) => ch.solve(&(tau - bias)),
        None => JointVector::repeat(f64::NAN),
    }
}

/// Kinetic energy `½ q̇ᵀ M q̇` in J.
pub fn kinetic_energy(m: &Model, q: &JointVector, qd: &JointVector) -> f64 {
    0.5 * qd.dot(&(mass_matrix(m, q) * qd))
}

/// Potential energy `−Σ m_k gᵀ c_k` in J (zero at the base origin).
pub fn potential_energy(m: &Model, q: &JointVector) -> f64 {
    let frames = forward_kinematics(m, q);
    frames
        .iter()
        .zip(m.links.iter())
        .map(|(f, l)| -l.mass * m.gravity.dot(&(f * nalgebra::Point3::from(l.com)).coords))
        .sum()
}
