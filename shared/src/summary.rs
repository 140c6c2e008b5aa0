//! The controller's exit summary (feature `std`): what one `lbr-controller` run did, as a typed
//! value with one formatter and one parser.
//!
//! `lbr-controller` prints it as the last line of its stderr when it ends cleanly:
//! [`EXIT_SUMMARY_PREFIX`] followed by one JSON object ([`ExitSummary::to_line`]). Readers (the
//! rig, the soak, the fault campaign) take the last such line of the text with
//! [`ExitSummary::parse`]. Unknown JSON keys are ignored, so a newer controller's summary still
//! parses; a missing key is an error.

use crate::msg::supervisor_flags;
use crate::reason::Reason;
use serde::{Deserialize, Serialize};

/// Start of the summary line on the controller's stderr.
pub const EXIT_SUMMARY_PREFIX: &str = "lbr-controller exit summary: ";

/// recv → send latency of the RT loop's answered datagrams, in ns (quantiles are the upper
/// edges of 1 µs bins).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Latency {
    /// Answered datagrams measured.
    pub count: u64,
    /// Median, ns.
    pub p50_ns: u64,
    /// 90th percentile, ns.
    pub p90_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// 99.9th percentile, ns.
    pub p999_ns: u64,
    /// Longest, ns.
    pub max_ns: u64,
}

impl Latency {
    /// The longest recv → send time in µs.
    pub fn max_us(&self) -> f64 {
        self.max_ns as f64 * 1e-3
    }
}

/// What one controller run did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ExitSummary {
    /// Outcome of the real-time set-up in words (scheduling, memory lock, CPU).
    pub rt: String,
    /// Datagrams received from the robot.
    pub received: u64,
    /// Replies sent.
    pub sent: u64,
    /// Datagrams dropped for a foreign source address.
    pub foreign_dropped: u64,
    /// Datagrams that failed to decode.
    pub decode_errors: u64,
    /// Datagrams that decoded but carried NaN/Inf (dropped, not answered).
    pub non_finite_dropped: u64,
    /// Duplicated or reordered monitoring messages (dropped, not answered).
    pub out_of_order_dropped: u64,
    /// Receive timeouts.
    pub timeouts: u64,
    /// Timed-out receives that woke up late.
    pub late_wakeups: u64,
    /// Segments received over IPC.
    pub segments_in: u64,
    /// State samples published.
    pub states_out: u64,
    /// Control cycles run.
    pub cycles: u64,
    /// Id of the active segment at exit (0 = hold).
    pub active_segment: u64,
    /// Segments rejected.
    pub rejections: u64,
    /// [`Reason`] code of the last rejection (0 = none).
    pub last_rejection: u32,
    /// Supervisor word at exit ([`supervisor_flags`]: flags, latched fault code in bits 16..24).
    pub supervisor_flags: u32,
    /// Whether the arm was at rest when the loop ended.
    pub stopped_at_rest: bool,
    /// Largest |τ_ext| per joint while commanding without a fault, N·m (the contact check's
    /// margin).
    pub max_external_torque_nm: [f64; 7],
    /// recv → send latency.
    pub latency: Latency,
}

/// Why a text holds no readable exit summary.
#[derive(Debug, thiserror::Error)]
pub enum SummaryError {
    /// No line starts with [`EXIT_SUMMARY_PREFIX`] (the controller did not end cleanly).
    #[error("no controller exit summary in the text")]
    Missing,
    /// The summary line is not the expected JSON object.
    #[error("controller exit summary does not parse: {0}")]
    Json(#[from] serde_json::Error),
}

impl ExitSummary {
    /// The summary as one line: [`EXIT_SUMMARY_PREFIX`] and a JSON object, no newline.
    pub fn to_line(&self) -> String {
        // Serialising plain integers, floats, bools and a string cannot fail; an empty object
        // would still be rejected by `parse`.
        let json = serde_json::to_string(self).unwrap_or_default();
        format!("{EXIT_SUMMARY_PREFIX}{json}")
    }

    /// The summary of the last line of `text` that starts with [`EXIT_SUMMARY_PREFIX`].
    pub fn parse(text: &str) -> Result<Self, SummaryError> {
        let json = text
            .lines()
            .rev()
            .find_map(|l| l.trim_end().strip_prefix(EXIT_SUMMARY_PREFIX))
            .ok_or(SummaryError::Missing)?;
        Ok(serde_json::from_str(json)?)
    }

    /// Datagrams the controller dropped for any reason (decode, foreign source, NaN, order).
    pub fn datagrams_dropped(&self) -> u64 {
        self.decode_errors
            + self.foreign_dropped
            + self.non_finite_dropped
            + self.out_of_order_dropped
    }

    /// The reason of the last segment rejection, `None` if there was none.
    pub fn last_rejection_reason(&self) -> Option<Reason> {
        Reason::from_wire(self.last_rejection)
    }

    /// True if a fault was latched at exit.
    pub fn is_faulted(&self) -> bool {
        supervisor_flags::is_faulted(self.supervisor_flags)
    }

    /// The fault latched at exit, if any.
    pub fn fault_reason(&self) -> Option<Reason> {
        supervisor_flags::fault_reason(self.supervisor_flags)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> ExitSummary {
        ExitSummary {
            rt: "SCHED_FIFO 80, memory locked".into(),
            received: 1000,
            sent: 998,
            foreign_dropped: 3,
            decode_errors: 17,
            non_finite_dropped: 1,
            out_of_order_dropped: 4,
            timeouts: 2,
            late_wakeups: 0,
            segments_in: 40,
            states_out: 200,
            cycles: 1000,
            active_segment: 40,
            rejections: 5,
            last_rejection: u32::from(Reason::SegmentLate.code()),
            supervisor_flags: supervisor_flags::word(
                supervisor_flags::TRACKING_ERROR | supervisor_flags::FAULTED,
                Some(Reason::TrackingError),
            ),
            stopped_at_rest: true,
            max_external_torque_nm: [1.5, 12.0, 0.3, 4.2, 0.0, 1.1, 0.1],
            latency: Latency {
                count: 998,
                p50_ns: 25_000,
                p90_ns: 29_000,
                p99_ns: 51_000,
                p999_ns: 77_000,
                max_ns: 100_176_500,
            },
        }
    }

    #[test]
    fn line_round_trips_among_other_output() {
        let s = sample();
        let line = s.to_line();
        assert!(line.starts_with(EXIT_SUMMARY_PREFIX) && !line.contains('\n'));
        let text = format!("lbr-controller: listening\n{line}\nlatency histogram\n");
        let back = ExitSummary::parse(&text).unwrap();
        assert_eq!(back, s);
        assert_eq!(back.datagrams_dropped(), 25);
        assert_eq!(back.last_rejection_reason(), Some(Reason::SegmentLate));
        assert!(back.is_faulted());
        assert_eq!(back.fault_reason(), Some(Reason::TrackingError));
        assert!((back.latency.max_us() - 100_176.5).abs() < 1e-9);
    }

    #[test]
    fn the_last_summary_wins_and_bad_text_is_an_error() {
        let mut a = sample();
        a.cycles = 1;
        let b = sample();
        let text = format!("{}\n{}\n", a.to_line(), b.to_line());
        assert_eq!(ExitSummary::parse(&text).unwrap().cycles, 1000);
        assert!(matches!(
            ExitSummary::parse("lbr-controller: IPC thread panicked"),
            Err(SummaryError::Missing)
        ));
        assert!(matches!(
            ExitSummary::parse(&format!("{EXIT_SUMMARY_PREFIX}{{\"rt\":1}}")),
            Err(SummaryError::Json(_))
        ));
    }
}
