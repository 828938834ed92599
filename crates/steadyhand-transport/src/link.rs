//! The [`Link`] trait every transport implements, its error type and its counters.
//!
//! A link moves opaque frames (byte slices, normally [`crate::packet`] frames) between two
//! peers. It never blocks in [`Link::send`] or [`Link::try_recv`]; [`Link::recv_timeout`]
//! waits at most the given time. Links are unreliable in the datagram sense: frames may be
//! lost (a full queue, a dropped datagram), and receivers must not assume otherwise.

use std::time::Duration;

use thiserror::Error;

/// The largest frame any link of this crate carries, in bytes. It leaves room above
/// [`crate::packet::MAX_PACKET_LEN`] for later wire versions; the iceoryx2 payload type and the
/// emulator's and in-process link's slots are this size.
pub const MAX_FRAME_LEN: usize = 256;

const _: () = assert!(crate::packet::MAX_PACKET_LEN <= MAX_FRAME_LEN);

/// Why a link operation failed.
#[derive(Debug, Error)]
pub enum LinkError {
    /// Sending would have blocked (a full socket buffer or queue); the frame was not sent.
    #[error("send would block; frame dropped")]
    WouldBlock,
    /// The frame is larger than the link can carry.
    #[error("frame of {len} bytes exceeds the link's limit of {max}")]
    FrameTooLarge {
        /// Length of the frame.
        len: usize,
        /// The link's limit.
        max: usize,
    },
    /// The receive buffer is smaller than the frame that arrived; the frame was dropped.
    #[error("receive buffer of {got} bytes is too small for a {needed}-byte frame")]
    BufferTooSmall {
        /// Length of the frame.
        needed: usize,
        /// Length of the buffer.
        got: usize,
    },
    /// The peer end is gone (in-process link whose other end was dropped).
    #[error("the peer end of the link is gone")]
    Disconnected,
    /// An operating-system error from a socket.
    #[error("link I/O: {0}")]
    Io(#[from] std::io::Error),
    /// The peer address cannot be used with this socket (port 0, an unspecified, broadcast
    /// or multicast address, another address family, or a remote peer for a loopback socket).
    #[error("bad peer address {peer}: {reason}")]
    InvalidPeer {
        /// The rejected address.
        peer: std::net::SocketAddr,
        /// Why it was rejected.
        reason: String,
    },
    /// The operating system refused to send a datagram to the peer (other than would-block),
    /// e.g. permission denied for a broadcast address or an address not available.
    #[error("cannot send to {peer}: {source}")]
    Send {
        /// The peer the datagram was for.
        peer: std::net::SocketAddr,
        /// The socket error.
        source: std::io::Error,
    },
    /// An error reported by iceoryx2 (node, service or port).
    #[error("iceoryx2: {0}")]
    Shm(String),
    /// An error reported by Zenoh (session, key expression, publisher, subscriber), or a
    /// Zenoh setting that cannot work.
    #[error("Zenoh: {0}")]
    Zenoh(String),
    /// The secure channel failed: the peer refused the handshake
    /// ([`crate::secure::SecureError`]).
    #[error("{0}")]
    Secure(#[from] crate::secure::SecureError),
}

impl LinkError {
    /// Whether the error only cost this one frame and sending may work again later: a full
    /// queue (would-block), or a network that is unreachable or refusing for now. Everything
    /// else (a bad address, permission denied, a vanished peer end) will not go away by
    /// itself.
    pub fn is_transient(&self) -> bool {
        use std::io::ErrorKind as K;
        let kind = match self {
            LinkError::WouldBlock => return true,
            LinkError::Io(e) | LinkError::Send { source: e, .. } => e.kind(),
            _ => return false,
        };
        matches!(
            kind,
            K::WouldBlock
                | K::Interrupted
                | K::ConnectionRefused
                | K::NetworkUnreachable
                | K::HostUnreachable
                | K::NetworkDown
        )
    }
}

/// Counters a link keeps since it was created. Fields that do not apply to a link stay 0.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Frames handed to the transport successfully.
    pub sent: u64,
    /// Frames returned to the caller by `try_recv` / `recv_timeout`.
    pub received: u64,
    /// Datagrams from a source other than the configured peer, dropped (UDP).
    pub dropped_foreign: u64,
    /// Incoming frames larger than the link's limit (or than the caller's buffer), dropped.
    pub dropped_oversize: u64,
    /// Sends that failed (would block, too large, I/O error); the frame was not sent.
    pub send_errors: u64,
    /// Receive calls that failed with an error other than "nothing there".
    pub recv_errors: u64,
    /// Frames the hand-off queue between a transport's own threads and the loop dropped
    /// when full, the oldest first (Zenoh: the newest sample wins).
    pub dropped_queue: u64,
    /// Whether frames are sealed and authenticated ([`crate::SecureLink`]).
    pub authenticated: bool,
    /// Secure handshakes completed.
    pub handshakes: u64,
    /// Datagrams that did not authenticate, dropped ([`crate::SecureLink`]).
    pub dropped_unauthenticated: u64,
    /// Datagrams seen before (replayed), dropped ([`crate::SecureLink`]).
    pub dropped_replayed: u64,
    /// Handshakes of peers whose key is not authorised, refused ([`crate::SecureLink`]).
    pub peers_refused: u64,
    /// Handshakes that could not be read: a peer holding another key for us or another
    /// pre-shared key, or a forgery ([`crate::SecureLink`]).
    pub peers_unreadable: u64,
}

impl LinkStats {
    /// These counters with a secure channel's ([`crate::SecureLink`], [`crate::SecureServer`]):
    /// authenticated, with its handshakes, unauthenticated and replayed datagrams, refusals and
    /// unreadable handshakes.
    pub fn sealed_by(self, s: crate::secure::SecureStats) -> Self {
        LinkStats {
            authenticated: true,
            handshakes: s.handshakes,
            dropped_unauthenticated: s.dropped_unauthenticated,
            dropped_replayed: s.dropped_replayed,
            peers_refused: s.rejected,
            peers_unreadable: s.unreadable,
            ..self
        }
    }

    /// Two links' counters added up: authenticated only if both are.
    pub fn plus(self, o: Self) -> Self {
        LinkStats {
            sent: self.sent + o.sent,
            received: self.received + o.received,
            dropped_foreign: self.dropped_foreign + o.dropped_foreign,
            dropped_oversize: self.dropped_oversize + o.dropped_oversize,
            send_errors: self.send_errors + o.send_errors,
            recv_errors: self.recv_errors + o.recv_errors,
            dropped_queue: self.dropped_queue + o.dropped_queue,
            authenticated: self.authenticated && o.authenticated,
            handshakes: self.handshakes + o.handshakes,
            dropped_unauthenticated: self.dropped_unauthenticated + o.dropped_unauthenticated,
            dropped_replayed: self.dropped_replayed + o.dropped_replayed,
            peers_refused: self.peers_refused + o.peers_refused,
            peers_unreadable: self.peers_unreadable + o.peers_unreadable,
        }
    }
}

/// Which end of the loop a node is: what it sends (a device x_h, a VE F_e), and so which
/// direction of a link's services or key expressions it publishes on (a device publishes
/// iceoryx2's `…/to_ve` and Zenoh's `…/state`, a VE `…/to_device` and `…/force`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// The haptic device; what it sends goes through τ1.
    Device,
    /// The virtual environment; what it sends goes through τ2.
    Environment,
}

/// A bidirectional, unreliable, frame-oriented connection to one peer.
///
/// Object safe: the runtime holds a `Box<dyn Link>`.
pub trait Link {
    /// Sends one frame without blocking.
    fn send(&mut self, frame: &[u8]) -> Result<(), LinkError>;

    /// Copies the next received frame into `buf` and returns its length, or `None` if nothing
    /// is waiting. Never blocks.
    fn try_recv(&mut self, buf: &mut [u8]) -> Result<Option<usize>, LinkError>;

    /// Like [`Link::try_recv`] but waits up to `timeout` for a frame to arrive, sleeping in
    /// the kernel ([`Wait::Block`]).
    fn recv_timeout(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<Option<usize>, LinkError>;

    /// Like [`Link::recv_timeout`], waiting as `wait` says: polling [`Link::try_recv`]
    /// ([`Wait::Spin`]), sleeping ([`Wait::Block`], [`Link::recv_timeout`]), or first the one
    /// and then the other.
    fn recv_wait(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
        wait: Wait,
    ) -> Result<Option<usize>, LinkError> {
        match wait {
            Wait::Spin => spin_until(timeout, || self.try_recv(buf)),
            Wait::Block => self.recv_timeout(buf, timeout),
            Wait::SpinThenBlock(spin) => {
                if let Some(n) = spin_until(spin.min(timeout), || self.try_recv(buf))? {
                    return Ok(Some(n));
                }
                match timeout.checked_sub(spin) {
                    Some(left) if !left.is_zero() => self.recv_timeout(buf, left),
                    _ => Ok(None),
                }
            }
        }
    }

    /// The link's counters.
    fn stats(&self) -> LinkStats;

    /// The session over this link is ending: what is queued or held (the Byes among them)
    /// still goes out, but nothing new starts. A [`crate::SecureLink`] starts no new
    /// handshake from now on: a closing device that reads nothing more while its last
    /// frames drain would otherwise take its own deafness for a VE that lost its keys. A
    /// wrapper passes it on to the link it wraps.
    fn closing(&mut self) {}
}

impl<L: Link + ?Sized> Link for Box<L> {
    fn send(&mut self, frame: &[u8]) -> Result<(), LinkError> {
        (**self).send(frame)
    }

    fn try_recv(&mut self, buf: &mut [u8]) -> Result<Option<usize>, LinkError> {
        (**self).try_recv(buf)
    }

    fn recv_timeout(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<Option<usize>, LinkError> {
        (**self).recv_timeout(buf, timeout)
    }

    fn recv_wait(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
        wait: Wait,
    ) -> Result<Option<usize>, LinkError> {
        (**self).recv_wait(buf, timeout, wait)
    }

    fn stats(&self) -> LinkStats {
        (**self).stats()
    }

    fn closing(&mut self) {
        (**self).closing()
    }
}

/// How a receiver waits for a frame ([`Link::recv_wait`]).
///
/// The choice is a trade of CPU for latency (a kernel wake-up costs tens of µs, a poll of a
/// link well under one; docs/BENCHMARKS.md), and benchmarks must make both sides of a
/// comparison wait the same way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wait {
    /// Poll the link until the frame comes or the time is up: the fastest wake-up, a core
    /// busy for the whole wait.
    Spin,
    /// Sleep in the kernel until the frame comes ([`Link::recv_timeout`]: for UDP a
    /// blocking read while a long wait has more than 30 ms left and `ppoll` for the rest, the
    /// iceoryx2 event service, a condition variable in process): no CPU while waiting, a
    /// kernel wake-up on arrival.
    Block,
    /// Poll for at most this long, then sleep: an answer that comes soon (the reply to what
    /// was just sent) is caught spinning, a long wait costs no CPU.
    SpinThenBlock(Duration),
}

impl Default for Wait {
    /// [`Wait::SpinThenBlock`] of [`DEFAULT_SPIN`].
    fn default() -> Self {
        Wait::SpinThenBlock(DEFAULT_SPIN)
    }
}

impl std::fmt::Display for Wait {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Wait::Spin => f.write_str("spin"),
            Wait::Block => f.write_str("block"),
            Wait::SpinThenBlock(d) => write!(f, "spin {} µs, then block", d.as_micros()),
        }
    }
}

/// How long [`Wait::default`] polls before it sleeps: a reply over shared memory or loopback
/// comes within this (docs/BENCHMARKS.md, round trip), and at 1 kHz it is a tenth of the
/// period.
pub const DEFAULT_SPIN: Duration = Duration::from_micros(100);

/// The instant `timeout` from now: the deadline of a wait.
pub fn deadline_after(timeout: Duration) -> std::time::Instant {
    let now = std::time::Instant::now();
    // A timeout beyond what an Instant can hold (Duration::MAX) waits a year instead.
    now.checked_add(timeout).unwrap_or_else(|| now + Duration::from_secs(365 * 86_400))
}

/// Polls `poll` until it yields a frame or `timeout` has passed, yielding the CPU between
/// polls. The yield matters on a machine with few cores: a thread woken on the CPU this one
/// spins on (the kernel often places the peer there, woken by our own send) would otherwise
/// wait for the scheduler to preempt the spinner: on two cores, stalls of half a period of
/// both loops of a session (docs/BENCHMARKS.md).
pub fn spin_until<T>(
    timeout: Duration,
    mut poll: impl FnMut() -> Result<Option<T>, LinkError>,
) -> Result<Option<T>, LinkError> {
    // The clock is read from the first miss on: a frame already there costs no clock read.
    let mut start = None;
    loop {
        if let Some(v) = poll()? {
            return Ok(Some(v));
        }
        let start = *start.get_or_insert_with(std::time::Instant::now);
        if start.elapsed() >= timeout {
            return Ok(None);
        }
        std::thread::yield_now();
    }
}
