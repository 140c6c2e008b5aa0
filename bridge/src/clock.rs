//! Time stamps on the wire: host CLOCK_MONOTONIC mapped to UTC and back.
//!
//! Inside the host every time is CLOCK_MONOTONIC ([`MonoNs`]): `ControllerState::monotonic_ns`
//! is read at the same instant as the robot time `t_ns`, vision capture stamps and planner status
//! times are on it too. ROS 2 stamps are UTC (ns since the Unix epoch, the system clock). The
//! bridge measures `offset = CLOCK_REALTIME − CLOCK_MONOTONIC` once at start-up
//! ([`UtcClock::measure`]: the tightest of a few monotonic–realtime–monotonic brackets) and maps
//! `utc = monotonic + offset` out and `monotonic = utc − offset` in. A later step of the system
//! clock (NTP, PTP) does not move the mapping; it is measured again when the bridge restarts.

use std::time::{SystemTime, UNIX_EPOCH};

use lbrgrasp_shared::time::MonoNs;

use crate::ros2::msg::builtin_interfaces::Time;

/// The system clock now, ns since the Unix epoch (0 before 1970, saturating after 2262).
#[must_use]
pub fn realtime_now_ns() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}

/// The fixed mapping between CLOCK_MONOTONIC and UTC.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UtcClock {
    /// `CLOCK_REALTIME − CLOCK_MONOTONIC` in ns.
    offset_ns: i128,
}

impl UtcClock {
    /// Brackets tried by [`UtcClock::measure`].
    const TRIES: usize = 16;

    /// A mapping with a known offset (`CLOCK_REALTIME − CLOCK_MONOTONIC`, ns).
    #[must_use]
    pub const fn with_offset(offset_ns: i128) -> Self {
        Self { offset_ns }
    }

    /// Measures the offset now: of a few readings `monotonic, realtime, monotonic`, the one with
    /// the shortest gap between the two monotonic readings, realtime against their midpoint.
    #[must_use]
    pub fn measure() -> Self {
        let mut best: Option<(u64, i128)> = None;
        for _ in 0..Self::TRIES {
            let a = MonoNs::now().as_nanos();
            let real = realtime_now_ns();
            let b = MonoNs::now().as_nanos();
            let gap = b.saturating_sub(a);
            let mid = i128::from(a) + i128::from(gap / 2);
            let offset = i128::from(real) - mid;
            if best.is_none_or(|(g, _)| gap < g) {
                best = Some((gap, offset));
            }
        }
        Self {
            offset_ns: best.map_or(0, |(_, o)| o),
        }
    }

    /// `CLOCK_REALTIME − CLOCK_MONOTONIC` in ns.
    #[must_use]
    pub const fn offset_ns(&self) -> i128 {
        self.offset_ns
    }

    /// UTC ns of a monotonic time (saturating to the `i64` range).
    #[must_use]
    pub fn utc_ns(&self, t: MonoNs) -> i64 {
        let utc = i128::from(t.as_nanos()) + self.offset_ns;
        i64::try_from(utc.clamp(i128::from(i64::MIN), i128::from(i64::MAX))).unwrap_or(0)
    }

    /// The ROS 2 stamp of a monotonic time (the zero time when it does not fit `int32`
    /// seconds, after 2038).
    #[must_use]
    pub fn stamp(&self, t: MonoNs) -> Time {
        Time::from_nanos(self.utc_ns(t)).unwrap_or_default()
    }

    /// The monotonic time of a UTC time in ns, `None` before the monotonic clock's zero.
    #[must_use]
    pub fn monotonic(&self, utc_ns: i64) -> Option<MonoNs> {
        u64::try_from(i128::from(utc_ns) - self.offset_ns)
            .ok()
            .map(MonoNs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mapping_goes_both_ways_and_refuses_times_before_boot() {
        let c = UtcClock::with_offset(1_700_000_000_000_000_000);
        let t = MonoNs(5_000_000_123);
        let utc = c.utc_ns(t);
        assert_eq!(utc, 1_700_000_005_000_000_123);
        assert_eq!(c.monotonic(utc), Some(t));
        assert_eq!(c.monotonic(1_000), None);
        let s = c.stamp(t);
        assert_eq!((s.sec, s.nanosec), (1_700_000_005, 123));
    }

    #[test]
    fn the_measured_offset_maps_now_to_the_system_clock() {
        let c = UtcClock::measure();
        let mapped = c.utc_ns(MonoNs::now());
        let real = realtime_now_ns();
        // Same instant within a minute: only the sign and scale of the mapping are tested.
        assert!((mapped - real).abs() < 60_000_000_000, "{mapped} vs {real}");
    }
}
