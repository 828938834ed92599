//! Wave variables (Niemeyer & Slotine, "Stable adaptive teleoperation", IEEE J. Oceanic Eng.
//! 16(1), 1991; "Telemanipulation with time delays", IJRR 23(9), 2004).
//!
//! Instead of x_m forward and F_e back, each side sends a wave built from its power
//! variables with the wave impedance b (N·s/m):
//!
//! ```text
//! u = (b ẋ + F)/√(2b)      forward wave  (device → VE)
//! v = (b ẋ − F)/√(2b)      backward wave (VE → device)
//! ```
//!
//! so that the power into the channel is `F·ẋ = (u² − v²)/2`. A pure delay of the waves stores
//! `½∫_{t−τ1}^t u_m² + ½∫_{t−τ2}^t v_s² ≥ 0`: the channel is passive for **any constant**
//! delay, whatever its size and without knowing it. (Not for time-varying delay: a wave held
//! or dropped by the channel creates or destroys energy.)
//!
//! # The two ports (F in F_e's sign convention: the device is pushed with −F_m)
//!
//! - device side, velocity in, force out: with the received wave v_m,
//!   `F_m = b ẋ_m − √(2b) v_m` is rendered and `u_m = √(2b) ẋ_m − v_m` is sent;
//! - VE side, force in, velocity out: with the received wave u_s, the VE's reference moves with
//!   `ẋ_sd = (√(2b) u_s − F_s)/b` and `v_s = u_s − √(2/b) F_s` is sent back, F_s = F_e.
//!
//! The VE computes F_e *after* it is given its reference, so ẋ_sd\[k\] uses F_e\[k − 1\] (the
//! force of the previous step; the usual discrete implementation) while v_s\[k\] uses F_e\[k\].
//! The reference position is `x_sd[k] = x_sd[k − 1] + ẋ_sd[k]·dt`, started at the first
//! received x_m.
//!
//! # Sampled-time limits on b
//!
//! The passivity above is the channel's. The sampled ports add two limits of their own:
//! through F_e\[k − 1\] the VE side has a one-step loop of gain `(B_c + K_c·dt)/b`, which rings
//! and diverges unless `b > B_c + K_c·dt` (hence the default `2·(B_c + K_c·dt)`); and a large
//! b rendered by a light device at short delay is not passive in sampled time either (the
//! device integrates F over a step, the port books F·ẋ at its start). For the presets
//! (m = 0.2 kg, K_c = 1000 N/m, B_c = 10 N·s/m, dt = 1 ms) b from 20 to 50 N·s/m is bounded at
//! every constant delay from 0 to 5 s tried; 12 and 60 are not at short delays.
//!
//! # Options
//!
//! - **Wave filtering** (`filter_cutoff` > 0 Hz): each side passes the wave it receives
//!   through a first-order low-pass `y ← y + a(x − y)`, `a = 1 − e^{−2π f_c dt}`, to damp the
//!   wave reflections (Niemeyer & Slotine 2004, §5). Its gain never exceeds 1 at any
//!   frequency, so the filtered wave carries no more energy than the raw one: passivity is
//!   kept.
//! - **Position-drift correction** (`drift_gain` λ > 0, 1/s): wave variables carry velocity,
//!   so x_sd drifts from x_m(t − τ1) after every contact. The VE half adds
//!   `λ (x_m(t − τ1) − x_sd)` to the reference velocity by modulating the incoming wave,
//!   `u_s' = u_s + √(b/2)·λ (x_m(t − τ1) − x_sd)`, and scales u_s' back to ‖u_s‖ whenever the
//!   correction would make the wave larger, so the correction never adds energy (it only
//!   removes some; Niemeyer & Slotine 2004 discuss drift correction through the transmitted
//!   position/wave integral, this is its energy-limited form).
//!
//! The force gain α is not used: the rendered force is fixed by the wave (a gain would break
//! `F_m·ẋ_m = (u_m² − v_m²)/2`).
//!
//! # Wire format
//!
//! Forward `x = x_m` (read only by the drift correction and to start x_sd),
//! `v = u_m/√(2b)` (the wave in m/s), `energy = 0`; backward `f = v_s·√(b/2)` (the wave in
//! N), `energy = 0`. Both waves are thus carried in the unit of the slot.
//!
//! # Energy bookkeeping
//!
//! [`WaveDeviceHalf::channel_energy_in`] sums `½(u_m² − v_m²)·dt` with the *raw* received
//! v_m (what entered the channel minus what left it at the device end);
//! [`WaveEnvironmentHalf::channel_energy_out`] sums `½(u_s² − v_s²)·dt` with the raw u_s. Their
//! difference is the energy stored in the channel, the waves in transit.

use serde::{Deserialize, Serialize};

use crate::compensator::{
    BackwardSample, CompensatorParams, DeviceCommand, DeviceHalf, EnvironmentHalf, ForwardSample,
    Latest,
};
use crate::error::{ParamError, non_negative, positive};
use crate::model::Vector;

/// Settings of the wave-variable scheme.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct WaveParams {
    /// b, the wave impedance (N·s/m), > 0. When a scenario leaves it out,
    /// [`crate::Scenario::compensator_params`] fills in `2·(B_c + K_c·dt)`, twice the largest
    /// instantaneous impedance of the VE's coupling
    /// ([`crate::environment::CouplingParams::step_impedance`]): 22 N·s/m for the presets.
    /// Building a wave half without one is an error.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub impedance: Option<f64>,
    /// λ, gain of the position-drift correction (1/s); 0 turns it off (default).
    #[serde(default)]
    pub drift_gain: f64,
    /// Cutoff of the first-order filter on received waves (Hz); 0 turns it off (default).
    #[serde(default)]
    pub filter_cutoff: f64,
}

impl WaveParams {
    /// Rejects a non-positive impedance and negative or non-finite options.
    pub fn validate(&self, field: &str) -> Result<(), ParamError> {
        if let Some(b) = self.impedance {
            positive(&format!("{field}.impedance"), b)?;
        }
        non_negative(&format!("{field}.drift_gain"), self.drift_gain)?;
        non_negative(&format!("{field}.filter_cutoff"), self.filter_cutoff)?;
        Ok(())
    }
}

/// A first-order low-pass filter on a wave, or a pass-through when the cutoff is 0.
#[derive(Debug, Clone, Copy)]
struct WaveFilter<const N: usize> {
    /// a = 1 − e^{−2π f_c dt}; 1 = no filtering.
    gain: f64,
    y: Vector<N>,
}

impl<const N: usize> WaveFilter<N> {
    fn new(cutoff: f64, dt: f64) -> Self {
        let gain =
            if cutoff > 0.0 { -(-std::f64::consts::TAU * cutoff * dt).exp_m1() } else { 1.0 };
        Self { gain, y: Vector::zeros() }
    }

    fn apply(&mut self, x: &Vector<N>) -> Vector<N> {
        self.y += (x - self.y) * self.gain;
        self.y
    }
}

/// Validated constants shared by both halves.
#[derive(Debug, Clone, Copy)]
struct Wave {
    b: f64,
    /// √(2b)
    sqrt_2b: f64,
    dt: f64,
}

impl Wave {
    fn new(params: &CompensatorParams, dt: f64) -> Result<Self, ParamError> {
        params.validate()?;
        positive("dt", dt)?;
        let b = params.baselines.wave.impedance.ok_or_else(|| ParamError::Invalid {
            field: "baselines.wave.impedance".into(),
            reason: "wave variables need a wave impedance b (N s/m)".into(),
        })?;
        Ok(Self { b, sqrt_2b: (2.0 * b).sqrt(), dt })
    }
}

/// The device half of the wave scheme (see the module docs).
#[derive(Debug, Clone)]
pub struct WaveDeviceHalf<const N: usize> {
    wave: Wave,
    filter: WaveFilter<N>,
    energy_in: f64,
}

impl<const N: usize> WaveDeviceHalf<N> {
    /// A device half with the wave settings of `params`, stepping at `dt`.
    pub fn new(params: &CompensatorParams, dt: f64) -> Result<Self, ParamError> {
        Ok(Self {
            wave: Wave::new(params, dt)?,
            filter: WaveFilter::new(params.baselines.wave.filter_cutoff, dt),
            energy_in: 0.0,
        })
    }

    /// Σ ½(u_m² − v_m²)·dt with the raw received v_m (J): the net energy that entered the
    /// channel at the device end.
    pub fn channel_energy_in(&self) -> f64 {
        self.energy_in
    }
}

impl<const N: usize> DeviceHalf<N> for WaveDeviceHalf<N> {
    /// F_m = b ẋ_m − √(2b) v_m, u_m = √(2b) ẋ_m − v_m (v_m filtered when configured).
    fn step(
        &mut self,
        x_m: &Vector<N>,
        v_m: &Vector<N>,
        received: &Latest<BackwardSample<N>>,
    ) -> DeviceCommand<N> {
        let received = received.get();
        let Wave { b, sqrt_2b, dt } = self.wave;
        // The f slot carries v_s·√(b/2) = v_s·b/√(2b).
        let wave_raw = received.map_or_else(Vector::zeros, |s| s.f * (sqrt_2b / b));
        let wave = self.filter.apply(&wave_raw);
        let feedback = v_m * b - wave * sqrt_2b;
        let u_m = v_m * sqrt_2b - wave;
        self.energy_in += 0.5 * (u_m.norm_squared() - wave_raw.norm_squared()) * dt;
        DeviceCommand {
            f_e_recv: feedback,
            sample: ForwardSample { x: *x_m, v: u_m / sqrt_2b, energy: 0.0, hand: None },
        }
    }
}

/// The VE half of the wave scheme (see the module docs).
#[derive(Debug, Clone)]
pub struct WaveEnvironmentHalf<const N: usize> {
    wave: Wave,
    filter: WaveFilter<N>,
    drift_gain: f64,
    /// x_sd, ẋ_sd: the reference the VE follows.
    x_sd: Vector<N>,
    v_sd: Vector<N>,
    started: bool,
    /// The raw and the corrected incoming wave of this step.
    u_raw: Vector<N>,
    u_used: Vector<N>,
    /// F_e of the previous step.
    f_prev: Vector<N>,
    energy_out: f64,
}

impl<const N: usize> WaveEnvironmentHalf<N> {
    /// A VE half with the wave settings of `params`, stepping at `dt`.
    pub fn new(params: &CompensatorParams, dt: f64) -> Result<Self, ParamError> {
        let zero = Vector::zeros();
        Ok(Self {
            wave: Wave::new(params, dt)?,
            filter: WaveFilter::new(params.baselines.wave.filter_cutoff, dt),
            drift_gain: params.baselines.wave.drift_gain,
            x_sd: zero,
            v_sd: zero,
            started: false,
            u_raw: zero,
            u_used: zero,
            f_prev: zero,
            energy_out: 0.0,
        })
    }

    /// Σ ½(u_s² − v_s²)·dt with the raw received u_s (J): the net energy that left the channel
    /// at the VE end.
    pub fn channel_energy_out(&self) -> f64 {
        self.energy_out
    }
}

impl<const N: usize> EnvironmentHalf<N> for WaveEnvironmentHalf<N> {
    /// ẋ_sd = (√(2b) u_s − F_e\[k−1\])/b (u_s filtered and drift-corrected when configured),
    /// x_sd += ẋ_sd·dt.
    fn reference(&mut self, received: &Latest<ForwardSample<N>>) -> (Vector<N>, Vector<N>) {
        let received = received.get();
        let Wave { b, sqrt_2b, dt } = self.wave;
        self.u_raw = received.map_or_else(Vector::zeros, |s| s.v * sqrt_2b);
        let mut u = self.filter.apply(&self.u_raw);
        if let Some(s) = received {
            if !self.started {
                self.x_sd = s.x;
                self.started = true;
            }
            if self.drift_gain > 0.0 {
                let limit = u.norm();
                let corrected = u + (s.x - self.x_sd) * (self.drift_gain * b / sqrt_2b);
                let size = corrected.norm();
                u = if size > limit && size > 0.0 { corrected * (limit / size) } else { corrected };
            }
        }
        self.u_used = u;
        self.v_sd = (u * sqrt_2b - self.f_prev) / b;
        self.x_sd += self.v_sd * dt;
        (self.x_sd, self.v_sd)
    }

    /// v_s = u_s − √(2/b) F_e, sent as v_s·√(b/2).
    fn feedback(&mut self, f_e: &Vector<N>) -> BackwardSample<N> {
        let Wave { b, sqrt_2b, dt } = self.wave;
        let v_s = self.u_used - f_e * (2.0 / sqrt_2b);
        self.energy_out += 0.5 * (self.u_raw.norm_squared() - v_s.norm_squared()) * dt;
        self.f_prev = *f_e;
        BackwardSample { f: v_s * (b / sqrt_2b), energy: 0.0 }
    }
}
