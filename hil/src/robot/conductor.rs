//! The mock robot's loop in lockstep: simulated time advances one send period per cycle, and only
//! when the controller has answered and every due participant has had its turn
//! ([`super::lockstep`]).
//!
//! Per cycle: the handle's requests; the arm moves one period and the monitoring message is
//! made (`RobotCore::tick`, at the cycle's *virtual* instant: a fixed `Instant` plus simulated
//! time, so quality windows and the recorder see simulated time); the state goes to the handle;
//! the [`Phase::BeforeSend`] participants; the datagram goes out through the link faults; the
//! robot waits (blocking, an event) for the controller's reply to it, which is handed to the
//! robot as arriving [`REPLY_LATENCY`] after the send; then the [`Phase::AfterReply`]
//! participants. Nothing is paced by the wall clock.
//!
//! The link faults run on virtual instants too: a datagram due within the cycle (delay and jitter
//! shorter than the send period) goes out in it, and the controller's reply reaches the robot
//! that delay plus [`REPLY_LATENCY`] after the send; a longer delay holds it for a later cycle. A
//! datagram the link drops is not waited for, nor is one older than a datagram already sent (the
//! controller drops it as out of order). Corrupted
//! datagrams are not supported in lockstep (the controller does not answer them and the robot
//! would wait out [`REPLY_WAIT`]); [`MockRobot::spawn_lockstep`](super::MockRobot::spawn_lockstep)
//! refuses them.
//!
//! A controller that does not answer within [`REPLY_WAIT`] of wall time is counted as a stall
//! ([`super::MockRobotHandle::lockstep_stalls`]) and not waited for again until it answers: then
//! the run is no longer deterministic, and says so.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use lbrgrasp_shared::fri;

use super::lockstep::{LockstepClock, Phase};
use super::recorder::Direction;
use super::{handle_arrival, lock, record, wire, Meta, Shared};
use crate::robot::link_faults::FaultInjector;
use crate::robot::{Request, RobotCore};

/// The controller's reply reaches the robot this long after the datagram left (simulated).
pub const REPLY_LATENCY: Duration = Duration::from_micros(50);
/// Longest wall-clock wait for a reply before the controller counts as stalled.
pub const REPLY_WAIT: Duration = Duration::from_secs(5);

/// What the loop keeps between cycles.
struct Conductor<'a> {
    core: RobotCore,
    socket: UdpSocket,
    client: SocketAddr,
    faults: FaultInjector,
    shared: &'a Arc<Shared>,
    clock: &'a LockstepClock,
    /// `Instant` of simulated time 0.
    base: Instant,
    pending: Vec<super::recorder::Event>,
    /// Newest `sequenceCounter` sent so far.
    newest_sent: Option<u32>,
    /// The controller answered its last datagram (else it is not waited for).
    responsive: bool,
    rx: Vec<u8>,
}

/// `a` is later than `b` on the wrapping sequence counter.
fn newer(a: u32, b: u32) -> bool {
    a != b && a.wrapping_sub(b) < u32::MAX / 2
}

impl Conductor<'_> {
    fn at(&self, ns: u64) -> Instant {
        self.base + Duration::from_nanos(ns)
    }

    /// The handle's requests, at the cycle's virtual instant (waited for: in lockstep the robot
    /// thread has no deadline to keep, and a request must land in the cycle it was made in).
    fn take_requests(&mut self, now: Instant) {
        let requests: Vec<Request> = std::mem::take(&mut *lock(&self.shared.requests));
        for r in requests {
            if let Request::SetFaults(f) = r {
                self.faults.set_config(f);
            }
            self.core.request(&r, now);
        }
    }

    /// State, events and fault counters to the handle (waited for, so a participant always sees
    /// the state of the cycle it runs in); the simulated time of that state.
    fn share(&mut self) -> u64 {
        let state = self.core.state();
        *lock(&self.shared.state) = state;
        *lock(&self.shared.faults) = self.faults.counters;
        let mut r = lock(&self.shared.recorder);
        self.pending.drain(..).for_each(|e| r.push(e));
        state.sim_time_ns
    }

    /// One cycle at virtual instant `now`: returns false when the clock stopped.
    fn cycle(&mut self, now: Instant) -> bool {
        self.take_requests(now);
        let mut out_buf = [0u8; fri::MAX_DATAGRAM_LEN];
        if let Some(m) = self.core.tick(now) {
            if let Ok(n) = self.core.encode(&m, &mut out_buf) {
                let bytes = out_buf.get(..n).unwrap_or_default();
                self.faults.submit(now, bytes.to_vec());
                self.core.on_sent(m.sequence_counter, now);
                let meta = Meta {
                    seq: Some(m.sequence_counter),
                    reflected: Some(m.reflected_sequence_counter),
                    error_code: None,
                };
                record(
                    &mut self.pending,
                    &self.core,
                    self.base,
                    now,
                    Direction::Sent,
                    bytes,
                    meta,
                );
            }
        }
        let sim_ns = self.share();
        self.clock.set_now(sim_ns);
        self.clock.run_phase(Phase::BeforeSend, sim_ns);
        if let Some((seq, due)) = self.send_due(now) {
            self.receive(Some(seq), due + REPLY_LATENCY);
        } else {
            self.receive(None, now + REPLY_LATENCY);
        }
        self.share();
        self.clock.run_phase(Phase::AfterReply, sim_ns);
        !self.clock.is_stopped()
    }

    /// Sends what the link releases within this cycle; the sequence counter to wait for a reply
    /// to and its due time, if the newest of them is newer than anything sent before.
    fn send_due(&mut self, now: Instant) -> Option<(u32, Instant)> {
        let mut due = Vec::new();
        let cycle_end = now + self.core.period() - Duration::from_nanos(1);
        self.faults.due_timed(cycle_end, &mut due);
        let mut expect = None;
        for (at, d) in due {
            let _ = self.socket.send_to(&d, self.client);
            let Ok(m) = fri::decode_monitoring(&d) else {
                continue;
            };
            if self
                .newest_sent
                .is_none_or(|n| newer(m.sequence_counter, n))
            {
                self.newest_sent = Some(m.sequence_counter);
                expect = Some((m.sequence_counter, at.max(now)));
            }
        }
        expect
    }

    /// Takes what the controller sent; with `expect`, waits (bounded) for the reply to it.
    fn receive(&mut self, expect: Option<u32>, arrival: Instant) {
        let released = self.shared.released.load(Ordering::Acquire);
        let mut waiting = expect.filter(|_| self.responsive && !released);
        let deadline = Instant::now() + REPLY_WAIT;
        let mut buf = std::mem::take(&mut self.rx);
        loop {
            let wait = waiting.map(|_| deadline.saturating_duration_since(Instant::now()));
            if wait.is_some_and(|w| w.is_zero()) {
                self.responsive = false;
                self.shared.lockstep_stalls.fetch_add(1, Ordering::Relaxed);
                waiting = None;
                continue;
            }
            let _ = self.socket.set_read_timeout(wait);
            match wire::recv(&self.socket, &mut buf, waiting.is_none()) {
                Ok(r) => {
                    let bytes = buf.get(..r.len).unwrap_or_default();
                    let reflected = fri::decode_command(bytes)
                        .ok()
                        .map(|c| c.reflected_sequence_counter);
                    let at = wire::Received {
                        len: r.len,
                        wire: arrival,
                        fetched: arrival,
                        stamped: true,
                    };
                    handle_arrival(
                        &mut self.core,
                        &mut self.faults,
                        &mut self.pending,
                        self.base,
                        &at,
                        bytes,
                    );
                    self.responsive = true;
                    if let (Some(seq), Some(r)) = (waiting, reflected) {
                        if !newer(seq, r) {
                            waiting = None;
                        }
                    } else if reflected.is_none() {
                        // Not a command we can read: it still ends the wait (the controller is
                        // alive and answered something).
                        waiting = None;
                    }
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    if waiting.is_none() {
                        break;
                    }
                }
                // ICMP "port unreachable" or an interrupted call: read on.
                Err(_) => {}
            }
        }
        self.rx = buf;
    }
}

/// The lockstep loop of the robot thread; ends on stop, at the duration (simulated), or when the
/// clock stops, and then stops the clock.
pub(super) fn run(
    core: RobotCore,
    socket: UdpSocket,
    client: SocketAddr,
    faults: FaultInjector,
    shared: &Arc<Shared>,
    clock: &LockstepClock,
) {
    let period = core.period();
    let end_ns = shared.duration.map(|d| d.as_nanos() as u64);
    let mut c = Conductor {
        core,
        socket,
        client,
        faults,
        shared,
        clock,
        base: Instant::now(),
        pending: Vec::new(),
        newest_sent: None,
        responsive: true,
        rx: vec![0u8; 2048],
    };
    if clock.wait_open() {
        let mut k: u64 = 0;
        while !shared.stop.load(Ordering::Acquire) {
            let t_ns = k.saturating_mul(period.as_nanos() as u64);
            if end_ns.is_some_and(|e| t_ns >= e) {
                break;
            }
            let now = c.at(t_ns);
            if !c.cycle(now) {
                break;
            }
            if shared.released.load(Ordering::Acquire) {
                // Nobody to wait for: keep the controller's receive side fed at the real
                // rate while it stops, without a busy loop.
                std::thread::sleep(period);
            }
            k += 1;
        }
    }
    let _ = c.share();
    // No more simulated time: release every participant still waiting for a turn.
    clock.stop();
    shared.finished.store(true, Ordering::Release);
}
