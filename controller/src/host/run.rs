//! Wiring of `lbr-controller`: helper threads first (normal priority), then the RT thread
//! (SCHED_FIFO, mlockall, pinned, pre-faulted stack) running receive → [`Controller`] → send with
//! no allocation, no lock, no logging and no iceoryx2 call. SIGINT/SIGTERM request a damped stop;
//! the loop exits once the arm is at rest (or after `stop.timeout_s`) and the summary, including
//! the recv → send latency histogram, is returned to `main` for printing.

use super::config::Settings;
use super::ipc::{self, IpcCounters, STATE_RING};
use super::rt::{self, RtMode, RtReport};
use super::socket::{FriSocket, Received};
use crate::{Controller, CycleError};
use lbrgrasp_shared::fri::MAX_DATAGRAM_LEN;
use lbrgrasp_shared::msg::{ControllerState, SegmentMsg};
use lbrgrasp_shared::slot::Slot;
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
    /// recv → send latency.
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
    /// Segments received over IPC.
    pub segments_in: u64,
    /// State samples published.
    pub states_out: u64,
    /// Largest |τ_ext| per joint while commanding without a fault, N·m
    /// ([`Controller::max_external_torque`](crate::cycle::Controller::max_external_torque)).
    pub max_external_torque: [f64; 7],
}

impl Summary {
    /// Multi-line text for stderr.
    pub fn report(&self) -> String {
        let s = &self.last_state;
        let mut out = format!(
            "lbr-controller summary: {}\n  received={} sent={} foreign_dropped={} decode_errors={} non_finite_dropped={} \
             out_of_order_dropped={} timeouts={} late_wakeups={} segments_in={} states_out={} cycles={} active_segment={} rejections={} last_rejection={} \
             supervisor_flags={:#x} stopped_at_rest={} max_external_torque_nm={}\n",
            self.rt,
            self.received,
            self.sent,
            self.foreign,
            self.decode_errors,
            self.non_finite,
            self.out_of_order,
            self.timeouts,
            self.late_wakeups,
            self.segments_in,
            self.states_out,
            s.cycles,
            s.active_segment_id,
            s.rejections,
            s.last_rejection,
            s.supervisor_flags,
            self.stopped_at_rest,
            joints_text(&self.max_external_torque)
        );
        out.push_str(&self.latency.report("latency recv->send"));
        out
    }
}

/// `[a,b,…]` with one decimal, no spaces (one whitespace-free summary field).
fn joints_text(v: &[f64; 7]) -> String {
    let parts: Vec<String> = v.iter().map(|x| format!("{x:.1}")).collect();
    format!("[{}]", parts.join(","))
}

/// Runs the controller until SIGINT/SIGTERM (`stop` set) and the arm is at rest.
pub fn run(opts: &Options, settings: &Settings, stop: Arc<AtomicBool>) -> Result<Summary, String> {
    let model = Model::iiwa14();
    let mut report = RtReport::default();
    rt::lock_memory(opts.rt, &mut report)?;

    let cfg = settings.controller;
    let stale = Duration::from_nanos(cfg.supervisor.stale_timeout_ns);
    let mut sock = FriSocket::bind(opts.bind, opts.robot, stale)
        .map_err(|e| format!("bind {}: {e}", opts.bind))?;

    // Lock-free plumbing, allocated once and leaked: it must outlive every thread.
    let slot: &'static mut Slot<SegmentMsg> = Box::leak(Box::new(Slot::new(SegmentMsg::default())));
    let (writer, mut reader) = slot.split();
    let ring: &'static mut heapless::spsc::Queue<ControllerState, STATE_RING> =
        Box::leak(Box::new(heapless::spsc::Queue::new()));
    let (mut producer, consumer) = ring.split();
    let counters = Arc::new(IpcCounters::default());
    let helpers_stop = Arc::new(AtomicBool::new(false));

    // Helper threads first, at normal priority.
    let mut helpers = Vec::new();
    if !opts.no_ipc {
        let bridge_ready = Arc::new(AtomicBool::new(false));
        let pub_ready = Arc::new(AtomicBool::new(false));
        {
            let (p, s, r, c) = (
                settings.prefix.clone(),
                helpers_stop.clone(),
                bridge_ready.clone(),
                counters.clone(),
            );
            helpers.push(
                std::thread::Builder::new()
                    .name("ipc-bridge".into())
                    .spawn(move || ipc::run_bridge(p, writer, s, r, c))
                    .map_err(|e| format!("spawn bridge: {e}"))?,
            );
        }
        {
            let (p, s, r, c) = (
                settings.prefix.clone(),
                helpers_stop.clone(),
                pub_ready.clone(),
                counters.clone(),
            );
            let period = Duration::from_secs_f64(settings.state_period_ms * 1e-3);
            helpers.push(
                std::thread::Builder::new()
                    .name("state-pub".into())
                    .spawn(move || ipc::run_publisher(p, consumer, period, s, r, c))
                    .map_err(|e| format!("spawn publisher: {e}"))?,
            );
        }
        let t = Instant::now();
        while !(bridge_ready.load(Ordering::Acquire) && pub_ready.load(Ordering::Acquire)) {
            if helpers.iter().any(|h| h.is_finished()) || t.elapsed() > Duration::from_secs(10) {
                helpers_stop.store(true, Ordering::Release);
                for h in helpers {
                    if let Ok(Err(e)) = h.join() {
                        return Err(e);
                    }
                }
                return Err("IPC threads did not start".into());
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    } else {
        // No IPC: nothing writes the slot or reads the ring (the RT loop then holds only).
        let _ = (writer, consumer);
    }

    const RT_STACK_BYTES: usize = 8 * 1024 * 1024;
    let stop_timeout = Duration::from_secs_f64(settings.stop_timeout_s);
    let opts_rt = opts.clone();
    let rt_counters = counters.clone();
    let rt_thread = std::thread::Builder::new()
        .name("fri-rt".into())
        // Unoptimised builds keep copies of the segment slot (~22 KB each) on the stack in the
        // cycle: 512 KB overflowed there. 8 MiB is plenty for both; mlockall locks it, the
        // first 256 KB are pre-faulted explicitly.
        .stack_size(RT_STACK_BYTES)
        .spawn(move || -> Result<Summary, String> {
            rt::make_current_thread_rt(opts_rt.rt, opts_rt.priority, opts_rt.cpu, &mut report)?;
            let mut ctrl = Box::new(Controller::new(&cfg, &model));
            let mut rx = [0u8; MAX_DATAGRAM_LEN];
            let mut tx = [0u8; MAX_DATAGRAM_LEN];
            let mut hist = Box::new(Histogram::default());
            let (mut received, mut sent, mut timeouts) = (0u64, 0u64, 0u64);
            let mut stop_since: Option<Instant> = None;
            let mut dropped_states = 0u64;
            let mut missed = 0u64;
            // The segment of the slot not yet offered to the cycle (≈ 7 KB, on this stack).
            let mut held: Option<SegmentMsg> = None;
            loop {
                if stop.load(Ordering::Relaxed) && stop_since.is_none() {
                    ctrl.request_stop();
                    stop_since = Some(Instant::now());
                }
                if let Some(t) = stop_since {
                    if ctrl.is_at_rest() || t.elapsed() > stop_timeout {
                        break;
                    }
                }
                let (n, src) = match sock.recv(&mut rx) {
                    Ok(Received::Datagram(n, src)) => (n, src),
                    Ok(Received::Timeout) => {
                        timeouts += 1;
                        ctrl.on_receive_timeout();
                        continue;
                    }
                    Err(e) => return Err(format!("receive: {e}")),
                };
                let t_rx = Instant::now();
                received += 1;
                // A segment taken from the slot is offered with the next datagram that the
                // cycle accepts: a datagram dropped before the cycle (undecodable, NaN) must not
                // swallow it, or the planner's next segment no longer splices onto anything.
                if held.is_none() {
                    held = reader.take().copied();
                }
                let reply = ctrl.on_datagram(
                    rx.get(..n).unwrap_or(&[]),
                    held.as_ref().map(|m| &m.segment),
                    &mut tx,
                );
                if !matches!(
                    reply,
                    Err(CycleError::Decode(_) | CycleError::NonFinite | CycleError::OutOfOrder)
                ) {
                    held = None;
                }
                if let Ok(Some(len)) = reply {
                    if sock.send(tx.get(..len).unwrap_or(&[]), src).is_ok() {
                        sent += 1;
                    }
                    let ns = t_rx.elapsed().as_nanos() as u64;
                    hist.record(ns);
                    if ns > 1_000_000 {
                        missed += 1;
                    }
                }
                let mut s = *ctrl.state();
                s.monotonic_ns = rt::monotonic_ns();
                s.cycle_p50_ns = if received % 1000 == 0 || s.cycle_p50_ns == 0 {
                    hist.quantile_ns(0.5)
                } else {
                    s.cycle_p50_ns
                };
                s.cycle_max_ns = hist.max_ns();
                s.missed_cycles = missed;
                if producer.enqueue(s).is_err() {
                    dropped_states += 1;
                }
            }
            rt_counters
                .states_dropped
                .store(dropped_states, Ordering::Relaxed);
            Ok(Summary {
                rt: report,
                latency: *hist,
                received,
                sent,
                foreign: sock.foreign(),
                decode_errors: ctrl.decode_errors(),
                non_finite: ctrl.non_finite_inputs(),
                out_of_order: ctrl.out_of_order_inputs(),
                timeouts,
                late_wakeups: sock.late_wakeups(),
                last_state: *ctrl.state(),
                stopped_at_rest: ctrl.is_at_rest(),
                segments_in: 0,
                states_out: 0,
                max_external_torque: *ctrl.max_external_torque(),
            })
        })
        .map_err(|e| format!("spawn RT thread: {e}"))?;

    let result = rt_thread
        .join()
        .map_err(|_| "RT thread panicked".to_string())?;
    helpers_stop.store(true, Ordering::Release);
    for h in helpers {
        match h.join() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => eprintln!("lbr-controller: IPC thread: {e}"),
            Err(_) => eprintln!("lbr-controller: IPC thread panicked"),
        }
    }
    let mut summary = result?;
    summary.segments_in = counters.segments_in.load(Ordering::Relaxed);
    summary.states_out = counters.states_out.load(Ordering::Relaxed);
    Ok(summary)
}
