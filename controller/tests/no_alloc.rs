//! The controller cycle allocates nothing: ≥ 100 000 full cycles (robot datagram encode → decode →
//! state machine → slot take → segment admission → interpolate → computed torque → supervisor →
//! encode) under a counting global allocator, and a sibling check that the counter counts.
//!
//! The counter is per thread (a `const` thread-local, which itself never allocates) so the test
//! harness's other threads cannot disturb it.
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use lbrgrasp_controller::{Controller, ControllerConfig};
use lbrgrasp_shared::fri::{
    encode_monitoring, ClientCommandMode, ConnectionQuality, Monitoring, SessionState, Timestamp,
    MAX_DATAGRAM_LEN,
};
use lbrgrasp_shared::slot::Slot;
use lbrgrasp_shared::traj::{Sample, Segment};
use lbrgrasp_shared::Model;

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
