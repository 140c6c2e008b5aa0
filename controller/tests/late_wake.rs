//! The FRI socket's late wake-up grace on real UDP sockets (`host::socket` module doc): a receive
//! that times out and woke up late waits the grace for the robot's datagram; one that woke up on
//! time reports the timeout; a robot silent through the grace is still a timeout.
//!
//! The "late" is forced by the threshold (0 = every timeout counts as late, even one the kernel
//! ends a little before its deadline; 1 h = none does), so nothing here depends on how this
//! machine schedules; the sender's delay sits well inside the grace and well past the timeout.
#![cfg(feature = "std")]

use lbrgrasp_controller::host::socket::{FriSocket, Received, LATE_WAKE, LATE_WAKE_GRACE};
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

const TIMEOUT: Duration = Duration::from_millis(20);
/// A socket timeout may end a little before its nominal time (timer slack): waits are checked
/// against their nominal time less this.
const EARLY: Duration = Duration::from_millis(5);

/// A robot socket and a controller socket bound to it on loopback.
fn pair() -> (UdpSocket, FriSocket) {
    let robot = UdpSocket::bind("127.0.0.1:0").unwrap();
    let robot_addr = robot.local_addr().unwrap();
    let ctrl = FriSocket::bind(SocketAddr::from(([127, 0, 0, 1], 0)), robot_addr, TIMEOUT).unwrap();
    (robot, ctrl)
}

/// Sends one datagram from `robot` to the controller `after` from now, from a thread.
fn send_after(robot: &UdpSocket, to: SocketAddr, after: Duration) -> std::thread::JoinHandle<()> {
    let robot = robot.try_clone().unwrap();
    std::thread::spawn(move || {
        std::thread::sleep(after);
        robot.send_to(&[7u8; 16], to).unwrap();
    })
}

#[test]
fn defaults_are_a_few_cycles() {
    assert!(LATE_WAKE >= Duration::from_millis(2) && LATE_WAKE <= TIMEOUT);
    assert!(LATE_WAKE_GRACE > Duration::ZERO && LATE_WAKE_GRACE <= Duration::from_millis(5));
}

#[test]
fn a_late_wake_up_waits_the_grace_for_the_robot() {
    let (robot, mut ctrl) = pair();
    let to = ctrl.local_addr().unwrap();
    ctrl.set_late_wake(Duration::ZERO, Duration::from_millis(500));
    let sender = send_after(&robot, to, TIMEOUT + Duration::from_millis(80));
    let mut buf = [0u8; 64];
    let t = Instant::now();
    let r = ctrl.recv(&mut buf).unwrap();
    sender.join().unwrap();
    assert!(matches!(r, Received::Datagram(16, _)), "{r:?}");
    assert!(t.elapsed() + EARLY >= TIMEOUT);
    assert_eq!(ctrl.late_wakeups(), 1);
    // The next receive has the normal timeout again: nothing comes, a timeout (with the grace
    // once more, as every timeout counts as late here).
    let t = Instant::now();
    assert_eq!(ctrl.recv(&mut buf).unwrap(), Received::Timeout);
    assert!(t.elapsed() + EARLY >= TIMEOUT + Duration::from_millis(500));
    assert_eq!(ctrl.late_wakeups(), 2);
}

#[test]
fn an_on_time_wake_up_reports_the_timeout() {
    let (robot, mut ctrl) = pair();
    let to = ctrl.local_addr().unwrap();
    ctrl.set_late_wake(Duration::from_secs(3600), Duration::from_millis(500));
    let sender = send_after(&robot, to, TIMEOUT + Duration::from_millis(80));
    let mut buf = [0u8; 64];
    assert_eq!(ctrl.recv(&mut buf).unwrap(), Received::Timeout);
    assert_eq!(ctrl.late_wakeups(), 0);
    sender.join().unwrap();
    // The late datagram is still there for the next receive.
    assert!(matches!(
        ctrl.recv(&mut buf).unwrap(),
        Received::Datagram(16, _)
    ));
}

#[test]
fn a_robot_silent_through_the_grace_is_a_timeout() {
    let (_robot, mut ctrl) = pair();
    ctrl.set_late_wake(Duration::ZERO, Duration::from_millis(30));
    let mut buf = [0u8; 64];
    let t = Instant::now();
    assert_eq!(ctrl.recv(&mut buf).unwrap(), Received::Timeout);
    let waited = t.elapsed();
    assert!(
        waited + EARLY >= TIMEOUT + Duration::from_millis(30),
        "{waited:?}"
    );
    assert_eq!(ctrl.late_wakeups(), 1);
    // No grace at all: a plain timeout.
    ctrl.set_late_wake(Duration::ZERO, Duration::ZERO);
    assert_eq!(ctrl.recv(&mut buf).unwrap(), Received::Timeout);
    assert_eq!(ctrl.late_wakeups(), 1);
}
