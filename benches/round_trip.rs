//! Round trip device → VE → device carrying real packets, through our stack and through the
//! bare transport doing the same exchange with the same payload sizes, in the same run, with
//! both sides waiting the same way: once both **spinning** (polling the link, yielding the CPU
//! between polls) and once both **blocking** (asleep in the kernel until the frame comes).
//!
//! - **ours**: the runtime's nodes on its `Host`, as the CLI runs them. One exchange is one
//!   device tick — the `DeviceNode` steps the simulated fig4 device and the MMSP device half
//!   and sends x_h as a 1-DOF DeviceState (64 bytes) — and the wait for the answer
//!   (`Host::wait_answer`: until `DeviceNode::answered`): lock step, so the tick does not
//!   read the link first (docs/ARCHITECTURE.md). The VE side is a device-clocked VE (`Host::run_clocked`, what
//!   `serve --clock device` runs): it waits for the datagram, ticks its `EnvironmentNode`
//!   (decode, newest wins, playout, MMSP VE half, one fig4 VE step) and sends the
//!   EnvironmentForce (56 bytes) back. Both hosts wait with `Wait::Spin` or `Wait::Block`.
//!   Both hosts are `LocalHost`s, as the CLI's are: over iceoryx2 their ports are the plain
//!   `ipc` service's (thread-bound, no locks), woken by its event service when blocking.
//! - **bare**: the same two messages (64 bytes there, 56 back) through the plain transport,
//!   with no encode, decode or VE work: `std::sync::mpsc` between threads (`try_recv` polled,
//!   or `recv`), `std::net::UdpSocket` connected (non-blocking `recv` polled, or a blocking
//!   `recv`), iceoryx2 publish/subscribe of `[u8; 64]` / `[u8; 56]` (`receive` polled, or a
//!   listener's `blocking_wait` on an event the sender notifies after each sample).
//!
//! Transports: in-process (two threads, [`InProcessLink`] vs `mpsc::sync_channel`); UDP on
//! 127.0.0.1 between two processes; iceoryx2 shared memory between two processes. The VE side
//! of the two-process cases is this bench binary re-executed with `STEADYHAND_BENCH_CHILD`.
//!
//! Each exchange is measured in alternating blocks of ours and bare (so drift on a shared
//! machine hits both alike), every round trip recorded in an `hdrhistogram`; the table gives
//! p50/p99/p99.9/max and the ratio ours/bare per waiting strategy. Then criterion measures the
//! mean of each. While one pair is measured the other pair's peer process is stopped
//! ([`Exchange::hold_peer`]), so that no idle spinner takes turns on the cores.
//!
//! `cargo bench --bench round_trip`; `STEADYHAND_BENCH_RT_BLOCKS` (default 10 blocks of 1000
//! round trips per side) sizes the table run; `cargo bench --bench round_trip -- UDP` runs
//! only the rows whose name contains `UDP` (likewise `iceoryx2`, `in-process`, `spin`,
//! `block`). `STEADYHAND_BENCH_RT_BARE_WORK_NS` (default 0) makes both bare sides spin that
//! many ns before each of their sends, a stand-in for work of that size in the turnaround:
//! how far a bare round trip moves with it, against what ours adds (docs/BENCHMARKS.md, the
//! iceoryx2 spinning row). See docs/BENCHMARKS.md.

use std::io::{BufRead, BufReader};
use std::net::{SocketAddr, UdpSocket};
use std::ops::ControlFlow;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use criterion::Criterion;
use hdrhistogram::Histogram;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use steadyhand::runtime::{
    DeviceNode, DeviceNodeConfig, DeviceSpec, EnvironmentNode, EnvironmentNodeConfig, LinkSpec,
    LocalHost, SimulatedDevice,
};
use steadyhand::transport::{InProcessLink, Side, UdpLink, Wait};
use steadyhand::{Scenario, VirtualEnvironment};

const REQUEST_LEN: usize = 64;
const REPLY_LEN: usize = 56;
const QUIT: u8 = 0xff;
const WAIT: Duration = Duration::from_secs(2);

/// How both sides of a row wait.
#[derive(Clone, Copy, PartialEq)]
enum Waiting {
    Spin,
    Block,
}

impl Waiting {
    fn name(self) -> &'static str {
        match self {
            Waiting::Spin => "spin",
            Waiting::Block => "block",
        }
    }

    fn parse(name: &str) -> Self {
        if name == "spin" { Waiting::Spin } else { Waiting::Block }
    }

    /// Ours: the runtime's strategy.
    fn ours(self) -> Wait {
        match self {
            Waiting::Spin => Wait::Spin,
            Waiting::Block => Wait::Block,
        }
    }
}

/// Spins for `STEADYHAND_BENCH_RT_BARE_WORK_NS` (read once; 0 if unset), before each bare send.
fn bare_work() {
    static WORK: std::sync::OnceLock<Duration> = std::sync::OnceLock::new();
    let work = *WORK.get_or_init(|| {
        let ns = std::env::var("STEADYHAND_BENCH_RT_BARE_WORK_NS")
            .map(|v| v.parse().expect("STEADYHAND_BENCH_RT_BARE_WORK_NS: a whole number of ns"));
        Duration::from_nanos(ns.unwrap_or(0))
    });
    if !work.is_zero() {
        let start = Instant::now();
        while start.elapsed() < work {
            std::hint::spin_loop();
        }
    }
}

/// Polls `poll` until it yields, yielding the CPU between polls (as `Wait::Spin` does), for
/// at most `WAIT`.
fn spin<T>(what: &str, mut poll: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = poll() {
            return v;
        }
        assert!(start.elapsed() < WAIT, "no {what} within {WAIT:?}");
        std::thread::yield_now();
    }
}

/// One device → VE → device exchange, timed.
trait Exchange {
    fn once(&mut self) -> Duration;
    /// Stops (`held`) or resumes the peer process while the row's other pair is measured:
    /// with both pairs spinning, three spinners would take turns on two cores, and which side
    /// shares a core with the idle one changed the ratios of one build by a third from run to
    /// run. Peers on threads (in process) and Zenoh's keep running (a Zenoh session has
    /// runtime threads and lease timers of its own; stopping one was not tried).
    fn hold_peer(&mut self, _held: bool) {}
    fn finish(self: Box<Self>);
}

/// SIGSTOP / SIGCONT to `child` (see [`Exchange::hold_peer`]).
fn hold(child: &Child, held: bool) {
    let signal = if held { libc::SIGSTOP } else { libc::SIGCONT };
    let pid = libc::pid_t::try_from(child.id()).expect("pid");
    // SAFETY: kill(2) with a child's pid and a valid signal touches no memory of ours.
    let r = unsafe { libc::kill(pid, signal) };
    assert_eq!(r, 0, "signal the peer process: {}", std::io::Error::last_os_error());
}

// ---------------------------------------------------------------- the VE side ("ours")

/// The VE end of our stack: the runtime's `EnvironmentNode` (inbox, handshake, playout, MMSP
/// VE half, fig4 VE) on its `Host`, clocked by the device's packets (`Host::run_clocked`, as
/// `serve --clock device`): each DeviceState is answered by one tick. Returns when `stop` is
/// set, at the first tick after the device's Bye, or after 10 minutes.
fn serve_ours(link: LinkSpec, waiting: Waiting, ready: bool, stop: Option<&AtomicBool>) {
    let s = Scenario::preset("fig4").expect("preset");
    let world = VirtualEnvironment::<1>::new(&s.environment, s.dt).expect("VE");
    let config = EnvironmentNodeConfig {
        session_id: 2,
        ..EnvironmentNodeConfig::from_scenario(&s).unwrap()
    };
    let node = EnvironmentNode::new(world, config).expect("VE node");
    let mut host = LocalHost::new_local(node, link).expect("VE host");
    if ready {
        // The parent waits for this line: the link is open.
        println!("ready");
    }
    host.set_wait(waiting.ours());
    // A period longer than any pause of the device's (criterion's analysis between two
    // groups takes seconds): the VE never ticks on its own clock. (After such a pause a
    // device that waits for each answer would find each of its states taken in without one
    // until the own clock's next tick, `Host::run_clocked`.) The row ends with `stop` (a
    // thread) or by killing the process, not at the tick 1.5 periods after the Bye.
    let period = Duration::from_secs(60);
    host.run_clocked(period, Some(Duration::from_secs(600)), stop, |h, _| {
        if h.node().peers_left() { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    })
    .expect("VE loop");
    let end = host.elapsed();
    let _ = host.finish(end);
}

/// The device end of our stack: the runtime's `DeviceNode` (simulated fig4 device, MMSP device
/// half, watchdog, force limiter) on its `Host`. One exchange is one device tick (which sends
/// x_h) and the wait for the EnvironmentForce it causes.
struct Ours {
    host: LocalHost<DeviceNode<1, SimulatedDevice<1>>>,
    peer: Option<Peer>,
}

enum Peer {
    /// The VE's thread and what stops it.
    Thread(JoinHandle<()>, Arc<AtomicBool>),
    Process(Child),
}

impl Ours {
    fn new(link: LinkSpec, peer: Peer, waiting: Waiting) -> Self {
        Self { peer: Some(peer), ..Self::open(link, waiting) }
    }

    /// The device end before its peer is known.
    fn open(link: LinkSpec, waiting: Waiting) -> Self {
        let s = Scenario::preset("fig4").expect("preset");
        let device = SimulatedDevice::<1>::new(&s, DeviceSpec::new(20.0)).expect("device");
        let config = DeviceNodeConfig { session_id: 1, ..DeviceNodeConfig::from_scenario(&s) };
        let node = DeviceNode::new(device, config).expect("device node");
        let mut host = LocalHost::new_local(node, link).expect("device host");
        host.set_wait(waiting.ours());
        Self { host, peer: None }
    }
}

impl Ours {
    /// Ticks (1 ms apart) until the first EnvironmentForce comes back, for at most 10 s: over
    /// a transport whose subscriptions take a moment to reach the peer (Zenoh), the first
    /// Hellos may go to nobody.
    #[cfg_attr(not(feature = "zenoh"), allow(dead_code))]
    fn connected(mut self) -> Self {
        let start = Instant::now();
        while self.host.node().stats().forces_received == 0 {
            assert!(start.elapsed() < Duration::from_secs(10), "the VE never answered");
            self.host.step(self.host.elapsed()).expect("device tick");
            let _ = self.host.wait_datagram(Duration::from_millis(1)).expect("receive");
        }
        self
    }
}

impl Exchange for Ours {
    fn once(&mut self) -> Duration {
        let start = Instant::now();
        self.host.step(self.host.elapsed()).expect("device tick");
        assert!(self.host.wait_answer(WAIT).expect("receive"), "no answer within {WAIT:?}");
        start.elapsed()
    }

    fn hold_peer(&mut self, held: bool) {
        if let Some(Peer::Process(child)) = &self.peer {
            hold(child, held);
        }
    }

    fn finish(self: Box<Self>) {
        let Self { host, mut peer } = *self;
        let end = host.elapsed();
        host.finish(end).expect("bye");
        match peer.take() {
            Some(Peer::Thread(t, stop)) => {
                stop.store(true, Ordering::Relaxed);
                t.join().expect("VE thread")
            }
            Some(Peer::Process(mut c)) => {
                let _ = c.kill();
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
    waiting: Waiting,
    thread: Option<JoinHandle<()>>,
    n: u8,
}

/// Receives from `rx` as `waiting` says; None once the other end is gone.
fn mpsc_recv<T>(rx: &Receiver<T>, waiting: Waiting) -> Option<T> {
    match waiting {
        Waiting::Block => rx.recv().ok(),
        Waiting::Spin => loop {
            match rx.try_recv() {
                Ok(v) => return Some(v),
                Err(TryRecvError::Disconnected) => return None,
                Err(TryRecvError::Empty) => std::thread::yield_now(),
            }
        },
    }
}

impl BareThreads {
    fn new(waiting: Waiting) -> Self {
        let (tx, peer_rx) = sync_channel::<[u8; REQUEST_LEN]>(16);
        let (peer_tx, rx) = sync_channel::<[u8; REPLY_LEN]>(16);
        let thread = std::thread::spawn(move || {
            while let Some(req) = mpsc_recv(&peer_rx, waiting) {
                if req[0] == QUIT {
                    return;
                }
                let mut reply = [0u8; REPLY_LEN];
                reply.copy_from_slice(&req[..REPLY_LEN]);
                bare_work();
                if peer_tx.send(reply).is_err() {
                    return;
                }
            }
        });
        Self { tx, rx, waiting, thread: Some(thread), n: 0 }
    }
}

impl Exchange for BareThreads {
    fn once(&mut self) -> Duration {
        self.n = self.n.wrapping_add(1) % 200;
        let req = [self.n; REQUEST_LEN];
        let start = Instant::now();
        bare_work();
        self.tx.send(req).expect("send");
        let reply = mpsc_recv(&self.rx, self.waiting).expect("recv");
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

/// A UDP socket connected to `peer` (as our link's is), non-blocking to spin on.
fn bare_udp_socket(socket: &UdpSocket, peer: SocketAddr, waiting: Waiting) {
    socket.connect(peer).expect("connect");
    socket.set_nonblocking(waiting == Waiting::Spin).expect("mode");
    socket.set_read_timeout(Some(Duration::from_secs(10))).expect("timeout");
}

/// One datagram into `buf` as `waiting` says.
fn bare_udp_recv(socket: &UdpSocket, buf: &mut [u8], waiting: Waiting) -> std::io::Result<usize> {
    match waiting {
        // A stop and resume (`Exchange::hold_peer`) ends a read with a timeout early (EINTR).
        Waiting::Block => loop {
            match socket.recv(buf) {
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                read => return read,
            }
        },
        Waiting::Spin => Ok(spin("bare UDP datagram", || socket.recv(buf).ok())),
    }
}

struct BareUdp {
    socket: UdpSocket,
    waiting: Waiting,
    child: Child,
    n: u8,
}

impl Exchange for BareUdp {
    fn once(&mut self) -> Duration {
        self.n = self.n.wrapping_add(1) % 200;
        let req = [self.n; REQUEST_LEN];
        let mut buf = [0u8; 256];
        let start = Instant::now();
        bare_work();
        self.socket.send(&req).expect("send");
        loop {
            let len = bare_udp_recv(&self.socket, &mut buf, self.waiting).expect("recv");
            if len == REPLY_LEN && buf[0] == self.n {
                return start.elapsed();
            }
        }
    }

    fn hold_peer(&mut self, held: bool) {
        hold(&self.child, held);
    }

    fn finish(mut self: Box<Self>) {
        let _ = self.socket.send(&[QUIT; REQUEST_LEN]);
        let _ = self.child.wait();
    }
}

fn bare_udp_echo(socket: UdpSocket, waiting: Waiting) {
    let mut buf = [0u8; 256];
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(600) {
        let Ok(len) = bare_udp_recv(&socket, &mut buf, waiting) else { return };
        if buf[0] == QUIT {
            return;
        }
        bare_work();
        let _ = socket.send(&buf[..REPLY_LEN.min(len)]);
    }
}

type ShmPub<const L: usize> = Publisher<ipc::Service, [u8; L], ()>;
type ShmSub<const L: usize> = Subscriber<ipc::Service, [u8; L], ()>;

struct BareShmPorts<const TX: usize, const RX: usize> {
    publisher: ShmPub<TX>,
    subscriber: ShmSub<RX>,
    notifier: Notifier<ipc::Service>,
    listener: Listener<ipc::Service>,
    // Keep services and node alive as long as the ports.
    _services: Vec<Box<dyn std::any::Any>>,
    _node: Node<ipc::Service>,
}

/// Retries a service open for up to 2 s (the peer may be creating it right now).
fn retry<T, E: std::fmt::Debug>(what: &str, mut open: impl FnMut() -> Result<T, E>) -> T {
    let start = Instant::now();
    loop {
        match open() {
            Ok(v) => return v,
            Err(_) if start.elapsed() < Duration::from_secs(2) => {
                std::thread::sleep(Duration::from_millis(5))
            }
            Err(e) => panic!("open {what}: {e:?}"),
        }
    }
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
    let name = |suffix: &str| ServiceName::new(&format!("{prefix}/{suffix}")).expect("name");
    let tx_service = retry(tx, || {
        node.service_builder(&name(tx)).publish_subscribe::<[u8; TX]>().open_or_create()
    });
    let rx_service = retry(rx, || {
        node.service_builder(&name(rx)).publish_subscribe::<[u8; RX]>().open_or_create()
    });
    let wake_tx = format!("{tx}/wake");
    let wake_rx = format!("{rx}/wake");
    let tx_event =
        retry(&wake_tx, || node.service_builder(&name(&wake_tx)).event().open_or_create());
    let rx_event =
        retry(&wake_rx, || node.service_builder(&name(&wake_rx)).event().open_or_create());
    BareShmPorts {
        publisher: tx_service.publisher_builder().create().expect("publisher"),
        subscriber: rx_service.subscriber_builder().create().expect("subscriber"),
        notifier: tx_event.notifier_builder().create().expect("notifier"),
        listener: rx_event.listener_builder().create().expect("listener"),
        _services: vec![
            Box::new(tx_service),
            Box::new(rx_service),
            Box::new(tx_event),
            Box::new(rx_event),
        ],
        _node: node,
    }
}

impl<const TX: usize, const RX: usize> BareShmPorts<TX, RX> {
    /// Publishes `payload`; when the peer blocks, wakes it.
    fn send(&self, payload: [u8; TX], waiting: Waiting) {
        self.publisher.send_copy(payload).expect("send");
        if waiting == Waiting::Block {
            self.notifier.notify().expect("notify");
        }
    }

    /// The next sample's payload as `waiting` says (blocking: asleep on the listener until
    /// notified), or None after 10 s of nothing.
    fn recv(&self, waiting: Waiting) -> Option<[u8; RX]> {
        let start = Instant::now();
        loop {
            if let Some(sample) = self.subscriber.receive().expect("receive") {
                return Some(*sample.payload());
            }
            if start.elapsed() > Duration::from_secs(10) {
                return None;
            }
            match waiting {
                Waiting::Spin => std::thread::yield_now(),
                Waiting::Block => {
                    // A stop and resume (`Exchange::hold_peer`) ends the wait early, with an
                    // error; the loop looks again, for at most 10 s.
                    let _ = self.listener.blocking_wait(|_| {});
                }
            }
        }
    }
}

struct BareShm {
    ports: BareShmPorts<REQUEST_LEN, REPLY_LEN>,
    waiting: Waiting,
    child: Child,
    n: u8,
}

impl Exchange for BareShm {
    fn once(&mut self) -> Duration {
        self.n = self.n.wrapping_add(1) % 200;
        let start = Instant::now();
        bare_work();
        self.ports.send([self.n; REQUEST_LEN], self.waiting);
        loop {
            let reply = self.ports.recv(self.waiting).expect("no bare iceoryx2 reply");
            if reply[0] == self.n {
                return start.elapsed();
            }
        }
    }

    fn hold_peer(&mut self, held: bool) {
        hold(&self.child, held);
    }

    fn finish(mut self: Box<Self>) {
        self.ports.send([QUIT; REQUEST_LEN], self.waiting);
        let _ = self.child.wait();
    }
}

fn bare_shm_echo(prefix: &str, waiting: Waiting) {
    let ports = bare_shm_ports::<REPLY_LEN, REQUEST_LEN>(prefix, "to_device", "to_ve");
    println!("ready");
    while let Some(req) = ports.recv(waiting) {
        if req[0] == QUIT {
            return;
        }
        let mut reply = [0u8; REPLY_LEN];
        reply.copy_from_slice(&req[..REPLY_LEN]);
        bare_work();
        ports.send(reply, waiting);
    }
}

// ---------------------------------------------------------------- child processes

const CHILD: &str = "STEADYHAND_BENCH_CHILD";

fn spawn_child(role: &str, arg: &str, waiting: Waiting) -> (Child, String) {
    let mut child = Command::new(std::env::current_exe().expect("exe"))
        .env(CHILD, role)
        .env("STEADYHAND_BENCH_ARG", arg)
        .env("STEADYHAND_BENCH_WAIT", waiting.name())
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
    let waiting = Waiting::parse(&std::env::var("STEADYHAND_BENCH_WAIT").unwrap_or_default());
    match role.as_str() {
        "udp-bare" | "udp-ours" => {
            let socket = UdpSocket::bind("127.0.0.1:0").expect("bind");
            println!("ready {}", socket.local_addr().expect("addr"));
            let peer: SocketAddr = arg.parse().expect("peer address");
            if role == "udp-bare" {
                bare_udp_socket(&socket, peer, waiting);
                bare_udp_echo(socket, waiting);
            } else {
                let link = UdpLink::from_socket(socket, peer).expect("link");
                serve_ours(LinkSpec::custom(Box::new(link)), waiting, false, None);
            }
        }
        "shm-bare" => bare_shm_echo(&arg, waiting),
        #[cfg(feature = "zenoh")]
        "zenoh-bare" => zenoh_bench::bare_echo(&arg, waiting),
        #[cfg(feature = "zenoh")]
        "zenoh-ours" => {
            let link = steadyhand::transport::ZenohLink::open(
                &zenoh_bench::connecting(&arg),
                steadyhand::transport::Side::Environment,
                "bench",
                "ours",
            )
            .expect("Zenoh link");
            println!("ready");
            serve_ours(LinkSpec::custom(Box::new(link)), waiting, false, None);
        }
        "shm-ours" => {
            serve_ours(LinkSpec::shm(Side::Environment, &arg), waiting, true, None);
        }
        other => panic!("unknown child role {other}"),
    }
    true
}

// ---------------------------------------------------------------- setup per transport

/// The (bare, ours) exchanges of one transport.
type Pair = (Box<dyn Exchange>, Box<dyn Exchange>);
/// A transport's name and how to set up its exchanges.
type Setup = (&'static str, fn(Waiting) -> Pair);

fn in_process(waiting: Waiting) -> Pair {
    let (device, ve) = InProcessLink::pair();
    let stop = Arc::new(AtomicBool::new(false));
    let ve_stop = stop.clone();
    let thread = std::thread::spawn(move || {
        serve_ours(LinkSpec::custom(Box::new(ve)), waiting, false, Some(&ve_stop))
    });
    let ours = Ours::new(LinkSpec::custom(Box::new(device)), Peer::Thread(thread, stop), waiting);
    (Box::new(BareThreads::new(waiting)), Box::new(ours))
}

fn udp(waiting: Waiting) -> Pair {
    let bare_socket = UdpSocket::bind("127.0.0.1:0").expect("bind");
    let bare_addr = bare_socket.local_addr().expect("addr").to_string();
    let (bare_child, bare_peer) = spawn_child("udp-bare", &bare_addr, waiting);
    bare_udp_socket(&bare_socket, bare_peer.parse().expect("addr"), waiting);
    let bare = BareUdp { socket: bare_socket, waiting, child: bare_child, n: 0 };

    let our_socket = UdpSocket::bind("127.0.0.1:0").expect("bind");
    let our_addr = our_socket.local_addr().expect("addr").to_string();
    let (our_child, peer) = spawn_child("udp-ours", &our_addr, waiting);
    let link = UdpLink::from_socket(our_socket, peer.parse().expect("addr")).expect("link");
    let link = LinkSpec::custom(Box::new(link));
    (Box::new(bare), Box::new(Ours::new(link, Peer::Process(our_child), waiting)))
}

fn shm(waiting: Waiting) -> Pair {
    let prefix = format!("steadyhand-bench-{}-{}", std::process::id(), waiting.name());
    let bare_prefix = format!("{prefix}/bare");
    let ports = bare_shm_ports::<REQUEST_LEN, REPLY_LEN>(&bare_prefix, "to_ve", "to_device");
    let (bare_child, _) = spawn_child("shm-bare", &bare_prefix, waiting);
    let bare = BareShm { ports, waiting, child: bare_child, n: 0 };

    let our_prefix = format!("{prefix}/ours");
    let mut ours = Ours::open(LinkSpec::shm(Side::Device, &our_prefix), waiting);
    let (our_child, _) = spawn_child("shm-ours", &our_prefix, waiting);
    ours.peer = Some(Peer::Process(our_child));
    (Box::new(bare), Box::new(ours))
}

// ---------------------------------------------------------------- measurement

fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 10_000_000_000, 3).expect("bounds")
}

struct Row {
    name: String,
    bare: Histogram<u64>,
    ours: Histogram<u64>,
}

fn measure(name: String, bare: &mut dyn Exchange, ours: &mut dyn Exchange, blocks: usize) -> Row {
    for _ in 0..500 {
        bare.once();
        ours.once();
    }
    let (mut hb, mut ho) = (histogram(), histogram());
    for _ in 0..blocks {
        alone(bare, ours);
        for _ in 0..1000 {
            hb.saturating_record(bare.once().as_nanos() as u64);
        }
        alone(ours, bare);
        for _ in 0..1000 {
            ho.saturating_record(ours.once().as_nanos() as u64);
        }
    }
    bare.hold_peer(false);
    ours.hold_peer(false);
    Row { name, bare: hb, ours: ho }
}

/// Holds `other`'s peer and resumes `ex`'s ([`Exchange::hold_peer`]); the first exchanges
/// after the resume (a peer woken from its stop) are not measured.
fn alone(ex: &mut dyn Exchange, other: &mut dyn Exchange) {
    other.hold_peer(true);
    ex.hold_peer(false);
    for _ in 0..50 {
        ex.once();
    }
}

fn us(h: &Histogram<u64>, q: f64) -> f64 {
    h.value_at_quantile(q) as f64 / 1e3
}

fn print_table(rows: &[Row]) {
    println!();
    println!(
        "round trip device -> VE -> device (µs; ratio = ours / bare, both waiting the same way)"
    );
    println!(
        "| transport, waiting | side | p50 | p99 | p99.9 | max | samples | ratio p50 | ratio p99 |"
    );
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
    // `cargo bench --bench round_trip -- FILTER`: the rows whose name contains FILTER.
    let filter = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    let mut criterion = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1))
        .configure_from_args();
    let mut rows = Vec::new();
    #[allow(unused_mut)]
    let mut setups: Vec<Setup> = vec![
        ("in-process (threads)", in_process),
        ("UDP 127.0.0.1 (processes)", udp),
        ("iceoryx2 (processes)", shm),
    ];
    #[cfg(feature = "zenoh")]
    setups.push(("Zenoh peer, TCP 127.0.0.1 (processes)", zenoh_bench::pair));
    for (transport, setup) in setups {
        for waiting in [Waiting::Spin, Waiting::Block] {
            let name = format!("{transport}, {}", waiting.name());
            if filter.as_ref().is_some_and(|f| !name.contains(f.as_str())) {
                continue;
            }
            let (mut bare, mut ours) = setup(waiting);
            rows.push(measure(name.clone(), &mut *bare, &mut *ours, blocks));
            let mut g = criterion.benchmark_group(format!("round_trip/{name}"));
            alone(&mut *bare, &mut *ours);
            g.bench_function("bare", |b| {
                b.iter_custom(|iters| (0..iters).map(|_| bare.once()).sum())
            });
            alone(&mut *ours, &mut *bare);
            g.bench_function("ours", |b| {
                b.iter_custom(|iters| (0..iters).map(|_| ours.once()).sum())
            });
            g.finish();
            bare.hold_peer(false);
            ours.hold_peer(false);
            bare.finish();
            ours.finish();
        }
    }
    print_table(&rows);
    criterion.final_summary();
}

/// The Zenoh row: both sides in peer mode over TCP on loopback, with the sessions our links
/// open (congestion control drop, express, the same transmit-queue wait), so that only the
/// stack differs. Bare: a publisher and a subscriber of `[u8; 64]` / `[u8; 56]` payloads
/// (Zenoh's default FIFO handler; spinning on `try_recv`, blocking in `recv`).
#[cfg(feature = "zenoh")]
mod zenoh_bench {
    use super::*;
    use steadyhand::transport::zenoh::Wait as _;
    use steadyhand::transport::zenoh::handlers::FifoChannelHandler;
    use steadyhand::transport::zenoh::pubsub::{Publisher, Subscriber};
    use steadyhand::transport::zenoh::qos::CongestionControl;
    use steadyhand::transport::zenoh::sample::Sample;
    use steadyhand::transport::{Side, ZenohConfig, ZenohLink};

    pub fn listening(endpoint: &str) -> ZenohConfig {
        ZenohConfig { listen: vec![endpoint.into()], ..ZenohConfig::default() }
    }

    pub fn connecting(endpoint: &str) -> ZenohConfig {
        ZenohConfig { connect: vec![endpoint.into()], ..ZenohConfig::default() }
    }

    fn free_endpoint() -> String {
        let port = std::net::TcpListener::bind("127.0.0.1:0").expect("bind").local_addr();
        format!("tcp/127.0.0.1:{}", port.expect("addr").port())
    }

    struct Ports {
        publisher: Publisher<'static>,
        subscriber: Subscriber<FifoChannelHandler<Sample>>,
        _session: steadyhand::transport::zenoh::Session,
    }

    fn ports(config: &ZenohConfig, tx: &str, rx: &str) -> Ports {
        let session = config.open().expect("Zenoh session");
        let publisher = session
            .declare_publisher(tx.to_owned())
            .congestion_control(CongestionControl::Drop)
            .express(true)
            .wait()
            .expect("publisher");
        let subscriber = session.declare_subscriber(rx.to_owned()).wait().expect("subscriber");
        Ports { publisher, subscriber, _session: session }
    }

    impl Ports {
        /// The next payload as `waiting` says, or None after `limit`.
        fn recv(&self, waiting: Waiting, limit: Duration) -> Option<Vec<u8>> {
            let start = Instant::now();
            loop {
                let sample = match waiting {
                    Waiting::Spin => self.subscriber.try_recv().expect("receive"),
                    Waiting::Block => self.subscriber.recv_timeout(limit).ok().flatten(),
                };
                if let Some(s) = sample {
                    return Some(s.payload().to_bytes().into_owned());
                }
                if start.elapsed() > limit {
                    return None;
                }
                std::thread::yield_now();
            }
        }
    }

    struct Bare {
        ports: Ports,
        waiting: Waiting,
        child: Child,
        n: u8,
    }

    impl Exchange for Bare {
        fn once(&mut self) -> Duration {
            self.n = self.n.wrapping_add(1) % 200;
            let start = Instant::now();
            super::bare_work();
            self.ports.publisher.put(&[self.n; REQUEST_LEN][..]).wait().expect("put");
            loop {
                let reply = self.ports.recv(self.waiting, WAIT).expect("no bare Zenoh reply");
                if reply[0] == self.n {
                    return start.elapsed();
                }
            }
        }

        fn finish(self: Box<Self>) {
            let Self { ports, mut child, .. } = *self;
            let _ = ports.publisher.put(&[QUIT; REQUEST_LEN][..]).wait();
            let _ = child.wait();
        }
    }

    pub fn bare_echo(endpoint: &str, waiting: Waiting) {
        let ports = ports(&connecting(endpoint), "bench/bare/rep", "bench/bare/req");
        println!("ready");
        while let Some(req) = ports.recv(waiting, Duration::from_secs(600)) {
            if req[0] == QUIT {
                return;
            }
            super::bare_work();
            let _ = ports.publisher.put(&req[..REPLY_LEN]).wait();
        }
    }

    pub fn pair(waiting: Waiting) -> Pair {
        let endpoint = free_endpoint();
        let ports = ports(&listening(&endpoint), "bench/bare/req", "bench/bare/rep");
        let (child, _) = spawn_child("zenoh-bare", &endpoint, waiting);
        // The echo's subscription reaches this session a moment after it connects.
        let start = Instant::now();
        loop {
            assert!(start.elapsed() < Duration::from_secs(10), "the bare echo never answered");
            ports.publisher.put(&[0u8; REQUEST_LEN][..]).wait().expect("put");
            if ports.recv(waiting, Duration::from_millis(10)).is_some() {
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(50));
        while ports.recv(Waiting::Spin, Duration::ZERO).is_some() {}
        let bare = Bare { ports, waiting, child, n: 0 };

        let endpoint = free_endpoint();
        let link = ZenohLink::open(&listening(&endpoint), Side::Device, "bench", "ours")
            .expect("Zenoh link");
        let (child, _) = spawn_child("zenoh-ours", &endpoint, waiting);
        let link = LinkSpec::custom(Box::new(link));
        let ours = Ours::new(link, Peer::Process(child), waiting).connected();
        (Box::new(bare), Box::new(ours))
    }
}
