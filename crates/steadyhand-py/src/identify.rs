//! `identify` and the arm's workspace map from Python: drive a scenario's simulated device
//! with a force excitation, fit recorded data (docs/ARCHITECTURE.md, "Identification"), or
//! map a scenario on the 2-link arm over its workspace.

use pyo3::prelude::*;
use pyo3::types::PyDict;
use steadyhand_core::identify::{Excitation, ExcitationKind, Identification, fit};
use steadyhand_runtime::{DeviceSpec, identify_simulated};

use crate::{Error, guarded, param_err, scenario_from_py};

fn to_py<'py>(py: Python<'py>, id: &Identification) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    out.set_item("mass", id.mass)?;
    out.set_item("friction", id.friction)?;
    out.set_item("mass_interval", id.mass_interval)?;
    out.set_item("friction_interval", id.friction_interval)?;
    out.set_item("residual_rms", id.residual_rms)?;
    out.set_item("samples", id.samples)?;
    out.set_item("toml", id.model_toml())?;
    Ok(out)
}

/// Drives the device of `scenario` (nobody holding it) with the excitation and fits M̂, B̂;
/// returns a dict (mass, friction, their 95 % half-intervals, residual_rms, samples, toml).
#[pyfunction(name = "identify_device")]
#[pyo3(signature = (scenario, kind, amplitude, f_min, f_max, duration, max_force,
                    position_noise, velocity_noise, seed))]
#[allow(clippy::too_many_arguments)]
pub fn identify_device_py<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, PyAny>,
    kind: &str,
    amplitude: f64,
    f_min: f64,
    f_max: f64,
    duration: f64,
    max_force: f64,
    position_noise: f64,
    velocity_noise: f64,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    guarded(|| {
        let scenario = scenario_from_py(scenario)?;
        let kind = match kind {
            "multisine" => ExcitationKind::Multisine,
            "chirp" => ExcitationKind::Chirp,
            other => {
                return Err(Error::new_err(format!(
                    "unknown excitation `{other}` (expected multisine or chirp)"
                )));
            }
        };
        for (field, value) in
            [("position_noise", position_noise), ("velocity_noise", velocity_noise)]
        {
            if !(value.is_finite() && value >= 0.0) {
                return Err(Error::new_err(format!("{field} must be finite and ≥ 0, got {value}")));
            }
        }
        let excitation = Excitation { kind, amplitude, f_min, f_max, duration };
        let noise = (position_noise, velocity_noise);
        let spec = DeviceSpec::new(max_force);
        let id = py
            .detach(|| identify_simulated(&scenario, &excitation, spec, noise, seed))
            .map_err(|e| Error::new_err(e.to_string()))?;
        to_py(py, &id)
    })
}

/// Fits M̂, B̂ to velocities `v` and the forces `u` held over each step (both `steps × dof`,
/// flat row-major) at step `dt`; the same dict as [`identify_device_py`].
#[pyfunction]
pub fn identify_fit<'py>(
    py: Python<'py>,
    dt: f64,
    dof: usize,
    v: Vec<f64>,
    u: Vec<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    guarded(|| to_py(py, &fit(dt, dof, &v, &u).map_err(param_err)?))
}

/// Runs a scenario with an `[arm]` from every (reach, angle) pose of the grid (m, rad) with
/// `compensator` and judges each run ([`steadyhand_core::workspace`]), with the GIL released;
/// returns the map as JSON text.
#[pyfunction]
pub fn workspace_map(
    py: Python<'_>,
    scenario: &Bound<'_, PyAny>,
    compensator: &str,
    reaches: Vec<f64>,
    angles: Vec<f64>,
) -> PyResult<String> {
    guarded(|| {
        let scenario = scenario_from_py(scenario)?;
        let kind: steadyhand_core::CompensatorKind = compensator.parse().map_err(param_err)?;
        let map = py
            .detach(|| {
                steadyhand_core::workspace::workspace_map(&scenario, kind, &reaches, &angles)
            })
            .map_err(param_err)?;
        serde_json::to_string(&map).map_err(|e| Error::new_err(e.to_string()))
    })
}
