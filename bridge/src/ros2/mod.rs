//! ROS 2 on the wire, as rmw_zenoh in ROS 2 Jazzy speaks it: CDR payloads ([`cdr`]), the
//! message types the bridge carries ([`msg`]), their RIHS01 type hashes ([`type_hash`]), the key
//! expressions and liveliness tokens ([`keyexpr`]) and the per-sample attachment
//! ([`attachment`]). Nothing here opens a network connection.

pub mod attachment;
pub mod cdr;
pub mod keyexpr;
pub mod msg;
pub mod type_hash;
