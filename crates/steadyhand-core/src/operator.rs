//! Operator models: what pushes on the device handle.
//!
//! The paper assumes a force input F_h (eq. 3). [`OperatorConfig::Force`] is exactly that: a
//! scalar time [`Signal`] along a direction. [`OperatorConfig::Impedance`] is a hand that
//! instead pulls the device toward a desired trajectory through a spring-damper,
//! `F_h = K_h (x_d − x_m) + B_h (ẋ_d − ẋ_m)`, so the force-input assumption can be stressed:
//! the operator force then depends on the device motion, i.e. on the fed-back force.

use serde::{Deserialize, Serialize};

use crate::environment::check_vector;
use crate::error::{ParamError, finite, non_negative, positive};
use crate::model::Vector;

/// A scalar function of time: a force profile (N) or a trajectory (m).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Signal {
    /// `value` for all t.
    Constant {
        /// The value.
        value: f64,
    },
    /// `offset + amplitude · sin(2π·frequency·t + phase)`.
    Sinusoid {
        /// Amplitude.
        amplitude: f64,
        /// Frequency (Hz).
        frequency: f64,
        /// Phase (rad).
        #[serde(default)]
        phase: f64,
        /// Constant offset.
        #[serde(default)]
        offset: f64,
    },
    /// 0 before `at` seconds, `amplitude` from then on.
    Step {
        /// Value after the step.
        amplitude: f64,
        /// Time of the step (s).
        at: f64,
    },
    /// 0 before `start`, then rising with `slope` per second for `duration` seconds, then held.
    Ramp {
        /// Slope (units per second).
        slope: f64,
        /// Start time (s).
        start: f64,
        /// Length of the rising part (s).
        duration: f64,
    },
    /// One value per step of `dt` seconds (zero-order hold); the last value holds afterwards.
    Sampled {
        /// Spacing (s), normally the simulation step.
        dt: f64,
        /// The samples.
        // Tells generated bindings (python/tools/gen_scenario.py) that this is one value per
        // step, an array, not a vector with one component per DOF.
        #[cfg_attr(feature = "schema", schemars(extend("x-per-step" = true)))]
        values: Vec<f64>,
    },
}

impl Signal {
    /// Rejects non-finite values, non-positive frequencies/steps and empty arrays.
    pub fn validate(&self, field: &str) -> Result<(), ParamError> {
        let f = |name: &str| format!("{field}.{name}");
        match self {
            Signal::Constant { value } => {
                finite(&f("value"), *value)?;
            }
            Signal::Sinusoid { amplitude, frequency, phase, offset } => {
                finite(&f("amplitude"), *amplitude)?;
                non_negative(&f("frequency"), *frequency)?;
                finite(&f("phase"), *phase)?;
                finite(&f("offset"), *offset)?;
            }
            Signal::Step { amplitude, at } => {
                finite(&f("amplitude"), *amplitude)?;
                finite(&f("at"), *at)?;
            }
            Signal::Ramp { slope, start, duration } => {
                finite(&f("slope"), *slope)?;
                finite(&f("start"), *start)?;
                non_negative(&f("duration"), *duration)?;
            }
            Signal::Sampled { dt, values } => {
                positive(&f("dt"), *dt)?;
                if values.is_empty() {
                    return Err(ParamError::Invalid {
                        field: f("values"),
                        reason: "needs at least one sample".into(),
                    });
                }
                for (i, v) in values.iter().enumerate() {
                    finite(&format!("{field}.values[{i}]"), *v)?;
                }
            }
        }
        Ok(())
    }

    /// The value at time `t` (s).
    pub fn value(&self, t: f64) -> f64 {
        match self {
            Signal::Constant { value } => *value,
            Signal::Sinusoid { amplitude, frequency, phase, offset } => {
                offset + amplitude * (std::f64::consts::TAU * frequency * t + phase).sin()
            }
            Signal::Step { amplitude, at } => {
                if t >= *at {
                    *amplitude
                } else {
                    0.0
                }
            }
            Signal::Ramp { slope, start, duration } => slope * (t - start).clamp(0.0, *duration),
            Signal::Sampled { dt, values } => values[sample_index(t, *dt, values.len())],
        }
    }

    /// The time derivative at `t` (for a sampled signal: the slope to the next sample; a step
    /// has derivative 0 everywhere it is defined).
    pub fn derivative(&self, t: f64) -> f64 {
        match self {
            Signal::Constant { .. } | Signal::Step { .. } => 0.0,
            Signal::Sinusoid { amplitude, frequency, phase, .. } => {
                let w = std::f64::consts::TAU * frequency;
                amplitude * w * (w * t + phase).cos()
            }
            Signal::Ramp { slope, start, duration } => {
                if t >= *start && t < start + duration {
                    *slope
                } else {
                    0.0
                }
            }
            Signal::Sampled { dt, values } => {
                let k = sample_index(t, *dt, values.len());
                values.get(k + 1).map_or(0.0, |next| (next - values[k]) / dt)
            }
        }
    }
}

fn sample_index(t: f64, dt: f64, len: usize) -> usize {
    let k = (t / dt + 1e-9).floor();
    let k = if k.is_finite() && k > 0.0 { k as usize } else { 0 };
    k.min(len - 1)
}

/// Who pushes on the device, as data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum OperatorConfig {
    /// A pure force input: `F_h(t) = signal(t) · direction` (paper eq. 3).
    Force {
        /// Force magnitude (N) over time.
        signal: Signal,
        /// Direction, one component per DOF (not normalized: it scales). Default: first axis.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        direction: Option<Vec<f64>>,
    },
    /// An impedance hand pulling toward `x_d(t) = origin + target(t) · direction` through a
    /// spring-damper: `F_h = K_h (x_d − x_m) + B_h (ẋ_d − ẋ_m)`.
    Impedance {
        /// K_h (N/m), ≥ 0.
        stiffness: f64,
        /// B_h (N·s/m), ≥ 0.
        damping: f64,
        /// Desired position along `direction` (m) over time.
        target: Signal,
        /// Direction of the trajectory. Default: first axis.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        direction: Option<Vec<f64>>,
        /// Start of the trajectory. Default: the origin.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        origin: Option<Vec<f64>>,
    },
}

impl OperatorConfig {
    /// Checks every value for a device with `dof` degrees of freedom.
    pub fn validate(&self, field: &str, dof: usize) -> Result<(), ParamError> {
        match self {
            OperatorConfig::Force { signal, direction } => {
                signal.validate(&format!("{field}.signal"))?;
                if let Some(d) = direction {
                    check_vector(&format!("{field}.direction"), d, dof)?;
                }
            }
            OperatorConfig::Impedance { stiffness, damping, target, direction, origin } => {
                non_negative(&format!("{field}.stiffness"), *stiffness)?;
                non_negative(&format!("{field}.damping"), *damping)?;
                target.validate(&format!("{field}.target"))?;
                if let Some(d) = direction {
                    check_vector(&format!("{field}.direction"), d, dof)?;
                }
                if let Some(o) = origin {
                    check_vector(&format!("{field}.origin"), o, dof)?;
                }
            }
        }
        Ok(())
    }
}

fn axis_or<const N: usize>(v: &Option<Vec<f64>>, default: Vector<N>) -> Vector<N> {
    v.as_deref().map_or(default, Vector::<N>::from_column_slice)
}

/// The running operator for an N-DOF device.
#[derive(Debug, Clone)]
pub struct Operator<const N: usize> {
    kind: OperatorKind<N>,
    /// The sinusoid of a force operator, advanced by rotation ([`Phasor`]).
    phasor: Phasor,
}

/// sin θ of a sinusoid whose phase θ = 2π f t + φ advances by the same step from one call to
/// the next (a fixed-step loop), by rotating (sin θ, cos θ) through that step instead of
/// calling `sin`: the simulator's steps spend a fifth of their time in `sin` otherwise. Any
/// other phase is computed directly (and the step learnt anew); so is every
/// [`Phasor::RESYNC`]th, which keeps the rotation's rounding drift below 1e-13.
#[derive(Debug, Clone, Copy, Default)]
struct Phasor {
    /// The last phase, its sine and cosine; `known` once there is one.
    theta: f64,
    sin: f64,
    cos: f64,
    known: bool,
    /// The step from the phase before and its sine and cosine; `stepping` once learnt.
    step: f64,
    step_sin: f64,
    step_cos: f64,
    stepping: bool,
    /// Rotations since the last direct evaluation.
    rotations: u32,
}

impl Phasor {
    /// A direct evaluation at least this often.
    const RESYNC: u32 = 1024;
    /// How far a phase may lie from the last one plus the step, relative to the phase (and
    /// at least that many radians), to count as the next: the phase's own rounding is
    /// 1e-16 of it, so a few thousand times that is still the same step.
    const SAME_STEP: f64 = 1e-12;

    /// sin θ, and the phasor at θ.
    fn sin_at(self, theta: f64) -> (f64, Self) {
        if self.known {
            let stepped =
                (theta - (self.theta + self.step)).abs() <= Self::SAME_STEP * theta.abs().max(1.0);
            if self.stepping && stepped && self.rotations < Self::RESYNC {
                // sin(θ₀ + δ) = sin θ₀ cos δ + cos θ₀ sin δ, and the cosine alike.
                let sin = self.sin * self.step_cos + self.cos * self.step_sin;
                let cos = self.cos * self.step_cos - self.sin * self.step_sin;
                let next = Self { theta, sin, cos, rotations: self.rotations + 1, ..self };
                return (sin, next);
            }
            if !stepped {
                // A new step (the first, or the loop changed): learn it.
                let step = theta - self.theta;
                let (step_sin, step_cos) = step.sin_cos();
                let (sin, cos) = theta.sin_cos();
                let next = Self {
                    theta,
                    sin,
                    cos,
                    known: true,
                    step,
                    step_sin,
                    step_cos,
                    stepping: true,
                    rotations: 0,
                };
                return (sin, next);
            }
        }
        let (sin, cos) = theta.sin_cos();
        (sin, Self { theta, sin, cos, known: true, rotations: 0, ..self })
    }
}

#[derive(Debug, Clone)]
enum OperatorKind<const N: usize> {
    Force { signal: Signal, direction: Vector<N> },
    Impedance { k: f64, b: f64, target: Signal, direction: Vector<N>, origin: Vector<N> },
}

impl<const N: usize> Operator<N> {
    /// Builds the operator from a description (validated here).
    pub fn new(config: &OperatorConfig) -> Result<Self, ParamError> {
        config.validate("operator", N)?;
        let first_axis = Vector::<N>::from_fn(|i, _| if i == 0 { 1.0 } else { 0.0 });
        let kind = match config {
            OperatorConfig::Force { signal, direction } => OperatorKind::Force {
                signal: signal.clone(),
                direction: axis_or(direction, first_axis),
            },
            OperatorConfig::Impedance { stiffness, damping, target, direction, origin } => {
                OperatorKind::Impedance {
                    k: *stiffness,
                    b: *damping,
                    target: target.clone(),
                    direction: axis_or(direction, first_axis),
                    origin: axis_or(origin, Vector::zeros()),
                }
            }
        };
        Ok(Self { kind, phasor: Phasor::default() })
    }

    /// F_h at time `t` with the device at (x_m, ẋ_m). (`&mut`: a sinusoid's phase is advanced
    /// by rotation from one call to the next.)
    #[inline]
    pub fn force(&mut self, t: f64, x_m: &Vector<N>, v_m: &Vector<N>) -> Vector<N> {
        match &self.kind {
            OperatorKind::Force {
                signal: Signal::Sinusoid { amplitude, frequency, phase, offset },
                direction,
            } => {
                let (sin, phasor) =
                    self.phasor.sin_at(std::f64::consts::TAU * frequency * t + phase);
                self.phasor = phasor;
                direction * (offset + amplitude * sin)
            }
            OperatorKind::Force { signal, direction } => direction * signal.value(t),
            OperatorKind::Impedance { k, b, target, direction, origin } => {
                let x_d = origin + direction * target.value(t);
                let v_d = direction * target.derivative(t);
                (x_d - x_m) * *k + (v_d - v_m) * *b
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sinusoid_advanced_by_rotation_stays_the_sinusoid() {
        // An hour at 1 kHz of a 1 Hz force (phases up to 2.3e4 rad), then times out of step.
        let config = OperatorConfig::Force {
            signal: Signal::Sinusoid { amplitude: 1.5, frequency: 1.0, phase: 0.3, offset: 0.5 },
            direction: None,
        };
        let mut op = Operator::<1>::new(&config).unwrap();
        let (x, v) = (Vector::<1>::zeros(), Vector::<1>::zeros());
        let direct = |t: f64| 0.5 + 1.5 * (std::f64::consts::TAU * t + 0.3).sin();
        let mut worst = 0.0_f64;
        for k in (0..3_600_000u64).chain([10, 7, 7, 3_000_000, 12]) {
            let t = k as f64 * 1e-3;
            worst = worst.max((op.force(t, &x, &v)[0] - direct(t)).abs());
        }
        assert!(worst < 1e-10, "the rotation drifted by {worst} N");
        assert!(op.phasor.stepping, "a fixed step is learnt");
    }

    #[test]
    fn signals_evaluate_as_documented() {
        let s = Signal::Sinusoid { amplitude: 2.0, frequency: 0.25, phase: 0.0, offset: 1.0 };
        assert!((s.value(1.0) - 3.0).abs() < 1e-12);
        assert!(s.derivative(1.0).abs() < 1e-12);
        let step = Signal::Step { amplitude: 3.0, at: 1.0 };
        assert_eq!((step.value(0.999), step.value(1.0)), (0.0, 3.0));
        let ramp = Signal::Ramp { slope: 2.0, start: 1.0, duration: 0.5 };
        assert_eq!((ramp.value(0.5), ramp.value(1.25), ramp.value(9.0)), (0.0, 0.5, 1.0));
        let sampled = Signal::Sampled { dt: 0.5, values: vec![1.0, 2.0, 4.0] };
        assert_eq!((sampled.value(0.6), sampled.value(99.0)), (2.0, 4.0));
        assert_eq!(sampled.derivative(0.6), 4.0);
    }

    #[test]
    fn impedance_hand_pulls_toward_the_target() {
        let op = Operator::<1>::new(&OperatorConfig::Impedance {
            stiffness: 100.0,
            damping: 2.0,
            target: Signal::Constant { value: 0.1 },
            direction: None,
            origin: None,
        })
        .unwrap();
        let mut op = op;
        let f = op.force(0.0, &Vector::<1>::new(0.05), &Vector::<1>::new(1.0));
        assert!((f[0] - (100.0 * 0.05 - 2.0)).abs() < 1e-12);
    }

    #[test]
    fn rejects_bad_operators() {
        let nan = OperatorConfig::Force {
            signal: Signal::Sampled { dt: 0.001, values: vec![0.0, f64::NAN] },
            direction: None,
        };
        assert!(Operator::<1>::new(&nan).is_err());
        let wrong_dof = OperatorConfig::Force {
            signal: Signal::Constant { value: 1.0 },
            direction: Some(vec![1.0, 0.0]),
        };
        assert!(matches!(Operator::<3>::new(&wrong_dof), Err(ParamError::WrongLength { .. })));
    }
}
