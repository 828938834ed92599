//! [`PeerServer`]: one transport endpoint through which a shared VE talks to many devices,
//! each named by a peer id the server gives it (never reused): a UDP socket
//! ([`crate::UdpServer`], peers by source address) or a Zenoh session
//! ([`crate::ZenohServer`], peers by the user chunk of their key expression, feature
//! `zenoh`). The shared VE's host reads for everyone through it, seals per peer on top
//! ([`crate::SecureServer`]) and sends each user's frames through a [`Link`] to that peer.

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
