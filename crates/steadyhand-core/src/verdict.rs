//! A verdict against the run's zero-delay reference: stable, limit cycle or divergent.
//!
//! [`Metrics::bounded`](crate::Metrics) divides the VE's peak force by the operator's. An
//! impedance hand fools that ratio: its force grows with the instability it feeds (a hand
//! stiffness pulling a runaway device back reports ever larger F_h), so `none` against a stiff
//! hand comes out "bounded" with 900 N peaks. The judge here does not ask the operator; it asks
//! the undelayed loop. The **reference** is the same scenario with τ1 = τ2 = 0 and no
//! compensation (with no delay every scheme should be that loop), run alongside; a run is
//!
//! - **divergent** when anything is not finite, or its peak ‖F_e‖ exceeds
//!   [`VerdictRule::force_multiple`] times the reference's (2.5: a delayed contact that
//!   kicks, or bounces off the wall, where the undelayed one presses), or its peak ‖x_m‖ or
//!   ‖x_e‖ exceeds [`VerdictRule::position_multiple`] times the reference's plus
//!   [`VerdictRule::position_slack`] (20× and 0.1 m: the position drift passivity schemes are
//!   known for is no divergence, a runaway is);
//! - a **limit cycle** when it stays within those bounds but its force oscillates where the
//!   reference's is at rest: its **chatter**, the RMS of ‖F_e‖ high-passed at
//!   [`VerdictRule::chatter_cutoff`] (1 Hz, first order) over the steps of *settled contact* —
//!   the reference in contact with its own high-passed force below
//!   [`VerdictRule::settled_share`] of its force for longer than
//!   [`VerdictRule::settle_time`] — exceeds [`VerdictRule::chatter_share`] of
//!   the reference's RMS force there (and [`VerdictRule::chatter_floor`]);
//! - **stable** otherwise.
//!
//! Settled contact is what a limit cycle needs to be told from the operator's own motion: a
//! hand holding its target inside a wall settles the reference at a constant force, and any
//! oscillation left in the run is the loop's, whereas a periodic force operator (fig4–6) keeps
//! the reference moving and its contacts are judged by the bounds alone. `settled_steps` says
//! how many steps the chatter was measured over; with none, no limit cycle is called.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::compensator::CompensatorKind;
use crate::error::ParamError;
use crate::scenario::Scenario;
use crate::sim::simulate;
use crate::trace::Trace;

/// Stable, limit cycle or divergent (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// Within the reference's bounds and no chatter.
    Stable,
    /// Within the reference's bounds, but the contact force oscillates.
    LimitCycle,
    /// Not finite, or force or position far beyond the reference's.
    Divergent,
}

impl Verdict {
    /// `stable`, `limit-cycle` or `divergent`.
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Stable => "stable",
            Verdict::LimitCycle => "limit-cycle",
            Verdict::Divergent => "divergent",
        }
    }
}

impl fmt::Display for Verdict {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Thresholds of the verdict (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VerdictRule {
    /// Largest peak ‖F_e‖ as a multiple of the reference's...
    pub force_multiple: f64,
    /// ...taken against at least this reference force (N), for a reference that never
    /// touches anything.
    pub force_floor: f64,
    /// Largest peak ‖x_m‖, ‖x_e‖ as a multiple of the reference's...
    pub position_multiple: f64,
    /// ...plus this (m).
    pub position_slack: f64,
    /// Chatter above this share of the reference's RMS contact force is a limit cycle...
    pub chatter_share: f64,
    /// ...and above this floor (N).
    pub chatter_floor: f64,
    /// Cutoff of the chatter's high-pass (Hz).
    pub chatter_cutoff: f64,
    /// The reference is at rest where its high-passed force is below this share of its
    /// force...
    pub settled_share: f64,
    /// ...and settled once it has been in contact and at rest for this long (s).
    pub settle_time: f64,
}

impl Default for VerdictRule {
    fn default() -> Self {
        Self {
            force_multiple: 2.5,
            force_floor: 0.1,
            position_multiple: 20.0,
            position_slack: 0.1,
            chatter_share: 0.05,
            chatter_floor: 0.05,
            chatter_cutoff: 1.0,
            settled_share: 0.01,
            settle_time: 0.5,
        }
    }
}

/// A run judged against its reference.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Judgement {
    /// The verdict.
    pub verdict: Verdict,
    /// The contact force's high-passed oscillation beyond the reference's (N); see the
    /// module docs.
    pub chatter: f64,
    /// Peak ‖F_e‖ divided by the reference's.
    pub force_multiple: f64,
    /// The reference's RMS ‖F_e‖ over the settled contact steps (N): what the chatter is
    /// compared with.
    pub reference_contact_force_rms: f64,
    /// Steps of settled contact (the reference in contact and at rest) the chatter is measured
    /// over; none: nothing to judge chatter by, and no limit cycle is called.
    pub settled_steps: usize,
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Peak ‖F_e‖ and peak ‖x_m‖, ‖x_e‖ of `trace`, and whether every value was finite.
fn peaks(trace: &Trace) -> (f64, f64, bool) {
    let n = trace.dof.max(1);
    let (mut f, mut x, mut finite) = (0.0f64, 0.0f64, true);
    for k in 0..trace.len() {
        let s = k * n..(k + 1) * n;
        let (fe, xm, xe) =
            (norm(&trace.f_e[s.clone()]), norm(&trace.x_m[s.clone()]), norm(&trace.x_e[s]));
        finite &= fe.is_finite() && xm.is_finite() && xe.is_finite();
        f = f.max(fe);
        x = x.max(xm).max(xe);
    }
    (f, x, finite)
}

/// ‖F_e‖ high-passed at `cutoff` Hz (first order, per axis, run over the whole trace), one
/// value per step.
fn high_passed(trace: &Trace, cutoff: f64) -> Vec<f64> {
    let n = trace.dof.max(1);
    let rc = 1.0 / (2.0 * std::f64::consts::PI * cutoff);
    let a = rc / (rc + trace.dt);
    let (mut high, mut last) = (vec![0.0; n], vec![0.0; n]);
    (0..trace.len())
        .map(|k| {
            let f_e = &trace.f_e[k * n..(k + 1) * n];
            for i in 0..n {
                high[i] = if k == 0 { 0.0 } else { a * (high[i] + f_e[i] - last[i]) };
                last[i] = f_e[i];
            }
            norm(&high)
        })
        .collect()
}

impl VerdictRule {
    /// Judges `trace` against `reference`, the same scenario's zero-delay run (same steps and
    /// DOF; see [`crate::Scenario::zero_delay_reference`]).
    pub fn judge(&self, trace: &Trace, reference: &Trace) -> Judgement {
        let (peak_f, peak_x, finite) = peaks(trace);
        let (ref_f, ref_x, _) = peaks(reference);
        let force_multiple = peak_f / ref_f.max(self.force_floor);

        // Settled contact: steps at which the reference is in contact and at rest, its
        // high-passed force below `settled_share` of the force itself (the reference's own
        // transients and a moving operator are not the run's chatter).
        let n = trace.dof.max(1);
        let (run_high, ref_high) =
            (high_passed(trace, self.chatter_cutoff), high_passed(reference, self.chatter_cutoff));
        let hold = (self.settle_time / trace.dt).ceil() as usize;
        let (mut ref_sq, mut chatter_sq, mut settled, mut resting) = (0.0, 0.0, 0usize, 0usize);
        for k in 0..trace.len().min(reference.len()) {
            let f_ref = norm(&reference.f_e[k * n..(k + 1) * n]);
            let at_rest = reference.contact_at(k).0
                && f_ref > 0.0
                && ref_high[k] <= self.settled_share * f_ref;
            resting = if at_rest { resting + 1 } else { 0 };
            if resting > hold {
                ref_sq += f_ref * f_ref;
                chatter_sq += run_high[k] * run_high[k];
                settled += 1;
            }
        }
        let rms = |sq: f64| if settled > 0 { (sq / settled as f64).sqrt() } else { 0.0 };
        let (chatter, reference_contact_force_rms) = (rms(chatter_sq), rms(ref_sq));

        let divergent = !finite
            || !chatter.is_finite()
            || force_multiple > self.force_multiple
            || peak_x > self.position_multiple * ref_x + self.position_slack;
        let limit = (self.chatter_share * reference_contact_force_rms).max(self.chatter_floor);
        let verdict = if divergent {
            Verdict::Divergent
        } else if chatter > limit {
            Verdict::LimitCycle
        } else {
            Verdict::Stable
        };
        Judgement {
            verdict,
            chatter,
            force_multiple,
            reference_contact_force_rms,
            settled_steps: settled,
        }
    }
}

/// Simulates `scenario`'s zero-delay reference ([`Scenario::zero_delay_reference`], no
/// compensation) and judges `trace`, a run of `scenario`, against it with the default rule.
pub fn judge(scenario: &Scenario, trace: &Trace) -> Result<Judgement, ParamError> {
    let reference = simulate(&scenario.zero_delay_reference(), CompensatorKind::None)?;
    Ok(VerdictRule::default().judge(trace, &reference))
}
