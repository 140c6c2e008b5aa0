//! lbrgrasp-controller core: FRI client state machine, control law, supervisor (no_std, no alloc).
#![cfg_attr(not(feature = "std"), no_std)]
