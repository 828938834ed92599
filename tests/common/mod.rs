//! What the integration tests share: running the `steadyhand` program as a real process with
//! bounded waits, a deterministic wire for the sans-IO nodes, and the comparison of a live
//! signal with the simulator's.
#![allow(dead_code)] // each test binary uses its own part

use std::collections::{HashMap, VecDeque};
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use steadyhand::scenario::Delays;
use steadyhand::transport::{Body, DeviceState, EnvironmentForce, MAX_DOF, Packet, encode_to_vec};
use steadyhand::world::config::WorldConfig;
use steadyhand::{DelayProfile, Scenario, UserConfig};

/// The `steadyhand` program under test.
pub fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_steadyhand")
}

/// A fresh scratch folder for test `name` of this process.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("steadyhand-test-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Fresh key pairs in `dir` for a VE and `devices` devices: the VE's options (`--key`, and a
/// `--peer-key` per device) and each device's (`--key`, `--peer-key` of the VE). UDP sessions
/// are authenticated unless `--insecure`, so every UDP test end takes one of these.
pub fn key_options(dir: &Path, devices: usize) -> (Vec<String>, Vec<Vec<String>>) {
    use steadyhand::transport::keys::{public_key_path, write_key_pair};
    let pair = |name: &str| {
        let private = dir.join(name);
        let _ = std::fs::remove_file(&private);
        let _ = std::fs::remove_file(public_key_path(&private));
        write_key_pair(&private).unwrap();
        (private.display().to_string(), public_key_path(&private).display().to_string())
    };
    let (ve_private, ve_public) = pair("ve.key");
    let mut ve = vec!["--key".to_owned(), ve_private];
    let devices = (0..devices)
        .map(|i| {
            let (private, public) = pair(&format!("device{i}.key"));
            ve.extend(["--peer-key".to_owned(), public]);
            vec!["--key".to_owned(), private, "--peer-key".to_owned(), ve_public.clone()]
        })
        .collect();
    (ve, devices)
}

/// A free UDP port on 127.0.0.1 (bound and released; loopback only).
pub fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A Zenoh endpoint on a loopback TCP port that was free a moment ago.
#[allow(dead_code)]
pub fn zenoh_endpoint() -> String {
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    format!("tcp/127.0.0.1:{port}")
}

/// `steadyhand ARGS` with stdout and stderr captured and no stdin.
pub fn spawn(args: &[String]) -> Child {
    Command::new(bin())
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn steadyhand")
}

/// Waits for a child at most `limit`, killing it after that; returns (success, stdout, stderr).
pub fn finish(mut child: Child, limit: Duration) -> (bool, String, String) {
    use std::io::Read;
    let start = Instant::now();
    let ok = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status.success();
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            break false;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let (mut out, mut err) = (String::new(), String::new());
    child.stdout.take().unwrap().read_to_string(&mut out).unwrap();
    // (None once `stderr_line` took it.)
    if let Some(mut stderr) = child.stderr.take() {
        stderr.read_to_string(&mut err).unwrap();
    }
    (ok, out, err)
}

/// Waits at most `limit` (a hang bound) for a line of `child`'s stderr containing `needle`
/// and returns it: a step that waits for what a process says it did, not for a time. The
/// stderr is then the reader thread's, which drains the rest so the child never blocks on
/// a full pipe; [`finish`] reports it empty.
pub fn stderr_line(child: &mut Child, needle: &str, limit: Duration) -> String {
    use std::io::BufRead;
    let stderr = child.stderr.take().expect("stderr captured (spawn)");
    let (tx, rx) = std::sync::mpsc::channel();
    let needle_owned = needle.to_owned();
    std::thread::spawn(move || {
        let mut lines = std::io::BufReader::new(stderr).lines().map_while(Result::ok);
        let mut before = String::new();
        let found = lines.by_ref().find(|line| {
            before.push_str(line);
            before.push('\n');
            line.contains(&needle_owned)
        });
        let _ = tx.send(found.ok_or(before));
        lines.for_each(drop);
    });
    match rx.recv_timeout(limit) {
        Ok(Ok(line)) => line,
        Ok(Err(said)) => panic!("the process ended without saying `{needle}`; it said:\n{said}"),
        Err(_) => panic!("the process did not say `{needle}` within {limit:?}"),
    }
}

/// The JSON report a successful process printed.
pub fn report(ok: bool, out: &str, err: &str) -> serde_json::Value {
    assert!(ok, "process failed\nstdout: {out}\nstderr: {err}");
    serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("bad JSON ({e}): {out}\n{err}"))
}

/// The JSON reports of `children`, each waited for at most `limit` (each must succeed).
pub fn reports(
    children: impl IntoIterator<Item = Child>,
    limit: Duration,
) -> Vec<serde_json::Value> {
    children
        .into_iter()
        .map(|child| {
            let (ok, out, err) = finish(child, limit);
            report(ok, &out, &err)
        })
        .collect()
}

/// Owned strings of `v`.
pub fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| (*s).to_owned()).collect()
}

/// A CSV written by `--trace`, column name → values.
pub fn read_csv(path: &Path) -> HashMap<String, Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(str::to_owned).collect();
    let mut cols: HashMap<String, Vec<f64>> =
        header.iter().map(|h| (h.clone(), Vec::new())).collect();
    for line in lines {
        for (h, v) in header.iter().zip(line.split(',')) {
            cols.get_mut(h).unwrap().push(v.parse().unwrap());
        }
    }
    cols
}

/// The 95th percentile over k of the distance from `live[k]` to the range the simulated
/// signal spans within ±`window` steps of k: the two loops run on different clocks, so
/// samples may arrive a few ticks earlier or later than in the simulation, but the signal
/// must stay in that tube. A percentile, not the largest distance, so that a loop the OS
/// stalls for a few ms (its missed ticks then run in a burst) is still checked rather than
/// excused; the exact, tick-by-tick comparison of the same session is in
/// `tests/sans_io_session.rs`, on a manual clock.
pub fn tube_error(live: &[f64], sim: &[f64], window: usize) -> f64 {
    let mut errors: Vec<f64> = live
        .iter()
        .enumerate()
        .map(|(k, v)| {
            let lo = k.saturating_sub(window).min(sim.len() - 1);
            let hi = (k + window + 1).min(sim.len()).max(lo + 1);
            let (min, max) = sim[lo..hi]
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), s| (a.min(*s), b.max(*s)));
            (min - v).max(v - max).max(0.0)
        })
        .collect();
    errors.sort_by(f64::total_cmp);
    errors[(errors.len() * 95 / 100).min(errors.len() - 1)]
}

/// One direction of a deterministic network for the sans-IO nodes: frames due at a tick.
#[derive(Default)]
pub struct Wire {
    queue: VecDeque<(u64, Vec<u8>)>,
}

impl Wire {
    /// Sends `packet` to arrive at tick `due`.
    pub fn send(&mut self, due: u64, packet: &Packet) {
        self.queue.push_back((due, encode_to_vec(packet).unwrap()));
    }

    /// The frames due by tick `k`, in send order (constant delays never reorder).
    pub fn due(&mut self, k: u64) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        while self.queue.front().is_some_and(|(due, _)| *due <= k) {
            out.push(self.queue.pop_front().unwrap().1);
        }
        out
    }
}

/// Milliseconds as a node time.
pub fn ms(k: u64) -> Duration {
    Duration::from_millis(k)
}

/// A well-formed 1-DOF frame of `body` with `sequence`, as an attacker would forge it (a
/// valid checksum, no seal).
pub fn forged_frame(sequence: u64, body: Body) -> Vec<u8> {
    encode_to_vec(&Packet { dof: 1, sequence, sent_ns: 1, echo_ns: 0, body }).unwrap()
}

/// A forged 1-DOF EnvironmentForce of `f` newtons with `sequence`.
pub fn forged_force(sequence: u64, f: f64) -> Vec<u8> {
    let mut v = [0.0; MAX_DOF];
    v[0] = f;
    forged_frame(sequence, Body::EnvironmentForce(EnvironmentForce { f: v, energy: 0.0 }))
}

/// Well-formed frames with random fields and a valid checksum (the fuzzed frames of the
/// issue's table), `count` of them, a stream seeded by `seed`.
pub fn random_frames(seed: u64, count: usize) -> Vec<Vec<u8>> {
    let mut x = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut next = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    (0..count)
        .map(|_| {
            let r = next();
            let value = (r % 2000) as f64 - 1000.0;
            let body = match r % 3 {
                0 => Body::hello(next(), 1000.0),
                1 => Body::DeviceState(DeviceState {
                    x: [value; MAX_DOF],
                    v: [value; MAX_DOF],
                    energy: 0.0,
                    hand: None,
                }),
                _ => {
                    let mut f = [0.0; MAX_DOF];
                    f[0] = value;
                    Body::EnvironmentForce(EnvironmentForce { f, energy: 0.0 })
                }
            };
            forged_frame(next() % 4, body)
        })
        .collect()
}

/// fig4's device, operator and wall for three users in one probe world, with short constant
/// delays of their own.
pub fn three_users() -> Scenario {
    let mut s = Scenario::preset("fig4").unwrap();
    s.name = "three-on-fig4".into();
    let delays = |d1: f64, d2: f64| Delays {
        tau1: DelayProfile::Constant { delay: d1 },
        tau2: DelayProfile::Constant { delay: d2 },
    };
    s.users = [(0.02, 0.02), (0.04, 0.03), (0.01, 0.01)]
        .into_iter()
        .map(|(d1, d2)| UserConfig { delays: Some(delays(d1, d2)), ..UserConfig::default() })
        .collect();
    s.world = Some(WorldConfig::Probes);
    s
}
