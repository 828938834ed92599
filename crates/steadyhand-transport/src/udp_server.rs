//! [`UdpServer`]: one UDP socket for a VE that serves several devices (a shared scene): it
//! receives from any source address, names each new one with a peer index the first time it
//! is heard from, and sends to a peer by index — directly, or through a [`UdpPeerLink`] (a
//! [`Link`] to one peer over the shared socket, so that each peer's outgoing frames can go
//! through their own emulator).
//!
//! Like [`crate::UdpLink`] the socket is non-blocking and not `connect`ed; datagrams longer
//! than [`MAX_FRAME_LEN`] are dropped and counted. At most `max_peers` addresses are named;
//! datagrams from further addresses are dropped and counted in
//! [`LinkStats::foreign_dropped`] (a flood of spoofed sources cannot grow the table). Which
//! peer may do what is the VE's business (its seats), not the socket's.

use std::io::ErrorKind;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::sync::Arc;
use std::time::Duration;

use crate::link::{Link, LinkError, LinkStats, MAX_FRAME_LEN};
use crate::udp::check_peer;

/// A UDP socket serving many peers; see the module docs.
#[derive(Debug)]
pub struct UdpServer {
    socket: Arc<UdpSocket>,
    peers: Vec<SocketAddr>,
    max_peers: usize,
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
            socket: Arc::new(socket),
            peers: Vec::new(),
            max_peers,
            scratch: [0; MAX_FRAME_LEN + 1],
            stats: LinkStats::default(),
        })
    }

    /// The local address (useful after binding port 0).
    pub fn local_addr(&self) -> Result<SocketAddr, LinkError> {
        Ok(self.socket.local_addr()?)
    }

    /// The address of peer `index`.
    pub fn peer_addr(&self, index: usize) -> Option<SocketAddr> {
        self.peers.get(index).copied()
    }

    /// Copies the next waiting datagram into `buf`: `Some((peer index, length))`, or `None`
    /// when nothing is waiting. Never blocks.
    pub fn try_recv_from(&mut self, buf: &mut [u8]) -> Result<Option<(usize, usize)>, LinkError> {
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
                self.stats.oversize_dropped += 1;
                continue;
            }
            let Some(index) = self.index_of(from) else {
                self.stats.foreign_dropped += 1;
                continue;
            };
            buf[..n].copy_from_slice(&self.scratch[..n]);
            self.stats.received += 1;
            return Ok(Some((index, n)));
        }
    }

    /// The index of `from`, named now if it is new and there is room.
    fn index_of(&mut self, from: SocketAddr) -> Option<usize> {
        if let Some(i) = self.peers.iter().position(|p| *p == from) {
            return Some(i);
        }
        let local = self.socket.local_addr().ok()?;
        if self.peers.len() >= self.max_peers || check_peer(local, from).is_err() {
            return None;
        }
        self.peers.push(from);
        Some(self.peers.len() - 1)
    }

    /// Sends `frame` to peer `index`.
    pub fn send_to(&mut self, index: usize, frame: &[u8]) -> Result<(), LinkError> {
        let peer = self.peers.get(index).copied().ok_or(LinkError::Disconnected)?;
        let r = send(&self.socket, peer, frame);
        match r {
            Ok(()) => self.stats.sent += 1,
            Err(_) => self.stats.send_errors += 1,
        }
        r
    }

    /// A [`Link`] to peer `index` over this socket: it sends to that peer and receives
    /// nothing (the server reads for everyone with [`UdpServer::try_recv_from`]).
    pub fn link_to(&self, index: usize) -> Option<UdpPeerLink> {
        let peer = self.peer_addr(index)?;
        Some(UdpPeerLink { socket: Arc::clone(&self.socket), peer, stats: LinkStats::default() })
    }

    /// Counters of what the server read and sent itself (a [`UdpPeerLink`] counts its own).
    pub fn stats(&self) -> LinkStats {
        self.stats
    }
}

fn send(socket: &UdpSocket, peer: SocketAddr, frame: &[u8]) -> Result<(), LinkError> {
    if frame.len() > MAX_FRAME_LEN {
        return Err(LinkError::FrameTooLarge { len: frame.len(), max: MAX_FRAME_LEN });
    }
    match socket.send_to(frame, peer) {
        Ok(_) => Ok(()),
        Err(e) if e.kind() == ErrorKind::WouldBlock => Err(LinkError::WouldBlock),
        Err(e) => Err(LinkError::Send { peer, source: e }),
    }
}

/// A [`Link`] to one peer of a [`UdpServer`], over its socket; sends only.
#[derive(Debug)]
pub struct UdpPeerLink {
    socket: Arc<UdpSocket>,
    peer: SocketAddr,
    stats: LinkStats,
}

impl UdpPeerLink {
    /// The peer's address.
    pub fn peer_addr(&self) -> SocketAddr {
        self.peer
    }
}

impl Link for UdpPeerLink {
    fn send(&mut self, frame: &[u8]) -> Result<(), LinkError> {
        let r = send(&self.socket, self.peer, frame);
        match r {
            Ok(()) => self.stats.sent += 1,
            Err(_) => self.stats.send_errors += 1,
        }
        r
    }

    /// Nothing: the server receives for every peer.
    fn try_recv(&mut self, _buf: &mut [u8]) -> Result<Option<usize>, LinkError> {
        Ok(None)
    }

    /// Nothing, at once (the server receives for every peer; waiting here would stall it).
    fn recv_timeout(
        &mut self,
        _buf: &mut [u8],
        _timeout: Duration,
    ) -> Result<Option<usize>, LinkError> {
        Ok(None)
    }

    fn stats(&self) -> LinkStats {
        self.stats
    }
}
