//! How many users one VE serves: a shared VE at 1 kHz and K devices, each on a UDP socket of
//! its own and every datagram sealed (Noise), for K = 1, 8, 32, 64, with the probe world
//! (fig4's wall, one probe per user, 1 DOF) and with a rigid world of 50 bodies
//! (rapier3d-f64: `shared-push`'s floor, box and stop and 47 crates, 3 DOF, each user's probe
//! pressing down on a crate with 1 N).
//!
//! - **The VE**: this bench's process. An `EnvironmentNode` of K seats on a `LocalHost` over
//!   one UDP socket (`Transport::UdpServerSocket`, a `SealedServer` with the K devices' keys),
//!   paced at 1 kHz by a `Pacer`; between ticks the host sleeps on the socket
//!   (`Wait::Block`) and hands each datagram to the node as it arrives, as `Host::run` does.
//!   **Tick work** is one `Host::step`: what is left on the socket read, the node's tick (K
//!   VE halves, the world's step, K forces encoded) and the K sealed forces sent, each a
//!   `sendto`. Opening the K devices' datagrams between ticks is not in it; the VE's CPU
//!   share (`getrusage`, user + system over wall time) counts everything.
//! - **The load generator**: this bench binary re-executed (`STEADYHAND_BENCH_CAPACITY_CHILD`)
//!   with K device hosts (`DeviceNode` of a simulated device and the MMSP device half, keyed
//!   UDP to the VE), all stepped in one thread at 1 kHz; between ticks it polls every
//!   socket, so each device's round trip (its own measure: a force's echo of its state's
//!   timestamp, at the poll that took it in) is not rounded up to its next tick.
//!
//! Each case joins all K users, then measures for `STEADYHAND_BENCH_CAPACITY_SECONDS`
//! (default 10) s: tick work p50/p99/max, missed deadlines (ticks started more than a period
//! late), the VE's CPU share, and the users' round trips (the median of their p50s, the
//! largest of their p99s), with the generator's own missed deadlines to show it kept up.
//! The K = 1 rows are the single-user numbers of the same run.
//!
//! - **The floor** (`udp-floor` rows): what the kernel alone takes to send a tick's K
//!   datagrams, measured the same way in the same run: this process sends K datagrams of
//!   [`FLOOR_DATAGRAM_LEN`] bytes (about a sealed force frame) with `sendto` from one
//!   unconnected socket every 1 ms, to K sockets of a child process that polls them as the
//!   load generator polls its devices'. Its "tick work" is those K `sendto`s and nothing
//!   else: no node, no world, no sealing. The VE's tick work less the floor's is what the
//!   middleware adds. The `udp-floor-mmsg` rows send the same K datagrams with one
//!   `sendmmsg(2)`: what batching a tick's sends would give back.
//!
//! - **The rigid world alone** (`rigid-world` rows): the same world's step for K users, paced
//!   at 1 kHz in this process, with no network and no node: each probe's reference held 1 cm
//!   below where it starts (so it presses on its crate). Its "tick work" is the step.
//!
//! `cargo bench --bench capacity` (`-- probe`, `-- rigid` or `-- floor` runs those rows only,
//! `STEADYHAND_BENCH_CAPACITY_USERS=64` one K's); results in docs/BENCHMARKS.md.

use std::io::{BufRead, BufReader};
use std::net::{SocketAddr, UdpSocket};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use steadyhand::runtime::{
    DeviceNode, DeviceNodeConfig, DeviceSpec, EnvironmentNode, EnvironmentNodeConfig, LinkSpec,
    LocalHost, Pacer, SimulatedDevice, Transport,
};
use steadyhand::transport::{SecureConfig, StaticKeys, Wait};
use steadyhand::world::config::{ShapeConfig, WorldConfig};
use steadyhand::{DelayProfile, OperatorConfig, ProbeWorld, Scenario, Signal, UserConfig, World};

const CHILD: &str = "STEADYHAND_BENCH_CAPACITY_CHILD";
const USERS: [usize; 4] = [1, 8, 32, 64];
const RATE_HZ: f64 = 1000.0;
/// Crates beside `shared-push`'s floor, box and stop: 50 bodies.
const CRATES: usize = 47;
/// Longest wait for every user to join.
const JOIN_TIMEOUT: Duration = Duration::from_secs(20);

/// The length of the floor's datagrams: a 3-DOF force frame sealed is 89 bytes.
const FLOOR_DATAGRAM_LEN: usize = 100;

/// Which world the users share (or the floor: no world, only the sends).
#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Floor,
    FloorBatched,
    Probe,
    Rigid,
    RigidWorld,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Floor => "udp-floor",
            Kind::FloorBatched => "udp-floor-mmsg",
            Kind::Probe => "probe",
            Kind::Rigid => "rigid",
            Kind::RigidWorld => "rigid-world",
        }
    }

    fn parse(name: &str) -> Self {
        match name {
            "udp-floor" => Kind::Floor,
            "udp-floor-mmsg" => Kind::FloorBatched,
            "probe" => Kind::Probe,
            "rigid" => Kind::Rigid,
            other => panic!("no world {other}"),
        }
    }

    /// The shared scenario of `users` users in this world, without delays (the network is
    /// loopback's, not emulated).
    fn scenario(self, users: usize) -> Scenario {
        let mut s = match self {
            Kind::Probe | Kind::Floor | Kind::FloorBatched => {
                let mut s = Scenario::preset("fig4").unwrap();
                s.world = Some(WorldConfig::Probes);
                s.users = vec![UserConfig::default(); users];
                s
            }
            Kind::Rigid | Kind::RigidWorld => rigid_scene(users),
        };
        let zero = DelayProfile::Constant { delay: 0.0 };
        s.delays = steadyhand::scenario::Delays { tau1: zero.clone(), tau2: zero };
        for u in &mut s.users {
            u.delays = None;
        }
        s
    }
}

/// `shared-push` with 47 crates of 100 g (4 cm cubes, a 10 × 5 grid 8 cm apart) beside its
/// box and stop, and `users` users, user u's probe 1 cm above crate u mod 47 (offset a probe's
/// width for a second round), pressing down with 1 N.
fn rigid_scene(users: usize) -> Scenario {
    let mut s = Scenario::preset("shared-push").unwrap();
    let Some(WorldConfig::Rigid(world)) = &mut s.world else { unreachable!("a rigid preset") };
    let spot = |i: usize| [-0.4 + (i % 10) as f64 * 0.08, 0.25 + (i / 10) as f64 * 0.08];
    let template = world.bodies[1].clone(); // the box: dynamic, on the floor
    for i in 0..CRATES {
        let [x, y] = spot(i);
        let mut body = template.clone();
        body.name = format!("crate{i}");
        body.shape = ShapeConfig::Box { half_extents: vec![0.02; 3] };
        body.mass = Some(0.1);
        body.position = vec![x, y, 0.02];
        world.bodies.push(body);
    }
    world.target = None;
    let press = OperatorConfig::Force {
        signal: Signal::Constant { value: 1.0 },
        direction: Some(vec![0.0, 0.0, -1.0]),
    };
    let base = s.users[0].clone();
    s.users = (0..users)
        .map(|u| {
            let [x, y] = spot(u % CRATES);
            let shift = 0.02 * (u / CRATES) as f64;
            UserConfig {
                name: Some(format!("user{u}")),
                origin: Some(vec![x + shift, y, 0.05]),
                operator: Some(press.clone()),
                ..base.clone()
            }
        })
        .collect();
    s
}

/// The VE's keys and each device's, the same in both processes.
fn ve_keys() -> StaticKeys {
    StaticKeys::from_private([0xee; 32]).unwrap()
}

fn device_keys(user: usize) -> StaticKeys {
    StaticKeys::from_private([user as u8 + 1; 32]).unwrap()
}

/// Process CPU time so far (user + system).
fn cpu_time() -> Duration {
    let mut usage = std::mem::MaybeUninit::<libc::rusage>::zeroed();
    // SAFETY: getrusage fills the struct it is given; RUSAGE_SELF always exists.
    let usage = unsafe {
        libc::getrusage(libc::RUSAGE_SELF, usage.as_mut_ptr());
        usage.assume_init()
    };
    let tv = |t: libc::timeval| Duration::new(t.tv_sec as u64, t.tv_usec as u32 * 1000);
    tv(usage.ru_utime) + tv(usage.ru_stime)
}

/// One case's VE-side measurements.
struct VeRun {
    work: Histogram<u64>,
    missed: u64,
    cpu_share: f64,
}

/// Runs the VE of `users` users in `kind` for `seconds` s of measurement against a load
/// generator process; the VE's numbers and the generator's report lines.
fn run_ve<const N: usize, W: World<N>>(
    kind: Kind,
    users: usize,
    world: W,
    scenario: &Scenario,
    seconds: f64,
) -> (VeRun, Vec<serde_json::Value>) {
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = socket.local_addr().unwrap();
    let node = EnvironmentNode::new(world, EnvironmentNodeConfig::from_scenario(scenario).unwrap())
        .unwrap();
    let authorized = (0..users).map(|u| device_keys(u).public).collect();
    let spec = LinkSpec::new(Transport::UdpServerSocket { socket })
        .with_security(SecureConfig::responder(ve_keys(), authorized));
    let mut host = LocalHost::new_local(node, spec).unwrap();
    host.set_wait(Wait::Block);
    let mut child = Command::new(std::env::current_exe().unwrap())
        .env(CHILD, format!("{},{users},{addr},{seconds}", kind.name()))
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();

    let mut pacer = Pacer::new(RATE_HZ).unwrap();
    let offset = host.elapsed();
    let mut work = Histogram::<u64>::new_with_bounds(1, 1_000_000_000, 3).unwrap();
    let started = Instant::now();
    let mut window: Option<(Instant, Duration, u64)> = None;
    loop {
        let scheduled = pacer.wait_with(|left| {
            host.wait_datagram(left).unwrap();
        });
        let t0 = Instant::now();
        host.step(offset + scheduled).unwrap();
        let took = t0.elapsed();
        match window {
            None if (0..users).all(|u| host.node().is_active(u)) => {
                window = Some((Instant::now(), cpu_time(), pacer.summary().missed_deadlines));
            }
            None => assert!(started.elapsed() < JOIN_TIMEOUT, "{users} users did not all join"),
            Some((from, _, _)) => {
                work.saturating_record(took.as_nanos() as u64);
                if from.elapsed().as_secs_f64() >= seconds {
                    break;
                }
            }
        }
    }
    let (from, cpu_from, missed_from) = window.unwrap();
    let wall = from.elapsed();
    let cpu_share = (cpu_time() - cpu_from).as_secs_f64() / wall.as_secs_f64();
    let missed = pacer.summary().missed_deadlines - missed_from;
    // The devices say Bye after the window; the VE answers until they did.
    let drain = Instant::now();
    while !host.node().peers_left() && drain.elapsed() < Duration::from_secs(10) {
        let scheduled = pacer.wait_with(|left| {
            host.wait_datagram(left).unwrap();
        });
        host.step(offset + scheduled).unwrap();
    }
    let end = host.elapsed();
    host.finish(end).unwrap();
    let lines: Vec<serde_json::Value> = BufReader::new(child.stdout.take().unwrap())
        .lines()
        .map(|l| serde_json::from_str(&l.unwrap()).unwrap())
        .collect();
    assert!(child.wait().unwrap().success(), "the load generator failed");
    (VeRun { work, missed, cpu_share }, lines)
}

/// The load generator: `users` device hosts stepped at 1 kHz until every user has joined
/// and `seconds` s more (plus a margin), then Bye; prints each user's round trip and its own
/// missed deadlines as JSON lines.
fn load<const N: usize>(scenario: &Scenario, users: usize, ve: SocketAddr, seconds: f64) {
    let scenarios = scenario.user_scenarios().unwrap();
    let mut hosts: Vec<LocalHost<DeviceNode<N, SimulatedDevice<N>>>> = (0..users)
        .map(|u| {
            let s = &scenarios[u];
            let device = SimulatedDevice::<N>::new(s, DeviceSpec::new(20.0)).unwrap();
            let config = DeviceNodeConfig {
                user: u as u16,
                session_id: 1000 + u as u64,
                ..DeviceNodeConfig::from_scenario(s)
            };
            let node = DeviceNode::new(device, config).unwrap();
            let security = SecureConfig::initiator(device_keys(u), ve_keys().public);
            let spec = LinkSpec::udp("127.0.0.1:0".parse().unwrap(), ve, security);
            let mut host = LocalHost::new_local(node, spec).unwrap();
            host.set_wait(Wait::Spin);
            host
        })
        .collect();
    // Polling until 20 µs before each tick (the pacer's default spins the last 200 µs
    // without looking at the sockets), yielding the core between sweeps.
    let mut pacer = Pacer::new(RATE_HZ).unwrap().with_spin_window(Duration::from_micros(20));
    let offset = hosts[0].elapsed();
    let mut joined: Option<Instant> = None;
    // The VE measures `seconds` from when it saw every user; a second more covers the
    // handshake's last round trip.
    let run_for = Duration::from_secs_f64(seconds + 1.0);
    let missed_from = loop {
        let scheduled = pacer.wait_with(|_| {
            for host in &mut hosts {
                while host.wait_datagram(Duration::ZERO).unwrap() {}
            }
            std::thread::yield_now();
        });
        for host in &mut hosts {
            host.step(offset + scheduled).unwrap();
        }
        match joined {
            None if hosts.iter().all(|h| h.node().peer_known()) => joined = Some(Instant::now()),
            Some(at) if at.elapsed() >= run_for => break pacer.summary().missed_deadlines,
            _ => {}
        }
    };
    for (u, host) in hosts.into_iter().enumerate() {
        let rtt = host.node().rtt();
        let end = host.elapsed();
        host.finish(end).unwrap();
        let line =
            serde_json::json!({ "user": u, "rtt_p50_ms": rtt.p50_ms, "rtt_p99_ms": rtt.p99_ms });
        println!("{line}");
    }
    println!("{}", serde_json::json!({ "generator_missed": missed_from }));
}

/// The floor's VE side (module docs): waits for the child's K sockets to say hello, then
/// sends each a datagram every tick for `seconds` s, timing the K `sendto`s (`batched`: the
/// one `sendmmsg`).
fn run_floor(users: usize, seconds: f64, batched: bool) -> (VeRun, Vec<serde_json::Value>) {
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = socket.local_addr().unwrap();
    let mut child = Command::new(std::env::current_exe().unwrap())
        .env(CHILD, format!("{},{users},{addr},{seconds}", Kind::Floor.name()))
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    socket.set_read_timeout(Some(JOIN_TIMEOUT)).unwrap();
    let mut peers: Vec<SocketAddr> = Vec::with_capacity(users);
    let mut hello = [0u8; 16];
    while peers.len() < users {
        let (_, from) = socket.recv_from(&mut hello).expect("the floor's sockets said hello");
        if !peers.contains(&from) {
            peers.push(from);
        }
    }
    socket.set_nonblocking(true).unwrap();
    let datagram = [0x5a; FLOOR_DATAGRAM_LEN];
    let run = paced(seconds, || {
        if batched {
            send_batch(&socket, &peers, &datagram);
        } else {
            for peer in &peers {
                // A full buffer drops the datagram, as a VE's send would.
                let _ = socket.send_to(&datagram, peer);
            }
        }
    });
    let lines: Vec<serde_json::Value> = BufReader::new(child.stdout.take().unwrap())
        .lines()
        .map(|l| serde_json::from_str(&l.unwrap()).unwrap())
        .collect();
    assert!(child.wait().unwrap().success(), "the floor's child failed");
    (run, lines)
}

/// The rigid world alone (module docs): its step for `users` users at 1 kHz for `seconds` s.
fn run_world_alone(scenario: &Scenario, users: usize, seconds: f64) -> VeRun {
    let mut world = steadyhand::physics::RigidWorld::from_scenario(scenario).unwrap();
    let press = steadyhand::Vector::<3>::new(0.0, 0.0, -0.01);
    let references: Vec<_> = (0..users)
        .map(|u| (World::<3>::probe(&world, u).0 + press, steadyhand::Vector::<3>::zeros()))
        .collect();
    let mut f_e = vec![steadyhand::Vector::<3>::zeros(); users];
    let run = paced(seconds, || World::<3>::step(&mut world, &references, &mut f_e));
    assert!(f_e.iter().all(|f| f.iter().all(|x| x.is_finite())), "finite contact forces");
    run
}

/// Runs `tick` at 1 kHz for `seconds` s, sleeping between ticks: its time each tick, the
/// missed deadlines and the process's CPU share.
fn paced(seconds: f64, mut tick: impl FnMut()) -> VeRun {
    let mut pacer = Pacer::new(RATE_HZ).unwrap();
    let mut work = Histogram::<u64>::new_with_bounds(1, 1_000_000_000, 3).unwrap();
    let (from, cpu_from) = (Instant::now(), cpu_time());
    while from.elapsed().as_secs_f64() < seconds {
        pacer.wait_with(std::thread::sleep);
        let t0 = Instant::now();
        tick();
        work.saturating_record(t0.elapsed().as_nanos() as u64);
    }
    let cpu_share = (cpu_time() - cpu_from).as_secs_f64() / from.elapsed().as_secs_f64();
    VeRun { work, missed: pacer.summary().missed_deadlines, cpu_share }
}

/// `datagram` to every one of `peers` (IPv4) in one `sendmmsg(2)`.
fn send_batch(socket: &UdpSocket, peers: &[SocketAddr], datagram: &[u8]) {
    use std::os::fd::AsRawFd;
    let mut addrs: Vec<libc::sockaddr_in> = peers
        .iter()
        .map(|p| {
            let SocketAddr::V4(p) = p else { unreachable!("the floor's sockets are IPv4") };
            libc::sockaddr_in {
                sin_family: libc::AF_INET as libc::sa_family_t,
                sin_port: p.port().to_be(),
                sin_addr: libc::in_addr { s_addr: u32::from(*p.ip()).to_be() },
                sin_zero: [0; 8],
            }
        })
        .collect();
    let mut iov = libc::iovec { iov_base: datagram.as_ptr() as *mut _, iov_len: datagram.len() };
    let mut messages: Vec<libc::mmsghdr> = addrs
        .iter_mut()
        .map(|a| {
            // SAFETY: an all-zero msghdr is valid (no name, no data, no control).
            let mut hdr: libc::msghdr = unsafe { std::mem::zeroed() };
            hdr.msg_name = (a as *mut libc::sockaddr_in).cast();
            hdr.msg_namelen = std::mem::size_of::<libc::sockaddr_in>() as libc::socklen_t;
            hdr.msg_iov = &mut iov;
            hdr.msg_iovlen = 1;
            libc::mmsghdr { msg_hdr: hdr, msg_len: 0 }
        })
        .collect();
    // SAFETY: every header points at an address and the one iovec, all alive for the call;
    // the kernel only reads them (and writes msg_len). A short count drops the rest, as a
    // full buffer would.
    unsafe {
        libc::sendmmsg(socket.as_raw_fd(), messages.as_mut_ptr(), messages.len() as u32, 0);
    }
}

/// The floor's child: `users` sockets that say hello to `ve`, then are polled (as the load
/// generator polls its devices' sockets) for `seconds` s and a margin.
fn drain(users: usize, ve: SocketAddr, seconds: f64) {
    let sockets: Vec<UdpSocket> = (0..users)
        .map(|_| {
            let s = UdpSocket::bind("127.0.0.1:0").unwrap();
            s.set_nonblocking(true).unwrap();
            s.send_to(b"hello", ve).unwrap();
            s
        })
        .collect();
    let mut buf = [0u8; 2048];
    let mut received = 0u64;
    let until = Instant::now() + Duration::from_secs_f64(seconds + 1.0);
    while Instant::now() < until {
        for s in &sockets {
            while s.recv_from(&mut buf).is_ok() {
                received += 1;
            }
        }
        std::thread::yield_now();
    }
    println!("{}", serde_json::json!({ "received": received, "generator_missed": 0 }));
}

fn child(spec: &str) {
    let parts: Vec<&str> = spec.split(',').collect();
    let kind = Kind::parse(parts[0]);
    let users: usize = parts[1].parse().unwrap();
    let ve: SocketAddr = parts[2].parse().unwrap();
    let seconds: f64 = parts[3].parse().unwrap();
    let scenario = kind.scenario(users);
    match kind {
        Kind::Floor | Kind::FloorBatched => drain(users, ve, seconds),
        Kind::Probe => load::<1>(&scenario, users, ve, seconds),
        Kind::Rigid => load::<3>(&scenario, users, ve, seconds),
        Kind::RigidWorld => unreachable!("the rigid world alone has no child"),
    }
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

fn main() {
    if let Ok(spec) = std::env::var(CHILD) {
        child(&spec);
        return;
    }
    let filter: Vec<String> =
        std::env::args().skip(1).filter(|a| !a.starts_with('-') && a != "capacity").collect();
    let seconds: f64 = std::env::var("STEADYHAND_BENCH_CAPACITY_SECONDS")
        .map(|s| match s.parse::<f64>() {
            Ok(v) if v.is_finite() && (0.1..=3600.0).contains(&v) => v,
            _ => panic!("STEADYHAND_BENCH_CAPACITY_SECONDS: seconds from 0.1 to 3600, not `{s}`"),
        })
        .unwrap_or(10.0);
    let only: Option<usize> =
        std::env::var("STEADYHAND_BENCH_CAPACITY_USERS").ok().map(|k| match k.parse::<usize>() {
            Ok(n) if USERS.contains(&n) => n,
            _ => panic!("STEADYHAND_BENCH_CAPACITY_USERS: one of {USERS:?}, not `{k}`"),
        });
    let kinds = [Kind::Floor, Kind::FloorBatched, Kind::Probe, Kind::Rigid, Kind::RigidWorld];
    let chosen = |kind: &Kind| filter.is_empty() || filter.iter().any(|f| kind.name().contains(f));
    if !kinds.iter().any(chosen) {
        let names: Vec<&str> = kinds.iter().map(|k| k.name()).collect();
        panic!("no rows named like {filter:?}: the rows are {names:?}");
    }
    println!(
        "| world | users | tick work p50 (µs) | p99 (µs) | max (µs) | missed deadlines | VE CPU | \
         RTT p50 (ms) | RTT p99 (ms) | generator missed |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for kind in kinds.into_iter().filter(chosen) {
        for users in USERS.into_iter().filter(|k| only.is_none_or(|only| only == *k)) {
            let scenario = kind.scenario(users);
            let (ve, lines) = match kind {
                Kind::Floor => run_floor(users, seconds, false),
                Kind::FloorBatched => run_floor(users, seconds, true),
                Kind::RigidWorld => {
                    let alone = run_world_alone(&scenario, users, seconds);
                    (alone, vec![serde_json::json!({ "generator_missed": 0 })])
                }
                Kind::Probe => {
                    let world =
                        ProbeWorld::<1>::new(&scenario.environment, scenario.dt, users).unwrap();
                    run_ve(kind, users, world, &scenario, seconds)
                }
                Kind::Rigid => {
                    let world = steadyhand::physics::RigidWorld::from_scenario(&scenario).unwrap();
                    run_ve::<3, _>(kind, users, world, &scenario, seconds)
                }
            };
            let field = |v: &serde_json::Value, k: &str| v[k].as_f64();
            let mut p50s: Vec<f64> = lines.iter().filter_map(|l| field(l, "rtt_p50_ms")).collect();
            p50s.sort_by(f64::total_cmp);
            let p99 = lines.iter().filter_map(|l| field(l, "rtt_p99_ms")).fold(0.0, f64::max);
            let generator = lines.iter().find_map(|l| l["generator_missed"].as_u64()).unwrap();
            let rtt = if matches!(kind, Kind::Floor | Kind::FloorBatched) {
                let received = lines.iter().find_map(|l| l["received"].as_u64()).unwrap();
                assert!(received > 0, "the floor's datagrams arrived");
                "– | –".to_string()
            } else if kind == Kind::RigidWorld {
                "– | –".to_string()
            } else {
                assert_eq!(p50s.len(), users, "every user's round trip");
                format!("{:.3} | {p99:.3}", p50s[p50s.len() / 2])
            };
            println!(
                "| {} | {users} | {:.1} | {:.1} | {:.1} | {} | {:.0} % | {rtt} | {generator} |",
                kind.name(),
                us(ve.work.value_at_quantile(0.5)),
                us(ve.work.value_at_quantile(0.99)),
                us(ve.work.max()),
                ve.missed,
                100.0 * ve.cpu_share,
            );
        }
    }
}
