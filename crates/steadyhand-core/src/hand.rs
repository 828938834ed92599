//! The compensator's model of the operator's hand: the estimate (K̂_h, B̂_h) that makes MMSP
//! operator-aware (docs/ARCHITECTURE.md, "Operator-aware MMSP").
//!
//! The paper proves MMSP stable for a pure force input F_h. A hand is an impedance,
//! `F_h = K_h (x_d − x_m) + B_h (ẋ_d − ẋ_m)`: its force depends on x_m = x_h − x_c, so F_e
//! comes back into x_h through the hand and the delay returns to the loop. With the estimate
//! in both model copies,
//!
//! ```text
//! device:  M̂ ẍ_c + (B̂ + B̂_h) ẋ_c + K̂_h x_c = α F_e(t − τ2)
//! VE:      M̂ ẍ_s + (B̂ + B̂_h) ẋ_s + K̂_h x_s = α F_e(t)
//! ```
//!
//! and a matched estimate, x_h obeys `M ẍ_h + B ẋ_h = K_h (x_d − x_h) + B_h (ẋ_d − ẋ_h)`,
//! independent of F_e again, and the VE touches a passive mass-spring-damper anchored at the
//! delayed hand target — stable for any delay. In discrete time the hand's pull on a copy,
//! `K̂_h x + B̂_h ẋ`, is taken at the start of each step and held over it like α F_e, which is
//! also how the simulator evaluates the hand, so the cancellation stays exact.

use serde::{Deserialize, Serialize};

use crate::error::{ParamError, non_negative};
use crate::model::{MassDamperParams, Vector};

/// A fixed estimate of the operator's hand impedance: stiffness K̂_h (N/m) and damping B̂_h
/// (N·s/m), both ≥ 0. Zero for both is plain MMSP.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct HandParams {
    /// K̂_h (N/m), ≥ 0.
    #[serde(default)]
    pub stiffness: f64,
    /// B̂_h (N·s/m), ≥ 0.
    #[serde(default)]
    pub damping: f64,
}

impl HandParams {
    /// Rejects a negative or non-finite stiffness or damping. `field` prefixes the error path.
    pub fn validate(&self, field: &str) -> Result<(), ParamError> {
        non_negative(&format!("{field}.stiffness"), self.stiffness)?;
        non_negative(&format!("{field}.damping"), self.damping)?;
        Ok(())
    }

    /// The estimated hand's pull on a model copy at (x, ẋ), `K̂_h x + B̂_h ẋ` (N): what the
    /// copy's input loses to it, `u = α F_e − (K̂_h x + B̂_h ẋ)`.
    #[inline]
    pub fn pull<const N: usize>(&self, x: &Vector<N>, v: &Vector<N>) -> Vector<N> {
        x * self.stiffness + v * self.damping
    }
}

/// The compensator's model in a scenario (the `[model]` table): M̂, B̂ and, optionally, the
/// estimate of the operator's hand (`[model.hand]`) that makes MMSP operator-aware.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct ModelParams {
    /// Apparent mass M̂ (kg), > 0.
    pub mass: f64,
    /// Viscous friction B̂ (N·s/m), ≥ 0.
    pub friction: f64,
    /// The operator's hand as MMSP models it: K̂_h, B̂_h (absent: plain MMSP, a pure force
    /// operator).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hand: Option<HandParams>,
}

impl ModelParams {
    /// M̂, B̂ as the mass-damper both model copies integrate.
    pub fn mass_damper(&self) -> MassDamperParams {
        MassDamperParams { mass: self.mass, friction: self.friction }
    }

    /// Rejects an invalid M̂, B̂ or hand estimate. `field` prefixes the error path.
    pub fn validate(&self, field: &str) -> Result<(), ParamError> {
        self.mass_damper().validate(field)?;
        if let Some(hand) = &self.hand {
            hand.validate(&format!("{field}.hand"))?;
        }
        Ok(())
    }
}

impl From<MassDamperParams> for ModelParams {
    /// The plain MMSP model (M̂, B̂) = (M, B) of `params`, no hand estimate.
    fn from(params: MassDamperParams) -> Self {
        Self { mass: params.mass, friction: params.friction, hand: None }
    }
}
