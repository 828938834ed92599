//! The compensator halves ([`DeviceHalf`], [`EnvironmentHalf`]) and the scenario's VE
//! ([`VirtualEnvironment`]), stepped from Python: a device or a VE of one's own around the
//! same arithmetic the simulator and the runtime's nodes run.

use pyo3::prelude::*;
use steadyhand_core::compensator::{BoxedDeviceHalf, BoxedEnvironmentHalf};
use steadyhand_core::limits;
use steadyhand_core::{
    BackwardSample, CompensatorKind, CompensatorParams, ForwardSample, Latest, MassDamperParams,
    VirtualEnvironment as RsVirtualEnvironment,
};

use super::{energy, value_err, vector};
use crate::{guarded, param_err, scenario_from_py};

/// The kind, parameters, DOF and step of a bare half: from scenario data when given (its
/// M̂, B̂, α, baseline settings, DOF and dt), else from the explicit model arguments.
#[allow(clippy::too_many_arguments)]
fn half_setup(
    name: &str,
    mass: Option<f64>,
    friction: Option<f64>,
    alpha: f64,
    dof: usize,
    dt: f64,
    scenario: Option<&Bound<'_, PyAny>>,
) -> PyResult<(CompensatorKind, CompensatorParams, usize, f64)> {
    let kind: CompensatorKind = name.parse().map_err(param_err)?;
    if let Some(data) = scenario {
        let s = scenario_from_py(data)?;
        return Ok((kind, s.compensator_params(), s.dof, s.dt));
    }
    let (Some(mass), Some(friction)) = (mass, friction) else {
        return Err(value_err("give the model as mass= and friction=, or a scenario=".into()));
    };
    let model = MassDamperParams::new(mass, friction).map_err(|e| param_err(rename(e)))?;
    let params = CompensatorParams::new(model, alpha);
    params.validate().map_err(param_err)?;
    // What a scenario's values are held to (`steadyhand_core::limits`): these come from a
    // user as a scenario's do, and α ≤ 0 would turn the feedback off or around.
    let checks = [
        (limits::MASS, "model.mass", mass),
        (limits::DAMPING, "model.friction", friction),
        (limits::ALPHA, "alpha", alpha),
        (limits::DT, "dt", dt),
    ];
    for (range, field, value) in checks {
        range.check(field, value).map_err(param_err)?;
    }
    Ok((kind, params, dof, dt))
}

/// The core names the model's fields `params.*`; from Python they are the model's.
fn rename(e: steadyhand_core::ParamError) -> steadyhand_core::ParamError {
    use steadyhand_core::ParamError as P;
    let fix = |f: String| f.replacen("params.", "model.", 1);
    match e {
        P::NotPositive { field, value } => P::NotPositive { field: fix(field), value },
        P::Negative { field, value } => P::Negative { field: fix(field), value },
        other => other,
    }
}

enum DeviceHalfN {
    D1(BoxedDeviceHalf<1>),
    D2(BoxedDeviceHalf<2>),
    D3(BoxedDeviceHalf<3>),
    D4(BoxedDeviceHalf<4>),
    D5(BoxedDeviceHalf<5>),
    D6(BoxedDeviceHalf<6>),
}

fn make_device_half<const N: usize>(
    kind: CompensatorKind,
    params: &CompensatorParams,
    dt: f64,
) -> PyResult<BoxedDeviceHalf<N>> {
    kind.device_half::<N>(params, dt).map_err(param_err)
}

/// The device half of a compensator (MMSP: paper eq. 4), stepped from Python.
#[pyclass(unsendable, module = "steadyhand._native")]
pub struct DeviceHalf {
    half: DeviceHalfN,
    /// The newest force received so far and its energy (held between calls).
    held: Option<(Vec<f64>, f64)>,
}

type DeviceStepOut = (Vec<f64>, Vec<f64>, Vec<f64>, f64);

fn device_step<const N: usize>(
    half: &mut BoxedDeviceHalf<N>,
    x_m: &[f64],
    v_m: &[f64],
    f: Option<&[f64]>,
    e: f64,
) -> PyResult<DeviceStepOut> {
    let x = vector::<N>("x_m", x_m, limits::POSITION)?;
    let v = vector::<N>("v_m", v_m, limits::SPEED)?;
    let received = match f {
        Some(f) => {
            Some(BackwardSample { f: vector::<N>("f_e", f, limits::FORCE)?, energy: energy(e)? })
        }
        None => None,
    };
    let received = match received {
        Some(s) => Latest::of(s),
        None => Latest::none(),
    };
    let cmd = half.step(&x, &v, &received);
    Ok((
        cmd.f_e_recv.as_slice().to_vec(),
        cmd.sample.x.as_slice().to_vec(),
        cmd.sample.v.as_slice().to_vec(),
        cmd.sample.energy,
    ))
}

#[pymethods]
impl DeviceHalf {
    /// The device half of `compensator` for a device model (M̂ = `mass`, B̂ = `friction`),
    /// force gain `alpha`, `dof` degrees of freedom, steps of `dt` seconds — or with everything
    /// (baseline settings included) taken from `scenario` data.
    #[new]
    #[pyo3(signature = (compensator="mmsp", *, mass=None, friction=None, alpha=1.0, dof=1,
                        dt=0.001, scenario=None))]
    fn new(
        compensator: &str,
        mass: Option<f64>,
        friction: Option<f64>,
        alpha: f64,
        dof: usize,
        dt: f64,
        scenario: Option<Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        guarded(|| {
            let (kind, params, dof, dt) =
                half_setup(compensator, mass, friction, alpha, dof, dt, scenario.as_ref())?;
            Ok(Self {
                half: build_dof!(DeviceHalfN, dof, make_device_half(kind, &params, dt)),
                held: None,
            })
        })
    }

    /// One step with the device state (x_m, ẋ_m) and the force that arrived (`f_e`, with its
    /// `energy`), or None when nothing arrived this tick: the half then uses the newest force
    /// received so far (held; zero before the first). Returns `(f_e_recv, x_h, v_h, energy)`: the device is pushed with
    /// `-f_e_recv` (MMSP: α F_e(t − τ2)); send x_h, v_h, energy to the VE.
    #[pyo3(signature = (x_m, v_m, f_e=None, energy=0.0))]
    fn step(
        &mut self,
        x_m: Vec<f64>,
        v_m: Vec<f64>,
        f_e: Option<Vec<f64>>,
        energy: f64,
    ) -> PyResult<DeviceStepOut> {
        let Self { half, held } = self;
        let (f, e) = match (&f_e, &*held) {
            (None, Some((f, e))) => (Some(f.as_slice()), *e),
            _ => (f_e.as_deref(), energy),
        };
        let out = guarded(|| per_dof!(DeviceHalfN, half, h => device_step(h, &x_m, &v_m, f, e)))?;
        if let Some(f) = f_e {
            *held = Some((f, energy));
        }
        Ok(out)
    }
}

enum EnvironmentHalfN {
    D1(BoxedEnvironmentHalf<1>),
    D2(BoxedEnvironmentHalf<2>),
    D3(BoxedEnvironmentHalf<3>),
    D4(BoxedEnvironmentHalf<4>),
    D5(BoxedEnvironmentHalf<5>),
    D6(BoxedEnvironmentHalf<6>),
}

fn make_environment_half<const N: usize>(
    kind: CompensatorKind,
    params: &CompensatorParams,
    dt: f64,
) -> PyResult<BoxedEnvironmentHalf<N>> {
    kind.environment_half::<N>(params, dt).map_err(param_err)
}

fn env_reference<const N: usize>(
    half: &mut BoxedEnvironmentHalf<N>,
    x: Option<&[f64]>,
    v: Option<&[f64]>,
    e: f64,
) -> PyResult<(Vec<f64>, Vec<f64>)> {
    let sample = match (x, v) {
        (Some(x), Some(v)) => Some(ForwardSample {
            x: vector::<N>("x_h", x, limits::POSITION)?,
            v: vector::<N>("v_h", v, limits::SPEED)?,
            energy: energy(e)?,
            hand: None,
        }),
        (None, None) => None,
        _ => return Err(value_err("give both x_h and v_h, or neither".into())),
    };
    let sample = match sample {
        Some(s) => Latest::of(s),
        None => Latest::none(),
    };
    let (x_mr, v_mr) = half.reference(&sample);
    Ok((x_mr.as_slice().to_vec(), v_mr.as_slice().to_vec()))
}

fn env_feedback<const N: usize>(
    half: &mut BoxedEnvironmentHalf<N>,
    f_e: &[f64],
) -> PyResult<(Vec<f64>, f64)> {
    let reply = half.feedback(&vector::<N>("f_e", f_e, limits::FORCE)?);
    Ok((reply.f.as_slice().to_vec(), reply.energy))
}

/// The VE half of a compensator (MMSP: paper eq. 5), stepped from Python: per tick call
/// `reference` once, compute F_e, then `feedback` once.
#[pyclass(unsendable, module = "steadyhand._native")]
pub struct EnvironmentHalf {
    half: EnvironmentHalfN,
    /// The newest device sample received so far (x, v, energy), held between calls.
    held: Option<(Vec<f64>, Vec<f64>, f64)>,
}

#[pymethods]
impl EnvironmentHalf {
    /// The VE half of `compensator` (see DeviceHalf for the arguments).
    #[new]
    #[pyo3(signature = (compensator="mmsp", *, mass=None, friction=None, alpha=1.0, dof=1,
                        dt=0.001, scenario=None))]
    fn new(
        compensator: &str,
        mass: Option<f64>,
        friction: Option<f64>,
        alpha: f64,
        dof: usize,
        dt: f64,
        scenario: Option<Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        guarded(|| {
            let (kind, params, dof, dt) =
                half_setup(compensator, mass, friction, alpha, dof, dt, scenario.as_ref())?;
            Ok(Self {
                half: build_dof!(EnvironmentHalfN, dof, make_environment_half(kind, &params, dt)),
                held: None,
            })
        })
    }

    /// The reference `(x_mr, v_mr)` for the VE from the device sample that arrived (`x_h`,
    /// `v_h`, `energy`), or None when nothing arrived this tick: the half then uses the newest
    /// sample received so far (held; zero before the first). MMSP: x_mr = x_h(t − τ1) − x_s.
    #[pyo3(signature = (x_h=None, v_h=None, energy=0.0))]
    fn reference(
        &mut self,
        x_h: Option<Vec<f64>>,
        v_h: Option<Vec<f64>>,
        energy: f64,
    ) -> PyResult<(Vec<f64>, Vec<f64>)> {
        let Self { half, held } = self;
        let (x, v, e) = match (&x_h, &v_h, &*held) {
            (None, None, Some((x, v, e))) => (Some(x.as_slice()), Some(v.as_slice()), *e),
            _ => (x_h.as_deref(), v_h.as_deref(), energy),
        };
        let out = guarded(|| per_dof!(EnvironmentHalfN, half, h => env_reference(h, x, v, e)))?;
        if let (Some(x), Some(v)) = (x_h, v_h) {
            *held = Some((x, v, energy));
        }
        Ok(out)
    }

    /// Takes the F_e the VE computed; returns `(f, energy)` to send back to the device.
    fn feedback(&mut self, f_e: Vec<f64>) -> PyResult<(Vec<f64>, f64)> {
        guarded(|| per_dof!(EnvironmentHalfN, &mut self.half, h => env_feedback(h, &f_e)))
    }
}

enum VeN {
    D1(RsVirtualEnvironment<1>),
    D2(RsVirtualEnvironment<2>),
    D3(RsVirtualEnvironment<3>),
    D4(RsVirtualEnvironment<4>),
    D5(RsVirtualEnvironment<5>),
    D6(RsVirtualEnvironment<6>),
}

fn make_ve<const N: usize>(s: &steadyhand_core::Scenario) -> PyResult<RsVirtualEnvironment<N>> {
    RsVirtualEnvironment::new(&s.environment, s.dt).map_err(param_err)
}

fn ve_step<const N: usize>(
    ve: &mut RsVirtualEnvironment<N>,
    x: &[f64],
    v: &[f64],
) -> PyResult<Vec<f64>> {
    let (x, v) =
        (vector::<N>("x_mr", x, limits::POSITION)?, vector::<N>("v_mr", v, limits::SPEED)?);
    let f = ve.step(&x, &v);
    Ok(f.as_slice().to_vec())
}

/// The scenario's virtual environment (probe, coupling, walls), stepped from Python.
#[pyclass(unsendable, module = "steadyhand._native")]
pub struct VirtualEnvironment {
    ve: VeN,
}

#[pymethods]
impl VirtualEnvironment {
    /// The VE of scenario data (its environment, DOF and dt).
    #[new]
    fn new(scenario: &Bound<'_, PyAny>) -> PyResult<Self> {
        let s = scenario_from_py(scenario)?;
        guarded(|| Ok(Self { ve: build_dof!(VeN, s.dof, make_ve(&s)) }))
    }

    /// One VE tick toward the reference (x_mr, ẋ_mr); returns the coupling force F_e.
    fn step(&mut self, x_mr: Vec<f64>, v_mr: Vec<f64>) -> PyResult<Vec<f64>> {
        guarded(|| per_dof!(VeN, &mut self.ve, ve => ve_step(ve, &x_mr, &v_mr)))
    }

    /// Probe position x_e.
    #[getter]
    fn x_e(&self) -> Vec<f64> {
        per_dof!(VeN, &self.ve, ve => ve.x_e.as_slice().to_vec())
    }

    /// Probe velocity ẋ_e.
    #[getter]
    fn v_e(&self) -> Vec<f64> {
        per_dof!(VeN, &self.ve, ve => ve.v_e.as_slice().to_vec())
    }

    /// Deepest penetration of the probe into a wall (m).
    #[getter]
    fn penetration(&self) -> f64 {
        per_dof!(VeN, &self.ve, ve => ve.penetration())
    }
}
