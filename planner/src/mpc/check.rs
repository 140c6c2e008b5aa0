//! The check before a plan is published: the controller's segment check (the same function,
//! [`Segment::validate`], on the controller's limits, exact between samples), the collision pairs
//! on their exact (nonlinear) signed distances (module `collision`) and the table plane on the
//! exact TCP height along the plan, both every `h/8`.
//!
//! Neither can fail for a plan of a correct solve — the solve bounds every interval with margin
//! (`Params::limit_scale`, `Params::q_margin`), and the table rows keep the samples above the
//! plane, the pair rows the bodies off the obstacles with a margin — so a failure means a solver
//! inaccuracy or a case the linearised rows miss (between samples, or a linearisation too far
//! from the solution). It is a typed outcome ([`MpcError::Check`]) with the fallback every failed
//! step has: the previous plan is kept, which the controller is already running and which ends
//! at rest. Nothing is published that the controller would refuse, so there is no publish,
//! reject and re-solve loop.

use super::*;

/// TCP heights checked per interval.
pub(super) const TABLE_CHECKS_PER_INTERVAL: u64 = 8;

impl Planner {
    /// Checks a new plan before it replaces the current one.
    pub(super) fn check_plan(&self, seg: &Segment) -> Result<(), CheckFailure> {
        seg.validate(&self.check_limits)
            .map_err(CheckFailure::Limits)?;
        self.check_collision(seg)?;
        let Some(table) = &self.params.table else {
            return Ok(());
        };
        let floor_m = table.z_min - table.check_margin;
        let points = u64::from(seg.n.saturating_sub(1)) * TABLE_CHECKS_PER_INTERVAL;
        for i in 0..=points {
            let dt = seg.h_ns.saturating_mul(i) / TABLE_CHECKS_PER_INTERVAL;
            let q = JointVector::from(seg.eval(seg.t0_ns.saturating_add(dt)).q);
            let (z_m, _) = ik::point_height_and_gradient(&q, &table.tcp_offset);
            // Written so that a NaN height fails.
            if z_m.is_nan() || z_m < floor_m {
                return Err(CheckFailure::Table {
                    t_s: dt as f64 / 1e9,
                    z_m,
                    floor_m,
                });
            }
        }
        Ok(())
    }
}
