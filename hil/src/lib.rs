//! lbrgrasp-hil: the hardware-in-the-loop rig, in layers from the bottom up.
//!
//! * [`robot`]: the mock FRI robot (the Sunrise side of the wire): its dynamics, link faults,
//!   connection-quality judgement, wire codec and recorder.
//! * [`world`]: what the robot acts on and sees: the scene, the gripper, the vision stand-in and
//!   their configuration.
//! * [`rig`]: one trial with the real controller and planner binaries against the mock robot and
//!   the world, its children, its IPC bus, host measurements, and its report.
//! * [`runs`]: what is built from trials: the grasp campaign, the soak and the fault campaign.
//! * [`cli`]: the `lbr-hil` subcommands.

pub mod cli;
pub mod rig;
pub mod robot;
pub mod runs;
pub mod world;
