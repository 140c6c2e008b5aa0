//! Host side of `lbr-controller` (feature `std`): configuration file, RT set-up, the FRI socket,
//! the iceoryx2 bridge and publisher threads, and the RT loop that wires them to the no-alloc
//! [`Controller`](crate::Controller). The binary itself only parses arguments. For the HIL
//! test rig only, [`lockstep`] runs the same loop on the rig's simulated clock (`--lockstep`).

pub mod config;
pub mod ipc;
pub mod lockstep;
pub mod rt;
pub mod run;
pub mod socket;
