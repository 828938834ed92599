//! # steadyhand
//!
//! Networked haptics middleware: force feedback that stays stable when the haptic device and
//! the virtual environment are far apart on a delayed network, with the master-model-based
//! Smith predictor (MMSP).
//!
//! This crate is a facade, like bevy's root crate: it only re-exports the crates of the
//! workspace (the crate map is in `docs/ARCHITECTURE.md`) and holds the `steadyhand` program.
//!
//! | module | crate | what |
//! |---|---|---|
//! | the root | `steadyhand-core` | models, compensator halves, VE, delays, simulator, metrics (no I/O) |
//! | [`transport`] | `steadyhand-transport` | wire format, links (UDP, iceoryx2 with `shm`, in-process), emulator |
//! | [`runtime`] | `steadyhand-runtime` | sans-IO device and VE nodes, and the [`runtime::Host`] that drives one over a link |
//! | [`record`] | `steadyhand-record` | MCAP recording and reading (feature `record`) |
//! | [`physics`] | `steadyhand-world` | the rigid-body shared world (rapier3d-f64) and shared runs (feature `physics`) |
//!
//! Cargo features: `cli` (default: the program, with `shm`, `record` and `physics`), `shm`
//! (iceoryx2), `record` (MCAP), `physics` (rapier3d-f64). An app that embeds the halves over its own link takes
//! `default-features = false`.
//!
//! The core's items and modules are re-exported at the root (`steadyhand::MmspDeviceHalf`,
//! `steadyhand::compensator`); the core crate is deliberately not re-exported as `core`,
//! which would shadow Rust's own `core` after `use steadyhand::*`.
//!
//! ```
//! use std::time::Duration;
//! use steadyhand::runtime::{DeviceNode, DeviceNodeConfig, DeviceSpec, SimulatedDevice};
//! use steadyhand::{CompensatorKind, Metrics, Scenario, simulate};
//!
//! // The paper's figure 4, simulated: MMSP keeps the delayed contact bounded.
//! let scenario = Scenario::preset("fig4").unwrap();
//! let trace = simulate(&scenario, CompensatorKind::Mmsp).unwrap();
//! assert!(Metrics::of(&trace).bounded);
//!
//! // The same device half live: a sans-IO node, ticked by hand here (a `runtime::Host` would
//! // pace it and carry its packets over UDP or shared memory).
//! let device = SimulatedDevice::<1>::new(&scenario, DeviceSpec::new(20.0)).unwrap();
//! let mut node = DeviceNode::new(device, DeviceNodeConfig::from_scenario(&scenario)).unwrap();
//! let tick = node.tick(Duration::ZERO).unwrap();
//! assert_eq!(tick.x_h, tick.x_m, "no force has come back yet: x_c = 0");
//! assert!(node.poll_transmit().is_some(), "a Hello for the VE");
//! ```
#![deny(missing_docs)]

pub use steadyhand_core::*;
#[cfg(feature = "record")]
pub use steadyhand_record as record;
pub use steadyhand_runtime as runtime;
pub use steadyhand_transport as transport;
#[cfg(feature = "physics")]
pub use steadyhand_world as physics;
