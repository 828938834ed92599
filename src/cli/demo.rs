//! `steadyhand demo`: a live networked session on this machine. Starts `steadyhand serve` as
//! a child process, runs simulated devices against it through the network emulator and prints
//! one table for every end: one device against one user's VE (the paper's fig5-both
//! time-varying delays by default), or, with `--users K` and a shared scenario, K devices, each
//! with their own delays, against one shared VE. `--record FILE.mcap` records the VE to
//! `FILE.ve.mcap` and the device to `FILE.mcap` (user i's of a shared scene to
//! `FILE.{name}.mcap`).
//!
//! The JSON report (`--json`) has one shape for one device and for many: the session's keys at
//! the top (`ve_steps`, `ve_packets`, `ve_loop`, …, `security`, `handshakes`, `bodies`,
//! `bounded`, `recordings` with `ve` and `devices`) and one row per device in `users`
//! (`steps`, `device_packets`, `rtt_ms`, `ticks_answered`, `device_loop`, the peaks, its own
//! `bounded`). A one-device report before this shape had the device's keys at the top and its
//! recording as `recordings.device`: they are `users[0].steps`, … and `recordings.devices[0]`
//! now.

use std::io::Read;
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{Value, json};
use steadyhand::{BoundednessRule, CompensatorKind};

use super::args;
use super::device::{DeviceArgs, DeviceReport, run_session};
use super::live::{LiveArgs, Transport};
use super::serve::{Clock, ServeArgs};
use super::sim::parse_compensator;
use super::trace::user_path;
use steadyhand::transport::keys::{public_key_path, write_key_pair};
use steadyhand::world::config::WorldConfig;

#[derive(Debug, Clone, Args)]
pub struct DemoArgs {
    /// Transport: udp (127.0.0.1) | shm (iceoryx2).
    #[arg(long, value_enum, default_value = "udp")]
    pub transport: Transport,
    /// Scenario for device, model, operator and VE (preset or TOML file).
    #[arg(long, default_value = "fig4")]
    pub scenario: String,
    /// Scenario whose delays the emulator applies (τ1 device → VE, τ2 VE → device).
    #[arg(long, default_value = "fig5-both")]
    profile: String,
    /// Constant delay in both directions instead of the profile (s).
    #[arg(long, value_name = "S", value_parser = args::one_way_delay)]
    pub delay: Option<f64>,
    /// Session length (s).
    #[arg(long, value_name = "S", default_value_t = 10.0, value_parser = args::demo_duration)]
    pub duration: f64,
    /// Compensator: none | smith | wave | tdpa | mmsp.
    #[arg(long, default_value = "mmsp", value_parser = parse_compensator)]
    pub compensator: CompensatorKind,
    /// Loop rate of both nodes (Hz).
    #[arg(long, default_value_t = 1000.0, value_parser = args::rate)]
    rate: f64,
    /// Loss probability in each direction.
    #[arg(long, default_value_t = 0.0, value_parser = args::loss)]
    loss: f64,
    /// Jitter: extra delay uniform in [0, J] s in each direction.
    #[arg(long, value_name = "J", default_value_t = 0.0, value_parser = args::jitter)]
    jitter: f64,
    /// Emulator seed.
    #[arg(long, default_value_t = 1, value_parser = args::seed)]
    seed: u64,
    /// Print the final table as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Record both nodes to MCAP: the device to FILE.mcap, the VE to FILE.ve.mcap next to it
    /// (with --users, user i's device to FILE.{name}.mcap).
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// A shared scenario (e.g. `--scenario shared-push`): run this many of its users, each
    /// a device with their own delays, against one shared VE.
    #[arg(long, value_name = "K")]
    pub users: Option<usize>,
    /// Clear-text UDP between the demo's processes (debugging only). By default the demo
    /// makes throwaway keys for the VE and each device and the session is authenticated.
    #[arg(long)]
    pub insecure: bool,
    /// Run both nodes' loop threads in real time: SCHED_FIFO at PRIORITY (1–99; 50 without a
    /// value), memory locked. An error if the system refuses.
    #[arg(long, value_name = "PRIORITY", num_args = 0..=1, require_equals = true,
          default_missing_value = "50", value_parser = args::realtime_priority)]
    pub realtime: Option<u8>,
    /// Pin the device's loop to CPU N and the VE's to the next one (CPU 0 after the last).
    #[arg(long, value_name = "N")]
    pub cpu: Option<usize>,
    /// What steps the VE: own (its pacer) | device (each of the device's state packets,
    /// answered at once).
    #[arg(long, value_enum, default_value = "own")]
    pub clock: super::serve::Clock,
    /// How both loops wait for datagrams: spin | block | spin-then-block.
    #[arg(long, value_enum, default_value = "spin-then-block")]
    pub wait: super::live::WaitArg,
}

/// Throwaway key pairs for the demo's processes, in a folder only this user may enter,
/// removed when the demo ends.
pub struct DemoKeys {
    dir: PathBuf,
}

impl DemoKeys {
    /// A fresh folder for the demo's keys.
    pub fn new() -> Result<Self, Box<dyn std::error::Error>> {
        let dir = std::env::temp_dir().join(format!("steadyhand-demo-keys-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut builder = std::fs::DirBuilder::new();
        #[cfg(unix)]
        {
            use std::os::unix::fs::DirBuilderExt;
            builder.mode(0o700);
        }
        builder.create(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
        Ok(Self { dir })
    }

    /// Writes the pair `name` (private key `name`, public `name.pub`); returns the private
    /// key's path and the public key's.
    pub fn pair(&self, name: &str) -> Result<(PathBuf, String), String> {
        let private = self.dir.join(name);
        write_key_pair(&private)?;
        Ok((private.clone(), public_key_path(&private).to_string_lossy().into_owned()))
    }
}

impl Drop for DemoKeys {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Keys for the VE `ve` and its devices `devices` (one pair each, the VE authorising every
/// device), unless the demo runs insecure or over shared memory; `None` then.
pub fn demo_keys(
    args: &DemoArgs,
    ve: &mut LiveArgs,
    devices: &mut [&mut LiveArgs],
) -> Result<Option<DemoKeys>, Box<dyn std::error::Error>> {
    // iceoryx2 stays on this machine; UDP and Zenoh are sealed.
    if args.insecure || args.transport == Transport::Shm {
        return Ok(None);
    }
    let keys = DemoKeys::new()?;
    let (ve_private, ve_public) = keys.pair("ve")?;
    for (i, device) in devices.iter_mut().enumerate() {
        let (private, public) = keys.pair(&format!("device{i}"))?;
        device.key = Some(private);
        device.peer_key = vec![ve_public.clone()];
        ve.peer_key.push(public);
    }
    ve.key = Some(ve_private);
    Ok(Some(keys))
}

/// Where the VE node's recording goes when the device records to `device`: `run.mcap` →
/// `run.ve.mcap`.
pub fn ve_recording_path(device: &Path) -> PathBuf {
    let stem = device.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    device.with_file_name(format!("{stem}.ve.mcap"))
}

impl DemoArgs {
    pub fn live(
        &self,
        peer: Option<SocketAddr>,
        bind: Option<SocketAddr>,
        service: &str,
    ) -> LiveArgs {
        LiveArgs {
            transport: self.transport,
            zenoh_mode: super::live::ZenohModeArg::Peer,
            zenoh_connect: Vec::new(),
            zenoh_listen: Vec::new(),
            zenoh_scouting: false,
            zenoh_scene: format!("demo-{}", std::process::id()),
            zenoh_user: None,
            bind,
            peer,
            service: service.to_owned(),
            rate: self.rate,
            scenario: self.scenario.clone(),
            delay: self.delay,
            profile: if self.delay.is_some() { None } else { Some(self.profile.clone()) },
            loss: self.loss,
            jitter: self.jitter,
            seed: self.seed,
            duration: Some(self.duration),
            compensator: self.compensator,
            json: true,
            trace: None,
            record: None,
            key: None,
            peer_key: Vec::new(),
            authorized_keys: None,
            psk: None,
            insecure: self.insecure,
            realtime: self.realtime,
            cpu: self.cpu,
            wait: self.wait,
        }
    }
}

/// The VE child's command line: `serve` with the VE's options `live` as they are
/// (`LiveArgs::to_args`, the inverse of parsing them), outliving the devices by a margin and
/// ending at their Byes or with the demo.
pub fn serve_command(
    args: &DemoArgs,
    live: &LiveArgs,
) -> Result<Command, Box<dyn std::error::Error>> {
    let serve = ServeArgs {
        live: LiveArgs {
            // Its own random stream.
            seed: live.seed + 1,
            // Outlive the devices by a margin; --until-bye ends it as soon as they are done.
            duration: Some(args.duration + 30.0),
            json: true,
            record: args.record.as_deref().map(ve_recording_path),
            ..live.clone()
        },
        until_bye: true,
        no_smoothing: false,
        clock: args.clock,
        with_shm: false,
        exit_on_stdin_eof: true,
    };
    let mut cmd = Command::new(std::env::current_exe()?);
    cmd.arg("serve").args(serve.to_args());
    // The child's stdin is a pipe only this process holds: it reaches EOF when the demo ends,
    // however it ends, and the child then stops (`--exit-on-stdin-eof`). On Linux the kernel
    // also sends it SIGTERM when the demo dies.
    cmd.stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped());
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::process::CommandExt;
        let parent = std::process::id() as libc::pid_t;
        // SAFETY: prctl and getppid are async-signal-safe; nothing here allocates.
        unsafe {
            cmd.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                // The demo died before prctl took effect: do not start an orphan.
                if libc::getppid() != parent {
                    return Err(std::io::Error::other("the demo exited"));
                }
                Ok(())
            });
        }
    }
    Ok(cmd)
}

/// A Zenoh endpoint on a loopback TCP port that was free a moment ago.
pub fn free_zenoh_endpoint() -> Result<String, Box<dyn std::error::Error>> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    Ok(format!("tcp/127.0.0.1:{port}"))
}

/// Waits for the child up to `timeout`, then kills it; returns its stdout and stderr.
pub fn collect(mut child: Child, timeout: Duration) -> (bool, String, String) {
    let start = Instant::now();
    let exited = loop {
        match child.try_wait() {
            Ok(Some(status)) => break status.success(),
            Ok(None) if start.elapsed() < timeout => std::thread::sleep(Duration::from_millis(20)),
            _ => {
                let _ = child.kill();
                let _ = child.wait();
                break false;
            }
        }
    };
    let (mut out, mut err) = (String::new(), String::new());
    if let Some(mut s) = child.stdout.take() {
        let _ = s.read_to_string(&mut out);
    }
    if let Some(mut s) = child.stderr.take() {
        let _ = s.read_to_string(&mut err);
    }
    (exited, out, err)
}

/// The devices a demo runs: one for a single-user scenario, `--users K` of a shared one (the
/// users' names), and whether they are a shared scene's.
fn demo_users(args: &DemoArgs) -> Result<(steadyhand::Scenario, Vec<String>), String> {
    let scenario = super::load_scenario(&args.scenario).map_err(|e| e.to_string())?;
    let names = scenario.user_names();
    let Some(users) = args.users else {
        return Ok((scenario, names.into_iter().take(1).collect()));
    };
    if !scenario.is_shared() {
        return Err(format!(
            "--users: `{}` is a single-user scenario (try --scenario shared-push)",
            scenario.name
        ));
    }
    if users == 0 || users > names.len() {
        return Err(format!(
            "--users {users}: `{}` has {} users (1..={})",
            scenario.name,
            names.len(),
            names.len()
        ));
    }
    Ok((scenario, names.into_iter().take(users).collect()))
}

pub fn run(args: DemoArgs, stop: &AtomicBool) -> Result<(), Box<dyn std::error::Error>> {
    let (scenario, names) = demo_users(&args)?;
    let shared = scenario.is_shared();
    if args.clock == Clock::Device && shared {
        return Err("--clock device: a shared VE keeps its own clock (one device cannot set \
                    the pace of the others' world)"
            .into());
    }
    if let Some(path) = &args.record
        && shared
        && names.iter().any(|n| n == "ve")
    {
        return Err(format!(
            "--record: a user named `ve` would write over the VE's recording {}",
            ve_recording_path(path).display()
        )
        .into());
    }
    let service = format!("steadyhand-demo-{}", std::process::id());
    // UDP: bind the devices' sockets first (their addresses are known), reserve a port for the
    // VE. One user's VE is connected to its device; a shared one serves every address.
    let (sockets, serve_addr) = match args.transport {
        Transport::Udp => {
            let sockets = names
                .iter()
                .map(|_| UdpSocket::bind("127.0.0.1:0"))
                .collect::<Result<Vec<_>, _>>()?;
            (
                sockets.into_iter().map(Some).collect(),
                Some(UdpSocket::bind("127.0.0.1:0")?.local_addr()?),
            )
        }
        Transport::Shm | Transport::Zenoh => (names.iter().map(|_| None).collect::<Vec<_>>(), None),
    };
    let device_addr = |i: usize| -> Option<SocketAddr> {
        sockets
            .get(i)
            .and_then(|s: &Option<UdpSocket>| s.as_ref())
            .and_then(|s| s.local_addr().ok())
    };
    let mut serve_live =
        args.live((!shared).then(|| device_addr(0)).flatten(), serve_addr, &service);
    let mut lives: Vec<LiveArgs> =
        (0..names.len()).map(|i| args.live(serve_addr, device_addr(i), &service)).collect();
    if shared {
        // Each user's own delays.
        serve_live.profile = None;
        for live in &mut lives {
            live.profile = None;
        }
    }
    if args.transport == Transport::Zenoh {
        // The VE listens on a loopback port that was free a moment ago; the devices connect.
        let endpoint = free_zenoh_endpoint()?;
        serve_live.zenoh_listen = vec![endpoint.clone()];
        for live in &mut lives {
            live.zenoh_connect = vec![endpoint.clone()];
        }
    }
    let cpus = std::thread::available_parallelism().map_or(1, usize::from);
    serve_live.cpu = args.cpu.map(|cpu| (cpu + 1) % cpus.max(cpu + 1));
    for (i, live) in lives.iter_mut().enumerate() {
        live.record = args.record.as_deref().map(|p| match shared {
            true => user_path(p, &names[i]),
            false => p.to_owned(),
        });
    }
    // Removed when the demo ends (after every process read them).
    let _keys = demo_keys(&args, &mut serve_live, &mut lives.iter_mut().collect::<Vec<_>>())?;
    // The first device's loop is this thread: a system that refuses real time says so
    // before the VE starts (the VE then asks for the same on its own).
    lives[0].enter_realtime()?;
    let mut child = serve_command(&args, &serve_live)?.spawn()?;

    let bar = ProgressBar::new((args.duration * 1000.0) as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} {elapsed_precise} [{bar:30}] {pos}/{len} ms  {msg}",
        )?
        .progress_chars("=> "),
    );
    let device_args = |i: usize, live: LiveArgs| DeviceArgs {
        live,
        max_force: 20.0,
        watchdog_timeout_ms: 100,
        watchdog_ramp_ms: 200,
        wait_for_peer: 15.0,
        user: shared.then_some(i as u16),
        session_id: None,
    };
    let mut jobs: Vec<(DeviceArgs, Option<UdpSocket>)> = lives
        .into_iter()
        .zip(sockets)
        .enumerate()
        .map(|(i, (live, socket))| (device_args(i, live), socket))
        .collect();
    let (first, socket) = jobs.remove(0);
    let devices: Vec<Result<DeviceReport, String>> = std::thread::scope(|scope| {
        let others: Vec<_> = jobs
            .into_iter()
            .map(|(args, socket)| {
                scope.spawn(move || {
                    run_session(&args, socket, None, stop).map_err(|e| e.to_string())
                })
            })
            .collect();
        let mut all =
            vec![run_session(&first, socket, Some(&bar), stop).map_err(|e| e.to_string())];
        all.extend(others.into_iter().map(|h| h.join().unwrap_or_else(|_| Err("panicked".into()))));
        all
    });
    bar.finish_and_clear();
    if devices.iter().any(Result::is_err) || stop.load(std::sync::atomic::Ordering::Relaxed) {
        // Interrupted or failed: the VE need not wait for a Bye; closing its stdin stops it.
        drop(child.stdin.take());
    }
    let (ok, out, err) = collect(child, Duration::from_secs(40));
    let mut reports = Vec::with_capacity(devices.len());
    for (i, d) in devices.into_iter().enumerate() {
        let who = if shared { format!("user {i}'s device") } else { "device".to_owned() };
        reports.push(d.map_err(|e| format!("{who} session failed: {e}\nVE output: {err}"))?);
    }
    let ve: Value = serde_json::from_str(out.trim())
        .map_err(|e| format!("VE node gave no report (exit ok: {ok}): {e}\n{err}"))?;
    let report = demo_report(&args, &scenario, &names, &reports, &ve)?;
    if args.json {
        println!("{report}");
    } else {
        print_report(&args, &report);
    }
    Ok(())
}

/// The demo's JSON report: the session's at the top, one row per device in `users`.
fn demo_report(
    args: &DemoArgs,
    scenario: &steadyhand::Scenario,
    names: &[String],
    devices: &[DeviceReport],
    ve: &Value,
) -> Result<Value, Box<dyn std::error::Error>> {
    let rule = BoundednessRule::default();
    let user_scenarios = scenario.user_scenarios()?;
    let rows: Vec<Value> = devices
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let ve_user = &ve["users"][i];
            let peak_f_e = ve_user["peak_f_e"].as_f64().unwrap_or(f64::NAN);
            let peak_x_e = ve_user["peak_x_e"].as_f64().unwrap_or(f64::NAN);
            let finite = d.all_finite && ve_user["all_finite"].as_bool().unwrap_or(false);
            let delays = &user_scenarios[i].delays;
            json!({
                "user": i,
                "name": names[i],
                "round_trip_s": delays.tau1.at(0.0) + delays.tau2.at(0.0),
                "steps": d.steps,
                "device_packets": d.packets,
                "rtt_ms": d.rtt,
                "ticks_answered": d.ticks_answered,
                "device_loop": d.loop_timing,
                "peak_f_e": peak_f_e,
                "peak_f_h": d.peak_f_h,
                "peak_force": d.peak_force,
                "peak_x_m": d.peak_x_m,
                "link_events": d.link_events,
                "device_realtime": d.realtime,
                "bounded": rule.judge(
                    finite,
                    peak_f_e.max(d.peak_f_e_recv),
                    d.peak_f_h,
                    d.peak_x_m.max(peak_x_e),
                ),
            })
        })
        .collect();
    let bounded = rows.iter().all(|r| r["bounded"] == true) && ve["bounded"] == true;
    let devices_recorded: Vec<Value> = devices.iter().map(|d| json!(d.recording)).collect();
    let mut report = json!({
        "transport": args.transport,
        "scenario": scenario.name,
        "world": scenario.world.as_ref().map_or("probes", |w| w.kind()),
        "compensator": args.compensator.name(),
        "delays": match (args.delay, scenario.is_shared()) {
            (Some(d), _) => format!("constant {d} s"),
            (None, true) => "each user's own".to_owned(),
            (None, false) => args.profile.clone(),
        },
        "users": rows,
        "ve_steps": ve["steps"],
        "ve_packets": ve["packets"],
        "ve_users": ve["users"],
        "ve_loop": ve["loop"],
        "ve_realtime": ve["realtime"],
        "ve_clock": ve["clock"],
        "ve_device_clocked_steps": ve["device_clocked_steps"],
        "ve_replies_repeated": ve["replies_repeated"],
        "wait": devices.first().map(|d| d.wait.clone()),
        "security": ve["packets"]["security"],
        "handshakes": ve["packets"]["handshakes"],
        "bodies": world_row(scenario, &ve["bodies"]),
        "bounded": bounded,
    });
    if args.record.is_some() {
        report["recordings"] = json!({ "ve": ve["recording"], "devices": devices_recorded });
    }
    Ok(report)
}

/// Each body's displacement from where the scenario put it, and the world's energy books.
fn world_row(scenario: &steadyhand::Scenario, bodies: &Value) -> Value {
    let Some(WorldConfig::Rigid(rigid)) = &scenario.world else { return Value::Null };
    let moved: Vec<Value> = rigid
        .bodies
        .iter()
        .filter_map(|b| {
            let end = bodies["bodies"].as_array()?.iter().find(|v| v["name"] == b.name.as_str())?;
            let p: Vec<f64> =
                end["position"].as_array()?.iter().filter_map(Value::as_f64).collect();
            let d: Vec<f64> = p.iter().zip(&b.position).map(|(a, b)| a - b).collect();
            Some(json!({ "name": b.name, "position": p, "displacement": d }))
        })
        .collect();
    json!({
        "bodies": moved,
        "target_distance": bodies["target_distance"],
        "energy_entered": bodies["energy_entered"],
        "energy_stored": bodies["energy_stored"],
        "energy_generated_max": bodies["energy_generated_max"],
        "energy_burst_max": bodies["energy_burst_max"],
    })
}

/// The human-readable table of the demo's JSON report: one block per device (with the VE's
/// side of its packets), then the VE, the world and the verdict.
fn print_report(args: &DemoArgs, r: &Value) {
    let n = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    // `Value`'s Display ignores width, so pad its text.
    let t = |v: &Value| v.to_string();
    let users = r["users"].as_array().map_or(&[][..], Vec::as_slice);
    let world = match r["world"].as_str() {
        Some(w) if users.len() > 1 || w == "rigid" => format!(" ({w} world)"),
        _ => String::new(),
    };
    println!(
        "steadyhand demo · {} over {:?} · scenario {}{world} · {} · delays {} · {} s",
        args.compensator,
        args.transport,
        args.scenario,
        if users.len() == 1 { "1 device".to_owned() } else { format!("{} devices", users.len()) },
        r["delays"].as_str().unwrap_or(""),
        args.duration
    );
    for (i, u) in users.iter().enumerate() {
        // One user's VE reports that user's packets and its endpoint's together; a shared
        // one each user's own, and the endpoint's once.
        let (dev, ve_link) = (&u["device_packets"], &r["ve_packets"]);
        let ve = if users.len() == 1 { ve_link } else { &r["ve_users"][i]["packets"] };
        if users.len() > 1 {
            println!(
                "  user {i} ({}) · round trip {:.0} ms",
                u["name"].as_str().unwrap_or(""),
                n(&u["round_trip_s"]) * 1000.0
            );
        }
        println!(
            "  steps                    device {:>8}    VE {:>8}",
            t(&u["steps"]),
            t(&r["ve_steps"])
        );
        println!("  packets                  device → VE      VE → device");
        let row = |label: &str, key: &str| {
            println!("    {label:<22} {:>11} {:>16}", t(&dev[key]), t(&ve[key]));
        };
        row("sent", "sent");
        println!(
            "    {:<22} {:>11} {:>16}",
            "received by the peer",
            t(&ve["received"]),
            t(&dev["received"])
        );
        row("lost (emulated)", "emulated_lost");
        row("reordered (emulated)", "emulated_reordered");
        println!("  dropped on receipt       at device        at VE");
        println!(
            "    {:<22} {:>11} {:>16}",
            "foreign source",
            t(&dev["dropped_foreign"]),
            t(&ve_link["dropped_foreign"])
        );
        for (label, key) in [
            ("undecodable", "dropped_decode"),
            ("  bad checksum", "dropped_bad_checksum"),
            ("  NaN/Inf value", "dropped_non_finite"),
            ("  malformed", "dropped_malformed"),
            ("stale (newest wins)", "dropped_stale"),
            ("duplicate", "dropped_duplicate"),
            ("too far ahead", "dropped_too_far"),
            ("never used (skipped)", "states_skipped"),
        ] {
            println!("    {label:<22} {:>11} {:>16}", t(&dev[key]), t(&ve[key]));
        }
        let rtt = &u["rtt_ms"];
        println!(
            "  RTT device→VE→device     p50 {:.1} ms · p99 {:.1} · p99.9 {:.1} · max {:.1} ({} samples)",
            n(&rtt["p50_ms"]),
            n(&rtt["p99_ms"]),
            n(&rtt["p999_ms"]),
            n(&rtt["max_ms"]),
            rtt["count"]
        );
        print_loop("device", &u["device_loop"]);
        println!(
            "  peak |F_e|               {:.3} N (operator peak {:.3} N, device peak {:.3} m)",
            n(&u["peak_f_e"]),
            n(&u["peak_f_h"]),
            n(&u["peak_x_m"])
        );
        if users.len() > 1 {
            println!("  bounded                  {}", u["bounded"]);
        }
    }
    match r["security"].as_str() {
        Some("authenticated") => println!(
            "  security                 authenticated (Noise IK, sealed datagrams, throwaway \
             keys; {} handshake(s))",
            t(&r["handshakes"])
        ),
        Some("insecure") => {
            println!(
                "  security                 INSECURE: clear text, unauthenticated (--insecure)"
            )
        }
        _ => println!("  security                 local shared memory (not authenticated)"),
    }
    print_loop("VE", &r["ve_loop"]);
    let mode = |v: &Value| v.as_str().unwrap_or("?").to_owned();
    println!(
        "  loop threads             device {} · VE {}",
        mode(&users.first().map_or(Value::Null, |u| u["device_realtime"].clone())),
        mode(&r["ve_realtime"])
    );
    println!(
        "  VE clocked by            {} · waiting: {}",
        if mode(&r["ve_clock"]) == "device" { "the device's packets" } else { "its own pacer" },
        mode(&r["wait"])
    );
    let w = &r["bodies"];
    if !w.is_null() {
        for b in w["bodies"].as_array().into_iter().flatten() {
            let d: Vec<f64> = b["displacement"]
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(Value::as_f64)
                .collect();
            // (A non-finite position reads back as null: nothing to print then.)
            if d.len() == 3 && d.iter().any(|x| x.abs() > 1e-4) {
                println!(
                    "  world: {} moved by ({:+.3}, {:+.3}, {:+.3}) m",
                    b["name"].as_str().unwrap_or(""),
                    d[0],
                    d[1],
                    d[2]
                );
            }
        }
        if let Some(t) = w["target_distance"].as_f64() {
            println!("  world: target {t:.3} m away at the end");
        }
        println!(
            "  world: energy {:.4} J entered, {:.4} J stored; generated beyond what entered {:.2e} J \
             (≤ 0: passive), largest burst {:.2e} J",
            n(&w["energy_entered"]),
            n(&w["energy_stored"]),
            n(&w["energy_generated_max"]),
            n(&w["energy_burst_max"])
        );
    }
    let recordings = &r["recordings"];
    for rec in std::iter::once(&recordings["ve"])
        .chain(recordings["devices"].as_array().into_iter().flatten())
    {
        if let Some(path) = rec["path"].as_str() {
            println!(
                "  recorded {path} ({} records, {} dropped)",
                rec["written"].as_u64().unwrap_or_default(),
                rec["dropped"].as_u64().unwrap_or_default()
            );
        }
    }
    println!("  bounded                  {}", r["bounded"]);
}

/// One loop's period-error line.
fn print_loop(label: &str, l: &Value) {
    let n = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    println!(
        "  loop period error {label:<6} p50 {:.1} µs · p99 {:.1} · p99.9 {:.1} · max {:.1} · missed deadlines {}",
        n(&l["period_error_p50_us"]),
        n(&l["period_error_p99_us"]),
        n(&l["period_error_p999_us"]),
        n(&l["period_error_max_us"]),
        l["missed_deadlines"]
    );
}
