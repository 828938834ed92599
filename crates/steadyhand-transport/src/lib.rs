//! steadyhand transport: the wire format, the links that carry it, a network emulator and the
//! receiving policy.
//!
//! - [`packet`]: the versioned, checksummed, little-endian frame format (layout table there),
//!   [`encode`] / [`decode`] without allocation.
//! - [`link`]: the object-safe [`Link`] trait every transport implements, carrying encoded
//!   frames: [`UdpLink`] (UDP datagrams to one peer, foreign sources dropped and counted),
//!   [`ShmLink`] (iceoryx2 publish-subscribe in shared memory), `ZenohLink` (Zenoh
//!   publish-subscribe between sites, feature `zenoh`) and [`InProcessLink`] (a connected
//!   pair in one process); [`PeerServer`]: one endpoint through which a node reaches its
//!   peers ([`UdpServer`], `ZenohServer`, [`LinkSet`]: a single-peer link is a server with
//!   one fixed peer).
//! - [`emulator`]: [`DelayLine`], the emulated network of one direction, and [`Emulated`],
//!   which wraps any link in one: it delays (constant, any
//!   [`DelayProfile`](steadyhand_core::delay::DelayProfile), jitter), loses (Bernoulli,
//!   Gilbert–Elliott) and duplicates frames, reproducibly from a seed, on an injectable
//!   [`Clock`].
//! - [`receiver`]: the [`NewestWins`] filter; [`endpoint`]: [`Endpoint`], a boxed link plus
//!   encode/decode plus newest-wins plus error counters.
//! - [`secure`]: [`SecureChannel`], a sans-IO Noise IK channel (handshake, sealed datagrams,
//!   [`ReplayWindow`]); [`secure_link`]: [`SecureLink`], any link through it.
//!
//! This crate carries frames and nothing else: it knows the payload types of the MMSP loop
//! (device state, environment force) but nothing of compensators, scenarios or recordings
//! (those are `steadyhand-runtime` and `steadyhand-record`). The iceoryx2 link is behind the
//! cargo feature `shm` (on by default), the Zenoh links behind `zenoh` (off by default: Zenoh
//! and its async runtime add minutes to a build).

//!
//! ```
//! use steadyhand_transport::{Body, DeviceState, Endpoint, InProcessLink, Link, Packet};
//!
//! // Two ends of an in-process link; the VE end speaks packets through an Endpoint.
//! use steadyhand_core::ForwardSample;
//! let (mut device, ve) = InProcessLink::pair();
//! let mut ve = Endpoint::new(Box::new(ve), 1).unwrap();
//! let mut state = DeviceState::default();
//! state.x[0] = 0.1; // x_h (m)
//! let packet = Packet { dof: 1, sequence: 1, sent_ns: 0, echo_ns: 0, body: Body::DeviceState(state) };
//! device.send(&steadyhand_transport::encode_to_vec(&packet).unwrap()).unwrap();
//! device.send(b"not a packet").unwrap();
//! let got = ve.poll().unwrap().expect("the state arrived");
//! assert_eq!(got, packet);
//! assert_eq!(ve.stats().decode_errors.total(), 1, "the garbage was dropped and counted");
//! // The next poll finds nothing new; the sample a VE half takes is still held.
//! assert!(ve.poll().unwrap().is_none());
//! let x_h: Option<ForwardSample<1>> = ve.latest_device_state::<1>().get().copied();
//! assert_eq!(x_h.map(|s| s.x[0]), Some(0.1));
//! ```
#![deny(missing_docs)]

mod checksum;
pub mod clock;
pub mod emulator;
pub mod endpoint;
pub mod in_process;
pub mod keys;
pub mod link;
pub mod packet;
pub mod peer_server;
mod peer_table;
#[cfg(unix)]
mod readable;
pub mod receiver;
pub mod replay;
pub mod samples;
pub mod secure;
pub mod secure_link;
pub mod secure_server;
#[cfg(feature = "shm")]
pub mod shm;
pub mod udp;
pub mod udp_server;
#[cfg(feature = "zenoh")]
pub mod zenoh_link;

/// The Zenoh crate these links are built on, for an app that talks to the same sessions.
#[cfg(feature = "zenoh")]
pub use ::zenoh;
pub use clock::{Clock, ManualClock, MonotonicClock};
pub use emulator::{
    DelayLine, Emulated, EmulatorConfig, EmulatorConfigError, EmulatorStats, Jitter, Loss,
};
pub use endpoint::{DecodeErrorCounts, Endpoint, EndpointError, EndpointStats, Inbound, Inbox};
pub use in_process::InProcessLink;
pub use link::{DEFAULT_SPIN, Link, LinkError, LinkStats, MAX_FRAME_LEN, Side, Wait, spin_until};
pub use packet::{
    ANY_USER, Body, DecodeError, DeviceState, EncodeError, EnvironmentForce, MAX_DOF,
    MAX_PACKET_LEN, Packet, PacketKind, Refusal, decode, decode_expecting_dof, encode,
    encode_to_vec,
};
pub use peer_server::{Joined, LinkSet, PeerServer};
pub use receiver::{Arrival, MAX_SEQUENCE_JUMP, NewestWins, NewestWinsStats};
pub use replay::ReplayWindow;
pub use secure::{
    HandshakeBook, RejectReason, SecureChannel, SecureConfig, SecureError, SecureStats, StaticKeys,
};
pub use secure_link::SecureLink;
pub use secure_server::{SealedServer, SecureServer};
#[cfg(feature = "shm")]
pub use shm::{ShmConfig, ShmLink, ShmLinkThreadsafe};
pub use udp::{MAX_SKIPPED_PER_RECV, UdpLink};
pub use udp_server::UdpServer;
#[cfg(feature = "zenoh")]
pub use zenoh_link::{ZenohConfig, ZenohLink, ZenohMode, ZenohServer};
