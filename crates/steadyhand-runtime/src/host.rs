//! The host: builds a node's endpoint from a [`LinkSpec`] (transport → keys → one
//! [`PeerServer`], each seat's emulated network), feeds the sans-IO node what arrives with the
//! peer it came from, sends what it transmits where it names, paces it, records it, drains
//! the emulation at the end and reports. One host for every node and transport: a device, a
//! VE of one user over one link, a shared VE of K users over one socket, a Zenoh session or
//! per-user iceoryx2 services.
//!
//! The `serve`, `device` and `demo` commands, the Python nodes and the benches all run their
//! nodes through [`Host`]; an app with its own loop and link can skip it and call the node's
//! `handle_datagram` / `tick` / `poll_transmit` itself.
//!
//! Per [`Host::step`] at node time `now`:
//! 1. every frame waiting on the endpoint (at most [`MAX_DRAIN`] per seat, and at most
//!    [`MAX_UNDECODABLE_PER_TICK`] that fail to decode) is recorded on `/packets/rx` and
//!    handed to the node with its peer — except in lock step, where a driver waits for each
//!    answer ([`Host::wait_answer`]: until [`DeviceNode::answered`]) and steps at once: the
//!    answer was the last frame on the link, and a read that finds nothing costs a system
//!    call, a large part of a round trip over UDP (docs/BENCHMARKS.md);
//! 2. the node ticks;
//! 3. everything the node transmits is encoded, recorded on `/packets/tx` and sent to the
//!    peer it names: to a seat through that seat's emulated network (a device's τ1, a VE's
//!    user i's τ2ᵢ), a refusal straight; a seat nobody holds is sent nothing;
//! 4. the tick, its loop timing and, every [`LINK_EVERY_TICKS`](crate::recording::LINK_EVERY_TICKS)
//!    ticks, each seat's link counters are recorded.
//!
//! Two loops drive the steps:
//! - [`Host::run`]: paced by its own clock ([`Pacer`]). Between ticks the host waits on its
//!   endpoint ([`Host::set_wait`]) and hands each datagram to the node as it arrives, stamped
//!   with its arrival (a clock read after the wait), so a device measures the round trip to
//!   the moment the answer came rather than to its next tick.
//! - [`Host::run_clocked`]: clocked by the peer's state packets (`serve --clock device`, one
//!   user only): the rule is [`PeerClock`](crate::peer_clock)'s, written out in its module.
//!
//! The host reads every time, and does every wait, through its [`HostClock`]: on a
//! [`ManualClock`](steadyhand_transport::ManualClock) ([`Host::with_clock`]) its rules run
//! deterministically in tests.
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
//! let config = EnvironmentNodeConfig::from_scenario(&s).unwrap();
//! let mut ve = Host::new(
//!     EnvironmentNode::new(world, config).unwrap(),
//!     LinkSpec::custom(Box::new(b)),
//! ).unwrap();
//! for k in 0..100 {
//!     let now = Duration::from_millis(k);
//!     dev.step(now).unwrap();
//!     ve.step(now).unwrap();
//! }
//! assert!(dev.node().peer_known() && ve.node().peer_known(0));
//! let report = dev.finish(Duration::from_millis(100)).unwrap();
//! assert!(report.endpoint[0].frames_received > 90);
//! ```

use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Most frames one [`Host::step`] takes from the endpoint per seat (the same limit as the
/// transport's `Endpoint`), so a flood cannot stall the loop.
pub use steadyhand_transport::endpoint::MAX_DRAIN;
use steadyhand_transport::{
    DelayLine, EmulatorStats, EndpointStats, LinkError, LinkStats, MAX_FRAME_LEN, MAX_PACKET_LEN,
    MonotonicClock, PeerServer, Wait, encode,
};

#[allow(unused_imports)] // (Named in the docs.)
use crate::DeviceNode;
use crate::HostError;
use crate::NodeError;
use crate::clock::{HostClock, VIRTUAL_POLL};
use crate::link_spec::Opened;
pub use crate::link_spec::{LinkSpec, Transport};
use crate::node::{Destination, Node, PeerId};
use crate::pacer::{LoopSummary, Pacer};
pub use crate::peer_clock::{CLOCK_CATCH_UP, CLOCK_FALLBACK};
use crate::peer_clock::{Next, PeerClock};
#[cfg(feature = "record")]
use crate::recording::{NodeRecorder, RecordingReport};
use crate::report::{PacketReport, SeatPackets};

/// Most frames that fail to decode one [`Host::step`] takes from the endpoint before it
/// leaves the rest for the next tick: garbage from a peer's own address (spoofed, with
/// `--insecure`, where nothing seals the datagrams; a sealed endpoint drops forgeries before
/// they are frames, [`steadyhand_transport::secure_link::MAX_OPEN_PER_RECV`] a receive) costs
/// a tick a bounded time, and a genuine burst behind it is read on the following ticks.
pub const MAX_UNDECODABLE_PER_TICK: u64 = 64;

/// How soon after the wait that handed over the answer to the node's newest state
/// ([`Node::answered`]) a [`Host::step`] ticks without reading the link first: a lock-step
/// driver steps microseconds after its answer, and a pause long enough for the peer to send
/// something of its own in between (a device-clocked VE's own tick comes after 1.5 periods:
/// 150 µs at 10 kHz) ends the lock step, so that the step reads what the pause left.
pub const LOCK_STEP_WINDOW: Duration = Duration::from_micros(50);

/// How long [`Host::finish`] waits, beyond the longest emulated delay and jitter, for held
/// frames (the Byes) to go out.
pub const DRAIN_MARGIN: Duration = Duration::from_millis(500);

/// What a finished host reports: one entry per seat (a device's one, a VE's user i), and the
/// endpoint's own counters.
#[derive(Debug, Clone)]
pub struct HostReport {
    /// Each seat's receiving counters (and packets sent).
    pub endpoint: Vec<EndpointStats>,
    /// What each seat's emulated network did (sent, lost, reordered, still held after the
    /// drain).
    pub emulator: Vec<EmulatorStats>,
    /// The endpoint's counters (foreign and oversize datagrams dropped, send errors; with
    /// keys, handshakes and what did not authenticate), every seat's together.
    pub link: LinkStats,
    /// Which transport: `udp`, `shm`, `zenoh`, `custom`.
    pub transport: &'static str,
    /// How the frames were protected ([`LinkSpec::security_name`]).
    pub security: &'static str,
    /// Send attempts that would have blocked, or that found their peer gone (the frame was
    /// dropped).
    pub sends_dropped: u64,
    /// The recording, if there was one.
    #[cfg(feature = "record")]
    pub recording: Option<RecordingReport>,
}

impl HostReport {
    /// Seat `seat`'s packets.
    pub fn seat_packets(&self, seat: usize) -> SeatPackets {
        match (self.endpoint.get(seat), self.emulator.get(seat)) {
            (Some(endpoint), Some(emulator)) => SeatPackets::new(endpoint, emulator),
            _ => SeatPackets::default(),
        }
    }

    /// Every seat's packets together, with the endpoint's counters.
    pub fn packets(&self) -> PacketReport {
        let seats = (0..self.endpoint.len()).map(|s| self.seat_packets(s));
        PacketReport::new(seats, &self.link, self.security)
    }
}

/// Drives one sans-IO node over its endpoint; see the module docs.
///
/// `S` is the endpoint: by default one that may move to another thread with the host
/// ([`Host::new`]); a [`LocalHost`] ([`Host::new_local`]) stays on the thread that built it,
/// and over iceoryx2 runs on ports that take no locks. `C` is the clock it reads and waits
/// on.
pub struct Host<
    Nd: Node,
    S: PeerServer + ?Sized = dyn PeerServer + Send,
    C: HostClock = MonotonicClock,
> {
    node: Nd,
    network: Box<S>,
    /// What seat i is sent goes through `out[i]`.
    out: Vec<DelayLine>,
    clock: C,
    transport: &'static str,
    security: &'static str,
    rx: [u8; MAX_FRAME_LEN],
    tx: [u8; MAX_PACKET_LEN],
    sends_dropped: u64,
    wait: Wait,
    /// Node time of the wait that last handed the node a datagram after which it was
    /// [`Node::answered`] (cleared by every tick and every other read): [`Host::step`]'s
    /// lock-step read.
    answered_at: Option<Duration>,
    #[cfg(feature = "record")]
    recorder: Option<NodeRecorder>,
}

/// A [`Host`] whose endpoint stays on the thread that built it ([`Host::new_local`]).
pub type LocalHost<Nd> = Host<Nd, dyn PeerServer>;

impl<Nd: Node> Host<Nd> {
    /// Opens `spec` for `node`: the host may move to another thread. Node time starts now
    /// ([`Host::elapsed`]).
    pub fn new(node: Nd, spec: LinkSpec) -> Result<Self, HostError> {
        Self::with_clock(node, spec, MonotonicClock::new())
    }
}

impl<Nd: Node, C: HostClock> Host<Nd, dyn PeerServer + Send, C> {
    /// [`Host::new`] on `clock` (node time is its reading; a manual clock in a test).
    pub fn with_clock(node: Nd, spec: LinkSpec, clock: C) -> Result<Self, HostError> {
        let opened = spec.open(node.seats(), &clock)?;
        Self::over(node, opened, clock)
    }
}

impl<Nd: Node> LocalHost<Nd> {
    /// Opens `spec` for `node` on an endpoint that stays on this thread, for a host that runs
    /// where it was built, as the CLI's and the Python nodes' do. Node time starts now
    /// ([`Host::elapsed`]).
    pub fn new_local(node: Nd, spec: LinkSpec) -> Result<Self, HostError> {
        let clock = MonotonicClock::new();
        let opened = spec.open_local(node.seats(), &clock)?;
        Self::over(node, opened, clock)
    }
}

impl<Nd: Node, S: PeerServer + ?Sized, C: HostClock> Host<Nd, S, C> {
    /// `node` over the opened endpoint: the peers fixed from the start are bound to their
    /// seats, each seat gets its emulated network.
    fn over(mut node: Nd, opened: Opened<S>, clock: C) -> Result<Self, HostError> {
        let Opened { network, emulators, transport, security } = opened;
        for seat in 0..node.seats() {
            if let Some(peer) = network.fixed_peer(seat) {
                node.bind_peer(PeerId(peer), seat);
            }
        }
        let out = emulators.into_iter().map(DelayLine::new).collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            node,
            network,
            out,
            clock,
            transport,
            security,
            rx: [0; MAX_FRAME_LEN],
            tx: [0; MAX_PACKET_LEN],
            sends_dropped: 0,
            wait: Wait::default(),
            answered_at: None,
            #[cfg(feature = "record")]
            recorder: None,
        })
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

    /// Records the session to `recorder` from now on (made with
    /// [`NodeRecorder::create_shared`] for a VE of a shared scene).
    #[cfg(feature = "record")]
    pub fn record(&mut self, recorder: NodeRecorder) {
        self.recorder = Some(recorder);
    }

    /// Node time now: the node time to pass to [`Host::step`].
    pub fn elapsed(&self) -> Duration {
        self.clock.now()
    }

    /// The clock the host reads.
    pub fn clock(&self) -> &C {
        &self.clock
    }

    /// The transport's name ("udp", "shm", "zenoh", "custom").
    pub fn transport(&self) -> &'static str {
        self.transport
    }

    /// How the frames are protected ([`LinkSpec::security_name`]).
    pub fn security(&self) -> &'static str {
        self.security
    }

    /// The node.
    pub fn node(&self) -> &Nd {
        &self.node
    }

    /// The node, to change it between ticks.
    pub fn node_mut(&mut self) -> &mut Nd {
        &mut self.node
    }

    /// The endpoint's counters (the secure channel's among them), every seat's together.
    pub fn link_stats(&self) -> LinkStats {
        self.network.stats()
    }

    /// Seat `seat`'s emulator counters.
    pub fn emulator_stats(&self, seat: usize) -> EmulatorStats {
        self.out.get(seat).map(DelayLine::stats).unwrap_or_default()
    }

    /// The base delay τ(t) (s) of what seat `seat` is sent now (without jitter).
    pub fn delay_now(&self, seat: usize) -> f64 {
        self.out.get(seat).map_or(0.0, |l| l.delay_at(self.clock.now()))
    }

    /// Hands every held frame that is due to the endpoint.
    fn deliver_due(&mut self) {
        if self.out.iter().all(|l| l.held() == 0) {
            return;
        }
        let now = self.clock.now();
        let network = &mut self.network;
        for line in &mut self.out {
            if line.held() > 0 {
                line.poll(now, |to, frame| network.send_to(to, frame));
            }
        }
    }

    /// When the next held frame is due, if one is held.
    fn next_due(&self) -> Option<Duration> {
        self.out.iter().filter_map(DelayLine::next_due).min()
    }

    /// Waits up to `timeout` for one frame as `wait` says, delivering held frames as they
    /// fall due meanwhile (module docs, and the clock's for a manual clock).
    fn wait_frame(
        &mut self,
        timeout: Duration,
        wait: Wait,
    ) -> Result<Option<(u64, usize)>, LinkError> {
        if self.clock.is_real() && self.next_due().is_none() {
            // (Nothing held: one wait, no clock read.)
            return self.network.recv_wait_from(&mut self.rx, timeout, wait);
        }
        let deadline = self.clock.now().saturating_add(timeout);
        loop {
            self.deliver_due();
            let now = self.clock.now();
            let left = deadline.saturating_sub(now);
            let slice = match self.next_due() {
                Some(due) => left.min(due.saturating_sub(now)),
                None => left,
            };
            let got = if self.clock.is_real() {
                self.network.recv_wait_from(&mut self.rx, slice, wait)?
            } else {
                match self.network.try_recv_from(&mut self.rx)? {
                    Some(got) => Some(got),
                    None => {
                        self.clock.sleep(slice.min(VIRTUAL_POLL));
                        None
                    }
                }
            };
            if got.is_some() {
                return Ok(got);
            }
            if self.clock.now() >= deadline {
                self.deliver_due();
                return Ok(None);
            }
        }
    }

    /// Hands every waiting frame to the node, until [`MAX_DRAIN`] per seat were read or
    /// [`MAX_UNDECODABLE_PER_TICK`] of them failed to decode (the rest wait for the next tick).
    fn receive(&mut self, now: Duration) -> Result<(), HostError> {
        self.answered_at = None;
        self.deliver_due();
        let undecodable_before = self.node.undecodable();
        for _ in 0..MAX_DRAIN * self.node.seats().max(1) {
            let (peer, n) = match self.network.try_recv_from(&mut self.rx) {
                Ok(Some(got)) => got,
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
            self.node.handle_datagram(now, PeerId(peer), &self.rx[..n])?;
            if self.node.undecodable() - undecodable_before >= MAX_UNDECODABLE_PER_TICK {
                break;
            }
        }
        Ok(())
    }

    /// Sends everything the node transmits to the peer it names: to a seat through that
    /// seat's emulated network, a refusal straight.
    fn transmit(&mut self) -> Result<(), HostError> {
        while let Some((to, packet)) = self.node.poll_transmit() {
            let n = encode(&packet, &mut self.tx).map_err(NodeError::from)?;
            // A free seat's Hellos are for nobody.
            let Some(PeerId(peer)) = self.node.peer_for(to) else { continue };
            let frame = &self.tx[..n];
            let network = &mut self.network;
            let sent = match to {
                Destination::Seat(seat) => match self.out.get_mut(seat) {
                    Some(line) => {
                        // (A transparent line reads no clock.)
                        let now =
                            if line.is_transparent() { Duration::ZERO } else { self.clock.now() };
                        line.send(now, peer, frame, |to, f| network.send_to(to, f))
                    }
                    None => Err(LinkError::Disconnected),
                },
                Destination::Peer(_) => network.send_to(peer, frame),
            };
            match sent {
                Ok(()) => {
                    self.node.count_sent(to);
                    #[cfg(feature = "record")]
                    if let Some(r) = &self.recorder {
                        r.frame_sent(&self.tx[..n]);
                    }
                }
                // A full buffer or a transient network error loses this one datagram, which the
                // protocol tolerates; so does a peer end that is gone (as a datagram to a host
                // that left is lost), or one without keys yet.
                Err(e) if e.is_transient() || matches!(e, LinkError::Disconnected) => {
                    self.sends_dropped += 1
                }
                Err(e) => return Err(HostError::Send(e)),
            }
        }
        // (Frames the emulation holds go out later; a permanent error then comes back from a
        // later send, just as fatal.)
        Ok(())
    }

    /// One tick at node time `now`: receive, tick, transmit, record (module docs). In lock
    /// step — right after a wait ([`Host::wait_answer`], [`Host::wait_datagram`]) that handed
    /// over the answer to what the node sent last, within [`LOCK_STEP_WINDOW`] of node time
    /// — the endpoint is not read first: the answer was the last frame there, and what came
    /// after it is read by the next wait or step.
    pub fn step(&mut self, now: Duration) -> Result<&Nd::Tick, HostError> {
        let lock_step =
            self.answered_at.is_some_and(|at| now.saturating_sub(at) <= LOCK_STEP_WINDOW)
                && self.node.answered();
        self.step_receiving(now, !lock_step)?;
        Ok(self.node.last_tick())
    }

    /// [`Host::step`], taking what waits on the endpoint first only if `receive`.
    fn step_receiving(&mut self, now: Duration, receive: bool) -> Result<(), HostError> {
        self.answered_at = None;
        #[cfg(feature = "record")]
        let started = self.recorder.as_mut().map(|r| r.begin_tick(now));
        if receive {
            self.receive(now)?;
        }
        self.node.tick(now)?;
        self.transmit()?;
        #[cfg(feature = "record")]
        if let Some(started) = started {
            self.record_tick(started);
        }
        Ok(())
    }

    /// Step 4 of the module docs.
    #[cfg(feature = "record")]
    fn record_tick(&mut self, started: std::time::Instant) {
        if let Some(r) = &self.recorder {
            self.node.record_tick(r, &|seat| self.delay_now(seat));
        }
        let due = self.recorder.as_mut().is_some_and(|r| r.end_tick(started));
        if due && let Some(r) = &self.recorder {
            self.record_links(r);
        }
    }

    /// Each seat's link counters (the endpoint's are every seat's).
    #[cfg(feature = "record")]
    fn record_links(&self, recorder: &NodeRecorder) {
        let link = self.network.stats();
        let rtt = self.node.rtt();
        for seat in 0..self.node.seats() {
            let emulator = self.emulator_stats(seat);
            recorder.link(seat, self.node.endpoint_stats(seat), link, emulator, rtt);
        }
    }

    /// Waits up to `timeout` for one datagram and hands it to the node (recorded like every
    /// received frame, stamped with its arrival); returns whether one came. For a loop clocked
    /// by the peer's packets rather than a pacer: wait, then [`Host::step`].
    pub fn wait_datagram(&mut self, timeout: Duration) -> Result<bool, HostError> {
        let Some(arrived) = self.wait_datagram_as(timeout, self.wait)? else { return Ok(false) };
        if self.node.answered() {
            // (Here, not in the waits of `run`, whose ticks always read first.)
            self.answered_at = Some(arrived);
        }
        Ok(true)
    }

    /// [`Host::wait_datagram`], waiting as `wait` says; the node time the datagram arrived
    /// at (one clock read, after the wait), if one came.
    fn wait_datagram_as(
        &mut self,
        timeout: Duration,
        wait: Wait,
    ) -> Result<Option<Duration>, HostError> {
        self.answered_at = None;
        let (peer, n) = match self.wait_frame(timeout, wait) {
            Ok(Some(got)) => got,
            Ok(None) | Err(LinkError::Disconnected) => return Ok(None),
            Err(LinkError::BufferTooSmall { .. }) => return Ok(None),
            Err(e) => return Err(HostError::Recv(e)),
        };
        let now = self.clock.now();
        #[cfg(feature = "record")]
        if let Some(r) = &self.recorder {
            r.set_time(now);
            r.frame_received(&self.rx[..n]);
        }
        self.node.handle_datagram(now, PeerId(peer), &self.rx[..n])?;
        Ok(Some(now))
    }

    /// Waits until the node took the answer to its newest state ([`Node::answered`]: for
    /// [`DeviceNode::answered`]), handing it every datagram that comes first, for at most
    /// `timeout` in all; whether the answer came. A lock-step driver's wait, then
    /// [`Host::step`]. One deadline bounds the whole wait: a state lost on the way is never
    /// answered, while the peer's own clock may keep sending forces (each a datagram, none the
    /// answer), so a wait per datagram would never end.
    pub fn wait_answer(&mut self, timeout: Duration) -> Result<bool, HostError> {
        let deadline = self.clock.now().saturating_add(timeout);
        while !self.node.answered() {
            let left = deadline.saturating_sub(self.clock.now());
            if left.is_zero() {
                return Ok(false);
            }
            self.wait_datagram(left)?;
        }
        Ok(true)
    }

    /// Runs the handshake alone (receive, Hello timer, transmit) at `now`; whether a peer is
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

    /// Hellos until a peer answers, looking every millisecond, for at most `timeout`; fails
    /// with [`HostError::NoPeer`] then, or [`HostError::Interrupted`] when `stop` is set.
    pub fn wait_for_peer(
        &mut self,
        timeout: Duration,
        stop: Option<&AtomicBool>,
    ) -> Result<(), HostError> {
        let start = self.clock.now();
        loop {
            if self.handshake(self.elapsed())? {
                return Ok(());
            }
            if self.clock.now().saturating_sub(start) > timeout {
                return Err(HostError::NoPeer(timeout));
            }
            if stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
                return Err(HostError::Interrupted);
            }
            self.clock.sleep(Duration::from_millis(1));
        }
    }

    /// Runs [`Host::step`] paced by `pacer` until `duration` (of this loop) has passed, `stop`
    /// is set, or `on_tick` breaks; `on_tick` sees the host after each tick (its node, its
    /// link's counters) and what the tick did. Node time continues from [`Host::elapsed`] at
    /// the start. Between ticks the host waits on its endpoint and hands each datagram to the
    /// node as it arrives (module docs): with [`Wait::SpinThenBlock`] it polls for at most
    /// that long after each tick (at most a quarter of the period; the answer to what the
    /// tick sent comes then), then sleeps on the endpoint until the pacer spins for the next
    /// tick. A failing step ends the loop with its error.
    pub fn run(
        &mut self,
        mut pacer: Pacer<C>,
        duration: Option<Duration>,
        stop: Option<&AtomicBool>,
        mut on_tick: impl FnMut(&Self, &Nd::Tick) -> ControlFlow<()>,
    ) -> Result<LoopSummary, HostError> {
        let offset = self.elapsed();
        let answer_spin = match self.wait {
            Wait::SpinThenBlock(spin) => spin.min(pacer.period() / 4),
            Wait::Spin | Wait::Block => Duration::ZERO,
        };
        let mut failed = None;
        let mut ticked = offset;
        loop {
            let scheduled = pacer.wait_with(|left| {
                if failed.is_some() {
                    return self.clock.sleep(left);
                }
                let now = self.clock.now();
                let spin_left = answer_spin.saturating_sub(now.saturating_sub(ticked));
                let (wait, timeout) = match self.wait {
                    Wait::SpinThenBlock(_) if !spin_left.is_zero() => {
                        (Wait::Spin, spin_left.min(left))
                    }
                    Wait::SpinThenBlock(_) => (Wait::Block, left),
                    wait => (wait, left),
                };
                if let Err(e) = self.wait_datagram_as(timeout, wait) {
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
                Ok(()) => {
                    ticked = self.clock.now();
                    if on_tick(self, self.node.last_tick()).is_break() {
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

    /// Runs a node of one seat clocked by its peer's state packets (the rule is
    /// [`PeerClock`](crate::peer_clock)'s) until `duration` has passed, `stop` is set, or
    /// `on_tick` breaks: the host waits for datagrams one at a time ([`Host::set_wait`]; with
    /// [`Wait::SpinThenBlock`] of `s` it sleeps until `s` before the next state packet is due
    /// and polls from then on) and ticks at once after each that the node accepts, without
    /// looking for more (each is answered by its own tick), or after [`CLOCK_FALLBACK`]
    /// periods without one, and every `period` after that until the peer speaks again; a
    /// state an own tick stood in for is answered without a tick ([`Node::repeat_reply`]).
    ///
    /// The summary's period errors are the spacing of the ticks against `period`, its missed
    /// deadlines the ticks the host's own clock made, and its skipped ticks the peer's states
    /// they stood in for.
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
        if self.node.seats() != 1 {
            return Err(HostError::Node(NodeError::Config(format!(
                "a loop clocked by its peer serves one seat, not {}: a shared VE keeps its own \
                 clock (one device cannot set the pace of the others' world)",
                self.node.seats()
            ))));
        }
        let start = self.clock.now();
        // The peer's ticks as its state packets' sequence numbers count them.
        let peer_ticks = |host: &Self| {
            let state = host.node.endpoint_stats(0).state;
            state.accepted + state.skipped
        };
        let mut clock = PeerClock::new(period, start, peer_ticks(self));
        loop {
            // (`stop` is looked at in the wait below, before anything else.)
            if duration.is_some_and(|d| self.clock.now().saturating_sub(start) >= d) {
                break;
            }
            let (expected, deadline) = (clock.expected(), clock.deadline());
            // What comes next, and when that was known (the tick's node time): the state's
            // arrival, read once, is the tick's time.
            let (next, at) = loop {
                let now = self.clock.now();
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
                if let Some(arrived) = self.wait_datagram_as(wait.1, wait.0)? {
                    match clock.on_datagram(arrived, peer_ticks(self)) {
                        Next::Wait => {}
                        next => break (next, arrived),
                    }
                }
            };
            if next == Next::Answer {
                // The own clock already stepped for this state: no tick. It is answered all
                // the same (the last tick's force again), or a peer that waits for each
                // answer would wait for the own clock's next tick, and after it the same
                // again, for good.
                self.node.repeat_reply(at);
                self.transmit()?;
                continue;
            }
            self.step_receiving(at, false)?;
            if on_tick(self, self.node.last_tick()).is_break() {
                break;
            }
        }
        Ok(clock.summary())
    }

    /// Ends the session at `now`: the node says Bye, the endpoint is told it is closing
    /// ([`PeerServer::closing`]: a secure link starts no handshake now), the emulation's held
    /// frames (the Byes among them) are delivered — waiting at most the largest emulated
    /// delay plus [`DRAIN_MARGIN`] — and the recording is closed.
    pub fn finish(mut self, now: Duration) -> Result<HostReport, HostError> {
        #[cfg(feature = "record")]
        if let Some(r) = &self.recorder {
            r.set_time(now);
        }
        // Whatever fails here, the Byes still go out, the emulation is drained and the
        // recording is closed; the first error is returned afterwards.
        let closed = self.node.close(now).map_err(HostError::from);
        // (Nothing is read from here on, so a secure link would soon hear nothing and start a
        // handshake that nobody finishes.)
        self.network.closing();
        let sent = self.transmit();
        self.drain();
        #[cfg(feature = "record")]
        let recording = match self.recorder.take() {
            Some(r) => {
                self.record_links(&r);
                let link = self.network.stats();
                Some(r.finish(Some(&link)).map_err(|e| HostError::Record(e.to_string()))?)
            }
            None => None,
        };
        closed?;
        sent?;
        let seats = 0..self.node.seats();
        Ok(HostReport {
            endpoint: seats.clone().map(|s| self.node.endpoint_stats(s)).collect(),
            emulator: seats.map(|s| self.emulator_stats(s)).collect(),
            link: self.network.stats(),
            transport: self.transport,
            security: self.security,
            sends_dropped: self.sends_dropped,
            #[cfg(feature = "record")]
            recording,
        })
    }

    /// Delivers the frames the emulation still holds (bounded wait).
    fn drain(&mut self) {
        let longest = self.out.iter().map(|l| l.config().max_hold()).fold(0.0, f64::max);
        let limit = Duration::try_from_secs_f64(longest).unwrap_or(Duration::MAX);
        let limit = limit.saturating_add(DRAIN_MARGIN);
        let start = self.clock.now();
        while self.out.iter().any(|l| l.held() > 0)
            && self.clock.now().saturating_sub(start) < limit
        {
            self.deliver_due();
            self.clock.sleep(Duration::from_millis(1));
        }
    }
}
