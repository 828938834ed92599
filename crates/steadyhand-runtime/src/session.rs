//! The session handshake both nodes share: Hello until the peer is known, a Hello in reply
//! to every new peer session, Bye at the end.
//!
//! Each node announces itself with a Hello every [`HELLO_INTERVAL`] until it has seen a Hello
//! from its peer, and answers the first Hello of every new peer session (a restarted peer has
//! a new session id). That converges whatever order the processes start in, survives lost
//! Hellos, and tells each side when the other restarted so it can reset its compensator half.

use std::time::Duration;

use steadyhand_transport::{Body, Endpoint, EndpointError, Packet};

/// Period of unanswered Hellos.
pub const HELLO_INTERVAL: Duration = Duration::from_millis(100);
/// How many Byes a node sends when it stops (datagrams may be lost).
pub const BYE_REPEAT: usize = 3;

/// What a received control packet means for the node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerEvent {
    /// A peer session started (first Hello of a new session id).
    Joined(u64),
    /// The peer ended its session.
    Left(u64),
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
            hellos_received: 0,
            byes_received: 0,
        }
    }

    /// The peer's session id, once known.
    pub fn peer(&self) -> Option<u64> {
        self.peer
    }

    /// A packet with the next sequence number, stamped with `now` and the echo.
    pub fn packet(&mut self, now: Duration, echo_ns: u64, body: Body) -> Packet {
        self.sequence += 1;
        Packet {
            dof: self.dof,
            sequence: self.sequence,
            sent_ns: now.as_nanos() as u64,
            echo_ns,
            body,
        }
    }

    /// Handles every queued control packet; returns the last peer event, if any.
    pub fn handle_control(
        &mut self,
        endpoint: &mut Endpoint,
        now: Duration,
    ) -> Result<Option<PeerEvent>, EndpointError> {
        let mut event = None;
        while let Some(p) = endpoint.pop_control() {
            match p.body {
                Body::Hello { session_id, .. } => {
                    self.hellos_received += 1;
                    if self.peer != Some(session_id) {
                        self.peer = Some(session_id);
                        event = Some(PeerEvent::Joined(session_id));
                        self.send_hello(endpoint, now)?;
                    }
                }
                Body::Bye { session_id } => {
                    self.byes_received += 1;
                    if self.peer == Some(session_id) {
                        self.peer = None;
                        event = Some(PeerEvent::Left(session_id));
                    }
                }
                _ => {}
            }
        }
        if self.peer.is_none()
            && self.last_hello.is_none_or(|t| now.saturating_sub(t) >= HELLO_INTERVAL)
        {
            self.send_hello(endpoint, now)?;
        }
        Ok(event)
    }

    fn send_hello(&mut self, endpoint: &mut Endpoint, now: Duration) -> Result<(), EndpointError> {
        self.last_hello = Some(now);
        let hello = self.packet(now, 0, Body::Hello { session_id: self.id, rate_hz: self.rate_hz });
        send_best_effort(endpoint, &hello)
    }

    /// Sends the Byes that end the session.
    pub fn send_bye(
        &mut self,
        endpoint: &mut Endpoint,
        now: Duration,
    ) -> Result<(), EndpointError> {
        for _ in 0..BYE_REPEAT {
            let bye = self.packet(now, 0, Body::Bye { session_id: self.id });
            send_best_effort(endpoint, &bye)?;
        }
        Ok(())
    }
}

/// Sends a packet; a full socket buffer (would-block) loses this one datagram, which the
/// protocol tolerates, so only other failures are errors.
pub fn send_best_effort(endpoint: &mut Endpoint, packet: &Packet) -> Result<(), EndpointError> {
    match endpoint.send_packet(packet) {
        Err(EndpointError::Link(steadyhand_transport::LinkError::WouldBlock)) => Ok(()),
        other => other,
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
