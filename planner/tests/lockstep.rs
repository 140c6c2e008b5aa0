//! The daemon in the test rig's lockstep clock over real iceoryx2 (own prefix per test) and real
//! loopback UDP: a fake hub hands out simulated time the way the rig does, plays the controller
//! (state before every planner tick, segments taken after its answer, checked like the
//! controller: order, lateness, splice) and the vision node (30 Hz poses in simulated time).
//!
//! Every verdict is on simulated time and on what was published when; wall-clock bounds are
//! only there so that a broken daemon fails the test instead of hanging it.

use lbrgrasp_planner::daemon::{
    self, AnalyticIk, ConfigError, Core, LockstepConfigError, MpcOptimizer, Optimizer,
    PlannerConfig,
};
use lbrgrasp_planner::filter::MonoNs;
use lbrgrasp_planner::ipc::{Bus, Prefix, Pub, Sub};
use lbrgrasp_shared::lockstep::{Done, Message, Role, Tick, LOCKSTEP_EPOCH_NS};
use lbrgrasp_shared::msg::{self, *};
use lbrgrasp_shared::traj::{Sample, Segment, SpliceTolerance};
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::Duration;

mod cli_support;
mod daemon_support;
use daemon_support::{TestOptimizer, Q0};

/// Tests share 2 cores: run them one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

const MS: u64 = 1_000_000;
/// Wall-clock bound of one wait for the daemon (generous: a stalled VM must not fail a test).
const WALL: Duration = Duration::from_secs(60);

fn config_text() -> String {
    std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/planner.toml"
    ))
    .expect("config/planner.toml")
}

fn config(prefix: &Prefix, solve_s: f64) -> PlannerConfig {
    let mut c = PlannerConfig::from_toml(&config_text()).expect("valid config");
    c.prefix = prefix.as_str().to_string();
    c.lockstep.solve_s = solve_s;
    c
}

fn prefix(name: &str) -> Prefix {
    Prefix::new(&format!("test-{}-lockstep-{name}", std::process::id())).unwrap()
}

/// The rig's end of the lockstep clock.
struct Hub {
    sock: UdpSocket,
    planner: Option<SocketAddr>,
    seq: u64,
}

impl Hub {
    fn new() -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.set_read_timeout(Some(WALL)).unwrap();
        Self {
            sock,
            planner: None,
            seq: 0,
        }
    }

    fn addr(&self) -> SocketAddr {
        self.sock.local_addr().unwrap()
    }

    fn recv(&self) -> (Message, SocketAddr) {
        let mut buf = [0u8; 64];
        let (n, from) = self
            .sock
            .recv_from(&mut buf)
            .expect("a lockstep datagram within the wall-clock bound");
        (
            Message::decode(&buf[..n]).expect("a lockstep message"),
            from,
        )
    }

    /// Waits for the planner's hello and remembers its address.
    fn await_hello(&mut self) -> Message {
        let (m, from) = self.recv();
        self.planner = Some(from);
        m
    }

    /// Hands simulated time `t_ns` (since the lockstep epoch) to the planner; its answer.
    fn tick(&mut self, t_ns: u64) -> Done {
        self.seq += 1;
        let tick = Tick {
            seq: self.seq,
            now_ns: LOCKSTEP_EPOCH_NS + t_ns,
        };
        let to = self.planner.expect("hello first");
        self.sock
            .send_to(&Message::Tick(tick).encode(), to)
            .unwrap();
        loop {
            match self.recv().0 {
                Message::Done(Role::Planner, d) if d.seq == self.seq => return d,
                // Repeated hellos are ignored, as the rig does.
                Message::Hello(Role::Planner) => {}
                m => panic!("unexpected {m:?} while waiting for Done {}", self.seq),
            }
        }
    }
}

/// The controller and the vision node of the rig, on the test's thread.
struct World {
    state: Pub<ControllerState>,
    pose: Pub<ObjectPose>,
    cmd: Pub<PlannerCommand>,
    query_sub: Sub<VisionQuery>,
    seg_sub: Sub<SegmentMsg>,
    status_sub: Sub<PlannerStatus>,
    active: Option<Segment>,
    pending: Option<Segment>,
    query: Option<VisionQuery>,
    last_pose_t: Option<u64>,
    /// The object starts moving along +y at this simulated time (ns), at `speed` m/s.
    move_at: u64,
    speed: f64,
    statuses: Vec<PlannerStatus>,
    _bus: Bus,
}

impl World {
    fn new(p: &Prefix, move_at: u64, speed: f64) -> Self {
        let bus = Bus::new("test-rig", p.clone()).unwrap();
        Self {
            state: bus.publisher(&msg::SERVICE_CONTROLLER_STATE).unwrap(),
            pose: bus.publisher(&msg::SERVICE_OBJECT_POSE).unwrap(),
            cmd: bus.publisher(&msg::SERVICE_PLANNER_COMMAND).unwrap(),
            query_sub: bus.subscriber(&msg::SERVICE_VISION_QUERY).unwrap(),
            seg_sub: bus.subscriber(&msg::SERVICE_SEGMENT).unwrap(),
            status_sub: bus.subscriber(&msg::SERVICE_PLANNER_STATUS).unwrap(),
            active: None,
            pending: None,
            query: None,
            last_pose_t: None,
            move_at,
            speed,
            statuses: vec![],
            _bus: bus,
        }
    }

    /// One simulated ms of the world at `t` (ns since the epoch): the vision node answers the
    /// latest track query with a pose every 33 ms.
    fn step(&mut self, t: u64) {
        while let Some(q) = self.query_sub.recv().unwrap() {
            self.query = Some(q);
        }
        let Some(q) = self.query.filter(|q| q.action == VisionQuery::ACTION_TRACK) else {
            return;
        };
        if self.last_pose_t.is_some_and(|l| t < l + 33 * MS) {
            return;
        }
        self.last_pose_t = Some(t);
        let dy = t.saturating_sub(self.move_at) as f64 * 1e-9 * self.speed;
        let yaw: f64 = 0.3;
        self.pose
            .send(ObjectPose {
                query_id: q.query_id,
                capture_ns: LOCKSTEP_EPOCH_NS + t,
                position: [0.55, 0.05 + dy, 0.10],
                orientation: [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()],
                confidence: 0.95,
                label: q.phrase,
            })
            .unwrap();
    }

    /// The controller's answer to a tick before the planner's: its newest state at `t`.
    fn publish_state(&mut self, t: u64) {
        let robot_t = LOCKSTEP_EPOCH_NS + t;
        if let Some(p) = self.pending.filter(|p| p.t0_ns <= robot_t) {
            self.active = Some(p);
            self.pending = None;
        }
        let r = self.active.map_or(
            Sample {
                q: Q0,
                ..Sample::default()
            },
            |s| s.eval(robot_t),
        );
        self.state
            .send(ControllerState {
                t_ns: robot_t,
                // Lockstep: the monotonic stamp is the robot time.
                monotonic_ns: robot_t,
                q: r.q,
                qd: r.qd,
                q_d: r.q,
                qd_d: r.qd,
                active_segment_id: self.active.map_or(0, |s| s.id),
                pending_segment_id: self.pending.map_or(0, |s| s.id),
                session_state: lbrgrasp_shared::fri::SessionState::CommandingActive.to_wire()
                    as u32,
                ..ControllerState::default()
            })
            .unwrap();
    }

    /// Takes what the planner published, checked like the controller does.
    fn take(&mut self, t: u64) -> Vec<Segment> {
        let robot_t = LOCKSTEP_EPOCH_NS + t;
        let mut got = vec![];
        while let Some(m) = self.seg_sub.recv().unwrap() {
            let s = m.segment;
            assert!(s.t0_ns >= robot_t, "segment {} late at {t} ns", s.id);
            let last = self.pending.or(self.active).map_or(0, |s| s.id);
            assert!(s.id > last, "segment {} after {last}", s.id);
            let base = match (self.pending, self.active) {
                (Some(p), _) if p.t0_ns < s.t0_ns => Some(p),
                (_, a) => a,
            };
            let at = base.map_or(
                Sample {
                    q: Q0,
                    ..Sample::default()
                },
                |b| b.eval(s.t0_ns),
            );
            s.check_splice(&at, &SpliceTolerance::default())
                .unwrap_or_else(|e| panic!("segment {} splice: {e:?}", s.id));
            self.pending = Some(s);
            got.push(s);
        }
        while let Some(st) = self.status_sub.recv().unwrap() {
            self.statuses.push(st);
        }
        got
    }
}

/// When the hub ticks the planner.
#[derive(Clone, Copy)]
enum Schedule {
    /// Every 2 ms of simulated time, whatever it asked for.
    Every2Ms,
    /// As the rig does: when simulated time reaches the planner's `next_wake_ns`.
    AsAsked,
}

/// One planner tick as the hub saw it: simulated time (ns since the epoch), the answer and the
/// segments on `controller/segment` after it.
struct TickRecord {
    t: u64,
    done: Done,
    segments: Vec<Segment>,
}

struct Trace {
    ticks: Vec<TickRecord>,
    statuses: Vec<PlannerStatus>,
    counters: daemon::Counters,
}

impl Trace {
    fn segments(&self) -> Vec<Segment> {
        self.ticks
            .iter()
            .flat_map(|r| r.segments.iter().copied())
            .collect()
    }
}

/// The daemon on a thread in lockstep with a fake hub: the grasp command at 20 ms, the object at
/// rest, moving at `speed` m/s from 0.6 s; `secs` of simulated time.
fn lockstep_run<O: Optimizer + Send + 'static>(
    name: &str,
    opt: O,
    solve_s: f64,
    schedule: Schedule,
    secs: f64,
    speed: f64,
) -> Trace
where
    O::Snapshot: Send,
{
    let p = prefix(name);
    let mut cfg = config(&p, solve_s);
    // The configured replanning period is the optimiser's (the test double steps by h).
    cfg.daemon.replan_period_s = opt.replan_ns() as f64 * 1e-9;
    let kin = AnalyticIk::new(&cfg.tcp, cfg.daemon.joint_limit_margin_rad);
    let mut core = Core::new(cfg, opt, kin).expect("core");
    let mut hub = Hub::new();
    let rig = hub.addr();
    let mut world = World::new(&p, 600 * MS, speed);
    let stop = Arc::new(AtomicBool::new(false));
    let (dp, ds) = (p.clone(), stop.clone());
    let daemon = thread::spawn(move || {
        let bus = Bus::new("test-planner", dp).unwrap();
        daemon::run_lockstep(&bus, &mut core, rig, |_| ds.load(Ordering::Relaxed)).unwrap();
        core.counters()
    });
    assert_eq!(hub.await_hello(), Message::Hello(Role::Planner));
    let mut ticks = vec![];
    let mut next_wake = 0;
    let end = (secs * 1e9) as u64;
    let mut t = 0;
    while t <= end {
        world.step(t);
        if t == 20 * MS {
            assert!(world
                .cmd
                .send(PlannerCommand::new(7, "Please grasp the orange drill").unwrap())
                .is_ok());
        }
        let due = match schedule {
            Schedule::Every2Ms => t % (2 * MS) == 0,
            Schedule::AsAsked => LOCKSTEP_EPOCH_NS + t >= next_wake,
        };
        if due {
            world.publish_state(t);
            let done = hub.tick(t);
            next_wake = done.next_wake_ns;
            let segments = world.take(t);
            ticks.push(TickRecord { t, done, segments });
        }
        t += MS;
    }
    stop.store(true, Ordering::Relaxed);
    // The daemon says bye on its way out.
    loop {
        match hub.recv().0 {
            Message::Bye(Role::Planner) => break,
            Message::Hello(_) => {}
            m => panic!("unexpected {m:?} before bye"),
        }
    }
    let counters = daemon.join().unwrap();
    println!("daemon counters: {counters:?}");
    Trace {
        ticks,
        statuses: world.statuses,
        counters,
    }
}

/// Segments published so far, as the hub's answers count them, must be what it received.
fn check_counts(trace: &Trace) {
    let mut seen = 0;
    for r in &trace.ticks {
        seen += r.segments.len() as u64;
        assert_eq!(r.done.count, seen, "Done.count at {} ns", r.t);
    }
}

/// A solving tick: it asked to be woken `solve_ns` later.
fn solving_ticks(trace: &Trace, solve_ns: u64) -> Vec<usize> {
    trace
        .ticks
        .iter()
        .enumerate()
        .filter(|(i, r)| {
            r.done.next_wake_ns == LOCKSTEP_EPOCH_NS + r.t + solve_ns
                && (*i == 0 || trace.ticks[i - 1].done.next_wake_ns <= LOCKSTEP_EPOCH_NS + r.t)
        })
        .map(|(i, _)| i)
        .collect()
}

fn check_holds(trace: &Trace, solve_ns: u64) {
    let solving = solving_ticks(trace, solve_ns);
    assert!(solving.len() >= 3, "{} solving ticks", solving.len());
    for &i in &solving {
        let start = trace.ticks[i].t;
        let release = start + solve_ns;
        let count = trace.ticks[i].done.count;
        assert!(
            trace.ticks[i].segments.is_empty(),
            "a solving tick's segment went out at once ({start} ns)"
        );
        let later = &trace.ticks[i + 1..];
        // Before release: busy, nothing on controller/segment, the release as the next wake.
        for r in later.iter().take_while(|r| r.t < release) {
            assert!(
                r.segments.is_empty(),
                "segment before release at {} ns",
                r.t
            );
            assert_eq!(r.done.count, count);
            assert_eq!(r.done.next_wake_ns, LOCKSTEP_EPOCH_NS + release);
        }
        // The first tick at or after release publishes it.
        let first = later
            .iter()
            .find(|r| r.t >= release)
            .expect("a tick after release");
        assert_eq!(first.segments.len(), 1, "solve at {start} ns");
        assert_eq!(first.done.count, count + 1);
    }
}

#[test]
fn hello_then_solving_ticks_hold_their_segment_until_release() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let trace = lockstep_run(
        "hold",
        TestOptimizer::new(),
        0.010,
        Schedule::Every2Ms,
        1.0,
        0.0,
    );
    check_counts(&trace);
    check_holds(&trace, 10 * MS);
    let reply = trace
        .statuses
        .iter()
        .find(|s| s.in_reply_to == 7)
        .expect("a reply to the command");
    assert_eq!(reply.failure, FailureCode::None as u32);
    assert_eq!(trace.segments().len() as u64, trace.counters.segments);
    println!(
        "{} ticks, {} segments, {} solves",
        trace.ticks.len(),
        trace.segments().len(),
        trace.counters.solves
    );
}

#[test]
fn a_release_between_ticks_goes_out_at_the_next_tick() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // 5 ms solves against 2 ms ticks: released at the tick 6 ms after the solving one.
    let trace = lockstep_run(
        "odd",
        TestOptimizer::new(),
        0.005,
        Schedule::Every2Ms,
        1.0,
        0.0,
    );
    check_counts(&trace);
    check_holds(&trace, 5 * MS);
    for &i in &solving_ticks(&trace, 5 * MS) {
        let start = trace.ticks[i].t;
        let out = trace.ticks[i + 1..]
            .iter()
            .find(|r| !r.segments.is_empty())
            .unwrap();
        assert_eq!(out.t, start + 6 * MS);
    }
}

#[test]
fn next_wake_follows_tick_and_solve_times() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let trace = lockstep_run(
        "wake",
        TestOptimizer::new(),
        0.010,
        Schedule::AsAsked,
        1.5,
        0.05,
    );
    check_counts(&trace);
    let (mut idle, mut solving, mut published) = (0, 0, 0);
    for w in trace.ticks.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        let asked = a.done.next_wake_ns - LOCKSTEP_EPOCH_NS - a.t;
        match asked {
            x if x == 2 * MS => idle += 1,
            x if x == 10 * MS => {
                solving += 1;
                // The segment of a solve goes out at the tick it asked for, not before (a
                // re-solve dropped as late has none).
                assert!(a.segments.is_empty());
                assert!(b.segments.len() <= 1, "solve at {} ns", a.t);
                published += b.segments.len() as u64;
            }
            x => panic!("next wake {x} ns after the tick at {} ns", a.t),
        }
        // The hub woke it exactly when asked (1 ms world steps).
        assert_eq!(LOCKSTEP_EPOCH_NS + b.t, a.done.next_wake_ns);
    }
    let c = trace.counters;
    println!("{idle} idle ticks, {solving} solving; {c:?}");
    assert!(idle > 100 && solving >= 5, "{idle} idle, {solving} solving");
    assert!(
        c.resolves >= 1,
        "the moving object was re-solved for: {c:?}"
    );
    // The last tick's solve (if any) is still held when the run ends.
    let last_solves = trace
        .ticks
        .last()
        .is_some_and(|r| r.done.next_wake_ns == LOCKSTEP_EPOCH_NS + r.t + 10 * MS);
    assert_eq!(
        solving as u64 + u64::from(last_solves),
        c.solves,
        "every solve asked for solve_s"
    );
    assert!(
        c.segments - published <= u64::from(last_solves),
        "every published segment came from a solve"
    );
}

/// Every bit of a segment.
fn bits(s: &Segment) -> Vec<u64> {
    let mut v = vec![s.id, s.t0_ns, s.h_ns, u64::from(s.n)];
    for x in &s.samples {
        for a in [x.q, x.qd, x.qdd, x.jerk] {
            v.extend(a.iter().map(|f| f.to_bits()));
        }
    }
    v
}

fn assert_identical(a: &Trace, b: &Trace) {
    let (sa, sb) = (a.segments(), b.segments());
    assert!(sa.len() >= 5, "{} segments", sa.len());
    assert_eq!(sa.len(), sb.len());
    for (x, y) in sa.iter().zip(&sb) {
        assert_eq!(bits(x), bits(y), "segment {} differs", x.id);
    }
    let when = |t: &Trace| -> Vec<(u64, Done)> { t.ticks.iter().map(|r| (r.t, r.done)).collect() };
    assert_eq!(when(a), when(b), "the tick sequences differ");
}

#[test]
fn two_runs_publish_bit_identical_segments() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let a = lockstep_run(
        "same-a",
        TestOptimizer::new(),
        0.010,
        Schedule::AsAsked,
        1.5,
        0.05,
    );
    let b = lockstep_run(
        "same-b",
        TestOptimizer::new(),
        0.010,
        Schedule::AsAsked,
        1.5,
        0.05,
    );
    assert_identical(&a, &b);
}

fn mpc(threads: usize) -> MpcOptimizer {
    let cfg = PlannerConfig::from_toml(&config_text()).unwrap();
    let mut params = cfg.mpc_params();
    // As `lbr-planner run --lockstep` builds it.
    params.solver.time_limit_s = f64::INFINITY;
    params.threads = threads;
    MpcOptimizer::new(params).expect("planner")
}

#[test]
fn real_mpc_runs_are_bit_identical_with_one_or_two_solver_threads() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // The object moves from 0.6 s: re-targets, re-solves from a snapshot.
    let a = lockstep_run("mpc-a", mpc(2), 0.010, Schedule::AsAsked, 1.5, 0.05);
    let b = lockstep_run("mpc-b", mpc(2), 0.010, Schedule::AsAsked, 1.5, 0.05);
    let c = lockstep_run("mpc-c", mpc(1), 0.010, Schedule::AsAsked, 1.5, 0.05);
    check_counts(&a);
    assert_identical(&a, &b);
    assert_identical(&a, &c);
    println!(
        "real MPC: {} segments, {} solves, identical over three runs",
        a.segments().len(),
        a.counters.solves
    );
}

#[test]
fn lockstep_config_is_built_in_and_validated() {
    let embedded = PlannerConfig::embedded().unwrap();
    assert_eq!(embedded.lockstep.tick_s, 0.002);
    assert_eq!(embedded.lockstep.solve_s, 0.015);
    assert_eq!(embedded.lockstep.tick_ns(), 2 * MS);
    assert_eq!(embedded.lockstep.solve_ns(), 15 * MS);
    let text = config_text();
    let with = |from: &str, to: &str| {
        assert!(text.contains(from));
        PlannerConfig::from_toml(&text.replace(from, to))
    };
    assert!(matches!(
        with("tick_s = 0.002", "tick_s = 0.0"),
        Err(ConfigError::Lockstep(LockstepConfigError::TickNotPositive(
            _
        )))
    ));
    assert!(matches!(
        with("tick_s = 0.002", "tick_s = nan"),
        Err(ConfigError::Lockstep(LockstepConfigError::TickNotPositive(
            _
        )))
    ));
    assert!(matches!(
        with("tick_s = 0.002", "tick_s = 0.1"),
        Err(ConfigError::Lockstep(
            LockstepConfigError::TickNotBelowPeriod { .. }
        ))
    ));
    assert!(matches!(
        with("solve_s = 0.015", "solve_s = -0.01"),
        Err(ConfigError::Lockstep(
            LockstepConfigError::SolveNotPositive(_)
        ))
    ));
    let e = with("solve_s = 0.015", "solve_s = 0.095").unwrap_err();
    assert!(
        matches!(
            e,
            ConfigError::Lockstep(LockstepConfigError::SolveBeyondBudget { .. })
        ),
        "{e}"
    );
    assert!(e.to_string().contains("lockstep.solve_s"), "{e}");
    assert!(matches!(
        with("solve_s = 0.015", "solve_ms = 10"),
        Err(ConfigError::Parse(_))
    ));
    // Omitted: the defaults.
    let without: String = text
        .lines()
        .filter(|l| {
            !(l.starts_with("[lockstep]") || l.starts_with("tick_s") || l.starts_with("solve_s"))
        })
        .map(|l| format!("{l}\n"))
        .collect();
    assert!(!without.contains("tick_s"));
    let c = PlannerConfig::from_toml(&without).unwrap();
    assert_eq!(c.lockstep, embedded.lockstep);
}

/// Drives a core without IPC on simulated time (2 ms ticks) until its first solve; returns
/// whether that solve produced a segment and the counters.
fn first_solve(solve_ns: Option<u64>) -> (bool, daemon::Counters) {
    let p = prefix("core");
    let mut cfg = config(&p, 0.010);
    // The test double steps by h.
    cfg.daemon.replan_period_s = cfg.daemon.sample_period_s;
    let kin = AnalyticIk::new(&cfg.tcp, cfg.daemon.joint_limit_margin_rad);
    let mut core = Core::new(cfg, TestOptimizer::new(), kin).unwrap();
    if let Some(ns) = solve_ns {
        core.set_simulated_solve_time(ns);
    } else {
        core.set_simulated_time();
    }
    let mut out = daemon::Outbox::default();
    let now = |t: u64| MonoNs(LOCKSTEP_EPOCH_NS + t);
    core.on_command(
        &PlannerCommand::new(1, "grasp the orange drill").unwrap(),
        now(0),
        &mut out,
    );
    let query = out.query.take().expect("a query");
    for k in 0..500u64 {
        let t = k * 2 * MS;
        core.on_controller_state(
            &ControllerState {
                t_ns: now(t).0,
                monotonic_ns: now(t).0,
                q: Q0,
                q_d: Q0,
                session_state: lbrgrasp_shared::fri::SessionState::CommandingActive.to_wire()
                    as u32,
                ..ControllerState::default()
            },
            now(t),
        );
        if k % 16 == 0 {
            core.on_pose(&ObjectPose {
                query_id: query.query_id,
                capture_ns: now(t).0,
                position: [0.55, 0.05, 0.10],
                orientation: [1.0, 0.0, 0.0, 0.0],
                confidence: 0.95,
                label: query.phrase,
            });
        }
        core.tick(now(t), &mut out);
        if core.counters().solves > 0 {
            return (out.segment.is_some(), core.counters());
        }
    }
    panic!("no solve in 1 s");
}

#[test]
fn the_lateness_check_counts_the_simulated_solve_time() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // The first plan starts at most lead + h = 110 ms ahead: a 200 ms solve is late for it.
    let (published, c) = first_solve(Some(10 * MS));
    assert!(published && c.segments == 1 && c.solves == 1, "{c:?}");
    let (published, c) = first_solve(None);
    assert!(published && c.segments == 1, "{c:?}");
    let (published, c) = first_solve(Some(200 * MS));
    assert!(
        !published && c.segments == 0 && c.late_dropped == 1,
        "{c:?}"
    );
}

#[test]
fn the_binary_says_lockstep_answers_ticks_and_leaves_on_sigterm() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let p = prefix("bin");
    let mut hub = Hub::new();
    let rig = hub.addr().to_string();
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_lbr-planner"))
        .args(["run", "--prefix", p.as_str(), "--lockstep", &rig])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start lbr-planner");
    assert_eq!(hub.await_hello(), Message::Hello(Role::Planner));
    // No inputs: an idle tick asks for the next one tick_s later.
    let d = hub.tick(0);
    assert_eq!((d.seq, d.count), (1, 0));
    assert_eq!(d.next_wake_ns, LOCKSTEP_EPOCH_NS + 2 * MS);
    let d = hub.tick(2 * MS);
    assert_eq!(d.next_wake_ns, LOCKSTEP_EPOCH_NS + 4 * MS);
    let pid = i32::try_from(child.id()).unwrap();
    // SAFETY: signalling the child this test started.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    loop {
        match hub.recv().0 {
            Message::Bye(Role::Planner) => break,
            Message::Hello(_) => {}
            m => panic!("unexpected {m:?} before bye"),
        }
    }
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{:?}", out.status);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    for part in [
        "LOCKSTEP clock",
        rig.as_str(),
        "loop every 2 ms",
        "a solve takes 15 ms",
        "never on a real robot",
    ] {
        assert!(stderr.contains(part), "{part:?} not in {stderr}");
    }
}

#[test]
fn the_flag_is_for_the_rig_only_and_on_loopback() {
    let (code, stdout, _) = cli_support::run(&["run", "--help"]);
    assert_eq!(code, 0);
    assert!(stdout.contains("--lockstep <ADDR>"), "{stdout}");
    assert!(stdout.contains("HIL test rig only"), "{stdout}");
    let (code, _, stderr) = cli_support::run(&["run", "--lockstep", "192.0.2.1:9"]);
    assert_eq!(code, 2);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.contains("loopback"), "{stderr}");
    let (code, _, stderr) = cli_support::run(&["run", "--lockstep", "nowhere"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("--lockstep"), "{stderr}");
}
