//! MCAP recordings from Python: `simulate(..., record=path)` writes the trace with
//! `steadyhand_record::write_trace`; `read_mcap(path)` reads one back into the
//! same arrays `simulate` returns; `read_recording(path)` reads any recording (a live node's
//! too) as numpy arrays per topic.

use std::path::{Path, PathBuf};

use numpy::ndarray::Array2;
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::PyOSError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList};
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
    if !trace.hand.is_empty() {
        // Not a CSV column: the online hand estimate (K̂_h, B̂_h) per step, (steps, 2).
        let flat: Vec<f64> = trace.hand.iter().flat_map(|h| [h.stiffness, h.damping]).collect();
        columns.set_item("hand_estimate", PyArray1::from_vec(py, flat).reshape([steps, 2])?)?;
    }
    let out = PyDict::new(py);
    for (name, v) in data::metric_fields(metrics) {
        out.set_item(name, metric_to_py(py, v)?)?;
    }
    Ok((columns, out))
}

/// Log times (ns) as an int64 numpy array (numpy has no fast path for u64 → datetime maths;
/// a log time past 2⁶³ ns, year 2262, saturates).
fn log_times<'py>(py: Python<'py>, ns: &[u64]) -> Bound<'py, PyArray1<i64>> {
    PyArray1::from_iter(py, ns.iter().map(|&t| i64::try_from(t).unwrap_or(i64::MAX)))
}

/// The columns of one JSON topic's table as numpy arrays. A field its topic declares as a
/// vector ([`steadyhand_record::schema::FieldKind::Vector`]), flattened by the reader into
/// `name_0, name_1, …`, comes back as one `(rows, dof)` array `name`; every other column as
/// a 1-D float64 array (NaN where a message lacked the field).
fn table_to_py<'py>(
    py: Python<'py>,
    topic: &str,
    table: &steadyhand_record::Table,
) -> PyResult<Bound<'py, PyDict>> {
    use steadyhand_record::schema::{FieldKind, TOPICS};
    let rows = table.len();
    let vectors: Vec<&str> = TOPICS
        .iter()
        .filter(|t| topic.ends_with(t.name))
        .flat_map(|t| t.fields.iter())
        .filter(|f| f.kind == FieldKind::Vector)
        .map(|f| f.name)
        .collect();
    let columns = PyDict::new(py);
    let mut grouped = Vec::new();
    for name in vectors {
        let parts: Vec<&[f64]> =
            (0..).map_while(|i| table.column(&format!("{name}_{i}"))).collect();
        if parts.is_empty() {
            continue;
        }
        let array = Array2::from_shape_fn((rows, parts.len()), |(r, i)| parts[i][r]);
        columns.set_item(name, PyArray2::from_owned_array(py, array))?;
        grouped.extend((0..parts.len()).map(|i| format!("{name}_{i}")));
    }
    for name in table.names() {
        if !grouped.contains(name)
            && let Some(col) = table.column(name)
        {
            columns.set_item(name, PyArray1::from_slice(py, col))?;
        }
    }
    Ok(columns)
}

/// Reads any recording, a simulation's or a live node's. Returns a dict: `complete` (the
/// file was finished), `stopped_at` (why reading stopped early, or None), `session` (the
/// session metadata, a dict of strings), `dropped` (records the recorder dropped, or None),
/// `tables` (JSON topic → `(log_time, columns)`: int64 ns per row and a dict of arrays, see
/// [`table_to_py`]), `frames` (packet topic → `(log_time, list of bytes)`) and `trace`: for
/// a single user's simulation (session role `sim`), `(columns, metrics, dof, dt, compensator)`
/// as `simulate` returns them (metrics recomputed from the recorded trace), else None.
#[pyfunction]
pub fn read_recording<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    guarded(|| {
        let (rec, trace) = py
            .detach(|| {
                let rec = Recording::read(&path)?;
                // A single user's simulation (a shared one keeps a trace per user, under
                // /users/{i}/, read as topics).
                let simulated = rec.session().and_then(|s| s.get("role")).map(String::as_str)
                    == Some("sim")
                    && rec.channel(steadyhand_record::schema::DEVICE).is_some();
                let trace = if simulated { Some(rec.trace()?) } else { None };
                Ok::<_, RecordError>((rec, trace))
            })
            .map_err(record_err)?;
        let out = PyDict::new(py);
        match trace {
            Some(trace) => {
                let compensator =
                    rec.session().and_then(|s| s.get("compensator")).cloned().unwrap_or_default();
                let (columns, metrics) = trace_to_py(py, &trace, &Metrics::of(&trace))?;
                out.set_item("trace", (columns, metrics, trace.dof, trace.dt, compensator))?;
            }
            None => out.set_item("trace", py.None())?,
        }
        out.set_item("complete", rec.complete)?;
        out.set_item("stopped_at", rec.stopped_at.clone())?;
        let session = PyDict::new(py);
        for (k, v) in rec.session().into_iter().flatten() {
            session.set_item(k, v)?;
        }
        out.set_item("session", session)?;
        out.set_item("dropped", rec.dropped())?;
        let tables = PyDict::new(py);
        for (topic, table) in &rec.tables {
            tables.set_item(
                topic,
                (log_times(py, &table.log_time), table_to_py(py, topic, table)?),
            )?;
        }
        out.set_item("tables", tables)?;
        let frames = PyDict::new(py);
        for (topic, f) in &rec.frames {
            let list = PyList::empty(py);
            for (_, bytes) in f.iter() {
                list.append(PyBytes::new(py, bytes))?;
            }
            frames.set_item(topic, (log_times(py, &f.log_time), list))?;
        }
        out.set_item("frames", frames)?;
        Ok(out)
    })
}

/// Writes a trace's columns (a dict of float64 arrays as `simulate` returns them) to `path`
/// as the CSV `steadyhand sim --csv` writes ([`Trace::write_csv`]): the same header, the same
/// numbers. Raises Error for a missing or mis-sized column and OSError if the file cannot be
/// written.
#[pyfunction]
pub fn write_csv(path: PathBuf, columns: &Bound<'_, PyDict>, dof: usize, dt: f64) -> PyResult<()> {
    guarded(|| {
        let mut values = std::collections::HashMap::new();
        for name in COLUMNS {
            let Some(item) = columns.get_item(name)? else { continue };
            let array = item.cast::<numpy::PyArrayDyn<f64>>().map_err(|_| {
                pyo3::exceptions::PyTypeError::new_err(format!(
                    "column {name} must be a float64 numpy array"
                ))
            })?;
            let flat: Vec<f64> = array.readonly().as_array().iter().copied().collect();
            values.insert(name, flat);
        }
        let trace = Trace::from_columns(dof, dt, Vec::new(), |name| values.remove(name))
            .map_err(|e| Error::new_err(e.to_string()))?;
        let io = |e: std::io::Error| PyOSError::new_err(format!("{}: {e}", path.display()));
        let file = std::fs::File::create(&path).map_err(io)?;
        trace.write_csv(std::io::BufWriter::new(file)).map_err(io)
    })
}
