//! Targets that move on during the horizon (a moving object's joint tables).

use super::*;

/// Points of a [`TargetMotion`] table.
pub const MOTION_POINTS: usize = 16;

/// Targets that move on during the horizon: an object on a conveyor, a turntable or in a hand.
///
/// With static targets MP-TrajOpt plans to arrive at rest at the goal, and re-targeted at every
/// step it trails a goal moving at a constant rate by 0.7–0.9 s (`examples/track_lag.rs`): the
/// terminal rest pulls every plan back. With a motion, the cost target of sample `k` is the
/// table's value at `τ = t_k − t_ref` (linear interpolation between points `dt_s` apart; before
/// the first point the first, after the last the last: the target stands still from then on),
/// clamped to the position box, for waypoint and goal alike. The table holds IK solutions of
/// the object's predicted poses, so the target follows the object's Cartesian path exactly, not
/// a joint-space extrapolation of it. The plan then follows the target with matched velocity
/// over its first part and still ends at rest (the terminal steady state and every box limit
/// stay: each plan remains a safe, complete stop). Tolerance boxes `Q_w`, `Q_g` and the horizon
/// shrinking of §1.3 are off while the targets move (they pin a static point to a fixed
/// sample); the task decides when the waypoint is passed and when to close.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TargetMotion {
    /// Controller time in ns of the tables' first point.
    pub t_ref_ns: u64,
    /// Spacing of the points in s (> 0).
    pub dt_s: f64,
    /// Valid points (1..=MOTION_POINTS).
    pub len: usize,
    /// Waypoint (rad) at `t_ref + i·dt`.
    pub waypoint: [JointVector; MOTION_POINTS],
    /// Goal (rad) at `t_ref + i·dt`.
    pub goal: [JointVector; MOTION_POINTS],
}

impl TargetMotion {
    /// Waypoint and goal both following `table` (rad, `dt_s` s apart from `t_ref_ns` on), all
    /// `MOTION_POINTS` points valid.
    pub fn same_table(t_ref_ns: u64, dt_s: f64, table: [JointVector; MOTION_POINTS]) -> Self {
        Self {
            t_ref_ns,
            dt_s,
            len: MOTION_POINTS,
            waypoint: table,
            goal: table,
        }
    }

    /// Joint `j` of `table` at controller time `t_ns` (rad).
    pub(super) fn at(&self, table: &[JointVector; MOTION_POINTS], j: usize, t_ns: u64) -> f64 {
        let tau = (t_ns as f64 - self.t_ref_ns as f64) / 1e9;
        let x = (tau / self.dt_s).max(0.0);
        let last = self.len.clamp(1, MOTION_POINTS) - 1;
        // Validated finite and positive, so `x` is finite and ≥ 0.
        let i = (x.floor() as usize).min(last);
        let f = if i == last { 0.0 } else { x - i as f64 };
        let v = |i: usize| table.get(i).and_then(|q| q.get(j)).copied().unwrap_or(0.0);
        v(i) + f * (v((i + 1).min(last)) - v(i))
    }

    pub(super) fn validate(&self) -> bool {
        let used = self.len.clamp(1, MOTION_POINTS);
        self.dt_s.is_finite()
            && self.dt_s > 0.0
            && (1..=MOTION_POINTS).contains(&self.len)
            && self.waypoint[..used]
                .iter()
                .chain(&self.goal[..used])
                .all(|q| q.iter().all(|v| v.is_finite()))
    }
}
