//! The FRI UDP socket (fri-protocol.md §3): bound to the local port (30200 by default), replies
//! to the sender of the last datagram like the SDK, and drops and counts every datagram whose
//! source is not the configured robot (nobody else commands the arm). Receive and send never
//! allocate.
//!
//! **Late wake-ups.** A receive that times out is normally the robot falling silent (the
//! stale-input fault). But if this thread wakes up [`LATE_WAKE`] or more after its deadline, it
//! was not running (a virtual machine paused, or a host that is not real-time): the robot may have
//! sent on time and lost the race to the timer when both resumed. Then the receive waits
//! [`LATE_WAKE_GRACE`] more for a datagram before reporting the timeout, and counts it
//! ([`FriSocket::late_wakeups`]). On a PREEMPT_RT host a SCHED_FIFO thread wakes within
//! ~0.1 ms, so this never triggers there; a robot that really stopped sending is still reported,
//! at most `LATE_WAKE_GRACE` later.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// A timed-out receive whose wake-up came this long after its deadline had this thread not
/// running (see the module doc).
pub const LATE_WAKE: Duration = Duration::from_millis(5);
/// How long such a receive waits on for the robot's datagram (two cycles at 1 kHz).
pub const LATE_WAKE_GRACE: Duration = Duration::from_millis(2);

/// What a receive produced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Received {
    /// A datagram of this many bytes from the robot at this address.
    Datagram(usize, SocketAddr),
    /// Nothing from the robot within the timeout.
    Timeout,
}

/// The socket plus the robot filter.
pub struct FriSocket {
    sock: UdpSocket,
    robot: SocketAddr,
    foreign: u64,
    timeout: Duration,
    /// The socket's read timeout as last set (`timeout`, a grace, or what was left of a wait
    /// after a foreign datagram).
    read_timeout: Duration,
    late_wake: Duration,
    grace: Duration,
    late_wakeups: u64,
}

impl FriSocket {
    /// Binds `bind` (e.g. `0.0.0.0:30200`); accepts datagrams only from `robot` (port 0 = any
    /// port of that IP); `timeout` bounds each [`recv`](Self::recv).
    pub fn bind(bind: SocketAddr, robot: SocketAddr, timeout: Duration) -> io::Result<Self> {
        let sock = UdpSocket::bind(bind)?;
        sock.set_read_timeout(Some(timeout))?;
        Ok(Self {
            sock,
            robot,
            foreign: 0,
            timeout,
            read_timeout: timeout,
            late_wake: LATE_WAKE,
            grace: LATE_WAKE_GRACE,
            late_wakeups: 0,
        })
    }

    /// Sets the late wake-up threshold and grace (defaults [`LATE_WAKE`], [`LATE_WAKE_GRACE`];
    /// a zero grace turns the grace off).
    pub fn set_late_wake(&mut self, threshold: Duration, grace: Duration) {
        self.late_wake = threshold;
        self.grace = grace;
    }

    /// Timed-out receives that woke up late and were given the grace (whether or not a
    /// datagram then came).
    pub fn late_wakeups(&self) -> u64 {
        self.late_wakeups
    }

    /// Local address.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.sock.local_addr()
    }

    fn is_robot(&self, src: &SocketAddr) -> bool {
        src.ip() == self.robot.ip() && (self.robot.port() == 0 || src.port() == self.robot.port())
    }

    /// Waits for the next datagram from the robot, dropping others, for at most the timeout
    /// (measured from the call, so foreign traffic cannot postpone stale detection), plus the
    /// late wake-up grace when this thread woke up late (module doc).
    pub fn recv(&mut self, buf: &mut [u8]) -> io::Result<Received> {
        let deadline = Instant::now() + self.timeout;
        match self.recv_until(buf, deadline, self.timeout)? {
            Received::Timeout if !self.grace.is_zero() => {
                let woke = Instant::now();
                if woke.saturating_duration_since(deadline) < self.late_wake {
                    return Ok(Received::Timeout);
                }
                self.late_wakeups += 1;
                self.recv_until(buf, woke + self.grace, self.grace)
            }
            r => Ok(r),
        }
    }

    /// One wait of at most `wait` (the socket's read timeout), until `deadline` across foreign
    /// datagrams.
    fn recv_until(
        &mut self,
        buf: &mut [u8],
        deadline: Instant,
        wait: Duration,
    ) -> io::Result<Received> {
        self.set_read_timeout(wait)?;
        loop {
            match self.sock.recv_from(buf) {
                Ok((n, src)) if self.is_robot(&src) => return Ok(Received::Datagram(n, src)),
                Ok(_) => {
                    self.foreign += 1;
                    let left = deadline.saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        return Ok(Received::Timeout);
                    }
                    self.set_read_timeout(left)?;
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                    ) =>
                {
                    return Ok(Received::Timeout);
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            }
        }
    }

    /// Sets the socket's read timeout (a syscall only when it changes).
    fn set_read_timeout(&mut self, t: Duration) -> io::Result<()> {
        if t != self.read_timeout {
            self.sock.set_read_timeout(Some(t))?;
            self.read_timeout = t;
        }
        Ok(())
    }

    /// Sends `data` to `to`.
    pub fn send(&self, data: &[u8], to: SocketAddr) -> io::Result<usize> {
        self.sock.send_to(data, to)
    }

    /// Datagrams dropped because they did not come from the robot.
    pub fn foreign(&self) -> u64 {
        self.foreign
    }
}
