//! Delay profiles τ(t) for the two channels: τ1 (device → VE) and τ2 (VE → device).
//!
//! The paper's stability argument (eq. 8) holds for any *causal* time-varying delay:
//! `t − τ(t) > 0` and `τ̇(t) < 1`. A profile is validated at construction (non-negative,
//! finite), and [`DelayProfile::max_rate`] / [`DelayProfile::is_causal`] report whether it
//! meets the rate condition; a non-causal profile is still allowed (jitter-like reordering is
//! handled newest-wins by [`crate::channel::DelayChannel`]), but users can see that it is.

use serde::{Deserialize, Serialize};

use crate::error::{ParamError, finite, non_negative, positive};

/// A delay in seconds as a function of the send time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum DelayProfile {
    /// τ(t) = `delay` for all t.
    Constant {
        /// Delay in seconds.
        delay: f64,
    },
    /// Linear interpolation between `(time, delay)` knots; held constant before the first
    /// knot and after the last one. Times must be strictly increasing.
    PiecewiseLinear {
        /// `[time_s, delay_s]` pairs.
        points: Vec<[f64; 2]>,
    },
    /// τ(t) = `mean + amplitude · sin(2π t / period + phase)`.
    Sinusoid {
        /// Mean delay in seconds.
        mean: f64,
        /// Amplitude in seconds; `mean − |amplitude|` must be ≥ 0.
        amplitude: f64,
        /// Period in seconds.
        period: f64,
        /// Phase in radians.
        #[serde(default)]
        phase: f64,
    },
    /// One delay per step of length `dt`: `values[k]` applies to samples sent in
    /// `[k·dt, (k+1)·dt)`; the last value holds after the end of the array.
    PerStep {
        /// Spacing of the samples in seconds (normally the simulation step).
        dt: f64,
        /// Delays in seconds.
        // Tells generated bindings (python/tools/gen_scenario.py) that this is one value per
        // step, an array, not a vector with one component per DOF.
        #[cfg_attr(feature = "schema", schemars(extend("x-per-step" = true)))]
        values: Vec<f64>,
    },
}

impl DelayProfile {
    /// A constant delay of `delay` seconds (validated).
    pub fn constant(delay: f64) -> Result<Self, ParamError> {
        let p = DelayProfile::Constant { delay };
        p.validate("delay")?;
        Ok(p)
    }

    /// Rejects negative, non-finite or malformed profiles. `field` prefixes the error path.
    pub fn validate(&self, field: &str) -> Result<(), ParamError> {
        match self {
            DelayProfile::Constant { delay } => {
                non_negative(&format!("{field}.delay"), *delay)?;
            }
            DelayProfile::PiecewiseLinear { points } => {
                if points.is_empty() {
                    return Err(ParamError::Invalid {
                        field: format!("{field}.points"),
                        reason: "needs at least one [time, delay] point".into(),
                    });
                }
                let mut last_t = f64::NEG_INFINITY;
                for (i, [t, d]) in points.iter().enumerate() {
                    finite(&format!("{field}.points[{i}].time"), *t)?;
                    non_negative(&format!("{field}.points[{i}].delay"), *d)?;
                    if *t <= last_t {
                        return Err(ParamError::Invalid {
                            field: format!("{field}.points[{i}].time"),
                            reason: "times must be strictly increasing".into(),
                        });
                    }
                    last_t = *t;
                }
            }
            DelayProfile::Sinusoid { mean, amplitude, period, phase } => {
                finite(&format!("{field}.mean"), *mean)?;
                finite(&format!("{field}.amplitude"), *amplitude)?;
                positive(&format!("{field}.period"), *period)?;
                finite(&format!("{field}.phase"), *phase)?;
                non_negative(&format!("{field}.mean - |amplitude|"), mean - amplitude.abs())?;
            }
            DelayProfile::PerStep { dt, values } => {
                positive(&format!("{field}.dt"), *dt)?;
                if values.is_empty() {
                    return Err(ParamError::Invalid {
                        field: format!("{field}.values"),
                        reason: "needs at least one delay".into(),
                    });
                }
                for (i, v) in values.iter().enumerate() {
                    non_negative(&format!("{field}.values[{i}]"), *v)?;
                }
            }
        }
        Ok(())
    }

    /// τ(t) in seconds for a sample sent at time `t` (seconds). Never negative for a valid
    /// profile.
    #[inline]
    pub fn at(&self, t: f64) -> f64 {
        match self {
            DelayProfile::Constant { delay } => *delay,
            _ => self.varying_at(t),
        }
    }

    /// [`DelayProfile::at`] for the profiles that vary (kept out of line: a constant delay is
    /// the common case of a simulator step).
    fn varying_at(&self, t: f64) -> f64 {
        match self {
            DelayProfile::Constant { delay } => *delay,
            DelayProfile::PiecewiseLinear { points } => interpolate(points, t),
            DelayProfile::Sinusoid { mean, amplitude, period, phase } => {
                (mean + amplitude * (std::f64::consts::TAU * t / period + phase).sin()).max(0.0)
            }
            DelayProfile::PerStep { dt, values } => {
                let k = (t / dt + 1e-9).floor();
                let k = if k.is_finite() && k > 0.0 { k as usize } else { 0 };
                values[k.min(values.len() - 1)]
            }
        }
    }

    /// The largest delay the profile takes, in seconds (used to size channel buffers).
    pub fn max_delay(&self) -> f64 {
        match self {
            DelayProfile::Constant { delay } => *delay,
            DelayProfile::PiecewiseLinear { points } => {
                points.iter().map(|p| p[1]).fold(0.0, f64::max)
            }
            DelayProfile::Sinusoid { mean, amplitude, .. } => mean + amplitude.abs(),
            DelayProfile::PerStep { values, .. } => values.iter().copied().fold(0.0, f64::max),
        }
    }

    /// The supremum of τ̇ over the profile (1/s, dimensionless). For a per-step array this
    /// is the largest forward difference divided by the step.
    pub fn max_rate(&self) -> f64 {
        match self {
            DelayProfile::Constant { .. } => 0.0,
            DelayProfile::PiecewiseLinear { points } => points
                .windows(2)
                .map(|w| (w[1][1] - w[0][1]) / (w[1][0] - w[0][0]))
                .fold(0.0, f64::max),
            DelayProfile::Sinusoid { amplitude, period, .. } => {
                std::f64::consts::TAU * amplitude.abs() / period
            }
            DelayProfile::PerStep { dt, values } => {
                values.windows(2).map(|w| (w[1] - w[0]) / dt).fold(0.0, f64::max)
            }
        }
    }

    /// Whether the profile satisfies the paper's causality condition τ̇ < 1 everywhere
    /// (samples then never overtake each other).
    pub fn is_causal(&self) -> bool {
        self.max_rate() < 1.0
    }
}

fn interpolate(points: &[[f64; 2]], t: f64) -> f64 {
    let first = points[0];
    if t <= first[0] {
        return first[1];
    }
    // Knots are few; a linear scan is cheaper than a binary search for the usual 2–10.
    for w in points.windows(2) {
        let ([t0, d0], [t1, d1]) = (w[0], w[1]);
        if t <= t1 {
            return d0 + (d1 - d0) * (t - t0) / (t1 - t0);
        }
    }
    points[points.len() - 1][1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn piecewise_linear_interpolates_and_holds_ends() {
        let p = DelayProfile::PiecewiseLinear { points: vec![[1.0, 0.5], [3.0, 1.5]] };
        p.validate("tau1").unwrap();
        assert_eq!(p.at(0.0), 0.5);
        assert!((p.at(2.0) - 1.0).abs() < 1e-12);
        assert_eq!(p.at(10.0), 1.5);
        assert!((p.max_rate() - 0.5).abs() < 1e-12);
        assert!(p.is_causal());
        assert_eq!(p.max_delay(), 1.5);
    }

    #[test]
    fn causality_is_reported() {
        let steep = DelayProfile::PiecewiseLinear { points: vec![[0.0, 0.0], [1.0, 2.0]] };
        assert!(!steep.is_causal());
        let fast_sine =
            DelayProfile::Sinusoid { mean: 1.0, amplitude: 0.5, period: 2.0, phase: 0.0 };
        assert!(!fast_sine.is_causal(), "rate 2π·0.5/2 ≈ 1.57");
        let slow_sine =
            DelayProfile::Sinusoid { mean: 1.0, amplitude: 0.5, period: 8.0, phase: 0.0 };
        assert!(slow_sine.is_causal());
        let jumpy = DelayProfile::PerStep { dt: 0.001, values: vec![0.0, 0.01, 0.0] };
        assert!(!jumpy.is_causal());
    }

    #[test]
    fn per_step_indexes_by_step_and_holds_last() {
        let p = DelayProfile::PerStep { dt: 0.001, values: vec![0.1, 0.2, 0.3] };
        assert_eq!(p.at(0.0), 0.1);
        assert_eq!(p.at(0.001), 0.2);
        assert_eq!(p.at(0.002), 0.3);
        assert_eq!(p.at(5.0), 0.3);
    }

    #[test]
    fn rejects_bad_profiles() {
        assert!(DelayProfile::constant(-0.1).is_err());
        assert!(DelayProfile::constant(f64::NAN).is_err());
        let unsorted = DelayProfile::PiecewiseLinear { points: vec![[1.0, 0.5], [1.0, 0.6]] };
        assert!(unsorted.validate("tau1").is_err());
        let negative_sine =
            DelayProfile::Sinusoid { mean: 0.2, amplitude: 0.5, period: 8.0, phase: 0.0 };
        assert!(negative_sine.validate("tau1").is_err());
        let empty = DelayProfile::PerStep { dt: 0.001, values: vec![] };
        assert!(empty.validate("tau1").is_err());
    }
}
