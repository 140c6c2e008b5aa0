//! Safety supervisor (DESIGN.md "Controller details").
//!
//! Checked every commanding cycle, in this order: non-finite input or torque, measured position
//! within the joint limits minus a margin, estimated velocity within the limits, tracking error
//! `|q − q_d|` within its bound, the robot's external-torque estimate (FRI
//! `monitorData.externalTorque`, measured minus model torque) against per-joint contact limits
//! held for a debounce time, and the commanded torque against its clip: in FRI torque mode the
//! robot adds its own gravity torque `g(q)` to the overlay, so the overlay may use only
//! `min(overlay_torque_limit, torque_limit − |g(q)|)` per joint (datasheet limits,
//! fri-protocol.md §5: 320, 320, 176, 176, 110, 40, 40 N·m; `g(q)` from the controller's model).
//!
//! The contact check is what stops the arm pushing on a person or an obstacle: the tracking
//! bound alone lets computed torque at ω = 25 rad/s push with about `M_22 ω² · 0.05 rad` ≈
//! 100 N·m on A2 before it trips. Unmodelled payloads (a grasped tool the robot's load data
//! does not include) also show in the estimate, so the limits must sit above the heaviest
//! object's weight torque; the shipped ones were set from the campaign's largest estimate.
//!
//! The reaction to a contact ([`Fault::ExternalTorque`]) is the same damped hold as for every
//! other fault, at the pose where the contact was detected. The hold is stiff on purpose: it
//! keeps the arm where it was and yields only `τ_ext / (M ω²)` to a push. A compliant hold
//! (pure damping while the estimate stays over its limit) would let a lasting push drive the
//! light A3 past its velocity limit within 0.1 s (the robot's own safety stop), and an
//! estimate that is wrong for good (a tool without load data) would let the arm sink under
//! that tool's weight. The session leaving
//! COMMANDING_ACTIVE and stale FRI input are reported by the cycle. A **fault** latches: the
//! controller switches to a damped hold (reference = the measured pose at the fault, zero
//! velocity and acceleration; the law then gives `u = −K_v q̇ − K_d (q − q_hold)`), drops any
//! segment, refuses new ones, and reports [`Fault::code`] until the next COMMANDING_WAIT re-arms
//! it. Torque is always clipped to the limits and its rate to `torque_rate_limit` (the rate clip
//! is a warning flag, not a fault, so a hold can still brake smoothly); a non-finite torque
//! latches [`Fault::NonFinite`] and the cycle sends the hold's torque instead, reached under the
//! rate clip like any other (zero is the target if that too is non-finite). Nothing here panics or
//! allocates.

use crate::Joints;
use lbrgrasp_shared::reason::Reason;

/// Supervisor limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SupervisorConfig {
    /// Joint torque limits in N·m (symmetric): what each joint can give (datasheet).
    pub torque_limit: Joints,
    /// Configured bound on the overlay torque in N·m (symmetric). The overlay is clipped to
    /// `min(overlay_torque_limit, torque_limit − |g(q)|)` per joint when the robot adds its
    /// own gravity torque (see [`Supervisor::set_gravity_torque`]).
    pub overlay_torque_limit: Joints,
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

/// A latched fault; its [`Reason`] codes are 101..=108, distinct from segment rejections.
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
    /// The wire-stable reason of this fault.
    pub const fn reason(&self) -> Reason {
        match self {
            Self::TorqueLimit { .. } => Reason::TorqueLimit,
            Self::PositionMargin { .. } => Reason::PositionMargin,
            Self::VelocityLimit { .. } => Reason::VelocityLimit,
            Self::TrackingError { .. } => Reason::TrackingError,
            Self::NonFinite => Reason::NonFinite,
            Self::StaleInput => Reason::StaleInput,
            Self::SessionLeft => Reason::SessionLeft,
            Self::ExternalTorque { .. } => Reason::ExternalTorque,
        }
    }

    /// Stable reason code (101..=108): `self.reason().code()`.
    pub const fn code(&self) -> u16 {
        self.reason().code()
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
    /// This cycle's torque clip per joint, N·m (see [`set_gravity_torque`](Self::set_gravity_torque)).
    clip: Joints,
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
            clip: Self::clip_without_gravity(&cfg),
            external_over_s: [0.0; 7],
        }
    }

    /// `min(overlay_torque_limit, torque_limit)`: the clip when the robot adds no torque.
    fn clip_without_gravity(cfg: &SupervisorConfig) -> Joints {
        let mut c = cfg.overlay_torque_limit;
        for (x, lim) in c.iter_mut().zip(cfg.torque_limit.iter()) {
            *x = x.min(*lim);
        }
        c
    }

    /// Sets this cycle's torque clip from the gravity torque `g` (N·m) the robot adds on top of
    /// the overlay (FRI torque mode): `min(overlay_torque_limit, torque_limit − |g|)`, at least
    /// 0; a non-finite `g` gives 0 on that joint. Call before [`filter_torque`](Self::filter_torque).
    pub fn set_gravity_torque(&mut self, g: &Joints) {
        let c = &self.cfg;
        let rows = c.overlay_torque_limit.iter().zip(c.torque_limit.iter());
        for ((clip, gi), (bound, lim)) in self.clip.iter_mut().zip(g.iter()).zip(rows) {
            let room = lim - gi.abs();
            *clip = if room.is_finite() {
                bound.min(room).max(0.0)
            } else {
                0.0
            };
        }
    }

    /// This cycle's torque clip per joint, N·m.
    pub fn torque_clip(&self) -> &Joints {
        &self.clip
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

    /// Filters the commanded torque in place (N·m) for a cycle of `dt_s` s: non-finite → fault
    /// and zero as the target, reached under the rate clip; rate clip to `torque_rate_limit · dt` (warning flag); a value beyond this cycle's
    /// [`torque_clip`](Self::torque_clip) is clipped and latches [`Fault::TorqueLimit`]. Returns a newly latched fault, if any.
    /// Call once per cycle, on the torque that is sent: it is the origin of the next rate clip.
    pub fn filter_torque(&mut self, tau: &mut Joints, dt_s: f64) -> Option<Fault> {
        let new = self.check_torque(tau);
        if !tau.iter().all(|x| x.is_finite()) {
            // Towards zero, under the rate clip below: a moving arm is braked by the next
            // cycles' damped hold, not left with a torque step.
            *tau = [0.0; 7];
        }
        for (t, lim) in tau.iter_mut().zip(self.clip.iter()) {
            // min/max rather than clamp: no panic path even for a bad clip.
            *t = t.max(-lim).min(*lim);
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

    /// Checks a torque (N·m) against this cycle's clip without filtering it: a non-finite value
    /// latches [`Fault::NonFinite`], a value beyond the clip [`Fault::TorqueLimit`]. Returns a
    /// newly latched fault, so the cycle can switch to the hold before filtering what it sends.
    pub fn check_torque(&mut self, tau: &Joints) -> Option<Fault> {
        if !tau.iter().all(|x| x.is_finite()) {
            let f = Fault::NonFinite;
            return self.trip(f).then_some(f);
        }
        let mut new = None;
        let clip = self.clip;
        for (i, (t, lim)) in tau.iter().zip(clip.iter()).enumerate() {
            if t.abs() > *lim {
                let f = Fault::TorqueLimit { joint: joint(i) };
                if self.trip(f) {
                    new = Some(f);
                }
            }
        }
        new
    }

    /// Forgets the last torque (the next filtered torque is not rate-limited against it), e.g.
    /// when commanding starts from zero torque.
    pub fn reset_rate(&mut self, tau: Joints) {
        self.last_tau = Some(tau);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMIT: Joints = [10.0, 10.0, 5.0, 5.0, 2.0, 1.0, 1.0];

    fn cfg() -> SupervisorConfig {
        SupervisorConfig {
            torque_limit: LIMIT,
            overlay_torque_limit: LIMIT,
            torque_rate_limit: [1000.0; 7],
            q_min: [-1.0; 7],
            q_max: [1.0; 7],
            position_margin: 0.1,
            velocity_limit: [2.0; 7],
            tracking_error_max: 0.05,
            stale_timeout_ns: 20_000_000,
            external_torque_limit: [30.0; 7],
            external_torque_debounce_s: 0.005,
        }
    }

    fn with_joint(v: f64, j: usize) -> Joints {
        let mut x = [0.0; 7];
        x[j] = v;
        x
    }

    #[test]
    fn trip_keeps_the_first_fault_and_every_flag() {
        let mut s = Supervisor::new(cfg());
        assert!(s.trip(Fault::StaleInput));
        assert!(!s.trip(Fault::TorqueLimit { joint: 2 }));
        assert_eq!(s.fault(), Some(Fault::StaleInput));
        assert_eq!(
            s.flags(),
            flags::STALE_INPUT | flags::TORQUE_LIMIT | flags::FAULTED
        );
        assert_eq!(s.fault().map(|f| f.reason()), Some(Reason::StaleInput));
    }

    #[test]
    fn a_flag_is_not_a_fault_and_rearm_clears_everything() {
        let mut s = Supervisor::new(cfg());
        s.set_flag(flags::STOPPING);
        assert_eq!((s.fault(), s.flags()), (None, flags::STOPPING));
        s.trip(Fault::SessionLeft);
        s.rearm();
        assert_eq!((s.fault(), s.flags()), (None, 0));
    }

    #[test]
    fn state_checks_in_order() {
        let mut s = Supervisor::new(cfg());
        let z = [0.0; 7];
        assert_eq!(s.check_state(&z, &z, &z, true), None);
        assert_eq!(s.flags(), 0);
        // Position first: inside the limits but within the margin, on both sides.
        let f = s.check_state(&with_joint(0.95, 3), &with_joint(5.0, 0), &z, true);
        assert_eq!(f, Some(Fault::PositionMargin { joint: 3 }));
        let mut s = Supervisor::new(cfg());
        let f = s.check_state(&with_joint(-0.95, 1), &z, &z, true);
        assert_eq!(f, Some(Fault::PositionMargin { joint: 1 }));
        // Then velocity, then tracking.
        let mut s = Supervisor::new(cfg());
        let f = s.check_state(&with_joint(0.1, 6), &with_joint(-2.5, 4), &z, true);
        assert_eq!(f, Some(Fault::VelocityLimit { joint: 4 }));
        let mut s = Supervisor::new(cfg());
        let f = s.check_state(&with_joint(0.1, 6), &z, &z, true);
        assert_eq!(f, Some(Fault::TrackingError { joint: 6 }));
        assert_eq!(s.fault(), f, "latched");
    }

    #[test]
    fn tracking_is_not_checked_while_holding() {
        let mut s = Supervisor::new(cfg());
        let z = [0.0; 7];
        assert_eq!(s.check_state(&with_joint(0.5, 2), &z, &z, false), None);
    }

    #[test]
    fn non_finite_state_is_a_fault() {
        let z = [0.0; 7];
        for (q, qd, r) in [
            (with_joint(f64::NAN, 0), z, z),
            (z, with_joint(f64::INFINITY, 1), z),
            (z, z, with_joint(f64::NEG_INFINITY, 2)),
        ] {
            let mut s = Supervisor::new(cfg());
            assert_eq!(s.check_state(&q, &qd, &r, true), Some(Fault::NonFinite));
            assert_ne!(s.flags() & flags::NON_FINITE, 0);
        }
    }

    #[test]
    fn contact_is_debounced_and_a_break_restarts_the_count() {
        let mut s = Supervisor::new(cfg());
        let over = with_joint(-35.0, 1);
        for _ in 0..4 {
            assert_eq!(s.check_external(&over, 1e-3), None);
        }
        // One cycle under the limit starts again from zero.
        assert_eq!(s.check_external(&with_joint(29.0, 1), 1e-3), None);
        for _ in 0..4 {
            assert_eq!(s.check_external(&over, 1e-3), None);
        }
        assert_eq!(
            s.check_external(&over, 1e-3),
            Some(Fault::ExternalTorque { joint: 1 })
        );
        assert_eq!(s.fault(), Some(Fault::ExternalTorque { joint: 1 }));
    }

    #[test]
    fn contact_counts_nan_as_over_and_a_bad_dt_as_one_millisecond() {
        let mut s = Supervisor::new(cfg());
        let nan = with_joint(f64::NAN, 5);
        for _ in 0..4 {
            assert_eq!(s.check_external(&nan, f64::NAN), None);
        }
        assert_eq!(
            s.check_external(&nan, -1.0),
            Some(Fault::ExternalTorque { joint: 5 })
        );
        let mut c = cfg();
        c.external_torque_debounce_s = 0.0;
        let mut s = Supervisor::new(c);
        assert!(s.check_external(&with_joint(31.0, 0), 1e-3).is_some());
    }

    #[test]
    fn torque_over_its_limit_is_clipped_and_latched() {
        let mut s = Supervisor::new(cfg());
        let mut tau = with_joint(-7.0, 3);
        assert_eq!(
            s.filter_torque(&mut tau, 1e-3),
            Some(Fault::TorqueLimit { joint: 3 })
        );
        assert_eq!(tau, with_joint(-5.0, 3));
        // Already latched: clipped again, no new fault.
        let mut tau = with_joint(-7.0, 3);
        assert_eq!(s.filter_torque(&mut tau, 1e-3), None);
        assert_eq!(tau, with_joint(-5.0, 3));
    }

    #[test]
    fn non_finite_torque_becomes_zero() {
        let mut s = Supervisor::new(cfg());
        let mut tau = with_joint(f64::NAN, 0);
        assert_eq!(s.filter_torque(&mut tau, 1e-3), Some(Fault::NonFinite));
        assert_eq!(tau, [0.0; 7]);
        let mut tau = with_joint(f64::INFINITY, 0);
        assert_eq!(s.filter_torque(&mut tau, 1e-3), None, "already latched");
        assert_eq!(tau, [0.0; 7]);
    }

    #[test]
    fn non_finite_torque_ramps_to_zero_under_the_rate_clip() {
        let mut s = Supervisor::new(cfg());
        // The arm was braking with 4 N·m on A1; the law then gives NaN.
        s.reset_rate(with_joint(4.0, 0));
        let mut tau = with_joint(f64::NAN, 0);
        assert_eq!(s.filter_torque(&mut tau, 1e-3), Some(Fault::NonFinite));
        // 1000 N·m/s over 1 ms: 1 N·m less, not a jump to zero.
        assert!((tau[0] - 3.0).abs() < 1e-12, "{tau:?}");
        let mut tau = [f64::INFINITY; 7];
        assert_eq!(s.filter_torque(&mut tau, 1e-3), None, "already latched");
        assert!((tau[0] - 2.0).abs() < 1e-12, "{tau:?}");
    }

    #[test]
    fn torque_rate_is_clipped_as_a_warning() {
        let mut s = Supervisor::new(cfg());
        s.reset_rate([0.0; 7]);
        // 1000 N·m/s over 1 ms: at most 1 N·m per cycle.
        let mut tau = with_joint(4.0, 2);
        assert_eq!(s.filter_torque(&mut tau, 1e-3), None);
        assert!((tau[2] - 1.0).abs() < 1e-12);
        assert_eq!((s.fault(), s.flags()), (None, flags::TORQUE_RATE));
        // The next step starts from the clipped value; a bad dt counts as 1 ms.
        let mut tau = with_joint(4.0, 2);
        s.filter_torque(&mut tau, 0.0);
        assert!((tau[2] - 2.0).abs() < 1e-12);
    }

    #[test]
    fn without_a_last_torque_there_is_no_rate_clip() {
        let mut s = Supervisor::new(cfg());
        let mut tau = with_joint(4.0, 2);
        assert_eq!(s.filter_torque(&mut tau, 1e-3), None);
        assert_eq!(tau, with_joint(4.0, 2));
        assert_eq!(s.flags(), 0);
    }

    #[test]
    fn every_fault_has_its_flag_and_code() {
        let all = [
            (Fault::TorqueLimit { joint: 0 }, flags::TORQUE_LIMIT),
            (Fault::PositionMargin { joint: 0 }, flags::POSITION_MARGIN),
            (Fault::VelocityLimit { joint: 0 }, flags::VELOCITY_LIMIT),
            (Fault::TrackingError { joint: 0 }, flags::TRACKING_ERROR),
            (Fault::NonFinite, flags::NON_FINITE),
            (Fault::StaleInput, flags::STALE_INPUT),
            (Fault::SessionLeft, flags::SESSION_LEFT),
            (Fault::ExternalTorque { joint: 0 }, flags::EXTERNAL_TORQUE),
        ];
        for (i, (f, bit)) in all.iter().enumerate() {
            assert_eq!(f.flag(), *bit);
            assert!(f.reason().is_fault());
            assert_eq!(usize::from(f.code()), 101 + i);
        }
    }
}
