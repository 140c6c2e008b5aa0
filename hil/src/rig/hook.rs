//! How a fault scenario hooks into one trial: what it may change before the trial starts, what it
//! sees and touches every world-loop iteration, and when it is called.

use std::sync::Mutex;

use lbrgrasp_shared::msg;

use crate::rig::bus::RigBus;
use crate::rig::children::ChildProc;
use crate::robot::{MockFriConfig, MockRobotHandle, RobotState};
use crate::world::scene::Scene;

/// What a fault scenario (`lbr-hil faults`) may change about a trial before it starts.
/// [`crate::rig::run_trial`] uses the defaults, which are the plain trial.
#[derive(Debug, Clone)]
pub struct RigSetup {
    /// The mock robot's settings (faults, quality window, recorder).
    pub robot: MockFriConfig,
    /// `--robot` of the controller (default: the mock robot's exact address); e.g.
    /// `127.0.0.1:0` makes the controller accept datagrams from any port of that IP.
    pub controller_robot: Option<String>,
    /// Extra lines appended to the run's `controller.toml` (TOML text).
    pub controller_toml_extra: String,
    /// Keep going when commanding ends (the scenario is about it); otherwise it ends the trial.
    pub tolerate_session_loss: bool,
    /// Keep going when a child exits (the scenario kills or restarts it).
    pub tolerate_child_exit: bool,
    /// Decode every received command for [`TorqueFigures`] (keeps the datagram bytes in the
    /// robot's recorder).
    pub record_torque: bool,
}

/// Everything a [`TrialHook`] may touch in one world-loop iteration.
pub struct HookCtx<'a> {
    /// Scene time in s (0 = the command was about to be sent).
    pub t_s: f64,
    /// The mock robot.
    pub robot: &'a MockRobotHandle,
    /// The robot's state read this iteration.
    pub robot_state: &'a RobotState,
    /// The controller process.
    pub controller: &'a mut ChildProc,
    /// The planner process.
    pub planner: &'a mut ChildProc,
    /// The rig's IPC ports (planner/command publisher among them).
    pub bus: &'a mut RigBus,
    /// The world (objects can be moved or hidden from the camera).
    pub scene: &'a Mutex<Scene>,
    /// Controller states received this iteration, oldest first.
    pub states: &'a [msg::ControllerState],
    /// Planner statuses received this iteration, oldest first.
    pub statuses: &'a [msg::PlannerStatus],
    /// The controller's FRI address (its UDP port on loopback).
    pub controller_addr: std::net::SocketAddr,
    /// Progress lines (the trial's log).
    pub progress: &'a mut dyn FnMut(&str),
}

/// A fault scenario's hooks into one trial. Every method has a do-nothing default.
pub trait TrialHook {
    /// Adjusts the set-up before anything starts.
    fn setup(&mut self, _setup: &mut RigSetup) {}
    /// Called once the run's IPC prefix is known and before the children start (services the
    /// scenario creates here get its QoS, e.g. a second segment publisher).
    fn before_children(&mut self, _prefix: &str) -> Result<(), HookError> {
        Ok(())
    }
    /// Called every world-loop iteration ([`crate::rig::WORLD_PERIOD`]) after the rig's own checks;
    /// `Some(reason)` ends the trial (counted as not done, with that reason).
    fn tick(&mut self, _ctx: &mut HookCtx<'_>) -> Option<String> {
        None
    }
    /// While `true`, the planner's Done/Failed does not end the trial yet (the scenario is
    /// still measuring); the trial then ends with the planner's outcome once it turns `false`,
    /// or with the reason [`TrialHook::tick`] returns.
    fn busy(&self) -> bool {
        false
    }
    /// Called after the children were stopped, before the report is written; the controller
    /// and planner stderr logs are complete.
    fn after(&mut self, _controller: &ChildProc, _planner: &ChildProc) {}
}

/// The plain trial: no hooks.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoHook;

impl TrialHook for NoHook {}

/// Why a scenario could not prepare its part of a trial (e.g. a port of its own did not open).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct HookError(pub String);
