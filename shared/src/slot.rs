//! Single-writer / single-reader latest-value slot (triple buffer), for handing trajectory
//! segments from the IPC bridge thread to the RT thread (DESIGN.md "Time, segments and the atomic
//! swap"; realtime-and-ipc.md §4).
//!
//! Three buffers; at any instant one is owned by the writer (*back*), one by the reader (*front*)
//! and one is parked in the shared *middle* index together with a "fresh" bit. Publishing is one
//! atomic swap of the back index into the middle; taking is one atomic swap of the front index
//! into the middle. Guarantees:
//! - **wait-free** for both sides: a bounded number of instructions, no retry loop, no lock;
//! - **no torn reads** by construction: a buffer is only ever touched by the side that owns it, so
//!   there is no racy read at all (unlike a seqlock's optimistic copy);
//! - **latest value**: the reader sees the most recent publish; intermediate values may be skipped;
//! - no allocation; `T: Copy` so nothing needs dropping; works in `no_std`.
//!
//! Single writer / single reader is enforced by the types: [`Slot::split`] takes `&mut self` and
//! returns one [`Writer`] and one [`Reader`], neither of which is `Clone`.
#![deny(clippy::undocumented_unsafe_blocks)]

use core::cell::UnsafeCell;
use core::sync::atomic::{AtomicU8, Ordering};

/// Mask of the buffer index (0..3) inside the middle word.
const INDEX: u8 = 0b011;
/// Set in the middle word when its buffer holds a value the reader has not taken yet.
const FRESH: u8 = 0b100;

/// Pads each buffer to its own cache line(s) so writer and reader never share one.
#[repr(align(64))]
struct Padded<T>(UnsafeCell<T>);

/// The shared storage. Create it once (e.g. in a `static` or leaked at start-up), then
/// [`split`](Slot::split) it.
pub struct Slot<T: Copy> {
    bufs: [Padded<T>; 3],
    /// Index of the parked buffer, plus [`FRESH`].
    middle: AtomicU8,
    /// Writer-owned buffer index; only the [`Writer`] touches it (Relaxed: it is never shared
    /// concurrently — split hands it to exactly one handle, and a re-split happens after both
    /// handles' borrows ended, which is itself a synchronisation point).
    back: AtomicU8,
    /// Reader-owned buffer index; only the [`Reader`] touches it (same argument as `back`).
    front: AtomicU8,
}

// SAFETY: the buffers are shared between exactly one Writer and one Reader (enforced by `split`
// taking `&mut self`); each buffer is accessed only by its current owner, and ownership moves
// through the AcqRel swaps on `middle`, which order the previous owner's accesses before the new
// owner's. Values move between threads, hence `T: Send`.
unsafe impl<T: Copy + Send> Sync for Slot<T> {}

impl<T: Copy> Slot<T> {
    /// A slot whose three buffers hold `init`; nothing is fresh yet.
    pub const fn new(init: T) -> Self {
        Self {
            bufs: [
                Padded(UnsafeCell::new(init)),
                Padded(UnsafeCell::new(init)),
                Padded(UnsafeCell::new(init)),
            ],
            middle: AtomicU8::new(1),
            back: AtomicU8::new(0),
            front: AtomicU8::new(2),
        }
    }

    /// The one writer and the one reader. Exclusive borrow: no second pair can exist while these
    /// live.
    pub fn split(&mut self) -> (Writer<'_, T>, Reader<'_, T>) {
        let s: &Self = self;
        (Writer { slot: s }, Reader { slot: s })
    }

    fn buf(&self, i: u8) -> *mut T {
        // Only 0, 1, 2 are ever stored; 3 maps to buffer 0, which keeps this total and panic-free.
        let [a, b, c] = &self.bufs;
        match i & INDEX {
            1 => b.0.get(),
            2 => c.0.get(),
            _ => a.0.get(),
        }
    }
}

/// The writing side (IPC bridge thread). Not `Clone`.
pub struct Writer<'a, T: Copy> {
    slot: &'a Slot<T>,
}

/// The reading side (RT thread). Not `Clone`.
pub struct Reader<'a, T: Copy> {
    slot: &'a Slot<T>,
}

impl<T: Copy> Writer<'_, T> {
    /// Publishes `value` (copied once into the back buffer, then one atomic swap). Wait-free;
    /// never allocates. A value published before the reader took the previous one replaces it.
    pub fn publish(&mut self, value: &T) {
        self.publish_with(|b| *b = *value);
    }

    /// Publishes after letting `fill` write the back buffer in place (avoids a stack copy of large
    /// values). The buffer holds an older value on entry.
    pub fn publish_with(&mut self, fill: impl FnOnce(&mut T)) {
        let back = self.slot.back.load(Ordering::Relaxed);
        // SAFETY: `back` is owned by this writer: it was either the initial back buffer or was
        // received from `middle` by the swap below (Acquire), after which the reader no longer
        // holds it (the reader gave it up with a Release swap). `&mut self` excludes re-entry.
        fill(unsafe { &mut *self.slot.buf(back) });
        // Pairs with the reader's swap in `take`: Release publishes the buffer contents written
        // above; Acquire makes the reader's last reads of the buffer we receive happen-before our
        // next write into it.
        let old = self.slot.middle.swap(back | FRESH, Ordering::AcqRel);
        self.slot.back.store(old & INDEX, Ordering::Relaxed);
    }
}

impl<T: Copy> Reader<'_, T> {
    /// True if a value was published since the last [`take`](Reader::take). One Relaxed load: a
    /// hint only (no data is read on its strength).
    pub fn has_fresh(&self) -> bool {
        self.slot.middle.load(Ordering::Relaxed) & FRESH != 0
    }

    /// The newest published value if one arrived since the last call, else `None` (the current
    /// value stays available through [`latest`](Reader::latest)). Wait-free: at most one load and
    /// one atomic swap; the returned reference points into the reader-owned buffer (no copy).
    pub fn take(&mut self) -> Option<&T> {
        if !self.has_fresh() {
            return None;
        }
        let front = self.slot.front.load(Ordering::Relaxed);
        // Pairs with the writer's swap in `publish_with`: Acquire makes the writer's buffer
        // contents visible before we read them; Release hands our old front buffer back with
        // all our reads of it completed.
        let old = self.slot.middle.swap(front, Ordering::AcqRel);
        // Only the reader clears FRESH, so `old` is fresh here (we saw FRESH above).
        self.slot.front.store(old & INDEX, Ordering::Relaxed);
        Some(self.latest())
    }

    /// The value taken last (the initial value before the first take).
    pub fn latest(&self) -> &T {
        let front = self.slot.front.load(Ordering::Relaxed);
        // SAFETY: the front buffer is owned by this reader (initially, or received via the
        // Acquire swap in `take`); the writer never touches it until the reader swaps it back,
        // which requires `&mut self` and so cannot happen while this shared borrow lives.
        unsafe { &*self.slot.buf(front) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latest_value_semantics() {
        let mut slot = Slot::new(0u32);
        let (mut w, mut r) = slot.split();
        assert_eq!(r.take(), None);
        assert_eq!(*r.latest(), 0);
        w.publish(&1);
        w.publish(&2);
        assert!(r.has_fresh());
        assert_eq!(r.take(), Some(&2));
        assert_eq!(r.take(), None);
        assert_eq!(*r.latest(), 2);
        w.publish(&3);
        assert_eq!(r.take(), Some(&3));
    }

    #[test]
    fn resplit_keeps_state() {
        let mut slot = Slot::new(0u32);
        {
            let (mut w, _r) = slot.split();
            w.publish(&5);
        }
        let (mut w, mut r) = slot.split();
        assert_eq!(r.take(), Some(&5));
        w.publish(&6);
        assert_eq!(r.take(), Some(&6));
    }
}
