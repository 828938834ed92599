//! The live runtime: device-side and VE-side nodes that run the 1 kHz loop over a real link,
//! with device-side safety (force limit, link watchdog).
//!
//! Sans-IO at the bottom, I/O at the edge (design.md §4): the nodes own a compensator half
//! from the core (the same code the simulator runs), a transport [`Endpoint`] and, on the
//! device side, a [`HapticDevice`]. An app calls `step(now)` from its own loop, or uses
//! [`pacer::run`] to get one.
//!
//! [`Endpoint`]: steadyhand_transport::Endpoint

#![deny(missing_docs)]

pub mod device;
pub mod device_node;
pub mod environment_node;
pub mod pacer;
#[cfg(feature = "record")]
pub mod recording;
pub mod safety;
pub mod session;
pub mod wire;

use hdrhistogram::Histogram;
use serde::Serialize;
use thiserror::Error;

pub use device::{DeviceError, DeviceReading, DeviceSpec, HapticDevice, SimulatedDevice};
pub use device_node::{DeviceNode, DeviceNodeConfig, DeviceNodeStats, DeviceTick};
pub use environment_node::{
    EnvironmentNode, EnvironmentNodeConfig, EnvironmentNodeStats, EnvironmentTick,
};
pub use pacer::{LoopSummary, Pacer};
pub use safety::{ForceLimiter, LinkEvent, LinkState, Watchdog, WatchdogConfig};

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
    /// Inconsistent configuration.
    #[error("{0}")]
    Config(String),
}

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
