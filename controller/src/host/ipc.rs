//! iceoryx2 threads of `lbr-controller` (DESIGN.md "IPC"; realtime-and-ipc.md §1.2, §1.5): the
//! *bridge* subscribes `controller/segment` and writes each segment into the lock-free slot the RT
//! thread reads; the *publisher* drains the RT thread's lock-free ring of state samples and
//! publishes the newest on `controller/state` every `state_period_ms`. Both run at normal
//! priority, are spawned before the RT thread, and own their iceoryx2 node and ports (ipc ports
//! are single-threaded). The RT thread never touches iceoryx2.

use iceoryx2::prelude::*;
use lbrgrasp_shared::msg::{
    ControllerState, SegmentMsg, ServiceSpec, SERVICE_CONTROLLER_STATE, SERVICE_SEGMENT,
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

type Svc = ipc::Service;

fn open<T: core::fmt::Debug + ZeroCopySend + Copy + 'static>(
    node: &Node<Svc>,
    prefix: &str,
    spec: &ServiceSpec,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, T, ()>, String> {
    let name = format!("{prefix}/{}", spec.name);
    let sn = ServiceName::new(&name).map_err(|e| format!("service name {name}: {e:?}"))?;
    node.service_builder(&sn)
        .publish_subscribe::<T>()
        .history_size(spec.history_size)
        .subscriber_max_buffer_size(spec.subscriber_max_buffer_size)
        .max_publishers(spec.max_publishers)
        .max_subscribers(spec.max_subscribers)
        .enable_safe_overflow(spec.safe_overflow)
        .open_or_create()
        .map_err(|e| format!("service {name}: {e:?}"))
}

fn node(name: &str) -> Result<Node<Svc>, String> {
    let n = NodeName::new(name).map_err(|e| format!("node name: {e:?}"))?;
    NodeBuilder::new()
        .name(&n)
        .create::<Svc>()
        .map_err(|e| format!("iceoryx2 node: {e:?}"))
}

/// Bridge thread body: `controller/segment` → slot, polling every 1 ms until `stop`. `ready` is
/// set once the subscriber exists (so the caller can spawn the RT thread after it).
pub fn run_bridge(
    prefix: String,
    mut writer: Writer<'static, SegmentMsg>,
    stop: Arc<AtomicBool>,
    ready: Arc<AtomicBool>,
    counters: Arc<IpcCounters>,
) -> Result<(), String> {
    let node = node("lbr-controller-bridge")?;
    let svc = open::<SegmentMsg>(&node, &prefix, &SERVICE_SEGMENT)?;
    let sub = svc
        .subscriber_builder()
        .create()
        .map_err(|e| format!("segment subscriber: {e:?}"))?;
    ready.store(true, Ordering::Release);
    while !stop.load(Ordering::Acquire) {
        loop {
            match sub.receive() {
                Ok(Some(sample)) => {
                    // Copied straight into the back buffer; the RT thread validates it.
                    let seg = sample.payload();
                    writer.publish(seg);
                    counters.segments_in.fetch_add(1, Ordering::Relaxed);
                }
                Ok(None) => break,
                Err(e) => return Err(format!("segment receive: {e:?}")),
            }
        }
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
) -> Result<(), String> {
    let node = node("lbr-controller-state")?;
    let svc = open::<ControllerState>(&node, &prefix, &SERVICE_CONTROLLER_STATE)?;
    let publisher = svc
        .publisher_builder()
        .create()
        .map_err(|e| format!("state publisher: {e:?}"))?;
    ready.store(true, Ordering::Release);
    loop {
        let finished = stop.load(Ordering::Acquire);
        let mut newest = None;
        while let Some(s) = ring.dequeue() {
            newest = Some(s);
        }
        if let Some(s) = newest {
            publisher
                .send_copy(s)
                .map_err(|e| format!("state publish: {e:?}"))?;
            counters.states_out.fetch_add(1, Ordering::Relaxed);
        }
        if finished {
            return Ok(());
        }
        std::thread::sleep(period);
    }
}
