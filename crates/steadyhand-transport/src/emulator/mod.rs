//! The network emulator: frames delayed, jittered, lost and duplicated in user space, on the
//! **send** side.
//!
//! [`DelayLine`] is the emulated network of one direction as a state machine with no link and
//! no clock: [`DelayLine::send`] decides a frame's fate from the seeded model
//! ([`EmulatorConfig`]) at an explicit `now` and, unless it is lost, copies it into a
//! preallocated slot with a due time `now + τ(now) + jitter`, tagged with the peer it is for;
//! [`DelayLine::poll`] hands every frame due by `now` to a `deliver` function, in due-time
//! order (ties in send order), so jitter larger than the send spacing reorders frames and a
//! constant or causal delay never does. A host keeps one line per peer it sends to (a shared
//! VE: each user's τ2ᵢ) and delivers through its transport.
//!
//! [`Emulated`] is a [`Link`] wrapper around one line: it reads the time from an injected
//! [`Clock`] (τ is evaluated at the clock's reading, so a [`MonotonicClock`] gives profile time
//! zero at its creation), hands due frames to the wrapped link on every `send`, `try_recv`,
//! `recv_timeout` and [`Emulated::poll`] call, and passes receiving straight through.
//!
//! A [transparent](EmulatorConfig::is_transparent) configuration (no delay, jitter, loss or
//! duplication: what a node runs without `--delay`) takes a fast path: every frame goes
//! straight to `deliver`, with no copy, no slots and no clock read, and a transient refusal is
//! counted as for a held frame.
//!
//! To impair both directions, emulate the sending end of each direction (each end of a pair
//! sends one direction). Held frames live in a fixed number of slots
//! ([`EmulatorConfig::capacity`]) ordered by a binary heap allocated once; a frame that finds
//! every slot taken is dropped and counted in [`EmulatorStats::overflow_dropped`]. The
//! per-frame path does not allocate.
//!
//! A due frame that `deliver` refuses is gone and counted in
//! [`EmulatorStats::inner_send_errors`]. If the refusal is not transient
//! ([`LinkError::is_transient`]: e.g. permission denied for a broadcast address, an address
//! not available), the error is also returned by the next [`DelayLine::send`], so a link that
//! can never deliver is reported instead of looking like a silent peer.

mod config;
mod model;

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::time::Duration;

pub use config::{
    DEFAULT_CAPACITY, EmulatorConfig, EmulatorConfigError, Jitter, LIVE_CAPACITY, Loss,
    MAX_LIVE_DELAY, MAX_LIVE_JITTER,
};

use crate::clock::{Clock, MonotonicClock};
use crate::link::{Link, LinkError, LinkStats, MAX_FRAME_LEN, Wait, spin_until};
use model::Model;

/// What the emulator did, counted since creation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EmulatorStats {
    /// Frames given to [`Link::send`].
    pub sent: u64,
    /// Frames dropped by the loss model.
    pub lost: u64,
    /// Extra copies created by the duplication model.
    pub duplicated: u64,
    /// Frames (copies included) handed to the wrapped link successfully.
    pub delivered: u64,
    /// Delivered frames that were sent before a frame delivered earlier.
    pub reordered: u64,
    /// Frames (copies included) dropped because every slot was taken.
    pub overflow_dropped: u64,
    /// Due frames the wrapped link refused (e.g. would block); they are gone. A refusal
    /// that is not transient is also returned by the next [`Link::send`].
    pub inner_send_errors: u64,
    /// Frames held right now.
    pub held: u64,
    /// The most frames held at once.
    pub max_held: u64,
}

struct Slot {
    len: usize,
    /// Send index of the original frame (a copy shares it), for reorder counting.
    index: u64,
    /// The peer it is for.
    to: u64,
    bytes: [u8; MAX_FRAME_LEN],
}

/// The emulated network of one direction, without link or clock; see the module docs.
pub struct DelayLine {
    model: Model,
    /// Min-heap of (due ns, insertion order, slot).
    queue: BinaryHeap<Reverse<(u64, u64, usize)>>,
    slots: Vec<Slot>,
    free: Vec<usize>,
    next_order: u64,
    next_index: u64,
    /// Highest send index delivered so far plus one (0: none yet).
    delivered_up_to: u64,
    stats: EmulatorStats,
    /// The first non-transient error of `deliver` not yet returned by `send`.
    inner_error: Option<LinkError>,
    /// The configuration changes nothing: frames go straight through (module docs).
    transparent: bool,
}

impl std::fmt::Debug for DelayLine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DelayLine")
            .field("config", self.model.config())
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

fn nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

impl DelayLine {
    /// A line emulating `config`, validated; every slot is allocated now (none for a
    /// transparent configuration, which holds nothing).
    pub fn new(config: EmulatorConfig) -> Result<Self, EmulatorConfigError> {
        config.validate()?;
        let transparent = config.is_transparent();
        let capacity = if transparent { 0 } else { config.capacity };
        let slots = (0..capacity)
            .map(|_| Slot { len: 0, index: 0, to: 0, bytes: [0; MAX_FRAME_LEN] })
            .collect();
        Ok(DelayLine {
            model: Model::new(config),
            queue: BinaryHeap::with_capacity(capacity),
            slots,
            free: (0..capacity).rev().collect(),
            next_order: 0,
            next_index: 0,
            delivered_up_to: 0,
            stats: EmulatorStats::default(),
            inner_error: None,
            transparent,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &EmulatorConfig {
        self.model.config()
    }

    /// Whether frames go straight through ([`EmulatorConfig::is_transparent`]).
    pub fn is_transparent(&self) -> bool {
        self.transparent
    }

    /// The line's counters.
    pub fn stats(&self) -> EmulatorStats {
        self.stats
    }

    /// Frames held right now (not yet due).
    pub fn held(&self) -> usize {
        self.queue.len()
    }

    /// Profile time at which the next held frame is due, if any.
    pub fn next_due(&self) -> Option<Duration> {
        self.queue.peek().map(|Reverse((due, _, _))| Duration::from_nanos(*due))
    }

    /// The base delay τ(now) (s) of a frame sent at profile time `now` (without jitter).
    pub fn delay_at(&self, now: Duration) -> f64 {
        self.model.config().delay.at(now.as_secs_f64())
    }

    /// Emulates the network for `frame`, sent to peer `to` at profile time `now` (never fails
    /// for a lost or overflowing frame, like a real network), then delivers whatever is due.
    /// Fails with `deliver`'s error if delivering a frame (this one or an earlier one) met a
    /// non-transient error since the last call; `frame` itself was still taken in.
    pub fn send(
        &mut self,
        now: Duration,
        to: u64,
        frame: &[u8],
        mut deliver: impl FnMut(u64, &[u8]) -> Result<(), LinkError>,
    ) -> Result<(), LinkError> {
        if frame.len() > MAX_FRAME_LEN {
            return Err(LinkError::FrameTooLarge { len: frame.len(), max: MAX_FRAME_LEN });
        }
        self.stats.sent += 1;
        if self.transparent {
            return match deliver(to, frame) {
                Ok(()) => {
                    self.stats.delivered += 1;
                    Ok(())
                }
                Err(e) => {
                    self.stats.inner_send_errors += 1;
                    if e.is_transient() { Ok(()) } else { Err(e) }
                }
            };
        }
        let (now_ns, t) = (nanos(now), now.as_secs_f64());
        let index = self.next_index;
        self.next_index += 1;
        if self.model.lose() {
            self.stats.lost += 1;
        } else {
            let delay = self.model.delay(t);
            self.hold(frame, to, index, now_ns, delay);
            if self.model.duplicate() {
                self.stats.duplicated += 1;
                let delay = self.model.delay(t);
                self.hold(frame, to, index, now_ns, delay);
            }
        }
        self.poll(now, deliver);
        match self.inner_error.take() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    /// Hands every frame due by profile time `now` to `deliver` (with the peer it is for);
    /// returns how many were delivered.
    pub fn poll(
        &mut self,
        now: Duration,
        mut deliver: impl FnMut(u64, &[u8]) -> Result<(), LinkError>,
    ) -> usize {
        let now = nanos(now);
        let mut delivered = 0;
        while let Some(&Reverse((due, _, slot))) = self.queue.peek() {
            if due > now {
                break;
            }
            self.queue.pop();
            let s = &self.slots[slot];
            match deliver(s.to, &s.bytes[..s.len]) {
                Ok(()) => {
                    delivered += 1;
                    self.stats.delivered += 1;
                    if s.index + 1 < self.delivered_up_to {
                        self.stats.reordered += 1;
                    }
                    self.delivered_up_to = self.delivered_up_to.max(s.index + 1);
                }
                Err(e) => {
                    self.stats.inner_send_errors += 1;
                    if !e.is_transient() && self.inner_error.is_none() {
                        self.inner_error = Some(e);
                    }
                }
            }
            self.free.push(slot);
        }
        self.stats.held = self.queue.len() as u64;
        delivered
    }

    /// Holds one copy of `frame` for `to` until `now_ns + delay`.
    fn hold(&mut self, frame: &[u8], to: u64, index: u64, now_ns: u64, delay_s: f64) {
        let Some(slot) = self.free.pop() else {
            self.stats.overflow_dropped += 1;
            return;
        };
        let s = &mut self.slots[slot];
        s.len = frame.len();
        s.index = index;
        s.to = to;
        s.bytes[..frame.len()].copy_from_slice(frame);
        // delay_s is finite and ≥ 0; the cast saturates for absurdly long delays.
        let due = now_ns.saturating_add((delay_s * 1e9).round() as u64);
        self.queue.push(Reverse((due, self.next_order, slot)));
        self.next_order += 1;
        self.stats.held = self.queue.len() as u64;
        self.stats.max_held = self.stats.max_held.max(self.stats.held);
    }
}

/// A link whose sends go through an emulated network ([`DelayLine`] on an injected clock).
/// See the module docs.
pub struct Emulated<L: Link, C: Clock = MonotonicClock> {
    inner: L,
    clock: C,
    line: DelayLine,
}

impl<L: Link, C: Clock> std::fmt::Debug for Emulated<L, C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Emulated").field("line", &self.line).finish_non_exhaustive()
    }
}

impl<L: Link> Emulated<L, MonotonicClock> {
    /// Wraps `inner` with a [`MonotonicClock`] starting now.
    pub fn new(inner: L, config: EmulatorConfig) -> Result<Self, EmulatorConfigError> {
        Self::with_clock(inner, config, MonotonicClock::new())
    }
}

impl<L: Link, C: Clock> Emulated<L, C> {
    /// Wraps `inner`, reading time from `clock`. Validates `config` and allocates every slot.
    pub fn with_clock(
        inner: L,
        config: EmulatorConfig,
        clock: C,
    ) -> Result<Self, EmulatorConfigError> {
        Ok(Emulated { inner, clock, line: DelayLine::new(config)? })
    }

    /// The configuration in use.
    pub fn config(&self) -> &EmulatorConfig {
        self.line.config()
    }

    /// The emulator's counters.
    pub fn emulator_stats(&self) -> EmulatorStats {
        self.line.stats()
    }

    /// The clock the emulator reads.
    pub fn clock(&self) -> &C {
        &self.clock
    }

    /// The wrapped link.
    pub fn inner(&self) -> &L {
        &self.inner
    }

    /// The wrapped link, mutably (sending on it bypasses the emulation).
    pub fn inner_mut(&mut self) -> &mut L {
        &mut self.inner
    }

    /// Unwraps the link; frames still held are discarded.
    pub fn into_inner(self) -> L {
        self.inner
    }

    /// Frames held right now (not yet due).
    pub fn held(&self) -> usize {
        self.line.held()
    }

    /// Clock time at which the next held frame is due, if any.
    pub fn next_due(&self) -> Option<Duration> {
        self.line.next_due()
    }

    /// Hands every frame due by now to the wrapped link; returns how many were delivered.
    pub fn poll(&mut self) -> usize {
        let Self { inner, clock, line } = self;
        line.poll(clock.now(), |_, frame| inner.send(frame))
    }
}

impl<L: Link, C: Clock> Link for Emulated<L, C> {
    /// [`DelayLine::send`] to the wrapped link.
    fn send(&mut self, frame: &[u8]) -> Result<(), LinkError> {
        let Self { inner, clock, line } = self;
        // (A transparent line reads no clock.)
        let now = if line.is_transparent() { Duration::ZERO } else { clock.now() };
        line.send(now, 0, frame, |_, frame| inner.send(frame))
    }

    fn try_recv(&mut self, buf: &mut [u8]) -> Result<Option<usize>, LinkError> {
        if !self.line.is_transparent() {
            self.poll();
        }
        self.inner.try_recv(buf)
    }

    fn recv_wait(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
        wait: Wait,
    ) -> Result<Option<usize>, LinkError> {
        if self.line.is_transparent() {
            return self.inner.recv_wait(buf, timeout, wait);
        }
        match wait {
            // Polling releases held frames on every try_recv.
            Wait::Spin => spin_until(timeout, || self.try_recv(buf)),
            Wait::Block | Wait::SpinThenBlock(_) => self.recv_timeout(buf, timeout),
        }
    }

    /// Waits in slices that end when the next held frame falls due, so held frames are
    /// released during the wait. The slices add up to at most `timeout` (a [`crate::clock::ManualClock`]
    /// that nobody advances therefore cannot make this wait forever).
    fn recv_timeout(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<Option<usize>, LinkError> {
        if self.line.is_transparent() {
            return self.inner.recv_timeout(buf, timeout);
        }
        let mut waited = Duration::ZERO;
        loop {
            self.poll();
            let budget = timeout.saturating_sub(waited);
            let slice = match self.next_due() {
                Some(due) => budget.min(due.saturating_sub(self.clock.now())),
                None => budget,
            };
            if let Some(n) = self.inner.recv_timeout(buf, slice)? {
                return Ok(Some(n));
            }
            waited += slice;
            if waited >= timeout {
                self.poll();
                return Ok(None);
            }
            // A zero slice means a frame fell due while we looked: the next poll releases it.
        }
    }

    /// The wrapped link's counters (its `sent` counts frames the emulator delivered).
    fn stats(&self) -> LinkStats {
        self.inner.stats()
    }

    fn closing(&mut self) {
        self.inner.closing()
    }
}
