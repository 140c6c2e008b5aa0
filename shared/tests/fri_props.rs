//! Property tests: decode(encode(x)) == x for every monitoring and command message the
//! project-facing structs can hold, raw and in the 2.7 frame; and decoders never panic on
//! arbitrary bytes (the fuzz target in `fuzz/` does the same with coverage guidance).

use lbrgrasp_shared::fri::{
    self, frame27, ClientCommandMode, Command, ConnectionQuality, ControlMode, DriveState,
    Monitoring, OperationMode, OverlayType, SafetyState, SessionState, Timestamp,
};
use proptest::prelude::*;

fn pick<T: Copy + core::fmt::Debug + 'static>(all: &'static [T]) -> impl Strategy<Value = T> {
    prop::sample::select(all)
}

fn joints() -> impl Strategy<Value = [f64; 7]> {
    // Any finite or non-finite double except NaN (NaN != NaN would fail equality, not the codec).
    prop::array::uniform7(prop::num::f64::ANY.prop_filter("not NaN", |x| !x.is_nan()))
}

fn monitoring() -> impl Strategy<Value = Monitoring> {
    let header = (
        any::<u32>(),
        any::<u32>(),
        pick(SessionState::ALL),
        pick(ConnectionQuality::ALL),
        any::<u32>(),
        any::<u32>(),
    );
    let robot = (
        prop::option::of(Just(7i32)),
        prop::option::of(pick(SafetyState::ALL)),
        prop::option::of(prop::array::uniform7(pick(DriveState::ALL))),
        prop::option::of(pick(OperationMode::ALL)),
        prop::option::of(pick(ControlMode::ALL)),
    );
    let monitor = (
        prop::option::of(joints()),
        prop::option::of(joints()),
        prop::option::of(joints()),
        prop::option::of(joints()),
        prop::option::of(joints()),
        prop::option::of(
            (any::<u32>(), any::<u32>()).prop_map(|(sec, nanosec)| Timestamp { sec, nanosec }),
        ),
    );
    let ipo = (
        prop::option::of(joints()),
        prop::option::of(pick(ClientCommandMode::ALL)),
        prop::option::of(pick(OverlayType::ALL)),
        prop::option::of(prop::num::f64::ANY.prop_filter("not NaN", |x| !x.is_nan())),
    );
    (header, robot, monitor, ipo).prop_map(|(h, r, md, ipo)| Monitoring {
        sequence_counter: h.0,
        reflected_sequence_counter: h.1,
        session_state: h.2,
        quality: h.3,
        send_period_ms: h.4,
        receive_multiplier: h.5,
        number_of_joints: r.0,
        safety_state: r.1,
        drive_state: r.2,
        operation_mode: r.3,
        control_mode: r.4,
        measured_position: md.0,
        measured_torque: md.1,
        commanded_position: md.2,
        commanded_torque: md.3,
        external_torque: md.4,
        timestamp: md.5,
        ipo_position: ipo.0,
        client_command_mode: ipo.1,
        overlay_type: ipo.2,
        tracking_performance: ipo.3,
    })
}

fn command() -> impl Strategy<Value = Command> {
    (
        any::<u32>(),
        any::<u32>(),
        prop::option::of(joints()),
        prop::option::of(joints()),
        prop::option::of(prop::array::uniform6(
            prop::num::f64::ANY.prop_filter("not NaN", |x| !x.is_nan()),
        )),
    )
        .prop_map(|(s, r, p, t, w)| Command {
            sequence_counter: s,
            reflected_sequence_counter: r,
            joint_position: p,
            joint_torque: t,
            wrench: w,
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn monitoring_round_trips(m in monitoring()) {
        let mut buf = [0xAAu8; fri::MAX_DATAGRAM_LEN];
        let n = fri::encode_monitoring(&m, &mut buf).unwrap();
        prop_assert!(buf[n..].iter().all(|&b| b == 0xAA));
        prop_assert_eq!(fri::decode_monitoring(&buf[..n]), Ok(m));
        let n = frame27::encode_monitoring(&m, &mut buf).unwrap();
        prop_assert_eq!(frame27::decode_monitoring(&buf[..n]), Ok(m));
    }

    #[test]
    fn command_round_trips(c in command()) {
        let mut buf = [0xAAu8; fri::MAX_DATAGRAM_LEN];
        let n = fri::encode_command(&c, &mut buf).unwrap();
        prop_assert!(buf[n..].iter().all(|&b| b == 0xAA));
        prop_assert_eq!(fri::decode_command(&buf[..n]), Ok(c));
        let n = frame27::encode_command(&c, &mut buf).unwrap();
        prop_assert_eq!(frame27::decode_command(&buf[..n]), Ok(c));
    }

    #[test]
    fn decoders_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..1600)) {
        let _ = fri::decode_monitoring(&bytes);
        let _ = fri::decode_command(&bytes);
        let _ = frame27::decode_monitoring(&bytes);
        let _ = frame27::decode_command(&bytes);
    }

    #[test]
    fn mutated_valid_messages_never_panic(m in monitoring(), idx in any::<prop::sample::Index>(), byte in any::<u8>(), cut in any::<prop::sample::Index>()) {
        let mut buf = [0u8; fri::MAX_DATAGRAM_LEN];
        let n = fri::encode_monitoring(&m, &mut buf).unwrap();
        let mut v = buf[..n].to_vec();
        let i = idx.index(v.len());
        v[i] = byte;
        v.truncate(cut.index(v.len() + 1));
        let _ = fri::decode_monitoring(&v);
        let _ = fri::decode_command(&v);
    }
}
