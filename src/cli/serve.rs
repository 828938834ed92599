//! `steadyhand serve`: the VE node — the compensator's VE half and the scenario's virtual
//! environment — answering a device node over a real link.

use std::ops::ControlFlow;
use std::sync::atomic::AtomicBool;

use clap::Args;
use serde::Serialize;
use steadyhand::runtime::{
    EnvironmentNode, EnvironmentNodeConfig, EnvironmentTick, LocalHost, LoopSummary, NodeRecorder,
    RecordingReport,
};
use steadyhand::{BoundednessRule, Scenario, VirtualEnvironment};

use super::live::{HandshakeNotices, LiveArgs, PacketReport, Role, columns, print_table, seconds};
use super::trace::TraceWriter;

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

#[derive(Debug, Clone, Args)]
pub struct ServeArgs {
    #[command(flatten)]
    pub live: LiveArgs,
    /// Exit when the device ends its session with Bye (a shared VE: when every user who came
    /// has).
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
    /// UDP socket, so devices may come over either.
    #[arg(long)]
    pub with_shm: bool,
    /// Stop (as on SIGTERM) when stdin reaches end of file: the demo holds the other end of
    /// the pipe, so its VE child ends with it however it ends.
    #[arg(long, hide = true)]
    pub exit_on_stdin_eof: bool,
}

/// The VE node's final report.
#[derive(Debug, Clone, Serialize)]
pub struct ServeReport {
    pub role: &'static str,
    pub transport: super::live::Transport,
    pub compensator: String,
    pub scenario: String,
    pub steps: u64,
    pub active_steps: u64,
    pub packets: PacketReport,
    #[serde(rename = "loop")]
    pub loop_timing: LoopSummary,
    /// Largest ‖F_e‖ computed and sent (N).
    pub peak_f_e: f64,
    /// Largest ‖x_e‖ (m).
    pub peak_x_e: f64,
    pub peer_joins: u64,
    pub peer_byes: u64,
    pub states_rejected: u64,
    pub resets: u64,
    pub all_finite: bool,
    /// Everything finite and the probe within the position limit (the VE alone cannot see
    /// the operator force; the device and the demo judge the force ratio).
    pub bounded: bool,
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
    /// The MCAP recording, with `--record`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<RecordingReport>,
}

pub fn run(args: ServeArgs, stop: &AtomicBool) -> Result<(), Box<dyn std::error::Error>> {
    let scenario = args.live.load_scenario()?;
    if scenario.is_shared() {
        return super::serve_shared::run(&args, &scenario, stop);
    }
    let report = match scenario.dof {
        1 => serve::<1>(&args, &scenario, stop),
        2 => serve::<2>(&args, &scenario, stop),
        3 => serve::<3>(&args, &scenario, stop),
        4 => serve::<4>(&args, &scenario, stop),
        5 => serve::<5>(&args, &scenario, stop),
        6 => serve::<6>(&args, &scenario, stop),
        n => Err(format!("unsupported DOF {n}").into()),
    }?;
    if args.live.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_table("VE node", &serde_json::to_value(&report)?);
    }
    Ok(())
}

fn serve<const N: usize>(
    args: &ServeArgs,
    scenario: &Scenario,
    stop: &AtomicBool,
) -> Result<ServeReport, Box<dyn std::error::Error>> {
    let duration = seconds("duration", args.live.duration)?;
    let realtime = args.live.enter_realtime()?;
    let config = EnvironmentNodeConfig {
        compensator: args.live.compensator,
        rate_hz: args.live.rate,
        smooth_playout: !args.no_smoothing,
        ..EnvironmentNodeConfig::from_scenario(scenario)
    };
    let world = VirtualEnvironment::<N>::new(&scenario.environment, scenario.dt)?;
    let node = EnvironmentNode::new(world, config)?;
    let mut host =
        LocalHost::new_local(node, args.live.link_spec(Role::Environment, scenario, None)?)?;
    host.set_wait(args.live.wait.wait());
    let host_wait = host.wait();
    if let Some(path) = &args.live.record {
        host.record(NodeRecorder::create(path, &args.live.session_info("ve", scenario)?)?);
    }
    eprintln!("steadyhand serve: VE node up ({:?}), waiting for a device", args.live.transport);
    args.live.warn_if_insecure("serve");

    let mut rec = TraceWriter::create_if(args.live.trace.as_deref(), trace_header(N))?;
    let mut notices = HandshakeNotices::new("--peer-key");
    let on_tick = |host: &LocalHost<_>, tick: &EnvironmentTick<N>| {
        let node: &EnvironmentNode<N> = host.node();
        if let Some(rec) = rec.as_mut() {
            trace_tick(rec, tick);
        }
        // The device is told at once; so is whoever runs the VE.
        notices.update(&host.link_stats());
        if args.until_bye && node.peer_left() {
            return ControlFlow::Break(());
        }
        ControlFlow::Continue(())
    };
    let pacer = args.live.pacer()?;
    let run = match args.clock {
        Clock::Own => host.run(pacer, duration, Some(stop), on_tick),
        Clock::Device => host.run_clocked(pacer.period(), duration, Some(stop), on_tick),
    };
    let stats = host.node().stats();
    // Say Bye, deliver what the emulator holds and close the recording even after a failure.
    let end = host.elapsed();
    let finished = host.finish(end);
    let summary = run?;
    let finished = finished?;
    TraceWriter::finish_if(rec)?;
    let rule = BoundednessRule::default();
    Ok(ServeReport {
        role: "ve",
        transport: args.live.transport,
        compensator: args.live.compensator.to_string(),
        scenario: scenario.name.clone(),
        steps: stats.steps,
        active_steps: stats.active_steps,
        packets: PacketReport::new(
            finished.endpoint,
            finished.link,
            finished.emulator,
            args.live.protection(),
        ),
        loop_timing: summary,
        peak_f_e: stats.peak_f_e,
        peak_x_e: stats.peak_x_e,
        peer_joins: stats.peer_joins,
        peer_byes: stats.peer_byes,
        states_rejected: stats.states_rejected,
        resets: stats.resets,
        all_finite: stats.all_finite,
        bounded: stats.all_finite && stats.peak_x_e <= rule.position_limit,
        realtime,
        clock: args.clock,
        device_clocked_steps: (args.clock == Clock::Device)
            .then(|| summary.ticks - summary.missed_deadlines),
        replies_repeated: (args.clock == Clock::Device).then_some(stats.replies_repeated),
        wait: host_wait.to_string(),
        recording: finished.recording,
    })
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
