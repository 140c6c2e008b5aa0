//! lbrgrasp-planner: analytic IK, MP-TrajOpt, pose filter, grasp task, language, daemon.

pub mod daemon;
pub mod filter;
pub mod ik;
pub mod ipc;
pub mod language;
pub mod mpc;
pub mod task;
