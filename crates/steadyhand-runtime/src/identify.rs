//! `steadyhand identify` on a device: drive any [`HapticDevice`] with a known force
//! excitation and fit its model (M̂, B̂) ([`steadyhand_core::identify`], docs/ARCHITECTURE.md,
//! "Identification").

use steadyhand_core::identify::{Excitation, Identification, fit};
use steadyhand_core::{OperatorConfig, Scenario, Signal, Vector};

use crate::device::{DeviceError, DeviceReading, DeviceSpec, HapticDevice, SimulatedDevice};

/// The most steps one identification drives (and keeps in memory).
pub const MAX_STEPS: usize = 10_000_000;

/// Why a device could not be identified.
#[derive(Debug, thiserror::Error)]
pub enum IdentifyError {
    /// The excitation or the step is invalid, or the data fit no model.
    #[error(transparent)]
    Param(#[from] steadyhand_core::ParamError),
    /// The device failed.
    #[error(transparent)]
    Device(#[from] DeviceError),
}

/// Drives `device` at step `dt` (s) with `excitation` on every axis, independently
/// ([`Excitation::force_on`]) — its amplitude held to the device's `max_force` (by norm over
/// the axes) — and fits M̂, B̂ to what it measured, pooled over the axes.
/// The force the fit uses is the one commanded plus the operator's, where the device
/// measures it (nobody should hold the handle). The device ends at rest: the last command is
/// zero.
pub fn identify_device<const N: usize, D: HapticDevice<N>>(
    device: &mut D,
    excitation: &Excitation,
    dt: f64,
) -> Result<Identification, IdentifyError> {
    excitation.validate()?;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(
            steadyhand_core::ParamError::NotPositive { field: "dt".into(), value: dt }.into()
        );
    }
    let nyquist = 0.5 / dt;
    if excitation.f_max >= nyquist {
        // Sampled every dt, a sine above half the rate reads as a slower one (aliasing), and
        // the fit would take it for what the device did at that frequency; one at exactly
        // half the rate may sample to nothing at all.
        return Err(steadyhand_core::ParamError::Invalid {
            field: "excitation.f_max".into(),
            reason: format!(
                "{} Hz is not below {nyquist} Hz, half the rate of dt = {dt} s (the Nyquist \
                 frequency)",
                excitation.f_max
            ),
        }
        .into());
    }
    let mut excitation = *excitation;
    excitation.amplitude = excitation.amplitude.min(device.spec().max_force / (N as f64).sqrt());
    let steps = (excitation.duration / dt).round();
    if steps > MAX_STEPS as f64 {
        return Err(steadyhand_core::ParamError::Invalid {
            field: "excitation.duration".into(),
            reason: format!(
                "{steps:.3e} steps at dt = {dt} s; at most {MAX_STEPS} (shorten it or lengthen dt)"
            ),
        }
        .into());
    }
    let steps = steps as usize;
    let (mut v, mut u) = (Vec::with_capacity(steps * N), Vec::with_capacity(steps * N));
    for k in 0..steps {
        let reading = device.read()?;
        let t = k as f64 * dt;
        let force = Vector::<N>::from_fn(|i, _| excitation.force_on(t, i, N));
        let applied = force + reading.f_h.unwrap_or_else(Vector::zeros);
        v.extend_from_slice(reading.v.as_slice());
        u.extend_from_slice(applied.as_slice());
        device.command_force(&force)?;
    }
    device.command_force(&Vector::zeros())?;
    Ok(fit(dt, N, &v, &u)?)
}

/// [`identify_device`] on the simulated device of `scenario` (its plant, any DOF) with limits
/// `spec`, nobody holding it, read through a [`NoisySensor`] of `noise` = (position m,
/// velocity m/s) standard deviations seeded with `seed`: what `steadyhand identify` and
/// Python's `identify` drive.
pub fn identify_simulated(
    scenario: &Scenario,
    excitation: &Excitation,
    spec: DeviceSpec,
    noise: (f64, f64),
    seed: u64,
) -> Result<Identification, IdentifyError> {
    fn drive<const N: usize>(
        s: &Scenario,
        excitation: &Excitation,
        spec: DeviceSpec,
        noise: (f64, f64),
        seed: u64,
    ) -> Result<Identification, IdentifyError> {
        let device = SimulatedDevice::<N>::new(s, spec)?;
        identify_device(&mut NoisySensor::new(device, noise.0, noise.1, seed), excitation, s.dt)
    }
    let unheld = Scenario {
        operator: OperatorConfig::Force {
            signal: Signal::Constant { value: 0.0 },
            direction: None,
        },
        ..scenario.clone()
    };
    match unheld.dof {
        1 => drive::<1>(&unheld, excitation, spec, noise, seed),
        2 => drive::<2>(&unheld, excitation, spec, noise, seed),
        3 => drive::<3>(&unheld, excitation, spec, noise, seed),
        4 => drive::<4>(&unheld, excitation, spec, noise, seed),
        5 => drive::<5>(&unheld, excitation, spec, noise, seed),
        6 => drive::<6>(&unheld, excitation, spec, noise, seed),
        n => Err(steadyhand_core::ParamError::Invalid {
            field: "dof".into(),
            reason: format!("unsupported DOF {n}"),
        }
        .into()),
    }
}

/// A device whose position and velocity readings carry Gaussian noise of standard deviation
/// `position_noise` (m) and `velocity_noise` (m/s): what identification meets on real
/// encoders, for trying it on a [`crate::SimulatedDevice`]. Deterministic for a given `seed`.
#[derive(Debug, Clone)]
pub struct NoisySensor<D> {
    /// The device read through the noise.
    pub device: D,
    position_noise: f64,
    velocity_noise: f64,
    state: u64,
}

impl<D> NoisySensor<D> {
    /// `device` read with the given noise levels (both ≥ 0).
    pub fn new(device: D, position_noise: f64, velocity_noise: f64, seed: u64) -> Self {
        Self { device, position_noise, velocity_noise, state: seed | 1 }
    }

    /// One standard normal sample (xorshift64*, Box–Muller).
    fn normal(&mut self) -> f64 {
        let mut uniform = || {
            self.state ^= self.state >> 12;
            self.state ^= self.state << 25;
            self.state ^= self.state >> 27;
            let bits = self.state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11;
            (bits as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (a, b) = (uniform(), uniform());
        (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
    }
}

impl<const N: usize, D: HapticDevice<N>> HapticDevice<N> for NoisySensor<D> {
    fn spec(&self) -> &DeviceSpec {
        self.device.spec()
    }

    fn read(&mut self) -> Result<DeviceReading<N>, DeviceError> {
        let mut reading = self.device.read()?;
        for i in 0..N {
            reading.x[i] += self.position_noise * self.normal();
            reading.v[i] += self.velocity_noise * self.normal();
        }
        Ok(reading)
    }

    fn command_force(&mut self, force: &Vector<N>) -> Result<(), DeviceError> {
        self.device.command_force(force)
    }
}
