//! # steadyhand-py
//!
//! The `steadyhand._native` extension module behind the `steadyhand` Python package
//! (`python/steadyhand/`). The Python package holds scenarios as small dataclasses and hands
//! them over as plain data (nested dicts, lists, numbers and numpy arrays); this crate turns
//! that data into a [`steadyhand_core::Scenario`] (validated by the core, so errors carry the
//! core's [`ParamError`] messages naming the field), runs the simulator with the GIL released,
//! and returns numpy arrays. Sweeps run their grid points in parallel with rayon.
//!
//! Errors: every invalid value raises `steadyhand.Error` (a `ValueError` subclass); an
//! unsupported Python type raises `TypeError`. No Rust panic crosses into Python: every entry
//! point runs under [`std::panic::catch_unwind`] and turns a panic into `RuntimeError`.
//!
//! Build with maturin (`pip install .` at the repository root); `cargo test -p steadyhand-py`
//! runs the pure-Rust tests of [`data`].
#![deny(missing_docs)]

mod analysis;
pub mod data;
mod identify;
pub mod live;
mod record;

use std::panic::{AssertUnwindSafe, catch_unwind};

use numpy::ndarray::ArrayViewD;
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyUntypedArray};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use pyo3::{IntoPyObjectExt, create_exception};
use rayon::prelude::*;
use steadyhand_core::trace::COLUMNS;
use steadyhand_core::{CompensatorKind, Metrics, ParamError, Scenario};
use toml::Value;

use crate::data::{MetricColumn, MetricValue, Segment};

create_exception!(
    steadyhand,
    Error,
    PyValueError,
    "An invalid scenario, value or name. The message names the field and the constraint, e.g. \
     `device.mass must be positive and finite (got -0.2)`."
);

/// Largest trace one run may allocate (bytes). The core caps a scenario at 10⁹ steps, which
/// would need far more memory than a machine has; an allocation failure aborts the process, so
/// the bindings refuse such a run with an error instead.
pub const MAX_TRACE_BYTES: u64 = 8 << 30;

fn param_err(e: ParamError) -> PyErr {
    Error::new_err(e.to_string())
}

/// Runs `f`, turning a panic into `RuntimeError` so that it never unwinds into Python.
fn guarded<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => {
            let msg = payload
                .downcast_ref::<&str>()
                .map(|s| (*s).to_owned())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".to_owned());
            Err(PyRuntimeError::new_err(format!(
                "internal error in steadyhand (a bug, please report it): {msg}"
            )))
        }
    }
}

fn trace_bytes(s: &Scenario) -> u64 {
    let columns = 3 + 11 * s.dof as u64;
    (s.steps() as u64).saturating_mul(columns).saturating_mul(8)
}

fn check_trace_size(s: &Scenario) -> PyResult<()> {
    let bytes = trace_bytes(s);
    if bytes > MAX_TRACE_BYTES {
        return Err(param_err(ParamError::Invalid {
            field: "duration".into(),
            reason: format!(
                "the trace of {} steps would need {:.1} GiB (limit {} GiB); shorten the duration \
                 or use a larger dt",
                s.steps(),
                bytes as f64 / f64::from(1u32 << 30),
                MAX_TRACE_BYTES >> 30
            ),
        }));
    }
    Ok(())
}

fn join(path: &str, key: &str) -> String {
    if path.is_empty() { key.to_owned() } else { format!("{path}.{key}") }
}

fn array_value(a: ArrayViewD<'_, f64>) -> Value {
    match a.ndim() {
        0 => Value::Float(a.iter().next().copied().unwrap_or(f64::NAN)),
        1 => Value::Array(a.iter().map(|&x| Value::Float(x)).collect()),
        _ => Value::Array(a.outer_iter().map(array_value).collect()),
    }
}

/// Converts Python data (dicts, lists, tuples, numbers, strings, numpy arrays and scalars)
/// into a TOML value tree; `None` (returned as `Ok(None)`) marks a field left out.
fn to_value(obj: &Bound<'_, PyAny>, path: &str) -> PyResult<Option<Value>> {
    let shown = || if path.is_empty() { "scenario".to_owned() } else { path.to_owned() };
    if obj.is_none() {
        return Ok(None);
    }
    if let Ok(b) = obj.cast::<PyBool>() {
        return Ok(Some(Value::Boolean(b.is_true())));
    }
    if obj.is_instance_of::<PyInt>() {
        let i: i64 = obj
            .extract()
            .map_err(|_| param_err(data_err(shown(), "integer does not fit in 64 bits")))?;
        return Ok(Some(Value::Integer(i)));
    }
    if let Ok(f) = obj.cast::<PyFloat>() {
        return Ok(Some(Value::Float(f.value())));
    }
    if let Ok(s) = obj.cast::<PyString>() {
        return Ok(Some(Value::String(s.to_str()?.to_owned())));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut table = toml::Table::new();
        for (k, v) in d.iter() {
            let key: String = k
                .extract()
                .map_err(|_| PyTypeError::new_err(format!("{}: keys must be strings", shown())))?;
            if let Some(v) = to_value(&v, &join(path, &key))? {
                table.insert(key, v);
            }
        }
        return Ok(Some(Value::Table(table)));
    }
    // Only something that looks like an array reaches numpy's C API (whose first use imports
    // numpy), so plain data converts even where numpy is not installed.
    if obj.hasattr("__array_interface__")? {
        if let Ok(a) = obj.cast::<PyArrayDyn<f64>>() {
            let ro = a.try_readonly()?;
            return Ok(Some(array_value(ro.as_array())));
        }
        if obj.is_instance_of::<PyUntypedArray>() {
            return to_value(&obj.call_method0("tolist")?, path);
        }
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let mut out = Vec::new();
        for (i, item) in obj.try_iter()?.enumerate() {
            let p = format!("{path}[{i}]");
            match to_value(&item?, &p)? {
                Some(v) => out.push(v),
                None => return Err(param_err(data_err(p, "None is not allowed in a list"))),
            }
        }
        return Ok(Some(Value::Array(out)));
    }
    if obj.hasattr("__index__")?
        && let Ok(i) = obj.extract::<i64>()
    {
        return Ok(Some(Value::Integer(i)));
    }
    if let Ok(f) = obj.extract::<f64>() {
        return Ok(Some(Value::Float(f)));
    }
    Err(PyTypeError::new_err(format!(
        "{}: unsupported value of type {}",
        shown(),
        obj.get_type().name()?
    )))
}

fn data_err(field: String, reason: &str) -> ParamError {
    ParamError::Invalid { field, reason: reason.to_owned() }
}

fn to_py<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::String(s) => s.into_bound_py_any(py)?,
        Value::Integer(i) => i.into_bound_py_any(py)?,
        Value::Float(f) => f.into_bound_py_any(py)?,
        Value::Boolean(b) => b.into_bound_py_any(py)?,
        Value::Datetime(d) => d.to_string().into_bound_py_any(py)?,
        Value::Array(a) => {
            let list = PyList::empty(py);
            for item in a {
                list.append(to_py(py, item)?)?;
            }
            list.into_any()
        }
        Value::Table(t) => {
            let dict = PyDict::new(py);
            for (k, item) in t {
                dict.set_item(k, to_py(py, item)?)?;
            }
            dict.into_any()
        }
    })
}

fn scenario_value(obj: &Bound<'_, PyAny>) -> PyResult<Value> {
    guarded(|| to_value(obj, ""))?
        .ok_or_else(|| param_err(data_err("scenario".into(), "must not be None")))
}

fn scenario_from_py(obj: &Bound<'_, PyAny>) -> PyResult<Scenario> {
    let value = scenario_value(obj)?;
    guarded(|| data::scenario_from_value(value).map_err(param_err))
}

fn scenario_to_py<'py>(py: Python<'py>, s: &Scenario) -> PyResult<Bound<'py, PyAny>> {
    let value = guarded(|| data::scenario_to_value(s).map_err(param_err))?;
    to_py(py, &value)
}

fn metric_to_py<'py>(py: Python<'py>, v: MetricValue) -> PyResult<Bound<'py, PyAny>> {
    match v {
        MetricValue::Bool(b) => b.into_bound_py_any(py),
        MetricValue::Int(i) => i.into_bound_py_any(py),
        MetricValue::Float(f) => f.into_bound_py_any(py),
    }
}

/// Names of the built-in scenarios, in the order `steadyhand presets` lists them.
#[pyfunction]
fn preset_names() -> Vec<&'static str> {
    steadyhand_core::presets::NAMES.to_vec()
}

/// Names of the compensators `simulate` accepts (e.g. "none", "mmsp").
#[pyfunction]
fn compensator_names() -> Vec<&'static str> {
    CompensatorKind::ALL.iter().map(|k| k.name()).collect()
}

/// The data (a dict) of the built-in scenario `name`; raises Error for an unknown name.
#[pyfunction]
fn preset<'py>(py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
    let s = guarded(|| Scenario::preset(name).map_err(param_err))?;
    scenario_to_py(py, &s)
}

/// Parses and validates a scenario from TOML text; returns its data (a dict).
#[pyfunction]
fn from_toml<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    let s = guarded(|| Scenario::from_toml_str(text).map_err(param_err))?;
    scenario_to_py(py, &s)
}

/// Validates scenario data and returns it as TOML text (the scenario file format).
#[pyfunction]
fn to_toml(scenario: &Bound<'_, PyAny>) -> PyResult<String> {
    let s = scenario_from_py(scenario)?;
    guarded(|| s.to_toml_string().map_err(param_err))
}

/// Validates scenario data; raises Error naming the first invalid field. Returns what is
/// valid but outside the paper's assumptions, one line each ([`Scenario::warnings`]: a
/// non-causal delay).
#[pyfunction]
fn validate(scenario: &Bound<'_, PyAny>) -> PyResult<Vec<String>> {
    scenario_from_py(scenario).map(|s| s.warnings())
}

/// The largest rate τ̇ of one delay profile's data (a dict of the scenario format), the
/// paper's causality condition being τ̇ < 1 ([`steadyhand_core::DelayProfile::max_rate`]).
/// `dt` is the step of a per-step array that has none of its own. Raises Error for an
/// invalid profile, or a per-step array with neither its own `dt` nor `dt`.
#[pyfunction]
#[pyo3(signature = (profile, dt=None))]
fn delay_rate(profile: &Bound<'_, PyAny>, dt: Option<f64>) -> PyResult<f64> {
    let value = to_value(profile, "delay")?
        .ok_or_else(|| PyTypeError::new_err("delay: a delay profile, not None"))?;
    guarded(|| data::delay_rate(value, dt).map_err(param_err))
}

/// Validates scenario data and returns it in canonical form: defaults filled in, per-step
/// arrays with their `dt`. Raises Error naming the first invalid field.
#[pyfunction]
fn normalize<'py>(py: Python<'py>, scenario: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let s = scenario_from_py(scenario)?;
    scenario_to_py(py, &s)
}

/// The scenario file format as a JSON Schema (draft 2020-12), derived from the Rust types
/// (`steadyhand_core::Scenario` and everything it holds, with their serde attributes): the
/// one definition of the format, which the Python classes are checked against.
#[pyfunction]
fn scenario_schema() -> PyResult<String> {
    let schema = schemars::schema_for!(Scenario);
    serde_json::to_string(&schema).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// Number of steps a run of `duration` seconds at steps of `dt` seconds takes:
/// `round(duration / dt)`.
#[pyfunction]
fn step_count(duration: f64, dt: f64) -> PyResult<usize> {
    data::step_count(duration, dt).ok_or_else(|| {
        param_err(data_err(
            "duration".into(),
            &format!(
                "duration ({duration}) and dt ({dt}) must be positive and finite, with at most \
                 {} steps",
                steadyhand_core::scenario::MAX_STEPS
            ),
        ))
    })
}

/// Steps a sample with delay `delay` (s) spends in a channel stepping at `dt` (s):
/// `ceil(delay / dt)` with a 1e-9-step tolerance (so 1.0 s at 1 ms is exactly 1000).
/// Raises Error for a delay or step outside their plausible ranges (a zero step, NaN).
#[pyfunction]
fn delay_steps(delay: f64, dt: f64) -> PyResult<u64> {
    steadyhand_core::channel::checked_delay_steps(delay, dt).map_err(param_err)
}

/// Simulates scenario data with the compensator called `compensator`, with the GIL released.
///
/// Returns `(columns, metrics, dof, dt, warnings)`: a dict of numpy float64 arrays, one per
/// trace column (shape (steps,) for 1-DOF and for t/tau1/tau2, (steps, dof) otherwise), a dict
/// of the metrics, and the scenario's warnings ([`Scenario::warnings`]). With `record`, the trace is also written to that MCAP file.
#[pyfunction]
#[pyo3(signature = (scenario, compensator, record=None))]
#[allow(clippy::type_complexity)]
fn simulate<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, PyAny>,
    compensator: &str,
    record: Option<std::path::PathBuf>,
) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>, usize, f64, Vec<String>)> {
    guarded(|| simulate_impl(py, scenario, compensator, record.as_deref()))
}

#[allow(clippy::type_complexity)]
fn simulate_impl<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, PyAny>,
    compensator: &str,
    record: Option<&std::path::Path>,
) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>, usize, f64, Vec<String>)> {
    let kind: CompensatorKind = compensator.parse().map_err(param_err)?;
    let scenario = scenario_from_py(scenario)?;
    check_trace_size(&scenario)?;
    let (trace, metrics) = py.detach(|| {
        guarded(|| {
            let trace = steadyhand_core::simulate(&scenario, kind).map_err(param_err)?;
            let metrics = Metrics::of(&trace);
            Ok((trace, metrics))
        })
    })?;
    if let Some(path) = record {
        py.detach(|| record::record_trace(path, &scenario, kind, &trace))?;
    }
    let (columns, metrics) = record::trace_to_py(py, &trace, &metrics)?;
    Ok((columns, metrics, trace.dof, trace.dt, scenario.warnings()))
}

/// Simulates a shared scenario (every user in one world) with one compensator per user (or
/// one for all), with the GIL released.
///
/// With `record`, the run is also written to that MCAP file (each user under `/users/{i}/`,
/// a rigid world's scene on `/scene`). Returns a dict: `users` (a list of `(columns,
/// metrics)` as [`simulate`] returns them),
/// `names`, `bodies` (name → `(positions (steps, 3), rotations (steps, 4))`), `energy` (a dict
/// or None), `target` (a dict or None), `dof`, `dt`.
#[pyfunction]
#[pyo3(signature = (scenario, compensators, record=None))]
fn simulate_shared<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, PyAny>,
    compensators: Vec<String>,
    record: Option<std::path::PathBuf>,
) -> PyResult<Bound<'py, PyDict>> {
    guarded(|| {
        let kinds = compensators
            .iter()
            .map(|c| c.parse::<CompensatorKind>().map_err(param_err))
            .collect::<PyResult<Vec<_>>>()?;
        let scenario = scenario_from_py(scenario)?;
        check_trace_size(&scenario)?;
        let bytes = trace_bytes(&scenario).saturating_mul(scenario.user_count() as u64);
        if bytes > MAX_TRACE_BYTES {
            return Err(param_err(ParamError::Invalid {
                field: "users".into(),
                reason: format!(
                    "{} traces of {} steps are too large",
                    scenario.user_count(),
                    scenario.steps()
                ),
            }));
        }
        let run = py.detach(|| {
            guarded(|| steadyhand_world::simulate(&scenario, &kinds).map_err(param_err))
        })?;
        if let Some(path) = &record {
            // One compensator names the session (the first user's when they differ).
            py.detach(|| record::record_shared(path, &scenario, kinds[0], &run))?;
        }
        let out = PyDict::new(py);
        let users = PyList::empty(py);
        for trace in &run.users {
            let metrics = Metrics::of(trace);
            users.append(record::trace_to_py(py, trace, &metrics)?)?;
        }
        out.set_item("users", users)?;
        out.set_item("names", run.names.clone())?;
        let bodies = PyDict::new(py);
        for body in &run.bodies {
            let steps = body.positions.len();
            let flat = |rows: &[[f64; 3]]| rows.iter().flatten().copied().collect::<Vec<f64>>();
            let positions = PyArray1::from_vec(py, flat(&body.positions)).reshape([steps, 3])?;
            let rotations: Vec<f64> = body.rotations.iter().flatten().copied().collect();
            let rotations = PyArray1::from_vec(py, rotations).reshape([steps, 4])?;
            bodies.set_item(&body.name, (positions, rotations))?;
        }
        out.set_item("bodies", bodies)?;
        match &run.energy {
            Some(e) => {
                let d = PyDict::new(py);
                d.set_item("entered", e.entered.clone())?;
                d.set_item("stored", e.stored)?;
                d.set_item("dissipated", e.dissipated)?;
                d.set_item("generated_max", e.generated_max)?;
                d.set_item("burst_max", e.burst_max)?;
                out.set_item("energy", d)?;
            }
            None => out.set_item("energy", py.None())?,
        }
        match &run.target_distance {
            Some(t) => {
                let d = PyDict::new(py);
                d.set_item("final_distance", t.final_distance)?;
                d.set_item("min_distance", t.min_distance)?;
                d.set_item("tolerance", t.tolerance)?;
                d.set_item("reached", t.reached())?;
                out.set_item("target", d)?;
            }
            None => out.set_item("target", py.None())?,
        }
        out.set_item("dof", scenario.dof)?;
        out.set_item("dt", scenario.dt)?;
        out.set_item("warnings", scenario.warnings())?;
        Ok(out)
    })
}

struct Axis {
    name: String,
    path: Vec<Segment>,
    values: Vec<Value>,
}

/// A parameter sweep prepared for running: a base scenario, a compensator and grid axes
/// (dotted field paths with their values). `run(start, stop)` simulates the points with flat
/// (C-order, last axis fastest) indices in `[start, stop)` in parallel, GIL released, and
/// returns a dict of flat metric arrays.
#[pyclass(frozen, module = "steadyhand._native")]
struct Sweep {
    base: Value,
    kind: CompensatorKind,
    axes: Vec<Axis>,
    shape: Vec<usize>,
    size: usize,
    /// Users of a shared base scenario, 0 for a single-user one.
    users: usize,
}

impl Sweep {
    fn point(&self, index: usize) -> (Value, Vec<usize>) {
        let mut idx = vec![0; self.axes.len()];
        let mut rest = index;
        for a in (0..self.axes.len()).rev() {
            idx[a] = rest % self.shape[a];
            rest /= self.shape[a];
        }
        let mut v = self.base.clone();
        for (axis, &i) in self.axes.iter().zip(&idx) {
            // Paths were checked against the base in `new`, so this cannot fail here.
            let _ = data::set_path(&mut v, &axis.path, axis.values[i].clone());
        }
        (v, idx)
    }

    fn describe(&self, idx: &[usize]) -> String {
        self.axes
            .iter()
            .zip(idx)
            .map(|(a, &i)| format!("{}={}", a.name, data::display_value(&a.values[i])))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The metrics of point `index`: one per user (one for a single-user scenario).
    fn run_point(&self, index: usize) -> PyResult<Vec<Metrics>> {
        let (value, idx) = self.point(index);
        let fail =
            |e: String| Error::new_err(format!("sweep point ({}): {e}", self.describe(&idx)));
        let s = data::scenario_from_value(value).map_err(|e| fail(e.to_string()))?;
        if trace_bytes(&s) > MAX_TRACE_BYTES {
            return Err(fail(format!("a trace of {} steps is too large", s.steps())));
        }
        if s.is_shared() != (self.users > 0) {
            return Err(fail(
                "a sweep cannot turn a single-user scenario into a shared one".into(),
            ));
        }
        if s.is_shared() {
            if s.user_count() != self.users {
                return Err(fail(format!(
                    "{} users, but the base scenario has {} (a sweep cannot change how many)",
                    s.user_count(),
                    self.users
                )));
            }
            let run =
                steadyhand_world::simulate(&s, &[self.kind]).map_err(|e| fail(e.to_string()))?;
            return Ok(run.users.iter().map(Metrics::of).collect());
        }
        let trace = steadyhand_core::simulate(&s, self.kind).map_err(|e| fail(e.to_string()))?;
        Ok(vec![Metrics::of(&trace)])
    }

    fn prepare(
        scenario: &Bound<'_, PyAny>,
        compensator: &str,
        axes: Vec<(String, Vec<Bound<'_, PyAny>>)>,
    ) -> PyResult<Self> {
        let kind: CompensatorKind = compensator.parse().map_err(param_err)?;
        let base = scenario_value(scenario)?;
        let checked = base.clone();
        let checked_base = guarded(|| data::scenario_from_value(checked).map_err(param_err))?;
        let mut parsed = Vec::with_capacity(axes.len());
        for (name, raw) in axes {
            let path = data::parse_path(&name).map_err(param_err)?;
            if raw.is_empty() {
                return Err(param_err(data_err(format!("sweep axis `{name}`"), "has no values")));
            }
            let mut values = Vec::with_capacity(raw.len());
            for (i, item) in raw.iter().enumerate() {
                let v = to_value(item, &format!("{name}[{i}]"))?.ok_or_else(|| {
                    param_err(data_err(format!("sweep axis `{name}`"), "None is not a value"))
                })?;
                let mut probe = base.clone();
                data::set_path(&mut probe, &path, v.clone()).map_err(param_err)?;
                guarded(|| {
                    data::scenario_from_value(probe).map_err(|e| {
                        Error::new_err(format!(
                            "sweep axis `{name}` value {}: {e}",
                            data::display_value(&v)
                        ))
                    })
                })?;
                values.push(v);
            }
            parsed.push(Axis { name, path, values });
        }
        let shape: Vec<usize> = parsed.iter().map(|a| a.values.len()).collect();
        let size = shape
            .iter()
            .try_fold(1usize, |acc, &n| acc.checked_mul(n))
            .ok_or_else(|| param_err(data_err("sweep".into(), "the grid has too many points")))?;
        let users = if checked_base.is_shared() { checked_base.user_count() } else { 0 };
        Ok(Self { base, kind, axes: parsed, shape, size, users })
    }

    fn run_impl<'py>(
        &self,
        py: Python<'py>,
        start: usize,
        stop: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let stop = stop.min(self.size);
        let start = start.min(stop);
        let runs: Vec<Vec<Metrics>> = py.detach(|| {
            guarded(|| (start..stop).into_par_iter().map(|i| self.run_point(i)).collect())
        })?;
        // Point-major, then user: a shared sweep's arrays reshape to grid + (users,).
        let runs: Vec<Metrics> = runs.into_iter().flatten().collect();
        let out = PyDict::new(py);
        for (name, col) in data::metric_columns(&runs) {
            match col {
                MetricColumn::Bool(c) => out.set_item(name, PyArray1::from_vec(py, c))?,
                MetricColumn::Int(c) => out.set_item(name, PyArray1::from_vec(py, c))?,
                MetricColumn::Float(c) => out.set_item(name, PyArray1::from_vec(py, c))?,
            }
        }
        Ok(out)
    }
}

#[pymethods]
impl Sweep {
    /// Prepares a sweep: `axes` is a list of `(path, values)`; each path is dotted
    /// (`delays.tau1.delay`, `environment.walls.0.stiffness` or `environment.walls[0]...`).
    /// The base scenario and every axis value on its own are validated here.
    #[new]
    fn new(
        scenario: &Bound<'_, PyAny>,
        compensator: &str,
        axes: Vec<(String, Vec<Bound<'_, PyAny>>)>,
    ) -> PyResult<Self> {
        guarded(|| Self::prepare(scenario, compensator, axes))
    }

    /// Number of grid points.
    #[getter]
    fn size(&self) -> usize {
        self.size
    }

    /// Users of a shared base scenario (the result arrays gain a last axis of this length),
    /// 0 for a single-user one.
    #[getter]
    fn users(&self) -> usize {
        self.users
    }

    /// Grid shape, one entry per axis.
    #[getter]
    fn shape(&self) -> Vec<usize> {
        self.shape.clone()
    }

    /// The axes' field paths, in the core's style (`environment.walls[0].stiffness`).
    #[getter]
    fn paths(&self) -> Vec<String> {
        self.axes.iter().map(|a| data::display_path(&a.path)).collect()
    }

    /// Simulates points `start..stop` (flat C-order indices) in parallel with the GIL
    /// released; returns a dict of flat numpy arrays, one per metric.
    fn run<'py>(&self, py: Python<'py>, start: usize, stop: usize) -> PyResult<Bound<'py, PyDict>> {
        guarded(|| self.run_impl(py, start, stop))
    }
}

/// The compiled core of the `steadyhand` Python package.
#[pymodule(name = "_native")]
mod native {
    #[pymodule_export]
    use super::analysis::{compare, stability_map};
    #[pymodule_export]
    use super::identify::{identify_device_py, identify_fit, workspace_map};
    #[pymodule_export]
    use super::live::{
        DecodeError, DeviceHalf, DeviceNode, EnvironmentHalf, EnvironmentNode, Packet,
        VirtualEnvironment, decode_packet, encode_packet, enter_realtime, keygen, run_paced,
    };
    #[pymodule_export]
    use super::record::{read_recording, write_csv};
    #[pymodule_export]
    use super::{
        Error, Sweep, compensator_names, delay_rate, delay_steps, from_toml, normalize, preset,
        preset_names, scenario_schema, simulate, simulate_shared, step_count, to_toml, validate,
    };

    use pyo3::prelude::*;

    #[pymodule_init]
    fn init(m: &Bound<'_, PyModule>) -> PyResult<()> {
        m.add("__version__", env!("CARGO_PKG_VERSION"))?;
        m.add("MAX_TRACE_BYTES", super::MAX_TRACE_BYTES)?;
        m.add("COLUMNS", super::COLUMNS.to_vec())?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_becomes_a_runtime_error_not_an_unwind_into_python() {
        Python::initialize();
        Python::attach(|py| {
            let err = guarded::<()>(|| panic!("boom")).unwrap_err();
            assert!(err.is_instance_of::<PyRuntimeError>(py));
            assert!(err.to_string().contains("internal error in steadyhand"));
            assert!(err.to_string().contains("boom"));
            let ok = guarded(|| Ok(3)).unwrap();
            assert_eq!(ok, 3);
        });
    }

    #[test]
    fn python_data_converts_with_nan_and_paths() {
        Python::initialize();
        Python::attach(|py| {
            let data = preset(py, "fig4").unwrap();
            let dict = data.cast::<PyDict>().unwrap();
            let device = dict.get_item("device").unwrap().unwrap();
            device.set_item("mass", f64::NAN).unwrap();
            let err = validate(&data).unwrap_err();
            assert!(err.is_instance_of::<Error>(py));
            assert!(err.is_instance_of::<PyValueError>(py));
            assert_eq!(
                err.value(py).to_string(),
                "device.mass must be positive and finite (got NaN)"
            );
            device.set_item("mass", vec![1.0]).unwrap();
            let err = validate(&data).unwrap_err().value(py).to_string();
            assert!(err.starts_with("device.mass: invalid type"), "{err}");
        });
    }

    #[test]
    fn an_oversized_trace_is_refused() {
        let mut s = Scenario::preset("fig4").unwrap();
        s.duration = 1e6;
        assert!(trace_bytes(&s) > MAX_TRACE_BYTES);
        s.duration = 20.0;
        assert!(trace_bytes(&s) < MAX_TRACE_BYTES);
    }
}
