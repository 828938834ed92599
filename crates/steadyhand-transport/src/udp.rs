//! [`UdpLink`]: frames as UDP datagrams between one local socket and one configured peer.
//!
//! The socket is `connect`ed to the peer, so the kernel itself drops every
//! datagram whose source is not exactly the peer (IP and port) before it reaches the socket's
//! buffer: a flood from another address cannot crowd the peer's datagrams out of that buffer
//! (an unconnected socket lets it: tests/spoofed_udp.rs), and reading costs one `recv` per
//! datagram of the peer's. What the kernel drops is not counted here (its
//! `UdpNoPorts` counts it). Where `connect` fails (no route to the peer yet), the link stays
//! unconnected and filters itself: every datagram is read with `recv_from`, and one from
//! another address is dropped and counted in [`LinkStats::dropped_foreign`]. Datagrams from
//! the peer's own address are the peer's as far as UDP can tell; only the seal
//! ([`crate::SecureLink`]) tells them apart. Datagrams longer than [`MAX_FRAME_LEN`] are
//! dropped and counted in
//! [`LinkStats::dropped_oversize`].
//!
//! Waiting: the socket stays in blocking mode with one read timeout, [`READ_TIMEOUT`], set
//! when the link is made, and every read or send that must not wait says so itself
//! (`MSG_DONTWAIT`), so no wait switches a mode or sets a timeout. [`Link::recv_timeout`]
//! sleeps in blocking reads while more than [`READ_TIMEOUT`] + [`TIMEOUT_ROUNDING`] of it is
//! left: one system call per datagram, as a plain blocking socket's. The kernel rounds a
//! read timeout up to its scheduler tick (milliseconds), too coarse for the rest of the wait, so
//! the last part waits for the socket to become readable in one `ppoll(2)` with the
//! remaining time, µs-exact, and then reads: two system calls. The waits of a paced 1 kHz
//! loop are all of that second kind; a lock-step driver's wait for its answer, or a VE's wait
//! for a device that is silent, the first.
//!
//! The peer address is checked when the link is made ([`LinkError::InvalidPeer`]): port 0,
//! an unspecified, broadcast or multicast address, an address of the other family than the
//! bound socket's, or a non-loopback peer for a socket bound to loopback can never carry a
//! session. A send the operating system refuses (other than would-block) is returned as
//! [`LinkError::Send`] naming the peer.

use std::io::ErrorKind;
use std::mem::MaybeUninit;
use std::net::{IpAddr, SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::{Duration, Instant};

use socket2::{SockAddr, SockRef};

use crate::link::{Link, LinkError, LinkStats, MAX_FRAME_LEN};

/// The read timeout a [`UdpLink`]'s socket keeps (`SO_RCVTIMEO`, set once): how long one
/// blocking read of a long wait sleeps at most before the wait looks at its deadline again.
pub const READ_TIMEOUT: Duration = Duration::from_millis(20);

/// The most a kernel rounds a read timeout up by: one scheduler tick at 100 Hz, the coarsest
/// Linux has. A wait reads blocking only while more than [`READ_TIMEOUT`] plus this is left,
/// so that no blocking read ends after the wait's deadline.
pub const TIMEOUT_ROUNDING: Duration = Duration::from_millis(10);

/// Most datagrams one [`UdpLink`] receive reads looking for the peer's, dropping those from
/// another address (or too long), before it gives up until the next call.
pub const MAX_SKIPPED_PER_RECV: usize = 64;

/// One end of a UDP link.
#[derive(Debug)]
pub struct UdpLink {
    socket: UdpSocket,
    peer: SocketAddr,
    /// Whether the socket is connected to `peer` (the kernel filters other sources).
    connected: bool,
    scratch: [u8; MAX_FRAME_LEN + 1],
    stats: LinkStats,
}

impl UdpLink {
    /// Binds a socket to `local` and talks to `peer`; fails with [`LinkError::InvalidPeer`]
    /// if `peer` cannot be reached from it (see the module docs).
    pub fn bind(local: impl ToSocketAddrs, peer: SocketAddr) -> Result<Self, LinkError> {
        Self::from_socket(UdpSocket::bind(local)?, peer)
    }

    /// Wraps an already bound socket (it is switched to blocking mode with the read timeout
    /// [`READ_TIMEOUT`]; module docs); fails with [`LinkError::InvalidPeer`] if `peer` cannot
    /// be reached from it. The mode and the timeout belong to the socket, so a clone of it
    /// (`try_clone`) shares them: one that takes the timeout away (`set_read_timeout(None)`)
    /// or makes the socket non-blocking changes this link's waits too.
    pub fn from_socket(socket: UdpSocket, peer: SocketAddr) -> Result<Self, LinkError> {
        let mut link = Self::unconnected(socket, peer)?;
        link.connected = link.socket.connect(peer).is_ok();
        Ok(link)
    }

    /// [`UdpLink::from_socket`] without connecting the socket: the link reads every datagram
    /// and drops and counts those from other addresses itself ([`LinkStats::dropped_foreign`]),
    /// at most [`MAX_SKIPPED_PER_RECV`] a receive. For diagnosing stray traffic; a flood from
    /// elsewhere can then crowd the peer's datagrams out of the socket's buffer.
    pub fn unconnected(socket: UdpSocket, peer: SocketAddr) -> Result<Self, LinkError> {
        check_peer(socket.local_addr()?, peer)?;
        socket.set_nonblocking(false)?;
        socket.set_read_timeout(Some(READ_TIMEOUT))?;
        Ok(UdpLink {
            socket,
            peer,
            connected: false,
            scratch: [0; MAX_FRAME_LEN + 1],
            stats: LinkStats::default(),
        })
    }

    /// Whether the kernel filters the peer's datagrams (the socket is connected to it; see
    /// the module docs).
    pub fn is_connected(&self) -> bool {
        self.connected
    }

    /// The local address the socket is bound to (useful after binding port 0).
    pub fn local_addr(&self) -> Result<SocketAddr, LinkError> {
        Ok(self.socket.local_addr()?)
    }

    /// The peer's address.
    pub fn peer_addr(&self) -> SocketAddr {
        self.peer
    }

    /// Changes the peer (connecting the socket to it, if it was connected); datagrams from
    /// the old peer are foreign from now on.
    pub fn set_peer(&mut self, peer: SocketAddr) {
        self.peer = peer;
        if self.connected {
            self.connected = self.socket.connect(peer).is_ok();
        }
    }

    /// Handles one datagram of `n` bytes from `from`: `Some(len)` if it is for the caller.
    fn accept(
        &mut self,
        n: usize,
        from: SocketAddr,
        buf: &mut [u8],
    ) -> Result<Option<usize>, LinkError> {
        if from != self.peer {
            self.stats.dropped_foreign += 1;
            return Ok(None);
        }
        if n > MAX_FRAME_LEN {
            self.stats.dropped_oversize += 1;
            return Ok(None);
        }
        if n > buf.len() {
            self.stats.dropped_oversize += 1;
            return Err(LinkError::BufferTooSmall { needed: n, got: buf.len() });
        }
        buf[..n].copy_from_slice(&self.scratch[..n]);
        self.stats.received += 1;
        Ok(Some(n))
    }

    /// Reads one datagram, without waiting (`Read::Now`) or in a blocking read of at most
    /// [`READ_TIMEOUT`] (`Read::UpToReadTimeout`); `Ok(None)` if none was there or came (or
    /// a signal ended the wait). A connected socket holds the peer's datagrams only.
    fn read_one(&mut self, wait: Read) -> Result<Option<(usize, SocketAddr)>, LinkError> {
        let flags = match wait {
            Read::Now => libc::MSG_DONTWAIT,
            Read::UpToReadTimeout => 0,
        };
        let socket = SockRef::from(&self.socket);
        // SAFETY: the kernel only writes initialized bytes into the buffer, and `u8` and
        // `MaybeUninit<u8>` have one layout; nothing here de-initializes a byte.
        let scratch =
            unsafe { &mut *(&mut self.scratch[..] as *mut [u8] as *mut [MaybeUninit<u8>]) };
        let read = if self.connected {
            socket.recv_with_flags(scratch, flags).map(|n| (n, self.peer))
        } else {
            // (A datagram from a socket of another family is foreign: it cannot be the peer.)
            socket.recv_from_with_flags(scratch, flags).map(|(n, from)| {
                (n, from.as_socket().unwrap_or(SocketAddr::from(([0, 0, 0, 0], 0))))
            })
        };
        match read {
            Ok(v) => Ok(Some(v)),
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                ) =>
            {
                Ok(None)
            }
            // A previous send to a closed port (ICMP unreachable) surfaces here on Linux; it
            // says nothing about this read.
            Err(e) if e.kind() == ErrorKind::ConnectionRefused => Ok(None),
            Err(e) => {
                self.stats.recv_errors += 1;
                Err(e.into())
            }
        }
    }

    /// Waits at most `wait` for a datagram and reads it: `ppoll(2)` on the socket (`poll(2)`
    /// in whole milliseconds elsewhere), then one read that does not wait; `Ok(None)` if none
    /// came.
    fn wait_and_read(&mut self, wait: Duration) -> Result<Option<(usize, SocketAddr)>, LinkError> {
        use std::os::fd::AsRawFd;
        if crate::readable::wait_readable(self.socket.as_raw_fd(), wait)? {
            self.read_one(Read::Now)
        } else {
            Ok(None)
        }
    }
}

/// How [`UdpLink::read_one`] reads.
#[derive(Clone, Copy)]
enum Read {
    /// What is there, if anything (`MSG_DONTWAIT`).
    Now,
    /// A blocking read, which the socket's read timeout ends.
    UpToReadTimeout,
}

/// Rejects a peer address that a socket bound to `local` can never exchange datagrams with.
pub fn check_peer(local: SocketAddr, peer: SocketAddr) -> Result<(), LinkError> {
    let ip = peer.ip();
    let reason = if peer.port() == 0 {
        Some("port 0 is not a destination".to_owned())
    } else if ip.is_unspecified() {
        Some("an unspecified address is not a destination".to_owned())
    } else if ip.is_multicast() {
        Some("a multicast address is not a peer".to_owned())
    } else if matches!(ip, IpAddr::V4(v4) if v4.is_broadcast()) {
        Some("the broadcast address is not a peer".to_owned())
    } else if local.is_ipv4() != peer.is_ipv4() {
        let family = |a: SocketAddr| if a.is_ipv4() { "IPv4" } else { "IPv6" };
        Some(format!(
            "an {} peer for a socket bound to {} address {local}",
            family(peer),
            family(local),
        ))
    } else if local.ip().is_loopback() && !ip.is_loopback() {
        Some(format!("a socket bound to loopback address {local} cannot reach it"))
    } else {
        None
    };
    match reason {
        Some(reason) => Err(LinkError::InvalidPeer { peer, reason }),
        None => Ok(()),
    }
}

impl Link for UdpLink {
    fn send(&mut self, frame: &[u8]) -> Result<(), LinkError> {
        // (`MSG_DONTWAIT`: the socket itself is blocking, module docs; a full buffer is
        // WouldBlock, transient.)
        let socket = SockRef::from(&self.socket);
        let r = if self.connected {
            send_with(self.peer, frame, || socket.send_with_flags(frame, libc::MSG_DONTWAIT))
        } else {
            let to = SockAddr::from(self.peer);
            send_with(self.peer, frame, || {
                socket.send_to_with_flags(frame, &to, libc::MSG_DONTWAIT)
            })
        };
        match r {
            Ok(()) => self.stats.sent += 1,
            Err(_) => self.stats.send_errors += 1,
        }
        r
    }

    /// At most [`MAX_SKIPPED_PER_RECV`] datagrams are read per call: a flood from another
    /// address costs the loop a bounded time per tick (what is left waits in the socket's
    /// buffer, where the kernel drops what does not fit).
    fn try_recv(&mut self, buf: &mut [u8]) -> Result<Option<usize>, LinkError> {
        for _ in 0..MAX_SKIPPED_PER_RECV {
            let Some((n, from)) = self.read_one(Read::Now)? else { break };
            if let Some(len) = self.accept(n, from, buf)? {
                return Ok(Some(len));
            }
        }
        Ok(None)
    }

    fn recv_timeout(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<Option<usize>, LinkError> {
        let deadline = crate::link::deadline_after(timeout);
        loop {
            // Straight to the wait where it reports what is there already (a blocking read,
            // and on Linux `ppoll`, return at once for a readable socket): a reply is rarely
            // there yet when its wait begins, and a read that finds nothing is a system call
            // spent.
            if !cfg!(target_os = "linux")
                && let Some(len) = self.try_recv(buf)?
            {
                return Ok(Some(len));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            let left = deadline - now;
            let read = if left > READ_TIMEOUT + TIMEOUT_ROUNDING {
                // One system call, which returns with the datagram (module docs).
                self.read_one(Read::UpToReadTimeout)?
            } else {
                // A zero timeout means "block forever" to the OS; never pass one.
                self.wait_and_read(left.max(Duration::from_micros(1)))?
            };
            if let Some((n, from)) = read
                && let Some(len) = self.accept(n, from, buf)?
            {
                return Ok(Some(len));
            }
        }
    }

    fn stats(&self) -> LinkStats {
        self.stats
    }
}

/// Sends `frame` from `socket` to `peer`: a frame longer than [`MAX_FRAME_LEN`] is refused, a
/// full socket buffer is [`LinkError::WouldBlock`] (transient), anything else names the peer.
/// For a non-blocking socket (the [`crate::UdpServer`]'s): on a blocking one it could wait
/// for buffer space, which is why [`UdpLink`] sends with `MSG_DONTWAIT` instead.
pub(crate) fn send_frame(
    socket: &UdpSocket,
    peer: SocketAddr,
    frame: &[u8],
) -> Result<(), LinkError> {
    send_with(peer, frame, || socket.send_to(frame, peer))
}

fn send_with(
    peer: SocketAddr,
    frame: &[u8],
    send: impl FnOnce() -> std::io::Result<usize>,
) -> Result<(), LinkError> {
    if frame.len() > MAX_FRAME_LEN {
        return Err(LinkError::FrameTooLarge { len: frame.len(), max: MAX_FRAME_LEN });
    }
    match send() {
        Ok(_) => Ok(()),
        Err(e) if e.kind() == ErrorKind::WouldBlock => Err(LinkError::WouldBlock),
        Err(e) => Err(LinkError::Send { peer, source: e }),
    }
}
