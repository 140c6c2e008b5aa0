//! lbrgrasp-shared: the pieces every process agrees on.
//!
//! `#![no_std]`, no `alloc`: the robot model ([`model`]) and its dynamics, the cell's collision
//! geometry ([`collision`]), trajectory segments
//! ([`traj`]), the FRI codec ([`fri`]), the IPC payloads ([`msg`]), the reasons for segment
//! rejections and faults ([`reason`]), the two clocks ([`time`]), a lock-free slot ([`slot`])
//! and the test rig's lockstep clock protocol ([`lockstep`]). The `std` feature adds the URDF
//! loader ([`urdf`]) with the embedded default model, the host clock reading, the lockstep
//! participant's socket and the controller's exit summary ([`summary`]); the `ipc`
//! feature adds iceoryx2 `ZeroCopySend` for the IPC payloads and the node and service set-up
//! ([`ipc`]).
#![cfg_attr(not(feature = "std"), no_std)]
// No panics outside tests (clippy.toml exempts test code).
#![deny(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::indexing_slicing
)]

pub mod collision;
pub mod dynamics;
pub mod fri;
#[cfg(feature = "ipc")]
pub mod ipc;
pub mod lockstep;
pub mod model;
pub mod msg;
#[cfg(feature = "std")]
pub mod net;
pub mod reason;
pub mod slot;
#[cfg(feature = "std")]
pub mod summary;
pub mod time;
pub mod traj;
#[cfg(feature = "std")]
pub mod urdf;

pub use model::{JointMatrix, JointVector, Model, DOF};
