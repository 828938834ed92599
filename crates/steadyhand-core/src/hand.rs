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

use crate::error::{ParamError, non_negative, positive};
use crate::model::{MassDamperParams, MassDamperZoh, Vector};

/// Where the hand estimate comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "kebab-case")]
pub enum HandEstimateKind {
    /// `stiffness` and `damping` as given, for the whole session.
    #[default]
    Fixed,
    /// Estimated while the session runs from what the device measures ([`HandEstimator`]),
    /// starting from `stiffness` and `damping`.
    Online,
}

/// The estimate of the operator's hand impedance MMSP puts into both model copies: stiffness
/// K̂_h (N/m) and damping B̂_h (N·s/m), both ≥ 0, fixed or estimated online. Zero for both,
/// fixed, is plain MMSP.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct HandParams {
    /// `fixed` (default) or `online`.
    #[serde(default)]
    pub estimate: HandEstimateKind,
    /// K̂_h (N/m), ≥ 0; online, the starting value.
    #[serde(default)]
    pub stiffness: f64,
    /// B̂_h (N·s/m), ≥ 0; online, the starting value.
    #[serde(default)]
    pub damping: f64,
    /// Online: the largest K̂_h the estimate may take (N/m), > 0.
    #[serde(default = "default_max_stiffness")]
    pub max_stiffness: f64,
    /// Online: the largest B̂_h (N·s/m), > 0.
    #[serde(default = "default_max_damping")]
    pub max_damping: f64,
    /// Online: the forgetting time of the least-squares fit (s), > 0: older samples weigh
    /// e⁻¹ after this long.
    #[serde(default = "default_forgetting_time")]
    pub forgetting_time: f64,
    /// Online: the shortest time the estimate may take to cross its whole range (s), > 0 —
    /// so that it moves slowly against the loop (and the round trip) it is part of.
    #[serde(default = "default_rate_time")]
    pub rate_time: f64,
}

/// Defaults of the online estimate's limits and times (see [`HandParams`]).
const MAX_STIFFNESS: f64 = 5000.0;
const MAX_DAMPING: f64 = 50.0;
const FORGETTING_TIME: f64 = 0.2;
const RATE_TIME: f64 = 0.5;

fn default_max_stiffness() -> f64 {
    MAX_STIFFNESS
}
fn default_max_damping() -> f64 {
    MAX_DAMPING
}
fn default_forgetting_time() -> f64 {
    FORGETTING_TIME
}
fn default_rate_time() -> f64 {
    RATE_TIME
}

impl Default for HandParams {
    fn default() -> Self {
        Self::fixed(0.0, 0.0)
    }
}

impl HandParams {
    /// A fixed estimate K̂_h = `stiffness`, B̂_h = `damping` (not validated).
    pub const fn fixed(stiffness: f64, damping: f64) -> Self {
        Self {
            estimate: HandEstimateKind::Fixed,
            stiffness,
            damping,
            max_stiffness: MAX_STIFFNESS,
            max_damping: MAX_DAMPING,
            forgetting_time: FORGETTING_TIME,
            rate_time: RATE_TIME,
        }
    }

    /// An online estimate starting from zero, with the default limits.
    pub const fn online() -> Self {
        let mut p = Self::fixed(0.0, 0.0);
        p.estimate = HandEstimateKind::Online;
        p
    }

    /// Rejects a negative or non-finite value, non-positive limits or times, and an online
    /// starting value above its limit. `field` prefixes the error path.
    pub fn validate(&self, field: &str) -> Result<(), ParamError> {
        non_negative(&format!("{field}.stiffness"), self.stiffness)?;
        non_negative(&format!("{field}.damping"), self.damping)?;
        positive(&format!("{field}.max_stiffness"), self.max_stiffness)?;
        positive(&format!("{field}.max_damping"), self.max_damping)?;
        positive(&format!("{field}.forgetting_time"), self.forgetting_time)?;
        positive(&format!("{field}.rate_time"), self.rate_time)?;
        if self.estimate == HandEstimateKind::Online
            && (self.stiffness > self.max_stiffness || self.damping > self.max_damping)
        {
            return Err(ParamError::Invalid {
                field: field.to_owned(),
                reason: "an online estimate must start within max_stiffness and max_damping".into(),
            });
        }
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

/// Online estimate of the operator's hand from what the device measures (`[model.hand]
/// estimate = "online"`): recursive least squares with forgetting on
/// `F_h ≈ K_h (x₀ − x_m) − B_h ẋ_m − M_h ẍ_m`, projected onto `[0, K_max] × [0, B_max]`, the
/// estimate the copies use moving at most across its whole range per `rate_time`.
///
/// F_h is rarely measured, but it is observable from the device equation
/// `M ẍ_m + B ẋ_m = F_h − α F_e(t − τ2)`: through the model's exact zero-order-hold map
/// ([`crate::model::MassDamperZoh`], with M̂, B̂) the force held over the last step is
/// `u = (ẋ_m[k] − v_from_v·ẋ_m[k−1]) / v_from_u`, and `F_h = u + α F_e(t − τ2)` of that step.
/// The regressors are `(−x_m,i, −ẋ_m,i, e_i, −ẍ_m,i)` for each axis i and the parameters
/// `(K_h, B_h, K_h x₀,0, …, M_h)`: the hand's rest point x₀ and its mass M_h are fitted too
/// and not used — M_h also takes up an error of M̂, which the reconstructed F_h carries as
/// `(M̂ − M) ẍ_m` and would otherwise read as stiffness at the contacts' frequencies (fig6's
/// M̂ = 1.5 M made K̂_h ≈ 35 N/m against a pure force).
///
/// What makes the fit a hand's and not the loop's: an operator's intent is slow, a hand's
/// impedance answers at every frequency. F_h and the regressors are high-passed alike before
/// the fit (5 Hz, fourth order: a signal at 0.25 Hz keeps 10⁻⁵ of itself), so the fit sees
/// only how F_h answers the device's quick motion — the contact transients and the chatter a
/// wrong estimate causes. A pure force operator's F_h has nothing there, and the estimate
/// stays at 0 (fig4–6 within 0.5 % of plain MMSP); with a first-order 2 Hz filter the
/// leftover of the operator's own swing, a single frequency that any (K, B) can fit, gave
/// K̂_h ≈ 20 N/m and 13–78 % more peak force at 1.5 s of round trip. The filters start from
/// the first sample (as if the signals had been constant before), so that the session's start
/// is not a step. The covariance is capped, so that a hand held still (no excitation) cannot
/// wind the fit up: the estimate then holds.
#[derive(Debug, Clone)]
pub struct HandEstimator<const N: usize> {
    zoh: MassDamperZoh,
    /// θ = (K_h, B_h, K_h x₀,0, …, K_h x₀,N−1, M_h); N + 3 ≤ [`MAX_PARAMS`] entries used.
    theta: [f64; MAX_PARAMS],
    /// The RLS covariance.
    p: [[f64; MAX_PARAMS]; MAX_PARAMS],
    /// Forgetting factor per step.
    lambda: f64,
    limits: (f64, f64),
    /// Largest change per step of K̂_h and B̂_h.
    step_limit: (f64, f64),
    /// What the copies use: the projected, rate-limited estimate.
    estimate: HandParams,
    /// (x_m, ẋ_m, α F_e(t − τ2)) of the previous step.
    last: Option<(Vector<N>, Vector<N>, Vector<N>)>,
    /// High-pass filters of (F_h, −x_m, −ẋ_m, −ẍ_m) per axis, [`HIGH_PASS_ORDER`] first-order
    /// sections each: (last input, output) per section.
    filters: [[[(f64, f64); HIGH_PASS_ORDER]; 4]; crate::MAX_DOF],
    /// The sections' coefficient, RC/(RC + dt).
    high_pass: f64,
    /// Whether the filters have seen their first sample.
    primed: bool,
    /// The step (s), for ẍ_m = (ẋ_m[k] − ẋ_m[k−1]) / dt.
    dt: f64,
}

/// K_h, B_h, one rest point per axis, M_h.
const MAX_PARAMS: usize = crate::MAX_DOF + 3;
/// Cutoff of the high-pass on the regression's signals (Hz): it keeps what the hand does
/// against the device's quick motion and drops the operator's intent (measured on fig4–6 and
/// `hand-contact`: 4–8 Hz at fourth order all keep fig4–6 within 1 % of plain MMSP and find
/// every hand of 200–1000 N/m at 50 and 200 ms of round trip).
const HIGH_PASS_HZ: f64 = 5.0;
/// First-order sections in each high-pass: four leave 10⁻⁵ of a 0.25 Hz swing at 5 Hz; one
/// or two let it through enough to be fitted as a hand.
const HIGH_PASS_ORDER: usize = 4;
/// Initial and largest covariance (a weak prior, and the anti-windup cap).
const P_INITIAL: f64 = 1e6;

impl<const N: usize> HandEstimator<N> {
    /// An estimator with the device model (M̂, B̂) at step `dt`, starting from `params`'
    /// stiffness and damping.
    pub fn new(params: &HandParams, model: MassDamperParams, dt: f64) -> Result<Self, ParamError> {
        params.validate("model.hand")?;
        let n = N + 3;
        let mut p = [[0.0; MAX_PARAMS]; MAX_PARAMS];
        for (i, row) in p.iter_mut().enumerate().take(n) {
            row[i] = P_INITIAL;
        }
        let mut theta = [0.0; MAX_PARAMS];
        (theta[0], theta[1]) = (params.stiffness, params.damping);
        Ok(Self {
            zoh: MassDamperZoh::new(model, dt)?,
            theta,
            p,
            lambda: (-dt / params.forgetting_time).exp(),
            limits: (params.max_stiffness, params.max_damping),
            step_limit: (
                params.max_stiffness * dt / params.rate_time,
                params.max_damping * dt / params.rate_time,
            ),
            estimate: *params,
            last: None,
            filters: [[[(0.0, 0.0); HIGH_PASS_ORDER]; 4]; crate::MAX_DOF],
            dt,
            high_pass: {
                let rc = 1.0 / (2.0 * std::f64::consts::PI * HIGH_PASS_HZ);
                rc / (rc + dt)
            },
            primed: false,
        })
    }

    /// The estimate the model copies use now.
    pub fn estimate(&self) -> HandParams {
        self.estimate
    }

    /// One step: the device state (x_m, ẋ_m) at the start of this step and the fed-back force
    /// α F_e(t − τ2) it will render during it. Fits the hand force of the step before, then
    /// moves the estimate toward the fit (projected, rate-limited); returns the estimate.
    pub fn step(&mut self, x_m: &Vector<N>, v_m: &Vector<N>, f_e_recv: &Vector<N>) -> HandParams {
        if let Some((x0, v0, f0)) = self.last.replace((*x_m, *v_m, *f_e_recv)) {
            let finite = x_m.iter().chain(v_m.iter()).chain(f_e_recv.iter()).all(|v| v.is_finite());
            if finite {
                for i in 0..N {
                    let u = (v_m[i] - self.zoh.v_from_v * v0[i]) / self.zoh.v_from_u;
                    let f_h = u + f0[i];
                    let a = self.high_pass;
                    let acc = (v_m[i] - v0[i]) / self.dt;
                    // y, then the regressors of K_h, B_h and M_h.
                    let mut filtered = [f_h, -x0[i], -v0[i], -acc];
                    for (signal, sections) in filtered.iter_mut().zip(&mut self.filters[i]) {
                        if !self.primed {
                            sections[0].0 = *signal;
                        }
                        for (last, out) in sections.iter_mut() {
                            *out = a * (*out + *signal - *last);
                            *last = *signal;
                            *signal = *out;
                        }
                    }
                    let mut phi = [0.0; MAX_PARAMS];
                    (phi[0], phi[1], phi[2 + i]) = (filtered[1], filtered[2], 1.0);
                    phi[N + 2] = filtered[3];
                    self.update(&phi, filtered[0]);
                }
                self.primed = true;
            }
        }
        self.follow();
        self.estimate
    }

    /// One RLS update with regressor `phi` and measurement `y`.
    fn update(&mut self, phi: &[f64; MAX_PARAMS], y: f64) {
        let n = N + 3;
        let mut p_phi = [0.0; MAX_PARAMS];
        for (i, out) in p_phi.iter_mut().enumerate().take(n) {
            *out = (0..n).map(|j| self.p[i][j] * phi[j]).sum();
        }
        let denom = self.lambda + (0..n).map(|i| phi[i] * p_phi[i]).sum::<f64>();
        if !(denom.is_finite() && denom > 0.0) {
            return;
        }
        let err = y - (0..n).map(|i| phi[i] * self.theta[i]).sum::<f64>();
        for (theta, gain) in self.theta.iter_mut().zip(&p_phi).take(n) {
            *theta += gain / denom * err;
        }
        for (row, p_i) in self.p.iter_mut().zip(&p_phi).take(n) {
            for (p_ij, p_j) in row.iter_mut().zip(&p_phi).take(n) {
                *p_ij = (*p_ij - p_i * p_j / denom) / self.lambda;
            }
        }
        // Anti-windup: no direction of the covariance above its initial size.
        let trace: f64 = (0..n).map(|i| self.p[i][i]).sum();
        let cap = P_INITIAL * n as f64;
        if !trace.is_finite() || trace > cap {
            let scale = if trace.is_finite() { cap / trace } else { 0.0 };
            for row in self.p.iter_mut().take(n) {
                for v in row.iter_mut().take(n) {
                    *v *= scale;
                }
            }
            if !trace.is_finite() {
                for (i, row) in self.p.iter_mut().enumerate().take(n) {
                    row[i] = P_INITIAL;
                }
            }
        }
    }

    /// Moves the estimate toward the projected fit, at most `step_limit` per step.
    fn follow(&mut self) {
        let toward = |now: f64, fit: f64, max: f64, step: f64| {
            let target = if fit.is_finite() { fit.clamp(0.0, max) } else { now };
            now + (target - now).clamp(-step, step)
        };
        self.estimate.stiffness =
            toward(self.estimate.stiffness, self.theta[0], self.limits.0, self.step_limit.0);
        self.estimate.damping =
            toward(self.estimate.damping, self.theta[1], self.limits.1, self.step_limit.1);
    }
}
