//! The rig's iceoryx2 ports (DESIGN.md "IPC"): it publishes `planner/command` (the user) and
//! subscribes `planner/status`, `controller/state` (for q_d and the controller's figures) and
//! `gripper/command`, and publishes `gripper/state` (the rig plays the gripper driver). Creator QoS comes from
//! `shared::msg::SERVICE_*`, so whichever process opens a service first creates it identically.
//!
//! Every received payload is validated before use; invalid ones are counted and dropped.
//! iceoryx2 `ipc::Service` ports are single-threaded: the rig's world loop owns this struct.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use lbrgrasp_shared::ipc::{node, open_service, IpcError, OpenService, Svc};
use lbrgrasp_shared::msg::{
    ControllerState, GripperCommand, GripperState, PlannerCommand, PlannerStatus,
    SERVICE_CONTROLLER_STATE, SERVICE_GRIPPER_COMMAND, SERVICE_GRIPPER_STATE,
    SERVICE_PLANNER_COMMAND, SERVICE_PLANNER_STATUS,
};

/// The services, kept alive with the ports.
type Services = (
    OpenService<PlannerCommand>,
    OpenService<PlannerStatus>,
    OpenService<ControllerState>,
    OpenService<GripperCommand>,
    OpenService<GripperState>,
);

/// Counters of the rig's IPC side.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BusCounters {
    /// Received payloads that failed validation (dropped).
    pub invalid: u64,
    /// Failed receives or sends.
    pub transfer_errors: u64,
}

impl BusCounters {
    /// The counters in words.
    pub fn text(&self) -> String {
        format!(
            "{} invalid messages dropped, {} transfer errors",
            self.invalid, self.transfer_errors
        )
    }
}

/// Node and ports of one rig run.
pub struct RigBus {
    _node: Node<Svc>,
    command: Publisher<Svc, PlannerCommand, ()>,
    status: Subscriber<Svc, PlannerStatus, ()>,
    state: Subscriber<Svc, ControllerState, ()>,
    gripper: Subscriber<Svc, GripperCommand, ()>,
    gripper_state: Publisher<Svc, GripperState, ()>,
    _services: Services,
    /// What was dropped.
    pub counters: BusCounters,
}

impl std::fmt::Debug for RigBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RigBus")
            .field("counters", &self.counters)
            .finish_non_exhaustive()
    }
}

impl RigBus {
    /// Opens (or creates) the five services under `prefix` and their ports.
    pub fn open(prefix: &str) -> Result<Self, IpcError> {
        let node = node(None)?;
        let cmd = open_service::<PlannerCommand>(&node, prefix, &SERVICE_PLANNER_COMMAND)?;
        let status = open_service::<PlannerStatus>(&node, prefix, &SERVICE_PLANNER_STATUS)?;
        let state = open_service::<ControllerState>(&node, prefix, &SERVICE_CONTROLLER_STATE)?;
        let gripper = open_service::<GripperCommand>(&node, prefix, &SERVICE_GRIPPER_COMMAND)?;
        let gripper_state = open_service::<GripperState>(&node, prefix, &SERVICE_GRIPPER_STATE)?;
        let command = cmd.publisher()?;
        let status_sub = status.subscriber()?;
        let state_sub = state.subscriber()?;
        let gripper_sub = gripper.subscriber()?;
        let gripper_state_pub = gripper_state.publisher()?;
        Ok(Self {
            _node: node,
            command,
            status: status_sub,
            state: state_sub,
            gripper: gripper_sub,
            gripper_state: gripper_state_pub,
            _services: (cmd, status, state, gripper, gripper_state),
            counters: BusCounters::default(),
        })
    }

    /// Publishes a command; returns the number of subscribers reached (0 = planner not there yet).
    pub fn send_command(&mut self, cmd: PlannerCommand) -> usize {
        match self.command.send_copy(cmd) {
            Ok(n) => n,
            Err(_) => {
                self.counters.transfer_errors += 1;
                0
            }
        }
    }

    /// Publishes the gripper's state (the driver's report).
    pub fn send_gripper_state(&mut self, s: GripperState) {
        if self.gripper_state.send_copy(s).is_err() {
            self.counters.transfer_errors += 1;
        }
    }

    /// Next valid planner status, if any.
    pub fn next_status(&mut self) -> Option<PlannerStatus> {
        next_valid(&self.status, &mut self.counters, |v| v.validate().is_ok())
    }

    /// Next valid controller state, if any.
    pub fn next_state(&mut self) -> Option<ControllerState> {
        next_valid(&self.state, &mut self.counters, |v| v.validate().is_ok())
    }

    /// Next valid gripper command, if any.
    pub fn next_gripper(&mut self) -> Option<GripperCommand> {
        next_valid(&self.gripper, &mut self.counters, |v| v.validate().is_ok())
    }
}

/// Drains `sub` up to the next payload that `valid` accepts; payloads it refuses and transfer
/// errors are counted in `counters`.
fn next_valid<T: core::fmt::Debug + Copy + ZeroCopySend>(
    sub: &Subscriber<Svc, T, ()>,
    counters: &mut BusCounters,
    valid: impl Fn(&T) -> bool,
) -> Option<T> {
    loop {
        match sub.receive() {
            Ok(Some(s)) => {
                let v: T = *s.payload();
                if valid(&v) {
                    return Some(v);
                }
                counters.invalid += 1;
            }
            Ok(None) => return None,
            Err(_) => {
                counters.transfer_errors += 1;
                return None;
            }
        }
    }
}
