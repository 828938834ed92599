//! [`Endpoint`]: a [`Link`] plus the wire format plus the receiving policy, so a node can just
//! [`Endpoint::send_packet`] and [`Endpoint::poll`].
//!
//! Receiving, per [`Endpoint::poll`]:
//! - every waiting frame is drained (at most [`MAX_DRAIN`] per call) and decoded with the
//!   endpoint's dof ([`decode_expecting_dof`]); failures are counted by cause in
//!   [`DecodeErrorCounts`] and dropped;
//! - **state** packets (DeviceState, EnvironmentForce) go through a [`NewestWins`] filter per
//!   kind, and `poll` returns the newest accepted one of the call (highest sequence number);
//! - **control** packets (Hello, Bye, Heartbeat) are never filtered by the state's
//!   newest-wins: they are queued in arrival order (a bounded queue of [`CONTROL_QUEUE`];
//!   when full, the oldest is dropped and counted) and read with [`Endpoint::pop_control`].
//!   Control packets are idempotent, so a duplicate or late one does no harm.
//! - a Hello whose session id differs from the peer's current one means the peer (re)started
//!   and its sequence numbers start over: the endpoint resets the state filters
//!   ([`Inbox::begin_session`]). A Bye forgets the peer's session, so its next Hello resets the
//!   filters too. (The [`Inbox`] alone leaves that call to its owner: the runtime's nodes take
//!   a new session only once the running one has gone silent, so a stray Hello cannot reset a
//!   running session.)
//!
//! The endpoint never allocates after construction.

use std::collections::VecDeque;
use std::time::Duration;

use steadyhand_core::{BackwardSample, ForwardSample, Latest};
use thiserror::Error;

use crate::link::{Link, LinkError, LinkStats, MAX_FRAME_LEN};
use crate::packet::{
    Body, DecodeError, DeviceState, EncodeError, EnvironmentForce, MAX_DOF, MAX_PACKET_LEN, Packet,
    PacketKind, decode_expecting_dof, encode,
};
use crate::receiver::{Arrival, NewestWins, NewestWinsStats};

/// Most frames one [`Endpoint::poll`] drains, so a flood cannot stall the caller's loop.
pub const MAX_DRAIN: usize = 4096;
/// Capacity of the control-packet queue.
pub const CONTROL_QUEUE: usize = 64;

/// Decode failures by cause.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeErrorCounts {
    /// [`DecodeError::Truncated`].
    pub truncated: u64,
    /// [`DecodeError::BadMagic`].
    pub bad_magic: u64,
    /// [`DecodeError::UnsupportedVersion`].
    pub unsupported_version: u64,
    /// [`DecodeError::UnknownKind`].
    pub unknown_kind: u64,
    /// [`DecodeError::DofOutOfRange`], [`DecodeError::PayloadLength`],
    /// [`DecodeError::TrailingBytes`].
    pub bad_length: u64,
    /// [`DecodeError::ReservedNotZero`], [`DecodeError::BadSeat`].
    pub reserved_not_zero: u64,
    /// [`DecodeError::BadChecksum`].
    pub bad_checksum: u64,
    /// [`DecodeError::NonFinite`], [`DecodeError::NegativeHand`]: a value out of its range.
    pub non_finite: u64,
    /// [`DecodeError::DofMismatch`].
    pub dof_mismatch: u64,
}

impl DecodeErrorCounts {
    /// Counts one failure.
    pub fn record(&mut self, e: &DecodeError) {
        let c = match e {
            DecodeError::Truncated { .. } => &mut self.truncated,
            DecodeError::BadMagic(_) => &mut self.bad_magic,
            DecodeError::UnsupportedVersion(_) => &mut self.unsupported_version,
            DecodeError::UnknownKind(_) => &mut self.unknown_kind,
            DecodeError::DofOutOfRange(_)
            | DecodeError::PayloadLength { .. }
            | DecodeError::TrailingBytes { .. } => &mut self.bad_length,
            DecodeError::ReservedNotZero { .. } | DecodeError::BadSeat(_) => {
                &mut self.reserved_not_zero
            }
            DecodeError::BadChecksum { .. } => &mut self.bad_checksum,
            DecodeError::NonFinite { .. } | DecodeError::NegativeHand { .. } => {
                &mut self.non_finite
            }
            DecodeError::DofMismatch { .. } => &mut self.dof_mismatch,
        };
        *c += 1;
    }

    /// Structurally malformed frames: everything except checksum, non-finite and dof
    /// mismatch failures.
    pub fn malformed(&self) -> u64 {
        self.truncated
            + self.bad_magic
            + self.unsupported_version
            + self.unknown_kind
            + self.bad_length
            + self.reserved_not_zero
    }

    /// All failures.
    pub fn total(&self) -> u64 {
        self.malformed() + self.bad_checksum + self.non_finite + self.dof_mismatch
    }
}

/// Counters of an [`Endpoint`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EndpointStats {
    /// Packets encoded and handed to the link.
    pub packets_sent: u64,
    /// Frames received from the link (decodable or not).
    pub frames_received: u64,
    /// Decode failures by cause.
    pub decode_errors: DecodeErrorCounts,
    /// Newest-wins results over both state kinds.
    pub state: NewestWinsStats,
    /// Control packets received.
    pub control_received: u64,
    /// Control packets dropped because the queue was full.
    pub control_dropped: u64,
    /// Times the state filters were reset by a new peer session.
    pub session_resets: u64,
    /// Receive errors from the link (polling went on where it could).
    pub link_recv_errors: u64,
    /// Hellos of another peer session ignored because the running one was still alive (a
    /// stray or forged Hello; the runtime's session rules count them).
    pub hellos_ignored: u64,
}

/// Why an endpoint operation failed.
#[derive(Debug, Error)]
pub enum EndpointError {
    /// The endpoint's dof is out of range.
    #[error("dof {0} out of range 1..={MAX_DOF}")]
    DofOutOfRange(u8),
    /// The packet could not be encoded.
    #[error(transparent)]
    Encode(#[from] EncodeError),
    /// The link failed.
    #[error(transparent)]
    Link(#[from] LinkError),
}

/// What the receiving policy made of one frame ([`Inbox::handle_frame`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Inbound {
    /// A state packet (DeviceState, EnvironmentForce) newer than any before it of its kind.
    State(Packet),
    /// A control packet (Hello, Bye, Heartbeat), never filtered.
    Control(Packet),
    /// Stale, duplicate or too far ahead: dropped and counted.
    Dropped,
    /// Not a valid frame (or one of another DOF): dropped and counted.
    Undecodable,
}

/// The receiving policy of the module docs without a link: frames in, verdicts out (sans-IO,
/// so the runtime nodes own one and the host feeds it whatever its link delivered).
#[derive(Debug, Clone)]
pub struct Inbox {
    dof: u8,
    device_state: NewestWins,
    environment_force: NewestWins,
    peer_session: Option<u64>,
    peer_sent_ns: Option<u64>,
    stats: EndpointStats,
}

impl Inbox {
    /// An inbox for packets of `dof` degrees of freedom.
    pub fn new(dof: u8) -> Result<Self, EndpointError> {
        if !(1..=MAX_DOF).contains(&usize::from(dof)) {
            return Err(EndpointError::DofOutOfRange(dof));
        }
        Ok(Inbox {
            dof,
            device_state: NewestWins::new(),
            environment_force: NewestWins::new(),
            peer_session: None,
            peer_sent_ns: None,
            stats: EndpointStats::default(),
        })
    }

    /// The dof packets must have.
    pub fn dof(&self) -> u8 {
        self.dof
    }

    /// Decodes one received frame and applies the policy to it.
    pub fn handle_frame(&mut self, frame: &[u8]) -> Inbound {
        self.stats.frames_received += 1;
        match decode_expecting_dof(frame, self.dof) {
            Ok(p) => self.handle_decoded(p),
            Err(e) => {
                self.stats.decode_errors.record(&e);
                Inbound::Undecodable
            }
        }
    }

    /// Applies the policy to an already decoded packet (counted as a received frame).
    pub fn handle_packet(&mut self, packet: Packet) -> Inbound {
        self.stats.frames_received += 1;
        if packet.dof != self.dof {
            self.stats.decode_errors.dof_mismatch += 1;
            return Inbound::Undecodable;
        }
        self.handle_decoded(packet)
    }

    fn handle_decoded(&mut self, packet: Packet) -> Inbound {
        let filter = match packet.kind() {
            PacketKind::DeviceState => &mut self.device_state,
            PacketKind::EnvironmentForce => &mut self.environment_force,
            PacketKind::Hello | PacketKind::Bye | PacketKind::Heartbeat | PacketKind::Refused => {
                self.handle_control(&packet);
                return Inbound::Control(packet);
            }
        };
        // (The filters count their verdicts; `stats` adds the two up.)
        match filter.offer(packet.sequence) {
            Arrival::Accepted => {
                self.peer_sent_ns = Some(self.peer_sent_ns.unwrap_or(0).max(packet.sent_ns));
                Inbound::State(packet)
            }
            Arrival::Stale | Arrival::Duplicate | Arrival::TooFar => Inbound::Dropped,
        }
    }

    fn handle_control(&mut self, packet: &Packet) {
        self.stats.control_received += 1;
        match packet.body {
            // Whether a Hello of another session starts a new peer session is the owner's
            // call ([`Inbox::begin_session`]): a stray one must not reset a running session.
            Body::Hello { session_id, .. } if self.peer_session != Some(session_id) => return,
            Body::Bye { session_id } if self.peer_session == Some(session_id) => {
                self.peer_session = None
            }
            _ => {}
        }
        self.peer_sent_ns = Some(self.peer_sent_ns.unwrap_or(0).max(packet.sent_ns));
    }

    /// The peer session that `hello` announces starts (the owner accepted it as a new
    /// session): its sequence numbers start over, so the state filters are reset, and its
    /// timestamps replace the old session's.
    pub fn begin_session(&mut self, hello: &Packet) {
        let Body::Hello { session_id, .. } = hello.body else { return };
        self.peer_session = Some(session_id);
        self.device_state.reset();
        self.environment_force.reset();
        self.peer_sent_ns = Some(hello.sent_ns);
        self.stats.session_resets += 1;
    }

    /// Counts one packet handed to the link (the inbox keeps the endpoint's counters).
    pub fn count_sent(&mut self) {
        self.stats.packets_sent += 1;
    }

    /// Counts a receive error of the link.
    pub fn count_recv_error(&mut self) {
        self.stats.link_recv_errors += 1;
    }

    /// The peer's session id from its last Hello (None before one, or after a Bye).
    pub fn peer_session(&self) -> Option<u64> {
        self.peer_session
    }

    /// The largest `sent_ns` accepted from the current peer session: put it in
    /// [`Packet::echo_ns`] so the peer can compute the round-trip time.
    pub fn peer_sent_ns(&self) -> Option<u64> {
        self.peer_sent_ns
    }

    /// The counters.
    pub fn stats(&self) -> EndpointStats {
        let state = self.device_state.stats() + self.environment_force.stats();
        EndpointStats { state, ..self.stats }
    }
}

/// A link speaking steadyhand packets with newest-wins state. See the module docs.
pub struct Endpoint {
    link: Box<dyn Link>,
    tx: [u8; MAX_PACKET_LEN],
    rx: [u8; MAX_FRAME_LEN],
    inbox: Inbox,
    control: VecDeque<Packet>,
    /// The newest accepted DeviceState / EnvironmentForce of the current peer session.
    latest_state: Option<DeviceState>,
    latest_force: Option<EnvironmentForce>,
}

impl std::fmt::Debug for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Endpoint").field("inbox", &self.inbox).finish_non_exhaustive()
    }
}

impl Endpoint {
    /// An endpoint for packets of `dof` degrees of freedom over `link`.
    pub fn new(link: Box<dyn Link>, dof: u8) -> Result<Self, EndpointError> {
        Ok(Endpoint {
            link,
            tx: [0; MAX_PACKET_LEN],
            rx: [0; MAX_FRAME_LEN],
            inbox: Inbox::new(dof)?,
            control: VecDeque::with_capacity(CONTROL_QUEUE),
            latest_state: None,
            latest_force: None,
        })
    }

    /// The dof packets must have.
    pub fn dof(&self) -> u8 {
        self.inbox.dof()
    }

    /// Encodes and sends `packet` (its fields are sent as given).
    pub fn send_packet(&mut self, packet: &Packet) -> Result<(), EndpointError> {
        let n = encode(packet, &mut self.tx)?;
        self.link.send(&self.tx[..n])?;
        self.inbox.count_sent();
        Ok(())
    }

    /// Drains the link and returns the newest state packet accepted in this call, if any.
    /// Control packets received meanwhile are queued for [`Endpoint::pop_control`].
    ///
    /// This is what *arrived in this call* (None on a call without an arrival), not the
    /// newest sample held between calls that a compensator half wants: that is
    /// [`Endpoint::latest_device_state`] / [`Endpoint::latest_environment_force`].
    ///
    /// A link error ends the drain; it is returned only if no state packet was accepted
    /// before it (it is counted either way).
    pub fn poll(&mut self) -> Result<Option<Packet>, LinkError> {
        self.drain(None)
    }

    /// Like [`Endpoint::poll`], but first waits up to `timeout` for a frame if none is there.
    pub fn poll_timeout(&mut self, timeout: Duration) -> Result<Option<Packet>, LinkError> {
        self.drain(Some(timeout))
    }

    fn drain(&mut self, mut wait: Option<Duration>) -> Result<Option<Packet>, LinkError> {
        let mut newest: Option<Packet> = None;
        for _ in 0..MAX_DRAIN {
            let received = match wait.take() {
                Some(t) => self.link.recv_timeout(&mut self.rx, t),
                None => self.link.try_recv(&mut self.rx),
            };
            match received {
                Ok(Some(n)) => {
                    match self.inbox.handle_frame(&self.rx[..n]) {
                        Inbound::State(p) => {
                            match p.body {
                                Body::DeviceState(s) => self.latest_state = Some(s),
                                Body::EnvironmentForce(f) => self.latest_force = Some(f),
                                _ => {}
                            }
                            if newest.is_none_or(|q| p.sequence > q.sequence) {
                                newest = Some(p);
                            }
                        }
                        Inbound::Control(p) => {
                            if let Body::Hello { session_id, .. } = p.body
                                && self.inbox.peer_session() != Some(session_id)
                            {
                                // A new peer session: its numbering starts over, and what the
                                // old one sent is not its state.
                                self.inbox.begin_session(&p);
                                newest = None;
                                self.latest_state = None;
                                self.latest_force = None;
                            }
                            if self.control.len() == CONTROL_QUEUE {
                                self.control.pop_front();
                                self.inbox.stats.control_dropped += 1;
                            }
                            self.control.push_back(p);
                        }
                        Inbound::Dropped | Inbound::Undecodable => {}
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    self.inbox.count_recv_error();
                    if newest.is_none() {
                        return Err(e);
                    }
                    break;
                }
            }
        }
        Ok(newest)
    }

    /// The oldest queued control packet.
    pub fn pop_control(&mut self) -> Option<Packet> {
        self.control.pop_front()
    }

    /// The newest DeviceState of the current peer session received so far (held between
    /// polls) as the VE half's input, x_h(t − τ1): what
    /// [`EnvironmentHalf::reference`](steadyhand_core::EnvironmentHalf::reference) takes.
    pub fn latest_device_state<const N: usize>(&self) -> Latest<ForwardSample<N>> {
        self.latest_state.map_or(Latest::none(), |s| Latest::of(ForwardSample::from(&s)))
    }

    /// The newest EnvironmentForce of the current peer session received so far (held between
    /// polls) as the device half's input, F_e(t − τ2): what
    /// [`DeviceHalf::step`](steadyhand_core::DeviceHalf::step) takes.
    pub fn latest_environment_force<const N: usize>(&self) -> Latest<BackwardSample<N>> {
        self.latest_force.map_or(Latest::none(), |f| Latest::of(BackwardSample::from(&f)))
    }

    /// The peer's session id from its last Hello (None before one, or after a Bye).
    pub fn peer_session(&self) -> Option<u64> {
        self.inbox.peer_session()
    }

    /// The largest `sent_ns` accepted from the current peer session: put it in
    /// [`Packet::echo_ns`] so the peer can compute the round-trip time.
    pub fn peer_sent_ns(&self) -> Option<u64> {
        self.inbox.peer_sent_ns()
    }

    /// The endpoint's counters.
    pub fn stats(&self) -> EndpointStats {
        self.inbox.stats()
    }

    /// The link's counters.
    pub fn link_stats(&self) -> LinkStats {
        self.link.stats()
    }

    /// The link.
    pub fn link_mut(&mut self) -> &mut dyn Link {
        &mut *self.link
    }

    /// Gives the link back.
    pub fn into_link(self) -> Box<dyn Link> {
        self.link
    }
}
