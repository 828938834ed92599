//! Round trip device → VE → device carrying real packets, through our stack and through the
//! bare transport doing the same exchange with the same payload sizes, in the same run.
//!
//! - **ours**: the runtime's nodes on its `Host`, as the CLI runs them. One exchange is one
//!   device tick — the `DeviceNode` steps the simulated fig4 device and the MMSP device half
//!   and sends x_h as a 1-DOF DeviceState (64 bytes) — and the wait for the answer: the VE
//!   side's `Host` waits for the datagram (`Host::wait_datagram`), ticks its `EnvironmentNode`
//!   (decode, newest wins, playout, MMSP VE half, one fig4 VE step) and sends the
//!   EnvironmentForce (56 bytes) back; the device's host waits for it the same way. Over
//!   iceoryx2 ours uses the thread-safe `ipc_threadsafe` service (the host's links are `Send`).
//! - **bare**: the same two messages (64 bytes there, 56 back) through the plain transport —
//!   `std::sync::mpsc` between threads, `std::net::UdpSocket` blocking send/recv, iceoryx2
//!   publish/subscribe of `[u8; 64]` / `[u8; 56]` busy-polled with `yield_now` between polls
//!   (the wait our `ShmLink` uses for its first 200 µs) — and no encode, decode or VE work.
//!
//! Transports: in-process (two threads, [`InProcessLink`] vs `mpsc::sync_channel`); UDP on
//! 127.0.0.1 between two processes; iceoryx2 shared memory between two processes. The VE side
//! of the two-process cases is this bench binary re-executed with `STEADYHAND_BENCH_CHILD`.
//!
//! Each exchange is measured in alternating blocks of ours and bare (so drift on a shared
//! machine hits both alike), every round trip recorded in an `hdrhistogram`; the table gives
//! p50/p99/p99.9/max and the ratio ours/bare. Then criterion measures the mean of each.
//!
//! `cargo bench --bench round_trip`; `STEADYHAND_BENCH_RT_BLOCKS` (default 10 blocks of 1000
//! round trips per side) sizes the table run. See docs/BENCHMARKS.md.

use std::io::{BufRead, BufReader};
use std::net::{SocketAddr, UdpSocket};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use criterion::Criterion;
use hdrhistogram::Histogram;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use steadyhand::runtime::{
    DeviceNode, DeviceNodeConfig, DeviceSpec, EnvironmentNode, EnvironmentNodeConfig, Host,
    LinkSpec, SimulatedDevice,
};
use steadyhand::transport::{InProcessLink, Link, ShmConfig, ShmLinkThreadsafe, ShmRole, UdpLink};
use steadyhand::{Scenario, VirtualEnvironment};

const REQUEST_LEN: usize = 64;
const REPLY_LEN: usize = 56;
const QUIT: u8 = 0xff;
const WAIT: Duration = Duration::from_secs(2);

/// One device → VE → device exchange, timed.
trait Exchange {
    fn once(&mut self) -> Duration;
    fn finish(self: Box<Self>);
}

// ---------------------------------------------------------------- the VE side ("ours")

/// The VE end of our stack: the runtime's `EnvironmentNode` (inbox, handshake, playout, MMSP
/// VE half, fig4 VE) on its `Host`, clocked by the device's packets: every datagram that
/// arrives is followed by one tick, which answers a DeviceState with an EnvironmentForce.
/// Returns when the device says Bye (or nothing is heard for 10 s).
fn serve_ours(link: Box<dyn Link + Send>) {
    let s = Scenario::preset("fig4").expect("preset");
    let world = VirtualEnvironment::<1>::new(&s.environment, s.dt).expect("VE");
    let config =
        EnvironmentNodeConfig { session_id: 2, ..EnvironmentNodeConfig::from_scenario(&s) };
    let node = EnvironmentNode::new(world, config).expect("VE node");
    let mut host = Host::new(node, LinkSpec::custom(link)).expect("VE host");
    let mut idle = Instant::now();
    while idle.elapsed() < Duration::from_secs(10) && !host.node().peer_left() {
        if host.wait_datagram(host.elapsed(), Duration::from_millis(100)).expect("receive") {
            host.step(host.elapsed()).expect("VE tick");
            idle = Instant::now();
        }
    }
    let end = host.elapsed();
    let _ = host.finish(end);
}

/// The device end of our stack: the runtime's `DeviceNode` (simulated fig4 device, MMSP device
/// half, watchdog, force limiter) on its `Host`. One exchange is one device tick (which sends
/// x_h) and the wait for the EnvironmentForce it causes.
struct Ours {
    host: Host<DeviceNode<1, SimulatedDevice<1>>>,
    peer: Option<Peer>,
}

enum Peer {
    Thread(JoinHandle<()>),
    Process(Child),
}

impl Ours {
    fn new(link: Box<dyn Link + Send>, peer: Peer) -> Self {
        let s = Scenario::preset("fig4").expect("preset");
        let device = SimulatedDevice::<1>::new(&s, DeviceSpec::new(20.0)).expect("device");
        let config = DeviceNodeConfig { session_id: 1, ..DeviceNodeConfig::from_scenario(&s) };
        let node = DeviceNode::new(device, config).expect("device node");
        let host = Host::new(node, LinkSpec::custom(link)).expect("device host");
        Self { host, peer: Some(peer) }
    }
}

impl Exchange for Ours {
    fn once(&mut self) -> Duration {
        let before = self.host.node().stats().forces_received;
        let start = Instant::now();
        self.host.step(self.host.elapsed()).expect("device tick");
        loop {
            let now = self.host.elapsed();
            if !self.host.wait_datagram(now, WAIT).expect("receive") {
                panic!("no reply from the VE within {WAIT:?}");
            }
            if self.host.node().stats().forces_received > before {
                return start.elapsed();
            }
        }
    }

    fn finish(self: Box<Self>) {
        let Self { host, mut peer } = *self;
        let end = host.elapsed();
        host.finish(end).expect("bye");
        match peer.take() {
            Some(Peer::Thread(t)) => t.join().expect("VE thread"),
            Some(Peer::Process(mut c)) => {
                let _ = c.wait();
            }
            None => {}
        }
    }
}

// ---------------------------------------------------------------- bare transports

struct BareThreads {
    tx: SyncSender<[u8; REQUEST_LEN]>,
    rx: Receiver<[u8; REPLY_LEN]>,
    thread: Option<JoinHandle<()>>,
    n: u8,
}

impl BareThreads {
    fn new() -> Self {
        let (tx, peer_rx) = sync_channel::<[u8; REQUEST_LEN]>(16);
        let (peer_tx, rx) = sync_channel::<[u8; REPLY_LEN]>(16);
        let thread = std::thread::spawn(move || {
            while let Ok(req) = peer_rx.recv() {
                if req[0] == QUIT {
                    return;
                }
                let mut reply = [0u8; REPLY_LEN];
                reply.copy_from_slice(&req[..REPLY_LEN]);
                if peer_tx.send(reply).is_err() {
                    return;
                }
            }
        });
        Self { tx, rx, thread: Some(thread), n: 0 }
    }
}

impl Exchange for BareThreads {
    fn once(&mut self) -> Duration {
        self.n = self.n.wrapping_add(1) % 200;
        let req = [self.n; REQUEST_LEN];
        let start = Instant::now();
        self.tx.send(req).expect("send");
        let reply = self.rx.recv().expect("recv");
        let d = start.elapsed();
        assert_eq!(reply[0], self.n);
        d
    }

    fn finish(mut self: Box<Self>) {
        let _ = self.tx.send([QUIT; REQUEST_LEN]);
        if let Some(t) = self.thread.take() {
            t.join().expect("echo thread");
        }
    }
}

struct BareUdp {
    socket: UdpSocket,
    peer: SocketAddr,
    child: Child,
    n: u8,
}

impl Exchange for BareUdp {
    fn once(&mut self) -> Duration {
        self.n = self.n.wrapping_add(1) % 200;
        let req = [self.n; REQUEST_LEN];
        let mut buf = [0u8; 256];
        let start = Instant::now();
        self.socket.send_to(&req, self.peer).expect("send");
        loop {
            let (len, _) = self.socket.recv_from(&mut buf).expect("recv (timeout?)");
            if len == REPLY_LEN && buf[0] == self.n {
                return start.elapsed();
            }
        }
    }

    fn finish(mut self: Box<Self>) {
        let _ = self.socket.send_to(&[QUIT; REQUEST_LEN], self.peer);
        let _ = self.child.wait();
    }
}

fn bare_udp_echo(socket: UdpSocket) {
    socket.set_read_timeout(Some(Duration::from_secs(10))).expect("timeout");
    let mut buf = [0u8; 256];
    while let Ok((len, from)) = socket.recv_from(&mut buf) {
        if buf[0] == QUIT {
            return;
        }
        let reply = &buf[..REPLY_LEN.min(len)];
        let _ = socket.send_to(reply, from);
    }
}

type ShmPub<const L: usize> = Publisher<ipc::Service, [u8; L], ()>;
type ShmSub<const L: usize> = Subscriber<ipc::Service, [u8; L], ()>;

struct BareShmPorts<const TX: usize, const RX: usize> {
    publisher: ShmPub<TX>,
    subscriber: ShmSub<RX>,
    // Keep services and node alive as long as the ports.
    _services: Vec<Box<dyn std::any::Any>>,
    _node: Node<ipc::Service>,
}

fn bare_shm_ports<const TX: usize, const RX: usize>(
    prefix: &str,
    tx: &str,
    rx: &str,
) -> BareShmPorts<TX, RX> {
    set_log_level_from_env_or(LogLevel::Error);
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("node");
    let open = |suffix: &str| ServiceName::new(&format!("{prefix}/{suffix}")).expect("name");
    let start = Instant::now();
    let tx_service = loop {
        match node.service_builder(&open(tx)).publish_subscribe::<[u8; TX]>().open_or_create() {
            Ok(s) => break s,
            Err(e) if start.elapsed() < Duration::from_secs(2) => {
                let _ = e;
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(e) => panic!("open {tx}: {e:?}"),
        }
    };
    let rx_service = loop {
        match node.service_builder(&open(rx)).publish_subscribe::<[u8; RX]>().open_or_create() {
            Ok(s) => break s,
            Err(e) if start.elapsed() < Duration::from_secs(2) => {
                let _ = e;
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(e) => panic!("open {rx}: {e:?}"),
        }
    };
    let publisher = tx_service.publisher_builder().create().expect("publisher");
    let subscriber = rx_service.subscriber_builder().create().expect("subscriber");
    BareShmPorts {
        publisher,
        subscriber,
        _services: vec![Box::new(tx_service), Box::new(rx_service)],
        _node: node,
    }
}

struct BareShm {
    ports: BareShmPorts<REQUEST_LEN, REPLY_LEN>,
    child: Child,
    n: u8,
}

impl Exchange for BareShm {
    fn once(&mut self) -> Duration {
        self.n = self.n.wrapping_add(1) % 200;
        let start = Instant::now();
        self.ports.publisher.send_copy([self.n; REQUEST_LEN]).expect("send");
        loop {
            if let Some(sample) = self.ports.subscriber.receive().expect("receive") {
                if sample.payload()[0] == self.n {
                    return start.elapsed();
                }
            } else {
                std::thread::yield_now();
                assert!(start.elapsed() < WAIT, "no bare iceoryx2 reply");
            }
        }
    }

    fn finish(mut self: Box<Self>) {
        let _ = self.ports.publisher.send_copy([QUIT; REQUEST_LEN]);
        let _ = self.child.wait();
    }
}

fn bare_shm_echo(prefix: &str) {
    let ports = bare_shm_ports::<REPLY_LEN, REQUEST_LEN>(prefix, "to_device", "to_ve");
    println!("ready");
    let mut idle = Instant::now();
    while idle.elapsed() < Duration::from_secs(10) {
        match ports.subscriber.receive().expect("receive") {
            Some(sample) => {
                idle = Instant::now();
                let req = *sample.payload();
                drop(sample);
                if req[0] == QUIT {
                    return;
                }
                let mut reply = [0u8; REPLY_LEN];
                reply.copy_from_slice(&req[..REPLY_LEN]);
                ports.publisher.send_copy(reply).expect("send");
            }
            None => std::thread::yield_now(),
        }
    }
}

// ---------------------------------------------------------------- child processes

const CHILD: &str = "STEADYHAND_BENCH_CHILD";

fn spawn_child(role: &str, arg: &str) -> (Child, String) {
    let mut child = Command::new(std::env::current_exe().expect("exe"))
        .env(CHILD, role)
        .env("STEADYHAND_BENCH_ARG", arg)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn the VE process");
    let mut line = String::new();
    BufReader::new(child.stdout.take().expect("stdout")).read_line(&mut line).expect("ready line");
    assert!(line.starts_with("ready"), "child said {line:?}");
    (child, line.trim().trim_start_matches("ready").trim().to_owned())
}

/// Runs the VE side when this binary is a child; returns false otherwise.
fn run_child() -> bool {
    let Ok(role) = std::env::var(CHILD) else { return false };
    let arg = std::env::var("STEADYHAND_BENCH_ARG").unwrap_or_default();
    match role.as_str() {
        "udp-bare" | "udp-ours" => {
            let socket = UdpSocket::bind("127.0.0.1:0").expect("bind");
            println!("ready {}", socket.local_addr().expect("addr"));
            if role == "udp-bare" {
                bare_udp_echo(socket);
            } else {
                let peer: SocketAddr = arg.parse().expect("peer address");
                serve_ours(Box::new(UdpLink::from_socket(socket, peer).expect("link")));
            }
        }
        "shm-bare" => bare_shm_echo(&arg),
        "shm-ours" => {
            let link = ShmLinkThreadsafe::with_config(ShmRole::Environment, &ShmConfig::new(&arg))
                .expect("shm link");
            println!("ready");
            serve_ours(Box::new(link));
        }
        other => panic!("unknown child role {other}"),
    }
    true
}

// ---------------------------------------------------------------- setup per transport

/// The (bare, ours) exchanges of one transport.
type Pair = (Box<dyn Exchange>, Box<dyn Exchange>);
/// A transport's name and how to set up its exchanges.
type Setup = (&'static str, fn() -> Pair);

fn in_process() -> Pair {
    let (device, ve) = InProcessLink::pair();
    let thread = std::thread::spawn(move || serve_ours(Box::new(ve)));
    (Box::new(BareThreads::new()), Box::new(Ours::new(Box::new(device), Peer::Thread(thread))))
}

fn udp() -> Pair {
    let bare_socket = UdpSocket::bind("127.0.0.1:0").expect("bind");
    bare_socket.set_read_timeout(Some(WAIT)).expect("timeout");
    let (bare_child, bare_addr) = spawn_child("udp-bare", "");
    let bare = BareUdp {
        socket: bare_socket,
        peer: bare_addr.parse().expect("addr"),
        child: bare_child,
        n: 0,
    };

    let our_socket = UdpSocket::bind("127.0.0.1:0").expect("bind");
    let our_addr = our_socket.local_addr().expect("addr").to_string();
    let (our_child, peer) = spawn_child("udp-ours", &our_addr);
    let link = UdpLink::from_socket(our_socket, peer.parse().expect("addr")).expect("link");
    (Box::new(bare), Box::new(Ours::new(Box::new(link), Peer::Process(our_child))))
}

fn shm() -> Pair {
    let prefix = format!("steadyhand-bench-{}", std::process::id());
    let bare_prefix = format!("{prefix}/bare");
    let ports = bare_shm_ports::<REQUEST_LEN, REPLY_LEN>(&bare_prefix, "to_ve", "to_device");
    let (bare_child, _) = spawn_child("shm-bare", &bare_prefix);
    let bare = BareShm { ports, child: bare_child, n: 0 };

    let our_prefix = format!("{prefix}/ours");
    let link = ShmLinkThreadsafe::with_config(ShmRole::Device, &ShmConfig::new(&our_prefix))
        .expect("shm link");
    let (our_child, _) = spawn_child("shm-ours", &our_prefix);
    (Box::new(bare), Box::new(Ours::new(Box::new(link), Peer::Process(our_child))))
}

// ---------------------------------------------------------------- measurement

fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 10_000_000_000, 3).expect("bounds")
}

struct Row {
    name: &'static str,
    bare: Histogram<u64>,
    ours: Histogram<u64>,
}

fn measure(
    name: &'static str,
    bare: &mut dyn Exchange,
    ours: &mut dyn Exchange,
    blocks: usize,
) -> Row {
    for _ in 0..500 {
        bare.once();
        ours.once();
    }
    let (mut hb, mut ho) = (histogram(), histogram());
    for _ in 0..blocks {
        for _ in 0..1000 {
            hb.saturating_record(bare.once().as_nanos() as u64);
        }
        for _ in 0..1000 {
            ho.saturating_record(ours.once().as_nanos() as u64);
        }
    }
    Row { name, bare: hb, ours: ho }
}

fn us(h: &Histogram<u64>, q: f64) -> f64 {
    h.value_at_quantile(q) as f64 / 1e3
}

fn print_table(rows: &[Row]) {
    println!();
    println!("round trip device -> VE -> device (µs; ratio = ours / bare)");
    println!("| transport | side | p50 | p99 | p99.9 | max | samples | ratio p50 | ratio p99 |");
    println!("|---|---|---:|---:|---:|---:|---:|---:|---:|");
    for r in rows {
        for (side, h) in [("bare", &r.bare), ("ours", &r.ours)] {
            let ratio = |q: f64| {
                if side == "ours" {
                    format!("{:.2}", us(&r.ours, q) / us(&r.bare, q))
                } else {
                    String::new()
                }
            };
            println!(
                "| {} | {side} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {} | {} |",
                r.name,
                us(h, 0.5),
                us(h, 0.99),
                us(h, 0.999),
                h.max() as f64 / 1e3,
                h.len(),
                ratio(0.5),
                ratio(0.99)
            );
        }
    }
    println!();
}

fn main() {
    if run_child() {
        return;
    }
    let blocks: usize =
        std::env::var("STEADYHAND_BENCH_RT_BLOCKS").ok().and_then(|v| v.parse().ok()).unwrap_or(10);
    let mut criterion = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2))
        .configure_from_args();
    let mut rows = Vec::new();
    let setups: [Setup; 3] = [
        ("in-process (threads)", in_process),
        ("UDP 127.0.0.1 (processes)", udp),
        ("iceoryx2 (processes)", shm),
    ];
    for (name, setup) in setups {
        let (mut bare, mut ours) = setup();
        rows.push(measure(name, &mut *bare, &mut *ours, blocks));
        let mut g = criterion.benchmark_group(format!("round_trip/{name}"));
        for (side, ex) in [("bare", &mut bare), ("ours", &mut ours)] {
            g.bench_function(side, |b| b.iter_custom(|iters| (0..iters).map(|_| ex.once()).sum()));
        }
        g.finish();
        bare.finish();
        ours.finish();
    }
    print_table(&rows);
    criterion.final_summary();
}
