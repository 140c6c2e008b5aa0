//! The cycle against an in-process robot: FRI client rules, hold, tracking, segment swap.
mod common;

use common::*;
use lbrgrasp_controller::supervisor::flags;
use lbrgrasp_shared::fri::{ClientCommandMode, SessionState, MAX_DATAGRAM_LEN};
use lbrgrasp_shared::reason::Reason;

#[test]
fn client_rules_per_session_state() {
    let (mut ctrl, _) = controller();
    let mut robot = SimRobot::new(Q0);
    let mut rx = [0u8; MAX_DATAGRAM_LEN];
    let mut tx = [0u8; MAX_DATAGRAM_LEN];

    robot.state = SessionState::Idle;
    let n = robot.datagram(&mut rx);
    assert_eq!(
        ctrl.on_datagram(&rx[..n], None, &mut tx).unwrap(),
        None,
        "IDLE: no reply"
    );
    robot.step(None);

    robot.state = SessionState::MonitoringWait;
    let c = cycle(&mut robot, &mut ctrl, None).expect("MONITORING: a reply");
    assert_eq!(c.joint_position, None, "header only");
    assert_eq!(c.joint_torque, None);
    assert_eq!(c.sequence_counter, 0);
    assert_eq!(c.reflected_sequence_counter, robot.seq - 1);

    robot.state = SessionState::CommandingWait;
    robot.ipo = Q0.map(|x| x + 1e-3);
    let c = cycle(&mut robot, &mut ctrl, None).unwrap();
    assert_eq!(
        c.joint_position,
        Some(robot.ipo),
        "WAIT mirrors ipo exactly"
    );
    assert_eq!(
        c.joint_torque,
        Some([0.0; 7]),
        "WAIT: zero torque in TORQUE mode"
    );
    assert_eq!(c.sequence_counter, 1);

    robot.state = SessionState::CommandingActive;
    let c = cycle(&mut robot, &mut ctrl, None).unwrap();
    assert_eq!(
        c.joint_position,
        Some(robot.ipo),
        "ACTIVE starts holding where WAIT was"
    );
    assert!(c.joint_torque.is_some());

    robot.mode = ClientCommandMode::Position;
    let c = cycle(&mut robot, &mut ctrl, None).unwrap();
    assert!(c.joint_position.is_some());
    assert_eq!(c.joint_torque, None, "POSITION mode: no torque");
}

#[test]
fn answers_every_receive_multiplier_th_message() {
    let (mut ctrl, _) = controller();
    let mut robot = SimRobot::new(Q0);
    robot.state = SessionState::MonitoringReady;
    robot.receive_multiplier = 3;
    let replies: Vec<bool> = (0..9)
        .map(|_| cycle(&mut robot, &mut ctrl, None).is_some())
        .collect();
    assert_eq!(
        replies,
        [false, false, true, false, false, true, false, false, true]
    );
}

#[test]
fn holds_pose_without_segment() {
    let (mut ctrl, _) = controller();
    let mut robot = SimRobot::new(Q0);
    to_active(&mut robot, &mut ctrl);
    let mut max_err: f64 = 0.0;
    let mut max_tau: f64 = 0.0;
    for _ in 0..2000 {
        let c = cycle(&mut robot, &mut ctrl, None).unwrap();
        let tau = c.joint_torque.unwrap();
        max_tau = tau.iter().fold(max_tau, |a, t| a.max(t.abs()));
        let e = robot
            .q
            .iter()
            .zip(Q0)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        max_err = max_err.max(e);
    }
    assert!(max_err < 1e-6, "hold error {max_err} rad");
    assert!(max_tau < 1e-3, "hold torque {max_tau} N·m");
    assert_eq!(ctrl.fault(), None);
    assert_eq!(ctrl.state().active_segment_id, 0);
}

#[test]
fn tracks_a_segment_and_swaps_at_t0() {
    let (mut ctrl, _) = controller();
    let mut robot = SimRobot::new(Q0);
    to_active(&mut robot, &mut ctrl);
    cycle(&mut robot, &mut ctrl, None);
    let t0 = ctrl.now().as_nanos() + 50 * PERIOD_NS;
    let seg = rest_to_rest(1, t0, Q0, 30.0, 100_000_000);
    cycle(&mut robot, &mut ctrl, Some(&seg));
    assert_eq!(ctrl.state().pending_segment_id, 1, "held as pending");
    assert_eq!(ctrl.state().rejections, 0);
    let mut sq = 0.0;
    let mut n = 0;
    let mut swapped_at = None;
    for _ in 0..800 {
        cycle(&mut robot, &mut ctrl, None);
        if swapped_at.is_none() && ctrl.state().active_segment_id == 1 {
            swapped_at = Some(ctrl.now().as_nanos());
        }
        // Compare the robot's position after this cycle with the reference at that time.
        let r = seg.eval(ctrl.now().as_nanos() + PERIOD_NS);
        for j in 0..7 {
            sq += (robot.q[j] - r.q[j]).powi(2);
            n += 1;
        }
    }
    assert_eq!(
        swapped_at,
        Some(t0),
        "swapped in the first cycle with t ≥ t0"
    );
    let rms = (sq / n as f64).sqrt();
    let end = seg.samples[seg.n as usize - 1].q;
    assert!((end[0] - Q0[0]).abs() > 0.01, "the segment moves");
    assert!(rms < 2e-4, "RMS tracking error {rms} rad");
    assert_eq!(ctrl.fault(), None);
    // After the end: holds the final pose (the integral of the tracking error picked up in the
    // motion decays with the integral time, 0.2 s).
    for _ in 0..1000 {
        cycle(&mut robot, &mut ctrl, None);
    }
    let e = robot
        .q
        .iter()
        .zip(end)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(e < 1e-5, "holds the final pose ({e} rad)");
    assert_eq!(ctrl.reference().qd, [0.0; 7]);
    assert_eq!(ctrl.state().supervisor_flags & flags::FAULTED, 0);
}

#[test]
fn chained_pending_segments_splice_onto_each_other() {
    let (mut ctrl, _) = controller();
    let mut robot = SimRobot::new(Q0);
    to_active(&mut robot, &mut ctrl);
    cycle(&mut robot, &mut ctrl, None);
    let h = 100_000_000;
    let t0 = ctrl.now().as_nanos() + 30 * PERIOD_NS;
    let a = rest_to_rest(1, t0, Q0, 30.0, h);
    // Plan 2 starts at plan 1's second sample (the paper's hand-over), published before plan 1
    // has started.
    let b = lbrgrasp_shared::traj::Segment::integrate(
        2,
        t0 + h,
        h,
        &a.samples[1],
        &[
            a.samples[1].jerk,
            a.samples[2].jerk,
            a.samples[3].jerk,
            a.samples[4].jerk,
            a.samples[5].jerk,
        ],
    )
    .unwrap();
    cycle(&mut robot, &mut ctrl, Some(&a));
    cycle(&mut robot, &mut ctrl, Some(&b));
    assert_eq!(
        ctrl.state().rejections,
        0,
        "code {}",
        ctrl.state().last_rejection
    );
    assert_eq!(ctrl.state().pending_segment_id, 1);
    // A third one beyond the second pending segment is refused (queue full), the chain untouched.
    let c = rest_to_rest(3, t0 + 5 * h, a.samples[5].q, 30.0, h);
    cycle(&mut robot, &mut ctrl, Some(&c));
    assert_eq!(
        ctrl.state().last_rejection_reason(),
        Some(Reason::QueueFull)
    );
    let mut seen = Vec::new();
    for _ in 0..700 {
        cycle(&mut robot, &mut ctrl, None);
        let id = ctrl.state().active_segment_id;
        assert_ne!(id, 3);
        if seen.last() != Some(&id) {
            seen.push(id);
        }
        // The chain is the same motion as plan 1 alone.
        let r = a.eval(ctrl.now().as_nanos());
        let d = ctrl
            .reference()
            .q
            .iter()
            .zip(r.q)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(d < 1e-9, "chained reference differs by {d} rad");
    }
    assert_eq!(seen, [0, 1, 2]);
    assert_eq!(ctrl.fault(), None);
}

/// The robot's measured joint torques reach `controller/state` as `tau_msr`, apart from the
/// commanded torque; a message without them keeps the last ones.
#[test]
fn measured_torque_is_published_beside_the_command() {
    let (mut ctrl, _) = controller();
    let mut robot = SimRobot::new(Q0);
    to_active(&mut robot, &mut ctrl);
    let measured = [12.0, -40.5, 3.25, 20.0, -1.5, 2.0, 0.125];
    robot.measured_torque = Some(measured);
    cycle(&mut robot, &mut ctrl, None);
    assert_eq!(ctrl.state().tau_msr, measured);
    assert_ne!(ctrl.state().tau, measured, "the command is its own field");
    robot.measured_torque = None;
    cycle(&mut robot, &mut ctrl, None);
    assert_eq!(ctrl.state().tau_msr, measured, "kept while absent");
}
