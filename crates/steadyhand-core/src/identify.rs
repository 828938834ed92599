//! Identification of the device model (M̂, B̂) that MMSP's copies integrate.
//!
//! The paper assumes the device model "is well known and its parameters well identified";
//! this module makes that a measurement. The device is driven by a known force excitation
//! ([`Excitation`], within its limits, nobody holding it), and the fit uses the model's exact
//! zero-order-hold form ([`crate::model::MassDamperZoh`]): with the force u\[k\] held over step
//! k,
//!
//! ```text
//! ẋ_m[k+1] = a ẋ_m[k] + b u[k],   a = e^(−B dt / M),   b = (1 − a) / B   (b = dt / M at B = 0)
//! ```
//!
//! so (a, b) is linear in the data and (M, B) follows exactly: `B = (1 − a) / b`,
//! `M = −B dt / ln a`. A velocity sensor's noise sits in the regressor ẋ_m\[k\] too, which
//! biases plain least squares toward a smaller a (a lighter, more damped device), so the fit is
//! an instrumental-variable one: a first least-squares pass gives a model, the model's own
//! noise-free response to u (which depends on the excitation alone) is the instrument of
//! ẋ_m\[k\], and the second pass is consistent whatever the sensor noise. The 95 % intervals
//! come from the fit's covariance through the exact map to (M, B).

use serde::{Deserialize, Serialize};

use crate::error::{ParamError, positive};

/// The shape of an identification excitation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExcitationKind {
    /// A sum of sines, log-spaced from `f_min` to `f_max`, with Schroeder phases (a low crest
    /// factor: much power within the force limit).
    #[default]
    Multisine,
    /// A linear sweep from `f_min` to `f_max` over the duration.
    Chirp,
}

/// A force excitation along each axis of the device: `amplitude` (N) at most, between `f_min`
/// and `f_max` (Hz), for `duration` (s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Excitation {
    /// `multisine` (default) or `chirp`.
    #[serde(default)]
    pub kind: ExcitationKind,
    /// Largest force per axis (N), > 0.
    pub amplitude: f64,
    /// Lowest frequency (Hz), > 0.
    pub f_min: f64,
    /// Highest frequency (Hz), > `f_min`.
    pub f_max: f64,
    /// How long the device is driven (s), > 0.
    pub duration: f64,
}

/// The longest identification run (s): an hour.
pub const MAX_DURATION: f64 = 3600.0;

/// Sines in a multisine.
const MULTISINE_COMPONENTS: usize = 12;

impl Default for Excitation {
    /// 1 N, 0.5–20 Hz, 5 s: inside a desktop device's force and workspace, and the band where
    /// the mass and the friction of a 0.1–1 kg, 1–10 N·s/m handle both show.
    fn default() -> Self {
        Self {
            kind: ExcitationKind::Multisine,
            amplitude: 1.0,
            f_min: 0.5,
            f_max: 20.0,
            duration: 5.0,
        }
    }
}

impl Excitation {
    /// Rejects non-positive or non-finite values, values outside their plausible range (a
    /// force of [`crate::limits::FORCE`], frequencies of [`crate::limits::FREQUENCY`], at most
    /// [`MAX_DURATION`]) and `f_max ≤ f_min`.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("excitation.amplitude", self.amplitude)?;
        positive("excitation.f_min", self.f_min)?;
        positive("excitation.f_max", self.f_max)?;
        positive("excitation.duration", self.duration)?;
        crate::limits::FORCE.check("excitation.amplitude", self.amplitude)?;
        crate::limits::FREQUENCY.check("excitation.f_min", self.f_min)?;
        crate::limits::FREQUENCY.check("excitation.f_max", self.f_max)?;
        crate::limits::PlausibleRange::above(0.0, MAX_DURATION, "s")
            .check("excitation.duration", self.duration)?;
        if self.f_max <= self.f_min {
            return Err(ParamError::Invalid {
                field: "excitation.f_max".into(),
                reason: format!("must be above f_min = {}", self.f_min),
            });
        }
        Ok(())
    }

    /// The force (N) at time `t` (s), within ±`amplitude`: every sine of the multisine, the
    /// whole sweep of the chirp.
    pub fn force(&self, t: f64) -> f64 {
        self.force_on(t, 0, 1)
    }

    /// The force (N) on axis `axis` of `axes` at time `t` (s), within ±`amplitude`. The axes
    /// are excited independently, so that an anisotropic device is measured along each of them
    /// rather than along their diagonal: a multisine gives axis i every `axes`-th of its sines
    /// (other frequencies on every axis), a chirp starts axis i's sweep `i/axes` of the way in.
    pub fn force_on(&self, t: f64, axis: usize, axes: usize) -> f64 {
        use std::f64::consts::PI;
        let axes = axes.max(1);
        let value = match self.kind {
            ExcitationKind::Chirp => {
                let shift = (axis % axes) as f64 / axes as f64 * self.duration;
                let t = (t + shift) % self.duration;
                let rate = (self.f_max - self.f_min) / self.duration;
                (2.0 * PI * (self.f_min * t + 0.5 * rate * t * t)).sin()
            }
            ExcitationKind::Multisine => {
                let k = MULTISINE_COMPONENTS as f64;
                let ratio = (self.f_max / self.f_min).ln() / (k - 1.0);
                let mine = (0..MULTISINE_COMPONENTS).filter(|n| n % axes == axis % axes);
                let count = mine.clone().count() as f64;
                let sum: f64 = mine
                    .map(|n| {
                        let f = self.f_min * (ratio * n as f64).exp();
                        let phase = -PI * (n * (n + 1)) as f64 / k;
                        (2.0 * PI * f * t + phase).sin()
                    })
                    .sum();
                // Schroeder phases keep the crest factor near √2 · √(K/2): scaled to use the
                // range, clipped where a peak still exceeds it (the fit uses what was applied).
                sum / (0.5 * count).sqrt() / std::f64::consts::SQRT_2
            }
        };
        self.amplitude * value.clamp(-1.0, 1.0)
    }
}

/// The identified model and how well the data determine it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Identification {
    /// M̂ (kg).
    pub mass: f64,
    /// B̂ (N·s/m).
    pub friction: f64,
    /// Half-width of the 95 % interval of M̂ (kg).
    pub mass_interval: f64,
    /// Half-width of the 95 % interval of B̂ (N·s/m).
    pub friction_interval: f64,
    /// RMS of the fit's one-step velocity error (m/s).
    pub residual_rms: f64,
    /// Steps (per axis, summed over axes) the fit used.
    pub samples: usize,
}

impl Identification {
    /// The `[model]` table of a scenario (six significant digits), with the intervals as a
    /// comment.
    pub fn model_toml(&self) -> String {
        format!(
            "# identified from {} samples; 95 % intervals: mass ± {:.2e} kg, friction ± {:.2e} N·s/m\n\
             [model]\nmass = {}\nfriction = {}\n",
            self.samples,
            self.mass_interval,
            self.friction_interval,
            significant(self.mass),
            significant(self.friction.max(0.0)),
        )
    }
}

/// `value` with six significant digits, as a TOML float.
fn significant(value: f64) -> String {
    let magnitude = if value == 0.0 { 0 } else { value.abs().log10().floor() as i32 };
    let decimals = (5 - magnitude).clamp(1, 17) as usize;
    format!("{value:.decimals$}")
}

/// Fits M̂, B̂ to the velocities `v` (m/s) and the forces `u` (N) held over each step, both
/// `steps × dof` row-major (as in [`crate::Trace`]), at step `dt` (s). Every axis obeys the
/// same model; their data are pooled.
pub fn fit(dt: f64, dof: usize, v: &[f64], u: &[f64]) -> Result<Identification, ParamError> {
    positive("dt", dt)?;
    let invalid =
        |reason: &str| ParamError::Invalid { field: "identify".into(), reason: reason.into() };
    if dof == 0 || v.len() != u.len() || !v.len().is_multiple_of(dof) {
        return Err(invalid("velocities and forces must both have steps × dof values"));
    }
    if !v.iter().chain(u).all(|x| x.is_finite()) {
        return Err(invalid("the data hold a non-finite value"));
    }
    let steps = v.len() / dof;
    if steps < 10 {
        return Err(invalid("fewer than 10 steps of data"));
    }
    let axis =
        |data: &[f64], i: usize| data.iter().skip(i).step_by(dof).copied().collect::<Vec<_>>();
    let axes: Vec<(Vec<f64>, Vec<f64>)> = (0..dof).map(|i| (axis(v, i), axis(u, i))).collect();
    // First pass: least squares, its regressor the measured ẋ_m[k].
    let first = solve(&axes, |v, _| v.to_vec())
        .ok_or_else(|| invalid("the excitation did not move the device"))?;
    // Second pass: the first model's noise-free response to u as the instrument of ẋ_m[k].
    let (a0, b0) = (first.theta[0], first.theta[1]);
    let second = solve(&axes, |v, u| {
        let mut z = Vec::with_capacity(v.len());
        let mut state = v[0];
        for &force in u {
            z.push(state);
            state = a0 * state + b0 * force;
        }
        z
    })
    .ok_or_else(|| invalid("the excitation did not move the device"))?;
    let (a, b) = (second.theta[0], second.theta[1]);
    let model = |a: f64, b: f64| -> Option<(f64, f64)> {
        if !(a > 0.0 && a < 1.0 && b > 0.0) {
            return None;
        }
        let friction = (1.0 - a) / b;
        let mass = friction * dt / -a.ln();
        (mass.is_finite() && friction.is_finite()).then_some((mass, friction))
    };
    let (mass, friction) = model(a, b).ok_or_else(|| {
        invalid("the data fit no passive mass-damper (a stronger or longer excitation may)")
    })?;
    // Intervals: the exact map's Jacobian, by central differences, through the covariance.
    let (ha, hb) = (1e-7 * (1.0 - a).max(1e-9), 1e-7 * b);
    let derivative = |da: f64, db: f64| {
        let (Some(p), Some(m)) = (model(a + da, b + db), model(a - da, b - db)) else {
            return (f64::INFINITY, f64::INFINITY);
        };
        ((p.0 - m.0) / (2.0 * (da + db)), (p.1 - m.1) / (2.0 * (da + db)))
    };
    let (dm_da, db_da) = derivative(ha, 0.0);
    let (dm_db, db_db) = derivative(0.0, hb);
    let c = second.covariance;
    let var = |ga: f64, gb: f64| ga * ga * c[0][0] + 2.0 * ga * gb * c[0][1] + gb * gb * c[1][1];
    Ok(Identification {
        mass,
        friction,
        mass_interval: 1.96 * var(dm_da, dm_db).max(0.0).sqrt(),
        friction_interval: 1.96 * var(db_da, db_db).max(0.0).sqrt(),
        residual_rms: second.residual_rms,
        samples: second.samples,
    })
}

/// One (instrumental-variable) least-squares solution of `ẋ[k+1] = a ẋ[k] + b u[k]`.
struct Solution {
    theta: [f64; 2],
    covariance: [[f64; 2]; 2],
    residual_rms: f64,
    samples: usize,
}

/// Solves with instruments `(z[k], u[k])` for the regressors `(ẋ[k], u[k])`, `z` made per
/// axis by `instrument(v, u)` (`z = v` is plain least squares). Covariance
/// `σ² (ZᵀX)⁻¹ ZᵀZ (XᵀZ)⁻¹`. None if the data do not determine (a, b).
fn solve(
    axes: &[(Vec<f64>, Vec<f64>)],
    instrument: impl Fn(&[f64], &[f64]) -> Vec<f64>,
) -> Option<Solution> {
    let (mut zx, mut zz, mut zy) = ([[0.0; 2]; 2], [[0.0; 2]; 2], [0.0; 2]);
    let mut samples = 0;
    let rows = |v: &[f64], u: &[f64], z: &[f64]| {
        (0..v.len() - 1).map(move |k| ([z[k], u[k]], [v[k], u[k]], v[k + 1])).collect::<Vec<_>>()
    };
    let data: Vec<_> = axes.iter().flat_map(|(v, u)| rows(v, u, &instrument(v, u))).collect();
    for (z, x, y) in &data {
        for i in 0..2 {
            zy[i] += z[i] * y;
            for j in 0..2 {
                zx[i][j] += z[i] * x[j];
                zz[i][j] += z[i] * z[j];
            }
        }
        samples += 1;
    }
    let inverse = |m: [[f64; 2]; 2]| {
        let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        let scale = m[0][0].abs().max(m[1][1].abs()).powi(2);
        (det.is_finite() && det.abs() > 1e-12 * scale)
            .then(|| [[m[1][1] / det, -m[0][1] / det], [-m[1][0] / det, m[0][0] / det]])
    };
    let zx_inv = inverse(zx)?;
    let theta =
        [zx_inv[0][0] * zy[0] + zx_inv[0][1] * zy[1], zx_inv[1][0] * zy[0] + zx_inv[1][1] * zy[1]];
    let sse: f64 =
        data.iter().map(|(_, x, y)| (y - theta[0] * x[0] - theta[1] * x[1]).powi(2)).sum();
    let sigma2 = sse / (samples.max(3) - 2) as f64;
    // (ZᵀX)⁻¹ ZᵀZ (ZᵀX)⁻ᵀ
    let mul = |p: [[f64; 2]; 2], q: [[f64; 2]; 2]| {
        let mut r = [[0.0; 2]; 2];
        for i in 0..2 {
            for j in 0..2 {
                r[i][j] = p[i][0] * q[0][j] + p[i][1] * q[1][j];
            }
        }
        r
    };
    let transposed = [[zx_inv[0][0], zx_inv[1][0]], [zx_inv[0][1], zx_inv[1][1]]];
    let mut covariance = mul(mul(zx_inv, zz), transposed);
    for row in &mut covariance {
        for c in row.iter_mut() {
            *c *= sigma2;
        }
    }
    theta.iter().all(|t| t.is_finite()).then_some(Solution {
        theta,
        covariance,
        residual_rms: (sse / samples as f64).sqrt(),
        samples,
    })
}
