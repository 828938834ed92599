//! The paced loop with the full device node doing real work, over each transport, at 1, 4 and
//! 10 kHz: period error p50/p99/p99.9/max and missed deadlines, against an empty paced loop
//! (the pacer and the OS alone) measured in the same run.
//!
//! - **empty**: `pacer::run` with a tick that does nothing: what the machine gives any loop.
//! - **in-process**: a `DeviceNode` (simulated fig4 device, MMSP device half, watchdog,
//!   limiter) and an `EnvironmentNode` (MMSP VE half, fig4 VE) on two threads of this process,
//!   each driven and paced by the runtime's `Host` (as the CLI's nodes are), over an
//!   `InProcessLink`.
//! - **UDP**, **iceoryx2**: the real programs, `steadyhand serve` and `steadyhand device`, as
//!   two processes on 127.0.0.1 / shared memory with zero emulated delay; the numbers are the
//!   device's own report (`--json`).
//! - **UDP + recording**: the same with `steadyhand device --record`, to show what recording
//!   costs the loop.
//! - The two-process rows run twice: normal threads, and both nodes with `--realtime`
//!   (SCHED_FIFO 50, memory locked; the `mode` column is what the device reported). Without
//!   the privilege for it the real-time rows fail with the system's refusal.
//! - **VE `--clock device`** (1 kHz, both transports): the same, the VE stepped by each of the
//!   device's state packets and answering at once; its RTT against the rows above (two
//!   free-running clocks: the answer waits for the device's next tick) is what the device
//!   clock removes.
//!
//! Each configuration runs `STEADYHAND_BENCH_PACED_S` seconds (default 8; the issue suggests
//! 30 s for a final number — the default keeps `cargo bench` within ~10 minutes on two cores).
//! `STEADYHAND_BENCH_RATES` (default `1000,4000,10000`) picks the rates.
//!
//! `cargo bench --bench paced_loop`. See docs/BENCHMARKS.md.

use std::ops::ControlFlow;
use std::process::{Command, Stdio};
use std::time::Duration;

use serde_json::Value;
use steadyhand::runtime::{
    DeviceNode, DeviceNodeConfig, DeviceSpec, EnvironmentNode, EnvironmentNodeConfig, Host,
    LinkSpec, Pacer, SimulatedDevice, pacer,
};
use steadyhand::transport::InProcessLink;
use steadyhand::{Scenario, VirtualEnvironment};

const BIN: &str = env!("CARGO_BIN_EXE_steadyhand");

#[derive(Debug, Clone)]
struct Row {
    transport: String,
    rate: f64,
    ticks: u64,
    p50: f64,
    p99: f64,
    p999: f64,
    max: f64,
    missed: u64,
    rtt_p50_us: Option<f64>,
    /// How the loop thread ran, as the node reports it (`normal`, `SCHED_FIFO 50, …`).
    mode: String,
}

fn from_summary(transport: &str, s: &pacer::LoopSummary, rtt: Option<f64>) -> Row {
    Row {
        transport: transport.to_owned(),
        rate: s.rate_hz,
        ticks: s.ticks,
        p50: s.period_error_p50_us,
        p99: s.period_error_p99_us,
        p999: s.period_error_p999_us,
        max: s.period_error_max_us,
        missed: s.missed_deadlines,
        rtt_p50_us: rtt,
        mode: "normal".to_owned(),
    }
}

fn empty(rate: f64, duration: Duration) -> Row {
    let s = pacer::run(rate, Some(duration), None, |_| ControlFlow::Continue(())).expect("pacer");
    from_summary("empty loop", &s, None)
}

fn scenario(rate: f64) -> Scenario {
    let mut s = Scenario::preset("fig4").expect("preset");
    s.dt = 1.0 / rate;
    s
}

fn in_process(rate: f64, duration: Duration) -> Row {
    let (device_link, ve_link) = InProcessLink::pair();
    let ve = std::thread::spawn(move || {
        let s = scenario(rate);
        let world = VirtualEnvironment::<1>::new(&s.environment, s.dt).expect("VE");
        let config = EnvironmentNodeConfig {
            session_id: 2,
            ..EnvironmentNodeConfig::from_scenario(&s).unwrap()
        };
        let node = EnvironmentNode::new(world, config).expect("VE node");
        let mut host = Host::new(node, LinkSpec::custom(Box::new(ve_link))).expect("VE host");
        let pacer = Pacer::new(rate).expect("pacer");
        host.run(pacer, Some(duration + Duration::from_secs(5)), None, |host, _| {
            if host.node().peers_left() {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        })
        .expect("VE loop");
        let end = host.elapsed();
        let _ = host.finish(end);
    });
    let s = scenario(rate);
    let device = SimulatedDevice::<1>::new(&s, DeviceSpec::new(20.0)).expect("device");
    let config = DeviceNodeConfig { session_id: 1, ..DeviceNodeConfig::from_scenario(&s) };
    let node = DeviceNode::new(device, config).expect("device node");
    let mut host = Host::new(node, LinkSpec::custom(Box::new(device_link))).expect("host");
    host.wait_for_peer(Duration::from_secs(10), None).expect("the VE thread never answered");
    let summary = host
        .run(Pacer::new(rate).expect("pacer"), Some(duration), None, |_, _| {
            ControlFlow::Continue(())
        })
        .expect("device loop");
    let rtt = host.node().rtt();
    let end = host.elapsed();
    host.finish(end).expect("bye");
    ve.join().expect("VE thread");
    from_summary("in-process (threads)", &summary, (rtt.count > 0).then_some(rtt.p50_ms * 1e3))
}

fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0").expect("bind").local_addr().expect("addr").port()
}

/// `steadyhand serve` and `steadyhand device` as two processes (UDP in clear text: the loop's
/// timing, not the sealing, is measured here; `--bench secure` has that), both with
/// `--realtime` when `realtime`, the VE stepped by the device's packets when `clocked`; the
/// device's report.
fn two_processes(
    label: &str,
    transport: &str,
    rate: f64,
    duration: Duration,
    record: bool,
    realtime: bool,
    clocked: bool,
) -> Row {
    let (ve_port, dev_port) = (free_port(), free_port());
    let ve_addr = format!("127.0.0.1:{ve_port}");
    let dev_addr = format!("127.0.0.1:{dev_port}");
    let service = format!("steadyhand-bench-paced-{}-{ve_port}", std::process::id());
    let rate_s = rate.to_string();
    let common = |cmd: &mut Command| {
        cmd.args(["--transport", transport, "--service", &service, "--rate", &rate_s])
            .args(["--scenario", "fig4", "--delay", "0", "--json"])
            .stdin(Stdio::null());
        if transport == "udp" {
            cmd.arg("--insecure");
        }
        if realtime {
            cmd.arg("--realtime");
        }
    };
    let mut serve = Command::new(BIN);
    serve.arg("serve");
    common(&mut serve);
    if clocked {
        serve.args(["--clock", "device"]);
    }
    serve
        .args(["--bind", &ve_addr, "--peer", &dev_addr, "--until-bye"])
        .args(["--duration", &(duration.as_secs_f64() + 20.0).to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    let mut ve = serve.spawn().expect("spawn serve");

    let path = std::env::temp_dir()
        .join(format!("steadyhand-bench-{}-{ve_port}.mcap", std::process::id()));
    let mut device = Command::new(BIN);
    device.arg("device");
    common(&mut device);
    device
        .args(["--bind", &dev_addr, "--peer", &ve_addr])
        .args(["--duration", &duration.as_secs_f64().to_string()])
        .stderr(Stdio::inherit());
    if record {
        device.arg("--record").arg(&path);
    }
    let out = device.output().expect("run device");
    let _ = ve.wait();
    let _ = std::fs::remove_file(&path);
    assert!(out.status.success(), "device failed: {}", String::from_utf8_lossy(&out.stdout));
    let report: Value = serde_json::from_slice(&out.stdout).expect("device JSON report");
    let l = &report["loop"];
    let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    if record {
        let dropped = &report["recording"]["dropped"];
        eprintln!(
            "  (recording: {} records written, {dropped} dropped)",
            report["recording"]["written"]
        );
    }
    Row {
        transport: label.to_owned(),
        rate,
        ticks: l["ticks"].as_u64().unwrap_or(0),
        p50: f(&l["period_error_p50_us"]),
        p99: f(&l["period_error_p99_us"]),
        p999: f(&l["period_error_p999_us"]),
        max: f(&l["period_error_max_us"]),
        missed: l["missed_deadlines"].as_u64().unwrap_or(0),
        rtt_p50_us: report["rtt"]["p50_ms"]
            .as_f64()
            .filter(|_| report["rtt"]["count"].as_u64() > Some(0))
            .map(|ms| ms * 1e3),
        mode: report["realtime"].as_str().unwrap_or("?").to_owned(),
    }
}

fn print_table(rows: &[Row]) {
    println!();
    println!("paced loop, device node (period error in µs; share = p99.9 / period)");
    println!(
        "| loop | mode | rate (Hz) | ticks | p50 | p99 | p99.9 | max | missed deadlines | p99.9 share of period | RTT p50 (µs) |"
    );
    println!("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for r in rows {
        let period_us = 1e6 / r.rate;
        println!(
            "| {} | {} | {:.0} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {:.1} % | {} |",
            r.transport,
            r.mode,
            r.rate,
            r.ticks,
            r.p50,
            r.p99,
            r.p999,
            r.max,
            r.missed,
            100.0 * r.p999 / period_us,
            r.rtt_p50_us.map_or("-".to_owned(), |v| format!("{v:.1}"))
        );
    }
    println!();
}

fn main() {
    // `cargo bench` passes `--bench`; a filter word (as for criterion) limits the transports.
    let filter: Option<String> = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    let wanted = |name: &str| filter.as_deref().is_none_or(|f| name.contains(f));
    let seconds: f64 =
        std::env::var("STEADYHAND_BENCH_PACED_S").ok().and_then(|v| v.parse().ok()).unwrap_or(8.0);
    let duration = Duration::from_secs_f64(seconds);
    let rates: Vec<f64> = std::env::var("STEADYHAND_BENCH_RATES")
        .unwrap_or_else(|_| "1000,4000,10000".into())
        .split(',')
        .filter_map(|r| r.trim().parse().ok())
        .collect();
    let mut rows = Vec::new();
    for &rate in &rates {
        eprintln!("paced loop at {rate} Hz, {seconds} s per configuration");
        if wanted("empty") {
            rows.push(empty(rate, duration));
        }
        if wanted("in-process") {
            rows.push(in_process(rate, duration));
        }
        for realtime in [false, true] {
            // Filter words: `udp`, `shm`, `realtime` (both transports' real-time rows).
            let suffix = if realtime { " realtime" } else { "" };
            if wanted(&format!("udp{suffix}")) {
                let label = "UDP (processes)";
                rows.push(two_processes(label, "udp", rate, duration, false, realtime, false));
            }
            if wanted(&format!("shm{suffix}")) {
                let label = "iceoryx2 (processes)";
                rows.push(two_processes(label, "shm", rate, duration, false, realtime, false));
            }
        }
        if rate == 1000.0 && wanted("clock") {
            for (label, transport) in
                [("UDP, VE --clock device", "udp"), ("iceoryx2, VE --clock device", "shm")]
            {
                rows.push(two_processes(label, transport, rate, duration, false, false, true));
            }
        }
        if rate == 1000.0 && wanted("record") {
            let label = "UDP + --record";
            rows.push(two_processes(label, "udp", rate, duration, true, false, false));
        }
    }
    print_table(&rows);
}
