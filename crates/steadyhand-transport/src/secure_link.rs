//! [`SecureLink`]: any [`Link`] through a [`SecureChannel`], so that every frame on the wire is
//! sealed and every frame handed up authenticated.
//!
//! The link drives the channel's timers itself on every call (it has a [`Clock`]): the first
//! `send` or `try_recv` of an initiator starts the handshake, pending handshake messages go out
//! whenever the link is used, and a frame offered before the handshake finished is dropped and
//! counted (`dropped_before_handshake`), as a datagram lost on the way would be — the session
//! protocol above repeats what matters. A refused handshake fails the call with
//! [`LinkError::Secure`] (not transient: the keys are wrong). After [`Link::closing`] the
//! timers stop: no retry, no new handshake; frames still go out under the keys there are.

use std::time::{Duration, Instant};

use crate::clock::{Clock, MonotonicClock};
use crate::link::{Link, LinkError, LinkStats, MAX_FRAME_LEN};
use crate::secure::{SEAL_OVERHEAD, SecureChannel, SecureStats};

/// Most datagrams one receive opens looking for a data frame (handshake messages and forged
/// datagrams in between are handled and dropped), so a flood costs a bounded time.
pub const MAX_OPEN_PER_RECV: usize = 64;

/// A link whose frames are sealed by a [`SecureChannel`]; see the module docs.
pub struct SecureLink<L: Link, C: Clock = MonotonicClock> {
    inner: L,
    channel: SecureChannel,
    clock: C,
    rx: [u8; MAX_FRAME_LEN],
    tx: [u8; MAX_FRAME_LEN],
    dropped_before_handshake: u64,
    /// [`Link::closing`] was called: the channel's timers no longer run.
    closing: bool,
}

impl<L: Link, C: Clock> std::fmt::Debug for SecureLink<L, C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SecureLink").field("channel", &self.channel).finish_non_exhaustive()
    }
}

impl<L: Link> SecureLink<L, MonotonicClock> {
    /// Seals what goes over `inner` with `channel`, timed by a clock started now.
    pub fn new(inner: L, channel: SecureChannel) -> Self {
        Self::with_clock(inner, channel, MonotonicClock::new())
    }
}

impl<L: Link, C: Clock> SecureLink<L, C> {
    /// Seals what goes over `inner` with `channel`, timed by `clock`.
    pub fn with_clock(inner: L, channel: SecureChannel, clock: C) -> Self {
        Self {
            inner,
            channel,
            clock,
            rx: [0; MAX_FRAME_LEN],
            tx: [0; MAX_FRAME_LEN],
            dropped_before_handshake: 0,
            closing: false,
        }
    }

    /// The channel (handshake state, counters, the peer's key).
    pub fn channel(&self) -> &SecureChannel {
        &self.channel
    }

    /// The channel's counters.
    pub fn secure_stats(&self) -> SecureStats {
        self.channel.stats()
    }

    /// Frames offered before the handshake finished (dropped).
    pub fn dropped_before_handshake(&self) -> u64 {
        self.dropped_before_handshake
    }

    /// The wrapped link.
    pub fn inner(&self) -> &L {
        &self.inner
    }

    /// Runs the channel's timers (until [`Link::closing`]) and sends what it wants sent.
    fn pump(&mut self) -> Result<(), LinkError> {
        if !self.closing {
            self.channel.poll(self.clock.now())?;
        }
        self.flush()
    }

    /// Sends the handshake datagrams the channel has queued.
    fn flush(&mut self) -> Result<(), LinkError> {
        while let Some(datagram) = self.channel.poll_transmit() {
            match self.inner.send(&datagram) {
                // A lost handshake message is repeated by the timers.
                Err(e) if e.is_transient() => {}
                other => other?,
            }
        }
        Ok(())
    }

    /// Up to [`MAX_OPEN_PER_RECV`] datagrams from `recv`, until one opens as a frame.
    fn receive(
        &mut self,
        buf: &mut [u8],
        mut recv: impl FnMut(&mut L, &mut [u8]) -> Result<Option<usize>, LinkError>,
    ) -> Result<Option<usize>, LinkError> {
        self.pump()?;
        for _ in 0..MAX_OPEN_PER_RECV {
            let Some(n) = recv(&mut self.inner, &mut self.rx)? else { return Ok(None) };
            let opened = self.channel.handle_datagram(self.clock.now(), &self.rx[..n], buf);
            // (An answer to a handshake message goes out at once; the timers ran above.)
            self.flush()?;
            if let Some(len) = opened? {
                return Ok(Some(len));
            }
        }
        Ok(None)
    }
}

impl<L: Link, C: Clock> Link for SecureLink<L, C> {
    fn send(&mut self, frame: &[u8]) -> Result<(), LinkError> {
        self.pump()?;
        if frame.len() + SEAL_OVERHEAD > MAX_FRAME_LEN {
            return Err(LinkError::FrameTooLarge {
                len: frame.len(),
                max: MAX_FRAME_LEN - SEAL_OVERHEAD,
            });
        }
        if !self.channel.is_established() {
            self.dropped_before_handshake += 1;
            return Ok(());
        }
        let n = self.channel.seal(frame, &mut self.tx)?;
        self.inner.send(&self.tx[..n])
    }

    fn try_recv(&mut self, buf: &mut [u8]) -> Result<Option<usize>, LinkError> {
        self.receive(buf, |inner, rx| inner.try_recv(rx))
    }

    fn recv_timeout(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<Option<usize>, LinkError> {
        let deadline = Instant::now().checked_add(timeout);
        loop {
            let left = deadline.map_or(timeout, |d| d.saturating_duration_since(Instant::now()));
            // At most a handshake retry at a time, so the timers keep running while waiting.
            let wait = left.min(crate::secure::HANDSHAKE_RETRY);
            if let Some(n) = self.receive(buf, |inner, rx| inner.recv_timeout(rx, wait))? {
                return Ok(Some(n));
            }
            if left.is_zero() || deadline.is_some_and(|d| Instant::now() >= d) {
                return Ok(None);
            }
        }
    }

    fn stats(&self) -> LinkStats {
        self.inner.stats().sealed_by(self.channel.stats())
    }

    fn closing(&mut self) {
        self.closing = true;
        self.inner.closing();
    }
}
