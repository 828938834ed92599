//! What both nodes do with packets, without I/O: the receiving policy ([`Inbox`]: decode,
//! newest-wins per kind, peer-session tracking), the handshake ([`Session`]) and the outgoing
//! queue ([`Outbox`]).

use std::time::Duration;

use steadyhand_transport::{ANY_USER, Body, EndpointStats, Inbound, Inbox, Packet, Refusal};

use crate::NodeError;
use crate::session::{Outbox, PeerEvent, Session};

/// What one received datagram meant for the node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Received {
    /// A state packet newer than any before it.
    State(Packet),
    /// A peer session started or ended.
    Peer(PeerEvent),
    /// Nothing for the node (dropped, or a control packet without news).
    Nothing,
    /// Not a valid frame (dropped and counted).
    Undecodable,
}

/// How long a running peer session must have been silent (no state packet accepted) before
/// a Hello of another session id replaces it. A peer that restarts without a Bye is silent
/// that long anyway (its new numbering is stale to the old session's filters); a stray or
/// forged Hello in the middle of a running session is ignored.
pub const TAKEOVER_SILENCE: Duration = Duration::from_millis(250);

/// Inbox, handshake and outbox of one node.
#[derive(Debug, Clone)]
pub struct Connection {
    inbox: Inbox,
    session: Session,
    outbox: Outbox,
    /// When the last state packet of the running peer session was accepted.
    last_state: Option<Duration>,
    /// Hellos of another session ignored while the running one was alive.
    hellos_ignored: u64,
}

impl Connection {
    /// A connection for packets of `dof` DOF, announcing `session_id` at `rate_hz`.
    pub fn new(session_id: u64, dof: usize, rate_hz: f64) -> Result<Self, NodeError> {
        let dof8 = u8::try_from(dof).map_err(|_| {
            NodeError::Config(format!("dof {dof} out of range 1..={}", steadyhand_core::MAX_DOF))
        })?;
        Ok(Self {
            inbox: Inbox::new(dof8)?,
            session: Session::new(session_id, dof8, rate_hz),
            outbox: Outbox::default(),
            last_state: None,
            hellos_ignored: 0,
        })
    }

    /// One received frame.
    pub fn handle_datagram(&mut self, now: Duration, frame: &[u8]) -> Received {
        let inbound = self.inbox.handle_frame(frame);
        self.handle_inbound(now, inbound)
    }

    /// One already decoded packet.
    pub fn handle_packet(&mut self, now: Duration, packet: Packet) -> Received {
        let inbound = self.inbox.handle_packet(packet);
        self.handle_inbound(now, inbound)
    }

    fn handle_inbound(&mut self, now: Duration, inbound: Inbound) -> Received {
        match inbound {
            Inbound::State(p) => {
                self.last_state = Some(now);
                Received::State(p)
            }
            Inbound::Control(p) if self.refuse_seat(now, &p) => Received::Nothing,
            Inbound::Control(p) => {
                if let Body::Hello { session_id, .. } = p.body
                    && self.session.peer() != Some(session_id)
                {
                    if self.session_alive(now) {
                        self.hellos_ignored += 1;
                        return Received::Nothing;
                    }
                    self.inbox.begin_session(&p);
                    self.last_state = None;
                }
                match self.session.handle(now, &p, &mut self.outbox) {
                    Some(event) => Received::Peer(event),
                    None => Received::Nothing,
                }
            }
            Inbound::Dropped => Received::Nothing,
            Inbound::Undecodable => Received::Undecodable,
        }
    }

    /// Whether a peer session is running and was heard within [`TAKEOVER_SILENCE`].
    fn session_alive(&self, now: Duration) -> bool {
        self.session.peer().is_some()
            && self.last_state.is_some_and(|t| now.saturating_sub(t) < TAKEOVER_SILENCE)
    }

    /// Hellos of another session ignored because the running one was alive.
    pub fn hellos_ignored(&self) -> u64 {
        self.hellos_ignored
    }

    /// A VE's check of a device's Hello (a device's own seat announces 0 users and checks
    /// nothing): one asking for another user than ours, or for one the VE does not have, is
    /// answered with Refused and goes no further. Returns whether it was refused.
    fn refuse_seat(&mut self, now: Duration, packet: &Packet) -> bool {
        let Body::Hello { session_id, user, .. } = packet.body else { return false };
        let (ours, users) = self.session.seat();
        if users == 0 || user == ANY_USER || user == ours {
            return false;
        }
        let reason = if user >= users { Refusal::NoSuchUser } else { Refusal::OtherUser };
        self.refuse(now, session_id, user, users, reason);
        true
    }

    /// The Hello timer (call once per tick).
    pub fn poll(&mut self, now: Duration) {
        self.session.poll(now, &mut self.outbox);
    }

    /// Queues a state packet stamped with `now` and the echo of the peer's newest timestamp.
    pub fn send(&mut self, now: Duration, body: Body) {
        let echo = self.inbox.peer_sent_ns().unwrap_or(0);
        let packet = self.session.packet(now, echo, body);
        self.outbox.push(packet);
    }

    /// Sets the seat our Hellos carry ([`Session::set_seat`]).
    pub fn set_seat(&mut self, user: u16, users: u16) {
        self.session.set_seat(user, users);
    }

    /// The seat of the peer's last Hello ([`Session::peer_seat`]).
    pub fn peer_seat(&self) -> Option<(u16, u16)> {
        self.session.peer_seat()
    }

    /// Queues a Refused for the device session `session_id`, which asked for `user`.
    pub fn refuse(
        &mut self,
        now: Duration,
        session_id: u64,
        user: u16,
        users: u16,
        reason: Refusal,
    ) {
        let packet = self.session.packet(now, 0, Body::Refused { session_id, user, users, reason });
        self.outbox.push(packet);
    }

    /// Queues the Byes (once).
    pub fn close(&mut self, now: Duration) {
        self.session.close(now, &mut self.outbox);
    }

    /// Whether the connection was closed.
    pub fn is_closed(&self) -> bool {
        self.session.is_closed()
    }

    /// The next packet to send.
    pub fn poll_transmit(&mut self) -> Option<Packet> {
        self.outbox.pop()
    }

    /// The peer's session id, once its Hello arrived (None again after its Bye).
    pub fn peer(&self) -> Option<u64> {
        self.session.peer()
    }

    /// Receiving counters (packets sent are counted by [`Connection::count_sent`]).
    pub fn stats(&self) -> EndpointStats {
        EndpointStats { hellos_ignored: self.hellos_ignored, ..self.inbox.stats() }
    }

    /// Counts a packet the host handed to the link.
    pub fn count_sent(&mut self) {
        self.inbox.count_sent();
    }
}
