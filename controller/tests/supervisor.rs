//! Supervisor and segment admission: each bad input gives its documented reaction and code.
//!
//! Reactions (see `supervisor` and `reference` module docs): a bad segment is rejected — counted
//! in `rejections`, its code in `last_rejection`, never applied, the reference unchanged; a fault
//! latches a damped hold at the measured pose (`q̇_d = 0`), refuses new segments (code 100) and
//! shows its code in bits 16..24 of `supervisor_flags` until the next COMMANDING_WAIT.
mod common;

use common::*;
use lbrgrasp_controller::supervisor::{flags, Fault};
use lbrgrasp_controller::{Controller, ControllerConfig};
use lbrgrasp_shared::fri::SessionState;
use lbrgrasp_shared::reason::Reason;
use lbrgrasp_shared::traj::Segment;
use lbrgrasp_shared::Model;

fn active_pair() -> (SimRobot, Controller) {
    let (mut ctrl, _) = controller();
    let mut robot = SimRobot::new(Q0);
    to_active(&mut robot, &mut ctrl);
    cycle(&mut robot, &mut ctrl, None);
    (robot, ctrl)
}

fn fault_code(ctrl: &Controller) -> Option<Reason> {
    ctrl.state().fault_reason()
}

fn offer(robot: &mut SimRobot, ctrl: &mut Controller, seg: &Segment) -> Option<Reason> {
    let before = ctrl.state().rejections;
    cycle(robot, ctrl, Some(seg));
    assert_eq!(ctrl.state().rejections, before + 1, "rejected");
    assert_eq!(ctrl.state().pending_segment_id, 0, "not pending");
    ctrl.state().last_rejection_reason()
}

fn good(ctrl: &Controller, id: u64) -> Segment {
    rest_to_rest(
        id,
        ctrl.now().as_nanos() + 20 * PERIOD_NS,
        Q0,
        30.0,
        100_000_000,
    )
}

#[test]
fn nan_segment_is_rejected_with_code_4() {
    let (mut robot, mut ctrl) = active_pair();
    let mut s = good(&ctrl, 1);
    s.samples[3].q[2] = f64::NAN;
    assert_eq!(
        offer(&mut robot, &mut ctrl, &s),
        Some(Reason::SegmentNonFinite)
    );
    assert_eq!(ctrl.fault(), None, "a bad segment is not a fault");
}

#[test]
fn segment_outside_limits_is_rejected_with_code_5_or_6() {
    let (mut robot, mut ctrl) = active_pair();
    let mut s = good(&ctrl, 1);
    for x in s.samples.iter_mut() {
        x.q[1] = 2.5; // beyond ±120°
    }
    assert_eq!(
        offer(&mut robot, &mut ctrl, &s),
        Some(Reason::SegmentPositionLimit)
    );
    let s = rest_to_rest(
        2,
        ctrl.now().as_nanos() + 20 * PERIOD_NS,
        Q0,
        400.0,
        100_000_000,
    );
    let code = offer(&mut robot, &mut ctrl, &s);
    assert!(
        code == Some(Reason::SegmentVelocityLimit)
            || code == Some(Reason::SegmentAccelerationLimit),
        "velocity/acceleration limit, got {code:?}"
    );
}

#[test]
fn late_segment_is_rejected_with_code_11() {
    let (mut robot, mut ctrl) = active_pair();
    let s = rest_to_rest(1, ctrl.now().as_nanos() - PERIOD_NS, Q0, 30.0, 100_000_000);
    assert_eq!(offer(&mut robot, &mut ctrl, &s), Some(Reason::SegmentLate));
}

#[test]
fn disagreeing_and_out_of_order_segments_are_rejected() {
    let (mut robot, mut ctrl) = active_pair();
    let mut q = Q0;
    q[4] += 1e-3;
    let s = rest_to_rest(
        1,
        ctrl.now().as_nanos() + 20 * PERIOD_NS,
        q,
        30.0,
        100_000_000,
    );
    assert_eq!(
        offer(&mut robot, &mut ctrl, &s),
        Some(Reason::SegmentDiscontinuous),
        "discontinuous at the splice"
    );
    let s = good(&ctrl, 5);
    cycle(&mut robot, &mut ctrl, Some(&s));
    assert_eq!(ctrl.state().pending_segment_id, 5);
    let s = good(&ctrl, 5);
    assert_eq!(
        offer_keeping_pending(&mut robot, &mut ctrl, &s),
        Some(Reason::SegmentOutOfOrder)
    );
}

fn offer_keeping_pending(
    robot: &mut SimRobot,
    ctrl: &mut Controller,
    seg: &Segment,
) -> Option<Reason> {
    let before = ctrl.state().rejections;
    cycle(robot, ctrl, Some(seg));
    assert_eq!(ctrl.state().rejections, before + 1);
    ctrl.state().last_rejection_reason()
}

#[test]
fn session_drop_latches_fault_107_and_rearms_on_wait() {
    let (mut robot, mut ctrl) = active_pair();
    robot.state = SessionState::MonitoringReady;
    let c = cycle(&mut robot, &mut ctrl, None).unwrap();
    assert_eq!(c.joint_position, None, "monitoring again: header only");
    assert_eq!(ctrl.fault(), Some(Fault::SessionLeft));
    assert_eq!(fault_code(&ctrl), Some(Reason::SessionLeft));
    assert_ne!(ctrl.state().supervisor_flags & flags::SESSION_LEFT, 0);
    // Segments are refused while faulted.
    let s = good(&ctrl, 1);
    assert_eq!(offer(&mut robot, &mut ctrl, &s), Some(Reason::NotAccepting));
    // A new overlay re-arms.
    robot.state = SessionState::CommandingWait;
    cycle(&mut robot, &mut ctrl, None);
    assert_eq!(ctrl.fault(), None);
    assert_eq!(ctrl.state().supervisor_flags, 0);
}

#[test]
fn stale_input_latches_fault_106_and_holds() {
    let (mut robot, mut ctrl) = active_pair();
    ctrl.on_receive_timeout();
    assert_eq!(ctrl.fault(), Some(Fault::StaleInput));
    assert_eq!(fault_code(&ctrl), Some(Reason::StaleInput));
    let c = cycle(&mut robot, &mut ctrl, None).unwrap();
    assert!(c.joint_torque.is_some(), "still answers with a damped hold");
    assert_eq!(ctrl.reference().qd, [0.0; 7]);
}

#[test]
fn torque_limit_hit_clips_latches_101_and_holds() {
    let model = Model::iiwa14();
    let mut cfg = ControllerConfig::iiwa14(&model);
    cfg.supervisor.torque_limit = [0.5; 7];
    cfg.supervisor.torque_rate_limit = [1e6; 7];
    let mut ctrl = Controller::new(&cfg, &model);
    let mut robot = SimRobot::new(Q0);
    to_active(&mut robot, &mut ctrl);
    cycle(&mut robot, &mut ctrl, None);
    let s = good(&ctrl, 1);
    cycle(&mut robot, &mut ctrl, Some(&s));
    let mut max_tau: f64 = 0.0;
    for _ in 0..400 {
        let c = cycle(&mut robot, &mut ctrl, None).unwrap();
        for t in c.joint_torque.unwrap() {
            max_tau = max_tau.max(t.abs());
        }
        if ctrl.fault().is_some() {
            break;
        }
    }
    assert!(matches!(ctrl.fault(), Some(Fault::TorqueLimit { .. })));
    assert_eq!(fault_code(&ctrl), Some(Reason::TorqueLimit));
    assert!(
        max_tau <= 0.5 + 1e-12,
        "torque clipped to the limit ({max_tau})"
    );
    assert_eq!(ctrl.state().active_segment_id, 0, "segment dropped: hold");
    for _ in 0..50 {
        cycle(&mut robot, &mut ctrl, None);
    }
    assert_eq!(ctrl.reference().qd, [0.0; 7]);
}

#[test]
fn tracking_error_latches_104() {
    let (mut robot, mut ctrl) = active_pair();
    robot.q[3] += 0.2; // the arm is pushed away
    cycle(&mut robot, &mut ctrl, None);
    assert!(matches!(
        ctrl.fault(),
        Some(Fault::TrackingError { joint: 3 }) | Some(Fault::VelocityLimit { .. })
    ));
}

#[test]
fn contact_latches_108_after_the_debounce_and_holds() {
    let (mut robot, mut ctrl) = active_pair();
    let s = good(&ctrl, 1);
    cycle(&mut robot, &mut ctrl, Some(&s));
    // 35 N·m on A2 (limit 30, debounce 5 ms at 1 ms per cycle): four cycles are not enough.
    robot.external = Some([0.0, -35.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    for _ in 0..4 {
        cycle(&mut robot, &mut ctrl, None);
        assert_eq!(ctrl.fault(), None, "debounced");
    }
    cycle(&mut robot, &mut ctrl, None);
    assert_eq!(ctrl.fault(), Some(Fault::ExternalTorque { joint: 1 }));
    assert_eq!(fault_code(&ctrl), Some(Reason::ExternalTorque));
    assert_ne!(ctrl.state().supervisor_flags & flags::EXTERNAL_TORQUE, 0);
    assert_ne!(ctrl.state().supervisor_flags & flags::FAULTED, 0);
    assert_eq!(ctrl.state().active_segment_id, 0, "segment dropped: hold");
    let c = cycle(&mut robot, &mut ctrl, None).unwrap();
    assert!(c.joint_torque.is_some(), "still answers with a damped hold");
    assert_eq!(ctrl.reference().qd, [0.0; 7]);
    let s = good(&ctrl, 2);
    assert_eq!(
        offer(&mut robot, &mut ctrl, &s),
        Some(Reason::NotAccepting),
        "no new segment after a contact"
    );
    assert_eq!(ctrl.max_external_torque()[1], 35.0);
    // The next COMMANDING_WAIT re-arms it.
    robot.external = None;
    to_active(&mut robot, &mut ctrl);
    cycle(&mut robot, &mut ctrl, None);
    assert_eq!(ctrl.fault(), None);
}

#[test]
fn spikes_shorter_than_the_debounce_and_loads_under_the_limit_do_not_trip() {
    let (mut robot, mut ctrl) = active_pair();
    // Four cycles over, one under, for 0.5 s: the count starts again after every dip.
    for k in 0..500 {
        let t = if k % 5 == 4 { 5.0 } else { 50.0 };
        robot.external = Some([0.0, 0.0, 0.0, t, 0.0, 0.0, 0.0]);
        cycle(&mut robot, &mut ctrl, None);
    }
    assert_eq!(ctrl.fault(), None);
    // A carried load's weight just under every limit, for 0.5 s.
    robot.external = Some([29.9, -29.9, 19.9, -19.9, 9.9, -9.9, 9.9]);
    for _ in 0..500 {
        cycle(&mut robot, &mut ctrl, None);
    }
    assert_eq!(ctrl.fault(), None);
    assert_eq!(
        *ctrl.max_external_torque(),
        [29.9, 29.9, 19.9, 50.0, 9.9, 9.9, 9.9]
    );
    // A robot that sends no estimate is not checked (nothing to check).
    robot.external = None;
    for _ in 0..20 {
        cycle(&mut robot, &mut ctrl, None);
    }
    assert_eq!(ctrl.fault(), None);
}

#[test]
fn a_wrist_contact_trips_its_own_joint_and_the_debounce_is_configurable() {
    let model = Model::iiwa14();
    let mut cfg = ControllerConfig::iiwa14(&model);
    cfg.supervisor.external_torque_debounce_s = 0.0;
    cfg.validate().unwrap();
    let mut ctrl = Controller::new(&cfg, &model);
    let mut robot = SimRobot::new(Q0);
    to_active(&mut robot, &mut ctrl);
    cycle(&mut robot, &mut ctrl, None);
    robot.external = Some([0.0, 0.0, 0.0, 0.0, 0.0, 10.5, 0.0]);
    cycle(&mut robot, &mut ctrl, None);
    assert_eq!(ctrl.fault(), Some(Fault::ExternalTorque { joint: 5 }));
    cfg.supervisor.external_torque_debounce_s = 2.0;
    assert_eq!(
        cfg.validate().map_err(|e| e.field),
        Err("supervisor.external_torque_debounce_ms")
    );
    cfg.supervisor.external_torque_debounce_s = 0.005;
    cfg.supervisor.external_torque_limit[6] = 0.0;
    assert_eq!(
        cfg.validate().map_err(|e| e.field),
        Err("supervisor.external_torque_limit")
    );
}

#[test]
fn stop_request_brings_the_arm_to_rest() {
    let (mut robot, mut ctrl) = active_pair();
    let s = good(&ctrl, 1);
    cycle(&mut robot, &mut ctrl, Some(&s));
    for _ in 0..100 {
        cycle(&mut robot, &mut ctrl, None);
    }
    assert!(!ctrl.is_at_rest(), "moving mid-segment");
    ctrl.request_stop();
    let mut cycles = 0;
    while !ctrl.is_at_rest() && cycles < 2000 {
        cycle(&mut robot, &mut ctrl, None);
        cycles += 1;
    }
    assert!(ctrl.is_at_rest(), "at rest after {cycles} cycles");
    assert_eq!(ctrl.fault(), None);
    assert_ne!(ctrl.state().supervisor_flags & flags::STOPPING, 0);
}

#[test]
fn segments_outside_commanding_active_are_refused_with_100() {
    let (mut ctrl, _) = controller();
    let mut robot = SimRobot::new(Q0);
    robot.state = SessionState::CommandingWait;
    cycle(&mut robot, &mut ctrl, None);
    let s = good(&ctrl, 1);
    assert_eq!(offer(&mut robot, &mut ctrl, &s), Some(Reason::NotAccepting));
}
