//! The figures of the controller's exit summary ([`ExitSummary`], the last line with its prefix
//! on the controller's stderr) that the soak and the fault campaign report.

use lbrgrasp_shared::summary::ExitSummary;
use serde::Serialize;

/// Figures of the controller's exit summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ControllerExit {
    /// Datagrams that failed to decode.
    pub decode_errors: u64,
    /// Datagrams dropped for a foreign source.
    pub foreign_dropped: u64,
    /// Datagrams that decoded but carried NaN/Inf (0 if the controller does not report it).
    pub non_finite_dropped: u64,
    /// Datagrams dropped as older than one already answered (0 if not reported).
    pub out_of_order_dropped: u64,
    /// Segments rejected.
    pub rejections: u64,
    /// Reason code of the last rejection (0 = none; 100 = not accepting, e.g. fault hold).
    pub last_rejection: u64,
    /// Supervisor word at exit (flags, latched fault code in bits 16..24); the rig's own stop
    /// sets some, so it is informative only, not a fault count.
    pub supervisor_flags: u64,
    /// Whether the arm was at rest when the controller ended.
    pub stopped_at_rest: bool,
    /// Longest receive → send time of one cycle of its RT thread, in µs (0 if not reported). A
    /// value of tens of ms is the host holding the SCHED_FIFO thread off in mid-cycle.
    pub cycle_max_us: u64,
    /// Largest |τ_ext| per joint while commanding without a fault, N·m (the contact check's
    /// margin; absent from controllers before fault 108).
    pub max_external_torque_nm: Option<[f64; 7]>,
}

impl ControllerExit {
    /// Datagrams the controller dropped for any reason (decode, foreign source, NaN, order).
    pub fn datagrams_dropped(&self) -> u64 {
        self.decode_errors
            + self.foreign_dropped
            + self.non_finite_dropped
            + self.out_of_order_dropped
    }
}

/// The controller's exit summary out of its stderr text; `None` if there is none (the
/// controller did not end cleanly).
pub fn parse_controller_exit(text: &str) -> Option<ControllerExit> {
    ExitSummary::parse(text)
        .ok()
        .map(|s| ControllerExit::from(&s))
}

impl From<&ExitSummary> for ControllerExit {
    fn from(s: &ExitSummary) -> Self {
        ControllerExit {
            decode_errors: s.decode_errors,
            foreign_dropped: s.foreign_dropped,
            non_finite_dropped: s.non_finite_dropped,
            out_of_order_dropped: s.out_of_order_dropped,
            rejections: s.rejections,
            last_rejection: u64::from(s.last_rejection),
            supervisor_flags: u64::from(s.supervisor_flags),
            stopped_at_rest: s.stopped_at_rest,
            cycle_max_us: s.latency.max_us().round() as u64,
            max_external_torque_nm: Some(s.max_external_torque_nm),
        }
    }
}

#[cfg(test)]
mod tests {
    use lbrgrasp_shared::reason::Reason;
    use lbrgrasp_shared::summary::Latency;

    use super::*;

    #[test]
    fn controller_exit_summary_is_parsed() {
        // Only the figures the rig reads; the rest of the summary is shared::summary's to test.
        let summary = ExitSummary {
            foreign_dropped: 3,
            decode_errors: 17,
            out_of_order_dropped: 4,
            rejections: 5,
            last_rejection: u32::from(Reason::SegmentLate.code()),
            supervisor_flags: 0,
            stopped_at_rest: true,
            max_external_torque_nm: [1.5, 12.0, 0.3, 4.2, 0.0, 1.1, 0.1],
            latency: Latency {
                count: 62579,
                max_ns: 100_176_500,
                ..Latency::default()
            },
            ..ExitSummary::default()
        };
        let text = format!(
            "lbr-controller: up\n{}\nlatency recv->send histogram:\n",
            summary.to_line()
        );
        let c = parse_controller_exit(&text).expect("summary");
        assert_eq!(
            c,
            ControllerExit {
                decode_errors: 17,
                foreign_dropped: 3,
                non_finite_dropped: 0,
                out_of_order_dropped: 4,
                rejections: 5,
                last_rejection: 11,
                supervisor_flags: 0,
                stopped_at_rest: true,
                cycle_max_us: 100_177,
                max_external_torque_nm: Some([1.5, 12.0, 0.3, 4.2, 0.0, 1.1, 0.1]),
            }
        );
        assert_eq!(
            parse_controller_exit("lbr-controller: IPC thread panicked"),
            None
        );
    }
}
