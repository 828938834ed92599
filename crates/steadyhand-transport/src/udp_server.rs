//! [`UdpServer`]: one UDP socket for a VE that serves several devices (a shared scene): it
//! receives from any source address, names each new one with a peer id the first time it is
//! heard from (ids are never reused, so a new address can never inherit what an old one
//! held), and sends to a peer by id. It is a [`crate::PeerServer`], as a Zenoh session for a
//! shared scene is.
//!
//! Like [`crate::UdpLink`] the socket is non-blocking and not `connect`ed; datagrams longer
//! than [`MAX_FRAME_LEN`] are dropped and counted. The table holds at most `max_peers`
//! addresses: when it is full, a new address takes the place of the one heard from longest
//! ago if that one has been silent for [`FORGET_AFTER`], and is dropped and counted in
//! [`LinkStats::dropped_foreign`] otherwise. A flood of spoofed sources therefore neither
//! grows the table nor holds it for longer than that, and never pushes out a peer that is
//! talking. Which peer may do what is the VE's business (its seats), not the socket's.

use std::io::ErrorKind;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::{Duration, Instant};

use crate::link::{LinkError, LinkStats, MAX_FRAME_LEN};
pub use crate::peer_table::FORGET_AFTER;
use crate::peer_table::PeerTable;
use crate::udp::{check_peer, send_frame};

/// A UDP socket serving many peers; see the module docs.
#[derive(Debug)]
pub struct UdpServer {
    socket: UdpSocket,
    local: SocketAddr,
    peers: PeerTable<SocketAddr, ()>,
    scratch: [u8; MAX_FRAME_LEN + 1],
    stats: LinkStats,
}

impl UdpServer {
    /// Binds a socket to `local`, naming at most `max_peers` peers.
    pub fn bind(local: impl ToSocketAddrs, max_peers: usize) -> Result<Self, LinkError> {
        Self::from_socket(UdpSocket::bind(local)?, max_peers)
    }

    /// Wraps an already bound socket (switched to non-blocking mode).
    pub fn from_socket(socket: UdpSocket, max_peers: usize) -> Result<Self, LinkError> {
        socket.set_nonblocking(true)?;
        Ok(Self {
            local: socket.local_addr()?,
            socket,
            peers: PeerTable::new(max_peers),
            scratch: [0; MAX_FRAME_LEN + 1],
            stats: LinkStats::default(),
        })
    }

    /// The local address (useful after binding port 0).
    pub fn local_addr(&self) -> Result<SocketAddr, LinkError> {
        Ok(self.socket.local_addr()?)
    }

    /// The address of peer `id`, while it is in the table.
    pub fn peer_addr(&self, id: u64) -> Option<SocketAddr> {
        self.peers.get(id).map(|(addr, ())| *addr)
    }

    /// Copies the next waiting datagram into `buf`: `Some((peer id, length))`, or `None`
    /// when nothing is waiting. Never blocks.
    pub fn try_recv_from(&mut self, buf: &mut [u8]) -> Result<Option<(u64, usize)>, LinkError> {
        self.recv_now(buf, Instant::now)
    }

    /// Like [`UdpServer::try_recv_from`], with the table's rules (who is silent, who is
    /// forgotten: module docs) applied as of `now` instead of the clock's instant: the rules
    /// on explicit instants, for tests.
    pub fn try_recv_from_at(
        &mut self,
        buf: &mut [u8],
        now: Instant,
    ) -> Result<Option<(u64, usize)>, LinkError> {
        self.recv_now(buf, || now)
    }

    /// One read, the table's instant taken from `now` only once a datagram is there.
    fn recv_now(
        &mut self,
        buf: &mut [u8],
        now: impl Fn() -> Instant,
    ) -> Result<Option<(u64, usize)>, LinkError> {
        loop {
            let (n, from) = match self.socket.recv_from(&mut self.scratch) {
                Ok(v) => v,
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    return Ok(None);
                }
                // A previous send to a port that is gone (ICMP unreachable): not about this read.
                Err(e) if e.kind() == ErrorKind::ConnectionRefused => continue,
                Err(e) => {
                    self.stats.recv_errors += 1;
                    return Err(e.into());
                }
            };
            if n > MAX_FRAME_LEN || n > buf.len() {
                self.stats.dropped_oversize += 1;
                continue;
            }
            let Some(id) = self.id_of(from, now()) else {
                self.stats.dropped_foreign += 1;
                continue;
            };
            buf[..n].copy_from_slice(&self.scratch[..n]);
            self.stats.received += 1;
            return Ok(Some((id, n)));
        }
    }

    /// The id of `from`, named now if it is new and there is room (module docs).
    fn id_of(&mut self, from: SocketAddr, now: Instant) -> Option<u64> {
        if let Some(id) = self.peers.heard(&from, now) {
            return Some(id);
        }
        if check_peer(self.local, from).is_err() {
            return None;
        }
        self.peers.insert(from, (), now)
    }

    /// Sends `frame` to peer `id` (an error if it has left the table).
    pub fn send_to(&mut self, id: u64, frame: &[u8]) -> Result<(), LinkError> {
        let peer = self.peer_addr(id).ok_or(LinkError::Disconnected)?;
        let r = send_frame(&self.socket, peer, frame);
        match r {
            Ok(()) => self.stats.sent += 1,
            Err(_) => self.stats.send_errors += 1,
        }
        r
    }

    /// Like [`UdpServer::try_recv_from`], waiting up to `timeout` for a datagram, asleep in
    /// the kernel (`ppoll(2)` on the socket, µs-exact).
    pub fn recv_timeout_from(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<Option<(u64, usize)>, LinkError> {
        let deadline = crate::link::deadline_after(timeout);
        loop {
            if let Some(got) = self.try_recv_from(buf)? {
                return Ok(Some(got));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            #[cfg(unix)]
            {
                use std::os::fd::AsRawFd;
                crate::readable::wait_readable(self.socket.as_raw_fd(), left)?;
            }
            #[cfg(not(unix))]
            std::thread::sleep(left.min(Duration::from_micros(100)));
        }
    }

    /// Counters of what the server read and sent.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }
}
