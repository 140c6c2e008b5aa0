//! lbrgrasp-hil: mock FRI robot, simulation, scene, vision stand-in, campaigns and reports.

pub mod gripper;
pub mod report;
pub mod scene;
pub mod vision;

// The HIL rig (one trial with the real binaries) and trial campaigns.
pub mod campaign;
pub mod rig;

// Issue 8's fault campaign on the rig.
pub mod faults;

// Issue 8's soak: grasp after grasp on the rig with random faults.
pub mod soak;

// Mock FRI robot, its simulation and link faults; `lbr-hil` subcommands.
pub mod cli;
pub mod fault;
pub mod robot;
pub mod sim;
