//! `lbr-controller --lockstep` as a real process, over real loopback UDP and real iceoryx2 (one
//! service prefix per test): the test plays the rig, with its own lockstep hub socket and a fake
//! FRI robot that sends one datagram at a time and waits for the reply, its time stamps one send
//! period apart in the lockstep time domain.
//!
//! It shows: the controller says hello; a segment published on `controller/segment` is not taken
//! before a tick (however long the wall clock runs); at a tick it is put into the slot
//! (`Done.count`), the state published in answer to the tick is the state of the last answered
//! datagram and stamped `monotonic_ns == t_ns`, and the next cycle takes the segment; datagrams
//! 300 ms apart on the wall clock are one send period apart in simulated time, so the controller
//! counts no receive timeout and latches no stale-input fault, where without `--lockstep` the
//! same gap is a stale-input fault. Every wait is bounded generously; no verdict depends on how
//! fast the host is.
use iceoryx2::port::subscriber::Subscriber;
use lbrgrasp_shared::fri::testing::torque_monitoring;
use lbrgrasp_shared::fri::{decode_command, encode_monitoring, SessionState, MAX_DATAGRAM_LEN};
use lbrgrasp_shared::ipc::{self as shm, open_service, Svc};
use lbrgrasp_shared::lockstep::{Done, Message, Role, Tick, LOCKSTEP_EPOCH_NS};
use lbrgrasp_shared::msg::{
    supervisor_flags, ControllerState, SegmentMsg, SERVICE_CONTROLLER_STATE, SERVICE_SEGMENT,
};
use lbrgrasp_shared::reason::Reason;
use lbrgrasp_shared::summary::ExitSummary;
use lbrgrasp_shared::traj::{Sample, Segment};
use std::io::Read;
use std::net::{SocketAddr, UdpSocket};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

const Q: [f64; 7] = [0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2];
const PERIOD_NS: u64 = 1_000_000;
/// Bound on every wait for the controller (start-up of an unoptimised binary on a loaded host
/// included).
const PATIENCE: Duration = Duration::from_secs(10);
/// The wall-clock gap between datagrams that the stale-input bound (20 ms) would not survive.
const GAP: Duration = Duration::from_millis(300);

/// The rig's lockstep socket.
struct Hub {
    sock: UdpSocket,
    controller: Option<SocketAddr>,
}

impl Hub {
    fn bind() -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.set_read_timeout(Some(PATIENCE)).unwrap();
        Self {
            sock,
            controller: None,
        }
    }

    fn addr(&self) -> SocketAddr {
        self.sock.local_addr().unwrap()
    }

    /// The next lockstep message (within [`PATIENCE`]).
    fn recv(&self) -> (Message, SocketAddr) {
        let mut buf = [0u8; 64];
        let (n, from) = self
            .sock
            .recv_from(&mut buf)
            .expect("a lockstep message from the controller");
        (Message::decode(&buf[..n]).unwrap(), from)
    }

    fn wait_hello(&mut self) {
        let (m, from) = self.recv();
        assert_eq!(m, Message::Hello(Role::Controller));
        self.controller = Some(from);
    }

    /// Hands the controller simulated time `now_ns`; its answer (repeated hellos skipped).
    fn tick(&self, seq: u64, now_ns: u64) -> Done {
        let to = self.controller.expect("hello first");
        let t = Message::Tick(Tick { seq, now_ns });
        self.sock.send_to(&t.encode(), to).unwrap();
        loop {
            match self.recv().0 {
                Message::Hello(Role::Controller) => {}
                Message::Done(Role::Controller, d) => return d,
                other => panic!("{other:?} in answer to a tick"),
            }
        }
    }

    /// Waits for the controller's bye (hellos and nothing else before it).
    fn wait_bye(&self) {
        loop {
            match self.recv().0 {
                Message::Hello(Role::Controller) => {}
                Message::Bye(Role::Controller) => return,
                other => panic!("{other:?} instead of bye"),
            }
        }
    }
}

/// A fake FRI robot: one monitoring datagram at a time, answered before the next; time stamps
/// one send period apart from `t0_ns`.
struct Robot {
    sock: UdpSocket,
    to: SocketAddr,
    seq: u32,
    t0_ns: u64,
}

impl Robot {
    fn new(t0_ns: u64) -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        let port = free_udp_port();
        Self {
            sock,
            to: SocketAddr::from(([127, 0, 0, 1], port)),
            seq: 0,
            t0_ns,
        }
    }

    fn addr(&self) -> SocketAddr {
        self.sock.local_addr().unwrap()
    }

    /// Sends the next datagram in `state`; returns its time stamp and whether it was answered
    /// within `wait` (late replies to earlier datagrams are skipped).
    fn send(&mut self, state: SessionState, wait: Duration) -> (u64, bool) {
        let seq = self.seq;
        let t = self.t0_ns + u64::from(seq) * PERIOD_NS;
        let m = torque_monitoring(seq, state, t, Q);
        let mut buf = [0u8; MAX_DATAGRAM_LEN];
        let n = encode_monitoring(&m, &mut buf).unwrap();
        self.sock.send_to(&buf[..n], self.to).unwrap();
        self.seq += 1;
        let end = Instant::now() + wait;
        let mut rx = [0u8; MAX_DATAGRAM_LEN];
        loop {
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return (t, false);
            }
            self.sock.set_read_timeout(Some(left)).unwrap();
            match self.sock.recv(&mut rx) {
                Ok(n) => {
                    let reply = decode_command(&rx[..n]).unwrap();
                    if reply.reflected_sequence_counter == seq {
                        return (t, true);
                    }
                }
                Err(_) => {
                    // Nobody listening yet (ICMP port unreachable), or silence.
                    std::thread::sleep(Duration::from_millis(5));
                    return (t, false);
                }
            }
        }
    }

    /// `count` datagrams in `state`, each answered; the time stamp of the last.
    fn cycles(&mut self, state: SessionState, count: u32) -> u64 {
        let mut t = 0;
        for _ in 0..count {
            let (stamp, answered) = self.send(state, PATIENCE);
            assert!(answered, "no reply to the datagram at {stamp}");
            t = stamp;
        }
        t
    }

    /// MONITORING_READY until the controller answers (it may not have bound its socket yet),
    /// then COMMANDING_WAIT, then COMMANDING_ACTIVE; the last time stamp.
    fn start_commanding(&mut self) -> u64 {
        let end = Instant::now() + PATIENCE;
        while !self
            .send(SessionState::MonitoringReady, Duration::from_millis(50))
            .1
        {
            assert!(Instant::now() < end, "the controller never answered");
        }
        self.cycles(SessionState::MonitoringReady, 5);
        self.cycles(SessionState::CommandingWait, 5);
        self.cycles(SessionState::CommandingActive, 10)
    }
}

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

struct Ctl(Child);

impl Drop for Ctl {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn controller(robot: &Robot, extra: &[&str]) -> Ctl {
    let child = Command::new(env!("CARGO_BIN_EXE_lbr-controller"))
        .args(["--robot", &robot.addr().to_string(), "--bind", "127.0.0.1"])
        .args(["--port", &robot.to.port().to_string(), "--rt", "off"])
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    Ctl(child)
}

/// SIGTERM, then MONITORING_READY datagrams until the controller exits (a lockstep controller
/// sees the request at its next datagram); its exit status and stderr.
fn stop(mut ctl: Ctl, robot: &mut Robot) -> (ExitStatus, String) {
    let pid = i32::try_from(ctl.0.id()).unwrap();
    // SAFETY: kill(2) on our own child, not yet reaped.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    let end = Instant::now() + PATIENCE;
    let status = loop {
        if let Some(s) = ctl.0.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < end, "no exit after SIGTERM");
        robot.send(SessionState::MonitoringReady, Duration::from_millis(20));
    };
    let mut err = String::new();
    if let Some(e) = ctl.0.stderr.as_mut() {
        e.read_to_string(&mut err).unwrap();
    }
    (status, err)
}

/// Every state sample waiting on `sub`.
fn states(sub: &Subscriber<Svc, ControllerState, ()>) -> Vec<ControllerState> {
    let mut v = Vec::new();
    while let Some(s) = sub.receive().unwrap() {
        v.push(*s.payload());
    }
    v
}

/// The one state sample published in answer to a tick.
fn tick_state(sub: &Subscriber<Svc, ControllerState, ()>) -> ControllerState {
    let v = states(sub);
    assert_eq!(v.len(), 1, "one state sample per tick: {v:?}");
    v[0]
}

/// A segment that stays at `Q` (zero jerk), starting at `t0_ns`.
fn still_segment(id: u64, t0_ns: u64) -> Segment {
    let x0 = Sample {
        q: Q,
        ..Sample::default()
    };
    Segment::integrate(id, t0_ns, 20 * PERIOD_NS, &x0, &[[0.0; 7]; 4]).unwrap()
}

// One scenario whose steps build on each other: it reads best top to bottom.
#[allow(clippy::too_many_lines)]
#[test]
fn ticks_hand_over_segments_and_state_and_wall_gaps_are_not_stale() {
    let mut hub = Hub::bind();
    let mut robot = Robot::new(LOCKSTEP_EPOCH_NS);
    let prefix = format!("test-lockstep-{}-{}", std::process::id(), robot.to.port());
    let hub_addr = hub.addr().to_string();
    let ctl = controller(&robot, &["--ipc-prefix", &prefix, "--lockstep", &hub_addr]);

    // 1. Hello: the IPC side is up (it says hello after opening its ports).
    hub.wait_hello();
    let node = shm::node(None).unwrap();
    let state_sub = open_service::<ControllerState>(&node, &prefix, &SERVICE_CONTROLLER_STATE)
        .unwrap()
        .subscriber()
        .unwrap();
    let seg_pub = open_service::<SegmentMsg>(&node, &prefix, &SERVICE_SEGMENT)
        .unwrap()
        .publisher()
        .unwrap();

    // 2. Cycles run, but no state is published without a tick.
    let t1 = robot.start_commanding();
    assert!(
        states(&state_sub).is_empty(),
        "state published before a tick"
    );

    // 3. First tick: nothing in the slot; the state of the last answered datagram, stamped in
    // the lockstep time domain.
    let d = hub.tick(1, t1);
    assert_eq!(
        d,
        Done {
            seq: 1,
            next_wake_ns: u64::MAX,
            count: 0
        }
    );
    let s = tick_state(&state_sub);
    assert_eq!(s.t_ns, t1, "the state of the tick");
    assert_eq!(s.monotonic_ns, s.t_ns, "lockstep time domain");
    assert_eq!(
        s.session_state,
        SessionState::CommandingActive.to_wire() as u32
    );
    assert_eq!((s.active_segment_id, s.pending_segment_id), (0, 0));

    // 4. A segment is published; the wall clock runs (the 1 ms bridge would long have taken it)
    // and cycles run: without a tick it does not reach the slot.
    let seg = still_segment(1, t1 + 50 * PERIOD_NS);
    seg_pub.send_copy(SegmentMsg { segment: seg }).unwrap();
    std::thread::sleep(Duration::from_millis(200));
    let t2 = robot.cycles(SessionState::CommandingActive, 10);
    let d = hub.tick(2, t2);
    // The tick drains it into the slot before answering...
    assert_eq!((d.seq, d.count), (2, 1));
    // ...and the state of the tick is from before: no cycle has seen the segment yet.
    let s = tick_state(&state_sub);
    assert_eq!((s.t_ns, s.monotonic_ns), (t2, t2));
    assert_eq!((s.active_segment_id, s.pending_segment_id), (0, 0));

    // 5. The next datagram's cycle takes it (pending: it starts later).
    let t3 = robot.cycles(SessionState::CommandingActive, 1);
    let d = hub.tick(3, t3);
    assert_eq!((d.seq, d.count), (3, 1), "no second segment");
    let s = tick_state(&state_sub);
    assert_eq!((s.t_ns, s.monotonic_ns), (t3, t3));
    assert_eq!(s.rejections, 0, "rejection code {}", s.last_rejection);
    assert_eq!(s.pending_segment_id, 1, "the cycle after the tick took it");

    // 6. Datagrams 300 ms apart on the wall clock, one send period apart in simulated time:
    // answered, no receive timeout, no stale input (the segment becomes active meanwhile).
    for _ in 0..3 {
        std::thread::sleep(GAP);
        robot.cycles(SessionState::CommandingActive, 1);
    }
    let t4 = robot.cycles(SessionState::CommandingActive, 50);
    let d = hub.tick(4, t4);
    assert_eq!((d.seq, d.count), (4, 1));
    let s = tick_state(&state_sub);
    assert_eq!((s.t_ns, s.monotonic_ns), (t4, t4));
    assert_eq!(
        s.supervisor_flags & supervisor_flags::STALE_INPUT,
        0,
        "stale input after wall-clock gaps (flags {:#x})",
        s.supervisor_flags
    );
    assert!(!s.is_faulted(), "fault {:#x}", s.supervisor_flags);
    assert_eq!(s.active_segment_id, 1, "the segment ran on simulated time");

    // 7. The robot ends the session; SIGTERM; bye; the exit summary agrees.
    robot.cycles(SessionState::MonitoringReady, 1);
    let (status, err) = stop(ctl, &mut robot);
    assert!(status.success(), "{status:?}\n{err}");
    hub.wait_bye();
    assert!(
        err.contains("LOCKSTEP clock: simulated time from the test rig at")
            && err.contains("never on a real robot"),
        "{err}"
    );
    assert!(err.contains("clock: lockstep"), "{err}");
    let summary = ExitSummary::parse(&err).unwrap();
    assert_eq!(summary.timeouts, 0, "receive timeouts\n{err}");
    assert_ne!(summary.fault_reason(), Some(Reason::StaleInput));
    assert_eq!(summary.segments_in, 1);
    assert_eq!(summary.states_out, 4, "one state per tick");
}

#[test]
fn without_lockstep_a_300_ms_gap_is_a_stale_input_fault() {
    let mut robot = Robot::new(LOCKSTEP_EPOCH_NS);
    let ctl = controller(&robot, &["--no-ipc"]);
    robot.start_commanding();
    std::thread::sleep(GAP);
    robot.cycles(SessionState::CommandingActive, 1);
    robot.cycles(SessionState::MonitoringReady, 1);
    let (status, err) = stop(ctl, &mut robot);
    assert!(status.success(), "{status:?}\n{err}");
    assert!(!err.contains("LOCKSTEP"), "{err}");
    assert!(err.contains("clock: realtime"), "{err}");
    let summary = ExitSummary::parse(&err).unwrap();
    assert!(summary.timeouts >= 1, "{err}");
    assert_eq!(summary.fault_reason(), Some(Reason::StaleInput), "{err}");
}

#[test]
fn lockstep_refuses_an_address_off_loopback() {
    let robot = Robot::new(LOCKSTEP_EPOCH_NS);
    let mut ctl = controller(&robot, &["--lockstep", "192.0.2.1:9000"]);
    let status = ctl.0.wait().unwrap();
    let mut err = String::new();
    ctl.0
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert!(!status.success());
    assert!(err.contains("not a loopback address"), "{err}");
}

#[test]
fn help_says_lockstep_is_for_the_test_rig_only() {
    let out = Command::new(env!("CARGO_BIN_EXE_lbr-controller"))
        .arg("--help")
        .output()
        .unwrap();
    let help = String::from_utf8(out.stdout).unwrap();
    assert!(help.contains("--lockstep <ADDR>"), "{help}");
    assert!(
        help.contains("HIL test rig only, never on a real robot"),
        "{help}"
    );
}

#[test]
fn no_deployed_unit_runs_in_lockstep() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy");
    let mut units = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if !name.contains(".service") {
            continue;
        }
        units += 1;
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(!text.contains("--lockstep"), "{name} runs in lockstep");
    }
    assert!(units >= 1, "no systemd units in {dir}");
}
