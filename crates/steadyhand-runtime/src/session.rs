//! The session handshake both nodes share (Hello until the peer is known, a Hello in reply
//! to every new peer session, Bye at the end) and the outgoing packet queue.
//!
//! Each node announces itself with a Hello every [`HELLO_INTERVAL`] until it has seen a Hello
//! from its peer, and answers every Hello it receives (at most one answer per
//! [`HELLO_INTERVAL`]): a peer that still sends Hellos has not heard us, whether our first
//! answer was lost or not. That converges whatever order the processes start in, survives lost
//! Hellos in either direction, and tells each side when the other restarted (a new session id)
//! so it can reset what belonged to the old peer.
//!
//! Sans-IO: [`Session`] never touches a link. What it wants sent goes into an [`Outbox`],
//! which the node's `poll_transmit` empties (the host sends, a test inspects).

use std::collections::VecDeque;
use std::time::Duration;

use steadyhand_transport::{ANY_USER, Body, Packet, Refusal};

/// Period of unanswered Hellos.
pub const HELLO_INTERVAL: Duration = Duration::from_millis(100);
/// How many Byes a node sends when it stops (datagrams may be lost).
pub const BYE_REPEAT: usize = 3;
/// Capacity of a node's outgoing queue. A node queues one state packet per tick plus the
/// occasional Hello or Bye, and the host empties the queue every tick; a caller that stops
/// polling loses the oldest packets (counted), never memory.
pub const OUTBOX_CAPACITY: usize = 16;

/// What a received control packet means for the node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerEvent {
    /// A peer session started (first Hello of a new session id).
    Joined(u64),
    /// The peer ended its session.
    Left(u64),
    /// The VE refused this session a seat (a device's event).
    Refused {
        /// The user asked for.
        user: u16,
        /// How many users the VE serves.
        users: u16,
        /// Why.
        reason: Refusal,
    },
}

/// The packets a node wants sent, oldest first, in a bounded queue.
#[derive(Debug, Clone)]
pub struct Outbox {
    queue: VecDeque<Packet>,
    /// Packets dropped because nobody polled the queue for [`OUTBOX_CAPACITY`] packets.
    pub overflowed: u64,
}

impl Default for Outbox {
    fn default() -> Self {
        Self { queue: VecDeque::with_capacity(OUTBOX_CAPACITY), overflowed: 0 }
    }
}

impl Outbox {
    /// Queues `packet`, dropping the oldest one when full.
    pub fn push(&mut self, packet: Packet) {
        if self.queue.len() == OUTBOX_CAPACITY {
            self.queue.pop_front();
            self.overflowed += 1;
        }
        self.queue.push_back(packet);
    }

    /// The oldest queued packet.
    pub fn pop(&mut self) -> Option<Packet> {
        self.queue.pop_front()
    }
}

/// Handshake state and the packet header fields a node stamps on what it sends.
#[derive(Debug, Clone)]
pub struct Session {
    /// This node's session id.
    pub id: u64,
    dof: u8,
    rate_hz: f64,
    sequence: u64,
    peer: Option<u64>,
    /// The seat our Hellos carry: the user asked for (device) or given (VE), and how many
    /// users the VE serves (a device: 0).
    seat: (u16, u16),
    /// The seat of the peer's last Hello.
    peer_seat: Option<(u16, u16)>,
    last_hello: Option<Duration>,
    closed: bool,
}

impl Session {
    /// A session `id` for packets of `dof` DOF at `rate_hz`.
    pub fn new(id: u64, dof: u8, rate_hz: f64) -> Self {
        Self {
            id,
            dof,
            rate_hz,
            sequence: 0,
            peer: None,
            seat: (ANY_USER, 0),
            peer_seat: None,
            last_hello: None,
            closed: false,
        }
    }

    /// Sets the seat our Hellos carry: a device's `(user asked for, 0)`, a VE's `(user given,
    /// users served)`.
    pub fn set_seat(&mut self, user: u16, users: u16) {
        self.seat = (user, users);
    }

    /// The seat our Hellos carry.
    pub fn seat(&self) -> (u16, u16) {
        self.seat
    }

    /// The `(user, users)` of the peer's last Hello: for a device, the user the VE gave it.
    pub fn peer_seat(&self) -> Option<(u16, u16)> {
        self.peer_seat
    }

    /// The peer's session id, once known.
    pub fn peer(&self) -> Option<u64> {
        self.peer
    }

    /// Whether [`Session::close`] was called.
    pub fn is_closed(&self) -> bool {
        self.closed
    }

    /// A packet stamped with `now` and the echo.
    ///
    /// Sequence numbers count state packets — one per tick — so a gap between two of them is
    /// exactly the ticks lost on the way (the VE's playout counts in device ticks). Control
    /// packets carry the current number without advancing it; they are never filtered by it.
    pub fn packet(&mut self, now: Duration, echo_ns: u64, body: Body) -> Packet {
        if matches!(body, Body::DeviceState(_) | Body::EnvironmentForce(_)) {
            self.sequence += 1;
        }
        Packet {
            dof: self.dof,
            sequence: self.sequence,
            sent_ns: u64::try_from(now.as_nanos()).unwrap_or(u64::MAX),
            echo_ns,
            body,
        }
    }

    /// Handles one received control packet; answers a new peer's Hello into `out`.
    pub fn handle(
        &mut self,
        now: Duration,
        packet: &Packet,
        out: &mut Outbox,
    ) -> Option<PeerEvent> {
        match packet.body {
            Body::Hello { session_id, user, users, .. } => {
                let joined = self.peer != Some(session_id);
                self.peer = Some(session_id);
                self.peer_seat = Some((user, users));
                // A new peer is answered at once; a known one that still says Hello has not
                // heard our answer: answer again, at the Hello rate at most.
                let due = self.last_hello.is_none_or(|t| now.saturating_sub(t) >= HELLO_INTERVAL);
                if !self.closed && (joined || due) {
                    self.send_hello(now, out);
                }
                joined.then_some(PeerEvent::Joined(session_id))
            }
            Body::Bye { session_id } => {
                if self.peer == Some(session_id) {
                    self.peer = None;
                    return Some(PeerEvent::Left(session_id));
                }
                None
            }
            // Only a refusal of this very session counts (not another device's).
            Body::Refused { session_id, user, users, reason } if session_id == self.id => {
                Some(PeerEvent::Refused { user, users, reason })
            }
            _ => None,
        }
    }

    /// The Hello timer: while the peer is unknown, queues a Hello every [`HELLO_INTERVAL`].
    pub fn poll(&mut self, now: Duration, out: &mut Outbox) {
        if !self.closed
            && self.peer.is_none()
            && self.last_hello.is_none_or(|t| now.saturating_sub(t) >= HELLO_INTERVAL)
        {
            self.send_hello(now, out);
        }
    }

    fn send_hello(&mut self, now: Duration, out: &mut Outbox) {
        self.last_hello = Some(now);
        let (user, users) = self.seat;
        let hello = self.packet(
            now,
            0,
            Body::Hello { session_id: self.id, rate_hz: self.rate_hz, user, users },
        );
        out.push(hello);
    }

    /// Ends the session: queues [`BYE_REPEAT`] Byes (once; later calls queue nothing).
    pub fn close(&mut self, now: Duration, out: &mut Outbox) {
        if self.closed {
            return;
        }
        self.closed = true;
        for _ in 0..BYE_REPEAT {
            let bye = self.packet(now, 0, Body::Bye { session_id: self.id });
            out.push(bye);
        }
    }
}

/// A fresh session id: clock nanoseconds mixed with the process id, so that a restarted
/// process is recognised as new.
pub fn new_session_id() -> u64 {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    // SplitMix64 finalizer for a well-spread id.
    let mut z = nanos ^ (u64::from(std::process::id()) << 32);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(k: u64) -> Duration {
        Duration::from_millis(k)
    }

    fn hellos(out: &mut Outbox) -> Vec<Packet> {
        std::iter::from_fn(|| out.pop()).filter(|p| matches!(p.body, Body::Hello { .. })).collect()
    }

    #[test]
    fn the_handshake_converges_when_an_answer_is_lost() {
        let (mut a, mut b) = (Session::new(1, 1, 1000.0), Session::new(2, 1, 1000.0));
        let (mut out_a, mut out_b) = (Outbox::default(), Outbox::default());
        a.poll(ms(0), &mut out_a);
        let hello_a = hellos(&mut out_a).pop().expect("A announces itself");
        assert_eq!(b.handle(ms(1), &hello_a, &mut out_b), Some(PeerEvent::Joined(1)));
        assert_eq!(hellos(&mut out_b).len(), 1, "B answers…");
        // …but the answer is lost. A, still not knowing B, says Hello again 100 ms later.
        a.poll(ms(100), &mut out_a);
        let again = hellos(&mut out_a).pop().expect("A repeats its Hello");
        assert_eq!(b.handle(ms(101), &again, &mut out_b), None, "no new session for B");
        let answer = hellos(&mut out_b).pop().expect("B answers the repeat");
        assert_eq!(a.handle(ms(102), &answer, &mut out_a), Some(PeerEvent::Joined(2)));
        assert_eq!((a.peer(), b.peer()), (Some(2), Some(1)));
        // A greets its new peer once; B, which knows A and answered just now, stays quiet.
        for p in hellos(&mut out_a) {
            assert_eq!(b.handle(ms(103), &p, &mut out_b), None);
        }
        assert!(out_b.pop().is_none());
        // Converged: nobody says Hello any more.
        a.poll(ms(500), &mut out_a);
        b.poll(ms(500), &mut out_b);
        assert!(out_a.pop().is_none() && out_b.pop().is_none());
    }

    #[test]
    fn repeated_hellos_are_answered_at_the_hello_rate_at_most() {
        let mut b = Session::new(2, 1, 1000.0);
        let mut out = Outbox::default();
        let hello =
            Packet { dof: 1, sequence: 0, sent_ns: 0, echo_ns: 0, body: Body::hello(1, 1000.0) };
        for k in 0..50 {
            b.handle(ms(k), &hello, &mut out);
        }
        assert_eq!(hellos(&mut out).len(), 1, "a flood of Hellos in 50 ms gets one answer");
        b.handle(ms(150), &hello, &mut out);
        assert_eq!(hellos(&mut out).len(), 1, "and another one after the interval");
    }

    #[test]
    fn sequence_numbers_count_state_packets_only() {
        let mut s = Session::new(1, 1, 1000.0);
        let state = Body::DeviceState(Default::default());
        let a = s.packet(ms(0), 0, state);
        let hello = s.packet(ms(0), 0, Body::hello(1, 1000.0));
        let b = s.packet(ms(1), 0, state);
        assert_eq!((a.sequence, hello.sequence, b.sequence), (1, 1, 2));
    }
}
