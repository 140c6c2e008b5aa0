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
//!
//! **Receive time stamps.** The socket asks the kernel for each datagram's arrival time
//! (`SO_TIMESTAMPNS`, read from the `recvmsg` control message), so the reply latency
//! ([`FriSocket::since_receive_ns`]) includes the time this thread took to wake up — the part
//! that dominates the tail on a host that is not real-time. Where the kernel gives no stamp the
//! latency falls back to the time after `recvmsg` returned.
#![allow(unsafe_code)]
#![deny(clippy::undocumented_unsafe_blocks)]

use std::io;
use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, SocketAddrV4, SocketAddrV6, UdpSocket};
use std::os::fd::AsRawFd;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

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
    /// Kernel receive time of the last datagram from the robot, ns since the Unix epoch
    /// (`CLOCK_REALTIME`), if the kernel gave one.
    last_stamp_ns: Option<u64>,
}

impl FriSocket {
    /// Binds `bind` (e.g. `0.0.0.0:30200`); accepts datagrams only from `robot` (port 0 = any
    /// port of that IP); `timeout` bounds each [`recv`](Self::recv).
    pub fn bind(bind: SocketAddr, robot: SocketAddr, timeout: Duration) -> io::Result<Self> {
        let sock = UdpSocket::bind(bind)?;
        sock.set_read_timeout(Some(timeout))?;
        // Without the option there are simply no stamps (the latency falls back, module doc).
        let _ = lbrgrasp_shared::net::enable_rx_timestamps(&sock);
        Ok(Self {
            sock,
            robot,
            foreign: 0,
            timeout,
            read_timeout: timeout,
            late_wake: LATE_WAKE,
            grace: LATE_WAKE_GRACE,
            late_wakeups: 0,
            last_stamp_ns: None,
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
            match recv_stamped(&self.sock, buf) {
                Ok((n, src, stamp)) if self.is_robot(&src) => {
                    self.last_stamp_ns = stamp;
                    return Ok(Received::Datagram(n, src));
                }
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

    /// Time since the kernel received the last datagram from the robot, ns (0 if the clock
    /// went back); `None` when the kernel gave no time stamp for it.
    pub fn since_receive_ns(&self) -> Option<u64> {
        let stamp = self.last_stamp_ns?;
        let now = SystemTime::now().duration_since(UNIX_EPOCH).ok()?;
        let now_ns = u64::try_from(now.as_nanos()).ok()?;
        Some(now_ns.saturating_sub(stamp))
    }
}

/// One `recvmsg`: length, source and the kernel receive time (ns since the epoch) if present.
/// Blocks like `recv_from` (honours the read timeout); never allocates.
fn recv_stamped(sock: &UdpSocket, buf: &mut [u8]) -> io::Result<(usize, SocketAddr, Option<u64>)> {
    // SAFETY: sockaddr_storage and msghdr are plain C structs; all-zero is a valid value.
    let mut addr: libc::sockaddr_storage = unsafe { std::mem::zeroed() };
    // Room for one timespec control message, 8-byte aligned as cmsghdr needs.
    let mut control = [0u64; 8];
    let mut iov = libc::iovec {
        iov_base: buf.as_mut_ptr().cast(),
        iov_len: buf.len(),
    };
    // SAFETY: as above.
    let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
    msg.msg_name = (&raw mut addr).cast();
    msg.msg_namelen = std::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
    msg.msg_iov = &raw mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control.as_mut_ptr().cast();
    msg.msg_controllen = std::mem::size_of_val(&control) as _;
    // SAFETY: every pointer in `msg` points to a live buffer of the stated length for the call.
    let n = unsafe { libc::recvmsg(sock.as_raw_fd(), &raw mut msg, 0) };
    let Ok(len) = usize::try_from(n) else {
        return Err(io::Error::last_os_error());
    };
    Ok((len, socket_addr(&addr), receive_stamp(&msg)))
}

/// The `SCM_TIMESTAMPNS` control message of `msg`, in ns since the epoch.
fn receive_stamp(msg: &libc::msghdr) -> Option<u64> {
    // SAFETY: `msg` was filled by recvmsg; the CMSG_* macros walk its control buffer within
    // `msg_controllen`, and the data of an SCM_TIMESTAMPNS message is one timespec (read
    // unaligned, as the macros give no alignment guarantee for the data).
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(msg);
        while !c.is_null() {
            if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SCM_TIMESTAMPNS {
                let ts: libc::timespec = std::ptr::read_unaligned(libc::CMSG_DATA(c).cast());
                let sec = u64::try_from(ts.tv_sec).ok()?;
                let nsec = u64::try_from(ts.tv_nsec).ok()?;
                return Some(sec.saturating_mul(1_000_000_000).saturating_add(nsec));
            }
            c = libc::CMSG_NXTHDR(msg, c);
        }
    }
    None
}

/// The source address recvmsg wrote (`0.0.0.0:0`, never the robot, for any other family).
fn socket_addr(addr: &libc::sockaddr_storage) -> SocketAddr {
    match libc::c_int::from(addr.ss_family) {
        libc::AF_INET => {
            // SAFETY: ss_family says the storage holds a sockaddr_in (it is large and aligned
            // enough for any address type).
            let a: &libc::sockaddr_in = unsafe { &*(&raw const *addr).cast() };
            let ip = Ipv4Addr::from(u32::from_be(a.sin_addr.s_addr));
            SocketAddr::V4(SocketAddrV4::new(ip, u16::from_be(a.sin_port)))
        }
        libc::AF_INET6 => {
            // SAFETY: as above, a sockaddr_in6.
            let a: &libc::sockaddr_in6 = unsafe { &*(&raw const *addr).cast() };
            let ip = Ipv6Addr::from(a.sin6_addr.s6_addr);
            SocketAddr::V6(SocketAddrV6::new(
                ip,
                u16::from_be(a.sin6_port),
                a.sin6_flowinfo,
                a.sin6_scope_id,
            ))
        }
        _ => SocketAddr::V4(SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, 0)),
    }
}
