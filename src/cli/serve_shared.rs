//! `steadyhand serve` with a shared scenario (`[[users]]` / `[world]`): one VE for K users in
//! one world, over one UDP socket (devices seated by source address, `device --user I`) and,
//! with `--with-shm`, one iceoryx2 service per user as well. Each user's outgoing frames are
//! emulated with that user's τ2ᵢ (or `--delay`). `--record` writes each user's signals under
//! `/users/{i}/` and a rigid world's scene on `/scene`; `--trace FILE.csv` one CSV per user,
//! `FILE.{name}.csv`.

use std::net::UdpSocket;
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use serde::Serialize;
use serde_json::{Value, json};
use steadyhand::record::SharedLayout;
use steadyhand::runtime::{
    EnvironmentNodeConfig, LoopSummary, NodeRecorder, RecordingReport, SharedEnvironmentNode,
    SharedEnvironmentNodeConfig, SharedHost, SharedLinks,
};
use steadyhand::transport::EmulatorConfig;
use steadyhand::world_config::WorldConfig;
use steadyhand::{BoundednessRule, ProbeWorld, Scenario, World};

use super::live::{HandshakeNotices, PacketReport, Role, Transport, print_table, seconds};
use super::serve::{ServeArgs, trace_header, trace_tick};
use super::trace::{TraceWriter, user_path};

/// One user's part of the shared VE's report.
#[derive(Debug, Clone, Serialize)]
pub struct UserReport {
    pub user: usize,
    pub name: String,
    pub steps: u64,
    pub active_steps: u64,
    pub peer_joins: u64,
    pub peer_byes: u64,
    /// Times the user's probe was parked (Bye or silence), and of those for silence.
    pub parked: u64,
    pub parked_silent: u64,
    pub states_rejected: u64,
    pub resets: u64,
    pub peak_f_e: f64,
    pub peak_x_e: f64,
    pub all_finite: bool,
    pub packets: PacketReport,
}

/// The shared VE's final report.
#[derive(Debug, Clone, Serialize)]
pub struct SharedServeReport {
    pub role: &'static str,
    pub compensator: String,
    pub scenario: String,
    pub world: &'static str,
    #[serde(rename = "loop")]
    pub loop_timing: LoopSummary,
    pub users: Vec<UserReport>,
    /// Datagrams of peers without a seat that were not a Hello (dropped by the VE).
    pub dropped_unseated: u64,
    /// The network endpoint the devices reach: `udp` or `zenoh` (none: iceoryx2 only).
    pub network: Option<&'static str>,
    /// The network endpoint's own counters (the `udp_` names are kept for UDP and Zenoh
    /// alike), for every user together: frames from sources that found the peer table full
    /// or, on Zenoh, a key with no valid user name (`dropped_foreign`), too long
    /// (`dropped_oversize`), and Zenoh's hand-off queue's drops (`dropped_queue`).
    pub udp_dropped_foreign: u64,
    pub udp_dropped_oversize: u64,
    pub udp_dropped_queue: u64,
    /// How the UDP socket's datagrams were protected (`authenticated`, `insecure`; `local`
    /// for iceoryx2 only) and the secure server's counters: handshakes completed, datagrams
    /// that did not authenticate or were replays, handshakes refused (key not authorised) and
    /// unreadable (the device holds another key for this VE, or another `--psk`).
    pub security: &'static str,
    pub udp_handshakes: u64,
    pub udp_dropped_unauthenticated: u64,
    pub udp_dropped_replayed: u64,
    pub udp_peers_refused: u64,
    pub udp_peers_unreadable: u64,
    /// What the world holds at the end (bodies, target, energy books of a rigid world).
    pub bodies: Value,
    pub bounded: bool,
    /// How the loop thread ran: `normal`, `SCHED_FIFO 50, memory locked`, …
    pub realtime: String,
    /// The MCAP recording, with `--record`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<RecordingReport>,
    /// The CSV traces, one per user, with `--trace`.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub traces: Vec<PathBuf>,
}

pub fn run(
    args: &ServeArgs,
    scenario: &Scenario,
    stop: &AtomicBool,
) -> Result<(), Box<dyn std::error::Error>> {
    if args.clock == super::serve::Clock::Device {
        return Err(format!(
            "--clock device: `{}` is a shared scene, and a shared VE keeps its own clock (one \
             device cannot set the pace of the others' world)",
            scenario.name
        )
        .into());
    }
    let report = match (&scenario.world, scenario.dof) {
        (Some(WorldConfig::Rigid(_)), _) => {
            let world = steadyhand::physics::RigidWorld::from_scenario(scenario)?;
            serve::<3, _>(args, scenario, world, stop, rigid_summary)?
        }
        (_, 1) => serve::<1, _>(args, scenario, probes::<1>(scenario)?, stop, no_bodies)?,
        (_, 2) => serve::<2, _>(args, scenario, probes::<2>(scenario)?, stop, no_bodies)?,
        (_, 3) => serve::<3, _>(args, scenario, probes::<3>(scenario)?, stop, no_bodies)?,
        (_, 4) => serve::<4, _>(args, scenario, probes::<4>(scenario)?, stop, no_bodies)?,
        (_, 5) => serve::<5, _>(args, scenario, probes::<5>(scenario)?, stop, no_bodies)?,
        (_, 6) => serve::<6, _>(args, scenario, probes::<6>(scenario)?, stop, no_bodies)?,
        (_, n) => return Err(format!("unsupported DOF {n}").into()),
    };
    if args.live.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_table("shared VE node", &serde_json::to_value(&report)?);
    }
    Ok(())
}

fn probes<const N: usize>(
    scenario: &Scenario,
) -> Result<ProbeWorld<N>, Box<dyn std::error::Error>> {
    Ok(ProbeWorld::<N>::new(&scenario.environment, scenario.dt, scenario.user_count())?)
}

fn no_bodies<W>(_: &W) -> Value {
    Value::Null
}

fn rigid_summary(world: &steadyhand::physics::RigidWorld) -> Value {
    let bodies: Vec<Value> =
        world.bodies().map(|b| json!({ "name": b.name, "position": b.position })).collect();
    let e = world.energy();
    json!({
        "bodies": bodies,
        "target_distance": world.target_distance(),
        "energy_entered": e.total_entered(),
        "energy_stored": e.stored(),
        "energy_generated_max": e.generated_max(),
        "energy_burst_max": e.burst_max(),
    })
}

fn serve<const N: usize, W: World<N>>(
    args: &ServeArgs,
    scenario: &Scenario,
    world: W,
    stop: &AtomicBool,
    summary: fn(&W) -> Value,
) -> Result<SharedServeReport, Box<dyn std::error::Error>> {
    let duration = seconds("duration", args.live.duration)?;
    let realtime = args.live.enter_realtime()?;
    let port = EnvironmentNodeConfig {
        compensator: args.live.compensator,
        rate_hz: args.live.rate,
        smooth_playout: !args.no_smoothing,
        ..EnvironmentNodeConfig::from_scenario(scenario)
    };
    let config = SharedEnvironmentNodeConfig::from_scenario(scenario, port)?;
    let node = SharedEnvironmentNode::new(world, config)?;
    let users = scenario.user_scenarios()?;
    // Each user's own τ2ᵢ, and their own random stream for loss and jitter.
    let emulators = users
        .iter()
        .enumerate()
        .map(|(i, u)| {
            args.live
                .emulator(Role::Environment, u)
                .map(|e| EmulatorConfig { seed: e.seed.wrapping_add(i as u64), ..e })
        })
        .collect::<Result<Vec<EmulatorConfig>, _>>()?;
    let bind = args.live.bind.unwrap_or_else(|| "127.0.0.1:7700".parse().expect("literal"));
    let udp = match args.live.transport {
        Transport::Udp => {
            Some(UdpSocket::bind(bind).map_err(|e| format!("cannot bind UDP {bind}: {e}"))?)
        }
        Transport::Shm | Transport::Zenoh => None,
    };
    let network = match args.live.transport {
        Transport::Zenoh => Some(zenoh_server(&args.live, users.len())?),
        Transport::Udp | Transport::Shm => None,
    };
    let shm =
        (args.live.transport == Transport::Shm || args.with_shm).then(|| args.live.service.clone());
    // The network endpoint is sealed unless --insecure; the iceoryx2 services are local.
    let security = args.live.security(Role::Environment)?;
    let mut host = SharedHost::new(node, SharedLinks { udp, network, shm, emulators, security })?;
    if let Some(path) = &args.live.record {
        let session = args.live.session_info("ve", scenario)?;
        let layout = SharedLayout::of(scenario);
        let rigid = layout.rigid.is_some();
        host.record(NodeRecorder::create_shared(path, &session, &layout)?, rigid);
    }
    // One CSV per user (`FILE.{name}.csv`), created before the loop so a bad path fails first.
    let names = scenario.user_names();
    let trace_paths: Vec<PathBuf> = match &args.live.trace {
        Some(path) => names.iter().map(|name| user_path(path, name)).collect(),
        None => Vec::new(),
    };
    let mut traces = trace_paths
        .iter()
        .map(|p| TraceWriter::create(p, trace_header(N)))
        .collect::<Result<Vec<_>, _>>()?;
    eprintln!(
        "steadyhand serve: shared VE up for {} users ({}), waiting for devices",
        users.len(),
        {
            let shm = args.with_shm || args.live.transport == Transport::Shm;
            let network = match (host.udp_addr(), args.live.transport) {
                (Some(a), _) => Some(format!("UDP {a}")),
                (None, Transport::Zenoh) => {
                    Some(format!("Zenoh steadyhand/{}/*/state", args.live.zenoh_scene))
                }
                (None, _) => None,
            };
            let shm = shm.then(|| format!("iceoryx2 {}/user{{i}}", args.live.service));
            network.into_iter().chain(shm).collect::<Vec<_>>().join(" and ")
        }
    );
    args.live.warn_if_insecure("serve");
    let mut notices = HandshakeNotices::new("--peer-key / --authorized-keys");
    let run = host.run(args.live.pacer()?, duration, Some(stop), |host, ticks| {
        let node = host.node();
        // The device is told at once; so is whoever runs the VE.
        notices.update(&host.network_stats().unwrap_or_default());
        for (rec, tick) in traces.iter_mut().zip(ticks) {
            trace_tick(rec, tick);
        }
        // With --until-bye: stop once every user who came has said Bye.
        let came = (0..node.users()).filter(|&i| node.stats(i).is_some_and(|s| s.peer_joins > 0));
        let (mut joined, mut gone) = (0, 0);
        for i in came {
            joined += 1;
            if node.stats(i).is_some_and(|s| s.peer_byes >= s.peer_joins) {
                gone += 1;
            }
        }
        if args.until_bye && joined > 0 && gone == joined {
            return ControlFlow::Break(());
        }
        ControlFlow::Continue(())
    });
    let node_stats: Vec<_> = (0..users.len())
        .map(|i| {
            (
                host.node().stats(i).unwrap_or_default(),
                host.node().user_stats(i).unwrap_or_default(),
            )
        })
        .collect();
    let dropped_unseated = host.node().unseated_dropped();
    let bodies = summary(host.node().world());
    let end = host.elapsed();
    let finished = host.finish(end);
    let loop_timing = run?;
    let finished = finished?;
    for rec in traces {
        rec.finish()?;
    }
    let rule = BoundednessRule::default();
    let users: Vec<UserReport> = node_stats
        .iter()
        .enumerate()
        .map(|(i, (s, parked))| UserReport {
            user: i,
            name: names[i].clone(),
            steps: s.steps,
            active_steps: s.active_steps,
            peer_joins: s.peer_joins,
            peer_byes: s.peer_byes,
            parked: parked.parked,
            parked_silent: parked.silent,
            states_rejected: s.states_rejected,
            resets: s.resets,
            peak_f_e: s.peak_f_e,
            peak_x_e: s.peak_x_e,
            all_finite: s.all_finite,
            // The socket is everyone's: its counters are reported once, below.
            packets: PacketReport::new(
                finished.endpoint[i],
                Default::default(),
                finished.emulator[i],
                args.live.protection(),
            ),
        })
        .collect();
    let bounded = users.iter().all(|u| u.all_finite && u.peak_x_e <= rule.position_limit);
    Ok(SharedServeReport {
        role: "ve",
        compensator: args.live.compensator.to_string(),
        scenario: scenario.name.clone(),
        world: scenario.world.as_ref().map_or("probes", |w| w.kind()),
        loop_timing,
        users,
        dropped_unseated,
        network: finished.network_transport,
        udp_dropped_foreign: finished.network.map_or(0, |u| u.foreign_dropped),
        udp_dropped_oversize: finished.network.map_or(0, |u| u.oversize_dropped),
        udp_dropped_queue: finished.network.map_or(0, |u| u.queue_dropped),
        security: args.live.protection().name(),
        udp_handshakes: finished.network.map_or(0, |u| u.handshakes),
        udp_dropped_unauthenticated: finished.network.map_or(0, |u| u.dropped_unauthenticated),
        udp_dropped_replayed: finished.network.map_or(0, |u| u.dropped_replayed),
        udp_peers_refused: finished.network.map_or(0, |u| u.peers_refused),
        udp_peers_unreadable: finished.network.map_or(0, |u| u.peers_unreadable),
        bodies,
        bounded,
        realtime,
        recording: finished.recording,
        traces: trace_paths,
    })
}

/// The shared VE's Zenoh endpoint: subscribed to every user of `--zenoh-scene`.
#[cfg(feature = "zenoh")]
fn zenoh_server(
    live: &super::live::LiveArgs,
    users: usize,
) -> Result<Box<dyn steadyhand::transport::PeerServer>, Box<dyn std::error::Error>> {
    let config = live.zenoh_config(Role::Environment);
    // Room for every user several times over (devices restarted under new names).
    let server = steadyhand::transport::ZenohServer::open(&config, &live.zenoh_scene, 8 * users)?;
    Ok(Box::new(server))
}

#[cfg(not(feature = "zenoh"))]
fn zenoh_server(
    _live: &super::live::LiveArgs,
    _users: usize,
) -> Result<Box<dyn steadyhand::transport::PeerServer>, Box<dyn std::error::Error>> {
    Err(super::live::NO_ZENOH.into())
}
