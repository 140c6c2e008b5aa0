//! Runs built from rig trials: the grasp campaign (the seed's 50 trials), the soak (grasp after
//! grasp with random link faults) and the fault campaign (one scenario per fault).

pub mod campaign;
pub mod fault_campaign;
pub mod soak;
