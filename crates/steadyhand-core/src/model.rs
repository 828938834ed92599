//! The linear mass-damper `M ẍ + B ẋ = u` and its one discretization.
//!
//! The same [`MassDamperZoh`] coefficients drive the device plant (M, B) and both MMSP model
//! copies (M̂, B̂): with one discretization everywhere the cancellation of eq. (4)–(8) is exact
//! in discrete time; with two it is only approximate (docs/ARCHITECTURE.md, "Discrete time:
//! rules and invariants").
//!
//! # Discretization: exact zero-order hold
//!
//! With `u` held constant over a step of length `dt`, a = B/M and e = exp(−a·dt), the exact
//! solution of `M ẍ + B ẋ = u` is
//!
//! ```text
//! v[k+1] = e·v[k]            + (1 − e)/B · u[k]
//! x[k+1] = x[k] + (1 − e)/a · v[k] + (dt − (1 − e)/a)/B · u[k]
//! ```
//!
//! and for B = 0 (no friction) its limit `v += dt/M·u`, `x += dt·v + dt²/(2M)·u`. `1 − e` is
//! computed with `expm1`, and for `a·dt < 10⁻³` the coefficients come from their Taylor series
//! in `a·dt` (the closed form cancels catastrophically there), so that tiny friction and zero
//! friction join continuously. The map is linear, which is what makes `x_h = x_m + x_c`
//! independent of F_e in discrete time.

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use crate::error::{ParamError, non_negative, positive};

/// An N-vector of f64: positions, velocities or forces of an N-DOF device.
pub type Vector<const N: usize> = SVector<f64, N>;

/// Apparent mass and viscous friction of a linear device model `M ẍ + B ẋ = u` (isotropic: the
/// same on every axis); a scenario's real device (plant) and the compensator's model M̂, B̂.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct MassDamperParams {
    /// Apparent mass M (kg), > 0.
    pub mass: f64,
    /// Viscous friction B (N·s/m), ≥ 0.
    pub friction: f64,
}

impl MassDamperParams {
    /// Validated parameters; `field` names them in errors (e.g. `device`, `model`).
    pub fn new(mass: f64, friction: f64) -> Result<Self, ParamError> {
        let p = Self { mass, friction };
        p.validate("params")?;
        Ok(p)
    }

    /// Rejects a non-positive or non-finite mass and a negative or non-finite friction.
    pub fn validate(&self, field: &str) -> Result<(), ParamError> {
        positive(&format!("{field}.mass"), self.mass)?;
        non_negative(&format!("{field}.friction"), self.friction)?;
        Ok(())
    }
}

/// The zero-order-hold transition coefficients of `M ẍ + B ẋ = u` for one step `dt`
/// (see the module docs for the formulas).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassDamperZoh {
    /// ∂x\[k+1\]/∂v\[k\]
    pub x_from_v: f64,
    /// ∂x\[k+1\]/∂u\[k\]
    pub x_from_u: f64,
    /// ∂v\[k+1\]/∂v\[k\]
    pub v_from_v: f64,
    /// ∂v\[k+1\]/∂u\[k\]
    pub v_from_u: f64,
}

impl MassDamperZoh {
    /// Coefficients for `params` and step `dt` (s); `dt` must be positive and finite.
    pub fn new(params: MassDamperParams, dt: f64) -> Result<Self, ParamError> {
        params.validate("params")?;
        positive("dt", dt)?;
        let MassDamperParams { mass: m, friction: b } = params;
        let a = b / m;
        let y = a * dt;
        let coeffs = if y < 1e-3 {
            // Small a·dt (including B = 0): the closed form cancels catastrophically, so use
            // its Taylor series in y = a·dt (truncation error < y⁵/5040, i.e. < 2e-19).
            let x_from_u = dt * dt / m * (0.5 - y / 6.0 + y * y / 24.0 - y.powi(3) / 120.0);
            let one_minus_e_over_a = dt * (1.0 - y / 2.0 + y * y / 6.0 - y.powi(3) / 24.0);
            Self {
                x_from_v: one_minus_e_over_a,
                x_from_u,
                v_from_v: 1.0 - y * one_minus_e_over_a / dt,
                v_from_u: one_minus_e_over_a / m,
            }
        } else {
            let one_minus_e = -(-y).exp_m1();
            Self {
                x_from_v: one_minus_e / a,
                x_from_u: (dt - one_minus_e / a) / b,
                v_from_v: 1.0 - one_minus_e,
                v_from_u: one_minus_e / b,
            }
        };
        Ok(coeffs)
    }

    /// One step: returns `(x[k+1], v[k+1])` from `(x[k], v[k])` and the force `u[k]`.
    #[inline]
    pub fn step<const N: usize>(
        &self,
        x: &Vector<N>,
        v: &Vector<N>,
        u: &Vector<N>,
    ) -> (Vector<N>, Vector<N>) {
        let x_next = x + v * self.x_from_v + u * self.x_from_u;
        let v_next = v * self.v_from_v + u * self.v_from_u;
        (x_next, v_next)
    }
}

/// A mass-damper with its state: the device plant, or one MMSP model copy.
#[derive(Debug, Clone, PartialEq)]
pub struct MassDamper<const N: usize> {
    params: MassDamperParams,
    zoh: MassDamperZoh,
    /// Position (m).
    pub x: Vector<N>,
    /// Velocity (m/s).
    pub v: Vector<N>,
}

impl<const N: usize> MassDamper<N> {
    /// A mass-damper at rest at the origin, stepping with `dt` seconds.
    pub fn new(params: MassDamperParams, dt: f64) -> Result<Self, ParamError> {
        Ok(Self {
            params,
            zoh: MassDamperZoh::new(params, dt)?,
            x: Vector::zeros(),
            v: Vector::zeros(),
        })
    }

    /// Advances the state by one step under the force `u` (N), held over the step.
    #[inline]
    pub fn step(&mut self, u: &Vector<N>) {
        (self.x, self.v) = self.zoh.step(&self.x, &self.v, u);
    }

    /// The parameters this model was built with.
    pub fn params(&self) -> MassDamperParams {
        self.params
    }

    /// The discretization coefficients.
    pub fn zoh(&self) -> MassDamperZoh {
        self.zoh
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    type V1 = Vector<1>;

    #[test]
    fn zoh_matches_the_continuous_step_response() {
        // Constant force u from rest: v(t) = u/B (1 − e^{−at}), x(t) = u/B (t − (1 − e^{−at})/a).
        let (m, b, u, dt) = (0.2, 3.0, 2.0, 0.001);
        let mut md = MassDamper::<1>::new(MassDamperParams::new(m, b).unwrap(), dt).unwrap();
        for _ in 0..1000 {
            md.step(&V1::new(u));
        }
        let (a, t) = (b / m, 1.0);
        let v_exact = u / b * (1.0 - (-a * t).exp());
        let x_exact = u / b * (t - (1.0 - (-a * t).exp()) / a);
        assert!((md.v[0] - v_exact).abs() < 1e-12, "{} vs {}", md.v[0], v_exact);
        assert!((md.x[0] - x_exact).abs() < 1e-12, "{} vs {}", md.x[0], x_exact);
    }

    #[test]
    fn frictionless_limit_is_the_double_integrator() {
        let mut md = MassDamper::<1>::new(MassDamperParams::new(0.5, 0.0).unwrap(), 0.01).unwrap();
        for _ in 0..100 {
            md.step(&V1::new(1.0));
        }
        // x = u t² / (2m) = 1 s² / 1 kg
        assert!((md.x[0] - 1.0).abs() < 1e-12);
        assert!((md.v[0] - 2.0).abs() < 1e-12);
    }

    #[test]
    fn tiny_friction_is_continuous_with_zero_friction() {
        let z0 = MassDamperZoh::new(MassDamperParams::new(0.2, 0.0).unwrap(), 0.001).unwrap();
        let z1 = MassDamperZoh::new(MassDamperParams::new(0.2, 1e-7).unwrap(), 0.001).unwrap();
        assert!((z0.x_from_u - z1.x_from_u).abs() < 1e-12);
        assert!((z0.v_from_u - z1.v_from_u).abs() < 1e-9);
        // And the two branches agree at the switch-over a·dt = 1e-3.
        let below =
            MassDamperZoh::new(MassDamperParams::new(1.0, 0.999_999).unwrap(), 0.001).unwrap();
        let above =
            MassDamperZoh::new(MassDamperParams::new(1.0, 1.000_001).unwrap(), 0.001).unwrap();
        assert!((below.x_from_u - above.x_from_u).abs() < 1e-15);
        assert!((below.v_from_v - above.v_from_v).abs() < 1e-8);
    }

    #[test]
    fn rejects_invalid_parameters() {
        assert!(matches!(MassDamperParams::new(-0.2, 3.0), Err(ParamError::NotPositive { .. })));
        assert!(matches!(MassDamperParams::new(0.0, 3.0), Err(ParamError::NotPositive { .. })));
        assert!(matches!(MassDamperParams::new(0.2, -1.0), Err(ParamError::Negative { .. })));
        assert!(MassDamperParams::new(f64::NAN, 1.0).is_err());
        let p = MassDamperParams::new(0.2, 3.0).unwrap();
        assert!(MassDamperZoh::new(p, 0.0).is_err());
        assert!(MassDamperZoh::new(p, f64::INFINITY).is_err());
    }
}
