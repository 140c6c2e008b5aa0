//! The vision stand-in on iceoryx2: answers `vision/query` and publishes `vision/object_pose`
//! (DESIGN.md "IPC"; payloads and creator QoS from `shared::msg`), exactly where the external
//! OWLv2 + FoundationPose node would.
//!
//! One thread owns the node and both ports (iceoryx2 `ipc::Service` ports are single-threaded),
//! polls every millisecond, feeds each valid query to the [`VisionSim`] and publishes every
//! observation the generator releases, with its capture time mapped from scene time onto
//! CLOCK_MONOTONIC ([`SceneClock`]). Invalid queries are counted and dropped; an observation
//! that fails `ObjectPose::validate` is counted and never sent.
#![deny(clippy::undocumented_unsafe_blocks)]

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use lbrgrasp_shared::ipc::{node, open_service, IpcError};
use lbrgrasp_shared::msg::{
    ObjectPose, Phrase, VisionQuery, SERVICE_OBJECT_POSE, SERVICE_VISION_QUERY,
};

use crate::robot::lockstep::{Pacer, Phase, TimeSource};
use crate::world::scene::Scene;
use crate::world::vision::sim::{PoseObservation, QueryOutcome, VisionSim};

/// Maps scene time (s since the trial start) onto CLOCK_MONOTONIC (ns) of this host, or in
/// lockstep onto the lockstep time domain (`shared::lockstep`).
#[derive(Debug, Clone)]
pub struct SceneClock {
    /// CLOCK_MONOTONIC (lockstep: lockstep time) in ns at scene time 0.
    pub origin_ns: u64,
    source: TimeSource,
}

impl SceneClock {
    /// Scene time 0 is now (host clock).
    pub fn start_now() -> Self {
        Self::start(TimeSource::Host)
    }

    /// Scene time 0 is now on `source`.
    pub fn start(source: TimeSource) -> Self {
        Self {
            origin_ns: source.now_ns(),
            source,
        }
    }

    /// Scene time 0 was `origin_ns` on this host's CLOCK_MONOTONIC (a stand-in in another
    /// process joining the rig's scene time).
    pub fn host_at(origin_ns: u64) -> Self {
        Self {
            origin_ns,
            source: TimeSource::Host,
        }
    }

    /// The clock scene time follows.
    pub fn source(&self) -> &TimeSource {
        &self.source
    }

    /// Current scene time in s.
    pub fn now_s(&self) -> f64 {
        self.source.now_ns().saturating_sub(self.origin_ns) as f64 * 1e-9
    }

    /// CLOCK_MONOTONIC in ns of scene time `t_s` (s); negative times clamp to the origin.
    pub fn to_monotonic_ns(&self, t_s: f64) -> u64 {
        self.origin_ns
            .saturating_add((t_s.max(0.0) * 1e9).round() as u64)
    }
}

/// Set-up failures of the IPC stand-in.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum VisionIpcError {
    /// The node, a service or a port could not be created.
    #[error("vision ipc: {0}")]
    Ipc(#[from] IpcError),
    /// The worker thread could not start or died.
    #[error("vision ipc: thread: {0}")]
    Thread(String),
}

/// What the stand-in did, returned when it stops.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct VisionIpcStats {
    /// Valid queries received (track and stop).
    pub queries: u64,
    /// Queries that failed validation (dropped).
    pub rejected_queries: u64,
    /// Track queries for phrases the detector does not know (no answer).
    pub unknown_phrases: u64,
    /// Track queries for a known object the detector misses in this trial (no answer).
    pub not_detected: u64,
    /// Poses published.
    pub published: u64,
    /// Observations that failed `ObjectPose::validate` and were not sent.
    pub invalid_poses: u64,
    /// Failed sends or receives.
    pub transfer_errors: u64,
}

impl VisionIpcStats {
    /// The counters in words.
    pub fn text(&self) -> String {
        format!(
            "{} queries ({} rejected, {} of unknown phrases, {} not detected), {} poses \
             published ({} invalid and not sent, {} transfer errors)",
            self.queries,
            self.rejected_queries,
            self.unknown_phrases,
            self.not_detected,
            self.published,
            self.invalid_poses,
            self.transfer_errors
        )
    }
}

/// A running IPC stand-in; stops (and joins its thread) on [`VisionIpc::stop`] or drop.
#[derive(Debug)]
pub struct VisionIpc {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<VisionIpcStats>>,
}

impl VisionIpc {
    /// Stops the worker and returns its counters.
    pub fn stop(mut self) -> Result<VisionIpcStats, VisionIpcError> {
        self.stop_and_join()
    }

    fn stop_and_join(&mut self) -> Result<VisionIpcStats, VisionIpcError> {
        // Release pairs with the worker's Acquire load: it sees the request on its next poll.
        self.stop.store(true, Ordering::Release);
        match self.thread.take() {
            Some(t) => t
                .join()
                .map_err(|_| VisionIpcError::Thread("worker panicked".into())),
            None => Ok(VisionIpcStats::default()),
        }
    }
}

impl Drop for VisionIpc {
    fn drop(&mut self) {
        let _ = self.stop_and_join();
    }
}

/// Converts an observation to the wire payload (scene time mapped through `clock`).
pub fn to_object_pose(o: &PoseObservation, clock: &SceneClock) -> ObjectPose {
    let q = o.orientation.quaternion();
    ObjectPose {
        query_id: o.query_id,
        capture_ns: clock.to_monotonic_ns(o.capture_time_s),
        position: [o.position_m.x, o.position_m.y, o.position_m.z],
        orientation: [q.w, q.i, q.j, q.k],
        confidence: f64::from(o.confidence),
        label: Phrase::new_truncated(&o.label),
    }
}

/// Starts the stand-in on the services under `prefix` (e.g. "lbrgrasp" or a per-test prefix).
/// `scene` is shared with the rig, which moves held objects; `clock` maps scene time to
/// CLOCK_MONOTONIC. Returns once the node and both ports exist, or with the set-up error.
pub fn spawn_ipc(
    prefix: &str,
    sim: VisionSim,
    scene: Arc<Mutex<Scene>>,
    clock: SceneClock,
) -> Result<VisionIpc, VisionIpcError> {
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = mpsc::sync_channel::<Result<(), VisionIpcError>>(1);
    let prefix = prefix.to_string();
    let stop_w = Arc::clone(&stop);
    // In lockstep the stand-in takes a turn every POLL of simulated time, joined here (during
    // the caller's own turn), so its first turn is the next cycle on every run.
    let pacer = match clock.source().lockstep() {
        Some(c) => Pacer::lockstep(c.join("vision", Phase::BeforeSend, c.now_ns()), POLL),
        None => Pacer::wall(POLL),
    };
    let thread = std::thread::Builder::new()
        .name("vision-ipc".into())
        .spawn(move || worker(&prefix, sim, &scene, &clock, pacer, &stop_w, &ready_tx))
        .map_err(|e| VisionIpcError::Thread(e.to_string()))?;
    let ready = ready_rx
        .recv()
        .unwrap_or_else(|_| Err(VisionIpcError::Thread("worker ended during set-up".into())));
    let mut handle = VisionIpc {
        stop,
        thread: Some(thread),
    };
    match ready {
        Ok(()) => Ok(handle),
        Err(e) => {
            let _ = handle.stop_and_join();
            Err(e)
        }
    }
}

/// Poll period of the worker: well below the 33 ms frame period.
const POLL: Duration = Duration::from_millis(1);

fn worker(
    prefix: &str,
    mut sim: VisionSim,
    scene: &Mutex<Scene>,
    clock: &SceneClock,
    mut pacer: Pacer,
    stop: &AtomicBool,
    ready: &mpsc::SyncSender<Result<(), VisionIpcError>>,
) -> VisionIpcStats {
    let mut stats = VisionIpcStats::default();
    let setup = || -> Result<_, VisionIpcError> {
        let node = node(None)?;
        let qsvc = open_service::<VisionQuery>(&node, prefix, &SERVICE_VISION_QUERY)?;
        let psvc = open_service::<ObjectPose>(&node, prefix, &SERVICE_OBJECT_POSE)?;
        let sub = qsvc.subscriber()?;
        let publisher = psvc.publisher()?;
        Ok((node, qsvc, psvc, sub, publisher))
    };
    let (_node, _qsvc, _psvc, sub, publisher) = match setup() {
        Ok(ports) => {
            let _ = ready.send(Ok(()));
            ports
        }
        Err(e) => {
            let _ = ready.send(Err(e));
            return stats;
        }
    };
    // Acquire pairs with the Release store in `stop_and_join`.
    while pacer.begin() && !stop.load(Ordering::Acquire) {
        let now = clock.now_s();
        let guard = scene.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            match sub.receive() {
                Ok(Some(sample)) => {
                    let q: VisionQuery = *sample.payload();
                    if q.validate().is_err() {
                        stats.rejected_queries += 1;
                        continue;
                    }
                    stats.queries += 1;
                    if q.action == VisionQuery::ACTION_STOP {
                        sim.cancel();
                        continue;
                    }
                    let phrase = q.phrase.as_str().unwrap_or("");
                    match sim.query(now, phrase, q.query_id, &guard) {
                        QueryOutcome::Tracking { .. } => {}
                        QueryOutcome::UnknownPhrase | QueryOutcome::NotInView => {
                            stats.unknown_phrases += 1
                        }
                        QueryOutcome::NotDetected => stats.not_detected += 1,
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    stats.transfer_errors += 1;
                    break;
                }
            }
        }
        while let Some(o) = sim.poll(now, &guard) {
            let pose = to_object_pose(&o, clock);
            if pose.validate().is_err() {
                stats.invalid_poses += 1;
                continue;
            }
            match publisher.send_copy(pose) {
                Ok(_) => stats.published += 1,
                Err(_) => stats.transfer_errors += 1,
            }
        }
        drop(guard);
        pacer.end();
    }
    stats
}
