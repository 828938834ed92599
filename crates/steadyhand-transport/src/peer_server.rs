//! [`PeerServer`]: one transport endpoint through which a shared VE talks to many devices,
//! each named by a peer id the server gives it (never reused): a UDP socket
//! ([`crate::UdpServer`], peers by source address) or a Zenoh session
//! ([`crate::ZenohServer`], peers by the user chunk of their key expression, feature
//! `zenoh`). The shared VE's host reads for everyone through it, seals per peer on top
//! ([`crate::SecureServer`]) and sends each user's frames through a [`Link`] to that peer.

use std::time::Duration;

use crate::link::{Link, LinkError, LinkStats};

/// A many-peer transport endpoint; see the module docs.
pub trait PeerServer: Send + std::fmt::Debug {
    /// Copies the next waiting frame into `buf`: `Some((peer id, length))`, or `None` when
    /// nothing is waiting. Never blocks.
    fn try_recv_from(&mut self, buf: &mut [u8]) -> Result<Option<(u64, usize)>, LinkError>;

    /// Sends `frame` to peer `id` (an error if the server no longer knows it).
    fn send_to(&mut self, id: u64, frame: &[u8]) -> Result<(), LinkError>;

    /// A [`Link`] that sends to peer `id` and receives nothing (the server reads for
    /// everyone), so that each user's frames can go through their own emulator.
    fn link_to(&self, id: u64) -> Option<Box<dyn Link + Send>>;

    /// Whether peer `id` is still in the server's table.
    fn knows(&self, id: u64) -> bool;

    /// The server's own counters (what it read and sent itself).
    fn stats(&self) -> LinkStats;

    /// The transport's name in reports: `udp`, `zenoh`.
    fn transport(&self) -> &'static str;
}

/// Where a [`PeerLink`] sends: one address on a server's socket, one user's Zenoh publisher.
pub trait PeerSend: Send + std::fmt::Debug {
    /// Sends one frame to the peer, counting it (sent or failed) in `stats`.
    fn send_counted(&self, frame: &[u8], stats: &mut LinkStats) -> Result<(), LinkError>;
}

/// A [`Link`] to one peer of a [`PeerServer`] ([`PeerServer::link_to`]): it sends through `T`
/// and receives nothing, since the server reads for every peer.
#[derive(Debug)]
pub struct PeerLink<T> {
    to: T,
    stats: LinkStats,
}

impl<T> PeerLink<T> {
    /// A link sending through `to`, with counters of its own.
    pub(crate) fn new(to: T) -> Self {
        Self { to, stats: LinkStats::default() }
    }

    /// Where it sends.
    pub(crate) fn to(&self) -> &T {
        &self.to
    }
}

impl<T: PeerSend> Link for PeerLink<T> {
    fn send(&mut self, frame: &[u8]) -> Result<(), LinkError> {
        self.to.send_counted(frame, &mut self.stats)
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

impl PeerServer for crate::UdpServer {
    fn try_recv_from(&mut self, buf: &mut [u8]) -> Result<Option<(u64, usize)>, LinkError> {
        crate::UdpServer::try_recv_from(self, buf)
    }

    fn send_to(&mut self, id: u64, frame: &[u8]) -> Result<(), LinkError> {
        crate::UdpServer::send_to(self, id, frame)
    }

    fn link_to(&self, id: u64) -> Option<Box<dyn Link + Send>> {
        crate::UdpServer::link_to(self, id).map(|l| Box::new(l) as Box<dyn Link + Send>)
    }

    fn knows(&self, id: u64) -> bool {
        self.peer_addr(id).is_some()
    }

    fn stats(&self) -> LinkStats {
        crate::UdpServer::stats(self)
    }

    fn transport(&self) -> &'static str {
        "udp"
    }
}
