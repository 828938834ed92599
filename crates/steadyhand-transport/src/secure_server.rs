//! [`SecureServer`]: the responder side of [`SecureChannel`] for a VE that serves several
//! devices over one socket (a shared scene): one channel per device address (the
//! [`crate::UdpServer`]'s peer id), all answering the same list of authorised device keys and
//! sharing one [`HandshakeBook`], so that a first message captured at one address and played
//! back from another starts nothing.
//!
//! Sans-IO like the channel: datagrams go in with [`SecureServer::handle_datagram`] (the
//! opened frame comes out), handshake datagrams come out of [`SecureServer::poll_transmit`]
//! with the peer to send them to, and [`SecureServer::sealer`] gives the sending side of a
//! peer's channel, to seal that peer's frames where they leave (after the emulator, as a
//! single device's [`crate::SecureLink`] does).
//!
//! A channel is kept only once its handshake completed: a datagram from an address without
//! one is looked at only if it is a first message, in a channel made for it and dropped
//! unless the handshake succeeds. A flood from forged addresses therefore costs one
//! Diffie-Hellman per first message and holds no memory; Rejects go out at most once per
//! [`HANDSHAKE_RETRY`] in all. At most `max_channels` channels are kept; a new one replaces
//! the one heard from longest ago.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use crate::link::{Link, LinkError, LinkStats, MAX_FRAME_LEN};
use crate::secure::{
    HANDSHAKE_RETRY, HandshakeBook, INIT, REJECT, Role, SEAL_OVERHEAD, SecureChannel, SecureConfig,
    SecureError, SecureStats,
};

/// One device address's channel, shared with the link that seals what goes to it.
pub type SharedChannel = Arc<Mutex<SecureChannel>>;

/// The responder for many devices; see the module docs.
pub struct SecureServer {
    config: SecureConfig,
    book: HandshakeBook,
    channels: Vec<(u64, SharedChannel)>,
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

fn lock(channel: &SharedChannel) -> MutexGuard<'_, SecureChannel> {
    // A panic elsewhere while sealing leaves the channel as consistent as before it.
    channel.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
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
        if let Some((_, channel)) = self.channels.iter().find(|(id, _)| *id == peer) {
            let channel = Arc::clone(channel);
            let mut c = lock(&channel);
            // A responder's channel fails on nothing it is sent.
            let opened = c.handle_datagram_with(now, datagram, out, &mut self.book).ok().flatten();
            self.take_transmits(peer, &mut c, now);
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

    /// Moves what `channel` (peer `peer`'s) wants sent to the outbox, Rejects rate-limited.
    fn take_transmits(&mut self, peer: u64, channel: &mut SecureChannel, now: Duration) {
        while let Some(datagram) = channel.poll_transmit() {
            if datagram.first() == Some(&REJECT) {
                if self.last_reject.is_some_and(|t| now.saturating_sub(t) < HANDSHAKE_RETRY) {
                    continue;
                }
                self.last_reject = Some(now);
            }
            self.outbox.push_back((peer, datagram));
        }
    }

    fn keep(&mut self, peer: u64, channel: SecureChannel) {
        if self.channels.len() >= self.max_channels {
            let oldest = self
                .channels
                .iter()
                .enumerate()
                .min_by_key(|(_, (_, c))| lock(c).last_heard())
                .map(|(i, _)| i);
            if let Some(i) = oldest {
                let (_, old) = self.channels.swap_remove(i);
                self.retired += lock(&old).stats();
            }
        }
        self.channels.push((peer, Arc::new(Mutex::new(channel))));
    }

    /// The next handshake datagram to send, and the peer it goes to.
    pub fn poll_transmit(&mut self) -> Option<(u64, Vec<u8>)> {
        self.outbox.pop_front()
    }

    /// Peer `peer`'s channel, once its handshake completed: what seals frames to it.
    pub fn sealer(&self, peer: u64) -> Option<SharedChannel> {
        self.channels.iter().find(|(id, _)| *id == peer).map(|(_, c)| Arc::clone(c))
    }

    /// The static key peer `peer` authenticated with.
    pub fn peer_key(&self, peer: u64) -> Option<[u8; crate::secure::KEY_LEN]> {
        self.sealer(peer).and_then(|c| lock(&c).peer_key())
    }

    /// Forgets the channels of peers `keep` says no (e.g. addresses the socket forgot).
    pub fn retain(&mut self, mut keep: impl FnMut(u64) -> bool) {
        let mut retired = SecureStats::default();
        self.channels.retain(|(id, c)| {
            let kept = keep(*id);
            if !kept {
                retired += lock(c).stats();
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
            s += lock(c).stats();
        }
        s
    }
}

/// A [`Link`] that seals every frame with a peer's [`SharedChannel`] before `inner` sends it;
/// it receives nothing (the server opens what arrives). Frames offered while the channel has
/// no session are dropped and counted in [`LinkStats::send_errors`].
pub struct SealingLink<L: Link> {
    inner: L,
    channel: SharedChannel,
    tx: [u8; MAX_FRAME_LEN],
    unsealed: u64,
}

impl<L: Link> std::fmt::Debug for SealingLink<L> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SealingLink").finish_non_exhaustive()
    }
}

impl<L: Link> SealingLink<L> {
    /// Seals what goes over `inner` with `channel`.
    pub fn new(inner: L, channel: SharedChannel) -> Self {
        Self { inner, channel, tx: [0; MAX_FRAME_LEN], unsealed: 0 }
    }
}

impl<L: Link> Link for SealingLink<L> {
    fn send(&mut self, frame: &[u8]) -> Result<(), LinkError> {
        if frame.len() + SEAL_OVERHEAD > MAX_FRAME_LEN {
            return Err(LinkError::FrameTooLarge {
                len: frame.len(),
                max: MAX_FRAME_LEN - SEAL_OVERHEAD,
            });
        }
        let sealed = lock(&self.channel).seal(frame, &mut self.tx);
        match sealed {
            Ok(n) => self.inner.send(&self.tx[..n]),
            Err(_) => {
                self.unsealed += 1;
                Ok(())
            }
        }
    }

    fn try_recv(&mut self, _buf: &mut [u8]) -> Result<Option<usize>, LinkError> {
        Ok(None)
    }

    fn recv_timeout(
        &mut self,
        _buf: &mut [u8],
        _timeout: Duration,
    ) -> Result<Option<usize>, LinkError> {
        Ok(None)
    }

    fn closing(&mut self) {
        self.inner.closing()
    }

    fn stats(&self) -> LinkStats {
        let s = self.inner.stats();
        LinkStats { send_errors: s.send_errors + self.unsealed, ..s }
    }
}
