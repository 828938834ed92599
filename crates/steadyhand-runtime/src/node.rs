//! [`Node`]: what the [`Host`](crate::Host) drives — a sans-IO node that takes datagrams
//! from named peers, ticks, and names where each packet it sends goes. The device node
//! ([`crate::DeviceNode`]) has one seat, its VE; the VE node ([`crate::EnvironmentNode`]) one
//! per user of its world.
//!
//! Peers are named by the host's transport ([`PeerId`]: a UDP source address, a Zenoh user,
//! link `i` of a set of links); which peer sits in which seat is the node's business, except
//! that the host tells it which peers can only ever be one seat's ([`Node::bind_peer`]: the
//! one peer of a single-peer link, user i's own iceoryx2 service).

use std::time::Duration;

use steadyhand_transport::{EndpointStats, Packet};

#[cfg(feature = "record")]
use crate::recording::NodeRecorder;
use crate::{NodeError, RttSummary};

/// A peer as the host's transport names it (one per source address, say; link `i` of a
/// set of links is peer `i`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct PeerId(pub u64);

/// Where a packet goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Destination {
    /// To the peer in seat `i`: a VE's user i's device; a device's VE (its one seat, 0).
    /// What goes to a seat goes through that seat's emulated network.
    Seat(usize),
    /// To a peer that holds no seat (a refusal), straight.
    Peer(PeerId),
}

/// A sans-IO node a [`Host`](crate::Host) can drive; the device and VE nodes implement it.
/// `now` is always explicit (node time, monotonic).
pub trait Node {
    /// What a tick did: a device's tick, or every seat's tick of a VE.
    type Tick: ?Sized;

    /// One datagram from peer `from` that arrived at `now`.
    fn handle_datagram(
        &mut self,
        now: Duration,
        from: PeerId,
        frame: &[u8],
    ) -> Result<(), NodeError>;

    /// The Hello timers alone; whether a peer is known.
    fn handshake(&mut self, now: Duration) -> bool;

    /// One tick; what it did is [`Node::last_tick`].
    fn tick(&mut self, now: Duration) -> Result<(), NodeError>;

    /// What the last [`Node::tick`] did.
    fn last_tick(&self) -> &Self::Tick;

    /// The next packet to send and where it goes.
    fn poll_transmit(&mut self) -> Option<(Destination, Packet)>;

    /// The peer a packet for `to` goes to now: the one in that seat (or bound to it), or the
    /// one named; `None` for a seat nobody holds (its Hellos are for nobody).
    fn peer_for(&self, to: Destination) -> Option<PeerId>;

    /// Counts a packet for `to` that went to the link.
    fn count_sent(&mut self, to: Destination);

    /// `peer` can only ever be the one in seat `seat` (a link that is that seat's alone).
    fn bind_peer(&mut self, peer: PeerId, seat: usize);

    /// Ends the session (queues the Byes).
    fn close(&mut self, now: Duration) -> Result<(), NodeError>;

    /// How many seats: 1 for a device, K for a VE of K users.
    fn seats(&self) -> usize;

    /// Seat `seat`'s receiving counters (and packets sent).
    fn endpoint_stats(&self, seat: usize) -> EndpointStats;

    /// Frames that failed to decode so far, in all (a host takes at most
    /// [`MAX_UNDECODABLE_PER_TICK`](crate::MAX_UNDECODABLE_PER_TICK) of them a tick). By
    /// default every seat's count added up.
    fn undecodable(&self) -> u64 {
        (0..self.seats()).map(|s| self.endpoint_stats(s).decode_errors.total()).sum()
    }

    /// The round trip, where the node measures it (the device).
    fn rtt(&self) -> Option<RttSummary> {
        None
    }

    /// Whether the last frame handled was the peer's answer to the newest state this node
    /// sent, with no tick since (the device: [`crate::DeviceNode::answered`]); for
    /// [`Host::step`](crate::Host::step)'s lock-step read. False by default.
    fn answered(&self) -> bool {
        false
    }

    /// Answers the peer's newest state without a tick, where the node answers states (a VE of
    /// one user: [`crate::EnvironmentNode::repeat_reply`]); for a device-clocked loop, when a
    /// tick of its own clock already stood in for that state. Nothing by default.
    fn repeat_reply(&mut self, now: Duration) {
        let _ = now;
    }

    /// Records the last tick (`delay(seat)`: the emulated outgoing delay of that seat now,
    /// s). Nothing by default: a node of an app's own records nothing of its ticks, whatever
    /// features its build turns on.
    #[cfg(feature = "record")]
    fn record_tick(&self, recorder: &NodeRecorder, delay: &dyn Fn(usize) -> f64) {
        let _ = (recorder, delay);
    }
}
