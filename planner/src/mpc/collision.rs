//! The coupling terms of the coupled SOCP — the table plane and the collision pairs — as
//! linearised rows, the tests that switch the coupled form on, and the collision part of the
//! check before publishing.
//!
//! A pair is a robot body (a sphere on a DH frame) and an obstacle it must keep clear of
//! (`lbrgrasp_shared::collision`). At the linearisation point `q̄_k` of sample `k` (the shifted
//! previous plan, or the decoupled solution when that is what comes near) the pair's signed
//! distance `d(q̄_k)` and its gradient `g = ∂d/∂q` give the row
//! `gᵀ q_k + ς ≥ c − d(q̄_k) + gᵀ q̄_k` with `c` = clearance + solve margin and a slack `ς ≥ 0`
//! of cost ρ per m: an exact penalty, so the row holds whenever it can, and an infeasible
//! linearisation cannot make the solve fail. Per sample only the closest pairs within the
//! activation margin get a row ([`Collision::rows_per_sample`]); unused rows are zero.

use super::*;
use lbrgrasp_shared::collision::{dh_frames, Frames};

/// Pair distances checked per interval by the check before publishing (as the table's).
pub(super) const COLLISION_CHECKS_PER_INTERVAL: u64 = check::TABLE_CHECKS_PER_INTERVAL;

/// Every checked pair's signed distance (m) and gradient (m/rad) at `frames`, with the pair.
fn pairs<'a>(
    c: &'a Collision,
    frames: &'a Frames,
) -> impl Iterator<Item = (usize, usize, f64, JointVector)> + 'a {
    c.bodies.iter().enumerate().flat_map(move |(i, b)| {
        c.obstacles
            .iter()
            .enumerate()
            .filter_map(move |(j, o)| match (b, o) {
                (Some(b), Some(o)) if b.checks(o) => {
                    let (d, g) = b.distance(frames, o);
                    Some((i, j, d, g))
                }
                _ => None,
            })
    })
}

/// Whether the distance `d` is below `limit`, a NaN distance counting as below (an unknown
/// distance is no clearance).
fn below(d: f64, limit: f64) -> bool {
    d.is_nan() || d < limit
}

/// The smallest pair distance (m) at `q` and its pair; `+∞` without pairs, NaN wins.
pub(super) fn min_pair_distance(c: &Collision, q: &JointVector) -> (f64, Option<(usize, usize)>) {
    lbrgrasp_shared::collision::min_distance(q, &c.bodies, &c.obstacles)
}

impl Planner {
    /// The rows of the coupled form for horizon `n` linearised around `lin` (module doc): per
    /// sample the table plane first (if configured), then the closest collision pairs.
    pub(super) fn linear_rows(&self, n: usize, lin: &[JointVector]) -> TableData {
        let m = self.params.coupled_rows();
        let rows = (n - 1) * m;
        let mut td = TableData {
            grad: vec![[0.0; DOF]; rows],
            rhs: vec![0.0; rows],
            slack_weight: vec![1.0; rows],
        };
        let mut active: Vec<(f64, JointVector)> = Vec::new();
        for k in 1..n {
            let qb = lin
                .get(k)
                .or(lin.last())
                .copied()
                .unwrap_or_else(JointVector::zeros);
            let mut r = (k - 1) * m;
            let mut put = |g: &JointVector, rhs: f64, w: f64, td: &mut TableData| {
                if let (Some(dg), Some(dr), Some(dw)) = (
                    td.grad.get_mut(r),
                    td.rhs.get_mut(r),
                    td.slack_weight.get_mut(r),
                ) {
                    for (d, v) in dg.iter_mut().zip(g.iter()) {
                        *d = *v;
                    }
                    *dr = rhs;
                    *dw = w;
                }
                r += 1;
            };
            if let Some(t) = &self.params.table {
                let (z, g) = ik::point_height_and_gradient(&qb, &t.tcp_offset);
                put(&g, t.z_min - z + g.dot(&qb), t.slack_weight, &mut td);
            }
            let Some(c) = &self.params.collision else {
                continue;
            };
            let target = c.clearance_m + c.solve_margin_m;
            let frames = dh_frames(&qb);
            active.clear();
            active.extend(
                pairs(c, &frames)
                    .filter(|p| below(p.2, target + c.activation_margin_m))
                    .map(|p| (p.2, p.3)),
            );
            // Closest first; a NaN distance sorts first and its row is dropped below.
            active.sort_by(|a, b| a.0.total_cmp(&b.0));
            for (d, g) in active.iter().take(c.rows_per_sample) {
                if d.is_finite() && g.iter().all(|v| v.is_finite()) {
                    put(g, target - d + g.dot(&qb), c.slack_weight, &mut td);
                }
            }
        }
        td
    }

    /// Whether the linearisation trajectory comes within the activation margin of the table
    /// plane or of any pair's row target: then the coupled form is solved right away.
    pub(super) fn coupling_near(&self, lin: &[JointVector]) -> bool {
        let table = self.params.table.is_some_and(|t| {
            lin.iter().any(|q| {
                ik::point_height_and_gradient(q, &t.tcp_offset).0 < t.z_min + t.activation_margin
            })
        });
        table
            || self.params.collision.is_some_and(|c| {
                let limit = c.clearance_m + c.solve_margin_m + c.activation_margin_m;
                lin.iter().any(|q| below(min_pair_distance(&c, q).0, limit))
            })
    }

    /// Whether the decoupled solution `sol` crosses the table plane or comes closer to an
    /// obstacle than a pair's row target: then the coupled form is solved around it.
    pub(super) fn coupling_violated(&self, sol: &[JointVector]) -> bool {
        let table = self.params.table.is_some_and(|t| {
            sol.iter()
                .any(|q| ik::point_height_and_gradient(q, &t.tcp_offset).0 < t.z_min)
        });
        table
            || self.params.collision.is_some_and(|c| {
                let limit = c.clearance_m + c.solve_margin_m;
                sol.iter().any(|q| below(min_pair_distance(&c, q).0, limit))
            })
    }

    /// Whether a sample of a coupled solution is closer than the clearance to an obstacle (the
    /// linearisation was too far off): re-linearise around it.
    pub(super) fn collision_short(&self, sol: &[JointVector]) -> bool {
        self.params.collision.is_some_and(|c| {
            sol.iter()
                .any(|q| below(min_pair_distance(&c, q).0, c.clearance_m))
        })
    }

    /// The collision part of the check before publishing: every pair's exact distance every
    /// `h/8` along the plan at least `clearance − check_margin`.
    pub(super) fn check_collision(&self, seg: &Segment) -> Result<(), CheckFailure> {
        let Some(c) = &self.params.collision else {
            return Ok(());
        };
        let floor_m = c.clearance_m - c.check_margin_m;
        let points = u64::from(seg.n.saturating_sub(1)) * COLLISION_CHECKS_PER_INTERVAL;
        for i in 0..=points {
            let dt = seg.h_ns.saturating_mul(i) / COLLISION_CHECKS_PER_INTERVAL;
            let q = JointVector::from(seg.eval(seg.t0_ns.saturating_add(dt)).q);
            let (d, pair) = min_pair_distance(c, &q);
            if below(d, floor_m) {
                let (body, obstacle) = pair.unwrap_or((0, 0));
                return Err(CheckFailure::Collision {
                    t_s: dt as f64 / 1e9,
                    distance_m: d,
                    floor_m,
                    body,
                    obstacle,
                });
            }
        }
        Ok(())
    }
}
