//! FRI client rules (fri-protocol.md §4.2–4.3, §8 items 4–6): which message to answer, what to
//! send in each session state, and the sequence counters.
//!
//! - Answer every `receiveMultiplier`-th message (absent/0 → every message), like the SDK's
//!   `lastSendCounter`.
//! - IDLE → send nothing; MONITORING_* → header-only command (SDK 2.x); COMMANDING_WAIT → mirror
//!   `ipoData.jointPosition` exactly (+ zero torque in TORQUE mode); COMMANDING_ACTIVE → joint
//!   position every cycle (+ torque in TORQUE mode).
//! - `sequenceCounter` from 0, +1 per sent command; `reflectedSequenceCounter` = the answered
//!   message's `sequenceCounter`.

use crate::Joints;
use lbrgrasp_shared::fri::{ClientCommandMode, Command, Monitoring, SessionState};

/// What the cycle decided to send in a commanding state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setpoint {
    /// Joint position in rad.
    pub position: Joints,
    /// Joint torque in N·m (sent only in TORQUE mode).
    pub torque: Joints,
}

/// Counters of the client side of the protocol.
#[derive(Clone, Copy, Debug, Default)]
pub struct FriClient {
    sequence: u32,
    since_send: u32,
    last_state: SessionState,
    sent: u64,
}

impl FriClient {
    /// Session state of the previous message (IDLE initially, like the SDK).
    pub fn last_state(&self) -> SessionState {
        self.last_state
    }

    /// Records the state of a new message; returns the previous one.
    pub fn observe(&mut self, state: SessionState) -> SessionState {
        core::mem::replace(&mut self.last_state, state)
    }

    /// True if this message must be answered (call once per received message).
    pub fn due(&mut self, receive_multiplier: u32) -> bool {
        self.since_send = self.since_send.saturating_add(1);
        if self.since_send >= receive_multiplier.max(1) {
            self.since_send = 0;
            true
        } else {
            false
        }
    }

    /// The command answering `m` in its session state; `setpoint` is used in COMMANDING_ACTIVE
    /// (in COMMANDING_WAIT the ipo position is mirrored and the torque is zero). `None` in IDLE.
    /// Advances the sequence counter when a command is returned.
    pub fn command(&mut self, m: &Monitoring, setpoint: &Setpoint) -> Option<Command> {
        let torque_mode = m.client_command_mode == Some(ClientCommandMode::Torque);
        let mut c = Command::header_only(self.sequence, m.sequence_counter);
        match m.session_state {
            SessionState::Idle => return None,
            SessionState::MonitoringWait | SessionState::MonitoringReady => {}
            SessionState::CommandingWait => {
                c.joint_position = m.ipo_position.or(m.measured_position);
                if torque_mode {
                    c.joint_torque = Some([0.0; 7]);
                }
            }
            SessionState::CommandingActive => {
                c.joint_position = Some(setpoint.position);
                if torque_mode {
                    c.joint_torque = Some(setpoint.torque);
                }
            }
        }
        if m.client_command_mode == Some(ClientCommandMode::Wrench)
            && matches!(
                m.session_state,
                SessionState::CommandingWait | SessionState::CommandingActive
            )
        {
            // The robot's consistency checks want a wrench in WRENCH mode; this controller does
            // not use Cartesian wrenches, so it sends zero.
            c.wrench = Some([0.0; 6]);
        }
        self.sequence = self.sequence.wrapping_add(1);
        self.sent += 1;
        Some(c)
    }

    /// Commands sent so far.
    pub fn sent(&self) -> u64 {
        self.sent
    }
}
