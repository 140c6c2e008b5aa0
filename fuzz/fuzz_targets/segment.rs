//! Fuzz target for `controller/segment` (shared::traj, DESIGN.md "Time, segments and the atomic
//! swap"): the checks the controller runs on every segment a peer publishes —
//! `Segment::validate`, `check_timing`, `check_splice` — and the controller's own receiver, the
//! reference manager (`ReferenceManager::offer` then `reference`), over a sequence of up to four
//! segments.
//!
//! Each segment of the input is either raw bytes copied into the `#[repr(C)]` `SegmentMsg` (any
//! bit pattern a peer could write) or built field by field from the input with
//! `Segment::integrate` (so it satisfies the FOH model and reaches the limit, rest and splice
//! checks), then optionally one field is overwritten from the input.
//!
//! Checks: nothing panics; a segment that validates evaluates to finite values everywhere and to
//! its samples exactly at the sample times (traj.rs guarantee); the controller's reference stays
//! finite whatever it was offered.
#![no_main]

use core::mem::size_of;

use lbrgrasp_controller::reference::ReferenceManager;
use lbrgrasp_controller::time::RobotTime;
use lbrgrasp_fuzz::{from_bytes, Reader};
use lbrgrasp_shared::msg::SegmentMsg;
use lbrgrasp_shared::traj::{Reference, Sample, Segment, SegmentLimits, SpliceTolerance};
use lbrgrasp_shared::DOF;
use libfuzzer_sys::fuzz_target;

fn finite(r: &Reference) -> bool {
    r.q.iter()
        .chain(r.qd.iter())
        .chain(r.qdd.iter())
        .chain(r.jerk.iter())
        .all(|v| v.is_finite())
}

fn joints(r: &mut Reader<'_>) -> [f64; DOF] {
    let mut a = [0.0; DOF];
    for v in &mut a {
        *v = r.f64_scaled();
    }
    a
}

/// One segment from the input (see the module documentation).
fn segment(r: &mut Reader<'_>, t_ns: u64) -> Segment {
    let mode = r.u8();
    let mut seg = if mode & 1 == 0 {
        from_bytes::<SegmentMsg>(r.take(size_of::<SegmentMsg>())).segment
    } else {
        let id = u64::from(r.u8());
        // t0 near the controller's time (± 0.25 s), h from 1 µs to ~65 ms.
        let t0 = t_ns
            .saturating_add(u64::from(r.u32() % 500_000_000))
            .saturating_sub(250_000_000);
        let h_ns = 1_000 * (u64::from(r.u16_le()) + 1);
        let n = 2 + usize::from(r.u8()) % 31;
        let x0 = Sample {
            q: joints(r),
            qd: joints(r),
            qdd: joints(r),
            jerk: [0.0; DOF],
        };
        let mut jerks = [[0.0; DOF]; 32];
        for j in jerks.iter_mut().take(n) {
            *j = joints(r);
        }
        match Segment::integrate(id, t0, h_ns, &x0, jerks.get(..n).unwrap_or(&[])) {
            Ok(s) => s,
            Err(_) => Segment::hold(id, t0, x0.q),
        }
    };
    // Optional corruption of one header field.
    match r.u8() % 8 {
        1 => seg.id = r.u64(),
        2 => seg.n = r.u32(),
        3 => seg.h_ns = r.u64(),
        4 => seg.t0_ns = r.u64(),
        5 => seg.reserved = r.u32(),
        _ => {}
    }
    seg
}

fn check_eval(seg: &Segment) {
    let used = seg.used();
    for (k, s) in used.iter().enumerate() {
        let t = seg.t0_ns + seg.h_ns * k as u64;
        let e = seg.eval(t);
        if k + 1 < used.len() {
            assert_eq!(e.q, s.q, "eval at sample {k} is not the sample");
            assert_eq!(e.qd, s.qd, "eval at sample {k} is not the sample");
        }
        assert!(finite(&e), "non-finite reference at sample {k}: {e:?}");
        let mid = seg.eval(t.saturating_add(seg.h_ns / 3));
        assert!(
            finite(&mid),
            "validated segment evaluates non-finite a third into interval {k}: {mid:?}\n\
             h_ns = {}, samples {k}..: {:?}",
            seg.h_ns,
            used.get(k..(k + 2).min(used.len()))
        );
    }
    assert!(finite(&seg.eval(0)));
    assert!(finite(&seg.eval(u64::MAX)));
}

fuzz_target!(|data: &[u8]| {
    let mut r = Reader::new(data);
    let limits = SegmentLimits::iiwa14();
    let splice = SpliceTolerance::default();
    let mut t = RobotTime::from_nanos(r.u64() % (1 << 50));
    let mut mgr = ReferenceManager::new(limits, splice);
    let q_hold = {
        let q = joints(&mut r);
        q.map(|v| {
            if v.is_finite() {
                v.clamp(-2.0, 2.0)
            } else {
                0.0
            }
        })
    };
    mgr.hold_at(t, &q_hold);
    for _ in 0..4 {
        if r.is_empty() {
            break;
        }
        let seg = segment(&mut r, t.as_nanos());
        if seg.validate(&limits).is_ok() {
            check_eval(&seg);
        }
        let _ = seg.check_timing(r.u64() % 16, t.as_nanos());
        let hold = Segment::hold(0, t.as_nanos(), q_hold);
        let _ = seg.check_splice(&hold.eval(seg.t0_ns), &splice);
        let accepting = r.u8() & 1 == 0;
        let _ = mgr.offer(&seg, t, accepting);
        // Time moves on by 0..255 ms; the reference must stay finite at every step.
        let dt = u64::from(r.u8()) * 1_000_000;
        for k in 0..4u64 {
            let now = RobotTime::from_nanos(t.as_nanos() + dt * k / 4);
            let reference = mgr.reference(now);
            assert!(finite(&reference), "controller reference not finite");
        }
        t = RobotTime::from_nanos(t.as_nanos() + dt);
    }
});
