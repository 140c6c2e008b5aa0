//! Receive time at the wire: the kernel's time stamp of a datagram's arrival (`SO_TIMESTAMPNS`,
//! socket(7)), so the mock robot judges a reply by when it reached the robot's socket, as a
//! real controller's network stack does, and not by when a thread of this host process got round
//! to reading it: that delay is the mock's own scheduling on a shared host, not the client's
//! lateness, and is reported separately ([`super::quality::WindowBreakdown`]).
//!
//! The kernel stamps with CLOCK_REALTIME; the age of the stamp (realtime now − stamp) is taken
//! off the monotonic [`Instant`] read at the same moment, so no clock offset is kept. Stamping
//! is switched on asynchronously by the kernel: the first datagrams after
//! [`enable_timestamps`] may carry the read time instead, which only makes them look later. A stamp
//! that is missing, in the future or older than [`MAX_AGE`] (a step of the wall clock) falls
//! back to the fetch time.

#![deny(clippy::undocumented_unsafe_blocks)]

use std::io;
use std::net::UdpSocket;
use std::time::{Duration, Instant};

/// Oldest plausible kernel stamp; older means the wall clock stepped (then the fetch time is used).
pub const MAX_AGE: Duration = Duration::from_secs(1);

/// One received datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Received {
    /// Bytes written to the buffer.
    pub len: usize,
    /// When the datagram reached the socket (host monotonic), `≤ fetched`.
    pub wire: Instant,
    /// When this call took it from the socket.
    pub fetched: Instant,
    /// Whether `wire` is the kernel's stamp (else it equals `fetched`).
    pub stamped: bool,
}

/// The wire time from a stamp `age` old at `fetched`.
pub fn wire_time(fetched: Instant, age: Option<Duration>) -> (Instant, bool) {
    match age {
        Some(a) if a <= MAX_AGE => fetched
            .checked_sub(a)
            .map_or((fetched, false), |w| (w, true)),
        _ => (fetched, false),
    }
}

/// Asks the kernel to stamp every datagram received on `sock` (`SO_TIMESTAMPNS`).
pub use lbrgrasp_shared::net::enable_rx_timestamps as enable_timestamps;

#[cfg(target_os = "linux")]
fn realtime_now() -> Option<Duration> {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_REALTIME always exists.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_REALTIME, &mut ts) };
    (rc == 0).then(|| timespec_duration(&ts)).flatten()
}

#[cfg(target_os = "linux")]
fn timespec_duration(ts: &libc::timespec) -> Option<Duration> {
    let sec = u64::try_from(ts.tv_sec).ok()?;
    let nsec = u32::try_from(ts.tv_nsec).ok()?;
    Some(Duration::new(sec, nsec))
}

/// Receives one datagram into `buf` with its wire time: without waiting if `nowait` (nothing
/// there is `WouldBlock`), else blocking within the socket's read timeout. Errors are those of
/// `recvmsg`.
#[cfg(target_os = "linux")]
pub fn recv(sock: &UdpSocket, buf: &mut [u8], nowait: bool) -> io::Result<Received> {
    use std::os::fd::AsRawFd;
    let mut iov = libc::iovec {
        iov_base: buf.as_mut_ptr().cast(),
        iov_len: buf.len(),
    };
    // Room for one SCM_TIMESTAMPNS message and then some; u64 for the cmsghdr alignment.
    let mut control = [0u64; 16];
    // SAFETY: msghdr is plain data; all-zero is a valid empty header, filled in below.
    let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control.as_mut_ptr().cast();
    msg.msg_controllen = std::mem::size_of_val(&control) as _;
    // The fd is a valid socket; `msg` points at `iov` (→ `buf`) and `control`, all alive and
    // exclusively borrowed for the call, with their lengths.
    let flags = if nowait { libc::MSG_DONTWAIT } else { 0 };
    // SAFETY: as above.
    let n = unsafe { libc::recvmsg(sock.as_raw_fd(), &mut msg, flags) };
    let fetched = Instant::now();
    let rt = realtime_now();
    let Ok(len) = usize::try_from(n) else {
        return Err(io::Error::last_os_error());
    };
    let mut stamp = None;
    // SAFETY: `msg` was filled by recvmsg; CMSG_FIRSTHDR/NXTHDR stay inside msg_control.
    let mut c = unsafe { libc::CMSG_FIRSTHDR(&msg) };
    while !c.is_null() {
        // SAFETY: `c` is non-null and points at a complete cmsghdr inside `control`.
        let h = unsafe { &*c };
        if h.cmsg_level == libc::SOL_SOCKET && h.cmsg_type == libc::SCM_TIMESTAMPNS {
            // SAFETY: an SCM_TIMESTAMPNS message carries one struct timespec as its data;
            // read_unaligned because CMSG_DATA need not be aligned for timespec.
            let ts: libc::timespec =
                unsafe { std::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<libc::timespec>()) };
            stamp = timespec_duration(&ts);
        }
        // SAFETY: `msg` and `c` are as above.
        c = unsafe { libc::CMSG_NXTHDR(&msg, c) };
    }
    let age = match (rt, stamp) {
        (Some(now), Some(s)) => now.checked_sub(s),
        _ => None,
    };
    let (wire, stamped) = wire_time(fetched, age);
    Ok(Received {
        len,
        wire,
        fetched,
        stamped,
    })
}

/// Without kernel stamps the wire time is the fetch time.
#[cfg(not(target_os = "linux"))]
pub fn recv(sock: &UdpSocket, buf: &mut [u8], nowait: bool) -> io::Result<Received> {
    sock.set_nonblocking(nowait)?;
    let (len, _) = sock.recv_from(buf)?;
    let fetched = Instant::now();
    Ok(Received {
        len,
        wire: fetched,
        fetched,
        stamped: false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn implausible_stamps_fall_back_to_the_fetch_time() {
        let t = Instant::now();
        assert_eq!(wire_time(t, None), (t, false));
        assert_eq!(wire_time(t, Some(Duration::from_secs(5))), (t, false));
        let (w, ok) = wire_time(t, Some(Duration::from_micros(300)));
        assert!(ok);
        assert_eq!(t - w, Duration::from_micros(300));
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_datagram_left_in_the_socket_keeps_its_arrival_time() {
        let rx = UdpSocket::bind("127.0.0.1:0").expect("bind");
        enable_timestamps(&rx).expect("SO_TIMESTAMPNS");
        let tx = UdpSocket::bind("127.0.0.1:0").expect("bind");
        let to = rx.local_addr().expect("addr");
        let mut buf = [0u8; 64];
        // The kernel switches receive stamping on asynchronously (a datagram that arrives
        // before has no stamp and is stamped when read): a few attempts, each must be sane.
        let mut kept = None;
        for _ in 0..10 {
            let sent = Instant::now();
            tx.send_to(b"hello", to).expect("send");
            // The reader comes late: the wire time must still be the arrival, not the fetch.
            std::thread::sleep(Duration::from_millis(30));
            let r = recv(&rx, &mut buf, true).expect("recv");
            assert_eq!(r.len, 5);
            assert_eq!(buf.get(..5), Some(&b"hello"[..]));
            assert!(r.stamped && r.wire <= r.fetched, "{r:?}");
            assert!(r.fetched - sent >= Duration::from_millis(30), "{r:?}");
            // Generous bounds: the stamp within a few ms of the send, the fetch ≥ 20 ms after it.
            if r.wire.saturating_duration_since(sent) < Duration::from_millis(10)
                && r.fetched - r.wire >= Duration::from_millis(20)
            {
                kept = Some(r);
                break;
            }
        }
        assert!(kept.is_some(), "no datagram kept its arrival time");
        // Nothing more: without waiting.
        let e = recv(&rx, &mut buf, true).expect_err("empty");
        assert_eq!(e.kind(), io::ErrorKind::WouldBlock);
    }
}
