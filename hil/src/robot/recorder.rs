//! Bounded recorder of everything the mock robot sends and receives, with the robot state at
//! that moment. Keeps the newest `capacity` events (oldest dropped first, and counted).

use std::collections::VecDeque;

use lbrgrasp_shared::fri::{ConnectionQuality, SafetyState, SessionState};

/// Direction of a recorded datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Robot → client (monitoring), as handed to the link (before fault injection).
    Sent,
    /// Client → robot (command), as received from the socket.
    Received,
}

/// One recorded datagram.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Host monotonic time since the robot started, in ns.
    pub host_ns: u64,
    /// Simulated robot time, in ns.
    pub sim_ns: u64,
    /// Direction.
    pub direction: Direction,
    /// Datagram length, in bytes.
    pub len: usize,
    /// Raw bytes (empty unless the recorder keeps bytes).
    pub bytes: Vec<u8>,
    /// `sequenceCounter` of the decoded message (None if it did not decode).
    pub sequence_counter: Option<u32>,
    /// `reflectedSequenceCounter` of the decoded message.
    pub reflected_sequence_counter: Option<u32>,
    /// `FriError::code()` if the datagram did not decode, or the robot's validation reason code
    /// (1000 + [`super::Invalid`] code) if it decoded but was rejected.
    pub error_code: Option<u16>,
    /// Session state after handling the datagram.
    pub session: SessionState,
    /// Quality at that moment.
    pub quality: ConnectionQuality,
    /// Safety state.
    pub safety: SafetyState,
    /// Joint positions, in rad.
    pub q: [f64; 7],
    /// Joint velocities, in rad/s.
    pub qd: [f64; 7],
}

/// The recorder.
#[derive(Debug, Clone, Default)]
pub struct Recorder {
    events: VecDeque<Event>,
    capacity: usize,
    keep_bytes: bool,
    /// Events dropped because the recorder was full.
    pub overwritten: u64,
}

impl Recorder {
    /// A recorder keeping the newest `capacity` events.
    pub fn new(capacity: usize, keep_bytes: bool) -> Self {
        Self {
            events: VecDeque::with_capacity(capacity.min(1 << 16)),
            capacity,
            keep_bytes,
            overwritten: 0,
        }
    }

    /// Record one event (`bytes` is dropped unless configured to keep it).
    pub fn push(&mut self, mut e: Event) {
        if self.capacity == 0 {
            self.overwritten += 1;
            return;
        }
        if !self.keep_bytes {
            e.bytes = Vec::new();
        }
        if self.events.len() >= self.capacity {
            self.events.pop_front();
            self.overwritten += 1;
        }
        self.events.push_back(e);
    }

    /// Copy of the recorded events, oldest first.
    pub fn events(&self) -> Vec<Event> {
        self.events.iter().cloned().collect()
    }

    /// Take the recorded events, oldest first, leaving the recorder empty.
    pub fn take(&mut self) -> Vec<Event> {
        self.events.drain(..).collect()
    }

    /// Number of events held.
    pub fn len(&self) -> usize {
        self.events.len()
    }

    /// Whether no event is held.
    pub fn is_empty(&self) -> bool {
        self.events.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(n: u64) -> Event {
        Event {
            host_ns: n,
            sim_ns: n,
            direction: Direction::Sent,
            len: 3,
            bytes: vec![1, 2, 3],
            sequence_counter: Some(n as u32),
            reflected_sequence_counter: None,
            error_code: None,
            session: SessionState::Idle,
            quality: ConnectionQuality::Poor,
            safety: SafetyState::NormalOperation,
            q: [0.0; 7],
            qd: [0.0; 7],
        }
    }

    #[test]
    fn bounded_keeps_newest() {
        let mut r = Recorder::new(3, false);
        for n in 0..5 {
            r.push(ev(n));
        }
        let e = r.events();
        assert_eq!(
            e.iter().map(|e| e.host_ns).collect::<Vec<_>>(),
            vec![2, 3, 4]
        );
        assert!(e.iter().all(|e| e.bytes.is_empty() && e.len == 3));
        assert_eq!(r.overwritten, 2);
        assert_eq!(r.take().len(), 3);
        assert!(r.is_empty());
    }
}
