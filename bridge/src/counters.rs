//! What the bridge forwarded and dropped, readable from any thread while it runs, printed in
//! its periodic status line and at exit ([`Counters::line`]).

use std::fmt::Write as _;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::inbound::DropReason;

/// Samples sent to zenoh, per outgoing topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Out {
    /// `sensor_msgs/msg/JointState`.
    JointStates,
    /// `geometry_msgs/msg/PoseStamped`.
    TcpPose,
    /// Planner status.
    Status,
    /// Vision query.
    VisionQuery,
    /// Answers to commands.
    CommandAnswer,
}

impl Out {
    const ALL: [Out; 5] = [
        Self::JointStates,
        Self::TcpPose,
        Self::Status,
        Self::VisionQuery,
        Self::CommandAnswer,
    ];

    fn name(self) -> &'static str {
        match self {
            Self::JointStates => "joint_states",
            Self::TcpPose => "tcp_pose",
            Self::Status => "status",
            Self::VisionQuery => "vision_query",
            Self::CommandAnswer => "command_answer",
        }
    }
}

/// Incoming topics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum In {
    /// Commands.
    Command,
    /// Detections (counted per detection; a payload refused whole counts once).
    Detections,
}

impl In {
    fn name(self) -> &'static str {
        match self {
            Self::Command => "command",
            Self::Detections => "detections",
        }
    }
}

/// The bridge's counters.
#[derive(Debug, Default)]
pub struct Counters {
    out: [AtomicU64; 5],
    forwarded: [AtomicU64; 2],
    dropped: [[AtomicU64; DropReason::ALL.len()]; 2],
    /// Local samples that failed validation (not sent).
    invalid_local: AtomicU64,
    /// Failed iceoryx2 receives or sends and refused zenoh puts.
    errors: AtomicU64,
}

fn bump(c: &AtomicU64) {
    c.fetch_add(1, Ordering::Relaxed);
}

fn get(c: &AtomicU64) -> u64 {
    c.load(Ordering::Relaxed)
}

fn drop_index(reason: DropReason) -> usize {
    DropReason::ALL
        .iter()
        .position(|d| *d == reason)
        .unwrap_or(0)
}

impl Counters {
    fn out_slot(&self, topic: Out) -> Option<&AtomicU64> {
        self.out.get(topic as usize)
    }

    fn in_slot(&self, topic: In, reason: DropReason) -> Option<&AtomicU64> {
        self.dropped.get(topic as usize)?.get(drop_index(reason))
    }

    /// One sample sent on `topic`.
    pub fn sent(&self, topic: Out) {
        self.out_slot(topic).into_iter().for_each(bump);
    }

    /// One sample forwarded from `topic` to iceoryx2.
    pub fn forwarded(&self, topic: In) {
        self.forwarded
            .get(topic as usize)
            .into_iter()
            .for_each(bump);
    }

    /// One sample (or detection) from `topic` dropped for `reason`.
    pub fn dropped(&self, topic: In, reason: DropReason) {
        self.in_slot(topic, reason).into_iter().for_each(bump);
    }

    /// Sets the queue-full count of `topic` (kept by its subscription).
    pub fn set_queue_full(&self, topic: In, n: u64) {
        if let Some(c) = self.in_slot(topic, DropReason::QueueFull) {
            c.store(n, Ordering::Relaxed);
        }
    }

    /// One local sample that failed validation.
    pub fn invalid_local(&self) {
        bump(&self.invalid_local);
    }

    /// One failed transfer.
    pub fn error(&self) {
        bump(&self.errors);
    }

    /// Samples sent on `topic`.
    #[must_use]
    pub fn sent_count(&self, topic: Out) -> u64 {
        self.out_slot(topic).map_or(0, get)
    }

    /// Samples forwarded from `topic`.
    #[must_use]
    pub fn forwarded_count(&self, topic: In) -> u64 {
        self.forwarded.get(topic as usize).map_or(0, get)
    }

    /// Samples from `topic` dropped for `reason`.
    #[must_use]
    pub fn dropped_count(&self, topic: In, reason: DropReason) -> u64 {
        self.in_slot(topic, reason).map_or(0, get)
    }

    /// Samples from `topic` dropped for any reason.
    #[must_use]
    pub fn dropped_total(&self, topic: In) -> u64 {
        DropReason::ALL
            .iter()
            .map(|r| self.dropped_count(topic, *r))
            .sum()
    }

    /// Failed transfers.
    #[must_use]
    pub fn errors(&self) -> u64 {
        get(&self.errors)
    }

    /// `out joint_states=… …; in command=… detections=…; dropped command=N (reason=n …)
    /// detections=N (…); invalid_local=…; errors=…` — drop reasons only where non-zero.
    #[must_use]
    pub fn line(&self) -> String {
        let mut s = String::from("out");
        for t in Out::ALL {
            let _ = write!(s, " {}={}", t.name(), self.sent_count(t));
        }
        s.push_str("; in");
        for t in [In::Command, In::Detections] {
            let _ = write!(s, " {}={}", t.name(), self.forwarded_count(t));
        }
        s.push_str("; dropped");
        for t in [In::Command, In::Detections] {
            let _ = write!(s, " {}={}", t.name(), self.dropped_total(t));
            let reasons: Vec<String> = DropReason::ALL
                .iter()
                .filter(|r| self.dropped_count(t, **r) > 0)
                .map(|r| format!("{}={}", r.name(), self.dropped_count(t, *r)))
                .collect();
            if !reasons.is_empty() {
                let _ = write!(s, " ({})", reasons.join(" "));
            }
        }
        let _ = write!(
            s,
            "; invalid_local={}; errors={}",
            get(&self.invalid_local),
            self.errors()
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_shows_totals_and_non_zero_reasons() {
        let c = Counters::default();
        c.sent(Out::JointStates);
        c.forwarded(In::Command);
        c.dropped(In::Detections, DropReason::NonFinite);
        c.dropped(In::Detections, DropReason::NonFinite);
        c.set_queue_full(In::Detections, 5);
        let line = c.line();
        assert!(line.starts_with("out joint_states=1 tcp_pose=0"), "{line}");
        assert!(line.contains("in command=1 detections=0"), "{line}");
        assert!(
            line.contains("detections=7 (non_finite=2 queue_full=5)"),
            "{line}"
        );
        assert_eq!(c.dropped_total(In::Command), 0);
    }
}
