//! A session's packet counters as every report gives them — the command line's (`--json`, the
//! tables), the Python nodes' `stats()` — declared once, from the transport's counters: what
//! one seat sent and received ([`SeatPackets`]: the node's receiving policy and that seat's
//! emulated network) and what the endpoint did for every seat together ([`LinkPackets`]:
//! foreign and oversize datagrams, the secure channel). [`PacketReport`] is both, flat, as a
//! node of one seat (a device, a VE of one user) reports its packets.

use serde::Serialize;
use steadyhand_transport::{DecodeErrorCounts, EmulatorStats, EndpointStats, LinkStats};

/// One seat's packets, by cause.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SeatPackets {
    /// Packets sent.
    pub sent: u64,
    /// Frames received (valid or not).
    pub received: u64,
    /// Outgoing packets the emulator lost on purpose.
    pub emulated_lost: u64,
    /// Outgoing packets the emulator delivered out of order.
    pub emulated_reordered: u64,
    /// Frames that failed to decode (all causes).
    pub dropped_decode: u64,
    /// …of which bad checksum.
    pub dropped_bad_checksum: u64,
    /// …of which a NaN/Inf value.
    pub dropped_non_finite: u64,
    /// …of which malformed (truncated, magic, version, kind, length).
    pub dropped_malformed: u64,
    /// …of which the wrong DOF.
    pub dropped_dof_mismatch: u64,
    /// State packets older than one already used (newest wins).
    pub dropped_stale: u64,
    /// State packets repeating the last one used.
    pub dropped_duplicate: u64,
    /// State packets more than 2²⁰ ahead of the newest (forged or corrupt).
    pub dropped_too_far: u64,
    /// State packets never used: sequence numbers an accepted one jumped over (lost on the
    /// way, overwritten in a full receive buffer, or arriving after a newer one).
    pub states_skipped: u64,
    /// Hellos of another session ignored while the running one was alive (stray or forged).
    pub hellos_ignored: u64,
}

impl SeatPackets {
    /// A seat's packets from its receiving counters and its emulator's.
    pub fn new(endpoint: &EndpointStats, emulator: &EmulatorStats) -> Self {
        let d: DecodeErrorCounts = endpoint.decode_errors;
        Self {
            sent: endpoint.packets_sent,
            received: endpoint.frames_received,
            emulated_lost: emulator.lost,
            emulated_reordered: emulator.reordered,
            dropped_decode: d.total(),
            dropped_bad_checksum: d.bad_checksum,
            dropped_non_finite: d.non_finite,
            dropped_malformed: d.malformed(),
            dropped_dof_mismatch: d.dof_mismatch,
            dropped_stale: endpoint.state.stale,
            dropped_duplicate: endpoint.state.duplicate,
            dropped_too_far: endpoint.state.too_far,
            states_skipped: endpoint.state.skipped,
            hellos_ignored: endpoint.hellos_ignored,
        }
    }

    /// Two seats' packets added up.
    pub fn plus(self, o: Self) -> Self {
        Self {
            sent: self.sent + o.sent,
            received: self.received + o.received,
            emulated_lost: self.emulated_lost + o.emulated_lost,
            emulated_reordered: self.emulated_reordered + o.emulated_reordered,
            dropped_decode: self.dropped_decode + o.dropped_decode,
            dropped_bad_checksum: self.dropped_bad_checksum + o.dropped_bad_checksum,
            dropped_non_finite: self.dropped_non_finite + o.dropped_non_finite,
            dropped_malformed: self.dropped_malformed + o.dropped_malformed,
            dropped_dof_mismatch: self.dropped_dof_mismatch + o.dropped_dof_mismatch,
            dropped_stale: self.dropped_stale + o.dropped_stale,
            dropped_duplicate: self.dropped_duplicate + o.dropped_duplicate,
            dropped_too_far: self.dropped_too_far + o.dropped_too_far,
            states_skipped: self.states_skipped + o.states_skipped,
            hellos_ignored: self.hellos_ignored + o.hellos_ignored,
        }
    }
}

/// What the endpoint did, for every seat together.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct LinkPackets {
    /// Datagrams from an address other than a peer's (or, for a server, from sources that
    /// found its table full; on Zenoh a key with no valid user name).
    pub dropped_foreign: u64,
    /// Oversize frames.
    pub dropped_oversize: u64,
    /// Frames a transport's hand-off queue dropped when full (Zenoh: the newest wins).
    pub dropped_queue: u64,
    /// How the datagrams were protected: `authenticated` (sealed, Noise IK), `insecure`
    /// (clear text: anyone who can send from a peer's address speaks for it), `local`
    /// (iceoryx2 on this machine) or `custom` (an app's own link).
    pub security: &'static str,
    /// Whether the datagrams were sealed and authenticated.
    pub authenticated: bool,
    /// Secure handshakes completed.
    pub handshakes: u64,
    /// Datagrams that did not authenticate.
    pub dropped_unauthenticated: u64,
    /// Datagrams replayed.
    pub dropped_replayed: u64,
    /// Handshakes refused: the peer's key is not authorised.
    pub peers_refused: u64,
    /// Handshakes that could not be read: the peer holds another key for us, or another
    /// pre-shared key.
    pub peers_unreadable: u64,
}

impl LinkPackets {
    /// The endpoint's counters, on an endpoint protected as `security` says
    /// ([`crate::LinkSpec::security_name`]).
    pub fn new(link: &LinkStats, security: &'static str) -> Self {
        Self {
            dropped_foreign: link.dropped_foreign,
            dropped_oversize: link.dropped_oversize,
            dropped_queue: link.dropped_queue,
            security,
            authenticated: link.authenticated,
            handshakes: link.handshakes,
            dropped_unauthenticated: link.dropped_unauthenticated,
            dropped_replayed: link.dropped_replayed,
            peers_refused: link.peers_refused,
            peers_unreadable: link.peers_unreadable,
        }
    }
}

/// A node's packets: its seats' added up, and its endpoint's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct PacketReport {
    /// Every seat's packets together (a device's one).
    #[serde(flatten)]
    pub seats: SeatPackets,
    /// The endpoint's.
    #[serde(flatten)]
    pub link: LinkPackets,
}

impl PacketReport {
    /// The packets of seats `seats` over an endpoint of counters `link`, protected as
    /// `security` says.
    pub fn new(
        seats: impl IntoIterator<Item = SeatPackets>,
        link: &LinkStats,
        security: &'static str,
    ) -> Self {
        let seats = seats.into_iter().fold(SeatPackets::default(), SeatPackets::plus);
        Self { seats, link: LinkPackets::new(link, security) }
    }
}
