//! The seed's selection rule: the IK solution nearest in least squares to a given configuration,
//! searched over the joint-limit-feasible arm-angle intervals of all eight branches.
//!
//! Per branch the distance `‖q(ψ) − q_near‖²` is scanned on a grid of at most [`GRID_STEP`]
//! inside every feasible interval and the best grid point is refined by golden-section search in
//! its neighbourhood. The arm angle of `q_near` itself is always a candidate, so a pose that came
//! from `q_near` gives back `q_near` (to the IK's round-trip accuracy, ~1e-11 rad).
//!
//! Cost: ~8 · (2π / 0.05) joint evaluations plus refinement, a few hundred µs at most. Never
//! allocates.

use super::{
    arm_angle, check_limits, flange_of, psi::intervals_of, Gc, IkError, Limits, PoseCoeffs,
};
use lbrgrasp_shared::model::JointVector;
use nalgebra::Isometry3;

/// Grid spacing of the coarse scan in rad.
const GRID_STEP: f64 = 0.05;
/// Golden-section iterations (the bracket shrinks by 0.618 per iteration: 60 → ~1e-14 rad).
const GOLDEN_ITERS: usize = 60;

/// One IK solution: configuration (rad), its branch and its arm angle (rad).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkSolution {
    /// Joint positions in rad.
    pub q: JointVector,
    /// Configuration flags.
    pub gc: Gc,
    /// Arm angle in rad.
    pub psi: f64,
}

struct Search<'a> {
    coeffs: &'a PoseCoeffs,
    limits: &'a Limits,
    q_near: &'a JointVector,
}

impl Search<'_> {
    fn cost(&self, gc: Gc, psi: f64) -> Option<(f64, JointVector)> {
        let q = self.coeffs.joints(gc, psi).ok()?;
        check_limits(&q, self.limits).ok()?;
        Some(((q - self.q_near).norm_squared(), q))
    }

    fn cost_or_inf(&self, gc: Gc, psi: f64) -> f64 {
        self.cost(gc, psi).map_or(f64::INFINITY, |(c, _)| c)
    }

    /// Golden-section minimisation of the distance over `[a, b]` (rad).
    fn golden(&self, gc: Gc, mut a: f64, mut b: f64) -> f64 {
        let r = 0.5 * (5f64.sqrt() - 1.0);
        let mut x1 = b - r * (b - a);
        let mut x2 = a + r * (b - a);
        let mut f1 = self.cost_or_inf(gc, x1);
        let mut f2 = self.cost_or_inf(gc, x2);
        for _ in 0..GOLDEN_ITERS {
            if f1 <= f2 {
                b = x2;
                x2 = x1;
                f2 = f1;
                x1 = b - r * (b - a);
                f1 = self.cost_or_inf(gc, x1);
            } else {
                a = x1;
                x1 = x2;
                f1 = f2;
                x2 = a + r * (b - a);
                f2 = self.cost_or_inf(gc, x2);
            }
        }
        if f1 <= f2 {
            x1
        } else {
            x2
        }
    }
}

/// The solution for a TCP `pose` (base frame, m; `tcp` = TCP in the flange frame) nearest in
/// least squares to `q_near` (rad), under the datasheet limits.
pub fn nearest(
    pose: &Isometry3<f64>,
    tcp: &Isometry3<f64>,
    q_near: &JointVector,
) -> Result<IkSolution, IkError> {
    if !q_near.iter().all(|v| v.is_finite()) {
        return Err(IkError::NonFinite);
    }
    let limits = Limits::iiwa14();
    let coeffs = PoseCoeffs::new(&flange_of(pose, tcp), &limits)?;
    let search = Search {
        coeffs: &coeffs,
        limits: &limits,
        q_near,
    };
    let seed = arm_angle(q_near).ok();
    let mut best: Option<(f64, IkSolution)> = None;
    let mut offer = |c: f64, sol: IkSolution| {
        if best.as_ref().is_none_or(|(b, _)| c < *b) {
            best = Some((c, sol));
        }
    };
    for gc in Gc::ALL {
        for iv in intervals_of(&coeffs, gc, &limits) {
            let n = (iv.width() / GRID_STEP).ceil().max(1.0);
            let step = iv.width() / n;
            let mut local: Option<(f64, f64)> = None;
            // `n` is at most 2π / GRID_STEP + 1, so the cast is exact.
            for i in 0..(n as usize) {
                let psi = iv.lo + (i as f64 + 0.5) * step;
                let c = search.cost_or_inf(gc, psi);
                if local.is_none_or(|(b, _)| c < b) {
                    local = Some((c, psi));
                }
            }
            if let Some((seed_gc, seed_psi)) = seed {
                if seed_gc == gc && iv.contains(seed_psi) {
                    if let Some((c, q)) = search.cost(gc, seed_psi) {
                        offer(
                            c,
                            IkSolution {
                                q,
                                gc,
                                psi: seed_psi,
                            },
                        );
                    }
                }
            }
            if let Some((c0, psi0)) = local.filter(|(c, _)| c.is_finite()) {
                let psi = search.golden(gc, (psi0 - step).max(iv.lo), (psi0 + step).min(iv.hi));
                if let Some((c, q)) = search.cost(gc, psi).filter(|(c, _)| *c <= c0) {
                    offer(c, IkSolution { q, gc, psi });
                } else if let Some((c, q)) = search.cost(gc, psi0) {
                    offer(c, IkSolution { q, gc, psi: psi0 });
                }
            }
        }
    }
    best.map(|(_, s)| s).ok_or(IkError::NoFeasiblePsi)
}
