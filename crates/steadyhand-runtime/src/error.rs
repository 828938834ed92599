//! The runtime's two errors: [`NodeError`], why a node could not be built or step (sans-IO,
//! no link involved), and [`HostError`], why the host driving it over a link failed (it
//! holds a [`NodeError`] where the node refused).

use std::time::Duration;

use steadyhand_transport::{EmulatorConfigError, LinkError};
use thiserror::Error;

use crate::device::DeviceError;

/// Why a node could not be built or could not step.
#[derive(Debug, Error)]
pub enum NodeError {
    /// Invalid parameters.
    #[error(transparent)]
    Param(#[from] steadyhand_core::ParamError),
    /// The endpoint or link failed.
    #[error(transparent)]
    Endpoint(#[from] steadyhand_transport::EndpointError),
    /// The link failed while receiving.
    #[error(transparent)]
    Link(#[from] steadyhand_transport::LinkError),
    /// The device failed.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// A packet could not be encoded.
    #[error(transparent)]
    Encode(#[from] steadyhand_transport::EncodeError),
    /// Inconsistent configuration.
    #[error("{0}")]
    Config(String),
    /// A datagram for a user the shared world has no port for.
    #[error("no user {user}: the world serves {users} users (0..{})", .users.saturating_sub(1))]
    UnknownUser {
        /// The user index asked for.
        user: usize,
        /// How many users the world has.
        users: usize,
    },
    /// The VE refused this device a seat (`server full: 2 users`, …).
    #[error("{0}")]
    Refused(String),
    /// The node was closed; it ticks no more.
    #[error("the node is closed")]
    Closed,
    /// Recording could not start or finish.
    #[error("{0}")]
    Record(String),
}

/// Why the host failed.
#[derive(Debug, Error)]
pub enum HostError {
    /// The node refused.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// The emulator settings are invalid.
    #[error(transparent)]
    Emulator(#[from] EmulatorConfigError),
    /// The link could not be opened.
    #[error("{what}: {source}")]
    Open {
        /// What was being opened (e.g. "cannot bind UDP 127.0.0.1:7700").
        what: String,
        /// The cause.
        source: LinkError,
    },
    /// The link refused its configuration (e.g. a peer address no datagram can reach).
    #[error(transparent)]
    Link(LinkError),
    /// Sending failed for another reason than a full buffer (an unreachable or forbidden
    /// peer address, a closed link): the session cannot work.
    #[error("sending to the peer failed: {0}")]
    Send(LinkError),
    /// The link failed while receiving.
    #[error("receiving failed: {0}")]
    Recv(LinkError),
    /// No peer answered in time.
    #[error("no peer answered within {:.1} s", .0.as_secs_f64())]
    NoPeer(Duration),
    /// Stopped (the stop flag was set) before the peer answered.
    #[error("interrupted while waiting for the peer")]
    Interrupted,
    /// Recording failed to start or finish.
    #[error("{0}")]
    Record(String),
}
