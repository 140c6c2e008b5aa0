//! The FRI UDP socket (fri-protocol.md §3): bound to the local port (30200 by default), replies
//! to the sender of the last datagram like the SDK, and drops and counts every datagram whose
//! source is not the configured robot (nobody else commands the arm). Receive and send never
//! allocate.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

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
    shortened: bool,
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
            shortened: false,
        })
    }

    /// Local address.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.sock.local_addr()
    }

    fn is_robot(&self, src: &SocketAddr) -> bool {
        src.ip() == self.robot.ip() && (self.robot.port() == 0 || src.port() == self.robot.port())
    }

    /// Waits for the next datagram from the robot, dropping others, for at most the timeout
    /// (measured from the call, so foreign traffic cannot postpone stale detection).
    pub fn recv(&mut self, buf: &mut [u8]) -> io::Result<Received> {
        let deadline = Instant::now() + self.timeout;
        if self.shortened {
            self.sock.set_read_timeout(Some(self.timeout))?;
            self.shortened = false;
        }
        loop {
            match self.sock.recv_from(buf) {
                Ok((n, src)) if self.is_robot(&src) => return Ok(Received::Datagram(n, src)),
                Ok(_) => {
                    self.foreign += 1;
                    let left = deadline.saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        return Ok(Received::Timeout);
                    }
                    self.sock.set_read_timeout(Some(left))?;
                    self.shortened = true;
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

    /// Sends `data` to `to`.
    pub fn send(&self, data: &[u8], to: SocketAddr) -> io::Result<usize> {
        self.sock.send_to(data, to)
    }

    /// Datagrams dropped because they did not come from the robot.
    pub fn foreign(&self) -> u64 {
        self.foreign
    }
}
