//! The daemon on iceoryx2: its ports and the loop that feeds them to a [`Core`].

use super::{Core, Optimizer, Outbox};
use crate::filter::MonoNs;
use crate::ipc::{Bus, IpcError};
use crate::task::Kinematics;
use lbrgrasp_shared::msg::{
    self, ControllerState, GripperCommand, ObjectPose, PlannerCommand, PlannerStatus, SegmentMsg,
    VisionQuery,
};
use std::time::Duration;

/// iceoryx2 ports of the daemon.
pub struct Ports {
    query: crate::ipc::Pub<VisionQuery>,
    segment: crate::ipc::Pub<SegmentMsg>,
    status: crate::ipc::Pub<PlannerStatus>,
    gripper: crate::ipc::Pub<GripperCommand>,
    command: crate::ipc::Sub<PlannerCommand>,
    pose: crate::ipc::Sub<ObjectPose>,
    state: crate::ipc::Sub<ControllerState>,
    gripper_state: crate::ipc::Sub<msg::GripperState>,
}

impl Ports {
    /// Opens every service of the daemon.
    pub fn open(bus: &Bus) -> Result<Self, IpcError> {
        Ok(Self {
            query: bus.publisher(&msg::SERVICE_VISION_QUERY)?,
            segment: bus.publisher(&msg::SERVICE_SEGMENT)?,
            status: bus.publisher(&msg::SERVICE_PLANNER_STATUS)?,
            gripper: bus.publisher(&msg::SERVICE_GRIPPER_COMMAND)?,
            command: bus.subscriber(&msg::SERVICE_PLANNER_COMMAND)?,
            pose: bus.subscriber(&msg::SERVICE_OBJECT_POSE)?,
            state: bus.subscriber(&msg::SERVICE_CONTROLLER_STATE)?,
            gripper_state: bus.subscriber(&msg::SERVICE_GRIPPER_STATE)?,
        })
    }

    /// Hands every waiting input to `core`, received at host time `now`: controller states,
    /// commands (their replies go to `out`), poses, gripper states.
    pub(super) fn drain<O: Optimizer, K: Kinematics>(
        &self,
        core: &mut Core<O, K>,
        now: MonoNs,
        out: &mut Outbox,
    ) -> Result<(), IpcError> {
        while let Some(s) = self.state.recv()? {
            core.on_controller_state(&s, now);
        }
        while let Some(c) = self.command.recv()? {
            core.on_command(&c, now, out);
        }
        while let Some(p) = self.pose.recv()? {
            core.on_pose(&p);
        }
        while let Some(g) = self.gripper_state.recv()? {
            core.on_gripper_state(&g);
        }
        Ok(())
    }

    /// Publishes and empties `out` (segment, query, gripper command, statuses).
    pub(super) fn publish(&self, out: &mut Outbox) -> Result<(), IpcError> {
        // Late joiners of the history services (query, status, segment, gripper).
        self.query.update_connections()?;
        self.status.update_connections()?;
        self.segment.update_connections()?;
        self.gripper.update_connections()?;
        if let Some(s) = out.segment.take() {
            self.segment.send(SegmentMsg { segment: s })?;
        }
        if let Some(q) = out.query.take() {
            self.query.send(q)?;
        }
        if let Some(g) = out.gripper.take() {
            self.gripper.send(g)?;
        }
        for s in out.status.drain(..) {
            self.status.send(s)?;
        }
        Ok(())
    }
}

/// Runs the daemon loop until `stop()` returns true or a termination signal arrives.
pub fn run<O: Optimizer, K: Kinematics>(
    bus: &Bus,
    core: &mut Core<O, K>,
    mut stop: impl FnMut(&Core<O, K>) -> bool,
) -> Result<(), IpcError> {
    let ports = Ports::open(bus)?;
    let poll = Duration::from_secs_f64(core.config().daemon.poll_s);
    let mut out = Outbox::default();
    while !stop(core) {
        ports.drain(core, MonoNs::now(), &mut out)?;
        // The tick right after the poses: a re-target is planned and published in this pass.
        core.tick(MonoNs::now(), &mut out);
        ports.publish(&mut out)?;
        match bus.wait(poll) {
            Ok(()) => {}
            Err(IpcError::Terminated) => return Ok(()),
            Err(e) => return Err(e),
        }
    }
    Ok(())
}
