//! `steadyhand serve`: the VE node — each user's compensator VE half and the scenario's
//! world — answering its devices over a real link. One user's scenario is a VE of one user
//! over a link to one device; a shared one (`[[users]]` / `[world]`) is one VE for K users in
//! one world, over one UDP socket (devices seated by source address, `device --user I`), one
//! Zenoh session for the scene, or one iceoryx2 service per user, and with `--with-shm` per-user
//! iceoryx2 services beside the socket. Each user's outgoing frames are emulated with that
//! user's τ2ᵢ (or `--delay`). `--record` writes each user's signals (a shared scene's under
//! `/users/{i}/`, with a rigid world's scene on `/scene`); `--trace FILE.csv` one CSV per
//! user of a shared scene, `FILE.{name}.csv`.
//!
//! The report (`--json`) has one shape for one user and for many: the session's totals at the
//! top (`steps` are the loop's ticks; `active_steps`, `peer_joins`, `peer_byes`,
//! `states_rejected` and `resets` every user's added up; `peak_f_e`, `peak_x_e` the largest;
//! `packets` every user's packets added up with the endpoint's counters, `security` and the
//! handshakes among them) and one row per user in `users`. A shared VE's report before this
//! shape named the endpoint's counters `udp_dropped_foreign`, `udp_handshakes`, … and its
//! endpoint `network`: they are `packets.dropped_foreign`, `packets.handshakes`, … and
//! `transport` now, and a user's `packets` hold that user's own counters only.

use std::ops::ControlFlow;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use clap::Args;
use serde::Serialize;
use serde_json::{Value, json};
use steadyhand::runtime::{
    EnvironmentNode, EnvironmentNodeConfig, EnvironmentTick, LocalHost, LoopSummary, NodeRecorder,
    PacketReport, RecordingReport, SeatPackets,
};
use steadyhand::transport::Side;
use steadyhand::world::config::WorldConfig;
use steadyhand::{BoundednessRule, ProbeWorld, Scenario, VirtualEnvironment, World};

use super::live::{HandshakeNotices, LiveArgs, Transport, columns, print_table, seconds};
use super::trace::{TraceWriter, user_path};

/// What steps the VE (`--clock`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Clock {
    /// Its own pacer at `--rate`.
    Own,
    /// The device's state packets: one step as each arrives, answered at once (own clock
    /// after 1.5 periods of silence). A single user only.
    Device,
}

#[derive(Debug, Clone, PartialEq, Args)]
pub struct ServeArgs {
    #[command(flatten)]
    pub live: LiveArgs,
    /// Exit when every device that came has ended its session with Bye.
    #[arg(long)]
    pub until_bye: bool,
    /// Use the newest device sample as it is, without smooth playout between arrivals.
    #[arg(long)]
    pub no_smoothing: bool,
    /// What steps the VE: own (its pacer at --rate) | device (each state packet of the
    /// device, answered at once; a single user only).
    #[arg(long, value_enum, default_value = "own")]
    pub clock: Clock,
    /// A shared scenario: open one iceoryx2 service per user (`{service}/user{i}`) beside the
    /// UDP socket or Zenoh session, so devices may come over either.
    #[arg(long)]
    pub with_shm: bool,
    /// Stop (as on SIGTERM) when stdin reaches end of file: the demo holds the other end of
    /// the pipe, so its VE child ends with it however it ends.
    #[arg(long, hide = true)]
    pub exit_on_stdin_eof: bool,
}

impl ServeArgs {
    /// These options as `serve`'s command line (the inverse of parsing them).
    pub fn to_args(&self) -> Vec<String> {
        let mut a = self.live.to_args();
        a.extend(["--clock".to_owned(), self.clock.name().to_owned()]);
        for (on, flag) in [
            (self.until_bye, "--until-bye"),
            (self.no_smoothing, "--no-smoothing"),
            (self.with_shm, "--with-shm"),
            (self.exit_on_stdin_eof, "--exit-on-stdin-eof"),
        ] {
            if on {
                a.push(flag.to_owned());
            }
        }
        a
    }
}

impl Clock {
    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Clock::Own => "own",
            Clock::Device => "device",
        }
    }
}

/// One user's part of the VE's report.
#[derive(Debug, Clone, Serialize)]
pub struct UserReport {
    pub user: usize,
    pub name: String,
    pub steps: u64,
    pub active_steps: u64,
    pub peer_joins: u64,
    pub peer_byes: u64,
    /// Times the user's probe was parked (Bye, seat given up, silence), and of those for
    /// silence.
    pub parked: u64,
    pub parked_silent: u64,
    pub states_rejected: u64,
    pub resets: u64,
    pub peak_f_e: f64,
    pub peak_x_e: f64,
    pub all_finite: bool,
    /// This user's own packets (the endpoint's counters are the report's `packets`).
    pub packets: SeatPackets,
}

/// The VE node's final report (module docs: one shape for one user and many).
#[derive(Debug, Clone, Serialize)]
pub struct ServeReport {
    pub role: &'static str,
    pub transport: super::live::Transport,
    pub compensator: String,
    pub scenario: String,
    /// `probes` (the scenario's walls, a probe per user) or `rigid`.
    pub world: &'static str,
    /// The loop's ticks.
    pub steps: u64,
    /// Every user's active ticks added up.
    pub active_steps: u64,
    pub packets: PacketReport,
    #[serde(rename = "loop")]
    pub loop_timing: LoopSummary,
    /// Largest ‖F_e‖ computed and sent to any user (N).
    pub peak_f_e: f64,
    /// Largest ‖x_e‖ of any user's probe (m).
    pub peak_x_e: f64,
    pub peer_joins: u64,
    pub peer_byes: u64,
    pub states_rejected: u64,
    pub resets: u64,
    pub all_finite: bool,
    /// Everything finite and every probe within the position limit (the VE alone cannot see
    /// the operator force; the device and the demo judge the force ratio).
    pub bounded: bool,
    pub users: Vec<UserReport>,
    /// Datagrams of peers without a seat that were not a Hello (dropped by the VE).
    pub dropped_unseated: u64,
    /// How the loop thread ran: `normal`, `SCHED_FIFO 50, memory locked`, …
    pub realtime: String,
    /// What stepped the VE: `own` (its pacer) or `device` (the device's state packets; the
    /// loop's missed deadlines are then the ticks its own clock made in their absence).
    pub clock: Clock,
    /// With `--clock device`: the steps that answered a state packet of the device (the rest
    /// of `steps`, the loop's missed deadlines, its own clock made while none came). With the
    /// loop's skipped ticks (states those own steps stood in for) and the states never used
    /// (`packets.states_skipped`), the device's steps.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub device_clocked_steps: Option<u64>,
    /// With `--clock device`: the answers to the states an own step stood in for (the last
    /// F_e sent again without a step, one per skipped tick), so that a device that waits for
    /// each answer gets one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replies_repeated: Option<u64>,
    /// How the loop waited for datagrams.
    pub wait: String,
    /// What the world holds at the end (bodies, target, energy books of a rigid world).
    pub bodies: Value,
    /// The MCAP recording, with `--record`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<RecordingReport>,
    /// The CSV traces, with `--trace`.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub traces: Vec<PathBuf>,
}

pub fn run(args: ServeArgs, stop: &AtomicBool) -> Result<(), Box<dyn std::error::Error>> {
    let scenario = args.live.load_scenario()?;
    if args.clock == Clock::Device && scenario.is_shared() {
        return Err(format!(
            "--clock device: `{}` is a shared scene, and a shared VE keeps its own clock (one \
             device cannot set the pace of the others' world)",
            scenario.name
        )
        .into());
    }
    let report = match (&scenario.world, scenario.dof) {
        (Some(WorldConfig::Rigid(_)), _) => {
            let world = steadyhand::physics::RigidWorld::from_scenario(&scenario)?;
            serve::<3, _>(&args, &scenario, world, stop, rigid_summary)?
        }
        (_, 1) => probes::<1>(&args, &scenario, stop)?,
        (_, 2) => probes::<2>(&args, &scenario, stop)?,
        (_, 3) => probes::<3>(&args, &scenario, stop)?,
        (_, 4) => probes::<4>(&args, &scenario, stop)?,
        (_, 5) => probes::<5>(&args, &scenario, stop)?,
        (_, 6) => probes::<6>(&args, &scenario, stop)?,
        (_, n) => return Err(format!("unsupported DOF {n}").into()),
    };
    if args.live.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_table("VE node", &serde_json::to_value(&report)?);
    }
    Ok(())
}

/// The scenario's walls with one probe per user: one user's VE, or K probes among them.
fn probes<const N: usize>(
    args: &ServeArgs,
    scenario: &Scenario,
    stop: &AtomicBool,
) -> Result<ServeReport, Box<dyn std::error::Error>> {
    fn no_bodies<W>(_: &W) -> Value {
        Value::Null
    }
    if scenario.is_shared() {
        let world =
            ProbeWorld::<N>::new(&scenario.environment, scenario.dt, scenario.user_count())?;
        serve::<N, _>(args, scenario, world, stop, no_bodies)
    } else {
        let world = VirtualEnvironment::<N>::new(&scenario.environment, scenario.dt)?;
        serve::<N, _>(args, scenario, world, stop, no_bodies)
    }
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
    summary: impl Fn(&W) -> Value,
) -> Result<ServeReport, Box<dyn std::error::Error>> {
    let duration = seconds("duration", args.live.duration)?;
    let realtime = args.live.enter_realtime()?;
    let config = EnvironmentNodeConfig {
        compensator: args.live.compensator,
        rate_hz: args.live.rate,
        smooth_playout: !args.no_smoothing,
        ..EnvironmentNodeConfig::from_scenario(scenario)?
    };
    let node = EnvironmentNode::new(world, config)?;
    let users = node.users();
    let options = args.live.options(args.with_shm)?;
    let spec = LiveArgs::link_spec(&options, Side::Environment, scenario, None)?;
    let mut host = LocalHost::new_local(node, spec)?;
    host.set_wait(args.live.wait.wait());
    let host_wait = host.wait();
    if let Some(path) = &args.live.record {
        let session = args.live.session_info(&options, Side::Environment, scenario)?;
        let recorder = if scenario.is_shared() {
            let layout = steadyhand::record::SharedLayout::of(scenario);
            NodeRecorder::create_shared(path, &session, &layout)?
        } else {
            NodeRecorder::create(path, &session)?
        };
        host.record(recorder);
    }
    // One CSV per user of a shared scene (`FILE.{name}.csv`), created before the loop so a
    // bad path fails first.
    let names = scenario.user_names();
    let trace_paths: Vec<PathBuf> = match &args.live.trace {
        Some(path) if scenario.is_shared() => names.iter().map(|n| user_path(path, n)).collect(),
        Some(path) => vec![path.clone()],
        None => Vec::new(),
    };
    let mut traces = trace_paths
        .iter()
        .map(|p| TraceWriter::create(p, trace_header(N)))
        .collect::<Result<Vec<_>, _>>()?;
    eprintln!("steadyhand serve: VE up for {} ({}), waiting for devices", who(users), {
        let network = match args.live.transport {
            Transport::Udp if scenario.is_shared() => {
                Some(format!("UDP {}", options.udp_addresses(Side::Environment).0))
            }
            Transport::Udp => Some("UDP".to_owned()),
            Transport::Zenoh => Some(format!("Zenoh steadyhand/{}/*", args.live.zenoh_scene)),
            Transport::Shm => None,
        };
        let shm = (args.live.transport == Transport::Shm || args.with_shm).then(|| {
            if scenario.is_shared() {
                format!("iceoryx2 {}/user{{i}}", args.live.service)
            } else {
                format!("iceoryx2 {}", args.live.service)
            }
        });
        network.into_iter().chain(shm).collect::<Vec<_>>().join(" and ")
    });
    args.live.warn_if_insecure("serve");
    let mut notices = HandshakeNotices::new("--peer-key / --authorized-keys");
    let on_tick = |host: &LocalHost<EnvironmentNode<N, W>>, ticks: &[EnvironmentTick<N>]| {
        // The device is told at once; so is whoever runs the VE.
        notices.update(&host.link_stats());
        for (rec, tick) in traces.iter_mut().zip(ticks) {
            trace_tick(rec, tick);
        }
        if args.until_bye && host.node().peers_left() {
            return ControlFlow::Break(());
        }
        ControlFlow::Continue(())
    };
    let pacer = args.live.pacer()?;
    let run = match args.clock {
        Clock::Own => host.run(pacer, duration, Some(stop), on_tick),
        Clock::Device => host.run_clocked(pacer.period(), duration, Some(stop), on_tick),
    };
    let node = host.node();
    let stats: Vec<_> = (0..users).map(|i| node.stats(i).unwrap_or_default()).collect();
    let dropped_unseated = node.unseated_dropped();
    let bodies = summary(node.world());
    // Say Bye, deliver what the emulator holds and close the recording even after a failure.
    let end = host.elapsed();
    let finished = host.finish(end);
    let loop_timing = run?;
    let finished = finished?;
    for rec in traces {
        rec.finish()?;
    }
    let rule = BoundednessRule::default();
    let rows: Vec<UserReport> = stats
        .iter()
        .enumerate()
        .map(|(i, s)| UserReport {
            user: i,
            name: names.get(i).cloned().unwrap_or_else(|| format!("user{i}")),
            steps: s.steps,
            active_steps: s.active_steps,
            peer_joins: s.peer_joins,
            peer_byes: s.peer_byes,
            parked: s.parked,
            parked_silent: s.parked_silent,
            states_rejected: s.states_rejected,
            resets: s.resets,
            peak_f_e: s.peak_f_e,
            peak_x_e: s.peak_x_e,
            all_finite: s.all_finite,
            packets: finished.seat_packets(i),
        })
        .collect();
    let sum = |f: fn(&UserReport) -> u64| rows.iter().map(f).sum::<u64>();
    let peak = |f: fn(&UserReport) -> f64| rows.iter().map(f).fold(0.0, f64::max);
    let all_finite = rows.iter().all(|u| u.all_finite);
    let peak_x_e = peak(|u| u.peak_x_e);
    let replies_repeated = stats.iter().map(|s| s.replies_repeated).sum();
    Ok(ServeReport {
        role: "ve",
        transport: args.live.transport,
        compensator: args.live.compensator.to_string(),
        scenario: scenario.name.clone(),
        world: scenario.world.as_ref().map_or("probes", |w| w.kind()),
        steps: stats.first().map_or(0, |s| s.steps),
        active_steps: sum(|u| u.active_steps),
        packets: finished.packets(),
        loop_timing,
        peak_f_e: peak(|u| u.peak_f_e),
        peak_x_e,
        peer_joins: sum(|u| u.peer_joins),
        peer_byes: sum(|u| u.peer_byes),
        states_rejected: sum(|u| u.states_rejected),
        resets: sum(|u| u.resets),
        all_finite,
        bounded: all_finite && peak_x_e <= rule.position_limit,
        users: rows,
        dropped_unseated,
        realtime,
        clock: args.clock,
        device_clocked_steps: (args.clock == Clock::Device)
            .then(|| loop_timing.ticks - loop_timing.missed_deadlines),
        replies_repeated: (args.clock == Clock::Device).then_some(replies_repeated),
        wait: host_wait.to_string(),
        bodies,
        recording: finished.recording,
        traces: trace_paths,
    })
}

/// "1 user" / "K users".
fn who(users: usize) -> String {
    if users == 1 { "1 user".to_owned() } else { format!("{users} users") }
}

/// The columns of a VE's `--trace`: node time, then x_mr, ẋ_mr, x_e, ẋ_e and F_e.
pub fn trace_header(dof: usize) -> Vec<String> {
    columns(&["wall"], 1)
        .into_iter()
        .chain(columns(&["x_mr", "v_mr", "x_e", "v_e", "f_e"], dof))
        .collect()
}

/// One row of a VE's `--trace`, for a tick with an active device session.
pub fn trace_tick<const N: usize>(rec: &mut TraceWriter, tick: &EnvironmentTick<N>) {
    if !tick.active {
        return;
    }
    rec.push(
        [tick.now.as_secs_f64()]
            .into_iter()
            .chain(tick.x_mr.iter().copied())
            .chain(tick.v_mr.iter().copied())
            .chain(tick.x_e.iter().copied())
            .chain(tick.v_e.iter().copied())
            .chain(tick.f_e.iter().copied()),
    );
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;
    use crate::cli::live::{Transport, WaitArg, ZenohModeArg};

    #[derive(Debug, Parser)]
    struct Serve {
        #[command(flatten)]
        args: ServeArgs,
    }

    #[test]
    fn serve_options_as_a_command_line_parse_back_to_themselves() {
        let defaults = Serve::try_parse_from(["serve"]).unwrap().args;
        let live = LiveArgs {
            transport: Transport::Zenoh,
            zenoh_mode: ZenohModeArg::Client,
            zenoh_connect: vec!["tcp/127.0.0.1:1".into(), "tcp/127.0.0.1:2".into()],
            zenoh_listen: vec!["tcp/127.0.0.1:3".into()],
            zenoh_scouting: true,
            zenoh_scene: "lab".into(),
            zenoh_user: Some("alice".into()),
            bind: Some("127.0.0.1:9".parse().unwrap()),
            peer: Some("127.0.0.1:10".parse().unwrap()),
            service: "svc".into(),
            rate: 500.0,
            scenario: "fig6".into(),
            delay: Some(0.25),
            profile: None,
            loss: 0.125,
            jitter: 0.0625,
            seed: 42,
            duration: Some(3.5),
            compensator: steadyhand::CompensatorKind::Tdpa,
            json: true,
            trace: Some("t.csv".into()),
            record: Some("r.mcap".into()),
            key: Some("ve".into()),
            peer_key: vec!["a.pub".into(), "b.pub".into()],
            authorized_keys: Some("devices".into()),
            psk: Some("psk".into()),
            insecure: true,
            realtime: Some(7),
            cpu: Some(1),
            wait: WaitArg::Block,
        };
        let all = ServeArgs {
            live,
            until_bye: true,
            no_smoothing: true,
            clock: Clock::Device,
            with_shm: true,
            exit_on_stdin_eof: true,
        };
        for args in [
            defaults.clone(),
            all.clone(),
            ServeArgs {
                live: LiveArgs {
                    delay: None,
                    profile: Some("fig5-both".into()),
                    ..all.live.clone()
                },
                ..all
            },
        ] {
            let line = std::iter::once("serve".to_owned()).chain(args.to_args());
            let parsed = Serve::try_parse_from(line).unwrap().args;
            assert_eq!(parsed, args);
        }
    }
}
