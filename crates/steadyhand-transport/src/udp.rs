//! [`UdpLink`]: frames as UDP datagrams between one local socket and one configured peer.
//!
//! The socket is non-blocking and `connect`ed to the peer, so the kernel itself drops every
//! datagram whose source is not exactly the peer (IP and port) before it reaches the socket's
//! buffer: a flood from another address cannot crowd the peer's datagrams out of that buffer
//! (measured: a one-core flood of 300 000 datagrams a second from elsewhere lost half of an
//! unconnected device's forces and its link; tests/spoofed_udp.rs), and reading costs one
//! `recv` per datagram of the peer's. What the kernel drops is not counted here (its
//! `UdpNoPorts` counts it). Where `connect` fails (no route to the peer yet), the link stays
//! unconnected and filters itself: every datagram is read with `recv_from`, and one from
//! another address is dropped and counted in [`LinkStats::foreign_dropped`]. Datagrams from
//! the peer's own address are the peer's as far as UDP can tell; only the seal
//! ([`crate::SecureLink`]) tells them apart. Datagrams longer than [`MAX_FRAME_LEN`] are
//! dropped and counted in
//! [`LinkStats::oversize_dropped`]. [`Link::recv_timeout`] waits for the socket to become
//! readable in one `ppoll(2)` with the remaining time, the socket staying non-blocking: two
//! system calls per wait (the wait and the read), where switching the socket to a blocking
//! read with a timeout and back took four, and a read first to see whether something is
//! there already one more (other systems keep the switch).
//!
//! The peer address is checked when the link is made ([`LinkError::InvalidPeer`]): port 0,
//! an unspecified, broadcast or multicast address, an address of the other family than the
//! bound socket's, or a non-loopback peer for a socket bound to loopback can never carry a
//! session. A send the operating system refuses (other than would-block) is returned as
//! [`LinkError::Send`] naming the peer.

use std::io::ErrorKind;
use std::net::{IpAddr, SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::{Duration, Instant};

use crate::link::{Link, LinkError, LinkStats, MAX_FRAME_LEN};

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

    /// Wraps an already bound socket (it is switched to non-blocking mode); fails with
    /// [`LinkError::InvalidPeer`] if `peer` cannot be reached from it.
    pub fn from_socket(socket: UdpSocket, peer: SocketAddr) -> Result<Self, LinkError> {
        let mut link = Self::unconnected(socket, peer)?;
        link.connected = link.socket.connect(peer).is_ok();
        Ok(link)
    }

    /// [`UdpLink::from_socket`] without connecting the socket: the link reads every datagram
    /// and drops and counts those from other addresses itself ([`LinkStats::foreign_dropped`]),
    /// at most [`MAX_SKIPPED_PER_RECV`] a receive. For diagnosing stray traffic; a flood from
    /// elsewhere can then crowd the peer's datagrams out of the socket's buffer.
    pub fn unconnected(socket: UdpSocket, peer: SocketAddr) -> Result<Self, LinkError> {
        check_peer(socket.local_addr()?, peer)?;
        socket.set_nonblocking(true)?;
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
            self.stats.foreign_dropped += 1;
            return Ok(None);
        }
        if n > MAX_FRAME_LEN {
            self.stats.oversize_dropped += 1;
            return Ok(None);
        }
        if n > buf.len() {
            self.stats.oversize_dropped += 1;
            return Err(LinkError::BufferTooSmall { needed: n, got: buf.len() });
        }
        buf[..n].copy_from_slice(&self.scratch[..n]);
        self.stats.received += 1;
        Ok(Some(n))
    }

    /// Reads one datagram; `Ok(None)` on would-block / timeout. A connected socket holds
    /// the peer's datagrams only.
    fn read_one(&mut self) -> Result<Option<(usize, SocketAddr)>, LinkError> {
        let read = if self.connected {
            self.socket.recv(&mut self.scratch).map(|n| (n, self.peer))
        } else {
            self.socket.recv_from(&mut self.scratch)
        };
        match read {
            Ok(v) => Ok(Some(v)),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => Ok(None),
            // A previous send to a closed port (ICMP unreachable) surfaces here on Linux; it
            // says nothing about this read.
            Err(e) if e.kind() == ErrorKind::ConnectionRefused => Ok(None),
            Err(e) => {
                self.stats.recv_errors += 1;
                Err(e.into())
            }
        }
    }

    /// Waits at most `wait` for a datagram and reads it: `ppoll(2)` on the non-blocking socket,
    /// then one read (Linux); `Ok(None)` if none came.
    #[cfg(target_os = "linux")]
    fn wait_and_read(&mut self, wait: Duration) -> Result<Option<(usize, SocketAddr)>, LinkError> {
        use std::os::fd::AsRawFd;
        if crate::readable::wait_readable(self.socket.as_raw_fd(), wait)? {
            self.read_one()
        } else {
            Ok(None)
        }
    }

    /// Waits at most `wait` for a datagram and reads it: a blocking read with a timeout, the
    /// socket switched back to non-blocking afterwards; `Ok(None)` if none came.
    #[cfg(not(target_os = "linux"))]
    fn wait_and_read(&mut self, wait: Duration) -> Result<Option<(usize, SocketAddr)>, LinkError> {
        self.socket.set_nonblocking(false)?;
        let set = self.socket.set_read_timeout(Some(wait));
        let r = set.map_err(LinkError::from).and_then(|()| self.read_one());
        self.socket.set_nonblocking(true)?;
        r
    }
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
        let r = if self.connected {
            send_connected(&self.socket, self.peer, frame)
        } else {
            send_frame(&self.socket, self.peer, frame)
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
            let Some((n, from)) = self.read_one()? else { break };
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
        // A timeout beyond what an Instant can hold (Duration::MAX) waits a year instead.
        let deadline = Instant::now()
            .checked_add(timeout)
            .unwrap_or_else(|| Instant::now() + Duration::from_secs(365 * 86_400));
        loop {
            // Straight to the wait where it reports what is there already (Linux: `ppoll`
            // returns at once for a readable socket): a reply is rarely there yet when its
            // wait begins, and a read that finds nothing is a system call spent.
            if !cfg!(target_os = "linux")
                && let Some(len) = self.try_recv(buf)?
            {
                return Ok(Some(len));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            // A zero read timeout means "block forever" to the OS; never pass one.
            let wait = (deadline - now).max(Duration::from_micros(1));
            if let Some((n, from)) = self.wait_and_read(wait)?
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
pub(crate) fn send_frame(
    socket: &UdpSocket,
    peer: SocketAddr,
    frame: &[u8],
) -> Result<(), LinkError> {
    send_with(peer, frame, || socket.send_to(frame, peer))
}

/// [`send_frame`] on a socket connected to `peer`.
fn send_connected(socket: &UdpSocket, peer: SocketAddr, frame: &[u8]) -> Result<(), LinkError> {
    send_with(peer, frame, || socket.send(frame))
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
