//! lbrgrasp-shared: the pieces every process agrees on.
//!
//! `#![no_std]`, no `alloc`. The `std` feature adds the URDF loader; the `ipc` feature adds
//! iceoryx2 `ZeroCopySend` for the IPC payloads.
#![cfg_attr(not(feature = "std"), no_std)]
#![cfg_attr(
    not(test),
    deny(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing
    )
)]

pub mod dynamics;
pub mod fri;
pub mod model;
pub mod msg;
pub mod slot;
pub mod traj;
#[cfg(feature = "std")]
pub mod urdf;

pub use model::{JointMatrix, JointVector, Model, DOF};
