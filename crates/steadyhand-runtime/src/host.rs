//! The one host driver: builds the link stack from a [`LinkSpec`] (transport → emulator →
//! packet tap → node), feeds the sans-IO node what arrives, sends what it transmits, paces it,
//! records it, drains the emulator at the end and reports.
//!
//! The `serve`, `device` and `demo` commands, the Python nodes and the benches all run their
//! nodes through [`Host`]; an app with its own loop and link can skip it and call the node's
//! `handle_datagram` / `tick` / `poll_transmit` itself.
//!
//! Per [`Host::step`] at node time `now`:
//! 1. every frame waiting on the link (at most [`MAX_DRAIN`]) is recorded on `/packets/rx`
//!    and handed to the node — except in lock step, where a driver waits for each answer
//!    ([`Host::wait_answer`]: until [`DeviceNode::answered`]) and steps at once: the
//!    answer was the last frame on the link, and a read that finds nothing costs a system
//!    call (about 1 µs over UDP on a VM) of a round trip of a few;
//! 2. the node ticks;
//! 3. everything the node transmits is encoded, recorded on `/packets/tx` and sent through
//!    the emulator (which delays what this node sends);
//! 4. the tick, its loop timing and, every [`LINK_EVERY_TICKS`](crate::recording::LINK_EVERY_TICKS)
//!    ticks, the link counters are recorded.
//!
//! Two loops drive the steps:
//! - [`Host::run`]: paced by its own clock ([`Pacer`]). Between ticks the host waits on its
//!   link ([`Host::set_wait`]) and hands each datagram to the node as it arrives, stamped
//!   with its arrival, so a device measures the round trip to the moment the answer came
//!   rather than to its next tick.
//! - [`Host::run_clocked`]: clocked by the peer's state packets (`serve --clock device`):
//!   each state packet the node accepts is followed at once by one tick that answers it, so
//!   the VE steps exactly as often as the device and its answer goes out within the device's
//!   tick; after 1.5 periods without one it ticks on its own clock, so a lost packet does not
//!   stall the world, and the states that come after such ticks are taken in without ticks
//!   of their own, so a peer that stalls and catches up in a burst leaves the world's step
//!   count at its own.
//!
//! ```
//! use std::time::Duration;
//! use steadyhand_core::{Scenario, VirtualEnvironment};
//! use steadyhand_runtime::host::{Host, LinkSpec};
//! use steadyhand_runtime::{DeviceNode, DeviceNodeConfig, DeviceSpec, EnvironmentNode,
//!     EnvironmentNodeConfig, SimulatedDevice};
//! use steadyhand_transport::InProcessLink;
//!
//! let s = Scenario::preset("fig4").unwrap();
//! let (a, b) = InProcessLink::pair();
//! let device = SimulatedDevice::<1>::new(&s, DeviceSpec::new(20.0)).unwrap();
//! let mut dev = Host::new(
//!     DeviceNode::new(device, DeviceNodeConfig::from_scenario(&s)).unwrap(),
//!     LinkSpec::custom(Box::new(a)),
//! ).unwrap();
//! let world = VirtualEnvironment::<1>::new(&s.environment, s.dt).unwrap();
//! let mut ve = Host::new(
//!     EnvironmentNode::new(world, EnvironmentNodeConfig::from_scenario(&s)).unwrap(),
//!     LinkSpec::custom(Box::new(b)),
//! ).unwrap();
//! for k in 0..100 {
//!     let now = Duration::from_millis(k);
//!     dev.step(now).unwrap();
//!     ve.step(now).unwrap();
//! }
//! assert!(dev.node().peer_known() && ve.node().peer_known());
//! let report = dev.finish(Duration::from_millis(100)).unwrap();
//! assert!(report.endpoint.frames_received > 90);
//! ```

use std::net::{SocketAddr, UdpSocket};
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use steadyhand_core::World;
/// Most frames one [`Host::step`] takes from the link (the same limit as the transport's
/// `Endpoint`), so a flood cannot stall the loop.
pub use steadyhand_transport::endpoint::MAX_DRAIN;
use steadyhand_transport::{
    Clock, Emulated, EmulatorConfig, EmulatorConfigError, EmulatorStats, EndpointStats, Link,
    LinkError, LinkStats, MAX_FRAME_LEN, MAX_PACKET_LEN, Packet, SecureChannel, SecureConfig,
    SecureLink, UdpLink, Wait, encode,
};
use thiserror::Error;

use crate::device::HapticDevice;
use crate::pacer::{LoopSummary, Pacer};
use crate::peer_clock::{Next, PeerClock};
#[cfg(feature = "record")]
use crate::recording::{NodeRecorder, RecordingReport};
use crate::{DeviceNode, DeviceTick, EnvironmentNode, EnvironmentTick, NodeError, RttSummary};

/// Most frames that fail to decode one [`Host::step`] takes from the link before it leaves
/// the rest for the next tick: garbage from the peer's own address (spoofed, with
/// `--insecure`, where nothing seals the datagrams; a sealed link drops forgeries before
/// they are frames, [`steadyhand_transport::secure_link::MAX_OPEN_PER_RECV`] a receive) costs
/// a tick a bounded time, and a genuine burst behind it is read on the following ticks.
pub const MAX_UNDECODABLE_PER_TICK: u64 = 64;

/// How many periods [`Host::run_clocked`] waits for the peer's next state packet before it
/// ticks on its own clock.
pub const CLOCK_FALLBACK: f64 = 1.5;

/// The most ticks [`Host::run_clocked`]'s own clock makes for a silent peer that the peer's
/// next states still make up (100 ms at 1 kHz); a longer silence is a gap in the session.
pub const CLOCK_CATCH_UP: u64 = 100;

/// How soon after the wait that handed over the answer to the node's newest state
/// ([`Node::answered`]) a [`Host::step`] ticks without reading the link first: a lock-step
/// driver steps microseconds after its answer, and a pause long enough for the peer to send
/// something of its own in between (a device-clocked VE's own tick comes after 1.5 periods:
/// 150 µs at 10 kHz) ends the lock step, so that the step reads what the pause left.
pub const LOCK_STEP_WINDOW: Duration = Duration::from_micros(50);

/// How long [`Host::finish`] waits, beyond the longest emulated delay and jitter, for held
/// frames (the Byes) to go out.
pub const DRAIN_MARGIN: Duration = Duration::from_millis(500);

/// Why the host failed.
#[derive(Debug, Error)]
pub enum HostError {
    /// The node refused.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// The emulator settings are invalid.
    #[error(transparent)]
    Emulator(#[from] EmulatorConfigError),
    /// The link could not be opened.
    #[error("{what}: {source}")]
    Open {
        /// What was being opened (e.g. "cannot bind UDP 127.0.0.1:7700").
        what: String,
        /// The cause.
        source: LinkError,
    },
    /// The link refused its configuration (e.g. a peer address no datagram can reach).
    #[error(transparent)]
    Link(LinkError),
    /// Sending failed for another reason than a full buffer (an unreachable or forbidden
    /// peer address, a closed link): the session cannot work.
    #[error("sending to the peer failed: {0}")]
    Send(LinkError),
    /// The link failed while receiving.
    #[error("receiving failed: {0}")]
    Recv(LinkError),
    /// No peer answered in time.
    #[error("no peer answered within {:.1} s", .0.as_secs_f64())]
    NoPeer(Duration),
    /// Stopped (the stop flag was set) before the peer answered.
    #[error("interrupted while waiting for the peer")]
    Interrupted,
    /// Recording failed to start or finish.
    #[error("{0}")]
    Record(String),
}

/// Which transport carries the frames.
pub enum Transport {
    /// UDP datagrams to `peer` from a socket bound to `bind`.
    Udp {
        /// Local address.
        bind: SocketAddr,
        /// The peer; datagrams from any other source are dropped and counted.
        peer: SocketAddr,
    },
    /// UDP datagrams to `peer` over a socket the caller already bound (e.g. to learn its
    /// port before starting the peer). The link sets the socket's blocking mode and read
    /// timeout ([`UdpLink::from_socket`]); a clone the caller keeps shares them.
    UdpSocket {
        /// The bound socket.
        socket: UdpSocket,
        /// The peer.
        peer: SocketAddr,
    },
    /// iceoryx2 shared memory on this machine (feature `shm`).
    #[cfg(feature = "shm")]
    Shm {
        /// Which end.
        role: steadyhand_transport::ShmRole,
        /// Service name prefix both ends agree on.
        service: String,
    },
    /// Zenoh publish/subscribe (feature `zenoh`): user `user` of scene `scene`
    /// (`steadyhand/{scene}/{user}/state` and `…/force`).
    #[cfg(feature = "zenoh")]
    Zenoh {
        /// Which end.
        role: steadyhand_transport::ZenohRole,
        /// Mode, endpoints, scouting, hand-off queue.
        config: steadyhand_transport::ZenohConfig,
        /// The scene's name.
        scene: String,
        /// The user's name.
        user: String,
    },
    /// Any link the app built (an in-process pair, a transport of its own).
    Custom(Box<dyn Link + Send>),
}

impl std::fmt::Debug for Transport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Transport::Udp { bind, peer } => write!(f, "Udp {{ bind: {bind}, peer: {peer} }}"),
            Transport::UdpSocket { peer, .. } => write!(f, "UdpSocket {{ peer: {peer} }}"),
            #[cfg(feature = "shm")]
            Transport::Shm { role, service } => write!(f, "Shm {{ {role:?}, {service} }}"),
            #[cfg(feature = "zenoh")]
            Transport::Zenoh { role, scene, user, .. } => {
                write!(f, "Zenoh {{ {role:?}, {scene}/{user} }}")
            }
            Transport::Custom(_) => f.write_str("Custom"),
        }
    }
}

impl Transport {
    /// Its name in reports and recordings.
    pub fn name(&self) -> &'static str {
        match self {
            Transport::Udp { .. } | Transport::UdpSocket { .. } => "udp",
            #[cfg(feature = "shm")]
            Transport::Shm { .. } => "shm",
            #[cfg(feature = "zenoh")]
            Transport::Zenoh { .. } => "zenoh",
            Transport::Custom(_) => "custom",
        }
    }
}

/// A transport and the network emulation applied to what this node sends over it.
#[derive(Debug)]
pub struct LinkSpec {
    /// The transport.
    pub transport: Transport,
    /// Delay, jitter, loss and duplication of outgoing frames (default: none).
    pub emulator: EmulatorConfig,
    /// Seal every frame with this Noise channel ([`steadyhand_transport::SecureLink`]):
    /// UDP, Zenoh (end to end, on top of Zenoh's own transport) and custom links; iceoryx2
    /// stays on this machine and is not authenticated.
    pub security: Option<SecureConfig>,
}

impl LinkSpec {
    /// UDP from `bind` to `peer`, every datagram sealed and authenticated by a channel of
    /// `security` (a device initiates to its VE's key; a VE answers the devices it lets in),
    /// no emulation.
    pub fn udp(bind: SocketAddr, peer: SocketAddr, security: SecureConfig) -> Self {
        Self {
            transport: Transport::Udp { bind, peer },
            emulator: EmulatorConfig::default(),
            security: Some(security),
        }
    }

    /// Clear-text UDP from `bind` to `peer`, no emulation: for debugging only, since anyone
    /// who can send from the peer's address can then push the device (the CLI's
    /// `--insecure`).
    pub fn udp_insecure(bind: SocketAddr, peer: SocketAddr) -> Self {
        Self {
            transport: Transport::Udp { bind, peer },
            emulator: EmulatorConfig::default(),
            security: None,
        }
    }

    /// iceoryx2 shared memory for `role` on the services under `service`, no emulation (and
    /// no keys: the link stays on this machine).
    #[cfg(feature = "shm")]
    pub fn shm(role: steadyhand_transport::ShmRole, service: &str) -> Self {
        Self {
            transport: Transport::Shm { role, service: service.into() },
            emulator: EmulatorConfig::default(),
            security: None,
        }
    }

    /// An app's own link, no emulation.
    pub fn custom(link: Box<dyn Link + Send>) -> Self {
        Self {
            transport: Transport::Custom(link),
            emulator: EmulatorConfig::default(),
            security: None,
        }
    }

    /// The same transport with every frame sealed by a channel of `security`.
    pub fn with_security(mut self, security: SecureConfig) -> Self {
        self.security = Some(security);
        self
    }

    /// The same transport with `emulator` applied to outgoing frames.
    pub fn with_emulator(mut self, emulator: EmulatorConfig) -> Self {
        self.emulator = emulator;
        self
    }

    /// How the frames will be protected, as reports and recordings name it: `authenticated`
    /// (sealed), `local` (iceoryx2), `insecure` (clear text on a network), `custom` (an app's
    /// own link, as the app protects it).
    pub fn security_name(&self) -> &'static str {
        match (&self.security, self.transport.name()) {
            (Some(_), _) => "authenticated",
            (None, "shm") => "local",
            (None, "custom") => "custom",
            (None, _) => "insecure",
        }
    }

    /// Opens the transport and wraps it in the emulator: a link that may move to another
    /// thread (over iceoryx2 the thread-safe `ipc_threadsafe` ports), what [`Host::new`] runs
    /// over.
    pub fn open(mut self) -> Result<Emulated<Box<dyn Link + Send>>, HostError> {
        let emulator = std::mem::take(&mut self.emulator);
        Ok(Emulated::new(self.sealed()?, emulator)?)
    }

    /// Opens the transport and wraps it in the emulator, for a link that stays on this
    /// thread: over iceoryx2 its ports are the plain `ipc` service's, which take no locks (a
    /// round trip about a microsecond shorter, docs/BENCHMARKS.md) and cannot move to
    /// another thread; every other transport is the one [`LinkSpec::open`] opens. What
    /// [`Host::new_local`] runs over.
    pub fn open_local(mut self) -> Result<Emulated<Box<dyn Link>>, HostError> {
        let emulator = std::mem::take(&mut self.emulator);
        #[cfg(feature = "shm")]
        if let Transport::Shm { role, service } = &self.transport {
            refuse_keys_over_shm(&self.security)?;
            let link = steadyhand_transport::ShmLink::open(*role, service)
                .map_err(|e| shm_open_error(service, e))?;
            return Ok(Emulated::new(Box::new(link) as Box<dyn Link>, emulator)?);
        }
        Ok(Emulated::new(self.sealed()? as Box<dyn Link>, emulator)?)
    }

    /// The transport, opened and sealed by the channel of `security` if there is one.
    fn sealed(self) -> Result<Box<dyn Link + Send>, HostError> {
        let shm = self.transport.name() == "shm";
        let inner: Box<dyn Link + Send> = match self.transport {
            Transport::Udp { bind, peer } => {
                Box::new(UdpLink::bind(bind, peer).map_err(|e| match e {
                    // Names the address and what is wrong with it already.
                    LinkError::InvalidPeer { .. } => HostError::Link(e),
                    e => HostError::Open { what: format!("cannot bind UDP {bind}"), source: e },
                })?)
            }
            Transport::UdpSocket { socket, peer } => {
                Box::new(UdpLink::from_socket(socket, peer).map_err(|e| match e {
                    LinkError::InvalidPeer { .. } => HostError::Link(e),
                    e => HostError::Open { what: "cannot use the UDP socket".into(), source: e },
                })?)
            }
            #[cfg(feature = "shm")]
            Transport::Shm { role, service } => Box::new(
                steadyhand_transport::ShmLinkThreadsafe::with_config(
                    role,
                    &steadyhand_transport::ShmConfig::new(&service),
                )
                .map_err(|e| shm_open_error(&service, e))?,
            ),
            #[cfg(feature = "zenoh")]
            Transport::Zenoh { role, config, scene, user } => Box::new(
                steadyhand_transport::ZenohLink::open(&config, role, &scene, &user).map_err(
                    |e| HostError::Open {
                        what: format!("cannot open Zenoh for {scene}/{user}"),
                        source: e,
                    },
                )?,
            ),
            Transport::Custom(link) => link,
        };
        if shm {
            refuse_keys_over_shm(&self.security)?;
        }
        Ok(match self.security {
            Some(security) => {
                let channel = SecureChannel::new(security)
                    .map_err(|e| HostError::Node(NodeError::Config(e.to_string())))?;
                Box::new(SecureLink::new(inner, channel))
            }
            None => inner,
        })
    }
}

/// Keys with iceoryx2 are a mistake to say, not to ignore.
fn refuse_keys_over_shm(security: &Option<SecureConfig>) -> Result<(), HostError> {
    match security {
        Some(_) => Err(HostError::Node(NodeError::Config(
            "iceoryx2 stays on this machine and is not authenticated: no keys with \
             --transport shm"
                .into(),
        ))),
        None => Ok(()),
    }
}

/// The error of an iceoryx2 service that did not open.
#[cfg(feature = "shm")]
fn shm_open_error(service: &str, source: LinkError) -> HostError {
    HostError::Open { what: format!("cannot open iceoryx2 service {service}"), source }
}

/// A sans-IO node the host can drive: the device and VE nodes implement it.
pub trait Node {
    /// What one tick returns.
    type Tick;
    /// One received datagram.
    fn handle_datagram(&mut self, now: Duration, frame: &[u8]) -> Result<(), NodeError>;
    /// The Hello timer alone; whether the peer is known.
    fn handshake(&mut self, now: Duration) -> bool;
    /// One tick.
    fn tick(&mut self, now: Duration) -> Result<Self::Tick, NodeError>;
    /// The next packet to send.
    fn poll_transmit(&mut self) -> Option<Packet>;
    /// Counts a packet that went to the link.
    fn count_sent(&mut self);
    /// Ends the session (queues the Byes).
    fn close(&mut self, now: Duration) -> Result<(), NodeError>;
    /// Receiving counters.
    fn endpoint_stats(&self) -> EndpointStats;
    /// The round trip, where the node measures it.
    fn rtt(&self) -> Option<RttSummary> {
        None
    }
    /// Whether the last frame handled was the peer's answer to the newest state this node
    /// sent, with no tick since (the device: [`DeviceNode::answered`]); for
    /// [`Host::step`]'s lock-step read. False by default.
    fn answered(&self) -> bool {
        false
    }
    /// Answers the peer's newest state without a tick, where the node answers states (the VE:
    /// [`EnvironmentNode::repeat_reply`]); for [`Host::run_clocked`], when a tick of its own
    /// clock already stood in for that state. Nothing by default.
    fn repeat_reply(&mut self, _now: Duration) {}
    /// Records one tick (`delay`: the emulator's current outgoing delay, s).
    #[cfg(feature = "record")]
    fn record_tick(&self, tick: &Self::Tick, recorder: &NodeRecorder, delay: f64);
}

impl<const N: usize, D: HapticDevice<N>> Node for DeviceNode<N, D> {
    type Tick = DeviceTick<N>;
    fn handle_datagram(&mut self, now: Duration, frame: &[u8]) -> Result<(), NodeError> {
        DeviceNode::handle_datagram(self, now, frame)
    }
    fn handshake(&mut self, now: Duration) -> bool {
        DeviceNode::handshake(self, now)
    }
    fn tick(&mut self, now: Duration) -> Result<DeviceTick<N>, NodeError> {
        DeviceNode::tick(self, now)
    }
    fn poll_transmit(&mut self) -> Option<Packet> {
        DeviceNode::poll_transmit(self)
    }
    fn count_sent(&mut self) {
        DeviceNode::count_sent(self)
    }
    fn close(&mut self, now: Duration) -> Result<(), NodeError> {
        DeviceNode::close(self, now)
    }
    fn endpoint_stats(&self) -> EndpointStats {
        DeviceNode::endpoint_stats(self)
    }
    fn rtt(&self) -> Option<RttSummary> {
        Some(DeviceNode::rtt(self))
    }
    fn answered(&self) -> bool {
        DeviceNode::answered(self)
    }
    #[cfg(feature = "record")]
    fn record_tick(&self, tick: &DeviceTick<N>, recorder: &NodeRecorder, delay: f64) {
        recorder.device_tick(tick, self.config().dt(), delay);
    }
}

impl<const N: usize, W: World<N>> Node for EnvironmentNode<N, W> {
    type Tick = EnvironmentTick<N>;
    fn handle_datagram(&mut self, now: Duration, frame: &[u8]) -> Result<(), NodeError> {
        EnvironmentNode::handle_datagram(self, now, frame)
    }
    fn handshake(&mut self, now: Duration) -> bool {
        EnvironmentNode::handshake(self, now)
    }
    fn tick(&mut self, now: Duration) -> Result<EnvironmentTick<N>, NodeError> {
        EnvironmentNode::tick(self, now)
    }
    fn poll_transmit(&mut self) -> Option<Packet> {
        EnvironmentNode::poll_transmit(self)
    }
    fn count_sent(&mut self) {
        EnvironmentNode::count_sent(self)
    }
    fn close(&mut self, now: Duration) -> Result<(), NodeError> {
        EnvironmentNode::close(self, now);
        Ok(())
    }
    fn endpoint_stats(&self) -> EndpointStats {
        EnvironmentNode::endpoint_stats(self)
    }
    fn repeat_reply(&mut self, now: Duration) {
        EnvironmentNode::repeat_reply(self, now);
    }
    #[cfg(feature = "record")]
    fn record_tick(&self, tick: &EnvironmentTick<N>, recorder: &NodeRecorder, delay: f64) {
        recorder.environment_tick(tick, delay);
    }
}

/// What a finished host reports.
#[derive(Debug, Clone)]
pub struct HostReport {
    /// Receiving counters of the node (and packets sent).
    pub endpoint: EndpointStats,
    /// The transport's counters (foreign and oversize datagrams dropped, send errors).
    pub link: LinkStats,
    /// What the emulator did (sent, lost, reordered, still held after the drain).
    pub emulator: EmulatorStats,
    /// Send attempts that would have blocked (the frame was dropped).
    pub sends_dropped: u64,
    /// The recording, if there was one.
    #[cfg(feature = "record")]
    pub recording: Option<RecordingReport>,
}

/// Drives one sans-IO node over a link; see the module docs.
///
/// `L` is the link under the emulator: by default one that may move to another thread with
/// the host ([`Host::new`]); a [`LocalHost`] ([`Host::new_local`]) stays on the thread that
/// built it, and over iceoryx2 runs on ports that take no locks.
pub struct Host<Nd: Node, L: Link = Box<dyn Link + Send>> {
    node: Nd,
    link: Emulated<L>,
    transport: &'static str,
    origin: Instant,
    rx: [u8; MAX_FRAME_LEN],
    tx: [u8; MAX_PACKET_LEN],
    sends_dropped: u64,
    wait: Wait,
    /// When a wait last handed the node a datagram after which it was [`Node::answered`]
    /// (cleared by every tick and every other read): [`Host::step`]'s lock-step read.
    answered_at: Option<Instant>,
    #[cfg(feature = "record")]
    recorder: Option<NodeRecorder>,
}

/// A [`Host`] whose link stays on the thread that built it ([`LinkSpec::open_local`]).
pub type LocalHost<Nd> = Host<Nd, Box<dyn Link>>;

impl<Nd: Node> Host<Nd> {
    /// Opens `spec` for `node` ([`LinkSpec::open`]): the host may move to another thread.
    /// Node time starts now ([`Host::elapsed`]).
    pub fn new(node: Nd, spec: LinkSpec) -> Result<Self, HostError> {
        let transport = spec.transport.name();
        Ok(Self::over(node, spec.open()?, transport))
    }
}

impl<Nd: Node> LocalHost<Nd> {
    /// Opens `spec` for `node` on a link that stays on this thread ([`LinkSpec::open_local`]),
    /// for a host that runs where it was built, as the CLI's and the Python nodes' do. Node
    /// time starts now ([`Host::elapsed`]).
    pub fn new_local(node: Nd, spec: LinkSpec) -> Result<Self, HostError> {
        let transport = spec.transport.name();
        Ok(Self::over(node, spec.open_local()?, transport))
    }
}

impl<Nd: Node, L: Link> Host<Nd, L> {
    /// `node` over the opened `link` of transport `transport`.
    fn over(node: Nd, link: Emulated<L>, transport: &'static str) -> Self {
        Self {
            node,
            link,
            transport,
            origin: Instant::now(),
            rx: [0; MAX_FRAME_LEN],
            tx: [0; MAX_PACKET_LEN],
            sends_dropped: 0,
            wait: Wait::default(),
            answered_at: None,
            #[cfg(feature = "record")]
            recorder: None,
        }
    }

    /// How the host waits for datagrams ([`Host::wait_datagram`], between the ticks of
    /// [`Host::run`], for the peer in [`Host::run_clocked`]); [`Wait::default`] unless set.
    pub fn set_wait(&mut self, wait: Wait) {
        self.wait = wait;
    }

    /// How the host waits for datagrams.
    pub fn wait(&self) -> Wait {
        self.wait
    }

    /// Records the session to `recorder` from now on.
    #[cfg(feature = "record")]
    pub fn record(&mut self, recorder: NodeRecorder) {
        self.recorder = Some(recorder);
    }

    /// Time since the host was built: the node time to pass to [`Host::step`].
    pub fn elapsed(&self) -> Duration {
        self.origin.elapsed()
    }

    /// The node time of `at`, a clock reading already made.
    fn node_time(&self, at: Instant) -> Duration {
        at.saturating_duration_since(self.origin)
    }

    /// The transport's name ("udp", "shm", "custom").
    pub fn transport(&self) -> &'static str {
        self.transport
    }

    /// The node.
    pub fn node(&self) -> &Nd {
        &self.node
    }

    /// The node, to change it between ticks.
    pub fn node_mut(&mut self) -> &mut Nd {
        &mut self.node
    }

    /// The transport's counters (the secure channel's among them).
    pub fn link_stats(&self) -> LinkStats {
        self.link.stats()
    }

    /// The emulator's counters.
    pub fn emulator_stats(&self) -> EmulatorStats {
        self.link.emulator_stats()
    }

    /// The emulator's base delay τ(t) (s) for a frame sent now (without jitter).
    pub fn delay_now(&self) -> f64 {
        self.link.config().delay.at(self.link.clock().now().as_secs_f64())
    }

    /// Hands every waiting frame to the node, until [`MAX_UNDECODABLE_PER_TICK`] of them
    /// failed to decode (the rest wait for the next tick).
    fn receive(&mut self, now: Duration) -> Result<(), HostError> {
        self.answered_at = None;
        let undecodable_before = self.node.endpoint_stats().decode_errors.total();
        for _ in 0..MAX_DRAIN {
            let n = match self.link.try_recv(&mut self.rx) {
                Ok(Some(n)) => n,
                // Nothing more; or an in-process peer that is gone: its last frames (the Byes)
                // came before this, and silence is what the node's watchdog is for.
                Ok(None) | Err(LinkError::Disconnected) => break,
                Err(LinkError::BufferTooSmall { .. }) => continue,
                Err(e) => return Err(HostError::Recv(e)),
            };
            #[cfg(feature = "record")]
            if let Some(r) = &self.recorder {
                r.frame_received(&self.rx[..n]);
            }
            self.node.handle_datagram(now, &self.rx[..n])?;
            let undecodable = self.node.endpoint_stats().decode_errors.total();
            if undecodable - undecodable_before >= MAX_UNDECODABLE_PER_TICK {
                break;
            }
        }
        Ok(())
    }

    /// Sends everything the node transmits.
    fn transmit(&mut self) -> Result<(), HostError> {
        while let Some(packet) = self.node.poll_transmit() {
            let n = encode(&packet, &mut self.tx).map_err(NodeError::from)?;
            match self.link.send(&self.tx[..n]) {
                Ok(()) => {
                    self.node.count_sent();
                    #[cfg(feature = "record")]
                    if let Some(r) = &self.recorder {
                        r.frame_sent(&self.tx[..n]);
                    }
                }
                // A full buffer or a transient network error loses this one datagram, which the
                // protocol tolerates; so does a peer end that is gone (as a datagram to a host
                // that left is lost).
                Err(e) if e.is_transient() || matches!(e, LinkError::Disconnected) => {
                    self.sends_dropped += 1
                }
                Err(e) => return Err(HostError::Send(e)),
            }
        }
        // (Frames the emulator holds go out later; a permanent error then comes back from a
        // later `send`, just as fatal.)
        Ok(())
    }

    /// One tick at node time `now`: receive, tick, transmit, record (module docs). In lock
    /// step — right after a wait ([`Host::wait_answer`], [`Host::wait_datagram`]) that handed
    /// over the answer to what the node sent last, within [`LOCK_STEP_WINDOW`] — the link is
    /// not read first: the answer
    /// was the last frame there, and what came after it is read by the next wait or step.
    pub fn step(&mut self, now: Duration) -> Result<Nd::Tick, HostError> {
        let lock_step = self.answered_at.is_some_and(|at| at.elapsed() <= LOCK_STEP_WINDOW)
            && self.node.answered();
        self.step_receiving(now, !lock_step)
    }

    /// [`Host::step`], taking what waits on the link first only if `receive`.
    fn step_receiving(&mut self, now: Duration, receive: bool) -> Result<Nd::Tick, HostError> {
        self.answered_at = None;
        #[cfg(feature = "record")]
        let started = self.recorder.as_mut().map(|r| r.begin_tick(now));
        if receive {
            self.receive(now)?;
        }
        let tick = self.node.tick(now)?;
        self.transmit()?;
        #[cfg(feature = "record")]
        if let Some(started) = started {
            let delay = self.delay_now();
            let r = self.recorder.as_mut().expect("started only when recording");
            self.node.record_tick(&tick, r, delay);
            if r.end_tick(started) {
                r.link(
                    self.node.endpoint_stats(),
                    self.link.stats(),
                    self.link.emulator_stats(),
                    self.node.rtt(),
                );
            }
        }
        Ok(tick)
    }

    /// Waits up to `timeout` for one datagram and hands it to the node (recorded like every
    /// received frame, stamped `now`); returns whether one came. For a loop clocked by the
    /// peer's packets rather than a pacer: wait, then [`Host::step`].
    pub fn wait_datagram(&mut self, now: Duration, timeout: Duration) -> Result<bool, HostError> {
        let came = self.wait_datagram_as(now, timeout, self.wait)?;
        if came {
            // (Here, not in the waits of `run`, whose ticks always read first.)
            self.answered_at = self.node.answered().then(Instant::now);
        }
        Ok(came)
    }

    /// [`Host::wait_datagram`], waiting as `wait` says.
    fn wait_datagram_as(
        &mut self,
        now: Duration,
        timeout: Duration,
        wait: Wait,
    ) -> Result<bool, HostError> {
        let n = match self.link.recv_wait(&mut self.rx, timeout, wait) {
            Ok(Some(n)) => n,
            Ok(None) | Err(LinkError::Disconnected) => return Ok(false),
            Err(LinkError::BufferTooSmall { .. }) => return Ok(false),
            Err(e) => return Err(HostError::Recv(e)),
        };
        #[cfg(feature = "record")]
        if let Some(r) = &self.recorder {
            r.set_time(now);
            r.frame_received(&self.rx[..n]);
        }
        self.node.handle_datagram(now, &self.rx[..n])?;
        Ok(true)
    }

    /// Waits until the node took the answer to its newest state ([`Node::answered`]: for
    /// [`DeviceNode::answered`]), handing it every datagram that comes first, for at most
    /// `timeout` in all; whether the answer came. A lock-step driver's wait, then
    /// [`Host::step`]. One deadline bounds the whole wait: a state lost on the way is never
    /// answered, while the peer's own clock may keep sending forces (each a datagram, none the
    /// answer), so a wait per datagram would never end.
    pub fn wait_answer(&mut self, timeout: Duration) -> Result<bool, HostError> {
        let deadline = steadyhand_transport::link::deadline_after(timeout);
        while !self.node.answered() {
            // One clock read for both the time left and the node time.
            let now = Instant::now();
            let left = deadline.saturating_duration_since(now);
            if left.is_zero() {
                return Ok(false);
            }
            self.wait_datagram(self.node_time(now), left)?;
        }
        Ok(true)
    }

    /// Runs the handshake alone (receive, Hello timer, transmit) at `now`; whether the peer is
    /// known.
    pub fn handshake(&mut self, now: Duration) -> Result<bool, HostError> {
        #[cfg(feature = "record")]
        if let Some(r) = &self.recorder {
            r.set_time(now);
        }
        self.receive(now)?;
        let known = self.node.handshake(now);
        self.transmit()?;
        Ok(known)
    }

    /// Hellos until the peer answers, polling every millisecond, for at most `timeout`; fails
    /// with [`HostError::NoPeer`] then, or [`HostError::Interrupted`] when `stop` is set.
    pub fn wait_for_peer(
        &mut self,
        timeout: Duration,
        stop: Option<&AtomicBool>,
    ) -> Result<(), HostError> {
        let start = Instant::now();
        loop {
            if self.handshake(self.elapsed())? {
                return Ok(());
            }
            if start.elapsed() > timeout {
                return Err(HostError::NoPeer(timeout));
            }
            if stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
                return Err(HostError::Interrupted);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Runs [`Host::step`] paced by `pacer` until `duration` (of this loop) has passed, `stop`
    /// is set, or `on_tick` breaks; `on_tick` sees the host after each tick (its node, its
    /// link's counters). Node time continues from [`Host::elapsed`] at the start. Between
    /// ticks the host waits on its link and hands each datagram to the node as it arrives
    /// (module docs): with [`Wait::SpinThenBlock`] it polls for at most that long after each
    /// tick (at most a quarter of the period; the answer to what the tick sent comes then),
    /// then sleeps on the link until the pacer spins for the next tick. A failing step ends
    /// the loop with its error.
    pub fn run(
        &mut self,
        mut pacer: Pacer,
        duration: Option<Duration>,
        stop: Option<&AtomicBool>,
        mut on_tick: impl FnMut(&Self, &Nd::Tick) -> ControlFlow<()>,
    ) -> Result<LoopSummary, HostError> {
        let offset = self.elapsed();
        let origin = pacer.start();
        let answer_spin = match self.wait {
            Wait::SpinThenBlock(spin) => spin.min(pacer.period() / 4),
            Wait::Spin | Wait::Block => Duration::ZERO,
        };
        let mut failed = None;
        let mut ticked = Instant::now();
        loop {
            let scheduled = pacer.wait_with(|left| {
                if failed.is_some() {
                    return std::thread::sleep(left);
                }
                // Node time of whatever arrives now: the pacer's clock, as the ticks'.
                let now = offset + origin.elapsed();
                let spin_left = answer_spin.saturating_sub(ticked.elapsed());
                let (wait, timeout) = match self.wait {
                    Wait::SpinThenBlock(_) if !spin_left.is_zero() => {
                        (Wait::Spin, spin_left.min(left))
                    }
                    Wait::SpinThenBlock(_) => (Wait::Block, left),
                    wait => (wait, left),
                };
                if let Err(e) = self.wait_datagram_as(now, timeout, wait) {
                    failed = Some(e);
                }
            });
            if failed.is_some()
                || duration.is_some_and(|d| scheduled >= d)
                || stop.is_some_and(|s| s.load(Ordering::Relaxed))
            {
                break;
            }
            // (Always reading first: the pacer's last spin before the tick reads nothing.)
            match self.step_receiving(offset + scheduled, true) {
                Ok(tick) => {
                    ticked = Instant::now();
                    if on_tick(self, &tick).is_break() {
                        break;
                    }
                }
                Err(e) => {
                    failed = Some(e);
                    break;
                }
            }
        }
        failed.map_or(Ok(pacer.summary()), Err)
    }

    /// Runs the node clocked by its peer's state packets (module docs) until `duration` has
    /// passed, `stop` is set, or `on_tick` breaks: the host waits for datagrams one at a time
    /// ([`Host::set_wait`]; with [`Wait::SpinThenBlock`] of `s` it sleeps until `s` before
    /// the next state packet is due and polls from then on) and ticks at once after each that
    /// the node accepts, without looking for more (each is answered by its own tick), or after
    /// [`CLOCK_FALLBACK`] periods without one, and every `period` after that until the peer
    /// speaks again.
    ///
    /// The ticks its own clock made stand in for the peer's: the states that come after them
    /// (a peer that stalled catches up in a burst) are taken in without a tick of their own,
    /// as many as the own clock made, so the loop steps once per peer tick in all — the peer's
    /// ticks counted by its sequence numbers, so a state lost on the way is not made up twice.
    /// A silence of more than [`CLOCK_CATCH_UP`] own ticks is a gap, not a stall: the next
    /// state is answered at once, and the world's time runs on from where it is. A state taken
    /// in without a tick is still answered, with the last tick's force again
    /// ([`Node::repeat_reply`]; the world has not moved since): a peer that waits for each
    /// answer before its next state (a lock-step driver) would otherwise, after a pause of
    /// more than 1.5 periods, wait for the own clock's next tick for every state, for good.
    ///
    /// The summary's period errors are the spacing of the ticks against `period`, its missed
    /// deadlines the ticks the host's own clock made, and its skipped ticks the peer's states
    /// they stood in for. (The rules are the crate's `PeerClock`, a state machine tested on
    /// explicit instants; this loop waits and does what it says.)
    pub fn run_clocked(
        &mut self,
        period: Duration,
        duration: Option<Duration>,
        stop: Option<&AtomicBool>,
        mut on_tick: impl FnMut(&Self, &Nd::Tick) -> ControlFlow<()>,
    ) -> Result<LoopSummary, HostError> {
        if period.is_zero() {
            return Err(HostError::Node(NodeError::Config("a clocked loop needs a period".into())));
        }
        let start = Instant::now();
        // The peer's ticks as its state packets' sequence numbers count them.
        let peer_ticks = |host: &Self| {
            let state = host.node.endpoint_stats().state;
            state.accepted + state.skipped
        };
        let mut clock = PeerClock::new(period, start, peer_ticks(self));
        loop {
            // (`stop` is looked at in the wait below, before anything else.)
            if duration.is_some_and(|d| start.elapsed() >= d) {
                break;
            }
            let (expected, deadline) = (clock.expected(), clock.deadline());
            // What comes next, and when that was known (the tick's node time): one clock read
            // between the state's arrival and the tick that answers it.
            let (next, at) = loop {
                let now = Instant::now();
                if stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
                    // Now, not after the wait for the next state (up to 1.5 periods).
                    return Ok(clock.summary());
                }
                if now >= deadline {
                    break (clock.on_silence(now), now);
                }
                let wait = match self.wait {
                    Wait::SpinThenBlock(spin) if now + spin < expected => {
                        (Wait::Block, expected - spin - now)
                    }
                    Wait::SpinThenBlock(_) => (Wait::Spin, deadline - now),
                    wait => (wait, deadline - now),
                };
                let node_now = self.node_time(now);
                if self.wait_datagram_as(node_now, wait.1, wait.0)? {
                    let arrived = Instant::now();
                    match clock.on_datagram(arrived, peer_ticks(self)) {
                        Next::Wait => {}
                        next => break (next, arrived),
                    }
                }
            };
            let node_now = self.node_time(at);
            if next == Next::Answer {
                // The own clock already stepped for this state: no tick. It is answered all
                // the same (the last tick's force again), or a peer that waits for each
                // answer would wait for the own clock's next tick, and after it the same
                // again, for good.
                self.node.repeat_reply(node_now);
                self.transmit()?;
                continue;
            }
            let tick = self.step_receiving(node_now, false)?;
            if on_tick(self, &tick).is_break() {
                break;
            }
        }
        Ok(clock.summary())
    }

    /// Ends the session at `now`: the node says Bye, the link is told it is closing
    /// ([`Link::closing`]: a secure link starts no handshake now), the emulator's held frames
    /// (the Byes among them) are delivered — waiting at most the largest emulated delay plus
    /// [`DRAIN_MARGIN`] — and the recording is closed.
    pub fn finish(mut self, now: Duration) -> Result<HostReport, HostError> {
        #[cfg(feature = "record")]
        if let Some(r) = &self.recorder {
            r.set_time(now);
        }
        // Whatever fails here, the Byes still go out, the emulator is drained and the recording
        // is closed; the first error is returned afterwards.
        let closed = self.node.close(now).map_err(HostError::from);
        // (Nothing is read from here on, so a secure link would soon hear nothing and start a
        // handshake that nobody finishes.)
        self.link.closing();
        let sent = self.transmit();
        self.drain();
        #[cfg(feature = "record")]
        let recording = match self.recorder.take() {
            Some(r) => {
                r.link(
                    self.node.endpoint_stats(),
                    self.link.stats(),
                    self.link.emulator_stats(),
                    self.node.rtt(),
                );
                let link = self.link.stats();
                Some(r.finish(Some(&link)).map_err(|e| HostError::Record(e.to_string()))?)
            }
            None => None,
        };
        closed?;
        sent?;
        Ok(HostReport {
            endpoint: self.node.endpoint_stats(),
            link: self.link.stats(),
            emulator: self.link.emulator_stats(),
            sends_dropped: self.sends_dropped,
            #[cfg(feature = "record")]
            recording,
        })
    }

    /// Delivers the frames the emulator still holds (bounded wait).
    fn drain(&mut self) {
        let longest =
            Duration::try_from_secs_f64(self.link.config().max_hold()).unwrap_or(Duration::MAX);
        let limit = longest.saturating_add(DRAIN_MARGIN);
        let start = Instant::now();
        while self.link.held() > 0 && start.elapsed() < limit {
            self.link.poll();
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}
