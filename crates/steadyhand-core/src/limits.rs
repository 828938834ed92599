//! Plausible physical ranges of scenario values, in one table.
//!
//! [`Scenario::validate`](crate::Scenario::validate) first checks what every constructor
//! checks (finite, positive where a value must be, vector lengths, strictly increasing knots)
//! and then that every number lies in the plausible range of its kind below. A value outside
//! is almost always a typo or a unit slip (1e308 N, a delay in milliseconds written as
//! seconds), and a run with it would only produce overflow; the error names the field and the
//! range, e.g.
//!
//! ```text
//! operator.signal.amplitude = 1e308 N is outside the plausible range [-1e4, 1e4] N
//! ```
//!
//! The ranges are wide on purpose (a haptic device renders 1–50 N and 10³–10⁴ N/m; the ranges
//! allow several orders of magnitude more) and every built-in preset lies well inside them.
//! The library's constructors ([`MassDamperParams::new`](crate::MassDamperParams::new),
//! [`VirtualEnvironment::new`](crate::VirtualEnvironment::new), …) do not apply them:
//! scenarios, which come from files and users, do, and so do the other places that take a
//! user's numbers straight in (the Python compensator halves, stability and workspace maps,
//! a device's limits in the runtime).
//!
//! | range | values | fields |
//! |---|---|---|
//! | [`DURATION`] | (0, 1e6] s | `duration` |
//! | [`DT`] | [1e-6, 1] s | `dt` |
//! | [`ALPHA`] | (0, 100] | `alpha` |
//! | [`MASS`] | [1e-6, 1e3] kg | `device.mass`, `model.mass`, `environment.probe.mass`, `arm.masses[i]`, a rigid world's body masses |
//! | [`MASS_OR_NONE`] | [0, 1e3] kg | `arm.handle_mass` |
//! | [`JOINT_DAMPING`] | [0, 1e4] N·m·s/rad | `arm.joint_friction[i]` |
//! | [`LENGTH`] | (0, 100] m | `arm.lengths[i]`, a rigid world's sizes |
//! | [`DAMPING`] | [0, 1e5] N·s/m | `*.friction`, every `damping`, `model.hand.max_damping` |
//! | [`STIFFNESS`] | [0, 1e7] N/m | every `stiffness`, `model.hand.max_stiffness` |
//! | [`FORCE`] | [-1e4, 1e4] N | force signals: `value`, `amplitude`, `offset`, `values[i]` |
//! | [`FORCE_RATE`] | [-1e6, 1e6] N/s | force ramp `slope` |
//! | [`POSITION`] | [-100, 100] m | wall `position`, operator `origin`, target signals |
//! | [`SPEED`] | [-100, 100] m/s | target ramp `slope`, `baselines.tdpa.min_velocity` |
//! | [`DIRECTION`] | [-1e3, 1e3] | operator `direction`, wall `normal` (components) |
//! | [`FREQUENCY`] | [0, 1e4] Hz | signal `frequency`, `baselines.wave.filter_cutoff` |
//! | [`PHASE`] | [-1e3, 1e3] rad | every `phase`, `arm.home[i]` |
//! | [`TIME`] | [-1e6, 1e6] s | signal `at`, `start`; delay knot times |
//! | [`SPAN`] | [0, 1e6] s | ramp `duration`, `model.hand.forgetting_time`, `model.hand.rate_time` |
//! | [`PERIOD`] | (0, 1e6] s | sinusoidal delay `period` |
//! | [`SPACING`] | (0, 1e3] s | `dt` of sampled signals and per-step delays |
//! | [`DELAY`] | [0, 60] s | every delay, `baselines.smith.delay_estimate` |
//! | [`DELAY_SWING`] | [-60, 60] s | sinusoidal delay `amplitude` |
//! | [`IMPEDANCE`] | (0, 1e6] N·s/m | `baselines.wave.impedance` |
//! | [`DRIFT_GAIN`] | [0, 1e4] 1/s | `baselines.wave.drift_gain` |
//! | [`DAMPING_CAP`] | (0, 1e12] N·s/m | `baselines.tdpa.max_damping` |
//! | [`ADMITTANCE_CAP`] | (0, 1e12] m/(N·s) | `baselines.tdpa.max_admittance` |
//! | [`FORCE_FLOOR`] | [0, 1e4] N | `baselines.tdpa.min_force` |
//! | [`POWER_CAP`] | (0, 1e12] W | `baselines.tdpa.max_power` |
//!
//! The TDPA caps go up to 1e12 so that "no cap" can still be written as a huge number.
//! A delay's range is what a network (or a satellite hop) can plausibly do; the simulator's
//! channel buffers are sized by the samples a run can have in flight, never by the delay
//! alone ([`crate::channel::DelayChannel::for_run`]), so any delay in range costs no more
//! memory than the run's own trace.

use std::fmt;

use crate::compensator::BaselineParams;
use crate::delay::DelayProfile;
use crate::environment::EnvironmentConfig;
use crate::error::ParamError;
use crate::operator::{OperatorConfig, Signal};
use crate::scenario::Scenario;

/// An interval of plausible values with its unit: `[min, max]`, or `(min, max]` when the
/// lower end is excluded (a mass must be positive).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlausibleRange {
    /// Lower end.
    pub min: f64,
    /// Upper end (included).
    pub max: f64,
    /// Whether `min` itself is excluded.
    pub min_excluded: bool,
    /// Unit as shown in messages (`""` for a dimensionless value).
    pub unit: &'static str,
}

impl PlausibleRange {
    /// `[min, max]` in `unit`.
    pub const fn closed(min: f64, max: f64, unit: &'static str) -> Self {
        Self { min, max, min_excluded: false, unit }
    }

    /// `(min, max]` in `unit`.
    pub const fn above(min: f64, max: f64, unit: &'static str) -> Self {
        Self { min, max, min_excluded: true, unit }
    }

    /// Whether `value` lies in the range (never for NaN).
    pub fn contains(&self, value: f64) -> bool {
        let above_min = if self.min_excluded { value > self.min } else { value >= self.min };
        above_min && value <= self.max
    }

    /// `Ok` if `value` lies in the range, else [`ParamError::Implausible`] naming `field`.
    pub fn check(&self, field: &str, value: f64) -> Result<(), ParamError> {
        if self.contains(value) {
            Ok(())
        } else {
            Err(ParamError::Implausible { field: field.to_owned(), value, range: *self })
        }
    }

    /// [`PlausibleRange::check`] on every component of `values`, named `field[i]`.
    pub fn check_all(&self, field: &str, values: &[f64]) -> Result<(), ParamError> {
        values.iter().enumerate().try_for_each(|(i, x)| self.check(&format!("{field}[{i}]"), *x))
    }

    /// `value` with this range's unit, formatted as in messages (`1e308 N`).
    pub fn quantity(&self, value: f64) -> String {
        with_unit(number(value), self.unit)
    }
}

impl fmt::Display for PlausibleRange {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let open = if self.min_excluded { '(' } else { '[' };
        let interval = format!("{open}{}, {}]", number(self.min), number(self.max));
        f.write_str(&with_unit(interval, self.unit))
    }
}

fn with_unit(text: String, unit: &str) -> String {
    if unit.is_empty() { text } else { format!("{text} {unit}") }
}

/// A number as short as it reads well: `0.25`, `200`, `1e3`, `1e308`, `1e-6`, `NaN`.
fn number(x: f64) -> String {
    if x.is_finite() && x != 0.0 && (x.abs() >= 1e3 || x.abs() < 1e-3) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// Simulated time: up to 1e6 s (11.6 days).
pub const DURATION: PlausibleRange = PlausibleRange::above(0.0, 1e6, "s");
/// Simulation step: 1 µs (1 MHz) to 1 s.
pub const DT: PlausibleRange = PlausibleRange::closed(1e-6, 1.0, "s");
/// α, the gain on the fed-back force (1 in the paper); 0 would feed back no force at all, so
/// the operator would feel nothing the compensator does.
pub const ALPHA: PlausibleRange = PlausibleRange::above(0.0, 100.0, "");
/// Masses: device, model, probe, arm links, world bodies (the paper's device: 0.2 kg). From
/// 1 mg: a mass near zero is not lighter, it is a division by nothing (1e-300 kg made every
/// force an infinite acceleration and a run of NaN).
pub const MASS: PlausibleRange = PlausibleRange::closed(1e-6, 1e3, "kg");
/// Viscous friction and damping (the paper's device: 3 N·s/m).
pub const DAMPING: PlausibleRange = PlausibleRange::closed(0.0, 1e5, "N·s/m");
/// Stiffness of walls, the virtual coupling and an impedance hand (devices render 10³–10⁴).
pub const STIFFNESS: PlausibleRange = PlausibleRange::closed(0.0, 1e7, "N/m");
/// Force values (haptic devices render up to a few tens of N).
pub const FORCE: PlausibleRange = PlausibleRange::closed(-1e4, 1e4, "N");
/// Slope of a force ramp.
pub const FORCE_RATE: PlausibleRange = PlausibleRange::closed(-1e6, 1e6, "N/s");
/// Positions: walls, the operator's origin and target (a workspace is well under 1 m).
pub const POSITION: PlausibleRange = PlausibleRange::closed(-100.0, 100.0, "m");
/// Speeds: slope of a target ramp, TDPA's velocity floor.
pub const SPEED: PlausibleRange = PlausibleRange::closed(-100.0, 100.0, "m/s");
/// Components of a direction or normal (dimensionless; a force direction also scales).
pub const DIRECTION: PlausibleRange = PlausibleRange::closed(-1e3, 1e3, "");
/// Frequencies of signals and filters.
pub const FREQUENCY: PlausibleRange = PlausibleRange::closed(0.0, 1e4, "Hz");
/// Phases.
pub const PHASE: PlausibleRange = PlausibleRange::closed(-1e3, 1e3, "rad");
/// Points in time: a step's or ramp's start, delay knots.
pub const TIME: PlausibleRange = PlausibleRange::closed(-1e6, 1e6, "s");
/// Lengths of time: a ramp's rise.
pub const SPAN: PlausibleRange = PlausibleRange::closed(0.0, 1e6, "s");
/// Period of a sinusoidal delay.
pub const PERIOD: PlausibleRange = PlausibleRange::above(0.0, 1e6, "s");
/// Spacing of sampled signals and per-step delays.
pub const SPACING: PlausibleRange = PlausibleRange::above(0.0, 1e3, "s");
/// One-way network delays (the paper: up to 1.5 s) and the Smith predictor's estimate.
pub const DELAY: PlausibleRange = PlausibleRange::closed(0.0, 60.0, "s");
/// Amplitude of a sinusoidal delay.
pub const DELAY_SWING: PlausibleRange = PlausibleRange::closed(-60.0, 60.0, "s");
/// Wave impedance b.
pub const IMPEDANCE: PlausibleRange = PlausibleRange::above(0.0, 1e6, "N·s/m");
/// Gain of the wave scheme's drift correction.
pub const DRIFT_GAIN: PlausibleRange = PlausibleRange::closed(0.0, 1e4, "1/s");
/// TDPA's damping cap β_max (up to 1e12: "no cap").
pub const DAMPING_CAP: PlausibleRange = PlausibleRange::above(0.0, 1e12, "N·s/m");
/// TDPA's admittance cap γ_max (up to 1e12: "no cap").
pub const ADMITTANCE_CAP: PlausibleRange = PlausibleRange::above(0.0, 1e12, "m/(N·s)");
/// TDPA's force floor.
pub const FORCE_FLOOR: PlausibleRange = PlausibleRange::closed(0.0, 1e4, "N");
/// TDPA's bound on the power the other end can put into the channel.
pub const POWER_CAP: PlausibleRange = PlausibleRange::above(0.0, 1e12, "W");

/// Sizes of bodies and probes in a rigid world, tolerances (a workspace is well under 1 m).
pub const LENGTH: PlausibleRange = PlausibleRange::above(0.0, 100.0, "m");
/// Gravity and other accelerations (Earth: 9.81 m/s²).
pub const ACCELERATION: PlausibleRange = PlausibleRange::closed(-1e3, 1e3, "m/s²");
/// Coulomb friction coefficients (rubber on rubber ≈ 1–2).
pub const FRICTION: PlausibleRange = PlausibleRange::closed(0.0, 100.0, "");
/// A mass that may be zero: the arm's handle.
pub const MASS_OR_NONE: PlausibleRange = PlausibleRange::closed(0.0, 1e3, "kg");
/// Viscous friction of a joint.
pub const JOINT_DAMPING: PlausibleRange = PlausibleRange::closed(0.0, 1e4, "N·m·s/rad");
/// Dimensionless ratios such as a damping ratio.
pub const RATIO: PlausibleRange = PlausibleRange::closed(0.0, 1e3, "");

/// Checks every number of `s` against its plausible range; the error names the first field
/// outside its range. Assumes the structural checks of [`Scenario::validate`] passed.
pub(crate) fn check_scenario(s: &Scenario) -> Result<(), ParamError> {
    DURATION.check("duration", s.duration)?;
    DT.check("dt", s.dt)?;
    ALPHA.check("alpha", s.alpha)?;
    for (name, p) in [("device", &s.device), ("model", &s.model.mass_damper())] {
        MASS.check(&format!("{name}.mass"), p.mass)?;
        DAMPING.check(&format!("{name}.friction"), p.friction)?;
    }
    if let Some(hand) = &s.model.hand {
        hand_estimate("model.hand", hand)?;
    }
    if let Some(arm) = &s.arm {
        LENGTH.check_all("arm.lengths", &arm.lengths)?;
        MASS.check_all("arm.masses", &arm.masses)?;
        MASS_OR_NONE.check("arm.handle_mass", arm.handle_mass)?;
        JOINT_DAMPING.check_all("arm.joint_friction", &arm.joint_friction)?;
        PHASE.check_all("arm.home", &arm.home)?;
    }
    operator(&s.operator)?;
    environment(&s.environment)?;
    for (name, d) in [("delays.tau1", &s.delays.tau1), ("delays.tau2", &s.delays.tau2)] {
        delay(name, d)?;
    }
    baselines(&s.baselines)
}

/// A `[model.hand]` table: the estimate and, online, its limits and times.
fn hand_estimate(field: &str, h: &crate::hand::HandParams) -> Result<(), ParamError> {
    STIFFNESS.check(&format!("{field}.stiffness"), h.stiffness)?;
    DAMPING.check(&format!("{field}.damping"), h.damping)?;
    STIFFNESS.check(&format!("{field}.max_stiffness"), h.max_stiffness)?;
    DAMPING.check(&format!("{field}.max_damping"), h.max_damping)?;
    SPAN.check(&format!("{field}.forgetting_time"), h.forgetting_time)?;
    SPAN.check(&format!("{field}.rate_time"), h.rate_time)
}

/// A signal whose values are in `value` units and whose slopes are in `rate` units.
fn signal(
    field: &str,
    s: &Signal,
    value: &PlausibleRange,
    rate: &PlausibleRange,
) -> Result<(), ParamError> {
    let f = |name: &str| format!("{field}.{name}");
    match s {
        Signal::Constant { value: v } => value.check(&f("value"), *v),
        Signal::Sinusoid { amplitude, frequency, phase, offset } => {
            value.check(&f("amplitude"), *amplitude)?;
            FREQUENCY.check(&f("frequency"), *frequency)?;
            PHASE.check(&f("phase"), *phase)?;
            value.check(&f("offset"), *offset)
        }
        Signal::Step { amplitude, at } => {
            value.check(&f("amplitude"), *amplitude)?;
            TIME.check(&f("at"), *at)
        }
        Signal::Ramp { slope, start, duration } => {
            rate.check(&f("slope"), *slope)?;
            TIME.check(&f("start"), *start)?;
            SPAN.check(&f("duration"), *duration)
        }
        Signal::Sampled { dt, values } => {
            SPACING.check(&f("dt"), *dt)?;
            value.check_all(&f("values"), values)
        }
    }
}

fn operator(op: &OperatorConfig) -> Result<(), ParamError> {
    match op {
        OperatorConfig::Force { signal: s, direction } => {
            signal("operator.signal", s, &FORCE, &FORCE_RATE)?;
            DIRECTION.check_all("operator.direction", direction.as_deref().unwrap_or_default())
        }
        OperatorConfig::Impedance { stiffness, damping, target, direction, origin } => {
            STIFFNESS.check("operator.stiffness", *stiffness)?;
            DAMPING.check("operator.damping", *damping)?;
            signal("operator.target", target, &POSITION, &SPEED)?;
            DIRECTION.check_all("operator.direction", direction.as_deref().unwrap_or_default())?;
            POSITION.check_all("operator.origin", origin.as_deref().unwrap_or_default())
        }
    }
}

fn environment(env: &EnvironmentConfig) -> Result<(), ParamError> {
    STIFFNESS.check("environment.coupling.stiffness", env.coupling.stiffness)?;
    DAMPING.check("environment.coupling.damping", env.coupling.damping)?;
    MASS.check("environment.probe.mass", env.probe.mass)?;
    DAMPING.check("environment.probe.damping", env.probe.damping)?;
    for (i, w) in env.walls.iter().enumerate() {
        let f = |name: &str| format!("environment.walls[{i}].{name}");
        POSITION.check_all(&f("position"), &w.position)?;
        DIRECTION.check_all(&f("normal"), &w.normal)?;
        STIFFNESS.check(&f("stiffness"), w.stiffness)?;
        DAMPING.check(&f("damping"), w.damping)?;
    }
    Ok(())
}

fn delay(field: &str, d: &DelayProfile) -> Result<(), ParamError> {
    let f = |name: &str| format!("{field}.{name}");
    match d {
        DelayProfile::Constant { delay } => DELAY.check(&f("delay"), *delay),
        DelayProfile::PiecewiseLinear { points } => {
            points.iter().enumerate().try_for_each(|(i, [t, d])| {
                TIME.check(&format!("{field}.points[{i}].time"), *t)?;
                DELAY.check(&format!("{field}.points[{i}].delay"), *d)
            })
        }
        DelayProfile::Sinusoid { mean, amplitude, period, phase } => {
            DELAY.check(&f("mean"), *mean)?;
            DELAY_SWING.check(&f("amplitude"), *amplitude)?;
            PERIOD.check(&f("period"), *period)?;
            PHASE.check(&f("phase"), *phase)
        }
        DelayProfile::PerStep { dt, values } => {
            SPACING.check(&f("dt"), *dt)?;
            DELAY.check_all(&f("values"), values)
        }
    }
}

fn baselines(b: &BaselineParams) -> Result<(), ParamError> {
    if let Some(d) = b.smith.delay_estimate {
        DELAY.check("baselines.smith.delay_estimate", d)?;
    }
    if let Some(z) = b.wave.impedance {
        IMPEDANCE.check("baselines.wave.impedance", z)?;
    }
    DRIFT_GAIN.check("baselines.wave.drift_gain", b.wave.drift_gain)?;
    FREQUENCY.check("baselines.wave.filter_cutoff", b.wave.filter_cutoff)?;
    if let Some(c) = b.tdpa.max_damping {
        DAMPING_CAP.check("baselines.tdpa.max_damping", c)?;
    }
    SPEED.check("baselines.tdpa.min_velocity", b.tdpa.min_velocity)?;
    if let Some(c) = b.tdpa.max_admittance {
        ADMITTANCE_CAP.check("baselines.tdpa.max_admittance", c)?;
    }
    FORCE_FLOOR.check("baselines.tdpa.min_force", b.tdpa.min_force)?;
    POWER_CAP.check("baselines.tdpa.max_power", b.tdpa.max_power)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_format_as_in_messages() {
        assert_eq!(FORCE.to_string(), "[-1e4, 1e4] N");
        assert_eq!(MASS.to_string(), "[1e-6, 1e3] kg");
        assert_eq!(DT.to_string(), "[1e-6, 1] s");
        assert_eq!(ALPHA.to_string(), "(0, 100]");
        assert_eq!(FORCE.quantity(1e308), "1e308 N");
        assert_eq!(FORCE.quantity(0.25), "0.25 N");
        assert_eq!(MASS.quantity(f64::NAN), "NaN kg");
    }

    #[test]
    fn ends_are_included_or_excluded_as_stated() {
        assert!(MASS.contains(1e3) && !MASS.contains(0.0) && !MASS.contains(1e3 * (1.0 + 1e-15)));
        assert!(DAMPING.contains(0.0) && !DAMPING.contains(-1e-300));
        assert!(!FORCE.contains(f64::NAN) && !FORCE.contains(f64::INFINITY));
    }
}
