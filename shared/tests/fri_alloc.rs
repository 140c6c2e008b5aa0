//! The FRI codec never allocates: a counting global allocator around 100 000 encode+decode
//! round trips (25 000 × full monitoring, position+torque command, 2.7-framed monitoring and an
//! error path) must count 0, and a sibling test shows the counter does count.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use lbrgrasp_shared::fri::{self, frame27, Command, Monitoring};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);
thread_local! {
    /// Count only on the thread under test (the harness allocates on others meanwhile).
    static ARMED: Cell<bool> = const { Cell::new(false) };
}
/// Tests in this binary run on several threads; only one arms the counter at a time.
static LOCK: Mutex<()> = Mutex::new(());

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ARMED.with(Cell::get) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn count<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let _g = LOCK.lock().unwrap_or_else(|e| e.into_inner());
    ALLOCS.store(0, Ordering::SeqCst);
    ARMED.with(|a| a.set(true));
    let r = f();
    ARMED.with(|a| a.set(false));
    (r, ALLOCS.load(Ordering::SeqCst))
}

fn full_monitoring() -> Monitoring {
    let q = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7];
    Monitoring {
        measured_position: Some(q),
        measured_torque: Some(q),
        commanded_position: Some(q),
        commanded_torque: Some(q),
        external_torque: Some(q),
        ipo_position: Some(q),
        drive_state: Some([fri::DriveState::Active; 7]),
        timestamp: Some(fri::Timestamp { sec: 1, nanosec: 2 }),
        send_period_ms: 1,
        receive_multiplier: 1,
        ..Monitoring::default()
    }
}

#[test]
fn codec_does_not_allocate() {
    let m = full_monitoring();
    let c = Command {
        joint_position: Some([0.1; 7]),
        joint_torque: Some([0.0; 7]),
        ..Command::default()
    };
    let mut buf = [0u8; fri::MAX_DATAGRAM_LEN];
    let (ok, allocs) = count(|| {
        let mut ok = 0usize;
        for i in 0..25_000u32 {
            let mut m = m;
            m.sequence_counter = i;
            let n = fri::encode_monitoring(&m, &mut buf).unwrap_or(0);
            ok += usize::from(fri::decode_monitoring(&buf[..n]) == Ok(m));
            let n = fri::encode_command(&c, &mut buf).unwrap_or(0);
            ok += usize::from(fri::decode_command(&buf[..n]).is_ok());
            let n = frame27::encode_monitoring(&m, &mut buf).unwrap_or(0);
            ok += usize::from(frame27::decode_monitoring(&buf[..n]).is_ok());
            // Error paths too.
            ok += usize::from(fri::decode_monitoring(&buf[..n / 2]).is_err());
        }
        ok
    });
    assert_eq!(ok, 100_000);
    assert_eq!(allocs, 0, "the FRI codec allocated");
}

#[test]
fn counter_counts() {
    let (v, allocs) = count(|| std::hint::black_box(vec![1u8; 16]));
    assert_eq!(v.len(), 16);
    assert!(allocs >= 1, "counting allocator saw no allocation");
}
