//! Zero-allocation proof for the dynamics: a counting global allocator wraps the system one;
//! the counter is per thread so tests running in parallel do not disturb each other. The first
//! test shows the counter does count.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use lbrgrasp_shared::dynamics::{
    coriolis, coriolis_matrix, flange_pose, forward_dynamics, forward_kinematics, gravity,
    jacobian, mass_matrix, rnea,
};
use lbrgrasp_shared::{JointVector, Model};

struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards every call unchanged to `System`, which upholds the GlobalAlloc contract; the
// counter is a const-initialised thread-local without destructor, so it never allocates itself.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        // SAFETY: same layout the caller gave us.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: ptr came from System.alloc with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        // SAFETY: forwarded unchanged.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_in(f: impl FnOnce()) -> u64 {
    let before = ALLOCS.with(|c| c.get());
    f();
    ALLOCS.with(|c| c.get()) - before
}

#[test]
fn the_counter_counts() {
    let n = allocations_in(|| {
        let v: Vec<u64> = std::hint::black_box(vec![1, 2, 3]);
        std::hint::black_box(&v);
    });
    assert_eq!(n, 1);
}

#[test]
fn dynamics_never_allocate() {
    let m = Model::iiwa14();
    let q = JointVector::from_row_slice(&[0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2]);
    let qd = JointVector::from_row_slice(&[0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7]);
    let qdd = JointVector::from_row_slice(&[0.5, -0.4, 0.3, -0.2, 0.1, 0.0, -0.1]);
    let n = allocations_in(|| {
        for _ in 0..1000 {
            let q = std::hint::black_box(q);
            std::hint::black_box(forward_kinematics(&m, &q));
            std::hint::black_box(flange_pose(&m, &q));
            std::hint::black_box(jacobian(&m, &q));
            std::hint::black_box(rnea(&m, &q, &qd, &qdd));
            std::hint::black_box(gravity(&m, &q));
            std::hint::black_box(coriolis(&m, &q, &qd));
            std::hint::black_box(coriolis_matrix(&m, &q, &qd));
            std::hint::black_box(mass_matrix(&m, &q));
            std::hint::black_box(forward_dynamics(&m, &q, &qd, &qdd));
            std::hint::black_box(m.with_payload(
                1.0,
                qd.fixed_rows::<3>(0).into(),
                nalgebra::Matrix3::identity(),
            ));
        }
    });
    assert_eq!(n, 0, "dynamics allocated {n} times");
}
