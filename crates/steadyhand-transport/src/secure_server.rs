//! [`SecureServer`]: the responder side of [`SecureChannel`] for a VE that serves several
//! devices over one socket (a shared scene): one channel per device address (the
//! [`crate::UdpServer`]'s peer id), all answering the same list of authorised device keys and
//! sharing one [`HandshakeBook`], so that a first message captured at one address and played
//! back from another starts nothing.
//!
//! Sans-IO like the channel: datagrams go in with [`SecureServer::handle_datagram`] (the
//! opened frame comes out), handshake datagrams come out of [`SecureServer::poll_transmit`]
//! with the peer to send them to, and [`SecureServer::seal`] seals a frame for one peer where
//! it leaves (after the emulator, as a single device's [`crate::SecureLink`] does).
//! [`SealedServer`] is any [`PeerServer`] through it: what it hands up opened, what it sends
//! sealed.
//!
//! A channel is kept only once its handshake completed: a datagram from an address without
//! one is looked at only if it is a first message, in a channel made for it and dropped
//! unless the handshake succeeds. A flood from forged addresses therefore costs one
//! Diffie-Hellman per first message and holds no memory; Rejects go out at most once per
//! [`HANDSHAKE_RETRY`] in all. At most `max_channels` channels are kept; a new one replaces
//! the one heard from longest ago.

use std::collections::VecDeque;
use std::time::Duration;

use crate::clock::{Clock, MonotonicClock};
use crate::link::{LinkError, LinkStats, MAX_FRAME_LEN, Wait};
use crate::peer_server::PeerServer;
use crate::secure::{
    HANDSHAKE_RETRY, HandshakeBook, INIT, REJECT, Role, SEAL_OVERHEAD, SecureChannel, SecureConfig,
    SecureError, SecureStats,
};
use crate::secure_link::MAX_OPEN_PER_RECV;

/// The responder for many devices; see the module docs.
pub struct SecureServer {
    config: SecureConfig,
    book: HandshakeBook,
    channels: Vec<(u64, SecureChannel)>,
    max_channels: usize,
    outbox: VecDeque<(u64, Vec<u8>)>,
    last_reject: Option<Duration>,
    /// Counters of channels no longer kept (and of first messages that made none).
    retired: SecureStats,
}

impl std::fmt::Debug for SecureServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SecureServer")
            .field("channels", &self.channels.len())
            .field("stats", &self.stats())
            .finish_non_exhaustive()
    }
}

impl SecureServer {
    /// A server answering the devices `config` authorises (`Role::Responder`), keeping at
    /// most `max_channels` (at least 1) device channels.
    pub fn new(config: SecureConfig, max_channels: usize) -> Result<Self, SecureError> {
        if !matches!(config.role, Role::Responder { .. }) {
            return Err(SecureError::Noise(
                "a secure server answers devices: it needs a responder's configuration".into(),
            ));
        }
        // Fails on a bad key now rather than at the first datagram.
        SecureChannel::new(config.clone())?;
        Ok(Self {
            config,
            book: HandshakeBook::default(),
            channels: Vec::new(),
            max_channels: max_channels.max(1),
            outbox: VecDeque::new(),
            last_reject: None,
            retired: SecureStats::default(),
        })
    }

    /// A datagram from peer `peer` at `now`: `Some(n)` when it was a data frame that opened
    /// (the frame is `out[..n]`), `None` for a handshake message or anything dropped (and
    /// counted).
    pub fn handle_datagram(
        &mut self,
        now: Duration,
        peer: u64,
        datagram: &[u8],
        out: &mut [u8],
    ) -> Option<usize> {
        if let Some(i) = self.channels.iter().position(|(id, _)| *id == peer) {
            let c = &mut self.channels[i].1;
            // A responder's channel fails on nothing it is sent.
            let opened = c.handle_datagram_with(now, datagram, out, &mut self.book).ok().flatten();
            let mut transmits = Vec::new();
            while let Some(datagram) = c.poll_transmit() {
                transmits.push(datagram);
            }
            for datagram in transmits {
                self.queue_transmit(peer, datagram, now);
            }
            return opened;
        }
        if datagram.first() != Some(&INIT) {
            self.retired.dropped_unauthenticated += 1;
            return None;
        }
        let Ok(mut c) = SecureChannel::new(self.config.clone()) else { return None };
        let _ = c.handle_datagram_with(now, datagram, out, &mut self.book);
        self.take_transmits(peer, &mut c, now);
        if c.is_established() {
            self.keep(peer, c);
        } else {
            self.retired += c.stats();
        }
        None
    }

    /// Moves what `channel` (peer `peer`'s) wants sent to the outbox.
    fn take_transmits(&mut self, peer: u64, channel: &mut SecureChannel, now: Duration) {
        while let Some(datagram) = channel.poll_transmit() {
            self.queue_transmit(peer, datagram, now);
        }
    }

    /// Queues a handshake datagram for `peer`, Rejects rate-limited.
    fn queue_transmit(&mut self, peer: u64, datagram: Vec<u8>, now: Duration) {
        if datagram.first() == Some(&REJECT) {
            if self.last_reject.is_some_and(|t| now.saturating_sub(t) < HANDSHAKE_RETRY) {
                return;
            }
            self.last_reject = Some(now);
        }
        self.outbox.push_back((peer, datagram));
    }

    fn keep(&mut self, peer: u64, channel: SecureChannel) {
        if self.channels.len() >= self.max_channels {
            let oldest = self
                .channels
                .iter()
                .enumerate()
                .min_by_key(|(_, (_, c))| c.last_heard())
                .map(|(i, _)| i);
            if let Some(i) = oldest {
                let (_, old) = self.channels.swap_remove(i);
                self.retired += old.stats();
            }
        }
        self.channels.push((peer, channel));
    }

    /// The next handshake datagram to send, and the peer it goes to.
    pub fn poll_transmit(&mut self) -> Option<(u64, Vec<u8>)> {
        self.outbox.pop_front()
    }

    /// Seals `frame` for peer `peer` into `out` (its length), with that peer's channel once
    /// its handshake completed; `None` for a peer without one.
    pub fn seal(
        &mut self,
        peer: u64,
        frame: &[u8],
        out: &mut [u8],
    ) -> Option<Result<usize, SecureError>> {
        let (_, channel) = self.channels.iter_mut().find(|(id, _)| *id == peer)?;
        Some(channel.seal(frame, out))
    }

    /// Whether peer `peer` has a channel (its handshake completed).
    pub fn has_channel(&self, peer: u64) -> bool {
        self.channels.iter().any(|(id, _)| *id == peer)
    }

    /// The static key peer `peer` authenticated with.
    pub fn peer_key(&self, peer: u64) -> Option<[u8; crate::secure::KEY_LEN]> {
        self.channels.iter().find(|(id, _)| *id == peer).and_then(|(_, c)| c.peer_key())
    }

    /// Forgets the channels of peers `keep` says no (e.g. addresses the socket forgot).
    pub fn retain(&mut self, mut keep: impl FnMut(u64) -> bool) {
        let mut retired = SecureStats::default();
        self.channels.retain(|(id, c)| {
            let kept = keep(*id);
            if !kept {
                retired += c.stats();
            }
            kept
        });
        self.retired += retired;
    }

    /// Channels kept (devices with a completed handshake).
    pub fn channels(&self) -> usize {
        self.channels.len()
    }

    /// Every channel's counters added up, with those of channels no longer kept.
    pub fn stats(&self) -> SecureStats {
        let mut s = self.retired;
        for (_, c) in &self.channels {
            s += c.stats();
        }
        s
    }
}

/// A [`PeerServer`] through a [`SecureServer`]: every datagram that arrives is opened (the
/// handshakes answered at once, what does not authenticate dropped and counted), and every
/// frame sent is sealed for its peer as it leaves. Sending to a peer without a channel yet
/// is [`LinkError::Disconnected`], as to a peer that is gone: nothing goes out clear. One
/// receive opens at most [`MAX_OPEN_PER_RECV`] datagrams looking for a frame (as a
/// [`crate::SecureLink`] does), so a flood costs a bounded time. A channel is kept only while
/// the server beneath still knows its peer (an address its table forgot loses its channel
/// when the next one is made).
pub struct SealedServer<S: PeerServer, C: Clock = MonotonicClock> {
    inner: S,
    secure: SecureServer,
    clock: C,
    rx: [u8; MAX_FRAME_LEN],
    tx: [u8; MAX_FRAME_LEN],
}

impl<S: PeerServer, C: Clock> std::fmt::Debug for SealedServer<S, C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SealedServer")
            .field("inner", &self.inner)
            .field("secure", &self.secure)
            .finish_non_exhaustive()
    }
}

impl<S: PeerServer> SealedServer<S> {
    /// `inner` sealed by `secure`, its handshakes timed by a clock started now.
    pub fn new(inner: S, secure: SecureServer) -> Self {
        Self::with_clock(inner, secure, MonotonicClock::new())
    }
}

impl<S: PeerServer, C: Clock> SealedServer<S, C> {
    /// `inner` sealed by `secure`, its handshakes timed by `clock`.
    pub fn with_clock(inner: S, secure: SecureServer, clock: C) -> Self {
        Self { inner, secure, clock, rx: [0; MAX_FRAME_LEN], tx: [0; MAX_FRAME_LEN] }
    }

    /// The secure server (its channels and counters).
    pub fn secure(&self) -> &SecureServer {
        &self.secure
    }

    /// The server beneath.
    pub fn inner(&self) -> &S {
        &self.inner
    }

    /// Opens what `recv` hands up, until a frame opens or [`MAX_OPEN_PER_RECV`] did not.
    fn open(
        &mut self,
        buf: &mut [u8],
        mut recv: impl FnMut(&mut S, &mut [u8]) -> Result<Option<(u64, usize)>, LinkError>,
    ) -> Result<Option<(u64, usize)>, LinkError> {
        for _ in 0..MAX_OPEN_PER_RECV {
            let Some((peer, n)) = recv(&mut self.inner, &mut self.rx)? else { return Ok(None) };
            let channels = self.secure.channels();
            let opened = self.secure.handle_datagram(self.clock.now(), peer, &self.rx[..n], buf);
            while let Some((to, datagram)) = self.secure.poll_transmit() {
                // A lost answer is asked for again by the device's retries.
                let _ = self.inner.send_to(to, &datagram);
            }
            if self.secure.channels() > channels {
                let inner = &self.inner;
                self.secure.retain(|id| inner.knows(id));
            }
            if let Some(m) = opened {
                return Ok(Some((peer, m)));
            }
        }
        Ok(None)
    }
}

impl<S: PeerServer, C: Clock> PeerServer for SealedServer<S, C> {
    fn try_recv_from(&mut self, buf: &mut [u8]) -> Result<Option<(u64, usize)>, LinkError> {
        self.open(buf, |inner, rx| inner.try_recv_from(rx))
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
        let deadline = crate::link::deadline_after(timeout);
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if let Some(got) = self.open(buf, |inner, rx| inner.recv_wait_from(rx, left, wait))? {
                return Ok(Some(got));
            }
            if left.is_zero() || std::time::Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }

    fn send_to(&mut self, id: u64, frame: &[u8]) -> Result<(), LinkError> {
        if frame.len() + SEAL_OVERHEAD > MAX_FRAME_LEN {
            return Err(LinkError::FrameTooLarge {
                len: frame.len(),
                max: MAX_FRAME_LEN - SEAL_OVERHEAD,
            });
        }
        match self.secure.seal(id, frame, &mut self.tx) {
            Some(Ok(n)) => self.inner.send_to(id, &self.tx[..n]),
            Some(Err(e)) => Err(e.into()),
            None => Err(LinkError::Disconnected),
        }
    }

    fn knows(&self, id: u64) -> bool {
        self.inner.knows(id)
    }

    fn fixed_peer(&self, i: usize) -> Option<u64> {
        self.inner.fixed_peer(i)
    }

    /// The server beneath's counters with the secure server's (handshakes, frames that did
    /// not authenticate, handshakes refused).
    fn stats(&self) -> LinkStats {
        self.inner.stats().sealed_by(self.secure.stats())
    }

    fn transport(&self) -> &'static str {
        self.inner.transport()
    }

    fn closing(&mut self) {
        self.inner.closing()
    }
}
