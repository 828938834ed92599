//! `steadyhand device`: a simulated haptic device node (the scenario's plant pushed by its
//! operator) with the compensator's device half, against a VE node over a real link.

use std::net::UdpSocket;
use std::ops::ControlFlow;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use clap::Args;
use indicatif::ProgressBar;
use serde::Serialize;
use steadyhand::runtime::LinkOptions;
use steadyhand::runtime::{
    DeviceNode, DeviceNodeConfig, DeviceSpec, HostError, LocalHost, LoopSummary, NodeRecorder,
    PacketReport, RecordingReport, RttSummary, SimulatedDevice, WatchdogConfig, ask_for_seat,
    new_session_id,
};
use steadyhand::transport::{ANY_USER, Link, SecureChannel, SecureLink, Side, UdpLink};
use steadyhand::{BoundednessRule, Scenario};

use super::args;
use super::live::{LiveArgs, Transport, columns, flagged, print_table, seconds};
use super::trace::TraceWriter;

#[derive(Debug, Clone, Args)]
pub struct DeviceArgs {
    #[command(flatten)]
    pub live: LiveArgs,
    /// Largest force the device may render (N); every command is clamped to it.
    #[arg(long, default_value_t = 20.0, value_parser = args::max_force)]
    pub max_force: f64,
    /// Link watchdog: silence (ms) after which the force fades out.
    #[arg(long, default_value_t = 100, value_parser = args::watchdog_timeout_ms)]
    pub watchdog_timeout_ms: u64,
    /// Link watchdog: fade time (ms) from full force to zero (and back on recovery).
    #[arg(long, default_value_t = 200, value_parser = args::watchdog_ramp_ms)]
    pub watchdog_ramp_ms: u64,
    /// How long to wait for the VE to answer before giving up (s).
    #[arg(long, default_value_t = 10.0, value_parser = args::wait_for_peer)]
    pub wait_for_peer: f64,
    /// Which user of a shared scene to be (0..K−1). With a shared scenario this device is
    /// that user: their device, model, operator and τ1, and over iceoryx2 the service
    /// `{service}/user{I}`. Without it, over UDP the VE gives the device the next free user;
    /// a single-user VE takes the device as user 0.
    #[arg(long, value_name = "I")]
    pub user: Option<u16>,
    /// The session id to use (one a seat was asked for with, see `take_free_seat`).
    #[arg(skip)]
    pub session_id: Option<u64>,
}

impl DeviceArgs {
    /// The scenario this device runs of the loaded `scenario` (a shared scenario's user
    /// `--user`), the user it asks for, and its link options (that user's own iceoryx2
    /// service and Zenoh name, `LinkOptions::for_user`).
    fn own_scenario(
        &self,
        scenario: Scenario,
    ) -> Result<(Scenario, u16, LinkOptions), Box<dyn std::error::Error>> {
        let options = self.live.options(false)?;
        if !scenario.is_shared() {
            return Ok((scenario, self.user.unwrap_or(ANY_USER), options));
        }
        let users = scenario.user_scenarios()?;
        let Some(user) = self.user else {
            return Err(format!(
                "--user: over iceoryx2 and Zenoh each user of `{}` has their own service or \
                 key; say which of its {} users this device is (--user 0..{})",
                scenario.name,
                users.len(),
                users.len() - 1
            )
            .into());
        };
        let Some(own) = users.get(usize::from(user)) else {
            return Err(format!(
                "--user {user}: `{}` has {} users (0..{})",
                scenario.name,
                users.len(),
                users.len() - 1
            )
            .into());
        };
        Ok((own.clone(), user, options.for_user(user)))
    }
}

/// A shared scene's device started without `--user` over UDP: asks the VE for the next free
/// user on the device's own socket, then is that user with the same session id, so the VE
/// keeps the seat (`steadyhand::runtime::seat`). Anything else is returned as it is.
fn take_free_seat(
    args: &DeviceArgs,
    scenario: &Scenario,
    udp: Option<UdpSocket>,
    stop: &AtomicBool,
) -> Result<(DeviceArgs, Option<UdpSocket>), Box<dyn std::error::Error>> {
    if !scenario.is_shared() || args.user.is_some() || args.live.transport != Transport::Udp {
        return Ok((args.clone(), udp));
    }
    let options = args.live.options(false)?;
    let (bind, peer) = options.udp_addresses(Side::Device);
    let socket = match udp {
        Some(socket) => socket,
        None => UdpSocket::bind(bind).map_err(|e| format!("cannot bind UDP {bind}: {e}"))?,
    };
    let session_id = new_session_id();
    let wait = seconds("wait-for-peer", Some(args.wait_for_peer))?.unwrap_or_default();
    let dof = u8::try_from(scenario.dof).map_err(|_| "the scenario's DOF does not fit a packet")?;
    // The question goes over the session's own kind of link: sealed unless --insecure.
    let udp = UdpLink::from_socket(socket.try_clone()?, peer)?;
    let mut link: Box<dyn Link> = match options.security(Side::Device).map_err(flagged)? {
        Some(config) => Box::new(SecureLink::new(udp, SecureChannel::new(config)?)),
        None => Box::new(udp),
    };
    let seat = ask_for_seat(link.as_mut(), dof, args.live.rate, session_id, wait, Some(stop))
        .map_err(|e| match e {
            HostError::NoPeer(_) => {
                format!("no VE answered within {:.1} s", wait.as_secs_f64())
            }
            other => other.to_string(),
        })?;
    let users = scenario.user_count();
    if usize::from(seat.users) != users {
        return Err(format!(
            "the VE serves {} users, `{}` has {users}: both sides need the same scenario",
            seat.users, scenario.name
        )
        .into());
    }
    eprintln!("steadyhand device: the VE gave this device user {} of {}", seat.user, seat.users);
    let seated = DeviceArgs { user: Some(seat.user), session_id: Some(session_id), ..args.clone() };
    Ok((seated, Some(socket)))
}

/// The device node's final report.
#[derive(Debug, Clone, Serialize)]
pub struct DeviceReport {
    pub role: &'static str,
    /// The user of a shared scene this device was (none for a single-user VE).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub user: Option<u16>,
    pub transport: super::live::Transport,
    pub compensator: String,
    pub scenario: String,
    pub steps: u64,
    pub packets: PacketReport,
    pub rtt: RttSummary,
    #[serde(rename = "loop")]
    pub loop_timing: LoopSummary,
    /// Largest ‖α F_e(t − τ2)‖ received (N).
    pub peak_f_e_recv: f64,
    /// Largest ‖force‖ commanded (N).
    pub peak_force: f64,
    /// Largest ‖F_h‖ (N).
    pub peak_f_h: f64,
    /// Largest ‖x_m‖ (m).
    pub peak_x_m: f64,
    pub link_events: u64,
    pub peer_joins: u64,
    pub forces_clamped: u64,
    pub forces_non_finite: u64,
    pub forces_rejected: u64,
    pub compensator_resets: u64,
    /// Ticks that began with the VE's answer to the tick before's state (DeviceNodeStats).
    pub ticks_answered: u64,
    pub all_finite: bool,
    pub bounded: bool,
    /// How the loop thread ran: `normal`, `SCHED_FIFO 50, memory locked`, …
    pub realtime: String,
    /// How the loop waited for datagrams between ticks.
    pub wait: String,
    /// The MCAP recording, with `--record`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<RecordingReport>,
}

pub fn run(args: DeviceArgs, stop: &AtomicBool) -> Result<(), Box<dyn std::error::Error>> {
    let report = run_session(&args, None, None, stop)?;
    if args.live.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_table("device node", &serde_json::to_value(&report)?);
    }
    Ok(())
}

/// Runs a whole device session; `udp` is an already bound socket to use (the demo binds it
/// first so it knows the address), `progress` a bar to update.
pub fn run_session(
    args: &DeviceArgs,
    udp: Option<UdpSocket>,
    progress: Option<&ProgressBar>,
    stop: &AtomicBool,
) -> Result<DeviceReport, Box<dyn std::error::Error>> {
    let loaded = args.live.load_scenario()?;
    let (seated, udp) = take_free_seat(args, &loaded, udp, stop)?;
    let (scenario, user, options) = seated.own_scenario(loaded)?;
    let args = &DeviceArgs { user: Some(user), ..seated };
    let link = (&options, udp);
    match scenario.dof {
        1 => session::<1>(args, &scenario, link, progress, stop),
        2 => session::<2>(args, &scenario, link, progress, stop),
        3 => session::<3>(args, &scenario, link, progress, stop),
        4 => session::<4>(args, &scenario, link, progress, stop),
        5 => session::<5>(args, &scenario, link, progress, stop),
        6 => session::<6>(args, &scenario, link, progress, stop),
        n => Err(format!("unsupported DOF {n}").into()),
    }
}

fn session<const N: usize>(
    args: &DeviceArgs,
    scenario: &Scenario,
    (options, udp): (&LinkOptions, Option<UdpSocket>),
    progress: Option<&ProgressBar>,
    stop: &AtomicBool,
) -> Result<DeviceReport, Box<dyn std::error::Error>> {
    let duration = seconds("duration", args.live.duration)?;
    let wait = seconds("wait-for-peer", Some(args.wait_for_peer))?.unwrap_or_default();
    let device = SimulatedDevice::<N>::new(scenario, DeviceSpec::new(args.max_force))?;
    let realtime = args.live.enter_realtime()?;
    let config = DeviceNodeConfig {
        compensator: args.live.compensator,
        rate_hz: args.live.rate,
        watchdog: WatchdogConfig {
            timeout: Duration::from_millis(args.watchdog_timeout_ms),
            ramp: Duration::from_millis(args.watchdog_ramp_ms),
        },
        user: args.user.unwrap_or(ANY_USER),
        ..DeviceNodeConfig::from_scenario(scenario)
    };
    let config =
        DeviceNodeConfig { session_id: args.session_id.unwrap_or(config.session_id), ..config };
    let node = DeviceNode::new(device, config)?;
    // The trace file is created first, so a bad path fails before the wait for the VE.
    let header = columns(&["t", "wall"], 1)
        .into_iter()
        .chain(columns(&["f_h", "x_m", "v_m", "x_h", "v_h", "f_e_recv", "force"], N))
        .chain(columns(&["gain", "link"], 1))
        .collect();
    let mut rec = TraceWriter::create_if(args.live.trace.as_deref(), header)?;
    let spec = LiveArgs::link_spec(options, Side::Device, scenario, udp)?;
    let mut host = LocalHost::new_local(node, spec)?;
    host.set_wait(args.live.wait.wait());
    let host_wait = host.wait();
    args.live.warn_if_insecure("device");
    if let Some(path) = &args.live.record {
        let session = args.live.session_info(options, Side::Device, scenario)?;
        host.record(NodeRecorder::create(path, &session)?);
    }

    // Hello until the VE answers, so the operator does not start pushing into nothing.
    if let Err(e) = host.wait_for_peer(wait, Some(stop)) {
        let end = host.elapsed();
        host.finish(end)?;
        return Err(match e {
            HostError::NoPeer(_) => format!("no VE answered within {:.1} s", wait.as_secs_f64()),
            other => other.to_string(),
        }
        .into());
    }

    let (mut peak_recv, mut peak_force, mut peak_f_h, mut peak_x) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut all_finite = true;
    let mut last_progress = 0u64;
    let dt = scenario.dt;
    let run = host.run(args.live.pacer()?, duration, Some(stop), |_, tick| {
        let t = tick.tick as f64 * dt;
        let f_h = tick.f_h.unwrap_or_else(steadyhand::Vector::zeros);
        peak_recv = peak_recv.max(tick.f_e_recv.norm());
        peak_force = peak_force.max(tick.force.norm());
        peak_f_h = peak_f_h.max(f_h.norm());
        peak_x = peak_x.max(tick.x_m.norm());
        all_finite &= tick.x_m.iter().chain(tick.f_e_recv.iter()).all(|v| v.is_finite());
        if let Some(rec) = rec.as_mut() {
            rec.push(
                [t, tick.now.as_secs_f64()]
                    .into_iter()
                    .chain(f_h.iter().copied())
                    .chain(tick.x_m.iter().copied())
                    .chain(tick.v_m.iter().copied())
                    .chain(tick.x_h.iter().copied())
                    .chain(tick.v_h.iter().copied())
                    .chain(tick.f_e_recv.iter().copied())
                    .chain(tick.force.iter().copied())
                    .chain([tick.gain, f64::from(tick.link.code())]),
            );
        }
        let ms = (t * 1000.0) as u64;
        if let Some(bar) = progress
            && ms >= last_progress + 100
        {
            last_progress = ms;
            bar.set_position(ms);
            bar.set_message(format!(
                "x_m {:+.3} m  F_e {:+.3} N  link {}",
                tick.x_m[0], tick.f_e_recv[0], tick.link
            ));
        }
        ControlFlow::Continue(())
    });
    let stats = host.node().stats();
    let rtt = host.node().rtt();
    let seat = host.node().seat();
    let end = host.elapsed();
    // Say Bye, deliver what the emulator holds and close the recording even after a failure.
    let finished = host.finish(end);
    let summary = run?;
    let finished = finished?;
    TraceWriter::finish_if(rec)?;
    let rule = BoundednessRule::default();
    Ok(DeviceReport {
        role: "device",
        user: seat.map(|(user, _)| user),
        transport: args.live.transport,
        compensator: args.live.compensator.to_string(),
        scenario: scenario.name.clone(),
        steps: stats.steps,
        packets: finished.packets(),
        rtt,
        loop_timing: summary,
        peak_f_e_recv: peak_recv,
        peak_force,
        peak_f_h,
        peak_x_m: peak_x,
        link_events: stats.link_events,
        peer_joins: stats.peer_joins,
        forces_clamped: stats.forces_clamped,
        forces_non_finite: stats.forces_non_finite,
        forces_rejected: stats.forces_rejected,
        compensator_resets: stats.compensator_resets,
        ticks_answered: stats.ticks_answered,
        all_finite,
        bounded: rule.judge(all_finite, peak_recv, peak_f_h, peak_x),
        realtime,
        wait: host_wait.to_string(),
        recording: finished.recording,
    })
}
