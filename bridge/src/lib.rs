//! lbrgrasp-bridge: the link between this host's iceoryx2 services and zenoh, ROS 2 compatible on
//! the wire.
//!
//! [`ros2`] holds the wire format (CDR, message types, RIHS01 type hashes, rmw_zenoh key
//! expressions, liveliness tokens and attachments). Decoders take untrusted bytes: they return
//! typed errors and never panic.
#![cfg_attr(
    not(test),
    deny(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing
    )
)]

pub mod ros2;
