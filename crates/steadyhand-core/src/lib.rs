//! # steadyhand-core
//!
//! The computation of steadyhand, with no I/O, threads or clocks: device models, the
//! master-model-based Smith predictor (MMSP) of the paper *Stable shared virtual environment
//! haptic interaction under time-varying delay* and the schemes it is compared with, virtual
//! environments, operator models, delay profiles, a deterministic simulator and metrics.
//!
//! The loop (paper figures 1–3):
//!
//! ```text
//!  F_h ─► device (M, B) ─x_m─► MMSP device half ─x_h─► [τ1(t)] ─► MMSP VE half ─x_mr─► VE
//!             ▲                  model M̂, B̂                       model M̂, B̂  ▲       │
//!             └──── F_e(t−τ2) ◄────────────── [τ2(t)] ◄──────────── F_e(t) ───┴───────┘
//! ```
//!
//! Quick start:
//!
//! ```
//! use steadyhand_core::{CompensatorKind, Metrics, Scenario, simulate};
//! let scenario = Scenario::preset("fig4").unwrap();
//! let trace = simulate(&scenario, CompensatorKind::Mmsp).unwrap();
//! assert!(Metrics::of(&trace).bounded);
//! ```
//!
//! Beside MMSP the core implements the schemes the paper compares it with — no compensation,
//! the classic Smith predictor, wave variables and TDPA ([`compensator`] lists which paper each
//! follows) — the transparency metrics that tell them apart ([`metrics`]), a side-by-side
//! [`compare`] and the linear stability [`analysis`] of paper §4.1.
#![deny(missing_docs)]

pub mod analysis;
pub mod arm;
pub mod channel;
mod column_pool;
pub mod compare;
pub mod compensator;
pub mod delay;
pub mod environment;
pub mod error;
pub mod hand;
pub mod identify;
pub mod limits;
pub mod metrics;
pub mod model;
pub mod operator;
pub mod presets;
pub mod scenario;
pub mod shared;
pub mod sim;
pub mod trace;
pub mod users;
pub mod verdict;
pub mod workspace;
pub mod world;

pub use compensator::{
    BackwardSample, BaselineParams, CompensatorKind, CompensatorParams, DeviceCommand, DeviceHalf,
    EnvironmentHalf, ForwardSample, HalvesVisitor, Latest, MmspDeviceHalf, MmspEnvironmentHalf,
    SmithEnvironmentHalf, SmithParams, TdpaDeviceHalf, TdpaEnvironmentHalf, TdpaParams,
    UncompensatedDeviceHalf, UncompensatedEnvironmentHalf, WaveDeviceHalf, WaveEnvironmentHalf,
    WaveParams,
};
pub use delay::DelayProfile;
pub use environment::{EnvironmentConfig, VirtualEnvironment};
pub use error::ParamError;
pub use hand::{HandParams, ModelParams};
pub use metrics::{BoundednessRule, Metrics};
pub use model::{MassDamper, MassDamperParams, Vector};
pub use operator::{Operator, OperatorConfig, Signal};
pub use scenario::Scenario;
pub use shared::SharedSimulator;
pub use sim::{Simulator, UserLoop, simulate};
pub use trace::Trace;
pub use users::UserConfig;
pub use verdict::{Judgement, Verdict, VerdictRule};
pub use world::config::WorldConfig;
pub use world::{ProbeContact, ProbeWorld, World};

/// Largest number of degrees of freedom a scenario, trace or packet may have.
pub const MAX_DOF: usize = 6;
