//! The runtime's nodes over real links from Python: [`EnvironmentNode`] (a VE of one user, or
//! of a shared scene's K users in one world: its walls, or the rigid world) and
//! [`DeviceNode`] (the scenario's simulated device), each driven by the runtime's one `Host`
//! as `serve` and `device` drive theirs, with the same options and defaults
//! ([`super::options`]); [`run_paced`], the runtime's pacer for a Python loop; and
//! [`enter_realtime`].
//!
//! Behind each class is a host of some DOF over some world: a trait object
//! (`VeHost`, `DeviceHost`, both a `LinkHost`) chosen when the node is built.

use std::time::Duration;

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use steadyhand_core::world::config::WorldConfig;
use steadyhand_core::{CompensatorKind, ProbeWorld, Scenario, VirtualEnvironment, World};
use steadyhand_runtime::{
    DeviceNode as RsDeviceNode, DeviceNodeConfig, DeviceNodeStats, DeviceSpec,
    EnvironmentNode as RsEnvironmentNode, EnvironmentNodeConfig, EnvironmentNodeStats, HostError,
    HostReport, LinkOptions, LinkPackets, LocalHost, Node, NodeRecorder, SimulatedDevice,
    WatchdogConfig,
};
use steadyhand_transport::{ANY_USER, LinkStats, Side};

use super::options::{LinkArgs, host_err, options_err};
use super::value_err;
use crate::{Error, guarded, param_err, scenario_from_py};

/// What a node says when it is used after its session ended.
const CLOSED: &str = "the node is closed: finish() or close() ended its session";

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

/// `value` (a serde struct of counters) as a dict, or added to `out`.
fn add_dict<T: serde::Serialize>(out: &Bound<'_, PyDict>, value: &T) -> PyResult<()> {
    let json = serde_json::to_value(value).map_err(|e| value_err(e.to_string()))?;
    if let serde_json::Value::Object(map) = json {
        for (k, v) in map {
            match v {
                serde_json::Value::Bool(b) => out.set_item(k, b)?,
                serde_json::Value::Number(n) if n.is_u64() => out.set_item(k, n.as_u64())?,
                serde_json::Value::Number(n) => out.set_item(k, n.as_f64())?,
                serde_json::Value::String(s) => out.set_item(k, s)?,
                other => out.set_item(k, other.to_string())?,
            }
        }
    }
    Ok(())
}

/// A serde struct of counters as a dict.
pub(crate) fn stats_dict<'py, T: serde::Serialize>(
    py: Python<'py>,
    stats: &T,
) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    add_dict(&out, stats)?;
    Ok(out)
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

/// The host of `node` over `options`' link for `scenario`, recording to `record` if given
/// (created once the node is built, so that arguments the node refuses leave no recording
/// file behind).
fn host<Nd: Node>(
    node: Nd,
    options: &LinkOptions,
    side: Side,
    scenario: &Scenario,
    record: Option<(&str, CompensatorKind)>,
) -> PyResult<LocalHost<Nd>> {
    let spec = options.link_spec(side, scenario, None).map_err(options_err)?;
    let recorder = match record {
        None => None,
        Some((path, kind)) => {
            let session = options
                .session_info(side, scenario, kind, 1.0 / scenario.dt)
                .map_err(|e| value_err(e.to_string()))?;
            let path = std::path::Path::new(path);
            let created = if side == Side::Environment && scenario.is_shared() {
                let layout = steadyhand_record::SharedLayout::of(scenario);
                NodeRecorder::create_shared(path, &session, &layout)
            } else {
                NodeRecorder::create(path, &session)
            };
            Some(created.map_err(|e| pyo3::exceptions::PyOSError::new_err(e.to_string()))?)
        }
    };
    let mut host = LocalHost::new_local(node, spec).map_err(host_err)?;
    if let Some(r) = recorder {
        host.record(r);
    }
    Ok(host)
}

/// One user's tick as Python sees it.
struct UserTick {
    active: bool,
    x_mr: Vec<f64>,
    x_e: Vec<f64>,
    f_e: Vec<f64>,
}

/// What either Python node needs of its host, whatever the node.
trait LinkHost {
    fn link_stats(&self) -> LinkStats;
    fn security(&self) -> &'static str;
    fn finish(self: Box<Self>, now: Duration) -> Result<HostReport, HostError>;
}

impl<Nd: Node> LinkHost for LocalHost<Nd> {
    fn link_stats(&self) -> LinkStats {
        LocalHost::link_stats(self)
    }

    fn security(&self) -> &'static str {
        LocalHost::security(self)
    }

    fn finish(self: Box<Self>, now: Duration) -> Result<HostReport, HostError> {
        LocalHost::finish(*self, now)
    }
}

/// What a Python VE node needs of its host, whatever its DOF and world.
trait VeHost: LinkHost {
    fn step(&mut self, now: Duration) -> Result<Vec<UserTick>, HostError>;
    fn peers_left(&self) -> bool;
    fn users(&self) -> Vec<EnvironmentNodeStats>;
    fn unseated_dropped(&self) -> u64;
}

impl<const N: usize, W: World<N>> VeHost for LocalHost<RsEnvironmentNode<N, W>> {
    fn step(&mut self, now: Duration) -> Result<Vec<UserTick>, HostError> {
        let ticks = LocalHost::step(self, now)?;
        Ok(ticks
            .iter()
            .map(|t| UserTick {
                active: t.active,
                x_mr: t.x_mr.as_slice().to_vec(),
                x_e: t.x_e.as_slice().to_vec(),
                f_e: t.f_e.as_slice().to_vec(),
            })
            .collect())
    }

    fn peers_left(&self) -> bool {
        self.node().peers_left()
    }

    fn users(&self) -> Vec<EnvironmentNodeStats> {
        (0..self.node().users()).map(|i| self.node().stats(i).unwrap_or_default()).collect()
    }

    fn unseated_dropped(&self) -> u64 {
        self.node().unseated_dropped()
    }
}

/// The VE host of `s` (its world: one user's walls, K users' probes among them, or the
/// rigid world) running `config` over `options`.
fn ve_host(
    s: &Scenario,
    config: EnvironmentNodeConfig,
    options: &LinkOptions,
    record: Option<(&str, CompensatorKind)>,
) -> PyResult<Box<dyn VeHost>> {
    fn build<const N: usize, W: World<N> + 'static>(
        world: W,
        s: &Scenario,
        config: EnvironmentNodeConfig,
        options: &LinkOptions,
        record: Option<(&str, CompensatorKind)>,
    ) -> PyResult<Box<dyn VeHost>> {
        let node = RsEnvironmentNode::new(world, config).map_err(|e| value_err(e.to_string()))?;
        Ok(Box::new(host(node, options, Side::Environment, s, record)?))
    }
    fn walls<const N: usize>(
        s: &Scenario,
        config: EnvironmentNodeConfig,
        options: &LinkOptions,
        record: Option<(&str, CompensatorKind)>,
    ) -> PyResult<Box<dyn VeHost>> {
        if s.is_shared() {
            let world =
                ProbeWorld::<N>::new(&s.environment, s.dt, s.user_count()).map_err(param_err)?;
            build(world, s, config, options, record)
        } else {
            let world = VirtualEnvironment::<N>::new(&s.environment, s.dt).map_err(param_err)?;
            build(world, s, config, options, record)
        }
    }
    match (&s.world, s.dof) {
        (Some(WorldConfig::Rigid(_)), _) => {
            let world = steadyhand_world::RigidWorld::from_scenario(s)
                .map_err(|e| value_err(e.to_string()))?;
            build::<3, _>(world, s, config, options, record)
        }
        (_, 1) => walls::<1>(s, config, options, record),
        (_, 2) => walls::<2>(s, config, options, record),
        (_, 3) => walls::<3>(s, config, options, record),
        (_, 4) => walls::<4>(s, config, options, record),
        (_, 5) => walls::<5>(s, config, options, record),
        (_, 6) => walls::<6>(s, config, options, record),
        (_, n) => Err(value_err(format!("unsupported DOF {n}"))),
    }
}

/// A VE's counters as Python sees them: every user's added up (steps and peaks as for one),
/// each user's in `users`, how the datagrams were protected and the endpoint's counters, as
/// `serve`'s report gives them.
fn ve_stats<'py>(
    py: Python<'py>,
    users: &[EnvironmentNodeStats],
    unseated_dropped: u64,
    link: &LinkStats,
    security: &'static str,
) -> PyResult<Bound<'py, PyDict>> {
    let total = users.iter().fold(EnvironmentNodeStats::default(), |a, u| EnvironmentNodeStats {
        steps: a.steps.max(u.steps),
        active_steps: a.active_steps + u.active_steps,
        states_received: a.states_received + u.states_received,
        peer_joins: a.peer_joins + u.peer_joins,
        peer_byes: a.peer_byes + u.peer_byes,
        states_rejected: a.states_rejected + u.states_rejected,
        replies_repeated: a.replies_repeated + u.replies_repeated,
        resets: a.resets + u.resets,
        parked: a.parked + u.parked,
        parked_silent: a.parked_silent + u.parked_silent,
        peak_f_e: a.peak_f_e.max(u.peak_f_e),
        peak_x_e: a.peak_x_e.max(u.peak_x_e),
        all_finite: a.all_finite && u.all_finite,
    });
    let out = stats_dict(py, &total)?;
    add_dict(&out, &LinkPackets::new(link, security))?;
    out.set_item("dropped_unseated", unseated_dropped)?;
    let each = PyList::empty(py);
    for u in users {
        each.append(stats_dict(py, u)?)?;
    }
    out.set_item("users", each)?;
    Ok(out)
}

/// The VE-side runtime node (Rust's `EnvironmentNode` driven by the runtime's `Host`): each
/// user's compensator VE half and the scenario's world over a real link. Call `step(now)`
/// once per tick from your own loop, `finish(now)` at the end.
#[pyclass(unsendable, module = "steadyhand._native")]
pub struct EnvironmentNode {
    host: Option<Box<dyn VeHost>>,
    /// The counters and `peers_left` at `finish`.
    finished: Option<(Py<PyDict>, bool)>,
    clock: NodeClock,
}

#[pymethods]
impl EnvironmentNode {
    /// A VE node for scenario data (one user's, or a shared scene's K users) over
    /// `transport` ("udp": `bind`/`peer` addresses, a shared VE serving any device at `bind`;
    /// "shm": iceoryx2 `service` prefix, a shared VE's user i on `{service}/user{i}`;
    /// "zenoh"); what it sends goes through an emulator of a constant `delay` (s) or the τ2 of
    /// scenario `profile` (default: the scenario's own, each user's in a shared scene),
    /// uniform `jitter` (s), `loss` and `seed`.
    #[new]
    #[pyo3(signature = (scenario, compensator="mmsp", *, transport="udp", bind=None, peer=None,
                        service="steadyhand", with_shm=false, delay=None, profile=None,
                        jitter=0.0, loss=0.0, seed=1, record=None, key=None, peer_key=None,
                        authorized_keys=None, psk=None, insecure=false,
                        zenoh_mode="peer".to_owned(), zenoh_connect=Vec::new(),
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
        with_shm: bool,
        delay: Option<f64>,
        profile: Option<&Bound<'_, PyAny>>,
        jitter: f64,
        loss: f64,
        seed: u64,
        record: Option<&str>,
        key: Option<String>,
        peer_key: Option<&Bound<'_, PyAny>>,
        authorized_keys: Option<String>,
        psk: Option<String>,
        insecure: bool,
        zenoh_mode: String,
        zenoh_connect: Vec<String>,
        zenoh_listen: Vec<String>,
        zenoh_scouting: bool,
        zenoh_scene: String,
        zenoh_user: Option<String>,
    ) -> PyResult<Self> {
        let s = scenario_from_py(scenario)?;
        let options = LinkArgs {
            transport,
            bind,
            peer,
            service,
            with_shm,
            delay,
            profile,
            jitter,
            loss,
            seed,
            key,
            peer_key,
            authorized_keys,
            psk,
            insecure,
            zenoh_mode: &zenoh_mode,
            zenoh_connect,
            zenoh_listen,
            zenoh_scouting,
            zenoh_scene,
            zenoh_user,
        }
        .options()?;
        guarded(|| {
            let kind: CompensatorKind = compensator.parse().map_err(param_err)?;
            let config = EnvironmentNodeConfig {
                compensator: kind,
                ..EnvironmentNodeConfig::from_scenario(&s).map_err(|e| value_err(e.to_string()))?
            };
            let host = ve_host(&s, config, &options, record.map(|r| (r, kind)))?;
            Ok(Self { host: Some(host), finished: None, clock: NodeClock::default() })
        })
    }

    /// One tick at node time `now` (s, monotonic). Returns a dict: `users`, each user's
    /// `{active, x_mr, x_e, f_e}`, and user 0's (the one user of a single-user VE) at the top.
    fn step<'py>(&mut self, py: Python<'py>, now: f64) -> PyResult<Bound<'py, PyDict>> {
        let Self { host, clock, .. } = self;
        let host = host.as_mut().ok_or_else(|| value_err(CLOSED.into()))?;
        let ticks = clock.run(now, |now| guarded(|| host.step(now).map_err(host_err)))?;
        let tick = |t: &UserTick| -> PyResult<Bound<'py, PyDict>> {
            let d = PyDict::new(py);
            d.set_item("active", t.active)?;
            d.set_item("x_mr", t.x_mr.clone())?;
            d.set_item("x_e", t.x_e.clone())?;
            d.set_item("f_e", t.f_e.clone())?;
            Ok(d)
        };
        let out = match ticks.first() {
            Some(first) => tick(first)?,
            None => PyDict::new(py),
        };
        let users = PyList::empty(py);
        for t in &ticks {
            users.append(tick(t)?)?;
        }
        out.set_item("users", users)?;
        Ok(out)
    }

    /// Whether `finish` ended the session (the host, its link and recording are gone).
    fn finished(&self) -> bool {
        self.host.is_none()
    }

    /// Whether every device that joined has ended its session with Bye (and one joined;
    /// after `finish`: whether they had).
    fn peer_left(&self) -> bool {
        match (&self.host, &self.finished) {
            (Some(h), _) => h.peers_left(),
            (None, Some((_, left))) => *left,
            (None, None) => false,
        }
    }

    /// Node counters (`ve_stats`: every user's added up, each user's in `users`, the link's);
    /// after `finish`, the final ones.
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        match (&self.host, &self.finished) {
            (Some(h), _) => {
                ve_stats(py, &h.users(), h.unseated_dropped(), &h.link_stats(), h.security())
            }
            (None, Some((stats, _))) => Ok(stats.bind(py).clone()),
            (None, None) => Err(value_err(CLOSED.into())),
        }
    }

    /// Ends the session: sends Bye, delivers what the emulator still holds (waiting at most
    /// the emulated delay plus 0.5 s) and closes the recording; returns
    /// `{path, written, dropped}` when recording, else None. The node ticks no more.
    fn finish<'py>(&mut self, py: Python<'py>, now: f64) -> PyResult<Option<Bound<'py, PyDict>>> {
        let now = self.clock.at(now)?;
        let host = self.host.take().ok_or_else(|| value_err(CLOSED.into()))?;
        let stats = ve_stats(
            py,
            &host.users(),
            host.unseated_dropped(),
            &host.link_stats(),
            host.security(),
        )?;
        self.finished = Some((stats.unbind(), host.peers_left()));
        let report = host.finish(now).map_err(host_err)?;
        recording_dict(py, &report)
    }
}

/// One device tick as Python sees it.
struct DeviceTickOut {
    x_m: Vec<f64>,
    x_h: Vec<f64>,
    f_e_recv: Vec<f64>,
    force: Vec<f64>,
    gain: f64,
    link: &'static str,
}

/// What a Python device node needs of its host, whatever its DOF.
trait DeviceHost: LinkHost {
    fn handshake(&mut self, now: Duration) -> Result<bool, HostError>;
    fn step(&mut self, now: Duration) -> Result<DeviceTickOut, HostError>;
    fn stats(&self) -> DeviceNodeStats;
}

impl<const N: usize> DeviceHost for LocalHost<RsDeviceNode<N, SimulatedDevice<N>>> {
    fn handshake(&mut self, now: Duration) -> Result<bool, HostError> {
        LocalHost::handshake(self, now)
    }

    fn step(&mut self, now: Duration) -> Result<DeviceTickOut, HostError> {
        let t = LocalHost::step(self, now)?;
        Ok(DeviceTickOut {
            x_m: t.x_m.as_slice().to_vec(),
            x_h: t.x_h.as_slice().to_vec(),
            f_e_recv: t.f_e_recv.as_slice().to_vec(),
            force: t.force.as_slice().to_vec(),
            gain: t.gain,
            link: t.link.as_str(),
        })
    }

    fn stats(&self) -> DeviceNodeStats {
        self.node().stats()
    }
}

fn device_host<const N: usize>(
    s: &Scenario,
    config: DeviceNodeConfig,
    spec: DeviceSpec,
    options: &LinkOptions,
    record: Option<(&str, CompensatorKind)>,
) -> PyResult<Box<dyn DeviceHost>> {
    let device = SimulatedDevice::<N>::new(s, spec).map_err(param_err)?;
    let node = RsDeviceNode::new(device, config).map_err(|e| value_err(e.to_string()))?;
    Ok(Box::new(host(node, options, Side::Device, s, record)?))
}

/// A device's counters as Python sees them: the node's, how its datagrams were protected and
/// the link's counters, as `device`'s report gives them.
fn device_stats<'py>(
    py: Python<'py>,
    stats: &DeviceNodeStats,
    link: &LinkStats,
    security: &'static str,
) -> PyResult<Bound<'py, PyDict>> {
    let out = stats_dict(py, stats)?;
    add_dict(&out, &LinkPackets::new(link, security))?;
    Ok(out)
}

/// The device-side runtime node (Rust's `DeviceNode` driven by the runtime's `Host`) with the
/// scenario's simulated device (plant + operator), over a real link. `handshake(now)` until it
/// returns True, then `step(now)` once per tick, `finish(now)` at the end.
#[pyclass(unsendable, module = "steadyhand._native")]
pub struct DeviceNode {
    host: Option<Box<dyn DeviceHost>>,
    /// The counters at `finish`.
    final_stats: Option<Py<PyDict>>,
    clock: NodeClock,
}

#[pymethods]
impl DeviceNode {
    /// A device node (see EnvironmentNode for the link arguments; what it sends is delayed by
    /// its scenario's τ1 unless `delay` or `profile` says otherwise); every commanded force is
    /// clamped to `max_force` newtons, and fades out over `watchdog_ramp` seconds after
    /// `watchdog_timeout` seconds without a packet from the VE.
    #[new]
    #[pyo3(signature = (scenario, compensator="mmsp", *, transport="udp", bind=None, peer=None,
                        service="steadyhand", delay=None, profile=None, jitter=0.0, loss=0.0,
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
        delay: Option<f64>,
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
        let shared = scenario_from_py(scenario)?;
        let options = LinkArgs {
            transport,
            bind,
            peer,
            service,
            with_shm: false,
            delay,
            profile,
            jitter,
            loss,
            seed,
            key,
            peer_key,
            authorized_keys: None,
            psk,
            insecure,
            zenoh_mode: &zenoh_mode,
            zenoh_connect,
            zenoh_listen,
            zenoh_scouting,
            zenoh_scene,
            zenoh_user,
        }
        .options()?;
        // A shared scenario's device is one of its users: theirs are the device, model,
        // operator and τ1, and over iceoryx2 the service `{service}/user{i}`.
        let (s, options) = if shared.is_shared() {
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
            (own, options.for_user(i))
        } else {
            (shared, options)
        };
        guarded(|| {
            let kind: CompensatorKind = compensator.parse().map_err(param_err)?;
            let watchdog = WatchdogConfig {
                timeout: seconds("watchdog_timeout", watchdog_timeout)?,
                ramp: seconds("watchdog_ramp", watchdog_ramp)?,
            };
            let spec = DeviceSpec::new(max_force);
            spec.validate().map_err(param_err)?;
            let config = DeviceNodeConfig {
                compensator: kind,
                watchdog,
                user: user.unwrap_or(ANY_USER),
                ..DeviceNodeConfig::from_scenario(&s)
            };
            let record = record.map(|r| (r, kind));
            let host = match s.dof {
                1 => device_host::<1>(&s, config, spec, &options, record),
                2 => device_host::<2>(&s, config, spec, &options, record),
                3 => device_host::<3>(&s, config, spec, &options, record),
                4 => device_host::<4>(&s, config, spec, &options, record),
                5 => device_host::<5>(&s, config, spec, &options, record),
                6 => device_host::<6>(&s, config, spec, &options, record),
                n => Err(value_err(format!("unsupported DOF {n}"))),
            }?;
            Ok(Self { host: Some(host), final_stats: None, clock: NodeClock::default() })
        })
    }

    /// Whether `finish` ended the session (the host, its link and recording are gone).
    fn finished(&self) -> bool {
        self.host.is_none()
    }

    /// Runs the handshake only; True once the VE has answered.
    fn handshake(&mut self, now: f64) -> PyResult<bool> {
        let Self { host, clock, .. } = self;
        let host = host.as_mut().ok_or_else(|| value_err(CLOSED.into()))?;
        clock.run(now, |now| guarded(|| host.handshake(now).map_err(host_err)))
    }

    /// One tick at node time `now` (s). Returns a dict: x_m, x_h, f_e_recv (α F_e(t − τ2)),
    /// force, gain, link.
    fn step<'py>(&mut self, py: Python<'py>, now: f64) -> PyResult<Bound<'py, PyDict>> {
        let Self { host, clock, .. } = self;
        let host = host.as_mut().ok_or_else(|| value_err(CLOSED.into()))?;
        let t = clock.run(now, |now| guarded(|| host.step(now).map_err(host_err)))?;
        let out = PyDict::new(py);
        out.set_item("x_m", t.x_m)?;
        out.set_item("x_h", t.x_h)?;
        out.set_item("f_e_recv", t.f_e_recv)?;
        out.set_item("force", t.force)?;
        out.set_item("gain", t.gain)?;
        out.set_item("link", t.link)?;
        Ok(out)
    }

    /// Node counters; after `finish`, the final ones.
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        match (&self.host, &self.final_stats) {
            (Some(h), _) => device_stats(py, &h.stats(), &h.link_stats(), h.security()),
            (None, Some(s)) => Ok(s.bind(py).clone()),
            (None, None) => Err(value_err(CLOSED.into())),
        }
    }

    /// Ends the session: commands zero force, sends Bye, delivers what the emulator still
    /// holds (waiting at most the emulated delay plus 0.5 s) and closes the recording; returns
    /// `{path, written, dropped}` when recording, else None. The node ticks no more.
    fn finish<'py>(&mut self, py: Python<'py>, now: f64) -> PyResult<Option<Bound<'py, PyDict>>> {
        let now = self.clock.at(now)?;
        let host = self.host.take().ok_or_else(|| value_err(CLOSED.into()))?;
        let stats = device_stats(py, &host.stats(), &host.link_stats(), host.security())?;
        self.final_stats = Some(stats.unbind());
        let report = host.finish(now).map_err(host_err)?;
        recording_dict(py, &report)
    }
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
