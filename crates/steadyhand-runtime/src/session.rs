//! The session handshake both nodes share (Hello until the peer is known, a Hello in reply
//! to every new peer session, Bye at the end) and the outgoing packet queue.
//!
//! Each node announces itself with a Hello every [`HELLO_INTERVAL`] until it has seen a Hello
//! from its peer, and answers the first Hello of every new peer session (a restarted peer has
//! a new session id). That converges whatever order the processes start in, survives lost
//! Hellos, and tells each side when the other restarted so it can reset what belonged to the
//! old peer.
//!
//! Sans-IO: [`Session`] never touches a link. What it wants sent goes into an [`Outbox`],
//! which the node's `poll_transmit` empties (the host sends, a test inspects).

use std::collections::VecDeque;
use std::time::Duration;

use steadyhand_transport::{Body, Packet};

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

    /// Packets waiting.
    pub fn len(&self) -> usize {
        self.queue.len()
    }

    /// Whether nothing is waiting.
    pub fn is_empty(&self) -> bool {
        self.queue.is_empty()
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
    last_hello: Option<Duration>,
    closed: bool,
    /// Hellos received (all, including repeats).
    pub hellos_received: u64,
    /// Byes received.
    pub byes_received: u64,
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
            last_hello: None,
            closed: false,
            hellos_received: 0,
            byes_received: 0,
        }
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
            Body::Hello { session_id, .. } => {
                self.hellos_received += 1;
                if self.peer != Some(session_id) {
                    self.peer = Some(session_id);
                    if !self.closed {
                        self.send_hello(now, out);
                    }
                    return Some(PeerEvent::Joined(session_id));
                }
                None
            }
            Body::Bye { session_id } => {
                self.byes_received += 1;
                if self.peer == Some(session_id) {
                    self.peer = None;
                    return Some(PeerEvent::Left(session_id));
                }
                None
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
        let hello = self.packet(now, 0, Body::Hello { session_id: self.id, rate_hz: self.rate_hz });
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
