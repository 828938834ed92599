//! `steadyhand device`: a simulated haptic device node (the scenario's plant pushed by its
//! operator) with the compensator's device half, against a VE node over a real link.

use std::net::UdpSocket;
use std::ops::ControlFlow;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use clap::Args;
use indicatif::ProgressBar;
use serde::Serialize;
use steadyhand::runtime::{
    DeviceNode, DeviceNodeConfig, DeviceSpec, LinkState, LoopSummary, RttSummary, SimulatedDevice,
    WatchdogConfig, pacer, session,
};
use steadyhand::{BoundednessRule, MAX_DOF, Scenario};

use super::args;
use super::live::{LiveArgs, PacketReport, Role, columns, print_table, seconds};
use super::trace::TraceWriter;
use steadyhand::runtime::recording::{NodeRecorder, RecordingReport};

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
}

/// The device node's final report.
#[derive(Debug, Clone, Serialize)]
pub struct DeviceReport {
    pub role: &'static str,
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
    pub all_finite: bool,
    pub bounded: bool,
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
    let scenario = args.live.scenario()?;
    match scenario.dof {
        1 => session::<1>(args, &scenario, udp, progress, stop),
        2 => session::<2>(args, &scenario, udp, progress, stop),
        3 => session::<3>(args, &scenario, udp, progress, stop),
        4 => session::<4>(args, &scenario, udp, progress, stop),
        5 => session::<5>(args, &scenario, udp, progress, stop),
        6 => session::<6>(args, &scenario, udp, progress, stop),
        n => Err(format!("unsupported DOF {n}").into()),
    }
}

fn session<const N: usize>(
    args: &DeviceArgs,
    scenario: &Scenario,
    udp: Option<UdpSocket>,
    progress: Option<&ProgressBar>,
    stop: &AtomicBool,
) -> Result<DeviceReport, Box<dyn std::error::Error>> {
    let duration = seconds("duration", args.live.duration)?;
    let wait = seconds("wait-for-peer", Some(args.wait_for_peer))?.unwrap_or_default();
    let spec =
        DeviceSpec { max_force: args.max_force, max_stiffness: 1e4, workspace: [0.5; MAX_DOF] };
    let device = SimulatedDevice::<N>::new(scenario, spec)?;
    let mut recorder = match &args.live.record {
        Some(path) => {
            Some(NodeRecorder::create(path, &args.live.session_info("device", scenario)?)?)
        }
        None => None,
    };
    let (endpoint, emulator) =
        args.live.endpoint(Role::Device, scenario, udp, recorder.as_ref())?;
    let config = DeviceNodeConfig {
        compensator: args.live.compensator,
        params: scenario.compensator_params(),
        dt: scenario.dt,
        rate_hz: args.live.rate,
        session_id: session::new_session_id(),
        watchdog: WatchdogConfig {
            timeout: Duration::from_millis(args.watchdog_timeout_ms),
            ramp: Duration::from_millis(args.watchdog_ramp_ms),
        },
        max_plausible_force: 100.0 * args.max_force,
    };
    let mut node = DeviceNode::new(device, endpoint, config)?;
    let header = columns(&["t", "wall"], 1)
        .into_iter()
        .chain(columns(&["f_h", "x_m", "v_m", "x_h", "v_h", "f_e_recv", "force"], N))
        .chain(columns(&["gain", "link"], 1))
        .collect();
    let mut rec = TraceWriter::create_if(args.live.trace.as_deref(), header)?;

    // Hello until the VE answers, so the operator does not start pushing into nothing.
    let clock = Instant::now();
    loop {
        let now = clock.elapsed();
        if let Some(r) = &recorder {
            r.set_time(now);
        }
        if node.handshake(now)? {
            break;
        }
        if clock.elapsed() > wait {
            return Err(format!("no VE answered within {:.1} s", wait.as_secs_f64()).into());
        }
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            return Err("interrupted while waiting for the VE".into());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let offset = clock.elapsed();
    let (mut peak_recv, mut peak_force, mut peak_f_h, mut peak_x) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut all_finite = true;
    let mut failure = None;
    let mut last_progress = Duration::ZERO;
    let summary = pacer::run(args.live.rate, duration, Some(stop), |now| {
        let t = node.device().time();
        let started = recorder.as_mut().map(|r| r.begin_tick(offset + now));
        let tick = match node.step(offset + now) {
            Ok(tick) => tick,
            Err(e) => {
                failure = Some(e);
                return ControlFlow::Break(());
            }
        };
        let f_h = *node.device().operator_force();
        peak_recv = peak_recv.max(tick.feedback.norm());
        peak_force = peak_force.max(tick.force.norm());
        peak_f_h = peak_f_h.max(f_h.norm());
        peak_x = peak_x.max(tick.x_m.norm());
        all_finite &= tick.x_m.iter().chain(tick.feedback.iter()).all(|v| v.is_finite());
        if let (Some(r), Some(started)) = (recorder.as_mut(), started) {
            r.device_tick(started, t, &tick, &f_h, emulator.delay_now(), &node, emulator.stats());
        }
        if let Some(rec) = rec.as_mut() {
            let link = match tick.link {
                LinkState::Waiting => 0.0,
                LinkState::Connected => 1.0,
                LinkState::Lost => 2.0,
            };
            rec.push(
                [t, (offset + now).as_secs_f64()]
                    .into_iter()
                    .chain(f_h.iter().copied())
                    .chain(tick.x_m.iter().copied())
                    .chain(tick.v_m.iter().copied())
                    .chain(tick.x_h.iter().copied())
                    .chain(tick.v_h.iter().copied())
                    .chain(tick.feedback.iter().copied())
                    .chain(tick.force.iter().copied())
                    .chain([tick.gain, link]),
            );
        }
        if let Some(bar) = progress
            && now - last_progress >= Duration::from_millis(100)
        {
            last_progress = now;
            bar.set_position(now.as_millis() as u64);
            bar.set_message(format!(
                "x_m {:+.3} m  F_e {:+.3} N  link {:?}",
                tick.x_m[0], tick.feedback[0], tick.link
            ));
        }
        ControlFlow::Continue(())
    })?;
    let end = clock.elapsed();
    if let Some(r) = &recorder {
        r.set_time(end);
    }
    node.finish(end)?;
    emulator.drain();
    let recording = match recorder {
        Some(r) => {
            r.link(node.endpoint_stats(), node.link_stats(), emulator.stats(), Some(node.rtt()));
            Some(r.finish()?)
        }
        None => None,
    };
    if let Some(e) = failure {
        return Err(e.into());
    }
    TraceWriter::finish_if(rec)?;
    let stats = node.stats();
    let rule = BoundednessRule::default();
    Ok(DeviceReport {
        role: "device",
        transport: args.live.transport,
        compensator: args.live.compensator.to_string(),
        scenario: scenario.name.clone(),
        steps: stats.steps,
        packets: PacketReport::new(node.endpoint_stats(), node.link_stats(), emulator.stats()),
        rtt: node.rtt(),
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
        all_finite,
        bounded: rule.judge(all_finite, peak_recv, peak_f_h, peak_x),
        recording,
    })
}
