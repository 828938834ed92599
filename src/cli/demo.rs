//! `steadyhand demo`: a live networked session on this machine. Starts `steadyhand serve` as
//! a child process, runs a simulated device against it through the network emulator (the
//! paper's fig5-both time-varying delays by default) and prints one table for both ends.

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
use super::device::{DeviceArgs, run_session};
use super::live::{LiveArgs, Transport};
use super::serve::Clock;
use super::sim::parse_compensator;
use steadyhand::transport::keys::{public_key_path, write_key_pair};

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

pub fn serve_command(
    args: &DemoArgs,
    live: &LiveArgs,
) -> Result<Command, Box<dyn std::error::Error>> {
    let mut cmd = Command::new(std::env::current_exe()?);
    cmd.arg("serve")
        .args(["--transport", live.transport_name()])
        .args(["--service", &live.service])
        .args(["--zenoh-scene", &live.zenoh_scene])
        .args(["--rate", &live.rate.to_string()])
        .args(["--scenario", &live.scenario])
        .args(["--compensator", args.compensator.name()])
        .args(["--loss", &live.loss.to_string()])
        .args(["--jitter", &live.jitter.to_string()])
        .args(["--seed", &(live.seed + 1).to_string()])
        // Outlive the device by a margin; --until-bye ends it as soon as the device is done.
        .args(["--duration", &(args.duration + 30.0).to_string()])
        .args(["--until-bye", "--json", "--exit-on-stdin-eof"])
        .args(["--wait", live.wait.name()])
        .args(["--clock", if args.clock == Clock::Device { "device" } else { "own" }]);
    if let Some(priority) = live.realtime {
        cmd.arg(format!("--realtime={priority}"));
    }
    if let Some(cpu) = live.cpu {
        cmd.args(["--cpu", &cpu.to_string()]);
    }
    if let Some(bind) = live.bind {
        cmd.args(["--bind", &bind.to_string()]);
    }
    if let Some(peer) = live.peer {
        cmd.args(["--peer", &peer.to_string()]);
    }
    for endpoint in &live.zenoh_listen {
        cmd.args(["--zenoh-listen", endpoint]);
    }
    for endpoint in &live.zenoh_connect {
        cmd.args(["--zenoh-connect", endpoint]);
    }
    if let Some(path) = &args.record {
        cmd.arg("--record").arg(ve_recording_path(path));
    }
    if let Some(key) = &live.key {
        cmd.arg("--key").arg(key);
    }
    for peer_key in &live.peer_key {
        cmd.args(["--peer-key", peer_key]);
    }
    if live.insecure {
        cmd.arg("--insecure");
    }
    match (live.delay, &live.profile) {
        (Some(d), _) => cmd.args(["--delay", &d.to_string()]),
        (None, Some(p)) => cmd.args(["--profile", p]),
        (None, None) => &mut cmd,
    };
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

pub fn run(args: DemoArgs, stop: &AtomicBool) -> Result<(), Box<dyn std::error::Error>> {
    if let Some(users) = args.users {
        return super::demo_shared::run(&args, users, stop);
    }
    let service = format!("steadyhand-demo-{}", std::process::id());
    // UDP: bind the device socket first (its address is known), reserve a port for the VE.
    let (device_socket, device_addr, serve_addr) = match args.transport {
        Transport::Udp => {
            let device = UdpSocket::bind("127.0.0.1:0")?;
            let serve_addr = UdpSocket::bind("127.0.0.1:0")?.local_addr()?;
            let device_addr = device.local_addr()?;
            (Some(device), Some(device_addr), Some(serve_addr))
        }
        Transport::Shm | Transport::Zenoh => (None, None, None),
    };
    let mut serve_live = args.live(device_addr, serve_addr, &service);
    let mut device_live = args.live(serve_addr, device_addr, &service);
    if args.transport == Transport::Zenoh {
        // The VE listens on a loopback port that was free a moment ago; the device connects.
        let endpoint = free_zenoh_endpoint()?;
        serve_live.zenoh_listen = vec![endpoint.clone()];
        device_live.zenoh_connect = vec![endpoint];
    }
    let cpus = std::thread::available_parallelism().map_or(1, usize::from);
    serve_live.cpu = args.cpu.map(|cpu| (cpu + 1) % cpus.max(cpu + 1));
    device_live.record = args.record.clone();
    // Removed when the demo ends (after both processes read them).
    let _keys = demo_keys(&args, &mut serve_live, &mut [&mut device_live])?;
    // The device's loop is this thread: a system that refuses real time says so before the
    // VE starts (the VE then asks for the same on its own).
    device_live.enter_realtime()?;
    let mut child = serve_command(&args, &serve_live)?.spawn()?;

    let bar = ProgressBar::new((args.duration * 1000.0) as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} {elapsed_precise} [{bar:30}] {pos}/{len} ms  {msg}",
        )?
        .progress_chars("=> "),
    );
    let device_args = DeviceArgs {
        live: device_live,
        max_force: 20.0,
        watchdog_timeout_ms: 100,
        watchdog_ramp_ms: 200,
        wait_for_peer: 15.0,
        user: None,
        session_id: None,
    };
    let device = run_session(&device_args, device_socket, Some(&bar), stop);
    bar.finish_and_clear();
    if device.is_err() || stop.load(std::sync::atomic::Ordering::Relaxed) {
        // Interrupted or failed: the VE need not wait for a Bye; closing its stdin stops it.
        drop(child.stdin.take());
    }
    let (ok, out, err) = collect(child, Duration::from_secs(10));
    let device = device.map_err(|e| format!("device session failed: {e}\nVE output: {err}"))?;
    let ve: Value = serde_json::from_str(out.trim())
        .map_err(|e| format!("VE node gave no report (exit ok: {ok}): {e}\n{err}"))?;

    let peak_f_e = ve["peak_f_e"].as_f64().unwrap_or(f64::NAN);
    let peak_x_e = ve["peak_x_e"].as_f64().unwrap_or(f64::NAN);
    let all_finite = device.all_finite && ve["all_finite"].as_bool().unwrap_or(false);
    let bounded = BoundednessRule::default().judge(
        all_finite,
        peak_f_e.max(device.peak_f_e_recv),
        device.peak_f_h,
        device.peak_x_m.max(peak_x_e),
    );
    let mut report = json!({
        "transport": args.transport,
        "scenario": args.scenario,
        "delays": args.delay.map_or(args.profile.clone(), |d| format!("constant {d} s")),
        "compensator": args.compensator.name(),
        "steps": device.steps,
        "ve_steps": ve["steps"],
        "device_packets": device.packets,
        "ve_packets": ve["packets"],
        "rtt_ms": device.rtt,
        "ticks_answered": device.ticks_answered,
        "device_loop": device.loop_timing,
        "ve_loop": ve["loop"],
        "peak_f_e": peak_f_e,
        "peak_f_h": device.peak_f_h,
        "peak_force": device.peak_force,
        "peak_x_m": device.peak_x_m,
        "link_events": device.link_events,
        "device_realtime": device.realtime,
        "ve_realtime": ve["realtime"],
        "ve_clock": ve["clock"],
        "ve_device_clocked_steps": ve["device_clocked_steps"],
        "ve_replies_repeated": ve["replies_repeated"],
        "wait": device.wait,
        "bounded": bounded,
    });
    if let Some(rec) = &device.recording {
        report["recordings"] = json!({ "device": rec, "ve": ve["recording"] });
    }
    if args.json {
        println!("{report}");
    } else {
        print_report(&args, &report);
    }
    Ok(())
}

/// The human-readable table of the demo's JSON report.
fn print_report(args: &DemoArgs, r: &Value) {
    let n = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    // `Value`'s Display ignores width, so pad its text.
    let t = |v: &Value| v.to_string();
    let (dev, ve) = (&r["device_packets"], &r["ve_packets"]);
    println!(
        "steadyhand demo · {} over {:?} · scenario {} · delays {} · {} s",
        args.compensator,
        args.transport,
        args.scenario,
        r["delays"].as_str().unwrap_or(""),
        args.duration
    );
    println!(
        "  steps                    device {:>8}    VE {:>8}",
        t(&r["steps"]),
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
    for (label, key) in [
        ("foreign source", "dropped_foreign"),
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
    match dev["security"].as_str() {
        Some("authenticated") => println!(
            "  security                 authenticated (Noise IK, sealed datagrams, throwaway \
             keys; {} handshake(s))",
            t(&dev["handshakes"])
        ),
        Some("insecure") => {
            println!(
                "  security                 INSECURE: clear text, unauthenticated (--insecure)"
            )
        }
        _ => println!("  security                 local shared memory (not authenticated)"),
    }
    let rtt = &r["rtt_ms"];
    println!(
        "  RTT device→VE→device     p50 {:.1} ms · p99 {:.1} · p99.9 {:.1} · max {:.1} ({} samples)",
        n(&rtt["p50_ms"]),
        n(&rtt["p99_ms"]),
        n(&rtt["p999_ms"]),
        n(&rtt["max_ms"]),
        rtt["count"]
    );
    for (label, l) in [("device", &r["device_loop"]), ("VE", &r["ve_loop"])] {
        println!(
            "  loop period error {label:<6} p50 {:.1} µs · p99 {:.1} · p99.9 {:.1} · max {:.1} · missed deadlines {}",
            n(&l["period_error_p50_us"]),
            n(&l["period_error_p99_us"]),
            n(&l["period_error_p999_us"]),
            n(&l["period_error_max_us"]),
            l["missed_deadlines"]
        );
    }
    let mode = |key: &str| r[key].as_str().unwrap_or("?").to_owned();
    println!(
        "  loop threads             device {} · VE {}",
        mode("device_realtime"),
        mode("ve_realtime")
    );
    println!(
        "  VE clocked by            {} · waiting: {}",
        if mode("ve_clock") == "device" { "the device's packets" } else { "its own pacer" },
        mode("wait")
    );
    println!(
        "  peak |F_e|               {:.3} N (operator peak {:.3} N, device peak {:.3} m)",
        n(&r["peak_f_e"]),
        n(&r["peak_f_h"]),
        n(&r["peak_x_m"])
    );
    println!("  bounded                  {}", r["bounded"]);
    for side in ["device", "ve"] {
        let rec = &r["recordings"][side];
        if let Some(path) = rec["path"].as_str() {
            println!(
                "  recorded {side:<15} {path} ({} records, {} dropped)",
                rec["written"], rec["dropped"]
            );
        }
    }
}
