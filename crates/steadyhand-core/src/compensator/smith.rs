//! The classic Smith predictor of the paper's figure 1 (Smith 1957), on the VE side.
//!
//! Figure 1 puts the whole controller next to the VE: the device half sends x_m as it is and
//! renders `α F_e(t − τ2)` (exactly [`super::UncompensatedDeviceHalf`]); the VE half runs the
//! model `M̂ ẍ_s + B̂ ẋ_s = α F_e(t)` and feeds the VE
//!
//! ```text
//! x_mr(t) = x_m(t − τ1) + x_s(t − τ̂) − x_s(t)          (velocity likewise)
//! ```
//!
//! where τ̂ is the estimate of the round trip τ1 + τ2. Since the model is linear,
//! `x_s(t − τ̂) = M̂(s) α F_e(t − τ̂)`: the delayed model output cancels the delayed effect of
//! F_e on x_m(t − τ1) — but only if τ̂ = τ1 + τ2 exactly. With a wrong estimate, or a delay
//! that varies, the cancellation fails and the delayed loop of eq. (1) comes back through the
//! residual `α M̂ (e^{−sτ̂} − e^{−s(τ1+τ2)}) F_e`. The paper's §3.1 moves the buffer to the device
//! side (figure 2, then 3) so that the channel itself does the delaying: that is MMSP, which
//! needs no estimate.
//!
//! # Discrete time
//!
//! τ̂ becomes `D̂ = ceil(τ̂/dt)` steps ([`crate::channel::delay_steps`]); the model history
//! x_s\[k − D̂\], ẋ_s\[k − D̂\] lives in a ring buffer of D̂ + 1 states allocated at
//! construction. In the simulator, a sample that crosses τ2 < dt still waits one step (the
//! computational delay, see [`crate::sim`]), so the exact estimate is
//! `(ceil(τ1/dt) + max(ceil(τ2/dt), 1))·dt`; with it and constant delays the VE reference is
//! the MMSP one, step for step.
//!
//! # Wire format
//!
//! Forward `x = x_m`, `v = ẋ_m`, `energy = 0`; backward `f = F_e`, `energy = 0`.

use serde::{Deserialize, Serialize};

use crate::channel::delay_steps;
use crate::compensator::{
    BackwardSample, CompensatorParams, EnvironmentHalf, ForwardSample, Latest,
};
use crate::error::{ParamError, non_negative};
use crate::model::{MassDamper, Vector};

/// The largest delay estimate, in steps, the Smith predictor accepts (10 minutes at 1 kHz):
/// its history buffer is allocated up front.
pub const MAX_ESTIMATE_STEPS: u64 = 600_000;

/// Settings of the classic Smith predictor.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct SmithParams {
    /// τ̂: estimate of the round-trip delay τ1 + τ2 (s). When a scenario leaves it out,
    /// [`crate::Scenario::compensator_params`] fills in `τ1(0) + τ2(0)` — what a ping at the
    /// start of the session would measure. Building the Smith VE half without one is an error.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay_estimate: Option<f64>,
}

impl SmithParams {
    /// Rejects a negative or non-finite estimate.
    pub fn validate(&self, field: &str) -> Result<(), ParamError> {
        if let Some(d) = self.delay_estimate {
            non_negative(&format!("{field}.delay_estimate"), d)?;
        }
        Ok(())
    }
}

/// The VE half of the classic Smith predictor (see the module docs).
#[derive(Debug, Clone)]
pub struct SmithEnvironmentHalf<const N: usize> {
    /// The model copy; its state is x_s, ẋ_s.
    model: MassDamper<N>,
    alpha: f64,
    /// x_s, ẋ_s of the last D̂ + 1 steps, indexed by step modulo the length.
    history: Vec<(Vector<N>, Vector<N>)>,
    /// Steps taken (`reference` calls).
    k: usize,
}

impl<const N: usize> SmithEnvironmentHalf<N> {
    /// A VE half with model (M̂, B̂), gain α and delay estimate τ̂ from `params`, stepping at
    /// `dt`.
    pub fn new(params: &CompensatorParams, dt: f64) -> Result<Self, ParamError> {
        params.validate()?;
        let model = MassDamper::new(params.model, dt)?;
        let estimate =
            params.baselines.smith.delay_estimate.ok_or_else(|| ParamError::Invalid {
                field: "baselines.smith.delay_estimate".into(),
                reason: "the classic Smith predictor needs an estimate of tau1 + tau2 (s)".into(),
            })?;
        let steps = delay_steps(estimate, dt);
        if steps > MAX_ESTIMATE_STEPS {
            return Err(ParamError::Invalid {
                field: "baselines.smith.delay_estimate".into(),
                reason: format!("{steps} steps exceed the limit of {MAX_ESTIMATE_STEPS}"),
            });
        }
        let zero = (Vector::zeros(), Vector::zeros());
        Ok(Self { model, alpha: params.alpha, history: vec![zero; steps as usize + 1], k: 0 })
    }

    /// D̂, the estimate in steps.
    pub fn estimate_steps(&self) -> usize {
        self.history.len() - 1
    }
}

impl<const N: usize> EnvironmentHalf<N> for SmithEnvironmentHalf<N> {
    /// x_mr\[k\] = x_m\[k − d1\] + x_s\[k − D̂\] − x_s\[k\] (velocity likewise).
    fn reference(&mut self, received: &Latest<ForwardSample<N>>) -> (Vector<N>, Vector<N>) {
        let received = received.get();
        let len = self.history.len();
        self.history[self.k % len] = (self.model.x, self.model.v);
        // Written D̂ steps ago (or still the initial rest state while k < D̂).
        let (x_old, v_old) = self.history[(self.k + 1) % len];
        self.k += 1;
        let (x_m, v_m) =
            received.map_or_else(|| (Vector::zeros(), Vector::zeros()), |s| (s.x, s.v));
        (x_m + (x_old - self.model.x), v_m + (v_old - self.model.v))
    }

    /// Advances x_s under α F_e(t) and sends F_e back.
    fn feedback(&mut self, f_e: &Vector<N>) -> BackwardSample<N> {
        self.model.step(&(f_e * self.alpha));
        BackwardSample { f: *f_e, energy: 0.0 }
    }
}
