//! The device abstraction the device node drives, and a simulated device implementing it.
//!
//! [`HapticDevice`] is shaped like what haptic SDKs (OpenHaptics, CHAI3D, Force Dimension
//! SDK) offer: read the handle's position and velocity, command a force, and a specification
//! with the force and stiffness the hardware can render and its workspace. A real device
//! adapter implements it over the vendor SDK; [`SimulatedDevice`] implements it with the core
//! plant (`M ẍ_m + B ẋ_m = F_h + u`, paper eq. 3) pushed by an operator model.

use std::fmt;

use steadyhand_core::{MassDamper, Operator, ParamError, Scenario, Vector};

/// What the hardware can do. A node never commands more than `max_force`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceSpec {
    /// Largest force the device may render, per Euclidean norm (N).
    pub max_force: f64,
    /// Largest stiffness the device renders stably (N/m), for VE designers.
    pub max_stiffness: f64,
    /// Half-extent of the workspace around the origin along each axis (m).
    pub workspace: [f64; steadyhand_core::MAX_DOF],
}

impl DeviceSpec {
    /// Checks that the limits are positive and finite.
    pub fn validate(&self) -> Result<(), ParamError> {
        for (name, v) in [("max_force", self.max_force), ("max_stiffness", self.max_stiffness)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ParamError::NotPositive { field: format!("device.{name}"), value: v });
            }
        }
        Ok(())
    }
}

/// One reading of the handle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceReading<const N: usize> {
    /// Position x_m (m).
    pub x: Vector<N>,
    /// Velocity ẋ_m (m/s).
    pub v: Vector<N>,
}

/// A device failure reported by an adapter.
#[derive(Debug, Clone, PartialEq)]
pub struct DeviceError(pub String);

impl fmt::Display for DeviceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "haptic device: {}", self.0)
    }
}

impl std::error::Error for DeviceError {}

/// A force-controlled haptic device with N degrees of freedom.
///
/// Per tick the node calls [`HapticDevice::read`] once, then [`HapticDevice::command_force`]
/// once with a finite force whose norm is at most `spec().max_force`.
pub trait HapticDevice<const N: usize> {
    /// The device's limits.
    fn spec(&self) -> &DeviceSpec;
    /// Reads position and velocity of the handle.
    fn read(&mut self) -> Result<DeviceReading<N>, DeviceError>;
    /// Commands the actuator force (N) until the next call.
    fn command_force(&mut self, force: &Vector<N>) -> Result<(), DeviceError>;
}

/// The scenario's plant (M, B) pushed by its operator, one simulated step per tick.
///
/// [`HapticDevice::read`] samples x_m and computes the operator force F_h for this tick;
/// [`HapticDevice::command_force`] advances the plant by one `dt` under `F_h + force` — the
/// same order as [`steadyhand_core::Simulator`], so a live session can be compared to a
/// simulation step by step.
#[derive(Debug, Clone)]
pub struct SimulatedDevice<const N: usize> {
    plant: MassDamper<N>,
    operator: Operator<N>,
    spec: DeviceSpec,
    dt: f64,
    step: u64,
    f_h: Vector<N>,
}

impl<const N: usize> SimulatedDevice<N> {
    /// The device of `scenario` (plant M, B, operator, step dt) with limits `spec`.
    pub fn new(scenario: &Scenario, spec: DeviceSpec) -> Result<Self, ParamError> {
        scenario.validate()?;
        spec.validate()?;
        Ok(Self {
            plant: MassDamper::new(scenario.device, scenario.dt)?,
            operator: Operator::new(&scenario.operator)?,
            spec,
            dt: scenario.dt,
            step: 0,
            f_h: Vector::zeros(),
        })
    }

    /// The operator force F_h of the current tick (N).
    pub fn operator_force(&self) -> &Vector<N> {
        &self.f_h
    }

    /// Simulated time of the current tick (s).
    pub fn time(&self) -> f64 {
        self.step as f64 * self.dt
    }
}

impl<const N: usize> HapticDevice<N> for SimulatedDevice<N> {
    fn spec(&self) -> &DeviceSpec {
        &self.spec
    }

    fn read(&mut self) -> Result<DeviceReading<N>, DeviceError> {
        self.f_h = self.operator.force(self.time(), &self.plant.x, &self.plant.v);
        Ok(DeviceReading { x: self.plant.x, v: self.plant.v })
    }

    fn command_force(&mut self, force: &Vector<N>) -> Result<(), DeviceError> {
        if !force.iter().all(|f| f.is_finite()) {
            return Err(DeviceError(format!("non-finite force command {force:?}")));
        }
        self.plant.step(&(self.f_h + force));
        self.step += 1;
        Ok(())
    }
}
