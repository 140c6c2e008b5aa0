//! The two clocks of the system, as distinct types so they cannot be mixed.
//!
//! - [`RobotTime`]: the controller's trajectory clock in ns, driven by the robot's FRI time
//!   stamps. Segment start times (`Segment::t0_ns`) and `ControllerState::t_ns` are on it.
//! - [`MonoNs`]: the host's CLOCK_MONOTONIC in ns, the clock of `ControllerState::monotonic_ns`,
//!   of vision capture stamps and of planner status times (Python's `time.monotonic_ns()` reads
//!   the same clock). [`MonoNs::now`] reads it (feature `std`, Linux); it never allocates.
//!
//! Both are plain `u64` wrappers: `Copy`, ordered, `no_std`.

/// A point on the controller clock, in ns (starts at the robot's first time stamp, Unix epoch).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct RobotTime(u64);

impl RobotTime {
    /// From ns of the controller clock.
    pub const fn from_nanos(ns: u64) -> Self {
        Self(ns)
    }

    /// In ns of the controller clock.
    pub const fn as_nanos(self) -> u64 {
        self.0
    }

    /// `self − earlier` in s (0 if `earlier` is later).
    pub fn seconds_since(self, earlier: RobotTime) -> f64 {
        self.0.saturating_sub(earlier.0) as f64 * 1e-9
    }

    /// `self + ns`, saturating at the end of the clock.
    pub const fn saturating_add_nanos(self, ns: u64) -> Self {
        Self(self.0.saturating_add(ns))
    }
}

/// Host CLOCK_MONOTONIC time in ns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Default, Hash)]
pub struct MonoNs(pub u64);

impl MonoNs {
    /// Seconds from `earlier` to `self` (negative if `self` is earlier).
    pub fn secs_since(self, earlier: MonoNs) -> f64 {
        // i128 keeps the difference exact for any two u64 values.
        (i128::from(self.0) - i128::from(earlier.0)) as f64 * 1e-9
    }

    /// In ns of CLOCK_MONOTONIC.
    pub const fn as_nanos(self) -> u64 {
        self.0
    }

    /// `self + ns`, saturating at the end of the clock.
    pub const fn saturating_add_nanos(self, ns: u64) -> Self {
        Self(self.0.saturating_add(ns))
    }

    /// Now, from CLOCK_MONOTONIC. Never allocates; reads 0 if the clock cannot be read.
    #[cfg(feature = "std")]
    pub fn now() -> MonoNs {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec for the duration of the call;
        // CLOCK_MONOTONIC always exists on Linux. On failure `ts` stays zero (time 0).
        unsafe {
            libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
        }
        let secs = u64::try_from(ts.tv_sec).unwrap_or(0);
        let nanos = u64::try_from(ts.tv_nsec).unwrap_or(0);
        MonoNs(secs.saturating_mul(1_000_000_000).saturating_add(nanos))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robot_time_differences_saturate() {
        let a = RobotTime::from_nanos(1_000_000_000);
        let b = a.saturating_add_nanos(500_000_000);
        assert_eq!(b.as_nanos(), 1_500_000_000);
        assert!((b.seconds_since(a) - 0.5).abs() < 1e-12);
        assert_eq!(a.seconds_since(b), 0.0);
        assert_eq!(
            RobotTime::from_nanos(u64::MAX).saturating_add_nanos(1),
            RobotTime::from_nanos(u64::MAX)
        );
    }

    #[test]
    fn monotonic_clock_is_signed_and_does_not_go_back() {
        assert!((MonoNs(1).secs_since(MonoNs(3)) + 2e-9).abs() < 1e-18);
        let a = MonoNs::now();
        let b = MonoNs::now();
        assert!(b >= a && a.as_nanos() > 0);
    }
}
