//! The device abstraction the device node drives, and a simulated device implementing it.
//!
//! [`HapticDevice`] is shaped like what haptic SDKs (OpenHaptics, CHAI3D, Force Dimension
//! SDK) offer: read the handle's position and velocity, command a force, and a specification
//! with the largest force the hardware may render. A real device
//! adapter implements it over the vendor SDK; [`SimulatedDevice`] implements it with the core
//! plant (`M ẍ_m + B ẋ_m = F_h + u`, paper eq. 3) pushed by an operator model.

use std::fmt;

use steadyhand_core::arm::Plant;
use steadyhand_core::limits::PlausibleRange;
use steadyhand_core::{Operator, ParamError, Scenario, Vector};

/// What the hardware can do. A node never commands more than `max_force`, and drops force
/// samples above [`DeviceSpec::max_plausible_force`] as implausible.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceSpec {
    /// Largest force the device may render, per Euclidean norm (N).
    pub max_force: f64,
}

/// A received force this many times the device's `max_force` is implausible: dropped and
/// counted, never fed to the compensator (a VE legitimately asks for more than the device
/// renders — the limiter clamps that — but not for orders of magnitude more).
pub const PLAUSIBLE_FORCE_FACTOR: f64 = 100.0;

/// The force limits a device may be given (N): positive, and at most 1000 N — haptic devices
/// render tens of newtons, and a limit far above any device's is no limit at all (1e300 N
/// would let every force through). `device --max-force` and the Python nodes take this range.
pub const MAX_FORCE: PlausibleRange = PlausibleRange::above(0.0, 1e3, "N");

impl DeviceSpec {
    /// A device that may render up to `max_force` newtons.
    pub fn new(max_force: f64) -> Self {
        Self { max_force }
    }

    /// Checks that the limit is positive, finite and in [`MAX_FORCE`].
    pub fn validate(&self) -> Result<(), ParamError> {
        if !(self.max_force.is_finite() && self.max_force > 0.0) {
            return Err(ParamError::NotPositive {
                field: "device.max_force".into(),
                value: self.max_force,
            });
        }
        MAX_FORCE.check("device.max_force", self.max_force)
    }

    /// The largest ‖F_e‖ a node accepts from the VE (N): [`PLAUSIBLE_FORCE_FACTOR`] × `max_force`.
    pub fn max_plausible_force(&self) -> f64 {
        PLAUSIBLE_FORCE_FACTOR * self.max_force
    }
}

/// One reading of the handle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceReading<const N: usize> {
    /// Position x_m (m).
    pub x: Vector<N>,
    /// Velocity ẋ_m (m/s).
    pub v: Vector<N>,
    /// The operator's force F_h (N), where the device can tell (a force sensor in the handle,
    /// or a simulated operator); recorded, never used for control.
    pub f_h: Option<Vector<N>>,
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
/// once with a finite force whose norm is at most `spec().max_force`. An adapter over a
/// vendor SDK:
///
/// ```
/// use steadyhand_core::Vector;
/// use steadyhand_runtime::{DeviceError, DeviceReading, DeviceSpec, HapticDevice};
///
/// struct Falcon { spec: DeviceSpec, commanded: Vector<3> /* , sdk handle … */ }
///
/// impl HapticDevice<3> for Falcon {
///     fn spec(&self) -> &DeviceSpec { &self.spec }
///     fn read(&mut self) -> Result<DeviceReading<3>, DeviceError> {
///         // sdk.position(), sdk.velocity(); no force sensor in this handle
///         Ok(DeviceReading { x: Vector::zeros(), v: Vector::zeros(), f_h: None })
///     }
///     fn command_force(&mut self, force: &Vector<3>) -> Result<(), DeviceError> {
///         self.commanded = *force; // sdk.set_force(force)
///         Ok(())
///     }
/// }
/// let mut falcon = Falcon { spec: DeviceSpec::new(9.0), commanded: Vector::zeros() };
/// assert_eq!(falcon.spec().max_plausible_force(), 900.0);
/// falcon.command_force(&Vector::<3>::new(0.0, 1.0, 0.0)).unwrap();
/// ```
pub trait HapticDevice<const N: usize> {
    /// The device's limits.
    fn spec(&self) -> &DeviceSpec;
    /// Reads position and velocity of the handle.
    fn read(&mut self) -> Result<DeviceReading<N>, DeviceError>;
    /// Commands the actuator force (N) until the next call.
    fn command_force(&mut self, force: &Vector<N>) -> Result<(), DeviceError>;
}

/// The scenario's plant (M, B, or its 2-link `[arm]`) pushed by its operator, one simulated
/// step per tick.
///
/// [`HapticDevice::read`] samples x_m and computes the operator force F_h for this tick;
/// [`HapticDevice::command_force`] advances the plant by one `dt` under `F_h + force` — the
/// same order as [`steadyhand_core::Simulator`], so a live session can be compared to a
/// simulation step by step.
#[derive(Debug, Clone)]
pub struct SimulatedDevice<const N: usize> {
    plant: Plant<N>,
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
            plant: Plant::of(scenario)?,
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
        let (x, v) = (self.plant.x(), self.plant.v());
        self.f_h = self.operator.force(self.time(), &x, &v);
        Ok(DeviceReading { x, v, f_h: Some(self.f_h) })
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
