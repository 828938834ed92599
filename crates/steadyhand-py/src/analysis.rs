//! The comparison of compensators and the linear stability map, for `steadyhand.compare` and
//! `steadyhand.margins` (python/steadyhand/_analysis.py).

use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use steadyhand_core::analysis::{
    DelayApproximation, HandImpedance, LinearLoop, MapAxes, StabilityMap,
};
use steadyhand_core::{CompensatorKind, Scenario};

use crate::{check_trace_size, data, guarded, metric_to_py, param_err, scenario_from_py};

fn kinds(names: Option<Vec<String>>) -> PyResult<Vec<CompensatorKind>> {
    match names {
        None => Ok(CompensatorKind::ALL.to_vec()),
        Some(names) => {
            names.iter().map(|n| n.parse::<CompensatorKind>().map_err(param_err)).collect()
        }
    }
}

fn with_estimate(mut s: Scenario, delay_estimate: Option<f64>) -> Scenario {
    if let Some(e) = delay_estimate {
        s.baselines.smith.delay_estimate = Some(e);
    }
    s
}

/// Simulates scenario data once per compensator (all of them by default), with the GIL
/// released. Returns `(rows, table)`: a list of `(name, metrics dict, judgement dict)` in the
/// order asked for (the judgement against the zero-delay reference: `verdict`, `chatter`,
/// `force_multiple`, `reference_contact_force_rms`), and the report `steadyhand compare`
/// prints (title line, then the table).
#[pyfunction]
#[pyo3(signature = (scenario, compensators=None, delay_estimate=None))]
pub fn compare<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, PyAny>,
    compensators: Option<Vec<String>>,
    delay_estimate: Option<f64>,
) -> PyResult<(Bound<'py, PyList>, String)> {
    guarded(|| {
        let kinds = kinds(compensators)?;
        let s = with_estimate(scenario_from_py(scenario)?, delay_estimate);
        check_trace_size(&s)?;
        let c = py.detach(|| {
            guarded(|| steadyhand_core::compare::compare(&s, &kinds).map_err(param_err))
        })?;
        let rows = PyList::empty(py);
        for row in &c.rows {
            let metrics = PyDict::new(py);
            for (name, v) in data::metric_fields(&row.metrics) {
                metrics.set_item(name, metric_to_py(py, v)?)?;
            }
            let j = &row.judgement;
            let judgement = PyDict::new(py);
            judgement.set_item("verdict", j.verdict.name())?;
            judgement.set_item("chatter", j.chatter)?;
            judgement.set_item("force_multiple", j.force_multiple)?;
            judgement.set_item("reference_contact_force_rms", j.reference_contact_force_rms)?;
            rows.append((row.name.as_str(), metrics, judgement))?;
        }
        Ok((rows, c.report()))
    })
}

/// The stability map of the linearized loop over `rows` × `columns`: with `axes = "model"`,
/// m̂/m × b̂/b; with `axes = "hand"`, MMSP's hand estimate K̂_h/K_h × B̂_h/B_h. `hand = (K_h,
/// B_h)` analyses an impedance hand; `force_input` the paper's pure force input even if the
/// scenario's operator is a hand. Returns a dict: `abscissa` (flat, row-major, 1/s; < 0
/// stable), `axes`, `rows`, `columns`, `round_trip`, `hand` (`None` or `(K_h, B_h)`),
/// `hand_estimate` (likewise), `order`, `approximation` ("pade" or "cascade"), `compensator`.
#[pyfunction]
#[pyo3(signature = (
    scenario, compensator, rows, columns, order=4, cascade=false,
    round_trip=None, hand=None, force_input=false, delay_estimate=None, axes="model"
))]
#[allow(clippy::too_many_arguments)]
pub fn stability_map<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, PyAny>,
    compensator: &str,
    rows: Vec<f64>,
    columns: Vec<f64>,
    order: usize,
    cascade: bool,
    round_trip: Option<f64>,
    hand: Option<(f64, f64)>,
    force_input: bool,
    delay_estimate: Option<f64>,
    axes: &str,
) -> PyResult<Bound<'py, PyDict>> {
    guarded(|| {
        let kind: CompensatorKind = compensator.parse().map_err(param_err)?;
        let axes: MapAxes = axes.parse().map_err(param_err)?;
        let s = with_estimate(scenario_from_py(scenario)?, delay_estimate);
        let mut lp = LinearLoop::from_scenario(&s).map_err(param_err)?;
        if let Some(t) = round_trip {
            lp.round_trip = t;
        }
        if force_input {
            lp.hand = None;
        } else if let Some((stiffness, damping)) = hand {
            lp.hand = Some(HandImpedance { stiffness, damping });
        }
        let approx = if cascade {
            DelayApproximation::Cascade { order }
        } else {
            DelayApproximation::Pade { order }
        };
        let map = py.detach(|| {
            guarded(|| {
                StabilityMap::over(&lp, kind, approx, axes, &rows, &columns).map_err(param_err)
            })
        })?;
        let out = PyDict::new(py);
        out.set_item("abscissa", PyArray1::from_vec(py, map.abscissa.clone()))?;
        out.set_item("axes", axes.name())?;
        out.set_item("rows", PyArray1::from_vec(py, map.rows.clone()))?;
        out.set_item("columns", PyArray1::from_vec(py, map.columns.clone()))?;
        out.set_item("hand_estimate", map.base.hand_estimate.map(|h| (h.stiffness, h.damping)))?;
        out.set_item("round_trip", map.base.round_trip)?;
        out.set_item("hand", map.base.hand.map(|h| (h.stiffness, h.damping)))?;
        out.set_item("order", order)?;
        out.set_item("approximation", if cascade { "cascade" } else { "pade" })?;
        out.set_item("compensator", kind.name())?;
        out.set_item("mass", map.base.device.mass)?;
        out.set_item("friction", map.base.device.friction)?;
        Ok(out)
    })
}
