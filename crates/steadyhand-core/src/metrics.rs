//! Numbers that summarize a trace: stability verdict, forces, penetration, transparency,
//! passivity.
//!
//! # The bounded verdict
//!
//! A run is **bounded** when all of these hold (thresholds in [`BoundednessRule`]):
//! 1. every recorded value is finite;
//! 2. `peak ‖F_e‖ ≤ force_ratio_limit · max(peak ‖F_h‖, force_floor)` — in a stable contact
//!    the VE force balances what the operator pushes with (plus impact transients), whereas
//!    the delayed loop of eq. (1) answers with kicks many times the operator force;
//! 3. `peak ‖x_m‖` and `peak ‖x_e‖` stay below `position_limit` — no runaway.
//!
//! `force_ratio` is reported on its own so that how far a run is from the limit is visible.
//!
//! # Transparency
//!
//! A transparent scheme makes the device feel what the VE does: nothing in free space, the
//! wall's stiffness in contact, and the operator's own force coming back. Four metrics measure
//! how far each scheme is from that (the paper's conclusion compares MMSP and wave variables on
//! exactly these terms):
//!
//! - `free_motion_force_rms`: RMS of the felt force ‖f_e_recv‖ over *free-motion* steps, those
//!   at which the probe has been out of contact for at least the last `ceil(τ2/dt) + 1` steps
//!   (so that what the device feels was produced while the probe was free). Ideally ~0; wave
//!   variables feel `b ẋ` minus the reflected wave here, TDPA its damper.
//! - `felt_stiffness`: least-squares slope through the origin of the felt normal force against
//!   the *device's* penetration into a wall, `Σ d_m F_n / Σ d_m²` over the steps with
//!   d_m > 0, where d_m is the penetration of x_m into the wall it is deepest in and
//!   `F_n = −n·f_e_recv` the felt force along that wall's outward normal n. It is what the
//!   operator perceives: how hard pushing into the wall feels. `felt_stiffness_ratio` divides
//!   it by the walls' K_e (weighted alike, Σ d_m² K_e / Σ d_m²). Even an undelayed loop feels at
//!   most `K_c K_e/(K_c + K_e)` through the coupling (0.25 K_e for the presets).
//! - `contact_discrepancy_rms` / `_max`: ‖x_m − x_e‖ over contact steps (the paper's "position
//!   discrepancy when the contact is made").
//! - `force_error_rms`: ‖F_h(t − τ1) − F_e(t)‖ over contact steps.
//!
//! Contact (and `peak_penetration`) is the probe inside a wall, or, in a world that finds its
//! own contacts (the rigid world of a shared scene), the penetration it measured at each step
//! ([`Trace::contacts`]). `felt_stiffness` needs walls: it is 0 in a rigid world, whose
//! bodies have no K_e of their own.

use serde::{Deserialize, Serialize};

use crate::channel::delay_steps;
use crate::trace::Trace;

/// Thresholds of the bounded verdict (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BoundednessRule {
    /// Largest allowed peak ‖F_e‖ / peak ‖F_h‖.
    pub force_ratio_limit: f64,
    /// Operator force below which the ratio is taken against this floor instead (N).
    pub force_floor: f64,
    /// Largest allowed ‖x_m‖ and ‖x_e‖ (m).
    pub position_limit: f64,
}

impl BoundednessRule {
    /// The verdict from the quantities it is based on: whether everything was finite, the
    /// peak ‖F_e‖ and ‖F_h‖ (N), and the peak position norm of device and probe (m). Live
    /// nodes, which see only part of the loop, use this directly.
    pub fn judge(
        &self,
        all_finite: bool,
        peak_f_e: f64,
        peak_f_h: f64,
        peak_position: f64,
    ) -> bool {
        all_finite
            && peak_f_e / peak_f_h.max(self.force_floor) <= self.force_ratio_limit
            && peak_position <= self.position_limit
    }
}

impl Default for BoundednessRule {
    fn default() -> Self {
        Self { force_ratio_limit: 10.0, force_floor: 0.1, position_limit: 10.0 }
    }
}

/// Metrics of one run. Vector quantities are measured by their Euclidean norm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// The verdict of the module docs.
    pub bounded: bool,
    /// Steps in the trace.
    pub steps: usize,
    /// Largest ‖F_e‖ at the VE (N).
    pub peak_f_e: f64,
    /// Largest ‖F_h‖ (N).
    pub peak_f_h: f64,
    /// peak ‖F_e‖ / max(peak ‖F_h‖, floor): the force-kick measure of the verdict.
    pub force_ratio: f64,
    /// Largest ‖x_m‖ (m).
    pub peak_x_m: f64,
    /// Deepest probe penetration into a wall (m).
    pub peak_penetration: f64,
    /// Share of steps with the probe in contact (penetration > 0).
    pub contact_fraction: f64,
    /// RMS of ‖x_m − x_e‖ over contact steps (m): the master–probe discrepancy in contact.
    pub contact_discrepancy_rms: f64,
    /// Largest ‖x_m − x_e‖ over contact steps (m).
    pub contact_discrepancy_max: f64,
    /// RMS over contact steps of ‖F_h(t − τ1) − F_e(t)‖ (N): how well the VE force tracks
    /// the operator force that produced it (eq. 8 in steady contact: F_e → F_h(t − τ1)).
    pub force_error_rms: f64,
    /// RMS felt force ‖f_e_recv‖ over free-motion steps (N); see the module docs.
    #[serde(default)]
    pub free_motion_force_rms: f64,
    /// Felt stiffness at the walls, Σ d_m F_n / Σ d_m² over steps with the device inside a wall
    /// (N/m); 0 when the device never enters one. See the module docs.
    #[serde(default)]
    pub felt_stiffness: f64,
    /// `felt_stiffness` divided by the walls' stiffness K_e (weighted by d_m²); 0 without
    /// contact.
    #[serde(default)]
    pub felt_stiffness_ratio: f64,
    /// Net energy the channel + compensator put into the loop (J):
    /// `Σ (F_e·ẋ_mr − f_e_recv·ẋ_m)·dt`, energy delivered to the VE minus energy taken from
    /// the device. ≤ 0 for a passive two-port.
    pub energy_injected: f64,
}

fn norm(v: &[f64]) -> f64 {
    squared(v).sqrt()
}

/// ‖v‖².
fn squared(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>()
}

/// A delay's step count ([`delay_steps`]), recomputed only when the delay changes: a
/// constant delay is divided once per trace, not once per step.
struct StepCount {
    dt: f64,
    last: Option<(u64, usize)>,
}

impl StepCount {
    fn new(dt: f64) -> Self {
        Self { dt, last: None }
    }

    fn of(&mut self, delay: f64) -> usize {
        match self.last {
            Some((bits, steps)) if bits == delay.to_bits() => steps,
            _ => {
                let steps = delay_steps(delay, self.dt) as usize;
                self.last = Some((delay.to_bits(), steps));
                steps
            }
        }
    }
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

impl Metrics {
    /// `(name, value, unit)` for every metric, in table order; names are the JSON keys.
    pub fn table(&self) -> Vec<(&'static str, String, &'static str)> {
        vec![
            ("bounded", self.bounded.to_string(), ""),
            ("steps", self.steps.to_string(), ""),
            ("peak_f_e", format!("{:.4}", self.peak_f_e), "N"),
            ("peak_f_h", format!("{:.4}", self.peak_f_h), "N"),
            ("force_ratio", format!("{:.4}", self.force_ratio), ""),
            ("peak_x_m", format!("{:.4}", self.peak_x_m), "m"),
            ("peak_penetration", format!("{:.6}", self.peak_penetration), "m"),
            ("contact_fraction", format!("{:.4}", self.contact_fraction), ""),
            ("contact_discrepancy_rms", format!("{:.4}", self.contact_discrepancy_rms), "m"),
            ("contact_discrepancy_max", format!("{:.4}", self.contact_discrepancy_max), "m"),
            ("force_error_rms", format!("{:.4}", self.force_error_rms), "N"),
            ("free_motion_force_rms", format!("{:.4}", self.free_motion_force_rms), "N"),
            ("felt_stiffness", format!("{:.4}", self.felt_stiffness), "N/m"),
            ("felt_stiffness_ratio", format!("{:.6}", self.felt_stiffness_ratio), ""),
            ("energy_injected", format!("{:.4}", self.energy_injected), "J"),
        ]
    }

    /// Metrics of `trace` with the default [`BoundednessRule`].
    pub fn of(trace: &Trace) -> Self {
        Self::with_rule(trace, &BoundednessRule::default())
    }

    /// Metrics of `trace` judged by `rule`.
    pub fn with_rule(trace: &Trace, rule: &BoundednessRule) -> Self {
        let n = trace.dof.max(1);
        let steps = trace.len();
        let all_finite = [
            &trace.f_h,
            &trace.x_m,
            &trace.v_m,
            &trace.x_h,
            &trace.v_h,
            &trace.x_mr,
            &trace.v_mr,
            &trace.x_e,
            &trace.v_e,
            &trace.f_e,
            &trace.f_e_recv,
        ]
        .iter()
        .all(|c| c.iter().all(|v| v.is_finite()));

        // Peaks of squared norms, the square root taken once at the end (the same values:
        // √ is monotone); each wall's ‖normal‖ and each delay's step count computed once,
        // not per step.
        let (mut peak_f_e, mut peak_f_h, mut peak_x_m, mut peak_x_e) =
            (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let (mut peak_pen, mut contact, mut disc_sq, mut disc_max, mut ferr_sq) =
            (0.0f64, 0usize, 0.0, 0.0f64, 0.0);
        let mut energy = 0.0;
        let mut free = FreeMotion::default();
        let mut felt = FeltStiffness::new(&trace.walls);
        let (mut tau1_steps, mut tau2_steps) = (StepCount::new(trace.dt), StepCount::new(trace.dt));
        for k in 0..steps {
            let s = k * n..(k + 1) * n;
            peak_f_e = peak_f_e.max(squared(&trace.f_e[s.clone()]));
            peak_f_h = peak_f_h.max(squared(&trace.f_h[s.clone()]));
            peak_x_m = peak_x_m.max(squared(&trace.x_m[s.clone()]));
            peak_x_e = peak_x_e.max(squared(&trace.x_e[s.clone()]));
            energy += (dot(&trace.f_e[s.clone()], &trace.v_mr[s.clone()])
                - dot(&trace.f_e_recv[s.clone()], &trace.v_m[s.clone()]))
                * trace.dt;
            let x_e = &trace.x_e[s.clone()];
            let (touching, pen) = trace.contact_given_norms(k, felt.normal_norms.iter().copied());
            peak_pen = peak_pen.max(pen);
            let f_felt = &trace.f_e_recv[s.clone()];
            free.add(k, touching, tau2_steps.of(trace.tau2[k]), norm(f_felt));
            felt.add(&trace.walls, &trace.x_m[s.clone()], f_felt);
            if touching {
                contact += 1;
                let d = distance(&trace.x_m[s.clone()], x_e);
                disc_sq += d * d;
                disc_max = disc_max.max(d);
                let back = tau1_steps.of(trace.tau1[k]);
                let e = match k.checked_sub(back) {
                    Some(j) => distance(&trace.f_h[j * n..(j + 1) * n], &trace.f_e[s.clone()]),
                    None => norm(&trace.f_e[s.clone()]),
                };
                ferr_sq += e * e;
            }
        }
        let (peak_f_e, peak_f_h) = (peak_f_e.sqrt(), peak_f_h.sqrt());
        let (peak_x_m, peak_x_e) = (peak_x_m.sqrt(), peak_x_e.sqrt());
        let rms = |sq: f64| if contact > 0 { (sq / contact as f64).sqrt() } else { 0.0 };
        let force_ratio = peak_f_e / peak_f_h.max(rule.force_floor);
        let bounded = rule.judge(all_finite, peak_f_e, peak_f_h, peak_x_m.max(peak_x_e));
        Metrics {
            bounded,
            steps,
            peak_f_e,
            peak_f_h,
            force_ratio,
            peak_x_m,
            peak_penetration: peak_pen,
            contact_fraction: if steps > 0 { contact as f64 / steps as f64 } else { 0.0 },
            contact_discrepancy_rms: rms(disc_sq),
            contact_discrepancy_max: disc_max,
            force_error_rms: rms(ferr_sq),
            free_motion_force_rms: free.rms(),
            felt_stiffness: felt.stiffness(),
            felt_stiffness_ratio: felt.ratio(),
            energy_injected: energy,
        }
    }
}

/// Accumulates the felt force over free-motion steps.
#[derive(Debug, Default)]
struct FreeMotion {
    last_contact: Option<usize>,
    sum_sq: f64,
    count: usize,
}

impl FreeMotion {
    /// Step `k`: whether the probe is in contact, τ2 in steps, and the felt force ‖f_e_recv‖.
    fn add(&mut self, k: usize, contact: bool, d2: usize, felt: f64) {
        if contact {
            self.last_contact = Some(k);
        }
        if self.last_contact.is_none_or(|c| k - c > d2 + 1) {
            self.sum_sq += felt * felt;
            self.count += 1;
        }
    }

    fn rms(&self) -> f64 {
        if self.count > 0 { (self.sum_sq / self.count as f64).sqrt() } else { 0.0 }
    }
}

/// Accumulates the least-squares fit of felt normal force against device penetration.
#[derive(Debug)]
struct FeltStiffness {
    /// Each wall's ‖normal‖, in the order of the trace's walls.
    normal_norms: Vec<f64>,
    d_f: f64,
    d_d: f64,
    d_d_k: f64,
}

impl FeltStiffness {
    fn new(walls: &[crate::environment::WallParams]) -> Self {
        let normal_norms = walls.iter().map(|w| w.normal_norm()).collect();
        Self { normal_norms, d_f: 0.0, d_d: 0.0, d_d_k: 0.0 }
    }

    /// One step: the walls, the device position x_m and the felt force f_e_recv.
    fn add(&mut self, walls: &[crate::environment::WallParams], x_m: &[f64], felt: &[f64]) {
        let deepest = walls
            .iter()
            .zip(&self.normal_norms)
            .map(|(w, &n)| (w.penetration_given_norm(x_m, n), w, n))
            .filter(|(d, _, _)| *d > 0.0)
            .max_by(|a, b| a.0.total_cmp(&b.0));
        if let Some((d, w, n)) = deepest {
            // The device is pushed with −f_e_recv; its component along the outward normal.
            let f_n = -dot(&w.normal, felt) / n;
            self.d_f += d * f_n;
            self.d_d += d * d;
            self.d_d_k += d * d * w.stiffness;
        }
    }

    fn stiffness(&self) -> f64 {
        if self.d_d > 0.0 { self.d_f / self.d_d } else { 0.0 }
    }

    fn ratio(&self) -> f64 {
        if self.d_d_k > 0.0 { self.d_f / self.d_d_k } else { 0.0 }
    }
}
