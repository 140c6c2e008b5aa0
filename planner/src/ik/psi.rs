//! Joint-limit-feasible arm-angle intervals of one GC branch (iiwa14-model.md §3, "Joint-limit-
//! feasible ψ intervals"; Shimizu 2008 §IV, Faria 2018 §4).
//!
//! Each of the six ψ-dependent joints is tan-type (`θ = atan2(n(ψ), d(ψ))`, A1 A3 A5 A7) or
//! cos-type (`θ = ±acos(k(ψ))`, A2 A6), with `n, d, k` of the form `a sinψ + b cosψ + c`.
//! Instead of classifying every crossing as entering or leaving (error-prone where atan2 wraps and
//! for negative GC, as Faria notes), the breakpoints of a joint are collected in closed form —
//! the ψ where it meets a limit (`n cos θ_l − d sin θ_l = 0`, `k = cos θ_l`), the stationary
//! points of tan-type joints near their singular condition (where θ can jump without meeting a
//! limit) and ±π — and the joint is evaluated once between consecutive breakpoints, where its
//! feasibility cannot change. The six per-joint sets are then intersected.
//!
//! Guarantees: the intervals are sorted, disjoint, inside [−π, π], with exact (closed-form)
//! endpoints; they agree with a 0.001 rad brute-force scan (tests). Never allocates; all eight
//! branches of a pose take a few µs (see `benches/ik.rs`).

use super::{flange_of, Gc, IkError, JointFn, Limits, PoseCoeffs, Trig};
use core::f64::consts::PI;
use nalgebra::Isometry3;

/// Capacity of [`PsiIntervals`]: the intersection of six joints with at most four pieces each
/// has at most 24 pieces.
pub const PSI_INTERVALS_CAPACITY: usize = 32;

/// A closed arm-angle interval `[lo, hi]` in rad.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PsiInterval {
    /// Lower end in rad.
    pub lo: f64,
    /// Upper end in rad.
    pub hi: f64,
}

impl PsiInterval {
    /// Width in rad.
    pub fn width(&self) -> f64 {
        self.hi - self.lo
    }
    /// Whether `psi` (rad) lies inside.
    pub fn contains(&self, psi: f64) -> bool {
        psi >= self.lo && psi <= self.hi
    }
}

/// Sorted disjoint feasible intervals of one branch.
pub type PsiIntervals = heapless::Vec<PsiInterval, PSI_INTERVALS_CAPACITY>;

/// Relative closeness to the singular condition `a_t² + b_t² = c_t²` below which the stationary
/// points become breakpoints (generous: the extra breakpoints cost one evaluation each).
const SINGULAR_REL: f64 = 1e-3;

/// Breakpoints of one joint: 2 ends, ≤ 4 limit crossings, ≤ 2 stationary points.
type Breaks = heapless::Vec<f64, 8>;

/// Roots ψ ∈ [−π, π) of `a sinψ + b cosψ + c = 0`, pushed onto `out`.
fn push_roots(t: Trig, out: &mut Breaks) {
    let r = t.a.hypot(t.b);
    // Written so that a NaN amplitude also returns.
    if r.is_nan() || r <= 1e-15 {
        return;
    }
    let x = -t.c / r;
    if !(-1.0..=1.0).contains(&x) {
        return;
    }
    // a sinψ + b cosψ = r cos(ψ − φ) with φ = atan2(a, b).
    let phi = t.a.atan2(t.b);
    let delta = x.acos();
    let _ = out.push(super::wrap(phi + delta));
    let _ = out.push(super::wrap(phi - delta));
}

fn breakpoints(f: &JointFn, lo: f64, hi: f64) -> Breaks {
    let mut b = Breaks::new();
    let _ = b.push(-PI);
    let _ = b.push(PI);
    match f {
        JointFn::Tan { n, d } => {
            for lim in [lo, hi] {
                let (s, c) = lim.sin_cos();
                push_roots(
                    Trig {
                        a: n.a * c - d.a * s,
                        b: n.b * c - d.b * s,
                        c: n.c * c - d.c * s,
                    },
                    &mut b,
                );
            }
            // dθ/dψ ∝ a_t sinψ + b_t cosψ + c_t (iiwa14-model.md §3). Where
            // a_t² + b_t² − c_t² → 0 the joint is singular at the (double) stationary point and θ
            // may jump there without meeting a limit: make it a breakpoint. Elsewhere θ is
            // continuous in ψ (its wrap at ±π lies outside every limit), so limits suffice.
            let at = d.b * n.c - n.b * d.c;
            let bt = n.a * d.c - d.a * n.c;
            let ct = n.a * d.b - d.a * n.b;
            let r2 = at * at + bt * bt;
            if r2 - ct * ct < SINGULAR_REL * r2 {
                // Clamp |c_t| to the amplitude so the double root is found despite rounding.
                let c = ct.signum() * ct.abs().min(r2.sqrt());
                push_roots(Trig { a: at, b: bt, c }, &mut b);
            }
        }
        JointFn::Cos { k, .. } => {
            for lim in [lo, hi] {
                push_roots(
                    Trig {
                        a: k.a,
                        b: k.b,
                        c: k.c - lim.cos(),
                    },
                    &mut b,
                );
            }
        }
    }
    b.sort_unstable_by(f64::total_cmp);
    b
}

/// Feasible pieces of one joint: evaluate it in the middle of each breakpoint gap.
fn joint_intervals(f: &JointFn, lo: f64, hi: f64) -> PsiIntervals {
    let b = breakpoints(f, lo, hi);
    let mut out = PsiIntervals::new();
    for w in b.windows(2) {
        let [a, z] = [
            w.first().copied().unwrap_or(PI),
            w.last().copied().unwrap_or(PI),
        ];
        if z <= a {
            continue;
        }
        let (s, c) = (0.5 * (a + z)).sin_cos();
        let theta = f.eval(s, c);
        if theta >= lo && theta <= hi {
            match out.last_mut() {
                Some(last) if last.hi >= a => last.hi = z,
                _ => {
                    let _ = out.push(PsiInterval { lo: a, hi: z });
                }
            }
        }
    }
    out
}

/// Intersection of two sorted disjoint interval lists.
fn intersect(x: &PsiIntervals, y: &PsiIntervals) -> PsiIntervals {
    let mut out = PsiIntervals::new();
    let (mut i, mut j) = (0, 0);
    while let (Some(a), Some(b)) = (x.get(i), y.get(j)) {
        let lo = a.lo.max(b.lo);
        let hi = a.hi.min(b.hi);
        if hi > lo {
            let _ = out.push(PsiInterval { lo, hi });
        }
        if a.hi < b.hi {
            i += 1;
        } else {
            j += 1;
        }
    }
    out
}

/// The joint indices (0-based) of the six ψ-dependent joints, in [`super::ElbowBranch::joint_fns`] order.
const PSI_JOINTS: [usize; 6] = [0, 1, 2, 4, 5, 6];

pub(crate) fn intervals_of(coeffs: &PoseCoeffs, gc: Gc, limits: &Limits) -> PsiIntervals {
    let br = coeffs.branch(gc);
    if !(br.q4 >= limits.lower[3] && br.q4 <= limits.upper[3]) {
        return PsiIntervals::new();
    }
    let mut acc = PsiIntervals::new();
    let _ = acc.push(PsiInterval { lo: -PI, hi: PI });
    for (f, j) in br.joint_fns(gc).iter().zip(PSI_JOINTS) {
        let (lo, hi) = (limits.lower[j], limits.upper[j]);
        acc = intersect(&acc, &joint_intervals(f, lo, hi));
        if acc.is_empty() {
            break;
        }
    }
    acc
}

/// The joint-limit-feasible arm-angle intervals (rad) of branch `gc` for a TCP `pose` (base frame,
/// m; `tcp` = TCP in the flange frame) under the datasheet limits. Empty if the branch has none.
pub fn feasible_psi(
    pose: &Isometry3<f64>,
    tcp: &Isometry3<f64>,
    gc: Gc,
) -> Result<PsiIntervals, IkError> {
    let limits = Limits::iiwa14();
    let coeffs = PoseCoeffs::new(&flange_of(pose, tcp), &limits)?;
    Ok(intervals_of(&coeffs, gc, &limits))
}

/// [`feasible_psi`] for all eight branches, in [`Gc::ALL`] order (the full interval analysis).
pub fn feasible_psi_all(
    pose: &Isometry3<f64>,
    tcp: &Isometry3<f64>,
) -> Result<[PsiIntervals; 8], IkError> {
    let limits = Limits::iiwa14();
    let coeffs = PoseCoeffs::new(&flange_of(pose, tcp), &limits)?;
    Ok(Gc::ALL.map(|gc| intervals_of(&coeffs, gc, &limits)))
}
