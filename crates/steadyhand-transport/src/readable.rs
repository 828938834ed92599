//! Waiting for a file descriptor to become readable, with a µs-exact timeout: `ppoll(2)` on
//! Linux, `poll(2)` (whole milliseconds, rounded up) on other Unix systems. The UDP link waits
//! on its socket this way, and the iceoryx2 link on its listener's socket (iceoryx2's own
//! timed wait sleeps whole scheduler ticks, whatever its timeout).

use std::os::fd::RawFd;
use std::time::Duration;

/// Waits at most `timeout` for `fd` to become readable (or report an error or hang-up, which
/// a read then returns); whether it did. A signal ends the wait early, as not readable.
pub(crate) fn wait_readable(fd: RawFd, timeout: Duration) -> std::io::Result<bool> {
    let mut pfd = libc::pollfd { fd, events: libc::POLLIN, revents: 0 };
    let ready = poll_one(&mut pfd, timeout);
    if ready < 0 {
        let e = std::io::Error::last_os_error();
        return if e.kind() == std::io::ErrorKind::Interrupted { Ok(false) } else { Err(e) };
    }
    Ok(ready > 0)
}

#[cfg(target_os = "linux")]
fn poll_one(pfd: &mut libc::pollfd, timeout: Duration) -> libc::c_int {
    // A wait beyond time_t (Duration::MAX upstream is capped at a year) cannot occur.
    let ts = libc::timespec {
        tv_sec: libc::time_t::try_from(timeout.as_secs()).unwrap_or(libc::time_t::MAX),
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: `pfd` is one valid pollfd, `ts` a valid timespec, and a null signal mask
    // leaves the thread's mask as it is.
    unsafe { libc::ppoll(pfd, 1, &ts, std::ptr::null()) }
}

#[cfg(not(target_os = "linux"))]
fn poll_one(pfd: &mut libc::pollfd, timeout: Duration) -> libc::c_int {
    let ms = timeout.as_micros().div_ceil(1000).min(libc::c_int::MAX as u128) as libc::c_int;
    // SAFETY: `pfd` is one valid pollfd.
    unsafe { libc::poll(pfd, 1, ms) }
}
