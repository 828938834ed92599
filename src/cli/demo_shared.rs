//! `steadyhand demo --users K`: a shared scene on this machine. Starts `steadyhand serve` with
//! the shared scenario as a child process and runs K simulated devices against it, each in its
//! own thread on its own UDP socket with that user's own delays, then prints one row per user
//! and one for the world. `--record FILE.mcap` records the VE to `FILE.ve.mcap` and user i's
//! device to `FILE.{name}.mcap`.

use std::net::UdpSocket;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use serde_json::{Value, json};
use steadyhand::BoundednessRule;
use steadyhand::world_config::WorldConfig;

use super::demo::{DemoArgs, collect, demo_keys, serve_command};
use super::device::{DeviceArgs, DeviceReport, run_session};
use super::live::{LiveArgs, Transport};
use super::trace::user_path;

pub fn run(
    args: &DemoArgs,
    users: usize,
    stop: &AtomicBool,
) -> Result<(), Box<dyn std::error::Error>> {
    if args.transport != Transport::Udp {
        return Err("--users: a shared demo runs over UDP".into());
    }
    if args.clock == super::serve::Clock::Device {
        return Err("--clock device: a shared VE keeps its own clock (one device cannot set \
                    the pace of the others' world)"
            .into());
    }
    let scenario = super::load_scenario(&args.scenario)?;
    if !scenario.is_shared() {
        return Err(format!(
            "--users: `{}` is a single-user scenario (try --scenario shared-push)",
            scenario.name
        )
        .into());
    }
    let names = scenario.user_names();
    if users == 0 || users > names.len() {
        return Err(format!(
            "--users {users}: `{}` has {} users (1..={})",
            scenario.name,
            names.len(),
            names.len()
        )
        .into());
    }
    if let Some(path) = &args.record
        && names.iter().any(|n| n == "ve")
    {
        return Err(format!(
            "--record: a user named `ve` would write over the VE's recording {}",
            super::demo::ve_recording_path(path).display()
        )
        .into());
    }
    let service = format!("steadyhand-demo-{}", std::process::id());
    let serve_addr = UdpSocket::bind("127.0.0.1:0")?.local_addr()?;
    let mut serve_live = args.live(None, Some(serve_addr), &service);
    serve_live.profile = None;
    let sockets =
        (0..users).map(|_| UdpSocket::bind("127.0.0.1:0")).collect::<Result<Vec<_>, _>>()?;
    let mut lives: Vec<LiveArgs> = sockets
        .iter()
        .enumerate()
        .map(|(i, socket)| {
            let mut live = args.live(Some(serve_addr), socket.local_addr().ok(), &service);
            live.profile = None;
            live.record = args.record.as_deref().map(|p| user_path(p, &names[i]));
            live
        })
        .collect();
    // One throwaway pair per device, all authorised by the VE; removed when the demo ends.
    let _keys = demo_keys(args, &mut serve_live, &mut lives.iter_mut().collect::<Vec<_>>())?;
    let mut child = serve_command(args, &serve_live)?.spawn()?;

    let results: Vec<Result<DeviceReport, String>> = std::thread::scope(|scope| {
        let handles: Vec<_> = sockets
            .into_iter()
            .zip(lives)
            .enumerate()
            .map(|(i, (socket, live))| {
                let device_args = DeviceArgs {
                    live,
                    max_force: 20.0,
                    watchdog_timeout_ms: 100,
                    watchdog_ramp_ms: 200,
                    wait_for_peer: 15.0,
                    user: Some(i as u16),
                    session_id: None,
                };
                scope.spawn(move || {
                    run_session(&device_args, Some(socket), None, stop).map_err(|e| e.to_string())
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap_or_else(|_| Err("panicked".into()))).collect()
    });
    if results.iter().any(Result::is_err) || stop.load(std::sync::atomic::Ordering::Relaxed) {
        drop(child.stdin.take());
    }
    let (ok, out, err) = collect(child, Duration::from_secs(40));
    let mut devices = Vec::with_capacity(users);
    for (i, r) in results.into_iter().enumerate() {
        devices.push(r.map_err(|e| format!("user {i}'s device failed: {e}\nVE output: {err}"))?);
    }
    let ve: Value = serde_json::from_str(out.trim())
        .map_err(|e| format!("VE node gave no report (exit ok: {ok}): {e}\n{err}"))?;

    let rule = BoundednessRule::default();
    let user_scenarios = scenario.user_scenarios()?;
    let rows: Vec<Value> = devices
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let ve_user = &ve["users"][i];
            let peak_f_e = ve_user["peak_f_e"].as_f64().unwrap_or(f64::NAN);
            let finite = d.all_finite && ve_user["all_finite"].as_bool().unwrap_or(false);
            let delays = &user_scenarios[i].delays;
            json!({
                "user": i,
                "name": names[i],
                "round_trip_s": delays.tau1.at(0.0) + delays.tau2.at(0.0),
                "steps": d.steps,
                "rtt_ms": d.rtt,
                "peak_f_e": peak_f_e,
                "peak_f_h": d.peak_f_h,
                "peak_x_m": d.peak_x_m,
                "bounded": rule.judge(finite, peak_f_e.max(d.peak_f_e_recv), d.peak_f_h, d.peak_x_m),
            })
        })
        .collect();
    let world = world_row(&scenario, &ve["bodies"]);
    let bounded = rows.iter().all(|r| r["bounded"] == true) && ve["bounded"] == true;
    let mut report = json!({
        "scenario": scenario.name,
        "compensator": args.compensator.name(),
        "world": scenario.world.as_ref().map_or("probes", |w| w.kind()),
        "users": rows,
        "bodies": world,
        "ve_loop": ve["loop"],
        "security": ve["security"],
        "handshakes": ve["udp_handshakes"],
        "bounded": bounded,
    });
    if args.record.is_some() {
        let devices: Vec<Value> = devices.iter().map(|d| json!(d.recording)).collect();
        report["recordings"] = json!({ "ve": ve["recording"], "devices": devices });
    }
    if args.json {
        println!("{report}");
    } else {
        print_report(args, &report);
    }
    Ok(())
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

fn print_report(args: &DemoArgs, r: &Value) {
    let n = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    println!(
        "steadyhand demo · {} · shared scenario {} ({} world) · {} users · {} s",
        args.compensator,
        r["scenario"].as_str().unwrap_or(""),
        r["world"].as_str().unwrap_or(""),
        r["users"].as_array().map_or(0, Vec::len),
        args.duration
    );
    println!(
        "  {:<4} {:<10} {:>10} {:>8} {:>10} {:>10} {:>10} {:>10}  bounded",
        "user", "name", "round trip", "steps", "RTT p50", "peak F_e", "peak F_h", "peak x_m"
    );
    for u in r["users"].as_array().into_iter().flatten() {
        println!(
            "  {:<4} {:<10} {:>8.0} ms {:>8} {:>7.1} ms {:>8.3} N {:>8.3} N {:>8.3} m  {}",
            u["user"].as_u64().unwrap_or_default(),
            u["name"].as_str().unwrap_or(""),
            n(&u["round_trip_s"]) * 1000.0,
            u["steps"].as_u64().unwrap_or_default(),
            n(&u["rtt_ms"]["p50_ms"]),
            n(&u["peak_f_e"]),
            n(&u["peak_f_h"]),
            n(&u["peak_x_m"]),
            u["bounded"]
        );
    }
    match r["security"].as_str() {
        Some("authenticated") => println!(
            "  security: authenticated (Noise IK, sealed datagrams, throwaway keys; {} \
             handshake(s))",
            r["handshakes"]
        ),
        _ => println!("  security: INSECURE: clear text, unauthenticated (--insecure)"),
    }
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
