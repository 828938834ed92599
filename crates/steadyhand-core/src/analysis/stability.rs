//! Stability verdict and margin of a characteristic polynomial, and the map of the paper's
//! figure 7: where in the (m̂/m, b̂/b) plane the loop is stable.

use serde::{Deserialize, Serialize};

use crate::analysis::linear_loop::LinearLoop;
use crate::analysis::pade::DelayApproximation;
use crate::compensator::CompensatorKind;
use crate::error::{ParamError, positive};
use crate::limits::PlausibleRange;

/// The roots of a characteristic polynomial, summarized.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LoopStability {
    /// Whether every root (after the origin roots were divided out) has a negative real part.
    pub stable: bool,
    /// The spectral abscissa, max Re(root) (1/s): < 0 stable, > 0 unstable.
    pub abscissa: f64,
    /// −abscissa (1/s): how fast the slowest mode decays; negative when unstable.
    pub margin: f64,
    /// Exact roots at s = 0 that were divided out (see the linear-loop docs).
    pub origin_roots: usize,
    /// Degree of the polynomial that was solved.
    pub degree: usize,
}

impl LoopStability {
    /// Verdict and margin of `kind` on `lp` under the delay approximation `approx`.
    pub fn of(
        lp: &LinearLoop,
        kind: CompensatorKind,
        approx: DelayApproximation,
    ) -> Result<Self, ParamError> {
        let chi = lp.characteristic_polynomial(kind, approx)?;
        let origin_roots = chi.origin_roots();
        let p = chi.without_origin_roots();
        let roots = p.roots()?;
        let abscissa = roots.iter().map(|r| r.re).fold(f64::NEG_INFINITY, f64::max);
        // A constant has no roots: nothing can grow.
        let abscissa = if abscissa.is_finite() { abscissa } else { f64::NEG_INFINITY };
        Ok(Self {
            stable: abscissa < 0.0,
            abscissa,
            margin: -abscissa,
            origin_roots,
            degree: p.degree(),
        })
    }
}

/// What a [`StabilityMap`] varies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MapAxes {
    /// The device model: rows m̂/m, columns b̂/b (paper figure 7).
    Model,
    /// MMSP's hand estimate against the loop's hand: rows K̂_h/K_h, columns B̂_h/B_h
    /// (operator-aware MMSP, [`crate::hand`]); the device model stays the base loop's.
    Hand,
}

impl MapAxes {
    /// `model` or `hand`, as the CLI and Python name them.
    pub fn name(self) -> &'static str {
        match self {
            MapAxes::Model => "model",
            MapAxes::Hand => "hand",
        }
    }

    /// The rows' and columns' names: `("m̂/m", "b̂/b")` or `("K̂_h/K_h", "B̂_h/B_h")`.
    pub fn labels(self) -> (&'static str, &'static str) {
        match self {
            MapAxes::Model => ("m̂/m", "b̂/b"),
            MapAxes::Hand => ("K̂_h/K_h", "B̂_h/B_h"),
        }
    }

    /// The loop at grid point (`row`, `column`).
    fn at(self, base: &LinearLoop, row: f64, column: f64) -> LinearLoop {
        match self {
            MapAxes::Model => base.with_model_ratios(row, column),
            MapAxes::Hand => base.with_hand_ratios(row, column),
        }
    }
}

impl std::str::FromStr for MapAxes {
    type Err = ParamError;

    fn from_str(s: &str) -> Result<Self, ParamError> {
        [MapAxes::Model, MapAxes::Hand].into_iter().find(|a| a.name() == s).ok_or_else(|| {
            ParamError::Invalid {
                field: "axes".into(),
                reason: format!("unknown axes `{s}` (model or hand)"),
            }
        })
    }
}

/// The stability verdict over a grid of model errors, paper figure 7 ([`MapAxes::Model`]),
/// or of hand-estimate errors ([`MapAxes::Hand`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StabilityMap {
    /// The scheme analysed (none, smith or mmsp).
    pub compensator: CompensatorKind,
    /// The delay approximation used.
    pub approximation: DelayApproximation,
    /// The loop at the matched model (its `model`, or its hand estimate, is replaced at every
    /// grid point).
    pub base: LinearLoop,
    /// What the rows and columns vary.
    pub axes: MapAxes,
    /// The ratio of each row: m̂/m, or K̂_h/K_h.
    pub rows: Vec<f64>,
    /// The ratio of each column: b̂/b, or B̂_h/B_h.
    pub columns: Vec<f64>,
    /// Spectral abscissa (1/s) per point, row-major: `abscissa[i * columns.len() + j]` for
    /// `rows[i]`, `columns[j]`.
    pub abscissa: Vec<f64>,
}

/// Largest number of grid points a map computes (each is an eigenvalue problem).
pub const MAX_MAP_POINTS: usize = 250_000;

/// A map's ratios of estimate over true value (m̂/m, b̂/b, K̂_h/K_h, B̂_h/B_h): a thousandth
/// to a thousand times. Beyond, the loop's polynomial overflows rather than says anything
/// (`margins --mass-ratios` and the Python `margins` take this range).
pub const MODEL_RATIO: PlausibleRange = PlausibleRange::closed(1e-3, 1e3, "");

impl StabilityMap {
    /// Computes the map of `kind` for `base` over model errors: rows m̂/m (`mass_ratios`),
    /// columns b̂/b (`friction_ratios`), each positive and finite.
    pub fn compute(
        base: &LinearLoop,
        kind: CompensatorKind,
        approximation: DelayApproximation,
        mass_ratios: &[f64],
        friction_ratios: &[f64],
    ) -> Result<Self, ParamError> {
        Self::over(base, kind, approximation, MapAxes::Model, mass_ratios, friction_ratios)
    }

    /// Computes the map of `kind` for `base` over `axes` (rows and columns each positive and
    /// finite). A hand map needs a loop with a hand ([`LinearLoop::hand`]) and MMSP, the only
    /// scheme with a hand estimate.
    pub fn over(
        base: &LinearLoop,
        kind: CompensatorKind,
        approximation: DelayApproximation,
        axes: MapAxes,
        rows: &[f64],
        columns: &[f64],
    ) -> Result<Self, ParamError> {
        base.validate()?;
        if axes == MapAxes::Hand && (base.hand.is_none() || kind != CompensatorKind::Mmsp) {
            return Err(ParamError::Invalid {
                field: "axes".into(),
                reason: "a map over the hand estimate needs an impedance hand and mmsp (the only \
                         scheme that estimates the hand)"
                    .into(),
            });
        }
        let (row_name, column_name) = match axes {
            MapAxes::Model => ("mass_ratios", "friction_ratios"),
            MapAxes::Hand => ("stiffness_ratios", "damping_ratios"),
        };
        for (i, r) in rows.iter().enumerate() {
            positive(&format!("{row_name}[{i}]"), *r)?;
        }
        for (j, r) in columns.iter().enumerate() {
            positive(&format!("{column_name}[{j}]"), *r)?;
        }
        MODEL_RATIO.check_all(row_name, rows)?;
        MODEL_RATIO.check_all(column_name, columns)?;
        let points = rows.len().saturating_mul(columns.len());
        if points == 0 || points > MAX_MAP_POINTS {
            return Err(ParamError::Invalid {
                field: "grid".into(),
                reason: format!("needs 1..={MAX_MAP_POINTS} points (got {points})"),
            });
        }
        let mut abscissa = Vec::with_capacity(points);
        for &row in rows {
            for &column in columns {
                let lp = axes.at(base, row, column);
                abscissa.push(LoopStability::of(&lp, kind, approximation)?.abscissa);
            }
        }
        Ok(Self {
            compensator: kind,
            approximation,
            base: *base,
            axes,
            rows: rows.to_vec(),
            columns: columns.to_vec(),
            abscissa,
        })
    }

    /// The abscissa at row `i`, column `j`.
    pub fn abscissa_at(&self, i: usize, j: usize) -> f64 {
        self.abscissa[i * self.columns.len() + j]
    }

    /// Whether the loop is stable at row `i`, column `j`.
    pub fn stable_at(&self, i: usize, j: usize) -> bool {
        self.abscissa_at(i, j) < 0.0
    }

    /// Share of grid points that are stable.
    pub fn stable_fraction(&self) -> f64 {
        self.abscissa.iter().filter(|a| **a < 0.0).count() as f64 / self.abscissa.len() as f64
    }
}

/// `n` ratios spaced evenly in log between `lo` and `hi` (both > 0), `n ≥ 1`
/// (`n = 1` gives `lo`).
pub fn log_space(lo: f64, hi: f64, n: usize) -> Result<Vec<f64>, ParamError> {
    positive("range.low", lo)?;
    positive("range.high", hi)?;
    if n == 0 {
        return Err(ParamError::Invalid {
            field: "range.count".into(),
            reason: "must be ≥ 1".into(),
        });
    }
    if n == 1 {
        return Ok(vec![lo]);
    }
    let (a, b) = (lo.ln(), hi.ln());
    Ok((0..n).map(|i| (a + (b - a) * i as f64 / (n - 1) as f64).exp()).collect())
}
