//! Lockstep mode of `lbr-controller` (`--lockstep <ADDR>`): for the HIL test rig only, never on
//! a real robot.
//!
//! In lockstep the rig's mock robot is the only clock ([`lbrgrasp_shared::lockstep`]): simulated
//! time advances by one FRI send period per datagram, and only after the controller answered it.
//! Two things of the normal run do not fit that clock, and this mode replaces them:
//!
//! - **The FRI receive timeout.** Normally a receive waits `supervisor.stale_timeout_ms` (20 ms)
//!   of wall time and then latches the stale-input fault. In lockstep simulated time stands still
//!   while the rig waits for the planner, so a wall-clock bound that tight would trip on every
//!   host stall. The receive then waits [`LOCKSTEP_RECEIVE_TIMEOUT`] instead; see there.
//! - **The IPC threads.** Normally a bridge thread polls `controller/segment` every 1 ms and a
//!   publisher thread publishes the newest state every `state_period_ms`, both on the wall clock.
//!   Then whether a segment is in the slot when simulated time advances, and which cycle's state
//!   the planner sees, depend on how the host schedules threads. In lockstep one thread,
//!   [`run_lockstep`], does both at the rig's ticks instead: on each tick it first drains the
//!   segment subscriber into the slot, then publishes the state of the cycle the rig has just
//!   had answered, then answers [`Done`] with the number of segments put into the slot so far.
//!   So the rig knows that a segment is in the slot before it advances simulated time (the next
//!   datagram's cycle takes it), and the state the planner sees at a tick is the state of that
//!   tick, stamped in the lockstep time domain (`monotonic_ns == t_ns`).
//!
//! The RT thread hands its state samples to this thread through a latest-value slot
//! ([`StateSink::Latest`](super::run::StateSink::Latest)), written before the reply is sent: a
//! ring would keep the oldest samples once full (ticks may be hundreds of cycles apart) and hand
//! over a stale state. The RT cycle itself is the same in both modes.

use super::ipc::{drain_segments, IpcCounters, IpcThreadError};
use lbrgrasp_shared::ipc::{self as shm, open_service};
use lbrgrasp_shared::lockstep::{Done, Participant, Role, Tick};
use lbrgrasp_shared::msg::{
    ControllerState, SegmentMsg, SERVICE_CONTROLLER_STATE, SERVICE_SEGMENT,
};
use lbrgrasp_shared::slot::{Reader, Writer};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// FRI receive timeout in lockstep: a wall-clock bound that only notices a rig that died.
///
/// Simulated time stands still while the rig waits for the planner, so the stale-input bound
/// (`supervisor.stale_timeout_ms`, 20 ms of wall time) would trip on host stalls that the
/// simulation never sees. Staleness in simulated time cannot occur: each datagram is exactly one
/// send period of simulated time after the previous one. What is left to detect is a rig that
/// stopped sending altogether; 5 s of silence says that on any host.
pub const LOCKSTEP_RECEIVE_TIMEOUT: Duration = Duration::from_secs(5);

/// Longest wait for a tick before the thread looks at its stop flag again (wall clock).
const TICK_WAIT: Duration = Duration::from_millis(100);

/// Hello is repeated this often until the first tick arrives (the rig may not be listening yet).
const HELLO_EVERY: Duration = Duration::from_secs(1);

/// The lockstep IPC thread's ends of the lock-free plumbing.
pub struct LockstepPorts {
    /// Segments into the slot the RT thread reads.
    pub segments: Writer<'static, SegmentMsg>,
    /// The RT thread's newest state sample.
    pub states: Reader<'static, ControllerState>,
}

/// Lockstep IPC thread body (module doc): opens the segment subscriber and the state publisher,
/// says hello to the rig at `rig`, sets `ready`, then answers ticks until `stop`, and says bye.
pub fn run_lockstep(
    rig: SocketAddr,
    prefix: String,
    ports: LockstepPorts,
    stop: Arc<AtomicBool>,
    ready: Arc<AtomicBool>,
    counters: Arc<IpcCounters>,
) -> Result<(), IpcThreadError> {
    let LockstepPorts {
        mut segments,
        mut states,
    } = ports;
    let node = shm::node(Some("lbr-controller-lockstep"))?;
    let seg_svc = open_service::<SegmentMsg>(&node, &prefix, &SERVICE_SEGMENT)?;
    let sub = seg_svc.subscriber()?;
    let state_svc = open_service::<ControllerState>(&node, &prefix, &SERVICE_CONTROLLER_STATE)?;
    let publisher = state_svc.publisher()?;
    // Hello last: the rig may tick as soon as it hears it, and by then both ports exist.
    let mut rig = Participant::connect(rig, Role::Controller)?;
    ready.store(true, Ordering::Release);
    let mut in_slot = 0u64;
    let mut ticked = false;
    let mut hello_at = Instant::now();
    while !stop.load(Ordering::Acquire) {
        let Some(tick) = rig.next_tick(TICK_WAIT).map_err(io("receive a tick"))? else {
            if !ticked && hello_at.elapsed() >= HELLO_EVERY {
                rig.hello().map_err(io("hello"))?;
                hello_at = Instant::now();
            }
            continue;
        };
        ticked = true;
        in_slot += drain_segments(&sub, &mut segments, &counters)?;
        if let Some(s) = states.take() {
            publisher
                .send_copy(lockstep_stamped(s))
                .map_err(IpcThreadError::Send)?;
            counters.states_out.fetch_add(1, Ordering::Relaxed);
        }
        rig.done(done(tick, in_slot)).map_err(io("done"))?;
    }
    rig.bye().map_err(io("bye"))
}

/// A state sample stamped in the lockstep time domain: its monotonic time is its robot time.
fn lockstep_stamped(s: &ControllerState) -> ControllerState {
    ControllerState {
        monotonic_ns: s.t_ns,
        ..*s
    }
}

/// The answer to `tick`: the controller needs no wake-up of its own.
const fn done(tick: Tick, in_slot: u64) -> Done {
    Done {
        seq: tick.seq,
        next_wake_ns: u64::MAX,
        count: in_slot,
    }
}

fn io(op: &'static str) -> impl FnOnce(std::io::Error) -> IpcThreadError {
    move |source| IpcThreadError::LockstepIo { op, source }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_answer_carries_the_tick_and_the_count() {
        let d = done(Tick { seq: 9, now_ns: 5 }, 3);
        assert_eq!(
            d,
            Done {
                seq: 9,
                next_wake_ns: u64::MAX,
                count: 3
            }
        );
    }

    #[test]
    fn a_lockstep_sample_has_its_robot_time_as_monotonic_time() {
        let s = ControllerState {
            t_ns: 42,
            monotonic_ns: 7,
            cycles: 3,
            ..ControllerState::default()
        };
        let l = lockstep_stamped(&s);
        assert_eq!((l.monotonic_ns, l.t_ns, l.cycles), (42, 42, 3));
    }

    #[test]
    fn the_receive_bound_is_far_above_the_stale_bound() {
        assert!(LOCKSTEP_RECEIVE_TIMEOUT >= Duration::from_secs(1));
    }
}
