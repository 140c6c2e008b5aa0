//! Trajectory segments: one MP-TrajOpt solution, evaluated exactly between samples.
//!
//! Model (mp-trajopt.md §1.1): triple integrator per joint, state `x = (q, q̇, q̈)`, input jerk `u`
//! piecewise linear between samples (first-order hold) with step `h`:
//! `x_{k+1} = Φ x_k + Γ1 u_k + Γ2 u_{k+1}`.
//! The data layout below is the contract between planner and controller; it is `#[repr(C)]`,
//! fixed size and pointer-free so it can cross iceoryx2 as-is.

use crate::model::DOF;

/// Capacity in samples of one segment (N_max = 20 needs 21; headroom for finer steps).
pub const SEGMENT_CAPACITY: usize = 32;

/// One sample `k` of a segment, all per joint.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sample {
    /// Joint position in rad.
    pub q: [f64; DOF],
    /// Joint velocity in rad/s.
    pub qd: [f64; DOF],
    /// Joint acceleration in rad/s².
    pub qdd: [f64; DOF],
    /// Joint jerk in rad/s³ (the FOH input `u_k`).
    pub jerk: [f64; DOF],
}

/// A trajectory segment: `n` samples spaced `h_ns` apart, the first at controller time `t0_ns`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// Monotonically increasing id given by the planner (0 is never a valid id).
    pub id: u64,
    /// Time of sample 0 in ns of the controller clock (robot time).
    pub t0_ns: u64,
    /// Sample spacing in ns.
    pub h_ns: u64,
    /// Number of valid samples (2..=SEGMENT_CAPACITY).
    pub n: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Samples; only the first `n` are meaningful.
    pub samples: [Sample; SEGMENT_CAPACITY],
}

impl Default for Segment {
    fn default() -> Self {
        Self {
            id: 0,
            t0_ns: 0,
            h_ns: 0,
            n: 0,
            reserved: 0,
            samples: [Sample::default(); SEGMENT_CAPACITY],
        }
    }
}
