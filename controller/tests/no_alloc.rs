//! The controller cycle allocates nothing: ≥ 100 000 full cycles (robot datagram encode → decode →
//! state machine → slot take → segment admission → interpolate → computed torque → supervisor →
//! encode) under a counting global allocator, and a sibling check that the counter counts. The
//! real RT loop allocates nothing either: socket receive and send over loopback UDP, kernel time
//! stamps, the latency histogram, the state ring (or the lockstep state slot), receive timeouts,
//! a fault and its damped hold, the stop request, each pass counted.
//!
//! The counter is per thread (a `const` thread-local, which itself never allocates) so the test
//! harness's other threads cannot disturb it.
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use lbrgrasp_controller::host::config::File;
use lbrgrasp_controller::host::ipc::{IpcCounters, STATE_RING};
use lbrgrasp_controller::host::rt::RtMode;
use lbrgrasp_controller::host::run::{Options, RtLoop, StateSink};
use lbrgrasp_controller::host::socket::FriSocket;
use lbrgrasp_controller::{Controller, ControllerConfig};
use lbrgrasp_shared::fri::{
    encode_monitoring, ClientCommandMode, ConnectionQuality, Monitoring, SessionState, Timestamp,
    MAX_DATAGRAM_LEN,
};
use lbrgrasp_shared::msg::{supervisor_flags, ControllerState, SegmentMsg};
use lbrgrasp_shared::slot::Slot;
use lbrgrasp_shared::traj::{Sample, Segment};
use lbrgrasp_shared::Model;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

struct Counting;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

fn note() {
    // `try_with`: the allocator may run during thread teardown.
    let _ = ARMED.try_with(|a| {
        if a.get() {
            let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        }
    });
}

// SAFETY: forwards to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as ours.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        note();
        // SAFETY: same contract as ours.
        unsafe { System.realloc(p, l, n) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as ours.
        unsafe { System.alloc_zeroed(l) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn counted<R>(f: impl FnOnce() -> R) -> (R, u64) {
    COUNT.with(|c| c.set(0));
    ARMED.with(|a| a.set(true));
    let r = f();
    ARMED.with(|a| a.set(false));
    (r, COUNT.with(|c| c.get()))
}

#[test]
fn the_counter_counts() {
    let (v, n) = counted(|| std::hint::black_box(vec![1u8; 16]));
    assert_eq!(v.len(), 16);
    assert!(n >= 1, "a Vec allocation was not counted");
    let (_, n) = counted(|| std::hint::black_box(Box::new([0u64; 4])));
    assert!(n >= 1);
}

#[test]
fn hundred_thousand_cycles_allocate_nothing() {
    const CYCLES: u64 = 100_000;
    let model = Model::iiwa14();
    let cfg = ControllerConfig::iiwa14(&model);
    let mut ctrl = Box::new(Controller::new(&cfg, &model));
    let mut slot = Box::new(Slot::new(Segment::default()));
    let (mut writer, mut reader) = slot.split();
    let q0 = [0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2];
    let jerks = [[0.0; 7], [3.0; 7], [-3.0; 7], [-3.0; 7], [3.0; 7], [0.0; 7]];
    let mut rx = Box::new([0u8; MAX_DATAGRAM_LEN]);
    let mut tx = Box::new([0u8; MAX_DATAGRAM_LEN]);
    let t_start: u64 = 1_700_000_000_000_000_000;

    let ((replies, torque_replies), n) = counted(|| {
        let mut replies = 0u64;
        let mut torque = 0u64;
        let mut q = q0;
        let mut next_id = 1;
        for k in 0..CYCLES {
            let t = t_start + k * 1_000_000;
            let state = match k {
                0..10 => SessionState::MonitoringReady,
                10..20 => SessionState::CommandingWait,
                _ => SessionState::CommandingActive,
            };
            // Every 0.5 s the "planner" publishes a fresh rest-to-rest segment from the current
            // reference; the cycle takes it from the slot like the RT loop does.
            if k >= 20 && k % 500 == 0 {
                let x0 = Sample {
                    q: ctrl.reference().q,
                    ..Sample::default()
                };
                let t0 = ctrl.now().as_nanos() + 20_000_000;
                if let Ok(s) = Segment::integrate(next_id, t0, 50_000_000, &x0, &jerks) {
                    writer.publish(&s);
                    next_id += 1;
                }
            }
            let m = Monitoring {
                sequence_counter: k as u32,
                session_state: state,
                quality: ConnectionQuality::Excellent,
                send_period_ms: 1,
                receive_multiplier: 1,
                measured_position: Some(q),
                timestamp: Some(Timestamp {
                    sec: (t / 1_000_000_000) as u32,
                    nanosec: (t % 1_000_000_000) as u32,
                }),
                ipo_position: (k >= 10).then_some(q),
                client_command_mode: Some(ClientCommandMode::Torque),
                // The contact check runs on every cycle (under its limits: no fault).
                external_torque: Some([1.0, -2.0, 0.5, 3.0, -0.2, 0.1, 0.05]),
                ..Monitoring::default()
            };
            let len = encode_monitoring(&m, &mut rx[..]).unwrap_or(0);
            let seg = reader.take();
            let Ok(reply) = ctrl.on_datagram(&rx[..len], seg, &mut tx[..]) else {
                continue;
            };
            if reply.is_some() {
                replies += 1;
            }
            // Perfect position tracking stands in for the robot here (dynamics are exercised in
            // tests/cycle.rs); the point is that every stage of the cycle runs.
            if state == SessionState::CommandingActive {
                q = ctrl.reference().q;
                if ctrl.state().tau.iter().any(|t| *t != 0.0) {
                    torque += 1;
                }
            }
        }
        (replies, torque)
    });
    assert_eq!(n, 0, "{n} allocations in {CYCLES} cycles");
    assert_eq!(replies, CYCLES, "every cycle was answered");
    assert!(
        torque_replies > CYCLES / 2,
        "computed torque ran ({torque_replies} cycles)"
    );
    assert!(
        ctrl.state().active_segment_id > 100,
        "segments were swapped in"
    );
    assert_eq!(ctrl.state().rejections, 0, "segments were accepted");
    assert_eq!(ctrl.fault(), None);
}

/// What the robot of [`rt_loop_allocates_nothing_over_loopback_udp`] sends, in order.
const ROBOT_SCRIPT: [(SessionState, u32); 7] = [
    (SessionState::MonitoringReady, 50),
    (SessionState::CommandingWait, 50),
    (SessionState::CommandingActive, 300),
    // Then the arm jumps 0.2 rad on A4 (a fault and the damped hold), then 100 ms of silence
    // (receive timeouts, stale input), then commanding again and the stop request.
    (SessionState::CommandingActive, 100),
    (SessionState::CommandingWait, 50),
    (SessionState::CommandingActive, 200),
    (SessionState::MonitoringReady, 20),
];

/// A 1 kHz FRI robot on loopback UDP playing [`ROBOT_SCRIPT`]; sets `stop` during the last
/// commanding phase, as SIGTERM would.
fn script_robot(
    sock: UdpSocket,
    to: SocketAddr,
    stop: Arc<AtomicBool>,
    mut writer: lbrgrasp_shared::slot::Writer<'static, SegmentMsg>,
) {
    let mut buf = [0u8; MAX_DATAGRAM_LEN];
    let mut reply = [0u8; MAX_DATAGRAM_LEN];
    let t_start: u64 = 1_700_000_000_000_000_000;
    let mut seq = 0u32;
    let mut next = Instant::now();
    for (phase, (state, count)) in ROBOT_SCRIPT.iter().enumerate() {
        if phase == 4 {
            std::thread::sleep(Duration::from_millis(100));
        }
        for k in 0..*count {
            let mut q = [0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2];
            if phase == 3 {
                q[3] += 0.2;
            }
            if phase == 2 && k == 100 {
                // A segment from where the arm is; the loop takes it from the slot.
                let x0 = Sample {
                    q,
                    ..Sample::default()
                };
                let t0 = t_start + u64::from(seq + 20) * 1_000_000;
                if let Ok(s) = Segment::integrate(1, t0, 50_000_000, &x0, &[[0.0; 7]; 4]) {
                    writer.publish(&SegmentMsg { segment: s });
                }
            }
            if phase == 5 && k == 100 {
                stop.store(true, Ordering::Relaxed);
            }
            let t = t_start + u64::from(seq) * 1_000_000;
            let m = Monitoring {
                sequence_counter: seq,
                session_state: *state,
                quality: ConnectionQuality::Excellent,
                send_period_ms: 1,
                receive_multiplier: 1,
                measured_position: Some(q),
                ipo_position: Some(q),
                timestamp: Some(Timestamp {
                    sec: (t / 1_000_000_000) as u32,
                    nanosec: (t % 1_000_000_000) as u32,
                }),
                client_command_mode: Some(ClientCommandMode::Torque),
                external_torque: Some([1.0, -2.0, 0.5, 3.0, -0.2, 0.1, 0.05]),
                ..Monitoring::default()
            };
            let len = encode_monitoring(&m, &mut buf[..]).unwrap_or(0);
            let _ = sock.send_to(&buf[..len], to);
            let _ = sock.recv(&mut reply);
            seq = seq.wrapping_add(1);
            next += Duration::from_millis(1);
            if let Some(wait) = next.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
    }
}

#[test]
fn rt_loop_allocates_nothing_over_loopback_udp() {
    rt_loop_over_loopback_udp(false);
}

/// The same with the lockstep thread's latest-value state slot in place of the ring.
#[test]
fn rt_loop_with_the_lockstep_state_slot_allocates_nothing() {
    rt_loop_over_loopback_udp(true);
}

fn rt_loop_over_loopback_udp(latest: bool) {
    let settings = File::load(None).unwrap().resolve(&Model::iiwa14()).unwrap();
    let any: SocketAddr = "127.0.0.1:0".parse().unwrap();
    let stale = Duration::from_nanos(settings.controller.supervisor.stale_timeout_ns);
    let sock = FriSocket::bind(any, any, stale).unwrap();
    let to = sock.local_addr().unwrap();
    let slot = Box::leak(Box::new(Slot::new(SegmentMsg::default())));
    let (writer, reader) = slot.split();
    let ring: &'static mut heapless::spsc::Queue<ControllerState, STATE_RING> =
        Box::leak(Box::new(heapless::spsc::Queue::new()));
    let (producer, mut consumer) = ring.split();
    let state_slot = Box::leak(Box::new(Slot::new(ControllerState::default())));
    let (state_writer, mut state_reader) = state_slot.split();
    let sink = if latest {
        StateSink::Latest(state_writer)
    } else {
        StateSink::Ring(producer)
    };
    let stop = Arc::new(AtomicBool::new(false));
    let opts = Options {
        robot: any,
        bind: any,
        rt: RtMode::Off,
        priority: 80,
        cpu: None,
        no_ipc: true,
        lockstep: None,
    };
    let counters = Arc::new(IpcCounters::default());
    let rt_loop = RtLoop::new(&opts, &settings, sock, reader, sink, stop.clone(), counters);
    let robot_sock = UdpSocket::bind(any).unwrap();
    robot_sock
        .set_read_timeout(Some(Duration::from_micros(800)))
        .unwrap();
    let robot = std::thread::spawn(move || script_robot(robot_sock, to, stop, writer));

    let mut running = rt_loop.start();
    let mut flags = 0u32;
    let mut states = 0u64;
    let (result, n) = counted(|| {
        for _ in 0..20_000 {
            match running.step() {
                Ok(true) => {}
                other => return other,
            }
            // The publisher's end of the ring, drained here so the ring never fills.
            while let Some(s) = consumer.dequeue() {
                flags |= s.supervisor_flags;
                states += 1;
            }
            // The lockstep thread's end of the slot, taken on every pass here.
            if let Some(s) = state_reader.take() {
                flags |= s.supervisor_flags;
                states += 1;
            }
        }
        Ok(true)
    });
    robot.join().unwrap();
    let summary = running.finish();
    assert!(
        matches!(result, Ok(false)),
        "the loop ended on its own: {result:?}"
    );
    assert_eq!(n, 0, "{n} allocations in the RT loop");
    assert!(summary.sent > 700, "{} replies", summary.sent);
    assert!(
        summary.timeouts >= 1,
        "{} receive timeouts",
        summary.timeouts
    );
    assert!(summary.latency.count() > 700);
    assert!(states > 700);
    let fault = flags & (supervisor_flags::TRACKING_ERROR | supervisor_flags::VELOCITY_LIMIT);
    assert_ne!(fault, 0, "a fault and its hold ran (flags {flags:#x})");
    assert_ne!(flags & supervisor_flags::STALE_INPUT, 0, "stale input");
    assert_ne!(flags & supervisor_flags::STOPPING, 0, "stop request");
    assert!(summary.stopped_at_rest);
}
