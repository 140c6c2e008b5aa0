//! The production implementations of the core's two dependencies: the analytic IK as the
//! task's [`Kinematics`] and MP-TrajOpt as the daemon's [`Optimizer`].

use super::{Optimizer, RobotTime, StepOut, TcpConfig};
use crate::mpc::MpcError;
use crate::task::Kinematics;
use lbrgrasp_shared::model::JointVector;
use nalgebra::{UnitQuaternion, Vector3};

/// The analytic IK of `crate::ik` as the task's [`Kinematics`], with the configured TCP;
/// solutions closer than the margin to a joint limit are refused (out of reach for the task).
pub struct AnalyticIk {
    tcp: nalgebra::Isometry3<f64>,
    margin_rad: f64,
}

impl AnalyticIk {
    /// IK for a TCP in the flange frame, keeping `margin_rad` (rad) from every joint limit.
    pub fn new(tcp: &TcpConfig, margin_rad: f64) -> Self {
        Self {
            margin_rad,
            tcp: nalgebra::Isometry3::from_parts(
                nalgebra::Translation3::from(Vector3::from(tcp.position)),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), tcp.yaw),
            ),
        }
    }
}

/// Why [`AnalyticIk`] has no solution for a pose.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum AnalyticIkError {
    /// The analytic IK itself has none.
    #[error(transparent)]
    Ik(#[from] crate::ik::IkError),
    /// Its solution is closer than the margin to a joint limit.
    #[error("joint A{} at {value:.3} rad is within {margin_rad} rad of its limit", .joint + 1)]
    NearLimit {
        /// 0-based joint index.
        joint: usize,
        /// The joint's position in rad.
        value: f64,
        /// The margin in rad.
        margin_rad: f64,
    },
}

impl Kinematics for AnalyticIk {
    type Error = AnalyticIkError;

    fn ik(
        &mut self,
        tcp_pose: &nalgebra::Isometry3<f64>,
        q_near: &JointVector,
    ) -> Result<JointVector, AnalyticIkError> {
        let q = crate::ik::nearest(tcp_pose, &self.tcp, q_near).map(|s| s.q)?;
        self.off_the_limits(q)
    }

    fn ik_along(
        &mut self,
        tcp_pose: &nalgebra::Isometry3<f64>,
        q_prev: &JointVector,
    ) -> Result<JointVector, AnalyticIkError> {
        // The branch and arm angle of `q_prev`: one analytic solve (~1 µs against ~0.4 ms for
        // the nearest-solution search), continuous along a path. A singular `q_prev` (no arm
        // angle) falls back to the search.
        let q = match crate::ik::arm_angle(q_prev) {
            Ok((gc, psi)) => crate::ik::solve(tcp_pose, &self.tcp, gc, psi)?,
            Err(_) => return self.ik(tcp_pose, q_prev),
        };
        self.off_the_limits(q)
    }

    fn fk(&mut self, q: &JointVector) -> nalgebra::Isometry3<f64> {
        crate::ik::fk(q) * self.tcp
    }
}

impl AnalyticIk {
    fn off_the_limits(&self, q: JointVector) -> Result<JointVector, AnalyticIkError> {
        // The optimiser keeps the same margin off the limits (and the controller faults
        // inside its own, smaller one): a solution closer to a limit counts as out of reach.
        let m = lbrgrasp_shared::model::Model::iiwa14();
        let (lo, hi) = (m.position_lower(), m.position_upper());
        let margin = self.margin_rad;
        let near_limit = q
            .iter()
            .zip(lo.iter().zip(hi.iter()))
            .position(|(v, (l, h))| *v < l + margin || *v > h - margin);
        match near_limit {
            Some(j) => Err(AnalyticIkError::NearLimit {
                joint: j,
                value: q.get(j).copied().unwrap_or(f64::NAN),
                margin_rad: margin,
            }),
            None => Ok(q),
        }
    }
}

/// MP-TrajOpt (`crate::mpc::Planner`) as the daemon's [`Optimizer`]; snapshots are
/// `mpc::PlannerState` (plan, clock, horizon bookkeeping), so same-t0 re-solves replay exactly.
///
/// A daemon late by more than the lead re-bases: the next plan starts a whole number of h later,
/// from the running plan's state there (`mpc::Planner::rebase`); a late start
/// after the plan has ended at rest is re-based by a reset.
pub struct MpcOptimizer {
    planner: crate::mpc::Planner,
}

impl MpcOptimizer {
    /// Builds the planner (all solver structures) from its parameters.
    pub fn new(params: crate::mpc::Params) -> Result<Self, MpcError> {
        crate::mpc::Planner::new(params).map(|planner| Self { planner })
    }
}

impl Optimizer for MpcOptimizer {
    type Snapshot = crate::mpc::PlannerState;
    type Error = MpcError;

    fn h_ns(&self) -> u64 {
        (self.planner.params().h_s * 1e9).round() as u64
    }
    fn replan_ns(&self) -> u64 {
        (self.planner.params().replan_s * 1e9).round() as u64
    }
    fn reset(&mut self, q: &JointVector, t0: RobotTime) -> Result<(), MpcError> {
        self.planner.reset(q, t0.as_nanos())
    }
    fn set_targets(
        &mut self,
        waypoint: Option<&JointVector>,
        goal: &JointVector,
        motion: Option<&crate::mpc::TargetMotion>,
    ) -> Result<(), MpcError> {
        self.planner
            .set_targets(waypoint, goal)
            .and_then(|()| self.planner.set_target_motion(motion.copied()))
    }
    fn next_t0(&self) -> RobotTime {
        RobotTime::from_nanos(self.planner.next_t0_ns())
    }
    fn rebase(&mut self, t0: RobotTime) -> Result<(), MpcError> {
        self.planner.rebase(t0.as_nanos())
    }
    fn snapshot(&self) -> Option<crate::mpc::PlannerState> {
        Some(self.planner.state())
    }
    fn restore(&mut self, s: &crate::mpc::PlannerState) {
        self.planner.set_state(s);
    }
    fn step(&mut self) -> Result<StepOut, MpcError> {
        let r = self.planner.step()?;
        Ok(StepOut {
            segment: self.planner.plan().segment,
            solve_time_s: r.solve_time_s,
            n: r.n,
            n_s: r.waypoint_index.map(|k| k + 1),
        })
    }
    fn next_q(&self) -> JointVector {
        JointVector::from(self.planner.next_initial_state().q)
    }
    fn plan_end(&self) -> RobotTime {
        RobotTime::from_nanos(self.planner.plan().segment.end_ns())
    }
}
