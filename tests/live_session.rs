//! Two real processes, `steadyhand serve` (VE) and `steadyhand device`, over UDP on
//! 127.0.0.1 and over iceoryx2 shared memory. Every wait is bounded; tests in this file run
//! one at a time because each needs both CPU cores for two 1 kHz loops.

mod common;

use std::net::UdpSocket;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use common::{
    finish, free_port, key_options, read_csv, report, reports, scratch, spawn, strings, tube_error,
};

use steadyhand::{CompensatorKind, MassDamper, Scenario, Vector, simulate};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

#[derive(Clone)]
struct Ends {
    serve: Vec<String>,
    device: Vec<String>,
}

/// Both ends' UDP addresses, without security options (the test adds keys or --insecure).
fn udp_addresses() -> Ends {
    let (ve, dev) = (free_port(), free_port());
    Ends {
        serve: strings(&[
            "--transport",
            "udp",
            "--bind",
            &format!("127.0.0.1:{ve}"),
            "--peer",
            &format!("127.0.0.1:{dev}"),
        ]),
        device: strings(&[
            "--transport",
            "udp",
            "--bind",
            &format!("127.0.0.1:{dev}"),
            "--peer",
            &format!("127.0.0.1:{ve}"),
        ]),
    }
}

fn shm_ends(name: &str) -> Ends {
    let service = format!("steadyhand-test-{}-{name}", std::process::id());
    Ends {
        serve: strings(&["--transport", "shm", "--service", &service]),
        device: strings(&["--transport", "shm", "--service", &service]),
    }
}

/// The longest stall of a loop (ms, in fig4's 1 ms ticks) that the loops make up: the
/// device's pacer catches up `Overrun::default()`'s burst, a device-clocked VE
/// `CLOCK_CATCH_UP` ticks (100 each). After a longer one the device has skipped ticks and the
/// VE has run on, and the session is no longer the simulator's.
fn made_up_stall_ms() -> f64 {
    use steadyhand::runtime::{CLOCK_CATCH_UP, Overrun};
    let Overrun::CatchUp { max_burst } = Overrun::default() else {
        panic!("the device's pacer catches up by default")
    };
    u64::from(max_burst).min(CLOCK_CATCH_UP) as f64
}

/// A fig4 session (τ1 = 1 s, τ2 = 0.5 s, 6 s of device time at 1 kHz) over `ends`: the
/// device's and the VE's reports and traces.
fn fig4_session(
    ends: &Ends,
    name: &str,
) -> (serde_json::Value, serde_json::Value, PathBuf, PathBuf) {
    let dir = scratch(name);
    let (ve_csv, dev_csv) = (dir.join("ve.csv"), dir.join("device.csv"));
    let mut serve = strings(&[
        "serve",
        "--scenario",
        "fig4",
        "--duration",
        "30",
        "--until-bye",
        "--json",
        "--trace",
    ]);
    serve.push(ve_csv.display().to_string());
    serve.extend(ends.serve.iter().cloned());
    let mut device =
        strings(&["device", "--scenario", "fig4", "--duration", "6", "--json", "--trace"]);
    device.push(dev_csv.display().to_string());
    device.extend(ends.device.iter().cloned());

    let ve = spawn(&serve);
    let dev = spawn(&device);
    let (ok, out, err) = finish(dev, Duration::from_secs(40));
    let dev_report = report(ok, &out, &err);
    let (ok, out, err) = finish(ve, Duration::from_secs(10));
    (dev_report, report(ok, &out, &err), dev_csv, ve_csv)
}

/// The longest stall of a report's loop (ms): its largest period error.
fn longest_stall_ms(report: &serde_json::Value) -> f64 {
    report["loop"]["period_error_max_us"].as_f64().expect("a loop report") / 1e3
}

/// Runs fig4 over `ends` and checks it against the simulator; returns the device's and the
/// VE's reports. A session in which the OS stopped a loop for longer than the loops make up
/// ([`made_up_stall_ms`]; a clean-clone CI run saw 310 ms) is run once more, and says so; the second is
/// checked whatever happened in it.
fn fig4_session_matches_the_simulator(
    ends: Ends,
    name: &str,
) -> (serde_json::Value, serde_json::Value) {
    let mut session = fig4_session(&ends, name);
    let stall = longest_stall_ms(&session.0).max(longest_stall_ms(&session.1));
    if stall >= made_up_stall_ms() {
        eprintln!("{name}: a loop stalled for {stall:.0} ms; running the session again");
        session = fig4_session(&ends, &format!("{name}-again"));
    }
    let (dev_report, ve_report, dev_csv, ve_csv) = session;

    assert_eq!(dev_report["bounded"], true, "{dev_report}");
    assert_eq!(ve_report["bounded"], true, "{ve_report}");
    assert_eq!(ve_report["peer_byes"], 1, "the VE saw the device's Bye: {ve_report}");
    let steps = dev_report["steps"].as_u64().unwrap();
    assert!(steps >= 5_000, "≥ 5 s at 1 kHz, got {steps} steps");

    let mut scenario = Scenario::preset("fig4").unwrap();
    scenario.duration = steps as f64 * scenario.dt;
    let sim = simulate(&scenario, CompensatorKind::Mmsp).unwrap();
    let live = read_csv(&dev_csv);
    let n = live["t"].len();
    assert_eq!(n as u64, steps);

    // x_h depends on F_h alone (matched model, eq. 4): the runtime reproduces the simulator's
    // stream exactly, because it runs the same compensator code on the same device model.
    let x_h_err = live["x_h"].iter().zip(&sim.x_h).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(x_h_err < 1e-9, "x_h differs from the simulation by {x_h_err}");

    // Eq. (4) tick by tick, however the packets were timed: the device moved under F_h plus
    // the commanded force, and x_h − x_m is the model copy (M̂, B̂) driven by the force that
    // had arrived, α F_e(t − τ2) (`f_e_recv`).
    let mut plant = MassDamper::<1>::new(scenario.device, scenario.dt).unwrap();
    let mut copy = MassDamper::<1>::new(scenario.model.mass_damper(), scenario.dt).unwrap();
    let positions = live["x_m"].iter().zip(&live["x_h"]);
    let forces = live["f_h"].iter().zip(&live["force"]).zip(&live["f_e_recv"]);
    for (k, ((x_m, x_h), ((f_h, force), f_e_recv))) in positions.zip(forces).enumerate() {
        let x_c = x_h - x_m;
        assert!((x_m - plant.x[0]).abs() < 1e-9, "tick {k}: x_m {x_m}, the plant's {}", plant.x[0]);
        assert!((x_c - copy.x[0]).abs() < 1e-9, "tick {k}: x_h − x_m {x_c}, x_c {}", copy.x[0]);
        plant.step(&Vector::<1>::new(f_h + force));
        copy.step(&Vector::<1>::new(*f_e_recv));
    }

    // What comes back depends on when packets arrive on two free-running clocks: compare
    // within a ±50-tick tube, 95 % of the ticks. Stated tolerance: 0.5 N on F_e (a tenth of its
    // peak), 5 mm on x_mr. On an idle machine the deviation is below 0.2 N; on a loaded one,
    // late ticks are caught up in bursts, and the VE's smooth playout needs a few ticks to
    // lock on again after each. x_m is not held to a tube: it is x_h − x_c (above), and x_c
    // integrates F_e, so a burst during contact leaves it offset for good by the impulse it
    // moved over B̂ (on a CI machine that stalled the loops for up to 58 ms, x_m ended 7 mm
    // from the simulation with F_e inside its tube).
    let f_err = tube_error(&live["f_e_recv"], &sim.f_e_recv, 50);
    let timing = format!("device loop {}\nVE loop {}", dev_report["loop"], ve_report["loop"]);
    assert!(f_err < 0.5, "f_e_recv leaves the simulation's tube by {f_err} N\n{timing}");
    let sim_peak = sim.f_e_recv.iter().fold(0.0f64, |m, f| m.max(f.abs()));
    assert!(sim_peak > 1.0, "the session includes a real wall contact");

    // The VE side: its reference x_mr follows the simulator's (up to the clock offset).
    let ve_live = read_csv(&ve_csv);
    let first_contact = ve_live["x_e"].iter().position(|x| *x > 0.2).expect("VE touches the wall");
    assert!(first_contact > 0);
    let xmr_err =
        tube_error(&ve_live["x_mr"][..n.min(ve_live["x_mr"].len()) - 1000], &sim.x_mr[1000..], 60);
    assert!(xmr_err < 0.005, "x_mr leaves the simulation's tube by {xmr_err} m\n{timing}");
    (dev_report, ve_report)
}

#[test]
fn udp_two_processes_insecure_fig4_bounded_and_matching_the_simulator() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let mut ends = udp_addresses();
    ends.serve.push("--insecure".into());
    ends.device.push("--insecure".into());
    let (dev, ve) = fig4_session_matches_the_simulator(ends, "udp");
    for r in [&dev, &ve] {
        assert_eq!(r["packets"]["authenticated"], false, "--insecure: clear text, and it says so");
        assert_eq!(r["packets"]["security"], "insecure", "{r}");
    }
}

/// `steadyhand keygen --out dir/name`: the private key's path.
fn keygen(dir: &std::path::Path, name: &str) -> String {
    let path = dir.join(name);
    let (ok, out, err) = finish(
        spawn(&strings(&["keygen", "--out", &path.display().to_string()])),
        Duration::from_secs(10),
    );
    assert!(ok, "{out}{err}");
    path.display().to_string()
}

#[test]
fn udp_two_processes_with_keys_are_authenticated_and_still_match_the_simulator() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let dir = scratch("keys");
    let (ve_key, dev_key) = (keygen(&dir, "ve"), keygen(&dir, "device"));
    let mut ends = udp_addresses();
    ends.serve.extend(strings(&["--key", &ve_key, "--peer-key", &format!("{dev_key}.pub")]));
    ends.device.extend(strings(&["--key", &dev_key, "--peer-key", &format!("{ve_key}.pub")]));
    // A loop the OS stopped for REHANDSHAKE_AFTER (500 ms) left its peer in silence that
    // long, and a new handshake is then what should happen: such a session says nothing of
    // the count, so it is run again (twice at most) rather than let off with more.
    let mut attempt = 0;
    let (dev, ve) = loop {
        let (dev, ve) = fig4_session_matches_the_simulator(ends.clone(), "udp-keys");
        let stall = longest_stall_ms(&dev).max(longest_stall_ms(&ve));
        if stall < 500.0 || attempt == 2 {
            break (dev, ve);
        }
        eprintln!("udp-keys: a loop stalled for {stall:.0} ms; running the session again");
        attempt += 1;
    };
    for r in [&dev, &ve] {
        assert_eq!(r["packets"]["authenticated"], true, "{r}");
        assert_eq!(r["packets"]["security"], "authenticated", "{r}");
        // One handshake: with τ1 = 1 s and τ2 = 0.5 s, emulated above the channel, the device
        // hears its first data 1.5 s after it (within FIRST_DATA_WITHIN, docs/ARCHITECTURE.md),
        // a running session is never silent for REHANDSHAKE_AFTER, and the device's host
        // starts none while it finishes (`Link::closing`).
        assert_eq!(r["packets"]["handshakes"], 1, "{r}");
        assert_eq!(r["packets"]["dropped_unauthenticated"], 0, "{r}");
    }
}

#[test]
fn a_device_whose_key_the_ve_does_not_know_is_told_so_at_once() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let dir = scratch("wrong-key");
    let (ve_key, dev_key, stranger) =
        (keygen(&dir, "ve"), keygen(&dir, "device"), keygen(&dir, "stranger"));
    let ends = udp_addresses();
    let mut serve = strings(&["serve", "--duration", "6", "--json", "--key", &ve_key]);
    serve.extend(strings(&["--peer-key", &format!("{dev_key}.pub")]));
    serve.extend(ends.serve);
    let ve = spawn(&serve);
    // It would wait a minute for a VE that says nothing; the refusal ends it long before the
    // 20 s this test waits (a silent timeout would be killed and give no such message).
    let mut device = strings(&["device", "--duration", "3", "--json", "--key", &stranger]);
    device.extend(strings(&["--peer-key", &format!("{ve_key}.pub"), "--wait-for-peer", "60"]));
    device.extend(ends.device);
    let (ok, _, err) = finish(spawn(&device), Duration::from_secs(20));
    assert!(!ok, "the device must fail");
    assert!(err.contains("handshake failed: peer key not authorised"), "{err}");
    let (ok, out, err) = finish(ve, Duration::from_secs(20));
    assert!(err.contains("refused a device's handshake: peer key not authorised"), "{err}");
    let ve = report(ok, &out, &err);
    assert!(ve["packets"]["peers_refused"].as_u64().unwrap() >= 1, "{ve}");
    assert_eq!(ve["peer_joins"], 0, "{ve}");

    // A private key others can read is refused before anything is sent.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&stranger, std::fs::Permissions::from_mode(0o644)).unwrap();
        let mut device = strings(&["device", "--duration", "1", "--key", &stranger]);
        device.extend(strings(&["--peer-key", &format!("{ve_key}.pub")]));
        let (ok, _, err) = finish(spawn(&device), Duration::from_secs(10));
        assert!(!ok);
        assert!(err.contains("refusing to read private key") && err.contains("mode 0644"), "{err}");
    }
}

/// A pre-shared key file (64 hex digits, mode 0600) in `dir`.
fn psk_file(dir: &std::path::Path, name: &str, byte: u8) -> String {
    let path = dir.join(name);
    std::fs::write(&path, format!("{}\n", format!("{byte:02x}").repeat(32))).unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    path.display().to_string()
}

#[test]
fn another_ve_key_or_psk_fails_the_handshake_and_both_ends_say_so_while_one_psk_works() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let dir = scratch("psk");
    let (ve_key, dev_key, stranger) =
        (keygen(&dir, "ve"), keygen(&dir, "device"), keygen(&dir, "stranger"));
    let (psk_a, psk_b) = (psk_file(&dir, "a.psk", 0xa5), psk_file(&dir, "b.psk", 0x5a));
    let ve_pub = format!("{ve_key}.pub");
    let stranger_pub = format!("{stranger}.pub");
    // (the VE key the device holds, the device's --psk, the VE's --psk)
    let failing: [(&str, Option<&str>, Option<&str>); 2] =
        [(&stranger_pub, None, None), (&ve_pub, Some(&psk_b), Some(&psk_a))];
    for (peer_key, dev_psk, ve_psk) in failing {
        let ends = udp_addresses();
        let mut serve = strings(&["serve", "--duration", "4", "--json", "--key", &ve_key]);
        serve.extend(strings(&["--peer-key", &format!("{dev_key}.pub")]));
        serve.extend(ve_psk.map(|p| strings(&["--psk", p])).unwrap_or_default());
        serve.extend(ends.serve);
        let ve = spawn(&serve);
        let mut device = strings(&["device", "--duration", "2", "--json", "--key", &dev_key]);
        device.extend(strings(&["--peer-key", peer_key, "--wait-for-peer", "60"]));
        device.extend(dev_psk.map(|p| strings(&["--psk", p])).unwrap_or_default());
        device.extend(ends.device);
        // Refused at the third retry, not after the 60 s a silent VE would cost.
        let (ok, _, err) = finish(spawn(&device), Duration::from_secs(20));
        assert!(!ok, "the device must fail ({peer_key}, {dev_psk:?})");
        assert!(
            err.contains(
                "handshake failed: the peer could not read our handshake (does it hold another \
                 public key for us, or another pre-shared key?)"
            ),
            "{err}"
        );
        let (ok, out, err) = finish(ve, Duration::from_secs(20));
        assert!(
            err.contains(
                "refused a device's handshake: unreadable (the device holds another key for this \
                 VE, or another --psk)"
            ),
            "{err}"
        );
        let ve = report(ok, &out, &err);
        assert!(ve["packets"]["peers_unreadable"].as_u64().unwrap() >= 1, "{ve}");
        assert_eq!(ve["packets"]["peers_refused"], 0, "{ve}");
        assert_eq!(ve["packets"]["handshakes"], 0, "{ve}");
        assert_eq!(ve["peer_joins"], 0, "{ve}");
    }

    // Both ends holding the same pre-shared key: a sealed session.
    let ends = udp_addresses();
    let mut serve = strings(&["serve", "--duration", "10", "--until-bye", "--json"]);
    serve.extend(strings(&["--key", &ve_key, "--peer-key", &format!("{dev_key}.pub")]));
    serve.extend(strings(&["--psk", &psk_a]));
    serve.extend(ends.serve);
    let ve = spawn(&serve);
    let mut device = strings(&["device", "--duration", "1", "--json", "--key", &dev_key]);
    device.extend(strings(&["--peer-key", &ve_pub, "--psk", &psk_a]));
    device.extend(ends.device);
    for r in reports([spawn(&device), ve], Duration::from_secs(20)) {
        assert_eq!(r["packets"]["security"], "authenticated", "{r}");
        assert!(r["packets"]["handshakes"].as_u64().unwrap() >= 1, "{r}");
        assert_eq!(r["packets"]["dropped_unauthenticated"], 0, "{r}");
        assert_eq!(r["peer_joins"], 1, "{r}");
    }

    // A pre-shared key others can read is refused, as a private key is.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&psk_b, std::fs::Permissions::from_mode(0o644)).unwrap();
        let mut device = strings(&["device", "--duration", "1", "--key", &dev_key]);
        device.extend(strings(&["--peer-key", &ve_pub, "--psk", &psk_b]));
        let (ok, _, err) = finish(spawn(&device), Duration::from_secs(10));
        assert!(!ok);
        assert!(
            err.contains("refusing to read pre-shared key") && err.contains("mode 0644"),
            "{err}"
        );
    }
}

#[test]
fn shm_two_processes_fig4_bounded_and_matching_the_simulator() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    fig4_session_matches_the_simulator(shm_ends("fig4"), "shm");
}

/// Sends `count` datagrams at `rate` per millisecond from a third socket: garbage, and
/// well-formed packets claiming huge device states (spoofed: wrong source port).
fn flood(target: &str, count: usize) -> usize {
    use steadyhand::transport::{Body, DeviceState, Packet, encode_to_vec};
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let spoof = encode_to_vec(&Packet {
        dof: 1,
        sequence: u64::MAX - 1,
        sent_ns: 1,
        echo_ns: 0,
        body: Body::DeviceState(DeviceState { x: [1e6; 6], v: [1e6; 6], energy: 0.0, hand: None }),
    })
    .unwrap();
    let mut sent = 0;
    // Bounded in count and in time: the flood stops by itself after 10 s at the latest.
    let deadline = Instant::now() + Duration::from_secs(10);
    for i in 0..count {
        let garbage: Vec<u8> = (0..(i % 200)).map(|j| (i * 31 + j * 7) as u8).collect();
        let frame = if i % 2 == 0 { &spoof } else { &garbage };
        if socket.send_to(frame, target).is_ok() {
            sent += 1;
        }
        // About 3 datagrams per millisecond, bounded in time.
        if i % 3 == 2 {
            std::thread::sleep(Duration::from_micros(900));
        }
        if Instant::now() > deadline {
            break;
        }
    }
    sent
}

#[test]
fn flood_of_malformed_and_spoofed_datagrams_is_rejected_and_counted() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let (ve_port, dev_port) = (free_port(), free_port());
    let (ve_addr, dev_addr) = (format!("127.0.0.1:{ve_port}"), format!("127.0.0.1:{dev_port}"));
    let (ve_keys, device_keys) = key_options(&scratch("flood"), 1);
    let mut serve = strings(&[
        "serve",
        "--bind",
        &ve_addr,
        "--peer",
        &dev_addr,
        "--delay",
        "0.05",
        "--duration",
        "20",
        "--until-bye",
        "--json",
    ]);
    serve.extend(ve_keys);
    let serve = spawn(&serve);
    let mut device = strings(&[
        "device",
        "--bind",
        &dev_addr,
        "--peer",
        &ve_addr,
        "--delay",
        "0.05",
        "--duration",
        "5",
        "--json",
    ]);
    device.extend(device_keys.into_iter().flatten());
    let device = spawn(&device);
    std::thread::sleep(Duration::from_millis(1500));
    let sent = flood(&ve_addr, 3000);
    let (ok, out, err) = finish(device, Duration::from_secs(30));
    let dev = report(ok, &out, &err);
    let (ok, out, err) = finish(serve, Duration::from_secs(10));
    let ve = report(ok, &out, &err);
    assert_eq!(dev["bounded"], true, "{dev}");
    assert_eq!(ve["bounded"], true, "{ve}");
    // The VE's socket is connected to its device: the kernel drops every datagram from the
    // flooding address before the socket's buffer, so the VE reads, decodes and counts none.
    assert!(sent > 1000, "{sent} datagrams sent");
    assert_eq!(ve["packets"]["dropped_foreign"], 0, "{ve}");
    assert_eq!(ve["states_rejected"], 0, "no spoofed state reached the VE");
    assert_eq!(ve["packets"]["dropped_decode"], 0, "foreign datagrams never reach the decoder");
    assert_eq!(ve["packets"]["dropped_unauthenticated"], 0, "nor the seal");
    assert!(dev["peak_f_e_recv"].as_f64().unwrap() < 20.0);
}

/// A smoke test in real time, two processes: the rules it passes through (Lost after the
/// timeout, the ramp, the re-handshake with a new VE, the force coming back) are checked
/// exactly, tick by tick, in `tests/host_sessions.rs`; here only what holds whatever the
/// machine's load does to the timing.
#[test]
fn watchdog_fades_the_force_when_the_ve_dies_and_a_new_ve_resumes() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let dir = scratch("watchdog");
    let csv = dir.join("device.csv");
    let (ve_port, dev_port) = (free_port(), free_port());
    let (ve_addr, dev_addr) = (format!("127.0.0.1:{ve_port}"), format!("127.0.0.1:{dev_port}"));
    let serve_args = strings(&[
        "serve",
        "--bind",
        &ve_addr,
        "--peer",
        &dev_addr,
        "--delay",
        "0.02",
        "--duration",
        "30",
        "--until-bye",
        "--json",
    ]);
    let (ve_keys, device_keys) = key_options(&dir, 1);
    let serve_args: Vec<String> = serve_args.into_iter().chain(ve_keys).collect();
    let first_ve = spawn(&serve_args);
    let mut device_args = strings(&[
        "device",
        "--bind",
        &dev_addr,
        "--peer",
        &ve_addr,
        "--delay",
        "0.02",
        "--duration",
        "8",
        "--watchdog-timeout-ms",
        "100",
        "--watchdog-ramp-ms",
        "200",
        "--json",
        "--trace",
    ]);
    device_args.push(csv.display().to_string());
    device_args.extend(device_keys.into_iter().flatten());
    let device = spawn(&device_args);
    // Killed while the session runs, and restarted 0.6 s later (at least: a loaded machine
    // only makes the gap longer).
    std::thread::sleep(Duration::from_millis(5500));
    let mut first_ve = first_ve;
    first_ve.kill().unwrap(); // SIGKILL: no Bye, no goodbye
    first_ve.wait().unwrap();
    std::thread::sleep(Duration::from_millis(600));
    let second_ve = spawn(&serve_args);
    let (ok, out, err) = finish(device, Duration::from_secs(30));
    let dev = report(ok, &out, &err);
    let (ok, out, err) = finish(second_ve, Duration::from_secs(10));
    let ve2 = report(ok, &out, &err);

    let t = read_csv(&csv);
    let (link, gain, force) = (&t["link"], &t["gain"], &t["force"]);
    let max_force = 20.0;
    for (k, f) in force.iter().enumerate() {
        assert!(f.is_finite() && f.abs() <= max_force + 1e-12, "tick {k}: force {f}");
        if k > 0 {
            // A ramp, never a step: at most 1/200 of full gain per 1 ms tick.
            assert!((gain[k] - gain[k - 1]).abs() <= 1.0 / 200.0 + 1e-9, "gain step at tick {k}");
        }
    }
    let connected_first = link.iter().position(|l| *l == 1.0).expect("connected to the first VE");
    let lost = connected_first
        + link[connected_first..].iter().position(|l| *l == 2.0).expect("VE death noticed");
    // Lost is declared 100 ms after the last packet; the force is zero 200 ms later at most.
    let ramp_end = lost + 200;
    let back =
        lost + link[lost..].iter().position(|l| *l == 1.0).expect("a new VE resumes the session");
    assert!(back > ramp_end, "the second VE started 0.6 s after the kill");
    for k in ramp_end..back {
        assert_eq!(force[k], 0.0, "force must be zero at tick {k} ({} ms after Lost)", k - lost);
        assert_eq!(gain[k], 0.0);
    }
    assert!(gain[lost - 1] > 0.99, "full force before the VE died");
    assert!(gain[back..].contains(&1.0), "full force again after recovery");
    assert!(force[back..].iter().any(|f| f.abs() > 0.05), "the new VE pushes back");
    // The device pressed on in the dark; the new VE brings the force back, never at the clamp.
    let clamped = force[back..].iter().filter(|f| f.abs() >= max_force - 1e-9).count();
    assert_eq!(clamped, 0, "ticks at the force clamp after the restart");
    assert!(dev["peer_joins"].as_u64().unwrap() >= 2, "{dev}");
    assert!(dev["link_events"].as_u64().unwrap() >= 3, "Waiting→Connected→Lost→Connected: {dev}");
    assert_eq!(ve2["peer_joins"], 1, "{ve2}");
    assert!(ve2["active_steps"].as_u64().unwrap() > 1000, "{ve2}");
}

#[test]
fn demo_runs_a_bounded_session_and_reports_it_as_json() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let transports: &[&str] =
        if cfg!(feature = "zenoh") { &["udp", "shm", "zenoh"] } else { &["udp", "shm"] };
    for &transport in transports {
        let demo =
            spawn(&strings(&["demo", "--transport", transport, "--duration", "3", "--json"]));
        let (ok, out, err) = finish(demo, Duration::from_secs(60));
        let r = report(ok, &out, &err);
        assert_eq!(r["bounded"], true, "{r}");
        assert_eq!(r["transport"], transport);
        assert_eq!(r["delays"], "fig5-both");
        // One device: the report's one row.
        let device = &r["users"][0];
        assert_eq!(r["users"].as_array().map(Vec::len), Some(1), "{r}");
        let steps = device["steps"].as_u64().unwrap();
        assert!((2900..=3100).contains(&steps), "{steps} steps in 3 s at 1 kHz");
        // Both directions carried traffic and every packet the VE got came from the device.
        assert!(device["device_packets"]["sent"].as_u64().unwrap() >= steps);
        assert!(r["ve_packets"]["received"].as_u64().unwrap() > 1000);
        assert_eq!(r["ve_packets"]["dropped_foreign"], 0);
        // The RTT is what the emulator imposes: τ1 + τ2 of fig5-both is at least 0.75 s.
        let rtt = device["rtt_ms"]["p50_ms"].as_f64().unwrap();
        assert!((750.0..2300.0).contains(&rtt), "RTT p50 {rtt} ms");
        for key in [
            "period_error_p50_us",
            "period_error_p99_us",
            "period_error_p999_us",
            "period_error_max_us",
        ] {
            assert!(device["device_loop"][key].as_f64().is_some(), "{key} missing: {r}");
        }
    }
}

/// A device-clocked VE's account of `steps` device ticks: every one is a VE step of its own
/// (`clocked`), or one the VE's own clock made while the device was silent (a stalled device
/// catches up in a burst; the loop's `skipped_ticks`), or a state that never reached the VE
/// (one that fell a whole receive buffer, iceoryx2's 64 frames, behind; `states_skipped`).
fn every_device_tick_is_a_ve_step(
    name: &str,
    steps: u64,
    clocked: &serde_json::Value,
    ve_loop: &serde_json::Value,
    ve_packets: &serde_json::Value,
) {
    let count = |v: &serde_json::Value| v.as_u64().unwrap_or_else(|| panic!("{name}: {v}"));
    let (clocked, stood_in) = (count(clocked), count(&ve_loop["skipped_ticks"]));
    let never_used = count(&ve_packets["states_skipped"]);
    assert_eq!(
        clocked + stood_in + never_used,
        steps,
        "{name}: VE steps {clocked} clocked, {stood_in} on its own clock, {never_used} states \
         never used, for {steps} device ticks\n{ve_loop}\n{ve_packets}"
    );
    assert!(never_used * 100 < steps, "{name}: {never_used} of {steps} states never used");
}

#[test]
fn a_device_clocked_ve_steps_once_per_device_state_and_keeps_mmsp_exact() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    // fig4 (τ1 = 1 s, τ2 = 0.5 s) with the VE stepped by the device's packets, over sealed UDP
    // and over iceoryx2: x_h exactly the simulator's and F_e within the tube, as with two
    // clocks, and one VE step per device state.
    let dir = scratch("clocked-keys");
    let (ve_keys, device_keys) = key_options(&dir, 1);
    let mut udp = udp_addresses();
    udp.serve.extend(ve_keys);
    udp.device.extend(device_keys.into_iter().flatten());
    for (mut ends, name) in [(udp, "clocked-udp"), (shm_ends("clocked"), "clocked-shm")] {
        ends.serve.extend(strings(&["--clock", "device"]));
        let (dev, ve) = fig4_session_matches_the_simulator(ends, name);
        assert_eq!(ve["clock"], "device", "{ve}");
        let steps = dev["steps"].as_u64().unwrap();
        every_device_tick_is_a_ve_step(
            name,
            steps,
            &ve["device_clocked_steps"],
            &ve["loop"],
            &ve["packets"],
        );
        // Each state an own step stood in for was answered with the last force again.
        assert_eq!(ve["replies_repeated"], ve["loop"]["skipped_ticks"], "{name}: {ve}");
        let active = ve["active_steps"].as_u64().unwrap();
        assert!(active.abs_diff(steps) <= 2, "{name}: {active} VE steps for {steps} device ticks");
        assert_eq!(dev["packets"]["emulated_lost"], 0);
    }
}

#[test]
fn a_device_clocked_demo_answers_within_the_device_s_tick() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    for transport in ["udp", "shm"] {
        let args = ["demo", "--transport", transport, "--duration", "3", "--delay", "0"];
        let mut args = strings(&args);
        args.extend(strings(&["--clock", "device", "--json"]));
        let (ok, out, err) = finish(spawn(&args), Duration::from_secs(60));
        let r = report(ok, &out, &err);
        assert_eq!(r["bounded"], true, "{r}");
        assert_eq!(r["ve_clock"], "device", "{r}");
        let device = &r["users"][0];
        let steps = device["steps"].as_u64().unwrap();
        let clocked = &r["ve_device_clocked_steps"];
        every_device_tick_is_a_ve_step(transport, steps, clocked, &r["ve_loop"], &r["ve_packets"]);
        assert_eq!(r["ve_replies_repeated"], r["ve_loop"]["skipped_ticks"], "{transport}: {r}");
        // A VE stepped by the device's packets answers within the tick in which it was
        // asked: the device's next tick finds the force that echoes its state already there
        // (counted, not timed; its round trip is the round-trip bench's). Some may miss it
        // where the OS held a process back for a tick.
        let answered = device["ticks_answered"].as_u64().unwrap();
        assert!(
            answered * 10 >= steps * 9,
            "{transport}: {answered} of {steps} ticks found their answer (RTT {})",
            device["rtt_ms"]
        );
    }
    // A shared VE keeps its own clock, and says so.
    let args = strings(&["demo", "--scenario", "shared-push", "--users", "2", "--clock", "device"]);
    let (ok, _, err) = finish(spawn(&args), Duration::from_secs(20));
    assert!(!ok);
    assert!(err.contains("--clock device: a shared VE keeps its own clock"), "{err}");
}

/// Mean and standard deviation of `values` over their last `n` entries.
fn late_stats(values: &[f64], n: usize) -> (f64, f64) {
    let late = &values[values.len() - n..];
    let mean = late.iter().sum::<f64>() / n as f64;
    let var = late.iter().map(|f| (f - mean).powi(2)).sum::<f64>() / n as f64;
    (mean, var.sqrt())
}

/// An impedance hand (K_h = 1000 N/m, B_h = 5 N·s/m) held 5 cm inside fig4's wall, 25 ms each
/// way, over authenticated UDP between two processes: `scenario` on both ends. Returns the
/// device's trace and the VE's report.
fn hand_contact_session(
    scenario: &str,
) -> (std::collections::HashMap<String, Vec<f64>>, serde_json::Value) {
    let dir = scratch(scenario);
    let dev_csv = dir.join("device.csv");
    let (ve_keys, device_keys) = key_options(&dir, 1);
    let mut ends = udp_addresses();
    ends.serve.extend(ve_keys);
    ends.device.extend(device_keys[0].clone());
    let mut serve =
        strings(&["serve", "--scenario", scenario, "--duration", "30", "--until-bye", "--json"]);
    serve.extend(ends.serve);
    // 21.4 N of steady contact force: above the default 20 N limit, which would clip it.
    let mut device = strings(&["device", "--scenario", scenario, "--duration", "6", "--json"]);
    device.extend(strings(&["--max-force", "40", "--trace", &dev_csv.display().to_string()]));
    device.extend(ends.device);
    let ve = spawn(&serve);
    let (ok, out, err) = finish(spawn(&device), Duration::from_secs(40));
    let dev_report = report(ok, &out, &err);
    assert_eq!(dev_report["packets"]["authenticated"], true, "{dev_report}");
    let (ok, out, err) = finish(ve, Duration::from_secs(10));
    (read_csv(&dev_csv), report(ok, &out, &err))
}

#[test]
fn an_online_hand_estimate_travels_with_the_device_state_and_holds_the_contact_live() {
    // Operator-aware MMSP estimating the hand on the device, the estimate carried to the VE's
    // model copy in each DeviceState (wire flag FLAG_HAND): the contact force holds the
    // undelayed loop's 21.4 N without chatter, where plain MMSP chatters by newtons. If the VE
    // did not apply the device's estimate, its copy x_s would not cancel the device's x_c
    // and the contact would be neither steady nor at the undelayed force.
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let (online, ve) = hand_contact_session("hand-contact-online");
    assert_eq!(ve["bounded"], true, "{ve}");
    let (mean, std) = late_stats(&online["f_e_recv"], 2000);
    assert!(std < 0.2, "online estimate, live: F_e std {std} N over the last 2 s");
    assert!((mean - 21.43).abs() < 0.05 * 21.43, "online estimate, live: F_e {mean} N");

    let (plain, _) = hand_contact_session("hand-contact");
    let (_, std) = late_stats(&plain["f_e_recv"], 2000);
    assert!(std > 1.0, "plain MMSP should chatter with this hand, live: F_e std {std} N");
}

#[test]
fn realtime_loops_run_as_asked_or_say_in_one_line_why_not() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let one_line = |out: &std::process::Output| {
        let err = String::from_utf8_lossy(&out.stderr).trim().to_owned();
        assert!(!out.status.success(), "must fail: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        err
    };
    // What no system grants is refused before anything runs.
    let cpu = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_steadyhand")).args(args).output().unwrap()
    };
    let err = one_line(&cpu(&["device", "--insecure", "--duration", "1", "--cpu", "100000"]));
    assert!(err.contains("cannot pin the loop to CPU 100000: no such CPU"), "{err}");
    let err = one_line(&cpu(&["serve", "--insecure", "--duration", "1", "--realtime=0"]));
    assert!(err.contains("--realtime") && err.contains("[1, 99]"), "{err}");
    // A real-time loop that never sleeps would be throttled by the kernel: refused.
    let err = one_line(&cpu(&[
        "device",
        "--insecure",
        "--duration",
        "1",
        "--realtime",
        "--wait",
        "spin",
    ]));
    assert!(err.contains("--wait spin with --realtime"), "{err}");

    // The demo with both loops in real time, pinned: they run so, and say so, or the system's
    // refusal comes back as one line naming what was refused and how to allow it.
    let demo = spawn(&strings(&["demo", "--realtime", "--cpu", "0", "--duration", "2", "--json"]));
    let (ok, out, err) = finish(demo, Duration::from_secs(60));
    if ok {
        let r = report(ok, &out, &err);
        let cpus = std::thread::available_parallelism().map_or(1, usize::from);
        assert_eq!(r["users"][0]["device_realtime"], "SCHED_FIFO 50, memory locked, CPU 0", "{r}");
        let ve_cpu = if cpus > 1 { 1 } else { 0 };
        assert_eq!(r["ve_realtime"], format!("SCHED_FIFO 50, memory locked, CPU {ve_cpu}"), "{r}");
        assert_eq!(r["bounded"], true, "{r}");
        assert!(r["users"][0]["steps"].as_u64().unwrap() >= 1900, "{r}");
    } else {
        let err = err.trim();
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(
            err.contains("cannot run the loop in real time: SCHED_FIFO priority 50 refused")
                || err.contains("cannot lock the loop's memory"),
            "{err}"
        );
    }
}

/// Both ends over Zenoh peer mode on loopback: the VE listens on `endpoint`, the device
/// connects, in scene `scene`; with keys.
#[cfg(feature = "zenoh")]
fn zenoh_ends(dir: &std::path::Path, endpoint: &str, scene: &str) -> Ends {
    let (ve_keys, device_keys) = key_options(dir, 1);
    let common = strings(&["--transport", "zenoh", "--zenoh-scene", scene]);
    let mut serve = common.clone();
    serve.extend(strings(&["--zenoh-listen", endpoint]));
    serve.extend(ve_keys);
    let mut device = common;
    device.extend(strings(&["--zenoh-connect", endpoint]));
    device.extend(device_keys.into_iter().flatten());
    Ends { serve, device }
}

#[cfg(feature = "zenoh")]
#[test]
fn zenoh_two_processes_fig4_authenticated_and_matching_the_simulator() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let dir = scratch("zenoh-fig4");
    let ends = zenoh_ends(&dir, &common::zenoh_endpoint(), "fig4test");
    let (dev, ve) = fig4_session_matches_the_simulator(ends, "zenoh");
    for r in [&dev, &ve] {
        assert_eq!(r["transport"], "zenoh", "{r}");
        assert_eq!(r["packets"]["authenticated"], true, "sealed end to end over Zenoh: {r}");
        assert!(r["packets"]["handshakes"].as_u64().unwrap() >= 1, "{r}");
        assert_eq!(r["packets"]["dropped_unauthenticated"], 0, "{r}");
    }
}

/// A VE over Zenoh killed mid-session and started again: the device's Zenoh session finds
/// it again on its own, a new handshake is made and the session resumes; meanwhile a third
/// party publishes garbage and forged clear-text frames on the device's state key, which the
/// new VE drops and counts without letting them near the world.
#[cfg(feature = "zenoh")]
#[test]
fn zenoh_ve_restart_resumes_and_what_others_publish_on_the_key_is_dropped_and_counted() {
    use steadyhand::transport::zenoh_link::state_key;
    use steadyhand::transport::{Link, ZenohConfig, ZenohLink};

    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let dir = scratch("zenoh-restart");
    let endpoint = common::zenoh_endpoint();
    let scene = "restart";
    let ends = zenoh_ends(&dir, &endpoint, scene);
    let mut serve = strings(&["serve", "--duration", "30", "--until-bye", "--json"]);
    serve.extend(strings(&["--delay", "0.02"]));
    serve.extend(ends.serve);
    let csv = dir.join("device.csv");
    let mut device = strings(&["device", "--duration", "8", "--delay", "0.02", "--json"]);
    device.extend(strings(&["--trace", &csv.display().to_string()]));
    device.extend(ends.device);
    let mut first_ve = spawn(&serve);
    let dev = spawn(&device);
    std::thread::sleep(Duration::from_millis(3000));
    first_ve.kill().unwrap(); // SIGKILL: no Bye, the Zenoh session just vanishes
    first_ve.wait().unwrap();
    std::thread::sleep(Duration::from_millis(600));
    let second_ve = spawn(&serve);
    // The intruder: a Zenoh peer on the same router publishing on user0's state key.
    let intruder_config = ZenohConfig { connect: vec![endpoint.clone()], ..ZenohConfig::default() };
    let mut intruder = ZenohLink::with_keys(
        &intruder_config,
        state_key(scene, "user0").unwrap(),
        format!("steadyhand/{scene}/intruder/force"),
    )
    .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let mut published = 0;
    for (i, frame) in common::random_frames(7, 500).into_iter().enumerate() {
        let forged = common::forged_force(1 << 40 | i as u64, 15.0);
        for f in [frame, forged, b"not a frame".to_vec()] {
            if intruder.send(&f).is_ok() {
                published += 1;
            }
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    assert!(published > 1000, "{published}");
    let (ok, out, err) = finish(dev, Duration::from_secs(30));
    let dev = report(ok, &out, &err);
    let (ok, out, err) = finish(second_ve, Duration::from_secs(10));
    let ve2 = report(ok, &out, &err);

    assert_eq!(dev["bounded"], true, "{dev}");
    assert!(dev["peer_joins"].as_u64().unwrap() >= 2, "{dev}");
    assert!(dev["packets"]["handshakes"].as_u64().unwrap() >= 2, "a new handshake: {dev}");
    assert_eq!(ve2["peer_joins"], 1, "{ve2}");
    assert!(ve2["active_steps"].as_u64().unwrap() > 1500, "the session resumed: {ve2}");
    let t = read_csv(&csv);
    let back = t["link"].iter().rposition(|l| *l != 1.0).expect("the link was lost once");
    assert!(t["link"][back + 1..].len() > 1500, "connected again for the rest of the run");
    assert!(t["force"].iter().all(|f| f.is_finite() && f.abs() <= 20.0));
    // The intruder's frames never opened: dropped and counted by the new VE's secure link,
    // never a second peer, never an F_e of 15 N from nowhere.
    let dropped = ve2["packets"]["dropped_unauthenticated"].as_u64().unwrap();
    assert!(dropped > 500, "the intruder's frames were counted: {ve2}");
    assert!(ve2["peak_f_e"].as_f64().unwrap() < 10.0, "{ve2}");
}
