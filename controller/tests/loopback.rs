//! The real `lbr-controller` binary against the HIL mock robot (`hil::robot::MockRobot`) over
//! loopback UDP, with segments and state over iceoryx2 under a per-test prefix: the session
//! reaches COMMANDING_ACTIVE, the arm holds its pose with no segment, tracks a published segment,
//! and the binary's recv → send latency histogram (printed at SIGTERM) has p99 < 100 µs under
//! `--rt try` (judged only by the ignored latency test, `make e2e-realtime`). One scenario per
//! test process step, in order, because they share the binary run.
// The binary run is one scenario whose steps depend on each other: it reads best top to bottom.
#![allow(clippy::too_many_lines)]
use iceoryx2::prelude::*;
use lbrgrasp_hil::robot::{MockFriConfig, MockRobot, MockRobotHandle, Mode};
use lbrgrasp_shared::fri::SessionState;
use lbrgrasp_shared::ipc::{self as shm, open_service, OpenService, Payload, Svc};
use lbrgrasp_shared::msg::{
    ControllerState, SegmentMsg, ServiceSpec, SERVICE_CONTROLLER_STATE, SERVICE_SEGMENT,
};
use lbrgrasp_shared::summary::ExitSummary;
use lbrgrasp_shared::traj::{Sample, Segment};
use std::io::Read;
use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

struct Ctl(Child);

impl Drop for Ctl {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn open<T: Payload>(node: &Node<Svc>, prefix: &str, spec: &ServiceSpec) -> OpenService<T> {
    open_service::<T>(node, prefix, spec).unwrap()
}

/// Receives state samples for `d`, returning all of them.
fn collect(
    sub: &iceoryx2::port::subscriber::Subscriber<Svc, ControllerState, ()>,
    d: Duration,
) -> Vec<ControllerState> {
    let end = Instant::now() + d;
    let mut v = Vec::new();
    while Instant::now() < end {
        while let Some(s) = sub.receive().unwrap() {
            v.push(*s.payload());
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    v
}

/// Starts the mock robot (auto overlay after 300 ms, `mode`) and the controller binary for it.
/// The two scenarios run one after the other (each starts a binary and a mock robot).
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn start(mode: Mode) -> (MockRobotHandle, Ctl, u16, String) {
    let port = free_udp_port();
    let mut cfg = MockFriConfig {
        client: format!("127.0.0.1:{port}"),
        ..MockFriConfig::default()
    };
    cfg.session.auto_overlay_after_ms = Some(300);
    cfg.session.mode = mode;
    if cfg!(debug_assertions) {
        // Unoptimised builds on a loaded 2-core machine answer in 0.1–1 ms; judge replies as
        // timely within 10 periods so the mock does not end the session for that. The release
        // run keeps the strict default (1 period) and the 100 µs latency bound.
        cfg.quality.timely_periods = 10.0;
        // and judge over 500 ms, as the rig does on shared hosts: a single host stall of a loaded
        // 2-core CI machine must not end the session mid-test.
        cfg.quality.window_ms = 500;
    }
    let robot = MockRobot::spawn(cfg).unwrap();
    let prefix = format!("test-ctl-{}-{port}", std::process::id());
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/controller.toml");
    let child = Ctl(Command::new(env!("CARGO_BIN_EXE_lbr-controller"))
        .args([
            "--robot",
            &robot.local_addr().to_string(),
            "--port",
            &port.to_string(),
            "--bind",
            "127.0.0.1",
            "--rt",
            "try",
            "--config",
            config,
            "--ipc-prefix",
            &prefix,
        ])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap());
    (robot, child, port, prefix)
}

#[test]
fn controller_binary_against_mock_robot() {
    against_mock_robot(false);
}

/// The same scenario, with the recv → send latency judged: a verdict on the host's timing, so
/// not in `make test` (a shared VM stalls for milliseconds).
#[test]
#[ignore = "judges the host's timing: make e2e-realtime"]
fn controller_latency_against_mock_robot() {
    against_mock_robot(true);
}

/// Runs the scenario; `judge_latency`: the latency histogram's p99 must be below the bound
/// (else it is printed only).
fn against_mock_robot(judge_latency: bool) {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (robot, mut child, port, prefix) = start(Mode::Torque);

    // 1. The session reaches COMMANDING_ACTIVE.
    let (s, ok) = robot.wait_for(Duration::from_secs(10), |s| {
        s.session == SessionState::CommandingActive
    });
    assert!(
        ok,
        "never reached COMMANDING_ACTIVE: {:?} {:?}",
        s.session, s.last_abort
    );
    let q_start = s.q;

    let node = shm::node(None).unwrap();
    let state_svc = open::<ControllerState>(&node, &prefix, &SERVICE_CONTROLLER_STATE);
    let state_sub = state_svc.subscriber().unwrap();
    let seg_svc = open::<SegmentMsg>(&node, &prefix, &SERVICE_SEGMENT);
    let seg_pub = seg_svc.publisher().unwrap();

    // 2. Hold with no segment: 1.5 s.
    let mut hold = collect(&state_sub, Duration::from_millis(1500));
    // The service keeps a history: a new subscriber first receives samples published before
    // the session reached COMMANDING_ACTIVE. Judge the hold from the first active sample on.
    let first_active = hold
        .iter()
        .position(|s| s.session_state == 4)
        .unwrap_or(hold.len());
    hold.drain(..first_active);
    assert!(
        hold.len() > 100,
        "controller/state at ≥ 100 Hz: {} samples in 1.5 s",
        hold.len()
    );
    let (mut e_max, mut tau_max) = (0.0f64, 0.0f64);
    for s in &hold {
        assert_eq!(s.session_state, 4);
        assert_eq!(s.active_segment_id, 0);
        for j in 0..7 {
            e_max = e_max.max((s.q[j] - s.q_d[j]).abs());
            tau_max = tau_max.max(s.tau[j].abs());
        }
    }
    let q_now = robot.state().q;
    let drift = q_now
        .iter()
        .zip(q_start)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    println!(
        "hold: max |q − q_d| = {e_max:.2e} rad, max |τ| = {tau_max:.3} N·m, drift {drift:.2e} rad"
    );
    assert!(e_max < 1e-3, "hold tracking error {e_max} rad");
    assert!(drift < 1e-3, "hold drift {drift} rad");
    assert!(tau_max < 1.0, "hold torque {tau_max} N·m");

    // 3. Track a published segment starting from the hold reference.
    let last = *hold.last().unwrap();
    let jerks: Vec<[f64; 7]> = [0.0, 1.0, -1.0, -1.0, 1.0, 0.0]
        .iter()
        .map(|p| core::array::from_fn(|j| p * 30.0 * (1.0 - 0.1 * j as f64)))
        .collect();
    // A segment `id` of `jerks` from rest at `q`, starting at `t0`.
    let publish = |id: u64, q: [f64; 7], t0: u64| -> Segment {
        let x0 = Sample {
            q,
            ..Sample::default()
        };
        let seg = Segment::integrate(id, t0, 100_000_000, &x0, &jerks).unwrap();
        seg_pub.send_copy(SegmentMsg { segment: seg }).unwrap();
        seg
    };
    let t0 = last.t_ns + 200_000_000;
    let seg = publish(1, last.q_d, t0);
    let run = collect(&state_sub, Duration::from_millis(1200));
    let (mut sq, mut n, mut moved) = (0.0, 0usize, 0.0f64);
    for s in run
        .iter()
        .filter(|s| s.t_ns >= t0 && s.t_ns <= seg.end_ns() + 100_000_000)
    {
        assert_eq!(s.active_segment_id, 1, "segment active");
        let r = seg.eval(s.t_ns);
        for j in 0..7 {
            sq += (s.q[j] - r.q[j]).powi(2);
            n += 1;
            moved = moved.max((r.q[j] - last.q_d[j]).abs());
        }
    }
    assert!(n > 100 * 7, "samples during the segment: {}", n / 7);
    let rms = (sq / n as f64).sqrt();
    println!(
        "track: RMS |q − q_d| = {rms:.2e} rad over {} samples, motion {moved:.3} rad",
        n / 7
    );
    assert!(moved > 0.01, "the segment moves");
    assert!(rms < 2e-3, "tracking RMS {rms} rad");
    let end = run.last().unwrap();
    assert_eq!(
        end.rejections, 0,
        "no rejection (last code {})",
        end.last_rejection
    );
    assert_eq!(end.supervisor_flags, 0, "no supervisor flag");

    // 4. Datagrams from anyone but the robot are dropped and counted.
    let intruder = UdpSocket::bind("127.0.0.1:0").unwrap();
    for _ in 0..5 {
        intruder
            .send_to(&[0x0a, 0x00], ("127.0.0.1", port))
            .unwrap();
    }

    // 5. A second segment, and SIGTERM in the middle of it: damped stop to rest, the overlay
    // ended by the robot, clean exit, latency histogram printed.
    let t1 = end.t_ns + 150_000_000;
    publish(2, end.q_d, t1);
    let mid = collect(&state_sub, Duration::from_millis(400));
    let moving = mid
        .iter()
        .rev()
        .take(5)
        .any(|s| s.active_segment_id == 2 && s.qd.iter().any(|v| v.abs() > 0.05));
    assert!(moving, "moving along segment 2 when the stop is requested");
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(child.0.id() as i32, libc::SIGTERM) };
    let t = Instant::now();
    // The controller holds and answers until the robot leaves COMMANDING_ACTIVE: the robot
    // application ends the overlay once the arm has come to rest.
    std::thread::sleep(Duration::from_millis(1000));
    robot.stop_overlay();
    let status = loop {
        if let Some(st) = child.0.try_wait().unwrap() {
            break st;
        }
        assert!(
            t.elapsed() < Duration::from_secs(10),
            "did not exit after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    let mut err = String::new();
    child
        .0
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    println!("{err}");
    assert!(status.success(), "exit status {status}");
    let summary = ExitSummary::parse(&err).expect("exit summary");
    let p99: u64 = summary.latency.p99_ns / 1000;
    // The 100 µs figure is for the release build (`cargo test --release`); an unoptimised debug
    // build (plain `cargo test --workspace`) is held to 1 ms, one FRI period.
    let bound = if cfg!(debug_assertions) { 1000 } else { 100 };
    println!("recv→send p99 {p99} µs (bound {bound} µs when judged)");
    if judge_latency {
        assert!(p99 < bound, "recv→send p99 {p99} µs (bound {bound} µs)");
    }
    assert!(summary.segments_in == 2, "bridge received both segments");
    assert!(
        summary.foreign_dropped == 5,
        "foreign datagrams dropped and counted"
    );
    assert!(summary.stopped_at_rest);
    let after = robot.state();
    let v = after.qd.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    println!("robot speed after the stop: {v:.2e} rad/s");
}

/// POSITION client command mode: the controller sends the interpolated `q_d` (no torque) and the
/// mock's position controller follows it; the command stream passes the mock's validation
/// (position steps within the velocity limits) for a whole segment.
#[test]
fn position_mode_sends_the_reference() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (robot, _child, _port, prefix) = start(Mode::Position);
    let (s, ok) = robot.wait_for(Duration::from_secs(10), |s| {
        s.session == SessionState::CommandingActive
    });
    assert!(
        ok,
        "never reached COMMANDING_ACTIVE: {:?} {:?}",
        s.session, s.last_abort
    );
    let node = shm::node(None).unwrap();
    let state_svc = open::<ControllerState>(&node, &prefix, &SERVICE_CONTROLLER_STATE);
    let state_sub = state_svc.subscriber().unwrap();
    let seg_svc = open::<SegmentMsg>(&node, &prefix, &SERVICE_SEGMENT);
    let seg_pub = seg_svc.publisher().unwrap();
    let last = *collect(&state_sub, Duration::from_millis(200))
        .last()
        .unwrap();
    let jerks: Vec<[f64; 7]> = [0.0, 1.0, -1.0, -1.0, 1.0, 0.0]
        .iter()
        .map(|p| core::array::from_fn(|j| p * 30.0 * (1.0 - 0.1 * j as f64)))
        .collect();
    let x0 = Sample {
        q: last.q_d,
        ..Sample::default()
    };
    let seg = Segment::integrate(1, last.t_ns + 150_000_000, 100_000_000, &x0, &jerks).unwrap();
    seg_pub.send_copy(SegmentMsg { segment: seg }).unwrap();
    let run = collect(&state_sub, Duration::from_millis(1200));
    let cmd = robot.state().last_command.expect("a command");
    assert_eq!(cmd.joint_torque, None, "no torque in POSITION mode");
    let during: Vec<_> = run
        .iter()
        .filter(|s| s.t_ns >= seg.t0_ns && s.t_ns <= seg.end_ns())
        .collect();
    assert!(during.len() > 50);
    let mut sq = 0.0;
    for s in &during {
        assert_eq!(s.tau, [0.0; 7]);
        let r = seg.eval(s.t_ns);
        for j in 0..7 {
            assert_eq!(s.q_d[j], r.q[j], "q_d is the segment's reference");
            sq += (s.q[j] - r.q[j]).powi(2);
        }
    }
    let rms = (sq / (7 * during.len()) as f64).sqrt();
    println!("position mode: RMS |q − q_d| = {rms:.2e} rad (the mock's position controller)");
    assert_eq!(
        robot.state().session,
        SessionState::CommandingActive,
        "no abort"
    );
    assert_eq!(run.last().unwrap().supervisor_flags, 0);
}
