//! Live use from Python: the wire format, the compensator halves and the VE as building
//! blocks for a VE (or device) prototyped in Python, and the runtime nodes over real links.
//!
//! Vectors cross the boundary as lists of `dof` floats. The core types are generic over the
//! number of degrees of freedom; each class here holds one monomorphized value per DOF
//! (1 to [`MAX_DOF`]) behind a small enum, chosen when it is built.

use std::time::Duration;

use pyo3::create_exception;
use pyo3::exceptions::PyOSError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use steadyhand_core::analysis::HandImpedance;
use steadyhand_core::compensator::{BoxedDeviceHalf, BoxedEnvironmentHalf};
use steadyhand_core::limits::{self, PlausibleRange};
use steadyhand_core::{
    BackwardSample, CompensatorKind, CompensatorParams, DelayProfile, ForwardSample, Latest,
    MAX_DOF, MassDamperParams, Vector, VirtualEnvironment as RsVirtualEnvironment,
};
use steadyhand_record::SessionInfo;
use steadyhand_runtime::{
    DeviceNode as RsDeviceNode, DeviceNodeConfig, DeviceSpec, EnvironmentNode as RsEnvironmentNode,
    EnvironmentNodeConfig, HostError, HostReport, LinkSpec, LocalHost, Node, NodeError,
    NodeRecorder, SimulatedDevice, Transport, WatchdogConfig,
};
use steadyhand_transport::keys::KeyOptions;
use steadyhand_transport::{
    ANY_USER, Body, DecodeError as RsDecodeError, DeviceState, EmulatorConfig, EnvironmentForce,
    LinkStats, Loss, Packet as RsPacket, Refusal, ShmRole, decode, encode_to_vec,
};

use crate::{Error, guarded, param_err, scenario_from_py};

create_exception!(
    steadyhand,
    DecodeError,
    Error,
    "A datagram that is not a valid steadyhand packet; the message names the cause (truncated, \
     bad magic, unknown version or kind, bad length, bad checksum, non-finite value, DOF \
     mismatch)."
);

fn value_err(msg: String) -> PyErr {
    Error::new_err(msg)
}

/// A Python vector `v` as `N` finite components, each in `range` (the plausible range of its
/// kind, `steadyhand_core::limits`: a 1e300 m position is a unit slip, not a state).
fn vector<const N: usize>(field: &str, v: &[f64], range: PlausibleRange) -> PyResult<Vector<N>> {
    if v.len() != N {
        return Err(value_err(format!("{field} has {} components, expected {N}", v.len())));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(value_err(format!("{field}[{i}] must be finite (got {})", v[i])));
    }
    range.check_all(field, v).map_err(param_err)?;
    Ok(Vector::<N>::from_column_slice(v))
}

/// A sample's energy value: any finite number.
fn energy(value: f64) -> PyResult<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(value_err(format!("energy must be finite (got {value})")))
    }
}

fn padded(field: &str, v: Option<Vec<f64>>, dof: usize) -> PyResult<[f64; MAX_DOF]> {
    let mut out = [0.0; MAX_DOF];
    if let Some(v) = v {
        if v.len() != dof {
            return Err(value_err(format!("{field} has {} components, expected {dof}", v.len())));
        }
        out[..dof].copy_from_slice(&v);
    }
    Ok(out)
}

fn check_dof(dof: usize) -> PyResult<()> {
    if (1..=MAX_DOF).contains(&dof) {
        Ok(())
    } else {
        Err(value_err(format!("dof must be 1..={MAX_DOF} (got {dof})")))
    }
}

/// Calls `$body` with `N` bound to the DOF of the enum value `$v` and its payload as `$x`.
macro_rules! per_dof {
    ($enum:ident, $v:expr, $x:ident => $body:expr) => {
        match $v {
            $enum::D1($x) => $body,
            $enum::D2($x) => $body,
            $enum::D3($x) => $body,
            $enum::D4($x) => $body,
            $enum::D5($x) => $body,
            $enum::D6($x) => $body,
        }
    };
}

/// Builds the enum variant for a runtime `dof` with `$make::<N>()`.
macro_rules! build_dof {
    ($enum:ident, $dof:expr, $make:ident ( $($arg:expr),* )) => {
        match $dof {
            1 => $enum::D1($make::<1>($($arg),*)?),
            2 => $enum::D2($make::<2>($($arg),*)?),
            3 => $enum::D3($make::<3>($($arg),*)?),
            4 => $enum::D4($make::<4>($($arg),*)?),
            5 => $enum::D5($make::<5>($($arg),*)?),
            6 => $enum::D6($make::<6>($($arg),*)?),
            n => return Err(value_err(format!("dof must be 1..={MAX_DOF} (got {n})"))),
        }
    };
}

// ---------------------------------------------------------------------------------------------
// Packets

/// A decoded steadyhand packet (see the wire-format table in the Rust docs of
/// `steadyhand_transport::packet`). Payload fields that the kind does not carry are None.
#[pyclass(frozen, module = "steadyhand._native", get_all)]
pub struct Packet {
    /// "hello", "bye", "heartbeat", "device_state", "environment_force" or "refused".
    kind: &'static str,
    /// Degrees of freedom.
    dof: usize,
    /// Sender's sequence number.
    sequence: u64,
    /// Sender's monotonic timestamp (ns).
    sent_ns: u64,
    /// Echo of the peer's last timestamp (ns), 0 if none.
    echo_ns: u64,
    /// x_h (device_state).
    x: Option<Vec<f64>>,
    /// ẋ_h (device_state).
    v: Option<Vec<f64>>,
    /// F_e (environment_force).
    f: Option<Vec<f64>>,
    /// Energy value (state packets).
    energy: Option<f64>,
    /// The online hand estimate (K̂_h, B̂_h) the device's model copy used (device_state with
    /// one).
    hand: Option<(f64, f64)>,
    /// Session id (hello, bye).
    session_id: Option<u64>,
    /// Step rate (hello).
    rate_hz: Option<f64>,
    /// The user of a shared VE (hello: asked for or given, 65535 = any; refused: asked for).
    user: Option<u16>,
    /// How many users the VE serves (hello: 0 from a device; refused).
    users: Option<u16>,
    /// Why a session was refused: "full", "taken", "no_such_user", "other_user" or "other_dof"
    /// (refused).
    reason: Option<&'static str>,
}

#[pymethods]
impl Packet {
    fn __repr__(&self) -> String {
        format!(
            "Packet(kind={:?}, dof={}, sequence={}, sent_ns={}, echo_ns={})",
            self.kind, self.dof, self.sequence, self.sent_ns, self.echo_ns
        )
    }
}

const REFUSALS: [(Refusal, &str); 5] = [
    (Refusal::Full, "full"),
    (Refusal::Taken, "taken"),
    (Refusal::NoSuchUser, "no_such_user"),
    (Refusal::OtherUser, "other_user"),
    (Refusal::OtherDof, "other_dof"),
];

fn packet_to_py(p: &RsPacket) -> Packet {
    let d = usize::from(p.dof);
    let mut out = Packet {
        kind: p.kind().name(),
        dof: d,
        sequence: p.sequence,
        sent_ns: p.sent_ns,
        echo_ns: p.echo_ns,
        x: None,
        v: None,
        f: None,
        energy: None,
        hand: None,
        session_id: None,
        rate_hz: None,
        user: None,
        users: None,
        reason: None,
    };
    match p.body {
        Body::Hello { session_id, rate_hz, user, users } => {
            out.session_id = Some(session_id);
            out.rate_hz = Some(rate_hz);
            out.user = Some(user);
            out.users = Some(users);
        }
        Body::Refused { session_id, user, users, reason } => {
            out.session_id = Some(session_id);
            out.user = Some(user);
            out.users = Some(users);
            out.reason = REFUSALS.iter().find(|(r, _)| *r == reason).map(|(_, n)| *n);
        }
        Body::Bye { session_id } => out.session_id = Some(session_id),
        Body::Heartbeat => {}
        Body::DeviceState(s) => {
            out.x = Some(s.x[..d].to_vec());
            out.v = Some(s.v[..d].to_vec());
            out.energy = Some(s.energy);
            out.hand = s.hand.map(|h| (h.stiffness, h.damping));
        }
        Body::EnvironmentForce(f) => {
            out.f = Some(f.f[..d].to_vec());
            out.energy = Some(f.energy);
        }
    }
    out
}

/// Runs the calling thread in real time: SCHED_FIFO at `priority` (1..=99; None: the normal
/// scheduler) with memory locked, pinned to `cpu` if given; returns the mode (`SCHED_FIFO 50,
/// memory locked, CPU 1`). Raises OSError naming what the system refused; never falls back.
#[pyfunction]
#[pyo3(signature = (priority=None, cpu=None))]
pub fn enter_realtime(priority: Option<u8>, cpu: Option<usize>) -> PyResult<String> {
    guarded(|| {
        let mode = steadyhand_runtime::Realtime { priority, cpu }.apply().map_err(|e| match e {
            steadyhand_runtime::RealtimeError::Priority(_) => value_err(e.to_string()),
            other => pyo3::exceptions::PyOSError::new_err(other.to_string()),
        })?;
        Ok(mode.to_string())
    })
}

/// Encodes one packet. `kind` is "hello", "bye", "heartbeat", "device_state" (needs `x`,
/// `v`; `hand` = (K̂_h, B̂_h) adds an online hand estimate), "environment_force" (needs `f`)
/// or "refused" (needs `reason`); vectors have `dof` components. Raises Error for an unknown
/// kind or reason, a wrong length, a non-finite value or a negative hand estimate.
#[pyfunction]
#[pyo3(signature = (kind, dof, sequence, sent_ns, echo_ns=0, *, x=None, v=None, f=None,
                    energy=0.0, session_id=0, rate_hz=1000.0, user=ANY_USER, users=0,
                    reason=None, hand=None))]
#[allow(clippy::too_many_arguments)]
pub fn encode_packet<'py>(
    py: Python<'py>,
    kind: &str,
    dof: usize,
    sequence: u64,
    sent_ns: u64,
    echo_ns: u64,
    x: Option<Vec<f64>>,
    v: Option<Vec<f64>>,
    f: Option<Vec<f64>>,
    energy: f64,
    session_id: u64,
    rate_hz: f64,
    user: u16,
    users: u16,
    reason: Option<&str>,
    hand: Option<(f64, f64)>,
) -> PyResult<Bound<'py, PyBytes>> {
    guarded(|| {
        check_dof(dof)?;
        let need = |name: &str, v: &Option<Vec<f64>>| {
            if v.is_none() {
                Err(value_err(format!("a {kind} packet needs `{name}`")))
            } else {
                Ok(())
            }
        };
        let body = match kind {
            "hello" => Body::Hello { session_id, rate_hz, user, users },
            "refused" => {
                let reason =
                    reason.ok_or_else(|| value_err("a refused packet needs `reason`".into()))?;
                let reason =
                    REFUSALS.iter().find(|(_, n)| *n == reason).map(|(r, _)| *r).ok_or_else(
                        || {
                            value_err(format!(
                                "unknown refusal `{reason}` (expected full, taken, no_such_user, other_user or other_dof)"
                            ))
                        },
                    )?;
                Body::Refused { session_id, user, users, reason }
            }
            "bye" => Body::Bye { session_id },
            "heartbeat" => Body::Heartbeat,
            "device_state" => {
                need("x", &x)?;
                need("v", &v)?;
                Body::DeviceState(DeviceState {
                    x: padded("x", x, dof)?,
                    v: padded("v", v, dof)?,
                    energy,
                    hand: hand.map(|(stiffness, damping)| HandImpedance { stiffness, damping }),
                })
            }
            "environment_force" => {
                need("f", &f)?;
                Body::EnvironmentForce(EnvironmentForce { f: padded("f", f, dof)?, energy })
            }
            other => return Err(value_err(format!("unknown packet kind `{other}`"))),
        };
        let packet = RsPacket { dof: dof as u8, sequence, sent_ns, echo_ns, body };
        let bytes = encode_to_vec(&packet).map_err(|e| value_err(format!("cannot encode: {e}")))?;
        Ok(PyBytes::new(py, &bytes))
    })
}

/// Decodes one datagram; with `dof` given, a packet of another DOF is an error too. Raises
/// DecodeError (an Error) naming the cause; never accepts a damaged packet.
#[pyfunction]
#[pyo3(signature = (data, dof=None))]
pub fn decode_packet(data: &[u8], dof: Option<u8>) -> PyResult<Packet> {
    guarded(|| {
        let p = decode(data).map_err(|e: RsDecodeError| DecodeError::new_err(e.to_string()))?;
        if let Some(d) = dof
            && p.dof != d
        {
            return Err(DecodeError::new_err(format!("packet has {} DOF, expected {d}", p.dof)));
        }
        Ok(packet_to_py(&p))
    })
}

// ---------------------------------------------------------------------------------------------
// Compensator halves and the VE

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

// ---------------------------------------------------------------------------------------------
// Runtime nodes over real links, driven by the runtime's one host

/// The keys of a Python node: its private key file `key`, its peer's public keys (`peer_key`,
/// one or a list, files or hex), a pre-shared key file `psk`, or `insecure` for clear text.
#[derive(Debug, Default)]
struct Keys(KeyOptions);

impl Keys {
    fn from_py(
        key: Option<String>,
        peer_key: Option<&Bound<'_, PyAny>>,
        psk: Option<String>,
        insecure: bool,
    ) -> PyResult<Self> {
        let peer_keys = match peer_key {
            None => Vec::new(),
            Some(k) if k.is_instance_of::<pyo3::types::PyString>() => vec![k.extract()?],
            Some(k) => k.extract::<Vec<String>>().map_err(|_| {
                value_err("peer_key must be a key file, a key in hex, or a list of them".into())
            })?,
        };
        Ok(Self(KeyOptions {
            key: key.map(Into::into),
            peer_keys,
            authorized_keys: None,
            psk: psk.map(Into::into),
            insecure,
        }))
    }
}

/// Writes a new static key pair: the private key to `path` (mode 0600) and the public key to
/// `path.pub`, as `steadyhand keygen --out path` does; returns the public key in hex. Refuses
/// to overwrite either file.
#[pyfunction]
pub fn keygen(path: std::path::PathBuf) -> PyResult<String> {
    steadyhand_transport::keys::write_key_pair(&path)
        .map(|k| steadyhand_transport::secure::to_hex(&k.public))
        .map_err(PyOSError::new_err)
}

/// A key option's error with the Python names (`key=`, `peer_key=`, `insecure=True`).
fn key_err(e: String) -> PyErr {
    value_err(
        e.replace("--peer-key PEER.pub", "peer_key=")
            .replace("--key NAME", "key=")
            .replace("--peer-key", "peer_key")
            .replace("--key", "key")
            .replace("--insecure", "insecure=True")
            .replace("`steadyhand keygen --out NAME`", "steadyhand.keygen(path)"),
    )
}

/// A node's emulator options, as the command line's `--delay`, `--profile`, `--jitter`,
/// `--loss` and `--seed` take them.
struct Emulation {
    delay: f64,
    /// The scenario whose τ1 (a device) or τ2 (a VE) delays what the node sends.
    profile: Option<steadyhand_core::Scenario>,
    jitter: f64,
    loss: f64,
    seed: u64,
}

impl Emulation {
    fn from_py(
        delay: f64,
        profile: Option<&Bound<'_, PyAny>>,
        jitter: f64,
        loss: f64,
        seed: u64,
    ) -> PyResult<Self> {
        if profile.is_some() && delay != 0.0 {
            return Err(value_err("give delay= or profile=, not both".into()));
        }
        let profile = profile.map(scenario_from_py).transpose()?;
        Ok(Self { delay, profile, jitter, loss, seed })
    }

    fn config(&self, role: ShmRole) -> PyResult<EmulatorConfig> {
        let delay = match &self.profile {
            Some(s) if matches!(role, ShmRole::Device) => s.delays.tau1.clone(),
            Some(s) => s.delays.tau2.clone(),
            None => DelayProfile::constant(self.delay).map_err(param_err)?,
        };
        EmulatorConfig::live(delay, self.jitter, self.loss, self.seed)
            .map_err(|e| value_err(e.to_string()))
    }
}

/// A Python node's Zenoh options, as the CLI's `--zenoh-*`.
struct ZenohArgs {
    mode: String,
    connect: Vec<String>,
    listen: Vec<String>,
    scouting: bool,
    scene: String,
    user: Option<String>,
}

impl ZenohArgs {
    /// The Zenoh transport of `role` as user `user` (default `user0`) of the scene.
    fn transport(&self, role: ShmRole, user: String) -> PyResult<Transport> {
        use steadyhand_transport::{ZenohConfig, ZenohMode, ZenohRole};
        let mode: ZenohMode = self
            .mode
            .parse()
            .map_err(|e: steadyhand_transport::LinkError| value_err(e.to_string()))?;
        let role = match role {
            ShmRole::Device => ZenohRole::Device,
            ShmRole::Environment => ZenohRole::Environment,
        };
        // Without endpoints, as the CLI: the VE listens on loopback, the device connects.
        let config = ZenohConfig {
            mode,
            connect: self.connect.clone(),
            listen: self.listen.clone(),
            multicast_scouting: self.scouting,
            ..ZenohConfig::default()
        }
        .or_loopback(role);
        // Refused here with its reason rather than as a failure to open.
        config.session_config().map_err(|e| value_err(e.to_string()))?;
        let user = self.user.clone().unwrap_or(user);
        steadyhand_transport::zenoh_link::state_key(&self.scene, &user)
            .map_err(|e| value_err(e.to_string()))?;
        Ok(Transport::Zenoh { role, config, scene: self.scene.clone(), user })
    }
}

/// The link of a Python node: UDP (`bind`, `peer`), iceoryx2 (`service`) or Zenoh
/// (`zenoh`, as user `zenoh_user`), with what this node sends through the user-space
/// emulator of `emulation`, sealed with `keys` if given.
#[allow(clippy::too_many_arguments)]
fn link_spec(
    transport: &str,
    role: ShmRole,
    bind: Option<&str>,
    peer: Option<&str>,
    service: &str,
    zenoh: &ZenohArgs,
    zenoh_user: String,
    emulation: &Emulation,
    keys: &Keys,
) -> PyResult<LinkSpec> {
    let transport = match transport {
        "udp" => {
            let (bind, peer) = match (bind, peer) {
                (Some(b), Some(p)) => (b, p),
                _ => return Err(value_err("the udp transport needs bind= and peer=".into())),
            };
            let addr = |name: &str, a: &str| {
                a.parse::<std::net::SocketAddr>()
                    .map_err(|e| value_err(format!("{name} `{a}` is not an address: {e}")))
            };
            Transport::Udp { bind: addr("bind", bind)?, peer: addr("peer", peer)? }
        }
        "shm" => Transport::Shm { role, service: service.to_owned() },
        "zenoh" => zenoh.transport(role, zenoh_user)?,
        other => {
            return Err(value_err(format!("unknown transport `{other}` (udp, shm or zenoh)")));
        }
    };
    let emulator = emulation.config(role)?;
    let security = match &transport {
        Transport::Shm { .. } => keys.0.check_local().map(|()| None),
        _ => keys.0.udp_security(matches!(role, ShmRole::Device)),
    }
    .map_err(key_err)?;
    Ok(LinkSpec { transport, shm_users: None, emulators: vec![emulator], security })
}

/// A host error as a Python exception: opening or using the link is an `OSError`, a VE
/// that refused the device a seat `ConnectionRefusedError`, the rest `steadyhand.Error`.
fn host_err(e: HostError) -> PyErr {
    match e {
        HostError::Open { .. } | HostError::Link(_) | HostError::Send(_) | HostError::Recv(_) => {
            PyOSError::new_err(e.to_string())
        }
        HostError::Node(NodeError::Refused(_)) => {
            pyo3::exceptions::PyConnectionRefusedError::new_err(e.to_string())
        }
        other => value_err(other.to_string()),
    }
}

/// The recorder of a node asked to record to `path` (`record=`), if any.
fn node_recorder(
    path: Option<&str>,
    spec: &LinkSpec,
    role: &str,
    s: &steadyhand_core::Scenario,
    kind: CompensatorKind,
) -> PyResult<Option<NodeRecorder>> {
    let Some(path) = path else { return Ok(None) };
    let default = EmulatorConfig::default();
    let emulator = spec.emulators.first().unwrap_or(&default);
    let mut info = SessionInfo::live(role, s, kind, 1.0 / s.dt, Some(emulator.seed))
        .map_err(|e| value_err(e.to_string()))?;
    // How the session's datagrams were protected; `/link` counts the handshakes. The
    // emulator's settings as the command line records them.
    info.extra.insert("security".into(), spec.security_name().into());
    let delay = serde_json::to_string(&emulator.delay).map_err(|e| value_err(e.to_string()))?;
    info.extra.insert("outgoing_delay".into(), delay);
    let loss = match emulator.loss {
        Loss::Bernoulli { p } => p,
        _ => 0.0,
    };
    info.extra.insert("loss".into(), loss.to_string());
    info.extra.insert("jitter".into(), emulator.jitter.max_extra().to_string());
    NodeRecorder::create(std::path::Path::new(path), &info)
        .map(Some)
        .map_err(|e| PyOSError::new_err(e.to_string()))
}

/// A finished host's recording as `{path, written, dropped}`, or None when not recording.
fn recording_dict<'py>(
    py: Python<'py>,
    report: &HostReport,
) -> PyResult<Option<Bound<'py, PyDict>>> {
    let Some(r) = &report.recording else { return Ok(None) };
    let out = PyDict::new(py);
    out.set_item("path", r.path.display().to_string())?;
    out.set_item("written", r.written)?;
    out.set_item("dropped", r.dropped)?;
    Ok(Some(out))
}

fn seconds(name: &str, value: f64) -> PyResult<Duration> {
    if value.is_finite() && value >= 0.0 {
        Duration::try_from_secs_f64(value)
            .map_err(|e| value_err(format!("{name} = {value} s: {e}")))
    } else {
        Err(value_err(format!("{name} must be a non-negative number of seconds (got {value})")))
    }
}

/// A node's time as its caller gives it: never before the last call's (a sans-IO node's
/// watchdog, playout and timestamps all count on that), checked like every other argument.
#[derive(Default)]
struct NodeClock {
    last: Option<(Duration, f64)>,
}

impl NodeClock {
    /// `now` (s) as node time, if it is not before the last call that went through.
    fn at(&self, now: f64) -> PyResult<Duration> {
        let at = seconds("now", now)?;
        if let Some((last, given)) = self.last
            && at < last
        {
            return Err(value_err(format!(
                "now = {now} s is before the last call's {given} s: node time never goes back"
            )));
        }
        Ok(at)
    }

    /// `call` at node time `now` ([`NodeClock::at`]); `now` becomes the last time only if it
    /// succeeds, so that a tick that failed (a refused handshake, say) does not keep the node
    /// from being finished at the time of the last one that did.
    fn run<T>(&mut self, now: f64, call: impl FnOnce(Duration) -> PyResult<T>) -> PyResult<T> {
        let at = self.at(now)?;
        let out = call(at)?;
        self.last = Some((at, now));
        Ok(out)
    }
}

fn stats_dict<'py, T: serde::Serialize>(
    py: Python<'py>,
    stats: &T,
) -> PyResult<Bound<'py, PyDict>> {
    let json = serde_json::to_value(stats).map_err(|e| value_err(e.to_string()))?;
    let out = PyDict::new(py);
    if let serde_json::Value::Object(map) = json {
        for (k, v) in map {
            match v {
                serde_json::Value::Bool(b) => out.set_item(k, b)?,
                serde_json::Value::Number(n) if n.is_u64() => out.set_item(k, n.as_u64())?,
                serde_json::Value::Number(n) => out.set_item(k, n.as_f64())?,
                other => out.set_item(k, other.to_string())?,
            }
        }
    }
    Ok(out)
}

/// A node's counters as Python sees them: the node's own, then how its datagrams were
/// protected (`security`: authenticated, insecure, local) and the link's counters (foreign
/// datagrams, handshakes, datagrams that did not authenticate or were replays, handshakes
/// refused and unreadable), as the CLI's reports give them.
fn node_stats<'py, T: serde::Serialize>(
    py: Python<'py>,
    stats: &T,
    security: &str,
    link: &LinkStats,
) -> PyResult<Bound<'py, PyDict>> {
    let out = stats_dict(py, stats)?;
    out.set_item("security", security)?;
    out.set_item("dropped_foreign", link.foreign_dropped)?;
    out.set_item("handshakes", link.handshakes)?;
    out.set_item("dropped_unauthenticated", link.dropped_unauthenticated)?;
    out.set_item("dropped_replayed", link.dropped_replayed)?;
    out.set_item("peers_refused", link.peers_refused)?;
    out.set_item("peers_unreadable", link.peers_unreadable)?;
    Ok(out)
}

/// Builds a node's host and starts its recording.
/// The host of `node` over `spec`, recording to what `record` creates: called once the node
/// is built, so that arguments the node refuses leave no recording file behind.
fn host<Nd: Node>(
    node: Nd,
    spec: LinkSpec,
    record: impl FnOnce(&LinkSpec) -> PyResult<Option<NodeRecorder>>,
) -> PyResult<LocalHost<Nd>> {
    let recorder = record(&spec)?;
    let mut host = LocalHost::new_local(node, spec).map_err(host_err)?;
    if let Some(r) = recorder {
        host.record(r);
    }
    Ok(host)
}

/// What a node says when it is used after its session ended.
const CLOSED: &str = "the node is closed: finish() or close() ended its session";

/// A host that `finish` has consumed is gone: its node ticks no more.
fn live<H>(host: &mut Option<H>) -> PyResult<&mut H> {
    host.as_mut().ok_or_else(|| value_err(CLOSED.into()))
}

enum EnvHostN {
    D1(LocalHost<RsEnvironmentNode<1>>),
    D2(LocalHost<RsEnvironmentNode<2>>),
    D3(LocalHost<RsEnvironmentNode<3>>),
    D4(LocalHost<RsEnvironmentNode<4>>),
    D5(LocalHost<RsEnvironmentNode<5>>),
    D6(LocalHost<RsEnvironmentNode<6>>),
}

fn make_env_host<const N: usize>(
    s: &steadyhand_core::Scenario,
    config: EnvironmentNodeConfig,
    spec: LinkSpec,
    record: impl FnOnce(&LinkSpec) -> PyResult<Option<NodeRecorder>>,
) -> PyResult<LocalHost<RsEnvironmentNode<N>>> {
    let world = RsVirtualEnvironment::<N>::new(&s.environment, s.dt).map_err(param_err)?;
    let node = RsEnvironmentNode::new(world, config).map_err(|e| value_err(e.to_string()))?;
    host(node, spec, record)
}

/// The VE-side runtime node (Rust's `EnvironmentNode` driven by the runtime's `Host`): the
/// compensator's VE half and the scenario's VE over a real link. Call `step(now)` once per
/// tick from your own loop, `finish(now)` at the end.
#[pyclass(unsendable, module = "steadyhand._native")]
pub struct EnvironmentNode {
    host: Option<EnvHostN>,
    /// The counters at `finish`.
    final_stats: Option<Py<PyDict>>,
    /// `peer_left` at `finish`.
    final_peer_left: bool,
    /// How its datagrams are protected ([`LinkSpec::security_name`]).
    security: &'static str,
    clock: NodeClock,
}

/// Calls `$body` with the live host of a node enum as `$h`.
macro_rules! with_host {
    ($enum:ident, $opt:expr, $h:ident => $body:expr) => {
        per_dof!($enum, live(&mut $opt)?, $h => $body)
    };
}

#[pymethods]
impl EnvironmentNode {
    /// A VE node for scenario data over `transport` ("udp": `bind`/`peer` addresses; "shm":
    /// iceoryx2 `service` prefix); what it sends goes through an emulator of a constant
    /// `delay` (s) or the τ2 of scenario `profile`, uniform `jitter` (s), `loss` and `seed`.
    #[new]
    #[pyo3(signature = (scenario, compensator="mmsp", *, transport="udp", bind=None, peer=None,
                        service="steadyhand", delay=0.0, profile=None, jitter=0.0, loss=0.0,
                        seed=1, record=None, key=None, peer_key=None, psk=None,
                        insecure=false, zenoh_mode="peer".to_owned(), zenoh_connect=Vec::new(),
                        zenoh_listen=Vec::new(), zenoh_scouting=false,
                        zenoh_scene="default".to_owned(), zenoh_user=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        scenario: &Bound<'_, PyAny>,
        compensator: &str,
        transport: &str,
        bind: Option<&str>,
        peer: Option<&str>,
        service: &str,
        delay: f64,
        profile: Option<&Bound<'_, PyAny>>,
        jitter: f64,
        loss: f64,
        seed: u64,
        record: Option<&str>,
        key: Option<String>,
        peer_key: Option<&Bound<'_, PyAny>>,
        psk: Option<String>,
        insecure: bool,
        zenoh_mode: String,
        zenoh_connect: Vec<String>,
        zenoh_listen: Vec<String>,
        zenoh_scouting: bool,
        zenoh_scene: String,
        zenoh_user: Option<String>,
    ) -> PyResult<Self> {
        let zenoh = ZenohArgs {
            mode: zenoh_mode,
            connect: zenoh_connect,
            listen: zenoh_listen,
            scouting: zenoh_scouting,
            scene: zenoh_scene,
            user: zenoh_user,
        };
        let s = scenario_from_py(scenario)?;
        s.require_single_user("a live node").map_err(param_err)?;
        let keys = Keys::from_py(key, peer_key, psk, insecure)?;
        let emulation = Emulation::from_py(delay, profile, jitter, loss, seed)?;
        guarded(|| {
            let kind: CompensatorKind = compensator.parse().map_err(param_err)?;
            let spec = link_spec(
                transport,
                ShmRole::Environment,
                bind,
                peer,
                service,
                &zenoh,
                "user0".into(),
                &emulation,
                &keys,
            )?;
            let security = spec.security_name();
            let config = EnvironmentNodeConfig {
                compensator: kind,
                ..EnvironmentNodeConfig::from_scenario(&s).map_err(|e| value_err(e.to_string()))?
            };
            Ok(Self {
                host: Some(build_dof!(
                    EnvHostN,
                    s.dof,
                    make_env_host(&s, config, spec, |spec| node_recorder(
                        record, spec, "ve", &s, kind
                    ))
                )),
                final_stats: None,
                final_peer_left: false,
                clock: NodeClock::default(),
                security,
            })
        })
    }

    /// One tick at node time `now` (s, monotonic). Returns a dict: active, x_mr, x_e, f_e.
    fn step<'py>(&mut self, py: Python<'py>, now: f64) -> PyResult<Bound<'py, PyDict>> {
        self.clock.run(now, |now| {
            guarded(|| {
                let out = PyDict::new(py);
                with_host!(EnvHostN, self.host, h => {
                    let t = &h.step(now).map_err(host_err)?[0];
                    out.set_item("active", t.active)?;
                    out.set_item("x_mr", t.x_mr.as_slice().to_vec())?;
                    out.set_item("x_e", t.x_e.as_slice().to_vec())?;
                    out.set_item("f_e", t.f_e.as_slice().to_vec())?;
                });
                Ok(out)
            })
        })
    }

    /// Whether `finish` ended the session (the host, its link and recording are gone).
    fn finished(&self) -> bool {
        self.host.is_none()
    }

    /// Whether the device ended its session with Bye (after `finish`: whether it had).
    fn peer_left(&mut self) -> PyResult<bool> {
        if self.host.is_none() {
            return Ok(self.final_peer_left);
        }
        Ok(with_host!(EnvHostN, self.host, h => h.node().peers_left()))
    }

    /// Node counters (steps, states received, peak F_e, …); after `finish`, the final ones.
    fn stats<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        if self.host.is_none()
            && let Some(s) = &self.final_stats
        {
            return Ok(s.bind(py).clone());
        }
        let security = self.security;
        with_host!(EnvHostN, self.host, h => {
            node_stats(py, &h.node().stats(0).unwrap_or_default(), security, &h.link_stats())
        })
    }

    /// Ends the session: sends Bye, delivers what the emulator still holds (waiting at most
    /// the emulated delay plus 0.5 s) and closes the recording; returns
    /// `{path, written, dropped}` when recording, else None. The node ticks no more.
    fn finish<'py>(&mut self, py: Python<'py>, now: f64) -> PyResult<Option<Bound<'py, PyDict>>> {
        let now = self.clock.at(now)?;
        let host = self.host.take().ok_or_else(|| value_err(CLOSED.into()))?;
        per_dof!(EnvHostN, host, h => {
            let node_s = h.node().stats(0).unwrap_or_default();
            let stats = node_stats(py, &node_s, self.security, &h.link_stats())?;
            self.final_stats = Some(stats.unbind());
            self.final_peer_left = h.node().peers_left();
            let report = h.finish(now).map_err(host_err)?;
            recording_dict(py, &report)
        })
    }
}

enum DevHostN {
    D1(LocalHost<RsDeviceNode<1, SimulatedDevice<1>>>),
    D2(LocalHost<RsDeviceNode<2, SimulatedDevice<2>>>),
    D3(LocalHost<RsDeviceNode<3, SimulatedDevice<3>>>),
    D4(LocalHost<RsDeviceNode<4, SimulatedDevice<4>>>),
    D5(LocalHost<RsDeviceNode<5, SimulatedDevice<5>>>),
    D6(LocalHost<RsDeviceNode<6, SimulatedDevice<6>>>),
}

fn make_dev_host<const N: usize>(
    s: &steadyhand_core::Scenario,
    config: DeviceNodeConfig,
    spec: DeviceSpec,
    link: LinkSpec,
    record: impl FnOnce(&LinkSpec) -> PyResult<Option<NodeRecorder>>,
) -> PyResult<LocalHost<RsDeviceNode<N, SimulatedDevice<N>>>> {
    let device = SimulatedDevice::<N>::new(s, spec).map_err(param_err)?;
    let node = RsDeviceNode::new(device, config).map_err(|e| value_err(e.to_string()))?;
    host(node, link, record)
}

/// The device-side runtime node (Rust's `DeviceNode` driven by the runtime's `Host`) with the
/// scenario's simulated device (plant + operator), over a real link. `handshake(now)` until it
/// returns True, then `step(now)` once per tick, `finish(now)` at the end.
#[pyclass(unsendable, module = "steadyhand._native")]
pub struct DeviceNode {
    host: Option<DevHostN>,
    /// The counters at `finish`.
    final_stats: Option<Py<PyDict>>,
    /// How its datagrams are protected ([`LinkSpec::security_name`]).
    security: &'static str,
    clock: NodeClock,
}

#[pymethods]
impl DeviceNode {
    /// A device node (see EnvironmentNode for the link arguments); every commanded force is
    /// clamped to `max_force` newtons, and fades out over `watchdog_ramp` seconds after
    /// `watchdog_timeout` seconds without a packet from the VE.
    #[new]
    #[pyo3(signature = (scenario, compensator="mmsp", *, transport="udp", bind=None, peer=None,
                        service="steadyhand", delay=0.0, profile=None, jitter=0.0, loss=0.0,
                        seed=1, max_force=20.0, watchdog_timeout=0.1, watchdog_ramp=0.2,
                        record=None, user=None, key=None, peer_key=None, psk=None,
                        insecure=false, zenoh_mode="peer".to_owned(), zenoh_connect=Vec::new(),
                        zenoh_listen=Vec::new(), zenoh_scouting=false,
                        zenoh_scene="default".to_owned(), zenoh_user=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        scenario: &Bound<'_, PyAny>,
        compensator: &str,
        transport: &str,
        bind: Option<&str>,
        peer: Option<&str>,
        service: &str,
        delay: f64,
        profile: Option<&Bound<'_, PyAny>>,
        jitter: f64,
        loss: f64,
        seed: u64,
        max_force: f64,
        watchdog_timeout: f64,
        watchdog_ramp: f64,
        record: Option<&str>,
        user: Option<u16>,
        key: Option<String>,
        peer_key: Option<&Bound<'_, PyAny>>,
        psk: Option<String>,
        insecure: bool,
        zenoh_mode: String,
        zenoh_connect: Vec<String>,
        zenoh_listen: Vec<String>,
        zenoh_scouting: bool,
        zenoh_scene: String,
        zenoh_user: Option<String>,
    ) -> PyResult<Self> {
        let zenoh = ZenohArgs {
            mode: zenoh_mode,
            connect: zenoh_connect,
            listen: zenoh_listen,
            scouting: zenoh_scouting,
            scene: zenoh_scene,
            user: zenoh_user,
        };
        let shared = scenario_from_py(scenario)?;
        let keys = Keys::from_py(key, peer_key, psk, insecure)?;
        let emulation = Emulation::from_py(delay, profile, jitter, loss, seed)?;
        // A shared scenario's device is one of its users: theirs are the device, model,
        // operator and τ1, and over iceoryx2 the service `{service}/user{i}`.
        let (s, service) = if shared.is_shared() {
            let Some(i) = user else {
                return Err(Error::new_err(format!(
                    "user: `{}` is a shared scenario; say which of its {} users this device is",
                    shared.name,
                    shared.user_count()
                )));
            };
            let users = shared.user_scenarios().map_err(param_err)?;
            let own = users.get(usize::from(i)).cloned().ok_or_else(|| {
                Error::new_err(format!(
                    "user {i}: `{}` has {} users (0..{})",
                    shared.name,
                    users.len(),
                    users.len() - 1
                ))
            })?;
            (own, format!("{service}/user{i}"))
        } else {
            (shared, service.to_owned())
        };
        let service = service.as_str();
        guarded(|| {
            let kind: CompensatorKind = compensator.parse().map_err(param_err)?;
            let watchdog = WatchdogConfig {
                timeout: seconds("watchdog_timeout", watchdog_timeout)?,
                ramp: seconds("watchdog_ramp", watchdog_ramp)?,
            };
            let spec = DeviceSpec::new(max_force);
            spec.validate().map_err(param_err)?;
            // User i of a shared scene is `user{i}` on Zenoh unless named.
            let link = link_spec(
                transport,
                ShmRole::Device,
                bind,
                peer,
                service,
                &zenoh,
                format!("user{}", user.unwrap_or(0)),
                &emulation,
                &keys,
            )?;
            let security = link.security_name();
            let config = DeviceNodeConfig {
                compensator: kind,
                watchdog,
                user: user.unwrap_or(ANY_USER),
                ..DeviceNodeConfig::from_scenario(&s)
            };
            Ok(Self {
                host: Some(build_dof!(
                    DevHostN,
                    s.dof,
                    make_dev_host(&s, config, spec, link, |link| {
                        node_recorder(record, link, "device", &s, kind)
                    })
                )),
                final_stats: None,
                security,
                clock: NodeClock::default(),
            })
        })
    }

    /// Whether `finish` ended the session (the host, its link and recording are gone).
    fn finished(&self) -> bool {
        self.host.is_none()
    }

    /// Runs the handshake only; True once the VE has answered.
    fn handshake(&mut self, now: f64) -> PyResult<bool> {
        self.clock.run(now, |now| {
            guarded(|| {
                Ok(with_host!(DevHostN, self.host, h => h.handshake(now).map_err(host_err)?))
            })
        })
    }

    /// One tick at node time `now` (s). Returns a dict: x_m, x_h, f_e_recv (α F_e(t − τ2)),
    /// force, gain, link.
    fn step<'py>(&mut self, py: Python<'py>, now: f64) -> PyResult<Bound<'py, PyDict>> {
        self.clock.run(now, |now| {
            guarded(|| {
                let out = PyDict::new(py);
                with_host!(DevHostN, self.host, h => {
                    let t = h.step(now).map_err(host_err)?;
                    out.set_item("x_m", t.x_m.as_slice().to_vec())?;
                    out.set_item("x_h", t.x_h.as_slice().to_vec())?;
                    out.set_item("f_e_recv", t.f_e_recv.as_slice().to_vec())?;
                    out.set_item("force", t.force.as_slice().to_vec())?;
                    out.set_item("gain", t.gain)?;
                    out.set_item("link", t.link.as_str())?;
                });
                Ok(out)
            })
        })
    }

    /// Node counters; after `finish`, the final ones.
    fn stats<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        if self.host.is_none()
            && let Some(s) = &self.final_stats
        {
            return Ok(s.bind(py).clone());
        }
        let security = self.security;
        with_host!(DevHostN, self.host, h => {
            node_stats(py, &h.node().stats(), security, &h.link_stats())
        })
    }

    /// Ends the session: commands zero force, sends Bye, delivers what the emulator still
    /// holds (waiting at most the emulated delay plus 0.5 s) and closes the recording; returns
    /// `{path, written, dropped}` when recording, else None. The node ticks no more.
    fn finish<'py>(&mut self, py: Python<'py>, now: f64) -> PyResult<Option<Bound<'py, PyDict>>> {
        let now = self.clock.at(now)?;
        let host = self.host.take().ok_or_else(|| value_err(CLOSED.into()))?;
        per_dof!(DevHostN, host, h => {
            let stats = node_stats(py, &h.node().stats(), self.security, &h.link_stats())?;
            self.final_stats = Some(stats.unbind());
            let report = h.finish(now).map_err(host_err)?;
            recording_dict(py, &report)
        })
    }
}

/// Calls `callback(now)` at `rate_hz` with the runtime's pacer ([`steadyhand_runtime::Pacer`]:
/// sleep, then spin to the tick; late ticks caught up), `now` being the tick's scheduled time
/// in seconds since the start, until the callback returns False, `duration` seconds have
/// passed, or Ctrl-C. The GIL is released while waiting. Returns the loop's timing: ticks,
/// rate_hz, missed_deadlines, skipped_ticks and the period error's p50/p99/p99.9/max in µs.
/// An exception in the callback ends the loop and propagates.
#[pyfunction]
#[pyo3(signature = (callback, rate_hz=1000.0, duration=None))]
pub fn run_paced<'py>(
    py: Python<'py>,
    callback: &Bound<'py, PyAny>,
    rate_hz: f64,
    duration: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    if !callback.is_callable() {
        return Err(pyo3::exceptions::PyTypeError::new_err(
            "callback must be callable: callback(now) -> bool | None",
        ));
    }
    let duration = duration.map(|d| seconds("duration", d)).transpose()?;
    if duration.is_some_and(|d| d.is_zero()) {
        // (As the CLI's `--duration`: a loop of no ticks reports on nothing.)
        return Err(value_err("duration must be positive (got 0 s)".into()));
    }
    let mut pacer = steadyhand_runtime::Pacer::new(rate_hz).map_err(param_err)?;
    loop {
        let now = py.detach(|| pacer.wait());
        if duration.is_some_and(|d| now >= d) {
            break;
        }
        py.check_signals()?;
        let verdict = callback.call1((now.as_secs_f64(),))?;
        // None (a callback without a return) goes on; only an explicit False stops.
        if !verdict.is_none() && !verdict.is_truthy()? {
            break;
        }
    }
    stats_dict(py, &pacer.summary())
}
