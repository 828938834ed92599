//! Recording sessions to [MCAP](https://mcap.dev) files, and reading them back.
//!
//! Every simulation and every live node can record: the simulator writes its whole trace
//! ([`write_trace`]); a live node hands records to a [`Recorder`], whose writer thread owns
//! the file, through a bounded queue that never blocks the loop.
//!
//! # What a file holds
//!
//! A metadata record `steadyhand.session` (see [`SessionInfo::to_metadata`]: role, scenario
//! as TOML, compensator, dof, dt, rate, seed, log-time base, versions), then one channel per
//! signal group. The JSON topics have message encoding `json` and a `jsonschema` schema
//! (`"type": "object"`, no `$ref`, generated from [`schema::TOPICS`]), so Foxglove plots every
//! numeric field (`/device.x_m[0]`, `/forces.f_e[0]`; vectors are arrays, one entry per DOF):
//!
//! | topic | written by | fields |
//! |---|---|---|
//! | `/device` | sim, device | `t`, `x_m`, `v_m`, `x_h`, `v_h` |
//! | `/ve` | sim, VE | `t`, `x_mr`, `v_mr`, `x_e`, `v_e` |
//! | `/forces` | sim (`f_h`, `f_e`, `f_e_recv`), device (`f_h`, `f_e_recv`, `force`, `gain`), VE (`f_e`) | |
//! | `/delays` | sim (`tau1`, `tau2`), device (`tau1`), VE (`tau2`) | delay in force of the samples sent this step (live: the emulator profile's base delay) |
//! | `/loop` | live nodes, every tick | `t`, `tick`, `period_us`, `period_error_us`, `compute_us` |
//! | `/link` | live nodes, every 100 ms | packet, decode, newest-wins and emulator counters; RTT on the device |
//! | `/watchdog` | device, on each change | `t`, `from`, `to`, `state` (0 waiting, 1 connected, 2 lost), `gain` |
//! | `/recorder` | the recorder, at every flush | `written`, `dropped`, `queue_capacity` |
//! | `/packets/tx`, `/packets/rx` | live nodes | raw frames |
//!
//! A shared recording — a simulated shared run ([`write_shared_trace`]) or a live shared VE
//! ([`Recorder::create_shared`]) — has each per-user topic ([`schema::Topic::per_user`]:
//! `/device`, `/ve`, `/forces`, `/delays`, `/link`, `/watchdog`) once per user under
//! `/users/{i}/`, the node's `/loop`, `/recorder` and packets once, and, for a rigid world, the
//! scene as Foxglove `SceneUpdate` messages on `/scene` ([`shared`], [`scene`]).
//!
//! The packet topics carry each frame's bytes exactly as sent or received (layout in
//! [`steadyhand_transport::packet`]): message encoding `steadyhand-wire`, schema `steadyhand.WireFrame`
//! whose data is the layout as text ([`schema::WIRE_SCHEMA_TEXT`]), channel metadata
//! `direction` (`tx`/`rx`) and `wire_version`.
//!
//! `log_time` is the simulation time (`round(t · 10⁹)` ns, `t = k·dt`) for the simulator and
//! the node's monotonic time since its start for live nodes (the time stamped into the
//! packets' `sent_ns`). `publish_time` equals `log_time`.
//!
//! Numbers are written by `serde_json` in the shortest form that parses back to the same
//! f64, so a simulated trace reads back bit for bit ([`Recording::trace`]). JSON has no NaN or
//! infinity: a non-finite value is written as `null` and reads back as NaN.
//!
//! # Never blocking the loop
//!
//! [`RecordSender::try_record`] puts a fixed-size [`Record`] into a bounded queue
//! ([`RecorderConfig::queue_capacity`]) without blocking or allocating; if the writer has
//! fallen behind and the queue is full, the record is dropped and counted. The count goes
//! into the file at every flush (a `/recorder` message) and at the end (the
//! `steadyhand.recorder` metadata record); [`Recording::dropped`] reads it back. A live
//! node's recording also ends with a [`LINK_METADATA`] record (`steadyhand.link`): whether
//! its datagrams were sealed, how the handshake ended and the link's final counters
//! (`Recorder::finish_with`).
//!
//! # Crash safety
//!
//! The writer ends the open chunk and flushes the file at least every
//! [`RecorderConfig::flush_interval`] (1 s by default). Chunks are assembled in memory and
//! written whole, so a process killed with SIGKILL leaves a file whose records up to the last
//! flush are intact; [`Recording::read`] scans from the start and reads that prefix
//! ([`Recording::complete`] is then false). Compression is zstd (single-threaded, in the
//! writer thread) by default.

pub mod reader;
pub mod scene;
pub mod schema;
pub mod shared;
mod tap;
mod trace_file;
mod writer;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use steadyhand_core::{CompensatorKind, Scenario};
use thiserror::Error;

pub use reader::{ChannelInfo, Frames, Recording, Table};
pub use schema::{
    DelayRecord, DeviceRecord, DofVec, EnvironmentRecord, ForceRecord, FrameRecord, LinkRecord,
    LoopRecord, Record, WatchdogRecord,
};
pub use shared::{ScenePart, SharedLayout};
pub use tap::TapLink;
pub use trace_file::{BodyPath, log_time_of, write_shared_trace, write_trace, write_trace_to};
pub use writer::{
    LINK_METADATA, McapSink, RECORDER_METADATA, RecordSender, Recorder, RecordingStats,
    SESSION_METADATA,
};

/// Version of the recording layout (topics and fields) written into the session metadata.
pub const FORMAT_VERSION: u32 = 1;

/// Why recording or reading failed.
#[derive(Debug, Error)]
pub enum RecordError {
    /// The file could not be created, written or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The MCAP library failed (writing, or a file too damaged to start reading).
    #[error("mcap: {0}")]
    Mcap(#[from] mcap::McapError),
    /// Invalid input: a bad configuration, a file that is not a steadyhand recording, a
    /// trace that does not fit its session.
    #[error("{0}")]
    Format(String),
    /// The writer thread panicked (a bug); the file may be unfinished.
    #[error("the recorder's writer thread panicked")]
    WriterPanicked,
}

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    /// None: largest files, least CPU.
    None,
    /// zstd (the default; what Foxglove and the `mcap` tools expect most).
    #[default]
    Zstd,
    /// LZ4: faster, larger.
    Lz4,
}

/// How a [`Recorder`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecorderConfig {
    /// Records the queue holds before new ones are dropped (≥ 1). The default, 32 768, is
    /// about 3 s of a 1 kHz node's records.
    pub queue_capacity: usize,
    /// Longest time between flushes (> 0); 1 s by default.
    pub flush_interval: Duration,
    /// Chunk compression.
    pub compression: Compression,
}

impl Default for RecorderConfig {
    fn default() -> Self {
        Self {
            queue_capacity: 32_768,
            flush_interval: Duration::from_secs(1),
            compression: Compression::Zstd,
        }
    }
}

impl RecorderConfig {
    /// Rejects a zero capacity or flush interval.
    pub fn validate(&self) -> Result<(), RecordError> {
        if self.queue_capacity == 0 {
            return Err(RecordError::Format("recorder queue_capacity must be at least 1".into()));
        }
        if self.flush_interval.is_zero() {
            return Err(RecordError::Format("recorder flush_interval must be positive".into()));
        }
        Ok(())
    }
}

/// What the session metadata record says about a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionInfo {
    /// `sim`, `device` or `ve`.
    pub role: String,
    /// The scenario as TOML ([`Scenario::to_toml_string`]).
    pub scenario: String,
    /// The scenario's name.
    pub scenario_name: String,
    /// Compensator name.
    pub compensator: String,
    /// Degrees of freedom.
    pub dof: u8,
    /// Step (s).
    pub dt: f64,
    /// Loop rate (Hz): 1/dt for the simulator, the paced rate for a live node.
    pub rate_hz: f64,
    /// Seed of the random generators (the network emulator), if any.
    pub seed: Option<u64>,
    /// What log times count: `sim` (simulation time) or `monotonic` (node time).
    pub log_time: String,
    /// Anything else worth keeping (transport, addresses, delay profile…).
    pub extra: BTreeMap<String, String>,
}

impl SessionInfo {
    fn base(
        role: &str,
        scenario: &Scenario,
        compensator: CompensatorKind,
        rate_hz: f64,
        log_time: &str,
    ) -> Result<Self, RecordError> {
        let dof = u8::try_from(scenario.dof)
            .ok()
            .filter(|d| (1..=steadyhand_transport::packet::MAX_DOF as u8).contains(d))
            .ok_or_else(|| RecordError::Format(format!("dof {} out of range", scenario.dof)))?;
        Ok(Self {
            role: role.to_owned(),
            scenario: scenario
                .to_toml_string()
                .map_err(|e| RecordError::Format(format!("scenario as TOML: {e}")))?,
            scenario_name: scenario.name.clone(),
            compensator: compensator.name().to_owned(),
            dof,
            dt: scenario.dt,
            rate_hz,
            seed: None,
            log_time: log_time.to_owned(),
            extra: BTreeMap::new(),
        })
    }

    /// A simulation of `scenario` with `compensator` (log time = simulation time).
    pub fn simulation(
        scenario: &Scenario,
        compensator: CompensatorKind,
    ) -> Result<Self, RecordError> {
        Self::base("sim", scenario, compensator, 1.0 / scenario.dt, "sim")
    }

    /// A live node (`role` `device` or `ve`) at `rate_hz` (log time = node monotonic time).
    pub fn live(
        role: &str,
        scenario: &Scenario,
        compensator: CompensatorKind,
        rate_hz: f64,
        seed: Option<u64>,
    ) -> Result<Self, RecordError> {
        let mut s = Self::base(role, scenario, compensator, rate_hz, "monotonic")?;
        s.seed = seed;
        Ok(s)
    }

    /// The metadata map: `role`, `scenario` (TOML), `scenario_name`, `compensator`, `dof`,
    /// `dt`, `rate_hz`, `seed` (`none` if none), `log_time`, `steadyhand_version`,
    /// `wire_version`, `format_version`, then `extra`.
    pub fn to_metadata(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        let mut put = |k: &str, v: String| {
            m.insert(k.to_owned(), v);
        };
        put("role", self.role.clone());
        put("scenario", self.scenario.clone());
        put("scenario_name", self.scenario_name.clone());
        put("compensator", self.compensator.clone());
        put("dof", self.dof.to_string());
        put("dt", self.dt.to_string());
        put("rate_hz", self.rate_hz.to_string());
        put("seed", self.seed.map_or_else(|| "none".to_owned(), |s| s.to_string()));
        put("log_time", self.log_time.clone());
        put("steadyhand_version", env!("CARGO_PKG_VERSION").to_owned());
        put("wire_version", steadyhand_transport::packet::VERSION.to_string());
        put("format_version", FORMAT_VERSION.to_string());
        for (k, v) in &self.extra {
            m.entry(k.clone()).or_insert_with(|| v.clone());
        }
        m
    }
}
