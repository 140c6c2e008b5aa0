//! The MP-TrajOpt step as a Clarabel SOCP (mp-trajopt.md §1.2, §2.5), for one joint or for all
//! seven joints coupled by linearised rows: the table plane and the collision pairs.
//!
//! Variables per joint and sample `k = 0..N−1`: `q_k, q̇_k, q̈_k, u_k` and the epigraph variable
//! `s_k` of the smooth-L1 cost, plus (coupled form only) one slack `ς ≥ 0` per linearised row
//! ([`Structure::contacts`] rows per sample).
//! Rows, in cone order:
//! - zero cone: initial condition `x_0, u_0`; FOH dynamics `x_{k+1} = Φ x_k + Γ1 u_k + Γ2 u_{k+1}`;
//!   terminal equilibrium `q̇_{N−1} = q̈_{N−1} = u_{N−1} = 0`;
//! - non-negative cone: boxes on `q_k` (joint limits, tightened to the tolerance box `Q_w`/`Q_g`
//!   at the waypoint/goal index), `q̇_k`, `q̈_k` and `u_k` at the samples, and the continuous-time
//!   limits of every interval (below); linearised rows `g_kᵀ q_k + ς ≥ c − d̄_k + g_kᵀ q̄_k` and
//!   `ς ≥ 0` (table: `d` the TCP height, `c = z_min`; a collision pair: `d` its signed distance,
//!   `c` the clearance plus the solve margin);
//! - one SOC(3) per sample `k ≥ 1`: `(s_k, q_k − q*_k, γ) ∈ K_soc`, i.e. `s_k ≥ sqrt((q_k − q*_k)² + γ²)`,
//!   so `w_k (s_k − γ)` is exactly the paper's smooth-L1 `l(x_k)` (the constant `−γ` is dropped).
//!
//! Limits between samples ([`LimitFormulation::Bernstein`], the default). On interval `k` the
//! FOH trajectory is a polynomial per joint in `σ = τ/h ∈ [0, 1]`: jerk linear, acceleration
//! quadratic, velocity cubic, position quartic. Written in the Bernstein basis, each polynomial
//! lies in the convex hull of its control points, which are linear in the decision variables:
//! - position (degree 4): `q_k`, `q_k + h q̇_k/4`, `q_k + h q̇_k/2 + h² q̈_k/12`,
//!   `q_k + 3h q̇_k/4 + h² q̈_k/4 + h³ u_k/24`, `q_{k+1}`;
//! - velocity (degree 3): `q̇_k`, `q̇_k + h q̈_k/3`, `q̇_k + 2h q̈_k/3 + h² u_k/6`, `q̇_{k+1}`;
//! - acceleration (degree 2): `q̈_k`, `q̈_k + h u_k/2`, `q̈_{k+1}`;
//! - jerk (degree 1): `u_k`, `u_{k+1}`.
//!
//! Bounding every control point by the limit (the end points are the sample rows) bounds the
//! polynomial over the whole interval: sufficient, so a plan never leaves a limit between
//! samples, and linear, so the problem stays an SOCP of the same kind. It is conservative: the
//! hull is wider than the polynomial's range by at most a second-order term (for a reversal
//! at an acceleration bound A, position by `A h²/24` ≈ 2 mrad at A = 5 rad/s², h = 0.1 s), so
//! the optimiser keeps a little farther from a bound than the exact range would need. The exact
//! range (closed-form extrema, `lbrgrasp_shared::traj`) is not convex in the variables, so it
//! cannot be a constraint; the exact check runs on the result instead. The position hull uses
//! the joint limits (less the margin), not the tolerance boxes, which are targets at samples.
//! Interval 0's interior control points depend only on `x_0, u_0`, fixed by the previous plan
//! (whose interval 1 it is, bounded by the same rows there), so they are not rows: a residual of
//! the previous solve could otherwise make the problem infeasible by rounding.
//!
//! A funnel keeps the shifted previous plan strictly inside the new problem: the bounds of sample
//! and interval `k` are tightened by `k` times [`FUNNEL`] (relative for velocity, acceleration
//! and jerk, in rad for the joint box), so the previous plan, which met the bounds of index
//! `k + 1`, meets those of index `k` with a margin of one step of the funnel, far above its
//! solver residual. Without it a plan that brakes at a bound right up to the limit leaves the
//! next problem a feasible set with no interior, where the interior-point solver reported
//! infeasibility. The tightening reaches 1.9e-4 (relative, or rad) at N = 20.
//! [`LimitFormulation::Samples`] keeps the former rows instead (position at the samples, velocity
//! and acceleration at the samples and interval midpoints, no jerk bound), for comparison.
//!
//! Cost: `Σ w_k s_k + Σ ‖u_k‖² (+ ρ Σ ς_k)`. The sparsity of `P` and `A` depends only on the
//! structure (N, number of joints, rows per sample); everything a step changes (initial state,
//! targets, boxes, weights, table linearisation) is in `q`, `b` and the values of `A`, so a solver
//! built once per structure is updated in place (presolve off, mp-trajopt.md §2.3).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use lbrgrasp_shared::model::DOF;

/// Fields per joint and sample: q, q̇, q̈, u, s.
const F: usize = 5;

/// Tightening of the bounds per sample index (module doc): relative on velocity, acceleration
/// and jerk, rad on the joint box.
pub(crate) const FUNNEL: f64 = 1e-5;

/// Problem data of one joint for one step (all in rad, rad/s, rad/s², rad/s³).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct JointData {
    /// `(q_0, q̇_0, q̈_0)`.
    pub x0: [f64; 3],
    /// `u_0` in rad/s³.
    pub u0: f64,
    /// Position box per sample (lower), rad; length N.
    pub q_lo: Vec<f64>,
    /// Position box per sample (upper), rad; length N.
    pub q_hi: Vec<f64>,
    /// Position box between samples (joint limits less the margin), rad: `(lower, upper)`.
    pub q_box: (f64, f64),
    /// Velocity bound (symmetric) in rad/s.
    pub v_max: f64,
    /// Acceleration bound (symmetric) in rad/s².
    pub a_max: f64,
    /// Jerk bound (symmetric) in rad/s³.
    pub j_max: f64,
    /// Cost target `q*_k` per sample, rad; length N.
    pub target: Vec<f64>,
    /// Cost weight `w_k` per sample (1/rad); length N.
    pub weight: Vec<f64>,
}

/// The linearised rows of the coupled form, [`Structure::contacts`] per sample `k = 1..N−1`
/// (row `m` of sample `k` at index `(k − 1)·contacts + m`): the table plane (TCP height) and the
/// collision pairs, each `gᵀ q_k + ς ≥ rhs` with its own slack `ς ≥ 0`. An unused row is
/// `g = 0, rhs = 0` (met by `ς = 0`).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct TableData {
    /// `∇d(q̄_k)` per row (m/rad): the TCP height's or a pair distance's gradient.
    pub grad: Vec<[f64; 7]>,
    /// Right-hand side per row, e.g. `z_min − z(q̄_k) + ∇z(q̄_k)ᵀ q̄_k` (m).
    pub rhs: Vec<f64>,
    /// Penalty ρ on each row's slack (1/m).
    pub slack_weight: Vec<f64>,
}

/// The solver-independent layout of one structure.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Structure {
    /// Samples N (≥ 2).
    pub n: usize,
    /// Joints in this problem (1, or 7 for the coupled form).
    pub joints: usize,
    /// Linearised rows (table plane, collision pairs) per sample `k ≥ 1`, each with a slack;
    /// 0 for the per-joint form.
    pub contacts: usize,
    /// How the limits are imposed between samples.
    pub limits: LimitFormulation,
}

/// How the planner bounds position, velocity, acceleration and jerk between samples (module
/// doc).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LimitFormulation {
    /// Bernstein control points of every interval's pieces: the limits hold in continuous time.
    #[default]
    Bernstein,
    /// The former rows: position at the samples only, velocity and acceleration at the samples
    /// and the interval midpoints, no jerk bound. Not sound between samples; kept to compare.
    Samples,
}

impl Structure {
    fn var(&self, j: usize, k: usize, f: usize) -> usize {
        (j * self.n + k) * F + f
    }
    fn slack(&self, k: usize, m: usize) -> usize {
        self.joints * self.n * F + (k - 1) * self.contacts + m
    }
    fn n_vars(&self) -> usize {
        self.joints * self.n * F + self.contacts * (self.n - 1)
    }
}

/// Assembled data in Clarabel's form.
pub(crate) struct Assembled {
    pub p: CscMatrix<f64>,
    pub q: Vec<f64>,
    pub a: CscMatrix<f64>,
    pub b: Vec<f64>,
    pub cones: Vec<SupportedConeT<f64>>,
}

/// Rows of one cone section: triplets with local row numbers and the right-hand side.
#[derive(Default)]
struct Section {
    i: Vec<usize>,
    j: Vec<usize>,
    v: Vec<f64>,
    b: Vec<f64>,
}

impl Section {
    fn row(&mut self, entries: &[(usize, f64)], b: f64) {
        let r = self.b.len();
        for &(col, val) in entries {
            self.i.push(r);
            self.j.push(col);
            self.v.push(val);
        }
        self.b.push(b);
    }
}

/// The cone a row belongs to.
#[derive(Clone, Copy)]
enum Cone {
    Zero,
    Nonneg,
    Soc,
}

/// Where the rows go: triplet sections (set-up), or only the right-hand side written in place into
/// a `b` of the final length (per-step update, no allocation).
// One short-lived value per assembly on the stack: boxing the large variant would only add an
// allocation.
#[allow(clippy::large_enum_variant)]
enum Sink<'a> {
    Build([Section; 3]),
    Rhs {
        b: &'a mut [f64],
        /// Next row of each cone section in `b` (the sections are consecutive: zero, non-negative,
        /// SOC).
        cursor: [usize; 3],
    },
}

impl Sink<'_> {
    fn row(&mut self, cone: Cone, entries: &[(usize, f64)], rhs: f64) {
        let c = cone as usize;
        match self {
            Sink::Build(sections) => {
                if let Some(sec) = sections.get_mut(c) {
                    sec.row(entries, rhs);
                }
            }
            Sink::Rhs { b, cursor } => {
                if let Some(r) = cursor.get_mut(c) {
                    if let Some(slot) = b.get_mut(*r) {
                        *slot = rhs;
                    }
                    *r += 1;
                }
            }
        }
    }
}

impl Structure {
    /// Rows per cone section (zero, non-negative, SOC).
    fn rows(&self) -> [usize; 3] {
        let n = self.n;
        let zero = self.joints * (4 + 3 * (n - 1) + 3);
        let per_joint = match self.limits {
            LimitFormulation::Bernstein => 8 * (n - 1) + 12 * (n - 2),
            LimitFormulation::Samples => 10 * (n - 1),
        };
        let nonneg = self.joints * per_joint + 2 * self.contacts * (n - 1);
        let soc = self.joints * 3 * (n - 1);
        [zero, nonneg, soc]
    }
}

/// Emits every row of the problem in cone order and writes the linear cost into `q` (length
/// `n_vars`). The one place the row order is defined: [`assemble`] and [`fill_rhs`] both use it.
fn emit(
    s: Structure,
    joints: &[JointData],
    table: Option<&TableData>,
    h: f64,
    gamma: f64,
    sink: &mut Sink<'_>,
    q: &mut [f64],
) {
    for (j, d) in joints.iter().enumerate().take(s.joints) {
        emit_dynamics(s, j, d, h, sink);
        emit_limits(s, j, d, h, gamma, sink, q);
    }
    if let (true, Some(t)) = (s.contacts > 0, table) {
        emit_table(s, t, sink, q);
    }
}

/// Joint `j`'s equality rows: initial condition, FOH dynamics, terminal equilibrium.
fn emit_dynamics(s: Structure, j: usize, d: &JointData, h: f64, sink: &mut Sink<'_>) {
    use Cone::Zero;
    let n = s.n;
    let (h2, h3) = (h * h, h * h * h);
    let x = |k: usize, f: usize| s.var(j, k, f);
    // Initial condition x_{0|n} = x_{1|n−1}, u_{0|n} = u_{1|n−1}.
    for (f, val) in [d.x0[0], d.x0[1], d.x0[2], d.u0].into_iter().enumerate() {
        sink.row(Zero, &[(x(0, f), 1.0)], val);
    }
    // FOH dynamics, written as x_{k+1} − Φ x_k − Γ1 u_k − Γ2 u_{k+1} = 0.
    for k in 0..n - 1 {
        sink.row(
            Zero,
            &[
                (x(k + 1, 0), 1.0),
                (x(k, 0), -1.0),
                (x(k, 1), -h),
                (x(k, 2), -0.5 * h2),
                (x(k, 3), -h3 / 8.0),
                (x(k + 1, 3), -h3 / 24.0),
            ],
            0.0,
        );
        sink.row(
            Zero,
            &[
                (x(k + 1, 1), 1.0),
                (x(k, 1), -1.0),
                (x(k, 2), -h),
                (x(k, 3), -h2 / 3.0),
                (x(k + 1, 3), -h2 / 6.0),
            ],
            0.0,
        );
        sink.row(
            Zero,
            &[
                (x(k + 1, 2), 1.0),
                (x(k, 2), -1.0),
                (x(k, 3), -0.5 * h),
                (x(k + 1, 3), -0.5 * h),
            ],
            0.0,
        );
    }
    // Terminal equilibrium x_{N−1} = Φ x_{N−1}, u_{N−1} = 0.
    for f in 1..4 {
        sink.row(Zero, &[(x(n - 1, f), 1.0)], 0.0);
    }
}

/// Joint `j`'s inequality rows (the limits between samples, then the boxes at the samples) and
/// its smooth-L1 cone rows and cost.
fn emit_limits(
    s: Structure,
    j: usize,
    d: &JointData,
    h: f64,
    gamma: f64,
    sink: &mut Sink<'_>,
    q: &mut [f64],
) {
    use Cone::{Nonneg, Soc};
    let n = s.n;
    let x = |k: usize, f: usize| s.var(j, k, f);
    match s.limits {
        LimitFormulation::Bernstein => emit_bernstein(s, j, d, h, sink),
        LimitFormulation::Samples => emit_midpoints(s, j, d, h, sink),
    }
    for k in 1..n {
        let lo = d.q_lo.get(k).copied().unwrap_or(f64::NEG_INFINITY);
        let hi = d.q_hi.get(k).copied().unwrap_or(f64::INFINITY);
        sink.row(Nonneg, &[(x(k, 0), 1.0)], hi);
        sink.row(Nonneg, &[(x(k, 0), -1.0)], -lo);
        let scale = funnel(s, k);
        let (v_max, a_max) = (d.v_max * scale, d.a_max * scale);
        sink.row(Nonneg, &[(x(k, 1), 1.0)], v_max);
        sink.row(Nonneg, &[(x(k, 1), -1.0)], v_max);
        sink.row(Nonneg, &[(x(k, 2), 1.0)], a_max);
        sink.row(Nonneg, &[(x(k, 2), -1.0)], a_max);
        if s.limits == LimitFormulation::Bernstein {
            // Jerk is linear between samples: its bound at the samples is exact.
            sink.row(Nonneg, &[(x(k, 3), 1.0)], d.j_max * scale);
            sink.row(Nonneg, &[(x(k, 3), -1.0)], d.j_max * scale);
        }
        let target = d.target.get(k).copied().unwrap_or(0.0);
        sink.row(Soc, &[(x(k, 4), -1.0)], 0.0);
        sink.row(Soc, &[(x(k, 0), -1.0)], -target);
        sink.row(Soc, &[], gamma);
        if let Some(slot) = q.get_mut(x(k, 4)) {
            *slot = d.weight.get(k).copied().unwrap_or(0.0);
        }
    }
}

/// The interior Bernstein control points of joint `j`'s pieces on intervals `1..N−1` (module
/// doc), each bounded on both sides: three of the position (by the joint box), two of the
/// velocity, one of the acceleration.
fn emit_bernstein(s: Structure, j: usize, d: &JointData, h: f64, sink: &mut Sink<'_>) {
    let (h2, h3) = (h * h, h * h * h);
    let x = |k: usize, f: usize| s.var(j, k, f);
    for k in 1..s.n.saturating_sub(1) {
        let inset = FUNNEL * k as f64;
        let (lo, hi) = (d.q_box.0 + inset, d.q_box.1 - inset);
        let scale = funnel(s, k);
        let (v_max, a_max) = (d.v_max * scale, d.a_max * scale);
        let (q, v, a, u) = (x(k, 0), x(k, 1), x(k, 2), x(k, 3));
        two_sided(sink, &[(q, 1.0), (v, h / 4.0)], lo, hi);
        two_sided(sink, &[(q, 1.0), (v, h / 2.0), (a, h2 / 12.0)], lo, hi);
        let p3 = [(q, 1.0), (v, 0.75 * h), (a, h2 / 4.0), (u, h3 / 24.0)];
        two_sided(sink, &p3, lo, hi);
        two_sided(sink, &[(v, 1.0), (a, h / 3.0)], -v_max, v_max);
        let v2 = [(v, 1.0), (a, 2.0 * h / 3.0), (u, h2 / 6.0)];
        two_sided(sink, &v2, -v_max, v_max);
        two_sided(sink, &[(a, 1.0), (u, h / 2.0)], -a_max, a_max);
    }
}

/// The factor on the velocity, acceleration and jerk bounds at index `k`: the funnel for
/// [`LimitFormulation::Bernstein`], 1 for the former rows.
fn funnel(s: Structure, k: usize) -> f64 {
    match s.limits {
        LimitFormulation::Bernstein => 1.0 - FUNNEL * k as f64,
        LimitFormulation::Samples => 1.0,
    }
}

/// `lo ≤ rowᵀ x ≤ hi` as two non-negative rows (at most four entries). The coefficients depend
/// only on `h`, so `A` is fixed per structure; the bounds go into `b`.
fn two_sided(sink: &mut Sink<'_>, row: &[(usize, f64)], lo: f64, hi: f64) {
    let mut neg = [(0, 0.0); 4];
    for (dst, (c, v)) in neg.iter_mut().zip(row) {
        *dst = (*c, -v);
    }
    sink.row(Cone::Nonneg, row, hi);
    sink.row(Cone::Nonneg, neg.get(..row.len()).unwrap_or(&[]), -lo);
}

/// The former rows between samples ([`LimitFormulation::Samples`]): velocity and acceleration at
/// each interval's midpoint (FOH: q̇(h/2) = q̇_k + q̈_k h/2 + 5h²/48 u_k + h²/48 u_{k+1},
/// q̈(h/2) = q̈_k + 3h/8 u_k + h/8 u_{k+1}).
fn emit_midpoints(s: Structure, j: usize, d: &JointData, h: f64, sink: &mut Sink<'_>) {
    let h2 = h * h;
    let x = |k: usize, f: usize| s.var(j, k, f);
    for k in 0..s.n - 1 {
        let vm = [
            (x(k, 1), 1.0),
            (x(k, 2), 0.5 * h),
            (x(k, 3), 5.0 * h2 / 48.0),
            (x(k + 1, 3), h2 / 48.0),
        ];
        let am = [
            (x(k, 2), 1.0),
            (x(k, 3), 0.375 * h),
            (x(k + 1, 3), 0.125 * h),
        ];
        two_sided(sink, &vm, -d.v_max, d.v_max);
        two_sided(sink, &am, -d.a_max, d.a_max);
    }
}

/// The linearised rows (table plane, collision pairs): linearised distance plus slack at least
/// the right-hand side, slack non-negative, and the slack's cost. Every row has all joints'
/// entries (explicit zeros kept), so `A`'s sparsity does not depend on which rows are in use.
fn emit_table(s: Structure, t: &TableData, sink: &mut Sink<'_>, q: &mut [f64]) {
    use Cone::Nonneg;
    let n = s.n;
    let mut row = [(0, 0.0); DOF + 1];
    for k in 1..n {
        for m in 0..s.contacts {
            let r = (k - 1) * s.contacts + m;
            let g = t.grad.get(r).copied().unwrap_or([0.0; DOF]);
            // −gᵀq_k − ς ≤ −rhs  ⇔  gᵀ q_k + ς ≥ rhs.
            let mut len = 0;
            for (j, (slot, gj)) in row.iter_mut().zip(g).take(s.joints).enumerate() {
                *slot = (s.var(j, k, 0), -gj);
                len = j + 1;
            }
            if let Some(slot) = row.get_mut(len) {
                *slot = (s.slack(k, m), -1.0);
            }
            let used = row.get(..=len).unwrap_or(&[]);
            sink.row(Nonneg, used, -t.rhs.get(r).copied().unwrap_or(0.0));
            sink.row(Nonneg, &[(s.slack(k, m), -1.0)], 0.0);
            if let Some(slot) = q.get_mut(s.slack(k, m)) {
                *slot = t.slack_weight.get(r).copied().unwrap_or(0.0);
            }
        }
    }
}

/// Builds `P, q, A, b` and the cone list. Deterministic: the same structure always gives the same
/// sparsity (explicit zeros are kept), so the vectors can be handed to `update_*`.
pub(crate) fn assemble(
    s: Structure,
    joints: &[JointData],
    table: Option<&TableData>,
    h: f64,
    gamma: f64,
) -> Assembled {
    let n = s.n;
    let nv = s.n_vars();
    let mut q = vec![0.0; nv];
    let mut sink = Sink::Build(Default::default());
    emit(s, joints, table, h, gamma, &mut sink, &mut q);
    let [zero, nonneg, soc] = match sink {
        Sink::Build(sections) => sections,
        Sink::Rhs { .. } => Default::default(),
    };
    let (nz, nn, ns) = (zero.b.len(), nonneg.b.len(), soc.b.len());
    debug_assert_eq!([nz, nn, ns], s.rows());
    let mut ii = zero.i;
    ii.extend(nonneg.i.iter().map(|r| r + nz));
    ii.extend(soc.i.iter().map(|r| r + nz + nn));
    let mut jj = zero.j;
    jj.extend(nonneg.j);
    jj.extend(soc.j);
    let mut vv = zero.v;
    vv.extend(nonneg.v);
    vv.extend(soc.v);
    let mut b = zero.b;
    b.extend(nonneg.b);
    b.extend(soc.b);
    let a = CscMatrix::new_from_triplets(nz + nn + ns, nv, ii, jj, vv);
    // ‖u_k‖²: P = 2 I on the jerk entries (Clarabel minimises ½ xᵀPx + qᵀx).
    let p_idx: Vec<usize> = (0..s.joints)
        .flat_map(|j| (0..n).map(move |k| s.var(j, k, 3)))
        .collect();
    let p =
        CscMatrix::new_from_triplets(nv, nv, p_idx.clone(), p_idx.clone(), vec![2.0; p_idx.len()]);
    let mut cones = vec![
        SupportedConeT::ZeroConeT(nz),
        SupportedConeT::NonnegativeConeT(nn),
    ];
    cones.extend((0..ns / 3).map(|_| SupportedConeT::SecondOrderConeT(3)));
    Assembled { p, q, a, b, cones }
}

/// The per-step data `q`, `b` of a structure without the table rows (whose `A` values change),
/// written in place into buffers that keep their allocation: `q.len() = n_vars`, `b.len() = rows`.
pub(crate) fn fill_rhs(
    s: Structure,
    joints: &[JointData],
    h: f64,
    gamma: f64,
    q: &mut Vec<f64>,
    b: &mut Vec<f64>,
) {
    let [nz, nn, ns] = s.rows();
    q.clear();
    q.resize(s.n_vars(), 0.0);
    b.clear();
    b.resize(nz + nn + ns, 0.0);
    let mut sink = Sink::Rhs {
        b: b.as_mut_slice(),
        cursor: [0, nz, nz + nn],
    };
    emit(s, joints, None, h, gamma, &mut sink, q);
}

/// Values of a joint's variables from a solution vector.
pub(crate) fn joint_values(s: Structure, x: &[f64], j: usize) -> Vec<[f64; 4]> {
    (0..s.n)
        .map(|k| {
            let g = |f: usize| x.get(s.var(j, k, f)).copied().unwrap_or(f64::NAN);
            [g(0), g(1), g(2), g(3)]
        })
        .collect()
}

/// Solver settings for every MPC solve; validated once when the planner is built.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolverSettings {
    /// Interior-point iteration cap.
    pub max_iter: u32,
    /// Wall-clock cap per solve in s; `f64::INFINITY` = none (the test rig's lockstep clock:
    /// a result that depends on the host's speed would make a run irreproducible).
    pub time_limit_s: f64,
    /// Clarabel `tol_gap_abs` = `tol_gap_rel`.
    pub tol_gap: f64,
    /// Clarabel `tol_feas`.
    pub tol_feas: f64,
    /// Clarabel `equilibrate_enable`.
    pub equilibrate: bool,
    /// Clarabel `iterative_refinement_abstol` (KKT residual, ∞-norm).
    pub refine_abstol: f64,
    /// Clarabel `iterative_refinement_reltol` (KKT residual relative to the right-hand side).
    pub refine_reltol: f64,
    /// Clarabel `iterative_refinement_max_iter`; 0 switches iterative refinement off.
    ///
    /// Off by default (measured, `benches/mpc.rs` lever table): refinement of every KKT solve was
    /// half the solve time of these small problems, while the iteration count and the optimum
    /// (cost within the 1e-7 gap tolerance) stay the same without it — Clarabel's termination
    /// test uses the true residuals, so a slightly inexact Newton direction cannot make a
    /// `Solved` result less accurate, only (in principle) cost iterations.
    pub refine_max_iter: u32,
    /// Clarabel `static_regularization_constant`.
    pub static_reg: f64,
}

impl Default for SolverSettings {
    fn default() -> Self {
        SolverSettings {
            max_iter: 60,
            time_limit_s: 0.05,
            tol_gap: 1e-7,
            tol_feas: 1e-8,
            equilibrate: true,
            refine_abstol: 1e-12,
            refine_reltol: 1e-13,
            refine_max_iter: 0,
            static_reg: 1e-8,
        }
    }
}

impl SolverSettings {
    pub(crate) fn clarabel(&self) -> DefaultSettings<f64> {
        DefaultSettings {
            verbose: false,
            presolve_enable: false,
            input_sparse_dropzeros: false,
            max_iter: self.max_iter,
            time_limit: self.time_limit_s,
            tol_gap_abs: self.tol_gap,
            tol_gap_rel: self.tol_gap,
            tol_feas: self.tol_feas,
            equilibrate_enable: self.equilibrate,
            iterative_refinement_reltol: self.refine_reltol,
            iterative_refinement_abstol: self.refine_abstol,
            iterative_refinement_enable: self.refine_max_iter > 0,
            iterative_refinement_max_iter: self.refine_max_iter,
            static_regularization_constant: self.static_reg,
            max_threads: 1,
            ..DefaultSettings::default()
        }
    }
}

/// A Clarabel solver for one structure, updated in place.
pub(crate) struct StructuredSolver {
    pub structure: Structure,
    pub solver: DefaultSolver<f64>,
}

/// Why Clarabel could not set up, update or run a problem.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SetupError {
    /// Clarabel refused the problem data or an update, with its reason.
    #[error("{0}")]
    Clarabel(String),
    /// Clarabel does not allow data updates on this solver.
    #[error("clarabel refuses data updates (presolve active?)")]
    NoDataUpdates,
    /// No solver structure for this horizon.
    #[error("horizon out of range")]
    HorizonOutOfRange,
    /// The worker thread could not be started, with the OS reason.
    #[error("cannot start the solver thread: {0}")]
    Thread(String),
    /// The worker thread stopped before it solved this joint.
    #[error("solver thread stopped before this joint")]
    ThreadStopped,
    /// The worker thread did not report this joint within the hand-off timeout
    /// ([`Params::handoff_timeout_s`](super::Params::handoff_timeout_s)).
    #[error("solver thread missed the hand-off deadline")]
    HandoffTimeout,
}

/// Clarabel's error as a [`SetupError`].
fn clarabel(e: impl std::fmt::Display) -> SetupError {
    SetupError::Clarabel(e.to_string())
}

impl StructuredSolver {
    pub fn new(
        structure: Structure,
        data: &Assembled,
        settings: &SolverSettings,
    ) -> Result<Self, SetupError> {
        let solver = DefaultSolver::new(
            &data.p,
            &data.q,
            &data.a,
            &data.b,
            &data.cones,
            settings.clarabel(),
        )
        .map_err(clarabel)?;
        if !solver.is_data_update_allowed() {
            return Err(SetupError::NoDataUpdates);
        }
        Ok(StructuredSolver { structure, solver })
    }

    /// Replaces `q` and `b` (same lengths as at set-up) and solves.
    // Clarabel implements its update trait for `Vec`, not for an unsized slice argument.
    #[allow(clippy::ptr_arg)]
    pub fn update_rhs_and_solve(
        &mut self,
        q: &Vec<f64>,
        b: &Vec<f64>,
    ) -> Result<SolverStatus, SetupError> {
        self.solver.update_q(q).map_err(clarabel)?;
        self.solver.update_b(b).map_err(clarabel)?;
        self.solver.solve();
        Ok(self.solver.solution.status)
    }

    /// Replaces `q`, `b` (and `A`'s values if `with_a`) and solves.
    pub fn update_and_solve(
        &mut self,
        data: &Assembled,
        with_a: bool,
    ) -> Result<SolverStatus, SetupError> {
        self.solver.update_q(&data.q).map_err(clarabel)?;
        self.solver.update_b(&data.b).map_err(clarabel)?;
        if with_a {
            self.solver.update_A(&data.a.nzval).map_err(clarabel)?;
        }
        self.solver.solve();
        Ok(self.solver.solution.status)
    }
}
