//! UDP socket options shared by the controller's FRI socket and the mock robot's (feature `std`).

use std::io;
use std::net::UdpSocket;

/// Turns on `SO_TIMESTAMPNS`: the kernel stamps each received datagram with its receive time in
/// ns of CLOCK_REALTIME, read from the `SCM_TIMESTAMPNS` control message of `recvmsg`.
#[cfg(target_os = "linux")]
pub fn enable_rx_timestamps(sock: &UdpSocket) -> io::Result<()> {
    use std::os::fd::AsRawFd;
    let on: libc::c_int = 1;
    // SAFETY: the fd is a valid open socket owned by `sock`; `on` is a valid c_int that
    // outlives the call and its size is passed.
    let rc = unsafe {
        libc::setsockopt(
            sock.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_TIMESTAMPNS,
            std::ptr::from_ref(&on).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Kernel receive time stamps are only implemented for Linux.
#[cfg(not(target_os = "linux"))]
pub fn enable_rx_timestamps(_sock: &UdpSocket) -> io::Result<()> {
    Err(io::Error::other("SO_TIMESTAMPNS is Linux only"))
}
