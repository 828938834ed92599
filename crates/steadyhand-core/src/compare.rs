//! The same scenario under several compensators, side by side: the comparison the paper's
//! conclusion makes in words (MMSP more transparent than wave variables, with more position
//! discrepancy in contact; the classic Smith predictor dependent on its delay estimate).
//!
//! ```
//! use steadyhand_core::compare::compare;
//! use steadyhand_core::{CompensatorKind, Scenario};
//! let mut s = Scenario::preset("fig4").unwrap();
//! s.duration = 2.0;
//! let c = compare(&s, &CompensatorKind::ALL).unwrap();
//! assert_eq!(c.rows.len(), CompensatorKind::ALL.len());
//! ```

use serde::{Deserialize, Serialize};

use crate::compensator::CompensatorKind;
use crate::error::ParamError;
use crate::metrics::Metrics;
use crate::scenario::Scenario;
use crate::sim::simulate;

/// One compensator's run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ComparisonRow {
    /// The compensator.
    pub compensator: CompensatorKind,
    /// Its metrics.
    pub metrics: Metrics,
}

/// A scenario's metrics under several compensators.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// Scenario name.
    pub scenario: String,
    /// Simulated time (s).
    pub duration: f64,
    /// τ̂, the classic Smith predictor's estimate of τ1 + τ2 (s) in the `smith` row: the
    /// scenario's, or `τ1(0) + τ2(0)` ([`Scenario::compensator_params`]).
    pub delay_estimate: f64,
    /// One row per compensator, in the order asked for.
    pub rows: Vec<ComparisonRow>,
}

/// The columns of [`Comparison::table`]: `(metric name, header, unit)`; names are
/// [`Metrics::table`] keys.
pub const COLUMNS: [(&str, &str, &str); 9] = [
    ("bounded", "bounded", ""),
    ("force_ratio", "F_e/F_h", ""),
    ("free_motion_force_rms", "free F", "N"),
    ("felt_stiffness", "felt K", "N/m"),
    ("felt_stiffness_ratio", "K/K_e", ""),
    ("contact_discrepancy_rms", "x_m-x_e", "m"),
    ("force_error_rms", "F err", "N"),
    ("peak_f_e", "peak F_e", "N"),
    ("energy_injected", "E inj", "J"),
];

impl Comparison {
    /// The row of `kind`, if it was run.
    pub fn row(&self, kind: CompensatorKind) -> Option<&Metrics> {
        self.rows.iter().find(|r| r.compensator == kind).map(|r| &r.metrics)
    }

    /// What `steadyhand compare` prints (and Python's `print(comparison)`): a title line
    /// naming the scenario, the simulated time and τ̂, then [`Comparison::table`].
    pub fn report(&self) -> String {
        format!(
            "scenario {} · {} s · smith delay estimate {} s\n{}",
            self.scenario,
            self.duration,
            self.delay_estimate,
            self.table()
        )
    }

    /// The table as text: a header line, a units line, then one line per compensator with
    /// the values of [`COLUMNS`] formatted as in [`Metrics::table`].
    pub fn table(&self) -> String {
        let width = 12;
        let mut out = format!("{:<12}", "compensator");
        for (_, header, _) in COLUMNS {
            out.push_str(&format!("{header:>width$}"));
        }
        out.push('\n');
        out.push_str(&format!("{:<12}", ""));
        for (_, _, unit) in COLUMNS {
            out.push_str(&format!(
                "{:>width$}",
                if unit.is_empty() { String::new() } else { format!("[{unit}]") }
            ));
        }
        for row in &self.rows {
            out.push('\n');
            out.push_str(&format!("{:<12}", row.compensator.name()));
            let values = row.metrics.table();
            for (name, _, _) in COLUMNS {
                let v =
                    values.iter().find(|(n, _, _)| *n == name).map_or("?", |(_, v, _)| v.as_str());
                out.push_str(&format!("{v:>width$}"));
            }
        }
        out
    }
}

/// Simulates `scenario` once per compensator in `kinds` and collects the metrics.
pub fn compare(scenario: &Scenario, kinds: &[CompensatorKind]) -> Result<Comparison, ParamError> {
    scenario.validate()?;
    if kinds.is_empty() {
        return Err(ParamError::Invalid {
            field: "compensators".into(),
            reason: "name at least one compensator".into(),
        });
    }
    let rows = kinds
        .iter()
        .map(|&k| {
            Ok(ComparisonRow { compensator: k, metrics: Metrics::of(&simulate(scenario, k)?) })
        })
        .collect::<Result<_, ParamError>>()?;
    let delay_estimate =
        scenario.compensator_params().baselines.smith.delay_estimate.unwrap_or(0.0);
    Ok(Comparison {
        scenario: scenario.name.clone(),
        duration: scenario.duration,
        delay_estimate,
        rows,
    })
}
