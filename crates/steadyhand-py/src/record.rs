//! MCAP recordings from Python: `simulate(..., record=path)` writes the trace with
//! `steadyhand_record::write_trace`; `read_mcap(path)` reads one back into the
//! same arrays `simulate` returns.

use std::path::{Path, PathBuf};

use numpy::{PyArray1, PyArrayMethods};
use pyo3::exceptions::PyOSError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use steadyhand_core::trace::COLUMNS;
use steadyhand_core::{CompensatorKind, Metrics, Scenario, Trace};
use steadyhand_record::SessionInfo;
use steadyhand_record::{Compression, RecordError, Recording, write_trace};

use crate::{Error, data, guarded, metric_to_py};

fn record_err(e: RecordError) -> PyErr {
    match e {
        RecordError::Io { .. } => PyOSError::new_err(e.to_string()),
        other => Error::new_err(other.to_string()),
    }
}

/// Writes `trace` (of `scenario` simulated with `kind`) to `path`.
pub(crate) fn record_trace(
    path: &Path,
    scenario: &Scenario,
    kind: CompensatorKind,
    trace: &Trace,
) -> PyResult<()> {
    let session = SessionInfo::simulation(scenario, kind).map_err(record_err)?;
    write_trace(path, trace, &session, Compression::default()).map_err(record_err)?;
    Ok(())
}

/// Writes a shared run to `path` (see `steadyhand_record::shared`).
pub(crate) fn record_shared(
    path: &Path,
    scenario: &Scenario,
    kind: CompensatorKind,
    run: &steadyhand_world::SharedRun,
) -> PyResult<()> {
    let session = SessionInfo::simulation(scenario, kind).map_err(record_err)?;
    let bodies: Vec<_> = run
        .bodies
        .iter()
        .map(|b| steadyhand_record::BodyPath { positions: &b.positions, rotations: &b.rotations })
        .collect();
    steadyhand_record::write_shared_trace(
        path,
        scenario,
        &run.users,
        &bodies,
        &session,
        Compression::default(),
    )
    .map_err(record_err)?;
    Ok(())
}

/// The trace columns as numpy arrays (shape (steps,) for 1-DOF and t/tau1/tau2, (steps, dof)
/// otherwise) and the metrics, as `simulate` returns them.
pub(crate) fn trace_to_py<'py>(
    py: Python<'py>,
    trace: &Trace,
    metrics: &Metrics,
) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
    let (steps, dof) = (trace.len(), trace.dof);
    let columns = PyDict::new(py);
    for name in COLUMNS {
        let col = trace.column(name).unwrap_or_default();
        let arr = PyArray1::from_slice(py, col);
        if dof > 1 && col.len() == steps * dof {
            columns.set_item(name, arr.reshape([steps, dof])?)?;
        } else {
            columns.set_item(name, arr)?;
        }
    }
    let out = PyDict::new(py);
    for (name, v) in data::metric_fields(metrics) {
        out.set_item(name, metric_to_py(py, v)?)?;
    }
    Ok((columns, out))
}

/// Reads a simulation recording. Returns `(columns, metrics, dof, dt, scenario_toml,
/// compensator)`; metrics are recomputed from the recorded trace.
#[pyfunction]
#[allow(clippy::type_complexity)]
pub fn read_mcap<'py>(
    py: Python<'py>,
    path: PathBuf,
) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>, usize, f64, String, String)> {
    guarded(|| {
        let (trace, metrics, toml, compensator) = py
            .detach(|| {
                let rec = Recording::read(&path)?;
                let trace = rec.trace()?;
                let metrics = Metrics::of(&trace);
                let session = rec.session().cloned().unwrap_or_default();
                let toml = session.get("scenario").cloned().unwrap_or_default();
                let compensator = session.get("compensator").cloned().unwrap_or_default();
                Ok::<_, RecordError>((trace, metrics, toml, compensator))
            })
            .map_err(record_err)?;
        let (columns, metrics) = trace_to_py(py, &trace, &metrics)?;
        Ok((columns, metrics, trace.dof, trace.dt, toml, compensator))
    })
}
