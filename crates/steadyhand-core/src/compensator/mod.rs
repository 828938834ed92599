//! Delay compensators, each split into a device half and a VE half.
//!
//! A compensator is two plain values with a `step`, one on each side of the network
//! (sans-IO: docs/ARCHITECTURE.md, "Crate map"). The simulator, the live runtime nodes and the Python bindings all
//! drive them through the same two traits, so a new scheme plugs in by implementing
//! [`DeviceHalf`] and [`EnvironmentHalf`] and adding a [`CompensatorKind`] arm.
//!
//! Per step k the contract is:
//! - device side: `DeviceHalf::step(x_m[k], ẋ_m[k], newest BackwardSample)` returns the
//!   force to command on the device during the step and the [`ForwardSample`] to send;
//! - VE side: `EnvironmentHalf::reference(newest ForwardSample)` returns (x_mr, ẋ_mr) for the
//!   VE; the VE computes F_e\[k\]; then `EnvironmentHalf::feedback(F_e[k])` returns the
//!   [`BackwardSample`] to send. Exactly one `reference` then one `feedback` per step.
//!
//! The received sample is a [`Latest`]: the newest sample that has arrived so far, held
//! between arrivals (not what arrived in this step — a step without an arrival keeps the last
//! one). [`Latest::none`], before anything arrives, is treated as zero.
//!
//! # The compensators and the papers they follow
//!
//! | name | scheme | follows | device half | VE half |
//! | --- | --- | --- | --- | --- |
//! | `none` | no compensation, eq. (1) | — | [`UncompensatedDeviceHalf`] | [`UncompensatedEnvironmentHalf`] |
//! | `smith` | classic Smith predictor, figure 1 | Smith (1957); the paper's §2 | [`UncompensatedDeviceHalf`] | [`SmithEnvironmentHalf`] |
//! | `wave` | wave variables | Niemeyer & Slotine (1991, 2004) | [`WaveDeviceHalf`] | [`WaveEnvironmentHalf`] |
//! | `tdpa` | time-domain passivity approach | Ryu & Hannaford (2002); Ryu, Kwon & Hannaford (2004); Artigas et al. (2010) | [`TdpaDeviceHalf`] | [`TdpaEnvironmentHalf`] |
//! | `mmsp` | master-model-based Smith predictor, figure 3 (operator-aware with a hand estimate, [`crate::hand`]) | the paper's §3 | [`MmspDeviceHalf`] | [`MmspEnvironmentHalf`] |
//!
//! # What travels in the packet slots
//!
//! The wire format is the same for every compensator: device → VE carries `x`, `v` (N-vectors)
//! and a scalar `energy`; VE → device carries `f` (N-vector) and `energy`.
//!
//! | scheme | `ForwardSample::x` | `ForwardSample::v` | `ForwardSample::energy` | `BackwardSample::f` | `BackwardSample::energy` |
//! | --- | --- | --- | --- | --- | --- |
//! | none, smith | x_m | ẋ_m | 0 | F_e | 0 |
//! | mmsp | x_h = x_m + x_c | ẋ_h | 0 | F_e | 0 |
//! | wave | x_m (drift correction only) | u_m/√(2b) (m/s) | 0 | v_s·√(b/2) (N) | 0 |
//! | tdpa | x_m (to start x_sd) | ẋ_m | E_m^in (J, cumulative) | F_e | E_s^in (J, cumulative) |
//!
//! Every slot keeps its physical unit (m, m/s, N, J), so the live nodes' plausibility limits
//! and force limiter apply unchanged. The details are in each half's docs.

mod mmsp;
mod none;
mod smith;
mod tdpa;
mod wave;

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

pub use mmsp::{MmspDeviceHalf, MmspEnvironmentHalf};
pub use none::{UncompensatedDeviceHalf, UncompensatedEnvironmentHalf};
pub use smith::{MAX_ESTIMATE_STEPS, SmithEnvironmentHalf, SmithParams};
pub use tdpa::{TdpaDeviceHalf, TdpaEnvironmentHalf, TdpaParams};
pub use wave::{WaveDeviceHalf, WaveEnvironmentHalf, WaveParams};

use crate::analysis::HandImpedance;
use crate::error::{ParamError, finite};
use crate::hand::HandParams;
use crate::model::{MassDamperParams, Vector};

/// The newest sample received so far, held between arrivals: what a half is given every step.
///
/// An arrival replaces it ([`Latest::arrive`]); a step without one keeps it. Halves take
/// `&Latest<…>` rather than an `Option` so that "what arrived in this call" (a transport
/// poll result, `None` on most ticks of a slower peer) cannot be passed by mistake: under
/// MMSP that would make x_mr = x_h − x_s jump to −x_s on every tick without a packet.
///
/// ```
/// use steadyhand_core::{BackwardSample, Latest, Vector};
/// let mut latest = Latest::none();
/// assert!(latest.get().is_none());
/// latest.arrive(BackwardSample { f: Vector::<1>::new(2.0), energy: 0.0 });
/// // A tick without a packet: nothing to do, the sample is still there.
/// assert_eq!(latest.get().map(|s| s.f[0]), Some(2.0));
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Latest<T>(Option<T>);

impl<T> Default for Latest<T> {
    fn default() -> Self {
        Self(None)
    }
}

impl<T> Latest<T> {
    /// Nothing received yet.
    pub const fn none() -> Self {
        Self(None)
    }

    /// Holding `sample`.
    pub const fn of(sample: T) -> Self {
        Self(Some(sample))
    }

    /// A new sample arrived: it replaces the held one.
    pub fn arrive(&mut self, sample: T) {
        self.0 = Some(sample);
    }

    /// The held sample, if any has arrived.
    pub fn get(&self) -> Option<&T> {
        self.0.as_ref()
    }

    /// Forgets the held sample (a new session starts).
    pub fn clear(&mut self) {
        self.0 = None;
    }
}

/// What the device half sends to the VE each step (device → VE, delayed by τ1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForwardSample<const N: usize> {
    /// Position-like signal: x_h for MMSP, x_m without compensation (m).
    pub x: Vector<N>,
    /// Its velocity: ẋ_h or ẋ_m (m/s).
    pub v: Vector<N>,
    /// Energy carried for passivity-based schemes (J); 0 for MMSP and none.
    pub energy: f64,
    /// MMSP with an online hand estimate: the (K̂_h, B̂_h) the device's copy used this step,
    /// which the VE's copy applies with the sample (both copies then run the same parameter
    /// sequence, [`crate::hand::HandEstimator`]); none otherwise.
    pub hand: Option<HandImpedance>,
}

/// What the VE half sends back each step (VE → device, delayed by τ2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BackwardSample<const N: usize> {
    /// Force-like signal: F_e (N).
    pub f: Vector<N>,
    /// Energy carried for passivity-based schemes (J); 0 for MMSP and none.
    pub energy: f64,
}

/// The device half's output for one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceCommand<const N: usize> {
    /// The fed-back force to render on the device during this step, in F_e's sign
    /// convention: the device is pushed with `−f_e_recv` (for MMSP and none: `α F_e(t − τ2)`;
    /// the same name as in traces, recordings and the runtime's `DeviceTick`).
    pub f_e_recv: Vector<N>,
    /// Sample to send to the VE.
    pub sample: ForwardSample<N>,
}

/// The device-side half of a compensator.
pub trait DeviceHalf<const N: usize> {
    /// One step with the measured device state (x_m, ẋ_m) and the newest sample received
    /// from the VE.
    fn step(
        &mut self,
        x_m: &Vector<N>,
        v_m: &Vector<N>,
        received: &Latest<BackwardSample<N>>,
    ) -> DeviceCommand<N>;
}

/// The VE-side half of a compensator.
pub trait EnvironmentHalf<const N: usize> {
    /// The reference (x_mr, ẋ_mr) the VE's coupling follows this step, from the newest
    /// sample received from the device.
    fn reference(&mut self, received: &Latest<ForwardSample<N>>) -> (Vector<N>, Vector<N>);

    /// Takes the force F_e the VE computed against that reference; returns what to send back.
    ///
    /// Sign convention: F_e is the force with which the coupling pulls the VE's probe toward
    /// the reference (x_mr, ẋ_mr), `F_e = K_c (x_mr − x_e) + B_c (ẋ_mr − ẋ_e)`; pressing into a
    /// wall gives an F_e pointing into it. The device renders `−α F_e(t − τ2)`: it is pushed
    /// back out ([`DeviceCommand::f_e_recv`]).
    fn feedback(&mut self, f_e: &Vector<N>) -> BackwardSample<N>;

    /// Shifts every later reference by `−dx`, `−dv` (x_mr ← x_mr − dx, ẋ_mr ← ẋ_mr − dv), if
    /// the half can: returns whether it did. A VE node uses it at the first sample of a
    /// session whose probe had to be placed away from the reference (out of a wall, its
    /// velocity into the wall removed), so the coupling starts relaxed and at rest instead of
    /// stretched — a restarted VE then brings the force back smoothly. MMSP does it by
    /// offsetting its model copy (x_s, ẋ_s), harmless since x_s only ever enters as x_h − x_s;
    /// the default, for halves with no such freedom, does nothing.
    fn offset_reference(&mut self, dx: &Vector<N>, dv: &Vector<N>) -> bool {
        let _ = (dx, dv);
        false
    }
}

impl<const N: usize, T: DeviceHalf<N> + ?Sized> DeviceHalf<N> for Box<T> {
    fn step(
        &mut self,
        x_m: &Vector<N>,
        v_m: &Vector<N>,
        received: &Latest<BackwardSample<N>>,
    ) -> DeviceCommand<N> {
        (**self).step(x_m, v_m, received)
    }
}

impl<const N: usize, T: EnvironmentHalf<N> + ?Sized> EnvironmentHalf<N> for Box<T> {
    fn reference(&mut self, received: &Latest<ForwardSample<N>>) -> (Vector<N>, Vector<N>) {
        (**self).reference(received)
    }

    fn feedback(&mut self, f_e: &Vector<N>) -> BackwardSample<N> {
        (**self).feedback(f_e)
    }

    fn offset_reference(&mut self, dx: &Vector<N>, dv: &Vector<N>) -> bool {
        (**self).offset_reference(dx, dv)
    }
}

/// Parameters shared by the compensators: the device model (M̂, B̂), the force gain α and the
/// settings of the baseline schemes. They are deliberately separate from the plant's (M, B):
/// model error is a scenario input.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct CompensatorParams {
    /// M̂, B̂: the device model used by both MMSP halves (and by the classic Smith predictor).
    pub model: MassDamperParams,
    /// α: gain on the fed-back force (paper eq. 3; 1 in the paper).
    pub alpha: f64,
    /// Settings of the classic Smith predictor, wave variables and TDPA.
    #[serde(default)]
    pub baselines: BaselineParams,
    /// K̂_h, B̂_h: the operator's hand in both MMSP model copies (operator-aware MMSP,
    /// [`crate::hand`]); none: plain MMSP.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hand: Option<HandParams>,
}

impl CompensatorParams {
    /// MMSP parameters with the baselines at their defaults (the Smith predictor then has no
    /// delay estimate: set `baselines.smith.delay_estimate` before building it) and no hand
    /// estimate.
    pub fn new(model: MassDamperParams, alpha: f64) -> Self {
        Self { model, alpha, baselines: BaselineParams::default(), hand: None }
    }

    /// Rejects an invalid model or hand estimate, a non-finite α or invalid baseline settings.
    pub fn validate(&self) -> Result<(), ParamError> {
        self.model.validate("model")?;
        if let Some(hand) = &self.hand {
            hand.validate("model.hand")?;
        }
        finite("alpha", self.alpha)?;
        self.baselines.validate("baselines")?;
        Ok(())
    }
}

/// Settings of the baseline compensators the paper compares MMSP with. A scenario carries them
/// in its optional `[baselines]` table; every field has a default.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct BaselineParams {
    /// Classic Smith predictor (paper figure 1).
    #[serde(default)]
    pub smith: SmithParams,
    /// Wave variables (Niemeyer & Slotine).
    #[serde(default)]
    pub wave: WaveParams,
    /// Time-domain passivity approach (Ryu & Hannaford; Artigas et al.).
    #[serde(default)]
    pub tdpa: TdpaParams,
}

impl BaselineParams {
    /// Checks every setting; `field` prefixes the error path.
    pub fn validate(&self, field: &str) -> Result<(), ParamError> {
        self.smith.validate(&format!("{field}.smith"))?;
        self.wave.validate(&format!("{field}.wave"))?;
        self.tdpa.validate(&format!("{field}.tdpa"))?;
        Ok(())
    }

    /// Whether every setting is at its default (scenarios then leave the table out of TOML).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// The compensators steadyhand implements, selectable by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "kebab-case")]
pub enum CompensatorKind {
    /// No compensation: delayed position forward, delayed force back (paper eq. 1).
    None,
    /// Classic Smith predictor on the VE side (paper figure 1): needs an estimate of τ1 + τ2.
    Smith,
    /// Wave variables (Niemeyer & Slotine): passive for any constant delay.
    Wave,
    /// Time-domain passivity approach: passivity observers and controllers on both ports
    /// (Ryu & Hannaford; Artigas et al. for delayed channels).
    Tdpa,
    /// Master-model-based Smith predictor (paper eq. 4–5, figure 3).
    Mmsp,
}

/// A device half ready to run, type-erased.
pub type BoxedDeviceHalf<const N: usize> = Box<dyn DeviceHalf<N> + Send>;
/// A VE half ready to run, type-erased.
pub type BoxedEnvironmentHalf<const N: usize> = Box<dyn EnvironmentHalf<N> + Send>;

impl CompensatorKind {
    /// Every kind, in the order tables list them.
    pub const ALL: [CompensatorKind; 5] = [
        CompensatorKind::None,
        CompensatorKind::Smith,
        CompensatorKind::Wave,
        CompensatorKind::Tdpa,
        CompensatorKind::Mmsp,
    ];

    /// The name used on the command line, in files and from Python.
    pub fn name(self) -> &'static str {
        match self {
            CompensatorKind::None => "none",
            CompensatorKind::Smith => "smith",
            CompensatorKind::Wave => "wave",
            CompensatorKind::Tdpa => "tdpa",
            CompensatorKind::Mmsp => "mmsp",
        }
    }

    /// Builds this kind's two halves for steps of `dt` seconds, the pair that
    /// [`CompensatorKind::device_half`] and [`CompensatorKind::environment_half`] box, and
    /// hands them to `visitor` as their own types: code generic over the halves (the
    /// simulator's whole run, [`crate::sim::simulate`]) is then compiled for each pair, with
    /// no virtual call per step. (`tests/sim_dispatch.rs` holds the tables to each other.)
    pub fn with_halves<const N: usize, V: HalvesVisitor<N>>(
        self,
        params: &CompensatorParams,
        dt: f64,
        visitor: V,
    ) -> Result<V::Output, ParamError> {
        params.validate()?;
        let uncompensated = || UncompensatedDeviceHalf::new(params.alpha);
        Ok(match self {
            CompensatorKind::None => {
                visitor.visit(uncompensated(), UncompensatedEnvironmentHalf::new())
            }
            CompensatorKind::Smith => {
                visitor.visit(uncompensated(), SmithEnvironmentHalf::new(params, dt)?)
            }
            CompensatorKind::Wave => visitor
                .visit(WaveDeviceHalf::new(params, dt)?, WaveEnvironmentHalf::new(params, dt)?),
            CompensatorKind::Tdpa => visitor
                .visit(TdpaDeviceHalf::new(params, dt)?, TdpaEnvironmentHalf::new(params, dt)?),
            CompensatorKind::Mmsp => visitor
                .visit(MmspDeviceHalf::new(params, dt)?, MmspEnvironmentHalf::new(params, dt)?),
        })
    }

    /// Builds this kind's device half for steps of `dt` seconds.
    pub fn device_half<const N: usize>(
        self,
        params: &CompensatorParams,
        dt: f64,
    ) -> Result<BoxedDeviceHalf<N>, ParamError> {
        params.validate()?;
        Ok(match self {
            CompensatorKind::None | CompensatorKind::Smith => {
                Box::new(UncompensatedDeviceHalf::new(params.alpha))
            }
            CompensatorKind::Wave => Box::new(WaveDeviceHalf::new(params, dt)?),
            CompensatorKind::Tdpa => Box::new(TdpaDeviceHalf::new(params, dt)?),
            CompensatorKind::Mmsp => Box::new(MmspDeviceHalf::new(params, dt)?),
        })
    }

    /// Builds this kind's VE half for steps of `dt` seconds.
    pub fn environment_half<const N: usize>(
        self,
        params: &CompensatorParams,
        dt: f64,
    ) -> Result<BoxedEnvironmentHalf<N>, ParamError> {
        params.validate()?;
        Ok(match self {
            CompensatorKind::None => Box::new(UncompensatedEnvironmentHalf::new()),
            CompensatorKind::Smith => Box::new(SmithEnvironmentHalf::new(params, dt)?),
            CompensatorKind::Wave => Box::new(WaveEnvironmentHalf::new(params, dt)?),
            CompensatorKind::Tdpa => Box::new(TdpaEnvironmentHalf::new(params, dt)?),
            CompensatorKind::Mmsp => Box::new(MmspEnvironmentHalf::new(params, dt)?),
        })
    }
}

/// What to do with a compensator's pair of halves, whatever their types
/// ([`CompensatorKind::with_halves`]).
pub trait HalvesVisitor<const N: usize> {
    /// What the visit returns.
    type Output;

    /// Takes the device half and the VE half of one compensator.
    fn visit<D, E>(self, device: D, environment: E) -> Self::Output
    where
        D: DeviceHalf<N> + Send + 'static,
        E: EnvironmentHalf<N> + Send + 'static;
}

impl fmt::Display for CompensatorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for CompensatorKind {
    type Err = ParamError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| ParamError::Invalid {
            field: "compensator".into(),
            reason: format!(
                "unknown compensator `{s}` (expected one of: {})",
                Self::ALL.map(|k| k.name()).join(", ")
            ),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_round_trip_through_their_names() {
        for k in CompensatorKind::ALL {
            assert_eq!(k.name().parse::<CompensatorKind>().unwrap(), k);
        }
        assert!("smith-ish".parse::<CompensatorKind>().is_err());
    }
}
