//! Nothing from outside can make the cycle panic: arbitrary datagrams, arbitrary (garbage)
//! segments and arbitrary monitoring contents give typed errors, rejections or faults.
mod common;

use common::*;
use lbrgrasp_shared::fri::{
    ClientCommandMode, ConnectionQuality, Monitoring, SessionState, Timestamp, MAX_DATAGRAM_LEN,
};
use lbrgrasp_shared::reason::Reason;
use lbrgrasp_shared::traj::{Sample, Segment, SEGMENT_CAPACITY};
use proptest::prelude::*;

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        -4.0f64..4.0,
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(-f64::INFINITY),
        Just(1e300),
    ]
}

fn any_sample() -> impl Strategy<Value = Sample> {
    (
        prop::array::uniform7(any_f64()),
        prop::array::uniform7(any_f64()),
        prop::array::uniform7(any_f64()),
        prop::array::uniform7(any_f64()),
    )
        .prop_map(|(q, qd, qdd, jerk)| Sample { q, qd, qdd, jerk })
}

fn any_segment() -> impl Strategy<Value = Segment> {
    (
        any::<u64>(),
        any::<u64>(),
        any::<u64>(),
        any::<u32>(),
        any::<u32>(),
        prop::collection::vec(any_sample(), 0..=SEGMENT_CAPACITY),
    )
        .prop_map(|(id, t0_ns, h_ns, n, reserved, v)| {
            let mut s = Segment {
                id,
                t0_ns,
                h_ns,
                n,
                reserved,
                ..Segment::default()
            };
            for (d, x) in s.samples.iter_mut().zip(v) {
                *d = x;
            }
            s
        })
}

fn any_state() -> impl Strategy<Value = SessionState> {
    prop::sample::select(SessionState::ALL.to_vec())
}

/// Fewer cases in unoptimised builds (`make test`) so the suite stays quick; release runs more.
const CASES: u32 = if cfg!(debug_assertions) { 64 } else { 300 };

proptest! {
    #![proptest_config(ProptestConfig::with_cases(CASES))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..1600)) {
        let (mut ctrl, _) = controller();
        let mut tx = [0u8; MAX_DATAGRAM_LEN];
        let _ = ctrl.on_datagram(&bytes, None, &mut tx);
    }

    #[test]
    fn arbitrary_monitoring_and_segments_never_panic(
        steps in prop::collection::vec(
            (any_state(), prop::array::uniform7(any_f64()), prop::option::of(prop::array::uniform7(any_f64())),
             any::<u32>(), any::<u32>(), 0u32..4, prop::option::of(any_segment()), any::<bool>()),
            1..40),
    ) {
        let (mut ctrl, _) = controller();
        let mut tx = [0u8; MAX_DATAGRAM_LEN];
        for (k, (state, q, ipo, sec, nsec, mult, seg, torque)) in steps.into_iter().enumerate() {
            let m = Monitoring {
                sequence_counter: k as u32,
                session_state: state,
                quality: ConnectionQuality::Good,
                receive_multiplier: mult,
                send_period_ms: mult,
                measured_position: Some(q),
                ipo_position: ipo,
                timestamp: Some(Timestamp { sec, nanosec: nsec }),
                client_command_mode: Some(if torque { ClientCommandMode::Torque } else { ClientCommandMode::Position }),
                ..Monitoring::default()
            };
            let r = ctrl.on_monitoring(&m, seg.as_ref(), &mut tx);
            prop_assert!(r.is_ok(), "{r:?}");
            // Whatever came in, a torque command is finite and within the limits.
            for (t, lim) in ctrl.state().tau.iter().zip(ctrl.config().supervisor.torque_limit) {
                prop_assert!(t.is_finite() && t.abs() <= lim);
            }
        }
        ctrl.on_receive_timeout();
        ctrl.request_stop();
        let _ = ctrl.is_at_rest();
    }

}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(CASES / 8))]

    /// Valid segments offered in random order/timing are either accepted or rejected with a code
    /// in the documented set.
    #[test]
    fn rejection_codes_are_documented(ids in prop::collection::vec(1u64..6, 1..6), lead in prop::collection::vec(-5i64..40, 1..6)) {
        let (mut ctrl, _) = controller();
        let mut robot = SimRobot::new(Q0);
        to_active(&mut robot, &mut ctrl);
        cycle(&mut robot, &mut ctrl, None);
        for (id, l) in ids.iter().zip(lead.iter()) {
            let t0 = (ctrl.now().as_nanos() as i64 + l * PERIOD_NS as i64) as u64;
            let s = rest_to_rest(*id, t0, Q0, 30.0, 100_000_000);
            cycle(&mut robot, &mut ctrl, Some(&s));
            let code = ctrl.state().last_rejection_reason();
            let documented = [
                None,
                Some(Reason::SegmentOutOfOrder),
                Some(Reason::SegmentLate),
                Some(Reason::SegmentDiscontinuous),
                Some(Reason::QueueFull),
            ];
            prop_assert!(documented.contains(&code), "code {code:?}");
        }
    }
}
