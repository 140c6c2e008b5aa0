//! Robot time: the controller's trajectory clock (DESIGN.md "Time, segments and the atomic swap").
//!
//! The robot is the clock. [`RobotClock`] advances with `monitorData.timestamp` of each FRI
//! message (fri-protocol.md §2.4, §3 "Timestamps"); when the stamp is absent, goes backwards, or
//! jumps by more than the configured bound, it advances by one `sendPeriod` instead and counts a
//! jump. [`RobotTime`] (from `shared::time`) is its own type so it cannot be mixed with host
//! monotonic time.

pub use lbrgrasp_shared::time::RobotTime;

/// Fallback period when the robot does not send `sendPeriod`, in ns (1 ms).
const DEFAULT_PERIOD_NS: u64 = 1_000_000;

/// The controller clock, driven by robot time stamps.
#[derive(Clone, Copy, Debug, Default)]
pub struct RobotClock {
    now: RobotTime,
    last_stamp_ns: Option<u64>,
    started: bool,
    jumps: u64,
}

impl RobotClock {
    /// Advances the clock for one received message and returns the new time.
    /// `stamp_ns`: the message's time stamp in ns (None if absent); `send_period_ms` from
    /// `connectionInfo` (0 = absent → 1 ms); `max_step_ns`: largest stamp increment accepted as
    /// real (larger, zero or negative increments count as a jump and advance one period).
    pub fn update(
        &mut self,
        stamp_ns: Option<u64>,
        send_period_ms: u32,
        max_step_ns: u64,
    ) -> RobotTime {
        let period = if send_period_ms == 0 {
            DEFAULT_PERIOD_NS
        } else {
            u64::from(send_period_ms) * 1_000_000
        };
        if !self.started {
            self.started = true;
            self.now = RobotTime::from_nanos(stamp_ns.unwrap_or(0));
        } else {
            let step = match (stamp_ns, self.last_stamp_ns) {
                (Some(s), Some(l)) if s > l && s - l <= max_step_ns => s - l,
                (Some(_), Some(_)) => {
                    self.jumps += 1;
                    period
                }
                _ => period,
            };
            self.now = self.now.saturating_add_nanos(step);
        }
        if stamp_ns.is_some() {
            self.last_stamp_ns = stamp_ns;
        }
        self.now
    }

    /// Current time.
    pub fn now(&self) -> RobotTime {
        self.now
    }

    /// Number of rejected stamp increments (jumps) so far.
    pub fn jumps(&self) -> u64 {
        self.jumps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn follows_stamps_and_guards_jumps() {
        let mut c = RobotClock::default();
        let max = 10_000_000;
        assert_eq!(
            c.update(Some(1_000_000_000), 1, max).as_nanos(),
            1_000_000_000
        );
        assert_eq!(
            c.update(Some(1_001_000_000), 1, max).as_nanos(),
            1_001_000_000
        );
        // Backwards: one period.
        assert_eq!(
            c.update(Some(900_000_000), 1, max).as_nanos(),
            1_002_000_000
        );
        // Forward from the new stamp again.
        assert_eq!(
            c.update(Some(902_000_000), 1, max).as_nanos(),
            1_004_000_000
        );
        // Huge jump: one period.
        assert_eq!(
            c.update(Some(9_000_000_000), 2, max).as_nanos(),
            1_006_000_000
        );
        // Absent: one period (default 1 ms when sendPeriod absent).
        assert_eq!(c.update(None, 0, max).as_nanos(), 1_007_000_000);
        assert_eq!(c.jumps(), 2);
    }
}
