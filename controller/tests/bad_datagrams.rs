//! Datagrams that decode but carry NaN/Inf are dropped and counted before
//! they reach the cycle — no reply, no fault, no change of the reference — and control goes on
//! with the next good message.
mod common;

use common::*;
use lbrgrasp_controller::CycleError;
use lbrgrasp_shared::fri::{encode_monitoring, SessionState, MAX_DATAGRAM_LEN};
use lbrgrasp_shared::reason::Reason;

#[test]
fn non_finite_monitoring_is_dropped_counted_and_control_continues() {
    let (mut ctrl, _) = controller();
    let mut robot = SimRobot::new(Q0);
    to_active(&mut robot, &mut ctrl);
    for _ in 0..20 {
        cycle(&mut robot, &mut ctrl, None);
    }
    assert_eq!(ctrl.fault(), None);
    let q_d_before = ctrl.reference().q;
    let t_before = ctrl.now();

    let mut rx = [0u8; MAX_DATAGRAM_LEN];
    let mut tx = [0u8; MAX_DATAGRAM_LEN];
    let mut bad = 0;
    for (field, value) in [
        ("measured", f64::NAN),
        ("measured", f64::INFINITY),
        ("ipo", f64::NAN),
        ("torque", -f64::INFINITY),
        ("tracking", f64::NAN),
    ] {
        let mut m = robot.monitoring();
        match field {
            "measured" => m.measured_position = Some([value; 7]),
            "ipo" => {
                let mut ipo = robot.ipo;
                ipo[3] = value;
                m.ipo_position = Some(ipo);
            }
            "torque" => m.measured_torque = Some([value; 7]),
            _ => m.tracking_performance = Some(value),
        }
        // Later time stamp, so a datagram that got through would also move the clock.
        m.timestamp = m.timestamp.map(|mut t| {
            t.sec += 1;
            t
        });
        let n = encode_monitoring(&m, &mut rx).expect("NaN encodes: the codec does not judge");
        let r = ctrl.on_datagram(&rx[..n], None, &mut tx);
        assert_eq!(r, Err(CycleError::NonFinite), "{field} = {value}");
        assert_eq!(
            r.err().map(|e| e.code()),
            Some(Reason::NonFiniteDatagram.code())
        );
        bad += 1;
        assert_eq!(ctrl.non_finite_inputs(), bad);
        assert_eq!(
            ctrl.fault(),
            None,
            "no StaleInput/NonFinite fault for a dropped datagram"
        );
        assert_eq!(ctrl.now(), t_before, "the clock did not see it");
    }
    assert_eq!(ctrl.decode_errors(), 0, "counted apart from decode errors");
    assert_eq!(ctrl.reference().q, q_d_before);

    // The next good message is answered normally and tracking goes on.
    robot.state = SessionState::CommandingActive;
    for _ in 0..50 {
        let c = cycle(&mut robot, &mut ctrl, None).expect("answered");
        assert!(c.joint_torque.is_some());
    }
    assert_eq!(ctrl.fault(), None);
    assert_eq!(ctrl.non_finite_inputs(), 5);
}

#[test]
fn finite_messages_are_not_counted() {
    let (mut ctrl, _) = controller();
    let mut robot = SimRobot::new(Q0);
    to_active(&mut robot, &mut ctrl);
    for _ in 0..100 {
        cycle(&mut robot, &mut ctrl, None);
    }
    assert_eq!(ctrl.non_finite_inputs(), 0);
}

/// The joint position sent never steps faster than the velocity limits, even when a stop
/// re-anchors the hold at a measured pose away from the reference (the robot would end
/// commanding on such a jump); it reaches the hold within a few cycles.
#[test]
fn commanded_position_is_slew_limited_when_the_hold_jumps() {
    let (mut ctrl, cfg) = controller();
    let mut robot = SimRobot::new(Q0);
    to_active(&mut robot, &mut ctrl);
    let mut last = cycle(&mut robot, &mut ctrl, None)
        .and_then(|c| c.joint_position)
        .expect("position");
    // The measured pose is 0.02 rad away from the reference on A1, then a stop holds at the
    // measured pose.
    robot.q[0] += 0.02;
    ctrl.request_stop();
    let v = cfg.supervisor.velocity_limit;
    let mut reached = None;
    for k in 0..100 {
        let c = cycle(&mut robot, &mut ctrl, None).expect("answered");
        let p = c.joint_position.expect("position");
        for j in 0..7 {
            let step = (p[j] - last[j]).abs();
            assert!(
                step <= v[j] * 1e-3 * (1.0 + 1e-12),
                "cycle {k} joint {j}: step {step} rad > {} rad",
                v[j] * 1e-3
            );
        }
        if reached.is_none() && (p[0] - ctrl.reference().q[0]).abs() < 1e-12 {
            reached = Some(k);
        }
        last = p;
    }
    let k = reached.expect("the sent position reaches the hold");
    // 0.02 rad at 85 °/s = 1.48 rad/s: 14 cycles.
    assert!((10..=20).contains(&k), "reached after {k} cycles");
    // The measured step also trips the velocity check (a fault hold, which re-anchors at the
    // measured pose the same way): the slew limit holds for both.
}

/// Link reordering and duplication (link jitter): a monitoring message older
/// than the last one handled, or the same one again, is dropped and counted — handling it would
/// step the measured pose back in time (a velocity spike) — while a robot that restarts its
/// counter is followed.
#[test]
fn reordered_and_duplicated_monitoring_is_dropped() {
    let (mut ctrl, _) = controller();
    let mut robot = SimRobot::new(Q0);
    to_active(&mut robot, &mut ctrl);
    for _ in 0..20 {
        cycle(&mut robot, &mut ctrl, None);
    }
    let mut rx = [0u8; MAX_DATAGRAM_LEN];
    let mut tx = [0u8; MAX_DATAGRAM_LEN];
    // Message k is held back, k+1 arrives first, then k.
    let n_k = robot.datagram(&mut rx);
    let old = rx;
    robot.step(None);
    let c = cycle(&mut robot, &mut ctrl, None).expect("k+1 answered");
    let qd_before = ctrl.state().qd;
    assert_eq!(
        ctrl.on_datagram(&old[..n_k], None, &mut tx),
        Err(CycleError::OutOfOrder)
    );
    assert_eq!(
        CycleError::OutOfOrder.code(),
        Reason::OutOfOrderDatagram.code()
    );
    assert_eq!(
        ctrl.state().qd,
        qd_before,
        "the old message did not reach the estimate"
    );
    // A duplicate of the last handled message.
    robot.seq = robot.seq.wrapping_sub(1);
    let n = robot.datagram(&mut rx);
    assert_eq!(
        ctrl.on_datagram(&rx[..n], None, &mut tx),
        Err(CycleError::OutOfOrder)
    );
    robot.seq = robot.seq.wrapping_add(1);
    assert_eq!(ctrl.out_of_order_inputs(), 2);
    assert!(c.joint_torque.is_some());
    // Control goes on; a counter restart (far back) is accepted.
    for _ in 0..10 {
        cycle(&mut robot, &mut ctrl, None).expect("answered");
    }
    robot.seq = robot.seq.wrapping_add(5000);
    cycle(&mut robot, &mut ctrl, None).expect("a jump forward is accepted");
    robot.seq = 0;
    for _ in 0..10 {
        cycle(&mut robot, &mut ctrl, None).expect("answered after a counter restart");
    }
    assert_eq!(ctrl.out_of_order_inputs(), 2);
    assert_eq!(ctrl.fault(), None);
}
