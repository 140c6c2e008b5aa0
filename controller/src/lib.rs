//! lbrgrasp-controller core: FRI client state machine, control law, supervisor (no_std, no alloc).
//!
//! One [`cycle::Controller`] owns everything the RT thread needs: robot clock ([`time`]), velocity
//! estimate ([`velocity`]), reference manager ([`mod@reference`], segments from `shared::traj`),
//! computed-torque law ([`law`]), safety supervisor ([`supervisor`]) and the FRI client rules
//! ([`client`]). Its `on_datagram` is the whole cycle: decode → state machine → interpolate →
//! computed torque → supervisor → encode. It never allocates, never blocks and never panics
//! (tests: `tests/no_alloc.rs`; cost: `benches/cycle.rs`). The binary `lbr-controller` adds the
//! socket, RT set-up, IPC threads and configuration (feature `std`).
#![cfg_attr(not(feature = "std"), no_std)]
// No panics outside tests (clippy.toml exempts test code).
#![deny(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::indexing_slicing
)]

pub mod client;
pub mod config;
pub mod cycle;
#[cfg(feature = "std")]
pub mod host;
pub mod law;
pub mod reference;
pub mod supervisor;
pub mod time;
pub mod velocity;

pub use config::ControllerConfig;
pub use cycle::{Controller, CycleError};

/// Joint values as a plain array (rad, rad/s, N·m … depending on use).
pub type Joints = [f64; lbrgrasp_shared::DOF];
