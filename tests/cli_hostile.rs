//! The `steadyhand` program fed what a new user (or a hostile one) might type: out-of-range
//! numbers, a trace of a session meant to last months, unusable peer addresses, a closed
//! stdout, a demo killed from outside. Every run is bounded: a child that outlives its limit
//! is killed and the test fails.

#![cfg(unix)]

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_steadyhand");

/// How long any one run may take before the test calls it a hang.
const LIMIT: Duration = Duration::from_secs(30);

struct Run {
    status: ExitStatus,
    stdout: String,
    stderr: String,
}

/// Reads a child's pipe on a thread, so a chatty child never blocks on a full pipe.
fn drain(pipe: Option<impl Read + Send + 'static>) -> std::thread::JoinHandle<String> {
    std::thread::spawn(move || {
        let mut s = String::new();
        if let Some(mut p) = pipe {
            let _ = p.read_to_string(&mut s);
        }
        s
    })
}

/// Waits for `child` at most `limit`; kills it and fails the test if it is still running.
fn wait_bounded(child: &mut Child, limit: Duration, what: &str) -> ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("try_wait") {
            return status;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("`{what}` still running after {limit:?}: killed");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Runs `cmd` to completion within `LIMIT`, stdin closed, stdout and stderr captured.
fn run(cmd: &mut Command) -> Run {
    let what = format!("{cmd:?}");
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("binary runs");
    let (out, err) = (drain(child.stdout.take()), drain(child.stderr.take()));
    let status = wait_bounded(&mut child, LIMIT, &what);
    Run { status, stdout: out.join().unwrap(), stderr: err.join().unwrap() }
}

fn steadyhand(args: &[&str]) -> Run {
    run(Command::new(BIN).args(args))
}

fn tempdir(name: &str) -> PathBuf {
    let dir =
        std::env::temp_dir().join(format!("steadyhand-hostile-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A VE's and a device's key options (`--key`, `--peer-key`), with fresh pairs in `dir`.
fn key_options(dir: &Path) -> (Vec<String>, Vec<String>) {
    use steadyhand::transport::keys::{public_key_path, write_key_pair};
    let (ve, device) = (dir.join("ve.key"), dir.join("device.key"));
    for k in [&ve, &device] {
        let _ = std::fs::remove_file(k);
        let _ = std::fs::remove_file(public_key_path(k));
        write_key_pair(k).unwrap();
    }
    let args = |own: &Path, peer: &Path| {
        vec![
            "--key".to_owned(),
            own.display().to_string(),
            "--peer-key".to_owned(),
            public_key_path(peer).display().to_string(),
        ]
    };
    (args(&ve, &device), args(&device, &ve))
}

fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn signal(child: &Child, sig: libc::c_int) {
    // SAFETY: kill(2) on a child we spawned and have not reaped.
    assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, sig) }, 0, "kill");
}

/// Asserts a one-line error on stderr containing every one of `needles`, and no panic.
fn one_line_error(r: &Run, needles: &[&str], what: &str) {
    let err = r.stderr.trim_end();
    assert!(!err.contains("panicked"), "{what}: panicked:\n{err}");
    assert_eq!(err.lines().count(), 1, "{what}: not one line:\n{err}");
    assert!(err.starts_with("error: "), "{what}: {err}");
    for n in needles {
        assert!(err.contains(n), "{what}: `{n}` missing from: {err}");
    }
}

#[test]
fn out_of_range_numbers_are_refused_with_one_line_naming_the_option_and_exit_2() {
    // (arguments, the option the message must name, the range it must state)
    let cases: &[(&[&str], &str, &str)] = &[
        (&["device", "--duration", "1e300"], "'--duration <S>'", "(0, 31536000] s"),
        (&["serve", "--duration", "nan"], "'--duration <S>'", "(0, 31536000] s"),
        (&["serve", "--duration", "0"], "'--duration <S>'", "(0, 31536000] s"),
        (&["demo", "--duration", "1e300"], "'--duration <S>'", "(0, 3600] s"),
        (&["demo", "--duration", "0"], "'--duration <S>'", "(0, 3600] s"),
        (&["sim", "fig4", "--duration", "1e300"], "'--duration <S>'", "(0, 3600] s"),
        (&["compare", "fig4", "--duration", "0"], "'--duration <S>'", "(0, 3600] s"),
        (&["device", "--wait-for-peer", "1e300"], "'--wait-for-peer ", "[0, 86400] s"),
        (&["serve", "--delay", "1e300"], "'--delay <S>'", "[0, 60] s"),
        (&["device", "--delay=-0.1"], "'--delay <S>'", "[0, 60] s"),
        (&["demo", "--delay", "inf"], "'--delay <S>'", "[0, 60] s"),
        (&["serve", "--rate", "1e-300"], "'--rate ", "[1, 100000] Hz"),
        (&["device", "--rate", "1e-12", "--duration", "0.2"], "'--rate ", "[1, 100000] Hz"),
        (&["serve", "--rate", "1e-12", "--duration", "0.2"], "'--rate ", "[1, 100000] Hz"),
        (&["demo", "--rate", "0"], "'--rate ", "[1, 100000] Hz"),
        (&["serve", "--loss", "nan"], "'--loss ", "[0, 1]"),
        (&["serve", "--loss=-0.5"], "'--loss ", "[0, 1]"),
        (&["device", "--loss", "1.5"], "'--loss ", "[0, 1]"),
        (&["demo", "--loss", "nan"], "'--loss ", "[0, 1]"),
        (&["serve", "--jitter=-1"], "'--jitter <J>'", "[0, 10] s"),
        (&["serve", "--jitter", "nan"], "'--jitter <J>'", "[0, 10] s"),
        (&["demo", "--jitter", "1e300"], "'--jitter <J>'", "[0, 10] s"),
        (&["serve", "--seed", "18446744073709551615"], "'--seed ", "[0, 9007199254740991]"),
        (&["device", "--max-force", "0"], "'--max-force ", "(0, 1000] N"),
        (&["device", "--max-force", "nan"], "'--max-force ", "(0, 1000] N"),
        (&["device", "--watchdog-timeout-ms", "0"], "'--watchdog-timeout-ms ", "[1, 60000] ms"),
        (&["device", "--watchdog-ramp-ms", "99999999"], "'--watchdog-ramp-ms ", "[0, 60000] ms"),
        (&["sim", "fig4", "--delay-estimate", "1e300"], "'--delay-estimate <S>'", "[0, 120] s"),
        (&["compare", "fig4", "--delay-estimate", "nan"], "'--delay-estimate <S>'", "[0, 120] s"),
        (&["margins", "fig4", "--delay", "1e300"], "'--delay <S>'", "[0, 120] s"),
        (&["margins", "fig4", "--delay-estimate=-1"], "'--delay-estimate <S>'", "[0, 120] s"),
        (&["margins", "fig4", "--order", "0"], "'--order ", "[1, 16]"),
        (&["margins", "fig4", "--order", "100000000"], "'--order ", "[1, 16]"),
        (&["margins", "fig4", "--mass-ratios", "0.5:2:100000000"], "'--mass-ratios ", "[1, 1000]"),
        (
            &["margins", "fig4", "--friction-ratios", "nan:1:3"],
            "'--friction-ratios ",
            "[0.001, 1000]",
        ),
        (
            &["margins", "fig4", "--hand-stiffness", "1e300"],
            "'--hand-stiffness ",
            "[0, 1000000] N/m",
        ),
        (&["margins", "fig4", "--hand-damping=-1"], "'--hand-damping ", "[0, 10000] N·s/m"),
    ];
    for (args, option, range) in cases {
        let what = args.join(" ");
        let r = steadyhand(args);
        assert_eq!(r.status.code(), Some(2), "{what}: {:?}\n{}", r.status, r.stderr);
        one_line_error(&r, &["invalid value", option, "must be in", range], &what);
        assert!(r.stdout.is_empty(), "{what}: printed {}", r.stdout);
    }
    // The exact shape, once.
    let r = steadyhand(&["device", "--duration", "1e300"]);
    assert_eq!(
        r.stderr.trim_end(),
        "error: invalid value '1e300' for '--duration <S>': must be in (0, 31536000] s"
    );
}

#[test]
fn a_trace_of_a_session_meant_to_last_months_is_streamed_and_ends_cleanly_on_sigterm() {
    let dir = tempdir("trace");
    let (ve_trace, dev_trace) = (dir.join("ve.csv"), dir.join("device.csv"));
    let (ve, dev) = (format!("127.0.0.1:{}", free_port()), format!("127.0.0.1:{}", free_port()));
    let keys = key_options(&dir);
    let node = |role: &str, bind: &str, peer: &str, trace: &Path| {
        let mut cmd = Command::new(BIN);
        cmd.args([role, "--bind", bind, "--peer", peer, "--delay", "0", "--json"])
            .args(if role == "serve" { &keys.0 } else { &keys.1 })
            .args(["--duration", "1e7", "--trace"])
            .arg(trace)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        cmd.spawn().expect("binary runs")
    };
    let mut serve = node("serve", &ve, &dev, &ve_trace);
    let mut device = node("device", &dev, &ve, &dev_trace);
    let pipes = |c: &mut Child| (drain(c.stdout.take()), drain(c.stderr.take()));
    let (serve_out, serve_err) = pipes(&mut serve);
    let (device_out, device_err) = pipes(&mut device);

    // Rows reach the file while the session runs (the 64 KiB buffer fills in well under a
    // second at 1 kHz): nothing waits for the end, so nothing is held in memory.
    let start = Instant::now();
    let size = |p: &Path| std::fs::metadata(p).map_or(0, |m| m.len());
    while size(&dev_trace) < 100_000 || size(&ve_trace) < 100_000 {
        if start.elapsed() > LIMIT || device.try_wait().unwrap().is_some() {
            let _ = (serve.kill(), device.kill(), serve.wait(), device.wait());
            panic!(
                "traces did not grow: device {} B, VE {} B\ndevice: {}\nVE: {}",
                size(&dev_trace),
                size(&ve_trace),
                device_err.join().unwrap(),
                serve_err.join().unwrap()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    signal(&device, libc::SIGTERM);
    let device_status = wait_bounded(&mut device, LIMIT, "device after SIGTERM");
    signal(&serve, libc::SIGTERM);
    let serve_status = wait_bounded(&mut serve, LIMIT, "serve after SIGTERM");
    for (name, status, out, err) in [
        ("device", device_status, device_out, device_err),
        ("serve", serve_status, serve_out, serve_err),
    ] {
        let (out, err) = (out.join().unwrap(), err.join().unwrap());
        assert!(status.success(), "{name}: {status:?}\n{err}");
        assert!(!err.contains("panicked"), "{name}: {err}");
        let report: serde_json::Value = serde_json::from_str(out.trim()).expect("JSON report");
        assert!(report["steps"].as_u64().unwrap() > 0, "{name}: {report}");
    }
    for (path, first) in [(&dev_trace, "t,wall,f_h,x_m"), (&ve_trace, "wall,x_mr,v_mr")] {
        let text = std::fs::read_to_string(path).unwrap();
        let mut lines = text.lines();
        let header = lines.next().unwrap();
        assert!(header.starts_with(first), "{}: {header}", path.display());
        let columns = header.split(',').count();
        let mut rows = 0;
        for line in lines {
            let values: Vec<f64> = line.split(',').map(|v| v.parse().unwrap()).collect();
            assert_eq!(values.len(), columns, "{}: {line}", path.display());
            rows += 1;
        }
        assert!(rows > 100, "{}: {rows} rows", path.display());
        assert!(text.ends_with('\n'), "{}: last row cut", path.display());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_trace_path_that_cannot_be_created_fails_at_once_naming_it() {
    let bad = "/nonexistent-steadyhand-dir/trace.csv";
    let peer = format!("127.0.0.1:{}", free_port());
    let r = steadyhand(&[
        "device",
        "--bind",
        "127.0.0.1:0",
        "--peer",
        &peer,
        "--duration",
        "1",
        "--trace",
        bad,
    ]);
    assert_eq!(r.status.code(), Some(1), "{}", r.stderr);
    one_line_error(&r, &[bad], "device --trace");
    assert!(!r.stderr.contains("no VE answered"), "{}", r.stderr);
}

#[test]
fn unusable_peer_addresses_are_one_line_errors_at_startup() {
    for peer in
        ["127.0.0.1:0", "0.0.0.0:7700", "255.255.255.255:7700", "224.0.0.1:7700", "[::1]:7700"]
    {
        for role in ["device", "serve"] {
            // (Clear text: the address is what is wrong, not the keys.)
            let mut args = vec![
                role,
                "--bind",
                "127.0.0.1:0",
                "--peer",
                peer,
                "--duration",
                "0.5",
                "--insecure",
            ];
            if role == "device" {
                // Today's code waited this long and then said only "no VE answered".
                args.extend(["--wait-for-peer", "2"]);
            }
            let r = steadyhand(&args);
            let what = format!("{role} --peer {peer}");
            assert_eq!(r.status.code(), Some(1), "{what}: {:?} {}", r.status, r.stderr);
            one_line_error(&r, &["bad peer address", peer], &what);
            assert!(r.stdout.is_empty(), "{what}: ran anyway: {}", r.stdout);
        }
    }
}

/// Zenoh settings that cannot work: one line naming what is wrong, before anything runs. The
/// scenarios cover a single-user VE, a shared VE (its `ZenohServer`) and a device.
#[cfg(feature = "zenoh")]
#[test]
fn unusable_zenoh_settings_are_one_line_errors_at_startup() {
    let cases: [(&[&str], &[&str]); 5] = [
        (&["serve", "--zenoh-listen", "127.0.0.1:7447"], &["bad endpoint `127.0.0.1:7447`"]),
        (&["device", "--zenoh-connect", "udp"], &["bad endpoint `udp`"]),
        (&["serve", "--zenoh-mode", "client"], &["client mode needs an endpoint to connect to"]),
        (&["device", "--zenoh-user", "a*"], &["bad user name `a*`"]),
        (
            &["serve", "--scenario", "shared-push", "--zenoh-scene", "x/y"],
            &["bad scene name `x/y`"],
        ),
    ];
    for (args, needles) in cases {
        let mut all = vec!["--transport", "zenoh", "--duration", "0.5", "--insecure"];
        all.splice(0..0, args.iter().copied());
        let r = steadyhand(&all);
        let what = all.join(" ");
        assert_eq!(r.status.code(), Some(1), "{what}: {:?} {}", r.status, r.stderr);
        one_line_error(&r, needles, &what);
        assert!(r.stdout.is_empty(), "{what}: ran anyway: {}", r.stdout);
    }
}

/// A pipe whose read end is already closed: writing to it fails with EPIPE.
fn closed_pipe() -> Stdio {
    use std::os::fd::FromRawFd;
    let mut fds = [0; 2];
    // SAFETY: pipe(2) fills two fds we then own.
    assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
    // SAFETY: fds[0] is ours; closing the read end leaves no reader.
    unsafe { libc::close(fds[0]) };
    // SAFETY: fds[1] is an open fd we own and hand over.
    unsafe { Stdio::from_raw_fd(fds[1]) }
}

/// Runs `args` with stdout a pipe nobody reads; stderr captured.
fn into_closed_pipe(args: &[&str]) -> (ExitStatus, String) {
    let what = args.join(" ");
    let mut child = Command::new(BIN)
        .args(args)
        .stdin(Stdio::null())
        .stdout(closed_pipe())
        .stderr(Stdio::piped())
        .spawn()
        .expect("binary runs");
    let err = drain(child.stderr.take());
    let status = wait_bounded(&mut child, LIMIT, &what);
    (status, err.join().unwrap())
}

#[test]
fn output_into_a_closed_pipe_ends_quietly() {
    use std::os::unix::process::ExitStatusExt;
    let dir = tempdir("pipe");
    let mcap = dir.join("fig4.mcap");
    let r = steadyhand(&["sim", "fig4", "--duration", "1", "--record", mcap.to_str().unwrap()]);
    assert!(r.status.success(), "{}", r.stderr);
    let peer = format!("127.0.0.1:{}", free_port());
    let keys = key_options(&dir);
    let serve: Vec<&str> =
        ["serve", "--bind", "127.0.0.1:0", "--peer", &peer, "--duration", "0.2", "--delay", "0"]
            .into_iter()
            .chain(keys.0.iter().map(String::as_str))
            .collect();
    for args in [
        &["inspect", mcap.to_str().unwrap()][..],
        &["inspect", mcap.to_str().unwrap(), "--json"],
        &["sim", "fig4", "--duration", "1"],
        &["presets"],
        &serve[..],
    ] {
        let what = args.join(" ");
        let (status, err) = into_closed_pipe(args);
        assert!(!err.contains("panicked"), "{what}: {err}");
        // Ended by SIGPIPE, as `cat` would be, not by a panic's exit status 101.
        assert_eq!(status.signal(), Some(libc::SIGPIPE), "{what}: {status:?}\n{err}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The pids whose parent is `pid` (from /proc/*/stat).
fn children_of(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(child) = entry.file_name().to_string_lossy().parse::<u32>() else { continue };
        if let Some((_, ppid)) = stat(child)
            && ppid == pid
        {
            out.push(child);
        }
    }
    out
}

/// (state, parent pid) of `pid`, `None` once it is gone.
fn stat(pid: u32) -> Option<(char, u32)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // "pid (comm) state ppid …": comm may hold spaces and parentheses.
    let rest = &text[text.rfind(')')? + 2..];
    let mut fields = rest.split(' ');
    let state = fields.next()?.chars().next()?;
    let ppid = fields.next()?.parse().ok()?;
    Some((state, ppid))
}

/// Starts a long demo and waits (bounded) until its `serve` child is there.
fn demo_with_child() -> (Child, u32) {
    let mut demo = Command::new(BIN)
        .args(["demo", "--duration", "600", "--delay", "0", "--json"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("binary runs");
    let start = Instant::now();
    loop {
        if let Some(&child) = children_of(demo.id()).first() {
            return (demo, child);
        }
        if start.elapsed() > LIMIT || demo.try_wait().unwrap().is_some() {
            let _ = (demo.kill(), demo.wait());
            panic!("the demo started no child");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Waits (bounded) until `pid` has exited: gone, or a zombie nobody reaped yet.
fn assert_ends(pid: u32, what: &str) {
    let start = Instant::now();
    while let Some((state, _)) = stat(pid) {
        if state == 'Z' || state == 'X' {
            return;
        }
        if start.elapsed() > LIMIT {
            // SAFETY: kill(2); do not leave the stray process behind.
            unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
            panic!("{what}: child {pid} still running after {LIMIT:?} (state {state})");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn the_demos_serve_child_ends_when_the_demo_is_killed() {
    let (mut demo, child) = demo_with_child();
    // Let the session get going: the child is a `serve` exchanging packets.
    std::thread::sleep(Duration::from_millis(500));
    assert!(stat(child).is_some(), "the child ended on its own");
    signal(&demo, libc::SIGKILL);
    let status = wait_bounded(&mut demo, LIMIT, "demo after SIGKILL");
    assert!(!status.success());
    assert_ends(child, "demo killed with SIGKILL");
}

#[test]
fn the_demo_stops_its_child_and_ends_on_sigterm_and_sigint() {
    for sig in [libc::SIGTERM, libc::SIGINT] {
        let (mut demo, child) = demo_with_child();
        std::thread::sleep(Duration::from_millis(500));
        signal(&demo, sig);
        wait_bounded(&mut demo, LIMIT, "demo after a signal");
        assert_ends(child, "demo stopped by a signal");
    }
}

#[cfg(target_os = "linux")]
#[test]
fn a_csv_the_disk_has_no_room_for_is_an_error_naming_the_file() {
    // One step's CSV fits in the writer's buffer: its write fails only at the last flush,
    // which a dropped buffer would have swallowed (exit 0, nothing written).
    let r = steadyhand(&["sim", "fig4", "--duration", "0.001", "--csv", "/dev/full"]);
    assert_eq!(r.status.code(), Some(1), "{}", r.stderr);
    one_line_error(&r, &["cannot write /dev/full", "No space left on device"], "sim --csv");
}
