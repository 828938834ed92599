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
use crate::hand::HandParams;
use crate::metrics::Metrics;
use crate::operator::OperatorConfig;
use crate::scenario::Scenario;
use crate::sim::simulate;
use crate::verdict::{Judgement, VerdictRule};

/// One compensator's run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ComparisonRow {
    /// The compensator.
    pub compensator: CompensatorKind,
    /// The row's name: the compensator's, or `mmsp-aware` for MMSP with the matched hand
    /// estimate ([`compare`]).
    pub name: String,
    /// Its metrics.
    pub metrics: Metrics,
    /// Its verdict against the scenario's zero-delay reference ([`crate::verdict`]).
    pub judgement: Judgement,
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
    /// its verdict and chatter ([`crate::verdict`]) and the values of [`COLUMNS`] formatted
    /// as in [`Metrics::table`].
    pub fn table(&self) -> String {
        let width = 12;
        let mut out = format!("{:<12}{:>width$}{:>width$}", "compensator", "verdict", "chatter");
        for (_, header, _) in COLUMNS {
            out.push_str(&format!("{header:>width$}"));
        }
        out.push('\n');
        out.push_str(&format!("{:<12}{:>width$}{:>width$}", "", "", "[N]"));
        for (_, _, unit) in COLUMNS {
            out.push_str(&format!(
                "{:>width$}",
                if unit.is_empty() { String::new() } else { format!("[{unit}]") }
            ));
        }
        for row in &self.rows {
            out.push('\n');
            out.push_str(&format!(
                "{:<12}{:>width$}{:>width$.4}",
                row.name,
                row.judgement.verdict.name(),
                row.judgement.chatter
            ));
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

/// Simulates `scenario` once per compensator in `kinds` and collects the metrics and the
/// verdicts against the zero-delay reference. When the operator is an impedance hand that the
/// scenario's model does not estimate and `kinds` has MMSP, a last row `mmsp-aware` runs
/// operator-aware MMSP with the matched estimate (K̂_h = K_h, B̂_h = B_h, [`crate::hand`]).
pub fn compare(scenario: &Scenario, kinds: &[CompensatorKind]) -> Result<Comparison, ParamError> {
    scenario.validate()?;
    if kinds.is_empty() {
        return Err(ParamError::Invalid {
            field: "compensators".into(),
            reason: "name at least one compensator".into(),
        });
    }
    let reference = simulate(&scenario.zero_delay_reference(), CompensatorKind::None)?;
    let rule = VerdictRule::default();
    let row = |s: &Scenario, k: CompensatorKind, name: &str| -> Result<ComparisonRow, ParamError> {
        let trace = simulate(s, k)?;
        Ok(ComparisonRow {
            compensator: k,
            name: name.to_owned(),
            metrics: Metrics::of(&trace),
            judgement: rule.judge(&trace, &reference),
        })
    };
    let mut rows =
        kinds.iter().map(|&k| row(scenario, k, k.name())).collect::<Result<Vec<_>, _>>()?;
    if let (OperatorConfig::Impedance { stiffness, damping, .. }, None) =
        (&scenario.operator, scenario.model.hand)
        && kinds.contains(&CompensatorKind::Mmsp)
    {
        let mut aware = scenario.clone();
        aware.model.hand = Some(HandParams::fixed(*stiffness, *damping));
        rows.push(row(&aware, CompensatorKind::Mmsp, "mmsp-aware")?);
    }
    let delay_estimate =
        scenario.compensator_params().baselines.smith.delay_estimate.unwrap_or(0.0);
    Ok(Comparison {
        scenario: scenario.name.clone(),
        duration: scenario.duration,
        delay_estimate,
        rows,
    })
}
