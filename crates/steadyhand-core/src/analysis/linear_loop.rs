//! The linearized loop and its closed-loop characteristic polynomials (paper eq. 1, 2, 7).
//!
//! # Transfer functions
//!
//! All in the Laplace variable s, 1-DOF along the wall normal (the device is isotropic):
//!
//! - device, force → position: `M(s) = 1/D(s)`, `D = M s² + B s`;
//! - its model in the compensator: `M̂(s) = 1/D̂(s)`, `D̂ = M̂ s² + B̂ s`;
//! - coupling `C(s) = K_c + B_c s`; the probe against a wall that is always in contact,
//!   `P(s) = m_e s² + (b_e + B_e) s + K_e`; the VE seen from the reference,
//!   `E(s) = F_e/x_mr = C P/(P + C) = N_E/D_E` (the probe moves as `x_e = C/(P + C)·x_mr`);
//! - delays `e^{−sτ} ≈ N_τ/D_τ` ([`DelayApproximation`]); only the round trip `T = τ1 + τ2`
//!   enters a characteristic equation.
//!
//! (The paper writes eq. 1's denominator as `1 + e^{−s(τ1+τ2)} E(s)(M(s) + C(s))`; with E the
//! VE *behind* the coupling, as here, the same loop reads `1 + α e^{−sT} M E`.)
//!
//! # No compensation (eq. 1)
//!
//! `x_m = M (F_h − α e^{−sτ2} F_e)`, `x_mr = e^{−sτ1} x_m`, `F_e = E x_mr` give
//! `F_e/F_h = M E e^{−sτ1} / (1 + α e^{−sT} M E)`. Multiplying `1 + α e^{−sT} M E` by
//! `D D_E D_T`:
//!
//! ```text
//! χ_none = D·D_E·D_T + α·N_E·N_T
//! ```
//!
//! # MMSP with model error (from eq. 7)
//!
//! Device half (eq. 4): `x_h = x_m + x_c`, `x_c = M̂ α e^{−sτ2} F_e`. VE half (eq. 5):
//! `x_mr = e^{−sτ1} x_h − x_s`, `x_s = M̂ α F_e`. With `x_m = M (F_h − α e^{−sτ2} F_e)`:
//!
//! ```text
//! x_mr = M e^{−sτ1} F_h + α (M̂ − M) e^{−sT} F_e − α M̂ F_e
//! F_e/F_h = M E e^{−sτ1} / (1 + α E M̂ + α E (M − M̂) e^{−sT})
//! ```
//!
//! the transfer-function form of eq. (7): the model error `M − M̂` multiplies the delayed
//! force. With M̂ = M the delay leaves the denominator — eq. (2)/(8). Multiplying by
//! `D D̂ D_E D_T` (note `M − M̂ = (D̂ − D)/(D D̂)`):
//!
//! ```text
//! χ_mmsp = D·D̂·D_E·D_T + α·N_E·D·D_T + α·N_E·(D̂ − D)·N_T
//! ```
//!
//! # Classic Smith predictor with delay estimate T̂ (figure 1)
//!
//! `x_mr = e^{−sτ1} x_m + α M̂ (e^{−sT̂} − 1) F_e` gives the denominator
//! `1 + α E M̂ (1 − e^{−sT̂}) + α E M e^{−sT}`; multiplied by `D D̂ D_E D_T D_T̂`:
//!
//! ```text
//! χ_smith = D·D̂·D_E·D_T·D_T̂ + α·N_E·D·(D_T̂ − N_T̂)·D_T + α·N_E·D̂·N_T·D_T̂
//! ```
//!
//! which is `D_T·χ_mmsp` (same roots plus the stable Padé poles) when T̂ = T.
//!
//! # The impedance hand (beyond the paper)
//!
//! The paper's F_h is an input. A hand that pulls toward x_d through `H(s) = K_h + B_h s`,
//! `F_h = H (x_d − x_m)`, puts its impedance in the device loop:
//! `x_m = (H x_d − α e^{−sτ2} F_e)/D_h` with `D_h = M s² + (B + B_h) s + K_h`. Every formula
//! above holds with D replaced by D_h — but the compensator's model D̂ knows nothing of the
//! hand, so even a perfect device model leaves `D̂ − D_h = −(B_h s + K_h)` in front of the
//! delayed term: the cancellation of eq. (8) is gone, and stability depends on the delay again.
//!
//! Operator-aware MMSP ([`crate::hand`]) puts an estimate of the hand into both model copies,
//! `D̂_h = M̂ s² + (B̂ + B̂_h) s + K̂_h`, in χ_mmsp in place of D̂: with a matched device model
//! and estimate, `D̂_h − D_h = 0` and the delay leaves the denominator again.
//!
//! # Roots at the origin
//!
//! Multiplying through by D and D̂ can put a factor s into χ that is no pole of the loop: with
//! a force input, D and D̂ both vanish at s = 0 and χ_mmsp has a factor s (the free integrator
//! of a force-driven mass, which cancels against the numerator of F_e/F_h); χ_smith always
//! has one, because M̂ enters it only as `M̂ (1 − e^{−sT̂})`, which is finite at s = 0.
//! [`LinearLoop::characteristic_polynomial`] returns χ as written above;
//! [`crate::analysis::LoopStability`] divides such exact factors out before it judges the roots
//! and says how many there were.

use serde::{Deserialize, Serialize};

use crate::analysis::pade::DelayApproximation;
use crate::analysis::poly::Poly;
use crate::compensator::CompensatorKind;
use crate::error::{ParamError, finite, non_negative, positive};
use crate::hand::HandEstimateKind;
use crate::model::MassDamperParams;
use crate::operator::OperatorConfig;
use crate::scenario::Scenario;

/// The VE linearized in contact: coupling, probe and one wall that never lets go.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinearEnvironment {
    /// K_c (N/m).
    pub coupling_stiffness: f64,
    /// B_c (N·s/m).
    pub coupling_damping: f64,
    /// m_e (kg), > 0.
    pub probe_mass: f64,
    /// b_e (N·s/m).
    pub probe_damping: f64,
    /// K_e (N/m); 0 for free space.
    pub wall_stiffness: f64,
    /// B_e (N·s/m).
    pub wall_damping: f64,
}

/// An operator's hand as a spring-damper `H(s) = K_h + B_h s` (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandImpedance {
    /// K_h (N/m).
    pub stiffness: f64,
    /// B_h (N·s/m).
    pub damping: f64,
}

/// Everything the linear analysis needs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinearLoop {
    /// The real device: M, B.
    pub device: MassDamperParams,
    /// The compensator's model: M̂, B̂.
    pub model: MassDamperParams,
    /// α.
    pub alpha: f64,
    /// The operator's hand; `None` for the paper's pure force input.
    pub hand: Option<HandImpedance>,
    /// MMSP's estimate of the hand, K̂_h and B̂_h in both model copies (operator-aware MMSP);
    /// `None`: plain MMSP.
    #[serde(default)]
    pub hand_estimate: Option<HandImpedance>,
    /// The VE in contact.
    pub environment: LinearEnvironment,
    /// T = τ1 + τ2 (s).
    pub round_trip: f64,
    /// T̂, the classic Smith predictor's estimate of T (s).
    pub delay_estimate: f64,
}

fn poly(c: &[f64]) -> Poly {
    Poly::new(c.to_vec())
}

impl LinearLoop {
    /// The loop of a scenario, linearized in contact with its first wall, with the delays at
    /// t = 0 and, when the operator is an impedance hand, that hand (and MMSP's estimate of
    /// it from `[model.hand]`; an online estimate is taken where it converges, at the hand). The round trip is
    /// `τ1(0) + max(τ2(0), dt)`: a sampled loop holds at least one step of computational
    /// delay (see [`crate::sim`]).
    ///
    /// A scenario without a wall is an error, not a free-space loop: the margins are a
    /// contact's, and a map of free space (stable almost everywhere) would read as a verdict
    /// on a contact that the scenario never makes. (A free-space [`LinearLoop`] can still be
    /// built field by field, with a wall stiffness of 0.)
    pub fn from_scenario(s: &Scenario) -> Result<Self, ParamError> {
        s.validate()?;
        let env = &s.environment;
        let Some(wall) = env.walls.first() else {
            return Err(ParamError::Invalid {
                field: "environment.walls".into(),
                reason: "none: there is no contact to analyse (the margins are those of the \
                         loop in contact with the first wall)"
                    .into(),
            });
        };
        let (wall_stiffness, wall_damping) = (wall.stiffness, wall.damping);
        let hand = match &s.operator {
            OperatorConfig::Force { .. } => None,
            OperatorConfig::Impedance { stiffness, damping, .. } => {
                Some(HandImpedance { stiffness: *stiffness, damping: *damping })
            }
        };
        let params = s.compensator_params();
        let l = LinearLoop {
            device: s.device,
            model: s.model.mass_damper(),
            alpha: s.alpha,
            hand,
            // An online estimate is analysed where it converges: at the hand itself.
            hand_estimate: s.model.hand.map(|h| match (h.estimate, hand) {
                (HandEstimateKind::Online, Some(true_hand)) => true_hand,
                _ => HandImpedance { stiffness: h.stiffness, damping: h.damping },
            }),
            environment: LinearEnvironment {
                coupling_stiffness: env.coupling.stiffness,
                coupling_damping: env.coupling.damping,
                probe_mass: env.probe.mass,
                probe_damping: env.probe.damping,
                wall_stiffness,
                wall_damping,
            },
            round_trip: s.delays.tau1.at(0.0) + s.delays.tau2.at(0.0).max(s.dt),
            delay_estimate: params.baselines.smith.delay_estimate.unwrap_or(0.0),
        };
        l.validate()?;
        Ok(l)
    }

    /// Checks every value.
    pub fn validate(&self) -> Result<(), ParamError> {
        self.device.validate("device")?;
        self.model.validate("model")?;
        finite("alpha", self.alpha)?;
        if let Some(h) = self.hand {
            non_negative("hand.stiffness", h.stiffness)?;
            non_negative("hand.damping", h.damping)?;
        }
        if let Some(h) = self.hand_estimate {
            non_negative("hand_estimate.stiffness", h.stiffness)?;
            non_negative("hand_estimate.damping", h.damping)?;
        }
        let e = &self.environment;
        non_negative("environment.coupling_stiffness", e.coupling_stiffness)?;
        non_negative("environment.coupling_damping", e.coupling_damping)?;
        positive("environment.probe_mass", e.probe_mass)?;
        non_negative("environment.probe_damping", e.probe_damping)?;
        non_negative("environment.wall_stiffness", e.wall_stiffness)?;
        non_negative("environment.wall_damping", e.wall_damping)?;
        non_negative("round_trip", self.round_trip)?;
        non_negative("delay_estimate", self.delay_estimate)?;
        Ok(())
    }

    /// D (or D_h with the hand): the device loop's denominator.
    fn device_den(&self) -> Poly {
        let (kh, bh) = self.hand.map_or((0.0, 0.0), |h| (h.stiffness, h.damping));
        poly(&[kh, self.device.friction + bh, self.device.mass])
    }

    /// D̂ of the classic Smith predictor's model.
    fn model_den(&self) -> Poly {
        poly(&[0.0, self.model.friction, self.model.mass])
    }

    /// D̂_h = M̂ s² + (B̂ + B̂_h) s + K̂_h, MMSP's model copies with the hand estimate (D̂
    /// without one).
    fn mmsp_model_den(&self) -> Poly {
        let (kh, bh) = self.hand_estimate.map_or((0.0, 0.0), |h| (h.stiffness, h.damping));
        poly(&[kh, self.model.friction + bh, self.model.mass])
    }

    /// (N_E, D_E) of E(s) = C P/(P + C).
    fn environment_tf(&self) -> (Poly, Poly) {
        let e = &self.environment;
        let c = poly(&[e.coupling_stiffness, e.coupling_damping]);
        let p = poly(&[e.wall_stiffness, e.probe_damping + e.wall_damping, e.probe_mass]);
        (c.mul(&p), p.add(&c))
    }

    /// The closed-loop characteristic polynomial of `kind` (none, smith or mmsp; see the
    /// module docs for the formulas), as computed: exact roots at the origin are still in it
    /// ([`LoopStability`](crate::analysis::LoopStability) divides them out). Wave
    /// variables and TDPA are not linear time-invariant loops of this kind and are refused.
    pub fn characteristic_polynomial(
        &self,
        kind: CompensatorKind,
        approx: DelayApproximation,
    ) -> Result<Poly, ParamError> {
        self.validate()?;
        let alpha = self.alpha;
        let d = self.device_den();
        let (ne, de) = self.environment_tf();
        let (nt, dt) = approx.of_delay(self.round_trip)?;
        let chi = match kind {
            CompensatorKind::None => d.mul(&de).mul(&dt).add(&ne.mul(&nt).scale(alpha)),
            CompensatorKind::Mmsp => {
                let dh = self.mmsp_model_den();
                d.mul(&dh)
                    .mul(&de)
                    .mul(&dt)
                    .add(&ne.mul(&d).mul(&dt).scale(alpha))
                    .add(&ne.mul(&dh.sub(&d)).mul(&nt).scale(alpha))
            }
            CompensatorKind::Smith => {
                let dh = self.model_den();
                let (ne_hat, de_hat) = approx.of_delay(self.delay_estimate)?;
                d.mul(&dh)
                    .mul(&de)
                    .mul(&dt)
                    .mul(&de_hat)
                    .add(&ne.mul(&d).mul(&de_hat.sub(&ne_hat)).mul(&dt).scale(alpha))
                    .add(&ne.mul(&dh).mul(&nt).mul(&de_hat).scale(alpha))
            }
            CompensatorKind::Wave | CompensatorKind::Tdpa => {
                return Err(ParamError::Invalid {
                    field: "compensator".into(),
                    reason: format!(
                        "the linear analysis covers none, smith and mmsp (got `{}`)",
                        kind.name()
                    ),
                });
            }
        };
        if chi.is_zero() || !chi.is_finite() {
            return Err(ParamError::Invalid {
                field: "characteristic polynomial".into(),
                reason: "is zero or not finite for these parameters".into(),
            });
        }
        Ok(chi)
    }

    /// The same loop with MMSP's hand estimate at `K̂_h = stiffness_ratio·K_h`,
    /// `B̂_h = damping_ratio·B_h` of the scenario's hand (none without a hand).
    pub fn with_hand_ratios(&self, stiffness_ratio: f64, damping_ratio: f64) -> Self {
        let mut l = *self;
        l.hand_estimate = self.hand.map(|h| HandImpedance {
            stiffness: stiffness_ratio * h.stiffness,
            damping: damping_ratio * h.damping,
        });
        l
    }

    /// The same loop with the model scaled to `m̂ = mass_ratio·M`, `b̂ = friction_ratio·B`.
    pub fn with_model_ratios(&self, mass_ratio: f64, friction_ratio: f64) -> Self {
        let mut l = *self;
        l.model = MassDamperParams {
            mass: mass_ratio * self.device.mass,
            friction: friction_ratio * self.device.friction,
        };
        l
    }
}
