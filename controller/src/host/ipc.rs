//! iceoryx2 threads of `lbr-controller` (DESIGN.md "IPC"; realtime-and-ipc.md §1.2, §1.5): the
//! *bridge* subscribes `controller/segment` and writes each segment into the lock-free slot the RT
//! thread reads; the *publisher* drains the RT thread's lock-free ring of state samples and
//! publishes the newest on `controller/state` every `state_period_ms`. Both run at normal
//! priority, are spawned before the RT thread, and own their iceoryx2 node and ports (ipc ports
//! are single-threaded). The RT thread never touches iceoryx2. In lockstep (the test rig's
//! `--lockstep`) one thread of [`super::lockstep`] does the work of both at the rig's ticks.

use lbrgrasp_shared::ipc::{self as shm, open_service, IpcError, Svc};
use lbrgrasp_shared::lockstep::ParticipantError;
use lbrgrasp_shared::msg::{
    ControllerState, SegmentMsg, SERVICE_CONTROLLER_STATE, SERVICE_SEGMENT,
};
use lbrgrasp_shared::slot::Writer;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Capacity of the RT → publisher ring (samples; heapless keeps one slot free).
pub const STATE_RING: usize = 64;

/// Counters shared with the main thread for the exit summary.
#[derive(Debug, Default)]
pub struct IpcCounters {
    /// Segments received from iceoryx2 and written to the slot.
    pub segments_in: AtomicU64,
    /// State samples published.
    pub states_out: AtomicU64,
    /// State samples the RT thread could not enqueue (ring full).
    pub states_dropped: AtomicU64,
}

/// Why an IPC thread stopped.
#[derive(Debug, thiserror::Error)]
pub enum IpcThreadError {
    /// Node, service or port set-up failed.
    #[error(transparent)]
    Setup(#[from] IpcError),
    /// Receiving a segment failed.
    #[error("segment receive: {0:?}")]
    Receive(iceoryx2::port::ReceiveError),
    /// Publishing a state sample failed.
    #[error("state publish: {0:?}")]
    Send(iceoryx2::port::SendError),
    /// The lockstep socket could not be set up (the rig's address is not on loopback, or the
    /// socket could not be bound or send its hello).
    #[error(transparent)]
    Lockstep(#[from] ParticipantError),
    /// Talking to the lockstep rig failed.
    #[error("lockstep {op}: {source}")]
    LockstepIo {
        /// What was being done (`receive a tick`, `hello`, `done`, `bye`).
        op: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
}

/// Moves every segment waiting on `sub` into the slot (the newest wins there; the RT thread
/// validates it) and counts it in [`IpcCounters::segments_in`]; returns how many were moved.
pub fn drain_segments(
    sub: &iceoryx2::port::subscriber::Subscriber<Svc, SegmentMsg, ()>,
    writer: &mut Writer<'static, SegmentMsg>,
    counters: &IpcCounters,
) -> Result<u64, IpcThreadError> {
    let mut moved = 0;
    while let Some(sample) = sub.receive().map_err(IpcThreadError::Receive)? {
        // Copied straight into the back buffer.
        writer.publish(sample.payload());
        counters.segments_in.fetch_add(1, Ordering::Relaxed);
        moved += 1;
    }
    Ok(moved)
}

/// Bridge thread body: `controller/segment` → slot, polling every 1 ms until `stop`. `ready` is
/// set once the subscriber exists (so the caller can spawn the RT thread after it).
pub fn run_bridge(
    prefix: String,
    mut writer: Writer<'static, SegmentMsg>,
    stop: Arc<AtomicBool>,
    ready: Arc<AtomicBool>,
    counters: Arc<IpcCounters>,
) -> Result<(), IpcThreadError> {
    let node = shm::node(Some("lbr-controller-bridge"))?;
    let svc = open_service::<SegmentMsg>(&node, &prefix, &SERVICE_SEGMENT)?;
    let sub = svc.subscriber()?;
    ready.store(true, Ordering::Release);
    while !stop.load(Ordering::Acquire) {
        drain_segments(&sub, &mut writer, &counters)?;
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(())
}

/// Publisher thread body: ring → `controller/state` (newest sample each period) until `stop`,
/// then one last publish of whatever remains.
pub fn run_publisher(
    prefix: String,
    mut ring: heapless::spsc::Consumer<'static, ControllerState>,
    period: Duration,
    stop: Arc<AtomicBool>,
    ready: Arc<AtomicBool>,
    counters: Arc<IpcCounters>,
) -> Result<(), IpcThreadError> {
    let node = shm::node(Some("lbr-controller-state"))?;
    let svc = open_service::<ControllerState>(&node, &prefix, &SERVICE_CONTROLLER_STATE)?;
    let publisher = svc.publisher()?;
    ready.store(true, Ordering::Release);
    loop {
        let finished = stop.load(Ordering::Acquire);
        let mut newest = None;
        while let Some(s) = ring.dequeue() {
            newest = Some(s);
        }
        if let Some(s) = newest {
            publisher.send_copy(s).map_err(IpcThreadError::Send)?;
            counters.states_out.fetch_add(1, Ordering::Relaxed);
        }
        if finished {
            return Ok(());
        }
        std::thread::sleep(period);
    }
}
