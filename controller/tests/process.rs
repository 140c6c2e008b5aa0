//! The `lbr-controller` process against a minimal FRI robot over loopback UDP (`--no-ipc`):
//! SIGTERM holds and answers until the robot leaves COMMANDING_ACTIVE, `--rt require` insists on
//! `--cpu`, the exit summary says whether `/dev/cpu_dma_latency` is held, and the systemd unit
//! keeps every thread but the RT thread off the isolated core.
use lbrgrasp_shared::fri::testing::torque_monitoring;
use lbrgrasp_shared::fri::{encode_monitoring, SessionState, MAX_DATAGRAM_LEN};
use lbrgrasp_shared::summary::ExitSummary;
use std::io::Read;
use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicU8, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const Q: [f64; 7] = [0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2];

/// A robot that sends one monitoring message per ms in `state` and counts the replies.
struct Robot {
    state: Arc<AtomicU8>,
    replies: Arc<AtomicU64>,
    done: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    port: u16,
}

fn state_code(s: SessionState) -> u8 {
    s.to_wire() as u8
}

impl Robot {
    fn start() -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        let ctl = UdpSocket::bind("127.0.0.1:0").unwrap();
        let port = ctl.local_addr().unwrap().port();
        drop(ctl);
        sock.set_read_timeout(Some(Duration::from_micros(500)))
            .unwrap();
        let state = Arc::new(AtomicU8::new(state_code(SessionState::MonitoringReady)));
        let replies = Arc::new(AtomicU64::new(0));
        let done = Arc::new(AtomicBool::new(false));
        let (s, r, d) = (state.clone(), replies.clone(), done.clone());
        let thread = std::thread::spawn(move || {
            let mut buf = [0u8; MAX_DATAGRAM_LEN];
            let mut rx = [0u8; MAX_DATAGRAM_LEN];
            let mut seq = 0u32;
            let t0 = 1_700_000_000_000_000_000u64;
            let start = Instant::now();
            while !d.load(Ordering::Relaxed) {
                // One message per ms, paced by the wall clock (not by the replies).
                let due = start + Duration::from_millis(u64::from(seq));
                if let Some(wait) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait);
                }
                let state = SessionState::from_wire(i32::from(s.load(Ordering::Relaxed)))
                    .unwrap_or(SessionState::MonitoringReady);
                let t = t0 + u64::from(seq) * 1_000_000;
                let m = torque_monitoring(seq, state, t, Q);
                let n = encode_monitoring(&m, &mut buf).unwrap();
                let _ = sock.send_to(&buf[..n], ("127.0.0.1", port));
                if sock.recv(&mut rx).is_ok() {
                    r.fetch_add(1, Ordering::Relaxed);
                }
                seq = seq.wrapping_add(1);
            }
        });
        Self {
            state,
            replies,
            done,
            thread: Some(thread),
            port,
        }
    }

    fn set(&self, s: SessionState) {
        self.state.store(state_code(s), Ordering::Relaxed);
    }

    fn replies(&self) -> u64 {
        self.replies.load(Ordering::Relaxed)
    }
}

impl Drop for Robot {
    fn drop(&mut self) {
        self.done.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

struct Ctl(Child);

impl Drop for Ctl {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn controller(port: u16, extra: &[&str]) -> Ctl {
    let child = Command::new(env!("CARGO_BIN_EXE_lbr-controller"))
        .args(["--robot", "127.0.0.1:0", "--bind", "127.0.0.1", "--no-ipc"])
        .args(["--port", &port.to_string()])
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    Ctl(child)
}

fn sigterm(c: &Ctl) {
    let pid = i32::try_from(c.0.id()).unwrap();
    // SAFETY: kill(2) on our own child, not yet reaped.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
}

fn wait_exit(c: &mut Ctl, within: Duration) -> Option<std::process::ExitStatus> {
    let end = Instant::now() + within;
    while Instant::now() < end {
        if let Some(s) = c.0.try_wait().unwrap() {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    None
}

fn stderr(c: &mut Ctl) -> String {
    let mut s = String::new();
    if let Some(e) = c.0.stderr.as_mut() {
        let _ = e.read_to_string(&mut s);
    }
    s
}

fn wait_for(what: &str, within: Duration, mut f: impl FnMut() -> bool) {
    let end = Instant::now() + within;
    while !f() {
        assert!(Instant::now() < end, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn sigterm_keeps_answering_until_the_robot_leaves_commanding_active() {
    let robot = Robot::start();
    let mut ctl = controller(robot.port, &["--rt", "off"]);
    wait_for("replies", Duration::from_secs(10), || robot.replies() > 50);
    robot.set(SessionState::CommandingWait);
    std::thread::sleep(Duration::from_millis(50));
    robot.set(SessionState::CommandingActive);
    std::thread::sleep(Duration::from_millis(200));
    sigterm(&ctl);
    // The arm is at rest from the start: still the controller holds and answers.
    std::thread::sleep(Duration::from_millis(100));
    let before = robot.replies();
    std::thread::sleep(Duration::from_millis(400));
    assert!(
        ctl.0.try_wait().unwrap().is_none(),
        "exited while the robot was still in COMMANDING_ACTIVE"
    );
    assert!(
        robot.replies() > before + 100,
        "stopped answering in COMMANDING_ACTIVE"
    );
    robot.set(SessionState::MonitoringReady);
    let status = wait_exit(&mut ctl, Duration::from_secs(2)).expect("exit after the session ended");
    assert!(status.success(), "{status:?}: {}", stderr(&mut ctl));
    let summary = ExitSummary::parse(&stderr(&mut ctl)).unwrap();
    assert!(summary.stopped_at_rest);
}

#[test]
fn rt_require_refuses_to_start_without_cpu() {
    let mut ctl = controller(0, &["--rt", "require"]);
    let status = wait_exit(&mut ctl, Duration::from_secs(10)).expect("exits at once");
    assert!(!status.success());
    let text = stderr(&mut ctl);
    assert!(text.contains("--cpu"), "{text}");
}

#[test]
fn exit_summary_says_whether_dma_latency_is_held() {
    let mut ctl = controller(0, &["--rt", "try"]);
    std::thread::sleep(Duration::from_millis(300));
    sigterm(&ctl);
    wait_exit(&mut ctl, Duration::from_secs(10)).expect("exits when not commanding");
    let summary = ExitSummary::parse(&stderr(&mut ctl)).unwrap();
    assert!(summary.rt.contains("cpu_dma_latency"), "{}", summary.rt);
}

#[test]
fn reply_latency_counts_from_the_kernel_receive_time() {
    let robot = Robot::start();
    let mut ctl = controller(robot.port, &["--rt", "off"]);
    wait_for("replies", Duration::from_secs(10), || robot.replies() > 50);
    // The controller does not run for 100 ms while about 100 datagrams arrive: their replies
    // are late by up to that (a quarter of all replies are 2 ms late or more, the histogram's
    // overflow bin), and the histogram must say so. Timed from the return of the receive call they would all look
    // prompt, but for the one the process was stopped in.
    let pid = i32::try_from(ctl.0.id()).unwrap();
    // SAFETY: kill(2) on our own child, not yet reaped.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGSTOP) }, 0);
    std::thread::sleep(Duration::from_millis(100));
    // SAFETY: as above.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGCONT) }, 0);
    std::thread::sleep(Duration::from_millis(200));
    sigterm(&ctl);
    wait_exit(&mut ctl, Duration::from_secs(10)).expect("exits when not commanding");
    let summary = ExitSummary::parse(&stderr(&mut ctl)).unwrap();
    assert!(
        summary.latency.p99_ns >= 2_000_000,
        "reply latency p99 {} µs after a 100 ms stall",
        summary.latency.p99_ns / 1000
    );
}

/// The CPUs of a systemd CPU list such as `0 2-3` or `0,2`.
fn cpu_list(text: &str) -> Vec<usize> {
    let mut cpus = Vec::new();
    for part in text.split([' ', ',']).filter(|p| !p.is_empty()) {
        match part.split_once('-') {
            Some((a, b)) => cpus.extend(a.parse::<usize>().unwrap()..=b.parse().unwrap()),
            None => cpus.push(part.parse().unwrap()),
        }
    }
    cpus
}

#[test]
fn unit_file_keeps_helper_threads_off_the_rt_core() {
    let unit = include_str!("../../deploy/lbr-controller.service");
    let affinity = unit
        .lines()
        .find_map(|l| l.strip_prefix("CPUAffinity="))
        .expect("the unit sets CPUAffinity");
    let exec = unit
        .lines()
        .find_map(|l| l.strip_prefix("ExecStart="))
        .expect("ExecStart");
    let args: Vec<&str> = exec.split_whitespace().collect();
    let cpu = args
        .windows(2)
        .find(|w| w[0] == "--cpu")
        .map(|w| w[1].parse::<usize>().unwrap())
        .expect("--cpu for the RT thread");
    assert!(args.windows(2).any(|w| w == ["--rt", "require"]));
    let housekeeping = cpu_list(affinity);
    assert!(!housekeeping.is_empty());
    assert!(
        !housekeeping.contains(&cpu),
        "CPUAffinity={affinity} puts the helper threads on the RT core {cpu}"
    );
}
