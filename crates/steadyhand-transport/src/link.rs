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
    pub foreign_dropped: u64,
    /// Incoming frames larger than the link's limit (or than the caller's buffer), dropped.
    pub oversize_dropped: u64,
    /// Sends that failed (would block, too large, I/O error); the frame was not sent.
    pub send_errors: u64,
    /// Receive calls that failed with an error other than "nothing there".
    pub recv_errors: u64,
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

    /// Like [`Link::try_recv`] but waits up to `timeout` for a frame to arrive.
    fn recv_timeout(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<Option<usize>, LinkError>;

    /// The link's counters.
    fn stats(&self) -> LinkStats;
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

    fn stats(&self) -> LinkStats {
        (**self).stats()
    }
}

/// Waits for `poll` to yield a frame, spinning (with `yield_now`) for the first
/// [`SPIN_FOR`] and then sleeping in [`SLEEP_SLICE`] steps, until `timeout` has passed.
/// Used by links that have no blocking wait of their own.
#[cfg(feature = "shm")]
pub(crate) fn poll_until<T>(
    timeout: Duration,
    mut poll: impl FnMut() -> Result<Option<T>, LinkError>,
) -> Result<Option<T>, LinkError> {
    let start = std::time::Instant::now();
    loop {
        if let Some(v) = poll()? {
            return Ok(Some(v));
        }
        let elapsed = start.elapsed();
        if elapsed >= timeout {
            return Ok(None);
        }
        if elapsed < SPIN_FOR {
            std::thread::yield_now();
        } else {
            std::thread::sleep(SLEEP_SLICE.min(timeout - elapsed));
        }
    }
}

/// How long links without a blocking wait (iceoryx2) busy-poll, yielding the CPU, in
/// `recv_timeout` before they start sleeping.
pub const SPIN_FOR: Duration = Duration::from_micros(200);
/// How long such links sleep between polls after the spin phase.
pub const SLEEP_SLICE: Duration = Duration::from_micros(50);
