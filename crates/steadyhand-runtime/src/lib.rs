//! steadyhand runtime: the device and VE nodes as sans-IO state machines, and the host that
//! drives one over a real link.
//!
//! Like quinn-proto beside quinn: a node ([`DeviceNode`], [`EnvironmentNode`]: one user's VE
//! or a shared one of K users) owns compensator halves from the core (the same code the
//! simulator runs), its safety (force limiter, link watchdog on the device; plausibility
//! checks, non-finite guard, smooth playout and seats on the VE) and the handshake, but no
//! socket and no clock. Datagrams go in with `handle_datagram(now, from, bytes)`, a tick runs
//! with `tick(now)`, packets come out of `poll_transmit()` with where they go. Every
//! behaviour is therefore testable on a manual clock, packet by packet. [`Host`] adds the
//! I/O, the same for every node ([`Node`]): an endpoint from a [`LinkSpec`] (UDP to one peer
//! or a socket for many, iceoryx2 with feature `shm`, Zenoh with feature `zenoh`, or the
//! app's own), each seat's network emulation, pacing ([`Pacer`]) on a clock it is given,
//! MCAP recording (feature `record`) and the end-of-session drain.
//!
//! The architecture, with the loop and its invariants, is in the repository's
//! `docs/ARCHITECTURE.md`.

#![deny(missing_docs)]

pub mod clock;
pub mod connection;
pub mod device;
pub mod device_node;
pub mod environment_node;
mod error;
pub mod host;
pub mod identify;
pub mod link_options;
mod link_spec;
pub mod node;
pub mod pacer;
pub mod peer_clock;
mod port;
pub mod realtime;
#[cfg(feature = "record")]
pub mod recording;
pub mod report;
pub mod safety;
pub mod seat;
mod seats;
pub mod session;

use hdrhistogram::Histogram;
use serde::Serialize;

pub use clock::HostClock;
pub use device::{
    DeviceError, DeviceReading, DeviceSpec, HapticDevice, PLAUSIBLE_FORCE_FACTOR, SimulatedDevice,
};
pub use device_node::{
    DeviceHalfFactory, DeviceNode, DeviceNodeConfig, DeviceNodeStats, DeviceTick,
};
pub use environment_node::{
    EnvironmentHalfFactory, EnvironmentNode, EnvironmentNodeConfig, EnvironmentNodeStats,
    EnvironmentTick,
};
pub use error::{HostError, NodeError};
pub use host::{
    Host, HostReport, LOCK_STEP_WINDOW, LinkSpec, LocalHost, MAX_UNDECODABLE_PER_TICK, Transport,
};
pub use identify::{IdentifyError, NoisySensor, identify_device, identify_simulated};
pub use link_options::{
    EmulationOptions, Field, LinkOptions, OptionsError, TransportKind, ZenohOptions,
    ZenohSessionMode,
};
pub use node::{Destination, Node, PeerId};
pub use pacer::{LoopSummary, Overrun, Pacer};
pub use peer_clock::{CLOCK_CATCH_UP, CLOCK_FALLBACK};
pub use realtime::{Realtime, RealtimeError, RealtimeMode};
#[cfg(feature = "record")]
pub use recording::{NodeRecorder, RecordingReport};
pub use report::{LinkPackets, PacketReport, SeatPackets};
pub use safety::{ForceLimiter, LinkEvent, LinkState, Watchdog, WatchdogConfig};
pub use seat::{Seat, ask_for_seat};
pub use session::{PeerEvent, Session, new_session_id};

/// Percentiles of a latency histogram in milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RttSummary {
    /// Samples.
    pub count: u64,
    /// Median (ms).
    pub p50_ms: f64,
    /// 99th percentile (ms).
    pub p99_ms: f64,
    /// 99.9th percentile (ms).
    pub p999_ms: f64,
    /// Largest (ms).
    pub max_ms: f64,
}

impl RttSummary {
    /// The summary of a histogram of nanoseconds.
    pub fn of(h: &Histogram<u64>) -> Self {
        let ms = |ns: u64| ns as f64 / 1e6;
        if h.is_empty() {
            return Self { count: 0, p50_ms: 0.0, p99_ms: 0.0, p999_ms: 0.0, max_ms: 0.0 };
        }
        Self {
            count: h.len(),
            p50_ms: ms(h.value_at_quantile(0.5)),
            p99_ms: ms(h.value_at_quantile(0.99)),
            p999_ms: ms(h.value_at_quantile(0.999)),
            max_ms: ms(h.max()),
        }
    }
}
