//! Concurrency stress test of the triple-buffer slot: the payload carries its own invariant
//! (`[k, 2k, 3k, …]`), so a torn or mixed read cannot pass, and `k` must never go backwards.
use lbrgrasp_shared::slot::Slot;
use std::sync::atomic::{AtomicBool, Ordering};

/// Big enough (8 KB, like a segment) that a torn copy would be visible.
const WORDS: usize = 1024;

#[derive(Clone, Copy)]
struct Payload([u64; WORDS]);

fn make(k: u64) -> Payload {
    let mut p = Payload([0; WORDS]);
    for (i, w) in p.0.iter_mut().enumerate() {
        *w = k.wrapping_mul(i as u64 + 1);
    }
    p
}

fn check(p: &Payload) -> u64 {
    let k = p.0[0];
    for (i, w) in p.0.iter().enumerate() {
        assert_eq!(
            *w,
            k.wrapping_mul(i as u64 + 1),
            "torn read at word {i} (k = {k})"
        );
    }
    k
}

#[test]
fn concurrent_writer_and_reader_never_tear() {
    const N: u64 = 200_000;
    let slot = Box::leak(Box::new(Slot::new(make(0))));
    let (mut w, mut r) = slot.split();
    let done = &AtomicBool::new(false);
    let (taken, last) = std::thread::scope(|s| {
        s.spawn(move || {
            for k in 1..=N {
                w.publish_with(|b| {
                    for (i, x) in b.0.iter_mut().enumerate() {
                        *x = k.wrapping_mul(i as u64 + 1);
                    }
                });
            }
            done.store(true, Ordering::Release);
        });
        let reader = s.spawn(move || {
            let mut last = 0;
            let mut taken = 0u64;
            loop {
                let finished = done.load(Ordering::Acquire);
                if let Some(p) = r.take() {
                    let k = check(p);
                    assert!(k > last, "went backwards: {k} after {last}");
                    last = k;
                    taken += 1;
                }
                check(r.latest());
                if finished && !r.has_fresh() {
                    break;
                }
            }
            (taken, last)
        });
        reader.join().unwrap()
    });
    assert_eq!(last, N, "the final value is always delivered");
    assert!(taken > 1, "reader saw more than one value ({taken})");
    println!("reader took {taken} of {N} published values");
}
