//! The time-domain passivity approach (TDPA): Ryu & Hannaford, "Time domain passivity control
//! of haptic interfaces", IEEE T-RA 18(1), 2002; Ryu, Kwon & Hannaford, "Stable teleoperation
//! with time-domain passivity control", IEEE T-RA 20(2), 2004; for delayed channels the
//! energy-flow split of Artigas, Ryu, Preusche & Hirzinger, "Network representation and
//! passivity of delayed teleoperation systems", IROS 2011 (the Time Delay Power Network), and
//! Artigas et al., "Time domain passivity control for position-position teleoperation
//! architectures", Presence 19(5), 2010.
//!
//! The channel is the uncompensated one (x_m forward, F_e back, paper eq. 1); TDPA watches the
//! energy that flows through each end and dissipates what the channel would create.
//!
//! # Passivity observers
//!
//! Power into the channel at the device port is `P_m = F·ẋ_m` (F the force rendered, in F_e's
//! sign convention: the device is pushed with −F); at the VE port the channel delivers
//! `P_s = F_e·ẋ_sd` to the VE. Each port splits its energy into what entered and what left the
//! channel there:
//!
//! ```text
//! E_m^in  = Σ max(P_m, 0)·dt     E_m^out = Σ max(−P_m, 0)·dt
//! E_s^in  = Σ max(−P_s, 0)·dt    E_s^out = Σ max(P_s, 0)·dt
//! ```
//!
//! and sends its input energy to the other side in the packet's `energy` slot. The channel
//! is passive if no port takes out more than the other put in, delays included:
//!
//! ```text
//! W_LR(k) = E_m^in(k − d1) − E_s^out(k) ≥ 0    (observed at the VE)
//! W_RL(k) = E_s^in(k − d2) − E_m^out(k) ≥ 0    (observed at the device)
//! ```
//!
//! The energies are cumulative and never decrease, so an old, held or lost packet only ever
//! makes the observers more conservative: the scheme holds under time-varying delay, jitter
//! and loss.
//!
//! # Passivity controllers (adaptive dampers)
//!
//! - at the device (impedance causality: ẋ_m measured, force out), a series damper:
//!   `F = α F_e(t − τ2) + β ẋ_m` with the smallest β ≥ 0 that keeps W_RL ≥ 0 this step,
//!   `β = (−F₀·ẋ_m·dt − W⁺)/(dt‖ẋ_m‖²)`, W⁺ = max(W, 0);
//! - at the VE (admittance causality: force in, reference velocity out), a parallel damper on
//!   the reference: `ẋ_sd = ẋ_m(t − τ1) − γ F_e`, `γ = (F_e·ẋ_m(t − τ1)·dt − W⁺)/(dt‖F_e‖²)`.
//!
//! The VE's reference is the velocity-commanded slave of Ryu, Kwon & Hannaford (2004): it
//! *integrates* ẋ_sd, `x_sd[k] = x_sd[k−1] + ẋ_sd[k]·dt`, started at the first received x_m.
//! So the VE is moved exactly by the motion whose energy the observer books; a reference that
//! jumped to each received x_m would, whenever a sample is lost or overtaken or the delay
//! shrinks, push the coupling by an energy nobody observed (tried: on a lossy, jittery link that
//! variant let the VE gain 50× the operator's work). The price is the well-known TDPA position
//! drift `x_sd − x_m(t − τ1)` ([`TdpaEnvironmentHalf::drift`]), which every controller action and
//! every held sample adds to. As on a real slave, the force the VE-side controller can act on is
//! the latest one known when the reference is due, F_e\[k − 1\]; the port power pairs it with the
//! velocity commanded now, `P_s[k] = F_e[k−1]·ẋ_sd[k]` (the VE computes F_e\[k\] only after it
//! has its reference).
//!
//! Like real implementations, each damper is capped (`max_damping` β_max at the device,
//! `max_admittance` γ_max at the VE) and stays off below a floor (`min_velocity` for ‖ẋ_m‖,
//! `min_force` for ‖F_e‖), where dividing by the flow would only amplify noise. While a
//! controller is saturated it cannot pay the whole energy debt, and the observer may dip below
//! zero until it can; the halves count those steps ([`TdpaDeviceHalf::saturated_steps`]).
//!
//! # Wire format
//!
//! Forward `x = x_m` (read once, to start x_sd), `v = ẋ_m`, `energy = E_m^in` (J); backward
//! `f = F_e`, `energy = E_s^in` (J).

use serde::{Deserialize, Serialize};

use crate::compensator::{
    BackwardSample, CompensatorParams, DeviceCommand, DeviceHalf, EnvironmentHalf, ForwardSample,
    Latest,
};
use crate::error::{ParamError, non_negative, positive};
use crate::model::Vector;

/// Settings of the TDPA passivity controllers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct TdpaParams {
    /// β_max, largest damping the device-side controller adds (N·s/m), > 0. Default: M̂/dt,
    /// the largest damping a device sampled at dt renders without oscillating
    /// (the explicit damper's pole 1 − β·dt/M̂ stays ≥ 0): 200 N·s/m for the presets.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_damping: Option<f64>,
    /// Below this device speed (m/s) the device-side controller stays off. Default 1e-4.
    #[serde(default = "default_min_velocity")]
    pub min_velocity: f64,
    /// γ_max, largest admittance the VE-side controller adds (m/(N·s)), > 0. When a scenario
    /// leaves it out, [`crate::Scenario::compensator_params`] fills in `1/(B_c + K_c·dt)`
    /// ([`crate::environment::CouplingParams::step_impedance`]): the correction −γ F_e\[k−1\]
    /// changes the next F_e by up to γ·(B_c + K_c·dt) times itself, and above 1 the controller
    /// overshoots and chatters, and chatter moves energy the one-step-late observer does not
    /// see (0.091 m/(N·s) for the presets). Building a TDPA VE half without one is an error.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_admittance: Option<f64>,
    /// Below this VE force (N) the VE-side controller stays off. Default 1e-4.
    #[serde(default = "default_min_force")]
    pub min_force: f64,
    /// The largest power (W) the other end can put into the channel: its force limit times
    /// its speed limit. A received energy that grew faster than this since the last one
    /// accepted is not believed (forged or corrupt: one 10³⁰⁸ J would lift the passivity
    /// limit for the rest of the session). Default 100 W (20 N at 5 m/s).
    #[serde(default = "default_max_power")]
    pub max_power: f64,
}

fn default_max_power() -> f64 {
    100.0
}

fn default_min_velocity() -> f64 {
    1e-4
}

fn default_min_force() -> f64 {
    1e-4
}

impl Default for TdpaParams {
    fn default() -> Self {
        Self {
            max_damping: None,
            min_velocity: default_min_velocity(),
            max_admittance: None,
            min_force: default_min_force(),
            max_power: default_max_power(),
        }
    }
}

impl TdpaParams {
    /// Rejects non-positive caps and negative or non-finite floors.
    pub fn validate(&self, field: &str) -> Result<(), ParamError> {
        if let Some(b) = self.max_damping {
            positive(&format!("{field}.max_damping"), b)?;
        }
        non_negative(&format!("{field}.min_velocity"), self.min_velocity)?;
        if let Some(g) = self.max_admittance {
            positive(&format!("{field}.max_admittance"), g)?;
        }
        non_negative(&format!("{field}.min_force"), self.min_force)?;
        positive(&format!("{field}.max_power"), self.max_power)?;
        Ok(())
    }
}

/// The other end's input energy as this end believes it: the largest received value that is
/// finite and grew no faster than `max_power` allows since the last one believed.
#[derive(Debug, Clone, Copy, Default)]
struct RemoteEnergy {
    /// E^in of the other end (J).
    value: f64,
    /// How much it may have grown since `value` was believed (J).
    allowance: f64,
    /// Steps at which the newest received energy was not believed.
    rejected: u64,
}

impl RemoteEnergy {
    /// One step of `dt` at most `max_power`, with the energy received this step, if any.
    fn step(&mut self, received: Option<f64>, max_power: f64, dt: f64) {
        self.allowance += max_power * dt;
        let Some(energy) = received else { return };
        // Cumulative: an older or repeated value never raises what the observer allows.
        if energy <= self.value {
            return;
        }
        if energy.is_finite() && energy - self.value <= self.allowance {
            self.value = energy;
            self.allowance = 0.0;
        } else {
            self.rejected += 1;
        }
    }
}

/// Books one step of port power `p` (W) into (input, output) energies.
fn book(p: f64, dt: f64, input: &mut f64, output: &mut f64) {
    if p > 0.0 {
        *input += p * dt;
    } else {
        *output -= p * dt;
    }
}

/// The device half of TDPA: passivity observer W_RL and series-damper controller.
#[derive(Debug, Clone)]
pub struct TdpaDeviceHalf<const N: usize> {
    alpha: f64,
    dt: f64,
    params: TdpaParams,
    max_damping: f64,
    energy_in: f64,
    energy_out: f64,
    remote_in: RemoteEnergy,
    damping: f64,
    saturated: u64,
}

impl<const N: usize> TdpaDeviceHalf<N> {
    /// A device half with gain α and the controller limits of `params`, stepping at `dt`.
    pub fn new(params: &CompensatorParams, dt: f64) -> Result<Self, ParamError> {
        params.validate()?;
        positive("dt", dt)?;
        Ok(Self {
            alpha: params.alpha,
            dt,
            params: params.baselines.tdpa,
            max_damping: params.baselines.tdpa.max_damping.unwrap_or(params.model.mass / dt),
            energy_in: 0.0,
            energy_out: 0.0,
            remote_in: RemoteEnergy::default(),
            damping: 0.0,
            saturated: 0,
        })
    }

    /// W_RL = E_s^in(k − d2) − E_m^out(k) after the last step (J).
    pub fn observed_energy(&self) -> f64 {
        self.remote_in.value - self.energy_out
    }

    /// Steps at which the newest received VE energy was not believed: not finite, or grown
    /// faster than [`TdpaParams::max_power`] allows.
    pub fn rejected_energies(&self) -> u64 {
        self.remote_in.rejected
    }

    /// E_m^in, E_m^out after the last step (J).
    pub fn port_energies(&self) -> (f64, f64) {
        (self.energy_in, self.energy_out)
    }

    /// β of the last step (N·s/m).
    pub fn damping(&self) -> f64 {
        self.damping
    }

    /// Steps in which the controller needed more than its cap or was below its velocity floor.
    pub fn saturated_steps(&self) -> u64 {
        self.saturated
    }
}

impl<const N: usize> DeviceHalf<N> for TdpaDeviceHalf<N> {
    /// F = α F_e(t − τ2) + β ẋ_m with β from the observer; books P_m = F·ẋ_m.
    fn step(
        &mut self,
        x_m: &Vector<N>,
        v_m: &Vector<N>,
        received: &Latest<BackwardSample<N>>,
    ) -> DeviceCommand<N> {
        let received = received.get();
        let dt = self.dt;
        let f_e = received.map_or_else(Vector::zeros, |s| s.f);
        self.remote_in.step(received.map(|s| s.energy), self.params.max_power, dt);
        let mut feedback = f_e * self.alpha;
        let available = self.remote_in.value - self.energy_out;
        let demand = -feedback.dot(v_m) * dt; // energy the channel would give the device
        self.damping = 0.0;
        // Only what would leave the channel is limited; an earlier debt (available < 0, after
        // saturation) is not paid by damping energy that flows *in*.
        let target = available.max(0.0);
        if demand > target {
            let speed_sq = v_m.norm_squared();
            if speed_sq.sqrt() < self.params.min_velocity || speed_sq == 0.0 {
                self.saturated += 1;
            } else {
                let beta = (demand - target) / (dt * speed_sq);
                if beta > self.max_damping {
                    self.saturated += 1;
                }
                self.damping = beta.min(self.max_damping);
                feedback += v_m * self.damping;
            }
        }
        book(feedback.dot(v_m), dt, &mut self.energy_in, &mut self.energy_out);
        DeviceCommand {
            f_e_recv: feedback,
            sample: ForwardSample { x: *x_m, v: *v_m, energy: self.energy_in, hand: None },
        }
    }
}

/// The VE half of TDPA: passivity observer W_LR and parallel-damper controller on the
/// reference.
#[derive(Debug, Clone)]
pub struct TdpaEnvironmentHalf<const N: usize> {
    dt: f64,
    params: TdpaParams,
    max_admittance: f64,
    energy_in: f64,
    energy_out: f64,
    remote_in: RemoteEnergy,
    /// x_sd, the integrated reference; `None` before the first sample.
    x_sd: Option<Vector<N>>,
    /// x_sd − x_m(t − τ1) after the last step.
    drift: Vector<N>,
    f_prev: Vector<N>,
    admittance: f64,
    saturated: u64,
}

impl<const N: usize> TdpaEnvironmentHalf<N> {
    /// A VE half with the controller limits of `params`, stepping at `dt`.
    pub fn new(params: &CompensatorParams, dt: f64) -> Result<Self, ParamError> {
        params.validate()?;
        positive("dt", dt)?;
        let max_admittance =
            params.baselines.tdpa.max_admittance.ok_or_else(|| ParamError::Invalid {
                field: "baselines.tdpa.max_admittance".into(),
                reason: "the TDPA VE-side controller needs its admittance cap (m/(N s))".into(),
            })?;
        Ok(Self {
            dt,
            params: params.baselines.tdpa,
            max_admittance,
            energy_in: 0.0,
            energy_out: 0.0,
            remote_in: RemoteEnergy::default(),
            x_sd: None,
            drift: Vector::zeros(),
            f_prev: Vector::zeros(),
            admittance: 0.0,
            saturated: 0,
        })
    }

    /// W_LR = E_m^in(k − d1) − E_s^out(k) after the last step (J).
    pub fn observed_energy(&self) -> f64 {
        self.remote_in.value - self.energy_out
    }

    /// Steps at which the newest received device energy was not believed: not finite, or
    /// grown faster than [`TdpaParams::max_power`] allows.
    pub fn rejected_energies(&self) -> u64 {
        self.remote_in.rejected
    }

    /// E_s^in, E_s^out after the last step (J).
    pub fn port_energies(&self) -> (f64, f64) {
        (self.energy_in, self.energy_out)
    }

    /// x_sd − x_m(t − τ1) after the last step (m): the TDPA position drift.
    pub fn drift(&self) -> &Vector<N> {
        &self.drift
    }

    /// γ of the last step (m/(N·s)).
    pub fn admittance(&self) -> f64 {
        self.admittance
    }

    /// Steps in which the controller needed more than its cap or was below its force floor.
    pub fn saturated_steps(&self) -> u64 {
        self.saturated
    }
}

impl<const N: usize> EnvironmentHalf<N> for TdpaEnvironmentHalf<N> {
    /// ẋ_sd = ẋ_m(t − τ1) − γ F_e\[k−1\], x_sd += ẋ_sd·dt; books P_s = F_e\[k−1\]·ẋ_sd.
    fn reference(&mut self, received: &Latest<ForwardSample<N>>) -> (Vector<N>, Vector<N>) {
        let received = received.get();
        let dt = self.dt;
        self.remote_in.step(received.map(|s| s.energy), self.params.max_power, dt);
        let (x_md, mut v) = received.map_or((Vector::zeros(), Vector::zeros()), |s| (s.x, s.v));
        let f = self.f_prev;
        let available = self.remote_in.value - self.energy_out;
        let demand = f.dot(&v) * dt; // energy the channel would give the VE
        let target = available.max(0.0);
        self.admittance = 0.0;
        if demand > target {
            let force_sq = f.norm_squared();
            if force_sq.sqrt() < self.params.min_force || force_sq == 0.0 {
                self.saturated += 1;
            } else {
                let gamma = (demand - target) / (dt * force_sq);
                if gamma > self.max_admittance {
                    self.saturated += 1;
                }
                self.admittance = gamma.min(self.max_admittance);
                v -= f * self.admittance;
            }
        }
        book(-f.dot(&v), dt, &mut self.energy_in, &mut self.energy_out);
        // The reference starts where the first sample puts it, then follows its velocity.
        let x_sd = match (self.x_sd, received) {
            (Some(x), _) => x + v * dt,
            (None, Some(_)) => x_md,
            (None, None) => Vector::zeros(),
        };
        if received.is_some() {
            self.x_sd = Some(x_sd);
        }
        self.drift = x_sd - x_md;
        (x_sd, v)
    }

    /// Keeps F_e for the next step's controller and sends it back with E_s^in.
    fn feedback(&mut self, f_e: &Vector<N>) -> BackwardSample<N> {
        self.f_prev = *f_e;
        BackwardSample { f: *f_e, energy: self.energy_in }
    }
}
