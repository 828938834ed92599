//! [`PeerServer`]: one transport endpoint through which a node reaches its peers, each named
//! by a peer id the server gives it (never reused): a UDP socket serving many devices
//! ([`crate::UdpServer`], peers by source address), a Zenoh session subscribed to a scene's
//! every user ([`crate::ZenohServer`], peers by the user chunk of their key expression,
//! feature `zenoh`), a set of links each to one fixed peer ([`LinkSet`]: a single-peer link
//! is a server with one fixed peer, id 0; a shared VE's per-user iceoryx2 services are one
//! link per user), or two of them side by side ([`Joined`]). Sealing per peer goes on top
//! ([`crate::SealedServer`]).
//!
//! A host reads for every peer through one server and sends each peer's frames with
//! [`PeerServer::send_to`]; the network emulation of what goes to each peer is the host's
//! ([`crate::emulator::DelayLine`]).

use std::time::Duration;

use crate::link::{Link, LinkError, LinkStats, Wait, spin_until};

/// A many-peer transport endpoint; see the module docs.
pub trait PeerServer: std::fmt::Debug {
    /// Copies the next waiting frame into `buf`: `Some((peer id, length))`, or `None` when
    /// nothing is waiting. Never blocks.
    fn try_recv_from(&mut self, buf: &mut [u8]) -> Result<Option<(u64, usize)>, LinkError>;

    /// Like [`PeerServer::try_recv_from`] but waits up to `timeout`, asleep in the kernel
    /// ([`Wait::Block`]).
    fn recv_timeout_from(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<Option<(u64, usize)>, LinkError>;

    /// Like [`PeerServer::recv_timeout_from`], waiting as `wait` says (as
    /// [`Link::recv_wait`]: polling, asleep, or first the one and then the other).
    fn recv_wait_from(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
        wait: Wait,
    ) -> Result<Option<(u64, usize)>, LinkError> {
        match wait {
            Wait::Spin => spin_until(timeout, || self.try_recv_from(buf)),
            Wait::Block => self.recv_timeout_from(buf, timeout),
            Wait::SpinThenBlock(spin) => {
                if let Some(got) = spin_until(spin.min(timeout), || self.try_recv_from(buf))? {
                    return Ok(Some(got));
                }
                match timeout.checked_sub(spin) {
                    Some(left) if !left.is_zero() => self.recv_timeout_from(buf, left),
                    _ => Ok(None),
                }
            }
        }
    }

    /// Sends `frame` to peer `id` (an error if the server no longer knows it).
    fn send_to(&mut self, id: u64, frame: &[u8]) -> Result<(), LinkError>;

    /// Whether peer `id` is still in the server's table.
    fn knows(&self, id: u64) -> bool;

    /// The id of the `i`-th peer that is fixed from the start (a [`LinkSet`]'s link `i`, the
    /// one peer of a single-peer link), if there is one: a peer that can only ever be the one
    /// at the other end of its own link. A server that learns its peers as they speak has
    /// none.
    fn fixed_peer(&self, i: usize) -> Option<u64> {
        let _ = i;
        None
    }

    /// The server's own counters (what it read and sent).
    fn stats(&self) -> LinkStats;

    /// The transport's name in reports: `udp`, `shm`, `zenoh`, `custom`.
    fn transport(&self) -> &'static str;

    /// The session is ending ([`Link::closing`]): what is queued still goes out, nothing new
    /// starts.
    fn closing(&mut self) {}
}

impl<S: PeerServer + ?Sized> PeerServer for Box<S> {
    fn try_recv_from(&mut self, buf: &mut [u8]) -> Result<Option<(u64, usize)>, LinkError> {
        (**self).try_recv_from(buf)
    }

    fn recv_timeout_from(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<Option<(u64, usize)>, LinkError> {
        (**self).recv_timeout_from(buf, timeout)
    }

    fn recv_wait_from(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
        wait: Wait,
    ) -> Result<Option<(u64, usize)>, LinkError> {
        (**self).recv_wait_from(buf, timeout, wait)
    }

    fn send_to(&mut self, id: u64, frame: &[u8]) -> Result<(), LinkError> {
        (**self).send_to(id, frame)
    }

    fn knows(&self, id: u64) -> bool {
        (**self).knows(id)
    }

    fn fixed_peer(&self, i: usize) -> Option<u64> {
        (**self).fixed_peer(i)
    }

    fn stats(&self) -> LinkStats {
        (**self).stats()
    }

    fn transport(&self) -> &'static str {
        (**self).transport()
    }

    fn closing(&mut self) {
        (**self).closing()
    }
}

/// Links, each to one fixed peer: link `i` is peer `i` ([`PeerServer::fixed_peer`]). One link
/// is a single-peer link seen as a server (what a device, or a VE with one user over one
/// link, runs over); several are a shared VE's per-user links (user i's iceoryx2 service).
///
/// With one link every call is the link's own, waits included. With several, receiving
/// takes turns over the links, a link whose peer end is gone
/// ([`LinkError::Disconnected`]) is passed over, and a wait that sleeps ([`Wait::Block`])
/// sleeps on link 0 alone: the others are read by the next [`PeerServer::try_recv_from`],
/// which a host calls at every tick.
pub struct LinkSet<L> {
    links: Vec<L>,
    /// Where the next receive looks first.
    next: usize,
    transport: &'static str,
}

impl<L> std::fmt::Debug for LinkSet<L> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LinkSet")
            .field("links", &self.links.len())
            .field("transport", &self.transport)
            .finish_non_exhaustive()
    }
}

impl<L: Link> LinkSet<L> {
    /// One link (peer 0) of transport `transport` (`udp`, `shm`, …).
    pub fn one(link: L, transport: &'static str) -> Self {
        Self::new(vec![link], transport)
    }

    /// Link `i` of `links` is peer `i`.
    pub fn new(links: Vec<L>, transport: &'static str) -> Self {
        Self { links, next: 0, transport }
    }

    /// Link `i`.
    pub fn link(&self, i: usize) -> Option<&L> {
        self.links.get(i)
    }

    /// How many links.
    pub fn len(&self) -> usize {
        self.links.len()
    }

    /// Whether there is none.
    pub fn is_empty(&self) -> bool {
        self.links.is_empty()
    }
}

impl<L: Link> PeerServer for LinkSet<L> {
    fn try_recv_from(&mut self, buf: &mut [u8]) -> Result<Option<(u64, usize)>, LinkError> {
        if let [link] = self.links.as_mut_slice() {
            return Ok(link.try_recv(buf)?.map(|n| (0, n)));
        }
        let k = self.links.len();
        for j in 0..k {
            let i = (self.next + j) % k;
            match self.links[i].try_recv(buf) {
                Ok(Some(n)) => {
                    self.next = (i + 1) % k;
                    return Ok(Some((i as u64, n)));
                }
                Ok(None) | Err(LinkError::Disconnected) => {}
                Err(e) => return Err(e),
            }
        }
        Ok(None)
    }

    fn recv_timeout_from(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<Option<(u64, usize)>, LinkError> {
        self.recv_wait_from(buf, timeout, Wait::Block)
    }

    fn recv_wait_from(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
        wait: Wait,
    ) -> Result<Option<(u64, usize)>, LinkError> {
        match self.links.as_mut_slice() {
            [] => {
                std::thread::sleep(timeout.min(Duration::from_secs(1)));
                Ok(None)
            }
            [link] => Ok(link.recv_wait(buf, timeout, wait)?.map(|n| (0, n))),
            _ => {
                if let Some(got) = self.try_recv_from(buf)? {
                    return Ok(Some(got));
                }
                let spin = match wait {
                    Wait::Spin => timeout,
                    Wait::Block => Duration::ZERO,
                    Wait::SpinThenBlock(spin) => spin.min(timeout),
                };
                if let Some(got) = spin_until(spin, || self.try_recv_from(buf))? {
                    return Ok(Some(got));
                }
                match timeout.checked_sub(spin) {
                    Some(left) if !left.is_zero() => match self.links[0].recv_timeout(buf, left) {
                        Ok(got) => Ok(got.map(|n| (0, n))),
                        Err(LinkError::Disconnected) => Ok(None),
                        Err(e) => Err(e),
                    },
                    _ => Ok(None),
                }
            }
        }
    }

    fn send_to(&mut self, id: u64, frame: &[u8]) -> Result<(), LinkError> {
        let link = usize::try_from(id).ok().and_then(|i| self.links.get_mut(i));
        link.ok_or(LinkError::Disconnected)?.send(frame)
    }

    fn knows(&self, id: u64) -> bool {
        usize::try_from(id).is_ok_and(|i| i < self.links.len())
    }

    fn fixed_peer(&self, i: usize) -> Option<u64> {
        (i < self.links.len()).then_some(i as u64)
    }

    /// The one link's counters; several links' added up (authenticated only if every one is).
    fn stats(&self) -> LinkStats {
        let mut links = self.links.iter().map(Link::stats);
        let first = links.next().unwrap_or_default();
        links.fold(first, LinkStats::plus)
    }

    fn transport(&self) -> &'static str {
        self.transport
    }

    fn closing(&mut self) {
        self.links.iter_mut().for_each(Link::closing);
    }
}

/// Two servers side by side (a shared VE's UDP socket and its users' iceoryx2 services): the
/// first one's peer ids as they are, the second one's from [`Joined::SECOND`] on. Receiving
/// takes turns between them; a wait that sleeps sleeps on the first alone (the second is
/// read by the next [`PeerServer::try_recv_from`], which a host calls at every tick).
#[derive(Debug)]
pub struct Joined<A, B> {
    first: A,
    second: B,
    /// The second is looked at first next time.
    second_next: bool,
}

impl<A: PeerServer, B: PeerServer> Joined<A, B> {
    /// The second server's peer ids start here (the first's count up from 0, never near it).
    pub const SECOND: u64 = 1 << 63;

    /// `first` and `second` as one server.
    pub fn new(first: A, second: B) -> Self {
        Self { first, second, second_next: false }
    }

    fn from_second(got: Option<(u64, usize)>) -> Option<(u64, usize)> {
        got.map(|(id, n)| (id | Self::SECOND, n))
    }
}

impl<A: PeerServer, B: PeerServer> PeerServer for Joined<A, B> {
    fn try_recv_from(&mut self, buf: &mut [u8]) -> Result<Option<(u64, usize)>, LinkError> {
        self.second_next = !self.second_next;
        if self.second_next {
            if let Some(got) = self.second.try_recv_from(buf)? {
                return Ok(Self::from_second(Some(got)));
            }
            self.first.try_recv_from(buf)
        } else {
            if let Some(got) = self.first.try_recv_from(buf)? {
                return Ok(Some(got));
            }
            Ok(Self::from_second(self.second.try_recv_from(buf)?))
        }
    }

    fn recv_timeout_from(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<Option<(u64, usize)>, LinkError> {
        if let Some(got) = self.second.try_recv_from(buf)? {
            return Ok(Self::from_second(Some(got)));
        }
        self.first.recv_timeout_from(buf, timeout)
    }

    fn send_to(&mut self, id: u64, frame: &[u8]) -> Result<(), LinkError> {
        if id & Self::SECOND != 0 {
            self.second.send_to(id & !Self::SECOND, frame)
        } else {
            self.first.send_to(id, frame)
        }
    }

    fn knows(&self, id: u64) -> bool {
        if id & Self::SECOND != 0 {
            self.second.knows(id & !Self::SECOND)
        } else {
            self.first.knows(id)
        }
    }

    /// The first server's fixed peers, then the second's.
    fn fixed_peer(&self, i: usize) -> Option<u64> {
        self.first.fixed_peer(i).or_else(|| {
            let before = (0..).take_while(|&j| self.first.fixed_peer(j).is_some()).count();
            self.second.fixed_peer(i - before).map(|id| id | Self::SECOND)
        })
    }

    /// The first server's counters (the second's are its own peers').
    fn stats(&self) -> LinkStats {
        self.first.stats()
    }

    fn transport(&self) -> &'static str {
        self.first.transport()
    }

    fn closing(&mut self) {
        self.first.closing();
        self.second.closing();
    }
}

impl PeerServer for crate::UdpServer {
    fn try_recv_from(&mut self, buf: &mut [u8]) -> Result<Option<(u64, usize)>, LinkError> {
        crate::UdpServer::try_recv_from(self, buf)
    }

    fn recv_timeout_from(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<Option<(u64, usize)>, LinkError> {
        crate::UdpServer::recv_timeout_from(self, buf, timeout)
    }

    fn send_to(&mut self, id: u64, frame: &[u8]) -> Result<(), LinkError> {
        crate::UdpServer::send_to(self, id, frame)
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
