//! lbrgrasp-hil: mock FRI robot, simulation, scene, vision stand-in, campaigns and reports.

pub mod gripper;
pub mod report;
pub mod scene;
pub mod vision;
