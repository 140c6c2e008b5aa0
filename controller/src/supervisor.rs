//! Safety supervisor (DESIGN.md "Controller details", issue 4 "Supervisor").
//!
//! Checked every commanding cycle, in this order: non-finite input or torque, measured position
//! within the joint limits minus a margin, estimated velocity within the limits, tracking error
//! `|q − q_d|` within its bound, the robot's external-torque estimate (FRI
//! `monitorData.externalTorque`, measured minus model torque) against per-joint contact limits
//! held for a debounce time, and the commanded torque against the per-joint datasheet limits
//! (fri-protocol.md §5: 320, 320, 176, 176, 110, 40, 40 N·m).
//!
//! The contact check is what stops the arm pushing on a person or an obstacle: the tracking
//! bound alone lets computed torque at ω = 25 rad/s push with about `M_22 ω² · 0.05 rad` ≈
//! 100 N·m on A2 before it trips. Unmodelled payloads (a grasped tool the robot's load data
//! does not include) also show in the estimate, so the limits must sit above the heaviest
//! object's weight torque; the shipped ones were set from the campaign's largest estimate.
//!
//! The reaction to a contact (fault 108) is the same damped hold as for every other fault, at
//! the pose where the contact was detected. A compliant reaction (re-anchoring the hold at the
//! measured pose while the estimate stays over its limit: pure damping) was tried in the HIL
//! rig and dropped: a push that lasts drives the light A3 past its velocity limit within
//! 0.1 s (the robot's own safety stop), and an estimate that is wrong for good (a tool without
//! load data) would let the arm sink under that tool's weight. The stiff hold keeps the arm
//! where it was and yields only `τ_ext / (M ω²)` to a push. The session leaving
//! COMMANDING_ACTIVE and stale FRI input are reported by the cycle. A **fault** latches: the
//! controller switches to a damped hold (reference = the measured pose at the fault, zero
//! velocity and acceleration; the law then gives `u = −K_v q̇ − K_d (q − q_hold)`), drops any
//! segment, refuses new ones, and reports [`Fault::code`] until the next COMMANDING_WAIT re-arms
//! it. Torque is always clipped to the limits and its rate to `torque_rate_limit` (the rate clip
//! is a warning flag, not a fault, so a hold can still brake smoothly). Nothing here panics or
//! allocates.

use crate::Joints;

/// Supervisor limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SupervisorConfig {
    /// Joint torque limits in N·m (symmetric).
    pub torque_limit: Joints,
    /// Joint torque-rate limits in N·m/s (symmetric).
    pub torque_rate_limit: Joints,
    /// Lower joint position limits in rad.
    pub q_min: Joints,
    /// Upper joint position limits in rad.
    pub q_max: Joints,
    /// Margin inside the position limits in rad.
    pub position_margin: f64,
    /// Joint velocity limits in rad/s (symmetric).
    pub velocity_limit: Joints,
    /// Largest allowed `|q − q_d|` per joint in rad.
    pub tracking_error_max: f64,
    /// No datagram for this long while commanding is a fault, in ns.
    pub stale_timeout_ns: u64,
    /// Largest allowed `|τ_ext|` per joint in N·m (the robot's external-torque estimate).
    pub external_torque_limit: Joints,
    /// How long `|τ_ext|` must stay above its limit on one joint before the fault, in s (0 =
    /// the first cycle over it).
    pub external_torque_debounce_s: f64,
}

/// Bits of `supervisor_flags` in `controller/state` (defined in `shared::msg`).
pub use lbrgrasp_shared::msg::supervisor_flags as flags;

/// A latched fault. Codes 101..=108, distinct from segment rejection codes (1..=13).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// Torque over its limit on `joint` (code 101).
    TorqueLimit {
        /// Joint index 0..7.
        joint: u8,
    },
    /// Position outside limits minus margin on `joint` (code 102).
    PositionMargin {
        /// Joint index.
        joint: u8,
    },
    /// Velocity over its limit on `joint` (code 103).
    VelocityLimit {
        /// Joint index.
        joint: u8,
    },
    /// Tracking error over its bound on `joint` (code 104).
    TrackingError {
        /// Joint index.
        joint: u8,
    },
    /// NaN or infinity in input, reference or torque (code 105).
    NonFinite,
    /// Stale or missing FRI input (code 106).
    StaleInput,
    /// The session left COMMANDING_ACTIVE (code 107).
    SessionLeft,
    /// The external-torque estimate of `joint` over its limit for the debounce time: a
    /// contact or collision (code 108).
    ExternalTorque {
        /// Joint index.
        joint: u8,
    },
}

impl Fault {
    /// Stable reason code.
    pub const fn code(&self) -> u16 {
        match self {
            Self::TorqueLimit { .. } => 101,
            Self::PositionMargin { .. } => 102,
            Self::VelocityLimit { .. } => 103,
            Self::TrackingError { .. } => 104,
            Self::NonFinite => 105,
            Self::StaleInput => 106,
            Self::SessionLeft => 107,
            Self::ExternalTorque { .. } => 108,
        }
    }

    /// The `supervisor_flags` bit of this fault.
    pub const fn flag(&self) -> u32 {
        match self {
            Self::TorqueLimit { .. } => flags::TORQUE_LIMIT,
            Self::PositionMargin { .. } => flags::POSITION_MARGIN,
            Self::VelocityLimit { .. } => flags::VELOCITY_LIMIT,
            Self::TrackingError { .. } => flags::TRACKING_ERROR,
            Self::NonFinite => flags::NON_FINITE,
            Self::StaleInput => flags::STALE_INPUT,
            Self::SessionLeft => flags::SESSION_LEFT,
            Self::ExternalTorque { .. } => flags::EXTERNAL_TORQUE,
        }
    }
}

fn joint(i: usize) -> u8 {
    u8::try_from(i).unwrap_or(u8::MAX)
}

/// The supervisor state.
#[derive(Clone, Copy, Debug)]
pub struct Supervisor {
    cfg: SupervisorConfig,
    fault: Option<Fault>,
    flags: u32,
    last_tau: Option<Joints>,
    /// Time each joint's `|τ_ext|` has been over its limit without a break, s.
    external_over_s: Joints,
}

impl Supervisor {
    /// A healthy supervisor.
    pub fn new(cfg: SupervisorConfig) -> Self {
        Self {
            cfg,
            fault: None,
            flags: 0,
            last_tau: None,
            external_over_s: [0.0; 7],
        }
    }

    /// The limits.
    pub fn config(&self) -> &SupervisorConfig {
        &self.cfg
    }

    /// Clears the latched fault and flags (on entering COMMANDING_WAIT).
    pub fn rearm(&mut self) {
        self.fault = None;
        self.flags = 0;
        self.last_tau = None;
        self.external_over_s = [0.0; 7];
    }

    /// Latches `f` if no fault is latched yet (the first reason is kept); always sets its flag.
    /// Returns true if this call latched a new fault.
    pub fn trip(&mut self, f: Fault) -> bool {
        self.flags |= f.flag() | flags::FAULTED;
        if self.fault.is_none() {
            self.fault = Some(f);
            true
        } else {
            false
        }
    }

    /// Sets a non-fault flag (e.g. [`flags::STOPPING`]).
    pub fn set_flag(&mut self, f: u32) {
        self.flags |= f;
    }

    /// The latched fault.
    pub fn fault(&self) -> Option<Fault> {
        self.fault
    }

    /// All flags seen since the last re-arm.
    pub fn flags(&self) -> u32 {
        self.flags
    }

    /// State checks for one cycle: measured `q` (rad), estimated `qd` (rad/s), reference `q_d`
    /// (rad). `check_tracking` is false while holding after a fault. Returns the first fault found
    /// (and latches it).
    pub fn check_state(
        &mut self,
        q: &Joints,
        qd: &Joints,
        q_ref: &Joints,
        check_tracking: bool,
    ) -> Option<Fault> {
        let finite = q
            .iter()
            .chain(qd.iter())
            .chain(q_ref.iter())
            .all(|x| x.is_finite());
        let found = if !finite {
            Some(Fault::NonFinite)
        } else {
            self.first_violation(q, qd, q_ref, check_tracking)
        };
        if let Some(f) = found {
            self.trip(f);
        }
        found
    }

    fn first_violation(
        &self,
        q: &Joints,
        qd: &Joints,
        q_ref: &Joints,
        check_tracking: bool,
    ) -> Option<Fault> {
        let c = &self.cfg;
        let m = c.position_margin;
        for (i, ((x, lo), hi)) in q.iter().zip(c.q_min.iter()).zip(c.q_max.iter()).enumerate() {
            if *x < lo + m || *x > hi - m {
                return Some(Fault::PositionMargin { joint: joint(i) });
            }
        }
        for (i, (v, lim)) in qd.iter().zip(c.velocity_limit.iter()).enumerate() {
            if v.abs() > *lim {
                return Some(Fault::VelocityLimit { joint: joint(i) });
            }
        }
        if check_tracking {
            for (i, (x, r)) in q.iter().zip(q_ref.iter()).enumerate() {
                if (x - r).abs() > c.tracking_error_max {
                    return Some(Fault::TrackingError { joint: joint(i) });
                }
            }
        }
        None
    }

    /// Contact check for one cycle of `dt_s` s on the robot's external-torque estimate
    /// `tau_ext` (N·m): a joint over its limit accumulates time, a joint at or under it starts
    /// again from zero; the first joint over its limit for `external_torque_debounce_s` latches
    /// [`Fault::ExternalTorque`]. Non-finite values count as over the limit. Returns the fault
    /// found this cycle, if any.
    pub fn check_external(&mut self, tau_ext: &Joints, dt_s: f64) -> Option<Fault> {
        let dt = if dt_s.is_finite() && dt_s > 0.0 {
            dt_s
        } else {
            1e-3
        };
        let debounce = self.cfg.external_torque_debounce_s;
        let mut found = None;
        for (i, ((t, lim), over)) in tau_ext
            .iter()
            .zip(self.cfg.external_torque_limit.iter())
            .zip(self.external_over_s.iter_mut())
            .enumerate()
        {
            if t.is_nan() || t.abs() > *lim {
                // The first cycle over the limit counts as one cycle's worth of contact.
                *over += dt;
                if *over >= debounce - 1e-9 && found.is_none() {
                    found = Some(Fault::ExternalTorque { joint: joint(i) });
                }
            } else {
                *over = 0.0;
            }
        }
        if let Some(f) = found {
            self.trip(f);
        }
        found
    }

    /// Filters the commanded torque in place (N·m) for a cycle of `dt_s` s: non-finite → zero and
    /// fault; rate clip to `torque_rate_limit · dt` (warning flag); a value beyond the torque
    /// limit is clipped and latches [`Fault::TorqueLimit`]. Returns a newly latched fault, if any.
    pub fn filter_torque(&mut self, tau: &mut Joints, dt_s: f64) -> Option<Fault> {
        if !tau.iter().all(|x| x.is_finite()) {
            *tau = [0.0; 7];
            let f = Fault::NonFinite;
            return self.trip(f).then_some(f);
        }
        let mut new = None;
        let limits = self.cfg.torque_limit;
        for (i, (t, lim)) in tau.iter_mut().zip(limits.iter()).enumerate() {
            if t.abs() > *lim {
                *t = t.clamp(-lim, *lim);
                let f = Fault::TorqueLimit { joint: joint(i) };
                if self.trip(f) {
                    new = Some(f);
                }
            }
        }
        if let Some(last) = self.last_tau {
            let dt = if dt_s.is_finite() && dt_s > 0.0 {
                dt_s
            } else {
                1e-3
            };
            for ((t, l), r) in tau
                .iter_mut()
                .zip(last.iter())
                .zip(self.cfg.torque_rate_limit.iter())
            {
                let step = r * dt;
                if (*t - l).abs() > step {
                    *t = t.clamp(l - step, l + step);
                    self.flags |= flags::TORQUE_RATE;
                }
            }
        }
        self.last_tau = Some(*tau);
        new
    }

    /// Forgets the last torque (the next filtered torque is not rate-limited against it), e.g.
    /// when commanding starts from zero torque.
    pub fn reset_rate(&mut self, tau: Joints) {
        self.last_tau = Some(tau);
    }
}
