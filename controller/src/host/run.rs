//! Wiring of `lbr-controller`: helper threads first (normal priority), then the RT thread
//! (SCHED_FIFO, mlockall, pinned, pre-faulted stack) running receive → [`Controller`] → send with
//! no allocation, no lock, no logging and no iceoryx2 call. SIGINT/SIGTERM request a damped stop:
//! the loop keeps holding and answering until the robot leaves COMMANDING_ACTIVE (the robot
//! application ends the overlay), and only as a last resort exits with the robot still
//! commanding after `stop.timeout_s` ([`Summary::stop_timed_out`], logged by `main`). The
//! summary, including the recv → send latency histogram, is returned to `main` for printing.
//!
//! With [`Options::lockstep`] (the HIL rig's `--lockstep`, never on a real robot) the receive
//! timeout is [`LOCKSTEP_RECEIVE_TIMEOUT`] and one lockstep IPC thread replaces the bridge and the
//! publisher ([`super::lockstep`]); the RT cycle is the same.

use super::config::Settings;
use super::ipc::{self, IpcCounters, IpcThreadError, STATE_RING};
use super::lockstep::{self, LockstepPorts, LOCKSTEP_RECEIVE_TIMEOUT};
use super::rt::{self, RtError, RtMode, RtReport};
use super::socket::{FriSocket, Received};
use crate::{Controller, ControllerConfig, CycleError};
use lbrgrasp_shared::fri::{SessionState, MAX_DATAGRAM_LEN};
use lbrgrasp_shared::msg::{ControllerState, SegmentMsg};
use lbrgrasp_shared::slot::{Reader, Slot, Writer};
use lbrgrasp_shared::summary::{ExitSummary, Latency};
use lbrgrasp_shared::time::MonoNs;
use lbrgrasp_shared::Model;
use std::fmt::Write as _;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Command-line options of the binary.
#[derive(Clone, Debug)]
pub struct Options {
    /// The robot's address (datagrams from elsewhere are dropped).
    pub robot: SocketAddr,
    /// Local bind address (port = `--port`).
    pub bind: SocketAddr,
    /// RT mode.
    pub rt: RtMode,
    /// SCHED_FIFO priority.
    pub priority: i32,
    /// CPU to pin the RT thread to.
    pub cpu: Option<usize>,
    /// Run without iceoryx2 (no segments, no state publishing), for tests of the FRI side only.
    pub no_ipc: bool,
    /// The test rig's lockstep address (loopback): simulated time from the rig instead of the
    /// wall clock ([`super::lockstep`]). For the HIL rig only, never on a real robot.
    pub lockstep: Option<SocketAddr>,
}

impl Options {
    /// Which clock the run follows.
    pub const fn clock(&self) -> Clock {
        if self.lockstep.is_some() {
            Clock::Lockstep
        } else {
            Clock::Realtime
        }
    }

    /// The FRI receive timeout: the stale-input bound of `settings`, or in lockstep
    /// [`LOCKSTEP_RECEIVE_TIMEOUT`].
    pub fn receive_timeout(&self, settings: &Settings) -> Duration {
        match self.clock() {
            Clock::Realtime => {
                Duration::from_nanos(settings.controller.supervisor.stale_timeout_ns)
            }
            Clock::Lockstep => LOCKSTEP_RECEIVE_TIMEOUT,
        }
    }
}

/// The clock a run follows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Clock {
    /// The robot's datagrams in real time (every deployment).
    Realtime,
    /// Simulated time from the test rig (`--lockstep`).
    Lockstep,
}

impl Clock {
    /// Lower-case name for the report.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Realtime => "realtime",
            Self::Lockstep => "lockstep",
        }
    }
}

/// Latency histogram with 1 µs bins up to 2 ms plus an overflow bin; fixed size, no allocation
/// when recording.
#[derive(Clone, Debug)]
pub struct Histogram {
    bins: [u64; Self::BINS + 1],
    count: u64,
    max_ns: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self {
            bins: [0; Self::BINS + 1],
            count: 0,
            max_ns: 0,
        }
    }
}

impl Histogram {
    /// Number of 1 µs bins.
    pub const BINS: usize = 2000;

    /// Records one duration in ns.
    pub fn record(&mut self, ns: u64) {
        let i = ((ns / 1000) as usize).min(Self::BINS);
        if let Some(b) = self.bins.get_mut(i) {
            *b += 1;
        }
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
    }

    /// The `p`-quantile (0..=1) as the upper edge of its bin, in ns.
    pub fn quantile_ns(&self, p: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let target = ((self.count as f64) * p).ceil().max(1.0) as u64;
        let mut acc = 0;
        for (i, b) in self.bins.iter().enumerate() {
            acc += b;
            if acc >= target {
                return ((i as u64 + 1) * 1000).min(self.max_ns.max(1000));
            }
        }
        self.max_ns
    }

    /// Samples recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Largest sample in ns.
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// Human-readable report: quantiles and the non-empty bins.
    pub fn report(&self, title: &str) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{title}: n={} p50={}us p90={}us p99={}us p99.9={}us max={:.1}us",
            self.count,
            self.quantile_ns(0.5) / 1000,
            self.quantile_ns(0.9) / 1000,
            self.quantile_ns(0.99) / 1000,
            self.quantile_ns(0.999) / 1000,
            self.max_ns as f64 / 1000.0
        );
        for (i, b) in self.bins.iter().enumerate().filter(|(_, b)| **b > 0) {
            let label = if i == Self::BINS {
                format!(">={}us", Self::BINS)
            } else {
                format!("{i}-{}us", i + 1)
            };
            let bar = "#".repeat(((*b as f64 / self.count as f64) * 60.0).ceil() as usize);
            let _ = writeln!(s, "  {label:>10} {b:>8} {bar}");
        }
        s
    }
}

/// What a run did, for the exit summary.
#[derive(Debug)]
pub struct Summary {
    /// RT set-up outcome.
    pub rt: RtReport,
    /// recv → send latency, from the kernel's receive time stamp where there is one (the
    /// thread's wake-up included), else from the return of the receive call.
    pub latency: Histogram,
    /// Datagrams from the robot.
    pub received: u64,
    /// Replies sent.
    pub sent: u64,
    /// Datagrams dropped for a foreign source.
    pub foreign: u64,
    /// Datagrams that failed to decode.
    pub decode_errors: u64,
    /// Datagrams that decoded but carried NaN/Inf (dropped, not answered).
    pub non_finite: u64,
    /// Duplicated or reordered monitoring messages (dropped, not answered).
    pub out_of_order: u64,
    /// Receive timeouts.
    pub timeouts: u64,
    /// Timed-out receives that woke up late and waited the grace (`socket` module doc).
    pub late_wakeups: u64,
    /// The final state sample.
    pub last_state: ControllerState,
    /// Whether the arm was at rest when the loop ended.
    pub stopped_at_rest: bool,
    /// The loop ended after `stop.timeout_s` with the robot still in COMMANDING_ACTIVE.
    pub stop_timed_out: bool,
    /// Segments received over IPC.
    pub segments_in: u64,
    /// State samples published.
    pub states_out: u64,
    /// Largest |τ_ext| per joint while commanding without a fault, N·m
    /// ([`Controller::max_external_torque`](crate::cycle::Controller::max_external_torque)).
    pub max_external_torque: [f64; 7],
    /// The clock the run followed.
    pub clock: Clock,
}

impl Summary {
    /// The typed exit summary (printed as one JSON line by [`report`](Self::report)).
    pub fn exit_summary(&self) -> ExitSummary {
        let s = &self.last_state;
        ExitSummary {
            rt: self.rt.to_string(),
            received: self.received,
            sent: self.sent,
            foreign_dropped: self.foreign,
            decode_errors: self.decode_errors,
            non_finite_dropped: self.non_finite,
            out_of_order_dropped: self.out_of_order,
            timeouts: self.timeouts,
            late_wakeups: self.late_wakeups,
            segments_in: self.segments_in,
            states_out: self.states_out,
            cycles: s.cycles,
            active_segment: s.active_segment_id,
            rejections: s.rejections,
            last_rejection: s.last_rejection,
            supervisor_flags: s.supervisor_flags,
            stopped_at_rest: self.stopped_at_rest,
            max_external_torque_nm: self.max_external_torque,
            latency: Latency {
                count: self.latency.count(),
                p50_ns: self.latency.quantile_ns(0.5),
                p90_ns: self.latency.quantile_ns(0.9),
                p99_ns: self.latency.quantile_ns(0.99),
                p999_ns: self.latency.quantile_ns(0.999),
                max_ns: self.latency.max_ns(),
            },
        }
    }

    /// Text for stderr: the latency histogram for people and the clock of the run, then the
    /// exit summary line ([`ExitSummary::to_line`]) last.
    pub fn report(&self) -> String {
        let mut out = self.latency.report("latency recv->send");
        let _ = writeln!(out, "clock: {}", self.clock.name());
        out.push_str(&self.exit_summary().to_line());
        out.push('\n');
        out
    }
}

/// Why the controller could not run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The real-time set-up was refused (`--rt require` without `--cpu` or a step not
    /// permitted, a bad priority).
    #[error(transparent)]
    Rt(#[from] RtError),
    /// The FRI socket could not be bound.
    #[error("bind {addr}: {source}")]
    Bind {
        /// The local address.
        addr: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
    /// A thread could not be started.
    #[error("spawn {thread}: {source}")]
    Spawn {
        /// Which thread.
        thread: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
    /// An IPC thread failed.
    #[error(transparent)]
    Ipc(#[from] IpcThreadError),
    /// The IPC threads did not get ready within 10 s.
    #[error("IPC threads did not start")]
    IpcNotReady,
    /// Receiving from the FRI socket failed.
    #[error("receive: {0}")]
    Receive(std::io::Error),
    /// The RT thread panicked.
    #[error("RT thread panicked")]
    RtPanicked,
}

/// The RT loop's end of the state ring (the publisher thread holds the other).
pub type StateProducer = heapless::spsc::Producer<'static, ControllerState>;
type StateConsumer = heapless::spsc::Consumer<'static, ControllerState>;

/// Where the RT loop puts the state sample of each datagram. Both are wait-free and never
/// allocate.
pub enum StateSink {
    /// The ring the publisher thread drains every `state_period_ms` (a full ring drops the new
    /// sample, counted).
    Ring(StateProducer),
    /// The latest-value slot the lockstep thread takes at each tick: the newest sample always
    /// replaces the one before, however many cycles lie between two ticks.
    Latest(Writer<'static, ControllerState>),
}

impl From<StateProducer> for StateSink {
    fn from(p: StateProducer) -> Self {
        Self::Ring(p)
    }
}

impl StateSink {
    /// Hands over `s`; false if it was dropped (ring full).
    fn put(&mut self, s: ControllerState) -> bool {
        match self {
            Self::Ring(p) => p.enqueue(s).is_ok(),
            Self::Latest(w) => {
                w.publish(&s);
                true
            }
        }
    }
}

type Helpers = Vec<std::thread::JoinHandle<Result<(), IpcThreadError>>>;

/// Runs the controller until SIGINT/SIGTERM (`stop` set) and the robot has left
/// COMMANDING_ACTIVE (or `stop.timeout_s` after the signal).
pub fn run(
    opts: &Options,
    settings: &Settings,
    stop: Arc<AtomicBool>,
) -> Result<Summary, RunError> {
    rt::check_options(opts.rt, opts.cpu)?;
    let mut report = RtReport::default();
    rt::lock_memory(opts.rt, &mut report)?;
    // Held (the file open) until this function returns, i.e. while the RT loop runs.
    let _dma_latency = rt::hold_dma_latency(
        opts.rt,
        std::path::Path::new(rt::DMA_LATENCY_PATH),
        &mut report,
    )?;
    let timeout = opts.receive_timeout(settings);
    let sock =
        FriSocket::bind(opts.bind, opts.robot, timeout).map_err(|source| RunError::Bind {
            addr: opts.bind,
            source,
        })?;

    // Lock-free plumbing, allocated once and leaked: it must outlive every thread.
    let slot: &'static mut Slot<SegmentMsg> = Box::leak(Box::new(Slot::new(SegmentMsg::default())));
    let (writer, reader) = slot.split();
    let counters = Arc::new(IpcCounters::default());
    let helpers_stop = Arc::new(AtomicBool::new(false));

    // Helper threads first, at normal priority.
    let (helpers, states) = match (opts.no_ipc, opts.lockstep) {
        (true, _) => {
            // No IPC: nothing writes the slot or reads the ring (the RT loop then holds only).
            let _ = writer;
            (Vec::new(), StateSink::Ring(leak_ring().0))
        }
        (false, None) => {
            let (producer, consumer) = leak_ring();
            let h = start_helpers(settings, writer, consumer, &helpers_stop, &counters)?;
            (h, StateSink::Ring(producer))
        }
        (false, Some(rig)) => {
            let state_slot: &'static mut Slot<ControllerState> =
                Box::leak(Box::new(Slot::new(ControllerState::default())));
            let (state_writer, state_reader) = state_slot.split();
            let ports = LockstepPorts {
                segments: writer,
                states: state_reader,
            };
            let h = start_lockstep(rig, settings, ports, &helpers_stop, &counters)?;
            (h, StateSink::Latest(state_writer))
        }
    };
    let mut rt_loop = RtLoop::new(opts, settings, sock, reader, states, stop, counters.clone());
    rt_loop.report = report;
    let result = spawn_rt(rt_loop)?
        .join()
        .map_err(|_| RunError::RtPanicked)?;
    stop_helpers(helpers, &helpers_stop);
    let mut summary = result?;
    summary.segments_in = counters.segments_in.load(Ordering::Relaxed);
    summary.states_out = counters.states_out.load(Ordering::Relaxed);
    Ok(summary)
}

/// The RT → publisher ring, allocated once and leaked (it must outlive every thread).
fn leak_ring() -> (StateProducer, StateConsumer) {
    let ring: &'static mut heapless::spsc::Queue<ControllerState, STATE_RING> =
        Box::leak(Box::new(heapless::spsc::Queue::new()));
    ring.split()
}

/// Spawns one helper thread (normal priority, inheriting the process's CPUs) and records its
/// ready flag.
fn spawn_helper(
    helpers: &mut Helpers,
    name: &'static str,
    thread: &'static str,
    body: impl FnOnce() -> Result<(), IpcThreadError> + Send + 'static,
) -> Result<(), RunError> {
    let h = std::thread::Builder::new()
        .name(name.into())
        .spawn(body)
        .map_err(|source| RunError::Spawn { thread, source })?;
    helpers.push(h);
    Ok(())
}

/// Spawns the bridge and the state publisher and waits until both have their ports.
fn start_helpers(
    settings: &Settings,
    writer: Writer<'static, SegmentMsg>,
    consumer: StateConsumer,
    helpers_stop: &Arc<AtomicBool>,
    counters: &Arc<IpcCounters>,
) -> Result<Helpers, RunError> {
    let bridge_ready = Arc::new(AtomicBool::new(false));
    let pub_ready = Arc::new(AtomicBool::new(false));
    let mut helpers = Vec::new();
    let (p, s, r, c) = (
        settings.prefix.clone(),
        helpers_stop.clone(),
        bridge_ready.clone(),
        counters.clone(),
    );
    spawn_helper(&mut helpers, "ipc-bridge", "bridge", move || {
        ipc::run_bridge(p, writer, s, r, c)
    })?;
    let (p, s, r, c) = (
        settings.prefix.clone(),
        helpers_stop.clone(),
        pub_ready.clone(),
        counters.clone(),
    );
    let period = Duration::from_secs_f64(settings.state_period_ms * 1e-3);
    spawn_helper(&mut helpers, "state-pub", "publisher", move || {
        ipc::run_publisher(p, consumer, period, s, r, c)
    })?;
    wait_ready(helpers, &[bridge_ready, pub_ready], helpers_stop)
}

/// Spawns the lockstep IPC thread (in place of the bridge and the publisher) and waits until it
/// has its ports and has said hello to the rig.
fn start_lockstep(
    rig: SocketAddr,
    settings: &Settings,
    ports: LockstepPorts,
    helpers_stop: &Arc<AtomicBool>,
    counters: &Arc<IpcCounters>,
) -> Result<Helpers, RunError> {
    let ready = Arc::new(AtomicBool::new(false));
    let mut helpers = Vec::new();
    let (p, s, r, c) = (
        settings.prefix.clone(),
        helpers_stop.clone(),
        ready.clone(),
        counters.clone(),
    );
    spawn_helper(&mut helpers, "ipc-lockstep", "lockstep", move || {
        lockstep::run_lockstep(rig, p, ports, s, r, c)
    })?;
    wait_ready(helpers, &[ready], helpers_stop)
}

/// Waits until every flag of `ready` is set; if a helper ends first or 10 s pass, stops them
/// all and returns the first helper's error (or [`RunError::IpcNotReady`]).
fn wait_ready(
    helpers: Helpers,
    ready: &[Arc<AtomicBool>],
    helpers_stop: &AtomicBool,
) -> Result<Helpers, RunError> {
    let t = Instant::now();
    while !ready.iter().all(|r| r.load(Ordering::Acquire)) {
        if helpers.iter().any(|h| h.is_finished()) || t.elapsed() > Duration::from_secs(10) {
            helpers_stop.store(true, Ordering::Release);
            for h in helpers {
                if let Ok(Err(e)) = h.join() {
                    return Err(e.into());
                }
            }
            return Err(RunError::IpcNotReady);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(helpers)
}

/// Stops the helper threads and reports how they ended.
fn stop_helpers(helpers: Helpers, helpers_stop: &AtomicBool) {
    helpers_stop.store(true, Ordering::Release);
    for h in helpers {
        match h.join() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => eprintln!("lbr-controller: IPC thread: {e}"),
            Err(_) => eprintln!("lbr-controller: IPC thread panicked"),
        }
    }
}

/// Stack of the RT thread. Unoptimised builds keep copies of the segment slot (~22 KB each) on
/// the stack in the cycle: 512 KB overflowed there. 8 MiB is plenty for both; mlockall locks
/// it, the first 256 KB are pre-faulted explicitly.
const RT_STACK_BYTES: usize = 8 * 1024 * 1024;

fn spawn_rt(
    rt_loop: RtLoop,
) -> Result<std::thread::JoinHandle<Result<Summary, RunError>>, RunError> {
    std::thread::Builder::new()
        .name("fri-rt".into())
        .stack_size(RT_STACK_BYTES)
        .spawn(move || rt_loop.run())
        .map_err(|source| RunError::Spawn {
            thread: "RT thread",
            source,
        })
}

/// Everything the RT thread owns. [`run`] builds it; tests build it with [`RtLoop::new`] and
/// drive it with [`RtLoop::start`] and [`RunningLoop::step`] (on the calling thread, without the
/// RT set-up).
pub struct RtLoop {
    opts: Options,
    cfg: ControllerConfig,
    stop_timeout: Duration,
    sock: FriSocket,
    reader: Reader<'static, SegmentMsg>,
    states: StateSink,
    report: RtReport,
    stop: Arc<AtomicBool>,
    counters: Arc<IpcCounters>,
}

/// The RT loop between datagrams: [`step`](Self::step) is one pass of it.
pub struct RunningLoop {
    rt: RtLoop,
    ctrl: Box<Controller>,
    rx: Box<[u8; MAX_DATAGRAM_LEN]>,
    n: LoopState,
    stop_since: Option<Instant>,
}

impl RunningLoop {
    /// One pass: takes a stop request, then one receive (a datagram → cycle, reply, state
    /// sample; a timeout → the cycle's timeout handling). Returns false when the loop is done:
    /// stopping and the robot no longer in COMMANDING_ACTIVE, or `stop.timeout_s` after the
    /// request. Never allocates, never locks.
    pub fn step(&mut self) -> Result<bool, RunError> {
        let Self {
            rt,
            ctrl,
            rx,
            n,
            stop_since,
        } = self;
        if rt.stop.load(Ordering::Relaxed) && stop_since.is_none() {
            ctrl.request_stop();
            *stop_since = Some(Instant::now());
        }
        if let Some(t) = stop_since {
            if ctrl.session_state() != SessionState::CommandingActive {
                return Ok(false);
            }
            if t.elapsed() > rt.stop_timeout {
                n.stop_timed_out = true;
                return Ok(false);
            }
        }
        let (len, src) = match rt.sock.recv(&mut rx[..]) {
            Ok(Received::Datagram(len, src)) => (len, src),
            Ok(Received::Timeout) => {
                n.timeouts += 1;
                ctrl.on_receive_timeout();
                return Ok(true);
            }
            Err(e) => return Err(RunError::Receive(e)),
        };
        let t_rx = Instant::now();
        n.received += 1;
        rt.handle(ctrl, n, rx.get(..len).unwrap_or(&[]), src, t_rx);
        Ok(true)
    }

    /// The summary of the run so far.
    pub fn summary(&self) -> Summary {
        self.rt.summary(&self.ctrl, &self.n)
    }

    /// Ends the loop: its summary.
    pub fn finish(self) -> Summary {
        self.summary()
    }
}

/// What the RT loop keeps between datagrams.
struct LoopState {
    tx: [u8; MAX_DATAGRAM_LEN],
    hist: Box<Histogram>,
    /// The segment of the slot not yet offered to the cycle (≈ 7 KB, on the RT stack).
    held: Option<SegmentMsg>,
    received: u64,
    sent: u64,
    timeouts: u64,
    dropped_states: u64,
    missed: u64,
    stop_timed_out: bool,
}

impl RtLoop {
    /// The loop for `settings` on `sock`, taking segments from `reader` and giving state
    /// samples to `states` (a [`StateProducer`] or a [`StateSink`]); `stop` requests the damped
    /// stop.
    pub fn new(
        opts: &Options,
        settings: &Settings,
        sock: FriSocket,
        reader: Reader<'static, SegmentMsg>,
        states: impl Into<StateSink>,
        stop: Arc<AtomicBool>,
        counters: Arc<IpcCounters>,
    ) -> Self {
        Self {
            opts: opts.clone(),
            cfg: settings.controller,
            stop_timeout: Duration::from_secs_f64(settings.stop_timeout_s),
            sock,
            reader,
            states: states.into(),
            report: RtReport::default(),
            stop,
            counters,
        }
    }

    /// The RT thread body: RT set-up, then receive → cycle → send until stopped and at rest.
    fn run(mut self) -> Result<Summary, RunError> {
        rt::make_current_thread_rt(
            self.opts.rt,
            self.opts.priority,
            self.opts.cpu,
            &mut self.report,
        )?;
        let mut running = self.start();
        while running.step()? {}
        Ok(running.finish())
    }

    /// Allocates what the loop needs (the controller, the buffers, the histogram); after this
    /// [`RunningLoop::step`] never allocates.
    pub fn start(self) -> RunningLoop {
        let model = Model::iiwa14();
        let ctrl = Box::new(Controller::new(&self.cfg, &model));
        RunningLoop {
            rt: self,
            ctrl,
            rx: Box::new([0u8; MAX_DATAGRAM_LEN]),
            n: LoopState {
                tx: [0u8; MAX_DATAGRAM_LEN],
                hist: Box::new(Histogram::default()),
                held: None,
                received: 0,
                sent: 0,
                timeouts: 0,
                dropped_states: 0,
                missed: 0,
                stop_timed_out: false,
            },
            stop_since: None,
        }
    }

    /// One received datagram: offer the held segment, run the cycle, hand over the state
    /// sample, send the reply, record the latency.
    fn handle(
        &mut self,
        ctrl: &mut Controller,
        n: &mut LoopState,
        datagram: &[u8],
        src: SocketAddr,
        t_rx: Instant,
    ) {
        let LoopState { tx, held, .. } = n;
        // A segment taken from the slot is offered with the next datagram that the cycle
        // accepts: a datagram dropped before the cycle (undecodable, NaN) must not swallow it,
        // or the planner's next segment no longer splices onto anything.
        if held.is_none() {
            *held = self.reader.take().copied();
        }
        let reply = ctrl.on_datagram(datagram, held.as_ref().map(|m| &m.segment), tx);
        if !matches!(
            reply,
            Err(CycleError::Decode(_) | CycleError::NonFinite | CycleError::OutOfOrder)
        ) {
            *held = None;
        }
        // The state sample goes out before the reply: once the robot has the reply, the
        // sample of this cycle is with the IPC side (in lockstep the rig may tick right after
        // it). The latency of this reply is recorded after the send, so the sample carries the
        // cycle statistics up to the previous cycle.
        let mut s = *ctrl.state();
        s.monotonic_ns = MonoNs::now().as_nanos();
        s.cycle_p50_ns = if n.received.is_multiple_of(1000) || s.cycle_p50_ns == 0 {
            n.hist.quantile_ns(0.5)
        } else {
            s.cycle_p50_ns
        };
        s.cycle_max_ns = n.hist.max_ns();
        s.missed_cycles = n.missed;
        if !self.states.put(s) {
            n.dropped_states += 1;
        }
        if let Ok(Some(len)) = reply {
            if self.sock.send(tx.get(..len).unwrap_or(&[]), src).is_ok() {
                n.sent += 1;
            }
            // From the kernel's receive time (wake-up latency included), else from the return
            // of recvmsg.
            let ns = self
                .sock
                .since_receive_ns()
                .unwrap_or_else(|| t_rx.elapsed().as_nanos() as u64);
            n.hist.record(ns);
            if ns > 1_000_000 {
                n.missed += 1;
            }
        }
    }

    fn summary(&self, ctrl: &Controller, n: &LoopState) -> Summary {
        self.counters
            .states_dropped
            .store(n.dropped_states, Ordering::Relaxed);
        Summary {
            rt: self.report.clone(),
            latency: (*n.hist).clone(),
            received: n.received,
            sent: n.sent,
            foreign: self.sock.foreign(),
            decode_errors: ctrl.decode_errors(),
            non_finite: ctrl.non_finite_inputs(),
            out_of_order: ctrl.out_of_order_inputs(),
            timeouts: n.timeouts,
            late_wakeups: self.sock.late_wakeups(),
            last_state: *ctrl.state(),
            stopped_at_rest: ctrl.is_at_rest(),
            stop_timed_out: n.stop_timed_out,
            segments_in: 0,
            states_out: 0,
            max_external_torque: *ctrl.max_external_torque(),
            clock: self.opts.clock(),
        }
    }
}
