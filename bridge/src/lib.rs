//! lbrgrasp-bridge: the link between this host's iceoryx2 services and zenoh, ROS 2 compatible on
//! the wire.
//!
//! [`ros2`] holds the wire format (CDR, message types, RIHS01 type hashes, rmw_zenoh key
//! expressions, liveliness tokens and attachments). Decoders take untrusted bytes: they return
//! typed errors and never panic.
//!
//! The `lbr-bridge` process is built from the rest: [`config`] (the file and the listen
//! policy), [`services`] (the only iceoryx2 services it opens), [`telemetry`] and [`inbound`]
//! (the conversions each way, with every check an incoming sample must pass), [`clock`]
//! (monotonic time to UTC and back), [`zenoh_ros`] and [`session`] (ROS 2 endpoints on a zenoh
//! session), [`access`] (zenoh access control), [`counters`] and [`bridge`] (the loop).
//! `zenoh_ros`, `session` and `bridge` need the `zenoh` feature, as does the binary.
// No panics outside tests (clippy.toml exempts test code).
#![deny(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::indexing_slicing
)]

pub mod access;
#[cfg(feature = "zenoh")]
pub mod bridge;
pub mod clock;
pub mod config;
pub mod counters;
pub mod inbound;
pub mod ros2;
pub mod services;
#[cfg(feature = "zenoh")]
pub mod session;
pub mod telemetry;
#[cfg(feature = "zenoh")]
pub mod zenoh_ros;
