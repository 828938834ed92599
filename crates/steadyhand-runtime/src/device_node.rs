//! The device-side node: a haptic device and the compensator's device half, as a state
//! machine with no I/O (quinn-proto style: datagrams in, packets out, explicit `now`).
//!
//! Per tick, the caller (the [`Host`](crate::host::Host), or an app with its own link):
//! 1. hands every datagram that arrived to [`DeviceNode::handle_datagram`]: the newest
//!    EnvironmentForce is held as the latest F_e; control packets run the handshake (a new VE
//!    session resets the device half: its model state x_c belonged to the old VE);
//! 2. calls [`DeviceNode::tick`], which
//!    - scales the latest F_e by the watchdog gain and limits it so that `α F_e` stays within
//!      the device's `max_force`;
//!    - reads x_m, ẋ_m from the device and steps the device half with that force (MMSP: eq. 4,
//!      x_h = x_m + x_c) — the model must integrate exactly the force the device will feel, or
//!      x_h would no longer cancel F_e;
//!    - commands the half's α F_e(t − τ2) through a final [`ForceLimiter`] — finite and within
//!      `max_force`, always, whatever a compensator computes;
//!    - queues x_h, ẋ_h for the VE;
//! 3. sends what [`DeviceNode::poll_transmit`] returns until it returns `None`.
//!
//! ```
//! use std::time::Duration;
//! use steadyhand_core::Scenario;
//! use steadyhand_runtime::{DeviceNode, DeviceNodeConfig, DeviceSpec, SimulatedDevice};
//!
//! let scenario = Scenario::preset("fig4").unwrap();
//! let device = SimulatedDevice::<1>::new(&scenario, DeviceSpec::new(20.0)).unwrap();
//! let mut node = DeviceNode::new(device, DeviceNodeConfig::from_scenario(&scenario)).unwrap();
//! let now = Duration::ZERO;
//! let tick = node.tick(now).unwrap(); // no VE yet: no force
//! assert_eq!(tick.force[0], 0.0);
//! // A Hello (the VE is not known yet), then the first DeviceState.
//! let kinds: Vec<_> = std::iter::from_fn(|| node.poll_transmit()).map(|p| p.kind()).collect();
//! assert_eq!(kinds.len(), 2);
//! ```

use std::time::Duration;

use hdrhistogram::Histogram;
use serde::Serialize;
use steadyhand_core::compensator::BoxedDeviceHalf;
use steadyhand_core::{
    BackwardSample, CompensatorKind, CompensatorParams, Latest, ParamError, Scenario, Vector,
};
use steadyhand_transport::{ANY_USER, Body, EndpointStats, Packet};

use crate::connection::{Connection, Received};
use crate::device::HapticDevice;
use crate::node::{Destination, Node, PeerId};
use crate::safety::{ForceLimiter, LinkEvent, LinkState, Watchdog, WatchdogConfig};
use crate::session::{PeerEvent, new_session_id};
use crate::{NodeError, RttSummary};

/// How the device node is set up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceNodeConfig {
    /// Which compensator's device half to run (ignored by [`DeviceNode::with_half_factory`]).
    pub compensator: CompensatorKind,
    /// M̂, B̂, α.
    pub params: CompensatorParams,
    /// Loop rate (Hz): the device half's model steps at dt = 1 / rate, and Hello announces it.
    pub rate_hz: f64,
    /// This node's session id.
    pub session_id: u64,
    /// Link watchdog timing.
    pub watchdog: WatchdogConfig,
    /// The user of a shared VE this device asks to be ([`ANY_USER`]: the next free one; a
    /// single-user VE is user 0).
    pub user: u16,
}

impl DeviceNodeConfig {
    /// MMSP with the scenario's model (M̂, B̂, α) at its rate 1/dt, a fresh session id and the
    /// default watchdog; change any field afterwards.
    pub fn from_scenario(scenario: &Scenario) -> Self {
        Self {
            compensator: CompensatorKind::Mmsp,
            params: scenario.compensator_params(),
            rate_hz: 1.0 / scenario.dt,
            session_id: new_session_id(),
            watchdog: WatchdogConfig::default(),
            user: ANY_USER,
        }
    }

    /// The step dt = 1 / rate (s).
    pub fn dt(&self) -> f64 {
        1.0 / self.rate_hz
    }
}

/// Everything one device tick did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceTick<const N: usize> {
    /// Node time of the tick.
    pub now: Duration,
    /// Ticks before this one (so `tick · dt` is the device's model time).
    pub tick: u64,
    /// x_m.
    pub x_m: Vector<N>,
    /// ẋ_m.
    pub v_m: Vector<N>,
    /// F_h, when the device reports it.
    pub f_h: Option<Vector<N>>,
    /// x_h sent.
    pub x_h: Vector<N>,
    /// ẋ_h sent.
    pub v_h: Vector<N>,
    /// α F_e(t − τ2) from the device half (after watchdog gain and input limit), in F_e's
    /// sign convention: the device is pushed with its negative.
    pub f_e_recv: Vector<N>,
    /// Force commanded on the device (N).
    pub force: Vector<N>,
    /// Watchdog gain applied.
    pub gain: f64,
    /// Link state after this tick.
    pub link: LinkState,
    /// State change in this tick, if any.
    pub event: Option<LinkEvent>,
}

/// Counters of the device node.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct DeviceNodeStats {
    /// Ticks run.
    pub steps: u64,
    /// Force packets accepted (newest-wins).
    pub forces_received: u64,
    /// Times the VE (re)joined.
    pub peer_joins: u64,
    /// Times the VE left with Bye.
    pub peer_byes: u64,
    /// Watchdog state changes.
    pub link_events: u64,
    /// Ticks whose force was clamped to the device limit (before the half, after it, or both).
    pub forces_clamped: u64,
    /// Non-finite force requests replaced by zero.
    pub forces_non_finite: u64,
    /// Force samples dropped as implausibly large.
    pub forces_rejected: u64,
    /// Times the device half was reset because its output became non-finite.
    pub compensator_resets: u64,
    /// Ticks that began with the VE's answer to the state the tick before sent already taken
    /// (a force echoing that state's `sent_ns`): the VE answered within the device's tick. A
    /// VE stepped by the device's packets over a path shorter than a tick answers nearly
    /// every one.
    pub ticks_answered: u64,
}

/// Builds a fresh device half (at start, after a VE restart, after a non-finite state).
pub type DeviceHalfFactory<const N: usize> =
    Box<dyn Fn() -> Result<BoxedDeviceHalf<N>, ParamError> + Send>;

/// The device-side runtime node; see the module docs.
pub struct DeviceNode<const N: usize, D: HapticDevice<N>> {
    device: D,
    config: DeviceNodeConfig,
    make_half: DeviceHalfFactory<N>,
    half: BoxedDeviceHalf<N>,
    connection: Connection,
    /// The latest F_e received, held between arrivals (none before the first of a session).
    latest: Latest<BackwardSample<N>>,
    /// The VE said Bye; the half still holds that session's model state x_c.
    half_outlived_peer: bool,
    watchdog: Watchdog,
    /// Limits F_e before the compensator sees it (to max_force / |α|).
    input_limiter: ForceLimiter,
    /// The last guard on what is commanded.
    limiter: ForceLimiter,
    max_plausible_force: f64,
    rtt: Histogram<u64>,
    /// `sent_ns` of the newest DeviceState sent (None before the first).
    newest_state_ns: Option<u64>,
    /// The newest state's `sent_ns` was the one before's too (ticks at the same `now`): an
    /// echo of it does not say which state it answers.
    newest_stamp_repeated: bool,
    /// The last frame handled was a force answering the newest state ([`DeviceNode::answered`]).
    answered: bool,
    /// A force answering the newest state was taken since the last tick (later frames do not
    /// clear it): [`DeviceNodeStats::ticks_answered`].
    answer_taken: bool,
    stats: DeviceNodeStats,
    /// The last tick (for a host: [`Node::last_tick`]).
    last_tick: DeviceTick<N>,
    /// The peer its VE is (as a host names it: a single-peer link's is peer 0).
    peer: PeerId,
}

impl<const N: usize, D: HapticDevice<N>> DeviceNode<N, D> {
    /// A node driving `device` with the device half of `config.compensator`.
    pub fn new(device: D, config: DeviceNodeConfig) -> Result<Self, NodeError> {
        let (kind, params, dt) = (config.compensator, config.params, config.dt());
        Self::with_half_factory(
            device,
            config,
            Box::new(move || kind.device_half::<N>(&params, dt)),
        )
    }

    /// A node running halves built by `make_half` (any [`steadyhand_core::DeviceHalf`]).
    pub fn with_half_factory(
        device: D,
        config: DeviceNodeConfig,
        make_half: DeviceHalfFactory<N>,
    ) -> Result<Self, NodeError> {
        device.spec().validate()?;
        config.watchdog.validate()?;
        if !(config.rate_hz.is_finite() && config.rate_hz > 0.0) {
            return Err(
                ParamError::NotPositive { field: "rate_hz".into(), value: config.rate_hz }.into()
            );
        }
        let half = make_half()?;
        let spec = *device.spec();
        let alpha = config.params.alpha.abs();
        Ok(Self {
            input_limiter: ForceLimiter::new(if alpha > 0.0 {
                spec.max_force / alpha
            } else {
                spec.max_force
            }),
            limiter: ForceLimiter::new(spec.max_force),
            max_plausible_force: spec.max_plausible_force(),
            device,
            make_half,
            half,
            connection: {
                let mut c = Connection::new(config.session_id, N, config.rate_hz)?;
                c.set_seat(config.user, 0);
                c
            },
            latest: Latest::none(),
            half_outlived_peer: false,
            watchdog: Watchdog::new(config.watchdog),
            rtt: Histogram::new_with_bounds(1, 600_000_000_000, 3).expect("static bounds"),
            newest_state_ns: None,
            newest_stamp_repeated: false,
            answered: false,
            answer_taken: false,
            stats: DeviceNodeStats::default(),
            last_tick: DeviceTick {
                now: Duration::ZERO,
                tick: 0,
                x_m: Vector::zeros(),
                v_m: Vector::zeros(),
                f_h: None,
                x_h: Vector::zeros(),
                v_h: Vector::zeros(),
                f_e_recv: Vector::zeros(),
                force: Vector::zeros(),
                gain: 0.0,
                link: LinkState::Waiting,
                event: None,
            },
            peer: PeerId(0),
            config,
        })
    }

    /// One datagram that arrived at node time `now`.
    pub fn handle_datagram(&mut self, now: Duration, frame: &[u8]) -> Result<(), NodeError> {
        let received = self.connection.handle_datagram(now, frame);
        self.handle_received(now, received)
    }

    /// One already decoded packet that arrived at `now` (it goes through the same
    /// newest-wins and session checks as a datagram).
    pub fn handle_packet(&mut self, now: Duration, packet: Packet) -> Result<(), NodeError> {
        let received = self.connection.handle_packet(now, packet);
        self.handle_received(now, received)
    }

    fn handle_received(&mut self, now: Duration, received: Received) -> Result<(), NodeError> {
        self.answered = false;
        match received {
            Received::State(p) => {
                if let Body::EnvironmentForce(f) = p.body {
                    if self.peer_left() {
                        // A late force of a VE that said Bye: it must not revive the link.
                        return Ok(());
                    }
                    let sample = BackwardSample::<N>::from(&f);
                    // `!(… <= …)`: a NaN (possible through `handle_packet`) is implausible too.
                    if !(sample.f.norm() <= self.max_plausible_force && sample.energy.is_finite()) {
                        // Not a sign of a healthy link either: it must not keep the watchdog
                        // from fading out the force held from before.
                        self.stats.forces_rejected += 1;
                        return Ok(());
                    }
                    self.latest.arrive(sample);
                    self.stats.forces_received += 1;
                    self.watchdog.heard(now);
                    // The VE echoes the newest `sent_ns` it took: ours, if it had our newest.
                    self.answered =
                        !self.newest_stamp_repeated && self.newest_state_ns == Some(p.echo_ns);
                    self.answer_taken |= self.answered;
                    let now_ns = u64::try_from(now.as_nanos()).unwrap_or(u64::MAX);
                    if p.echo_ns > 0 && now_ns > p.echo_ns {
                        self.rtt.saturating_record(now_ns - p.echo_ns);
                    }
                }
            }
            Received::Peer(PeerEvent::Joined(_)) => {
                // A new VE: its model copy x_s starts over, so must ours (x_c), or x_h = x_m + x_c
                // would carry the old VE's history and shift the new VE's world by x_c. The
                // new VE starts its session at our first sample sent after this reset (it resets
                // on our answering Hello) and rebases x_s so that the coupling starts relaxed.
                self.latest.clear();
                self.half = (self.make_half)()?;
                self.half_outlived_peer = false;
                self.stats.peer_joins += 1;
            }
            Received::Peer(PeerEvent::Left(_)) => {
                // The session is over: the force fades out along the watchdog ramp, and once it
                // is gone the model starts over (see `tick`).
                self.watchdog.peer_left();
                self.half_outlived_peer = true;
                self.stats.peer_byes += 1;
            }
            Received::Peer(PeerEvent::Refused { user, users, reason }) => {
                // A device still rendering the VE's force (its seat was given away while its
                // link was down, say) first fades the force out; the VE repeats the refusal,
                // and once nothing is rendered the session ends with it.
                if self.connection.peer().is_some() && self.watchdog.gain() > 0.0 {
                    self.watchdog.peer_left();
                    return Ok(());
                }
                return Err(NodeError::Refused(reason.describe(user, users)));
            }
            Received::Nothing | Received::Undecodable => {}
        }
        Ok(())
    }

    /// Runs only the handshake timer (Hello until the VE answers) without touching the device;
    /// returns whether the VE is known. Lets an app wait for its peer before it starts the
    /// haptic loop.
    pub fn handshake(&mut self, now: Duration) -> bool {
        self.connection.poll(now);
        self.connection.peer().is_some()
    }

    /// One tick at node time `now` (monotonic, from the node's start).
    pub fn tick(&mut self, now: Duration) -> Result<DeviceTick<N>, NodeError> {
        if self.connection.is_closed() {
            return Err(NodeError::Closed);
        }
        if self.answer_taken {
            self.stats.ticks_answered += 1;
        }
        self.answered = false;
        self.answer_taken = false;
        self.connection.poll(now);
        let (gain, event) = self.watchdog.update(now);
        if event.is_some() {
            self.stats.link_events += 1;
        }
        if self.half_outlived_peer && gain == 0.0 {
            // The VE said Bye and its force has faded out: start the model over now, so that
            // the next VE's first samples already carry x_h = x_m — it may see those before we
            // see its Hello, and a reset after that would make x_h jump under it.
            self.half = (self.make_half)()?;
            self.latest.clear();
            self.half_outlived_peer = false;
        }
        let clamped_before = self.input_limiter.clamped + self.limiter.clamped;
        let applied = match self.latest.get() {
            Some(s) => Latest::of(BackwardSample {
                f: self.input_limiter.limit(&(s.f * gain)),
                energy: s.energy,
            }),
            None => Latest::none(),
        };
        let reading = self.device.read()?;
        let cmd = self.half.step(&reading.x, &reading.v, &applied);
        let force = self.limiter.limit(&(-cmd.f_e_recv));
        self.device.command_force(&force)?;

        let sample = &cmd.sample;
        if sample.x.iter().chain(sample.v.iter()).all(|c| c.is_finite())
            && sample.energy.is_finite()
        {
            self.connection.send(now, Body::DeviceState(sample.into()));
            // (The same stamp as the packet's `sent_ns`, Session::packet.)
            let sent_ns = u64::try_from(now.as_nanos()).unwrap_or(u64::MAX);
            self.newest_stamp_repeated = self.newest_state_ns == Some(sent_ns);
            self.newest_state_ns = Some(sent_ns);
        } else {
            // The model state overflowed (absurd but plausible forces for a long time): start
            // the model over rather than stop the loop or send garbage.
            self.half = (self.make_half)()?;
            self.stats.compensator_resets += 1;
        }
        let tick = self.stats.steps;
        self.stats.steps += 1;
        if self.input_limiter.clamped + self.limiter.clamped > clamped_before {
            self.stats.forces_clamped += 1;
        }
        self.stats.forces_non_finite = self.limiter.non_finite;
        self.last_tick = DeviceTick {
            now,
            tick,
            x_m: reading.x,
            v_m: reading.v,
            f_h: reading.f_h,
            x_h: cmd.sample.x,
            v_h: cmd.sample.v,
            f_e_recv: cmd.f_e_recv,
            force,
            gain,
            link: self.watchdog.state(),
            event,
        };
        Ok(self.last_tick)
    }

    /// The next packet to send, if any.
    pub fn poll_transmit(&mut self) -> Option<Packet> {
        self.connection.poll_transmit()
    }

    /// Ends the session: queues the Byes and commands zero force (the Byes are queued even if
    /// the device fails). Later ticks are refused.
    pub fn close(&mut self, now: Duration) -> Result<(), NodeError> {
        self.connection.close(now);
        self.device.command_force(&Vector::zeros())?;
        Ok(())
    }

    /// Whether the VE is known (its Hello arrived and it has not said Bye).
    pub fn peer_known(&self) -> bool {
        self.connection.peer().is_some()
    }

    /// The user the VE gave this device and how many users it serves, once its Hello arrived
    /// (a single-user VE: user 0 of 1).
    pub fn seat(&self) -> Option<(u16, u16)> {
        self.connection.peer_seat()
    }

    /// Whether the VE said Bye after having joined (and no VE has joined since).
    pub fn peer_left(&self) -> bool {
        self.stats.peer_byes > 0 && self.connection.peer().is_none()
    }

    /// The device.
    pub fn device(&self) -> &D {
        &self.device
    }

    /// The configuration.
    pub fn config(&self) -> &DeviceNodeConfig {
        &self.config
    }

    /// Node counters.
    pub fn stats(&self) -> DeviceNodeStats {
        self.stats
    }

    /// Receiving counters (packets, decode errors by cause, newest-wins drops).
    pub fn endpoint_stats(&self) -> EndpointStats {
        self.connection.stats()
    }

    /// Counts a packet handed to the link (the host calls it for each transmit it sent).
    pub fn count_sent(&mut self) {
        self.connection.count_sent();
    }

    /// Whether the last frame handled was the VE's force answering the newest state this node
    /// sent (its `echo_ns` is that state's `sent_ns`: the VE had our newest x_h when it
    /// computed it), with no tick since. A driver that waits for each answer before its next
    /// tick (lock step) waits until this holds: a frame that came before the answer (a force
    /// the VE's own clock sent while this node was paused, a duplicate) is not the answer,
    /// and taking it for one would leave the driver a tick behind from then on. A state lost
    /// on the way is never answered: bound the whole wait (`Host::wait_answer`).
    pub fn answered(&self) -> bool {
        self.answered
    }

    /// Round trip device → VE → device, from the echoed timestamps.
    pub fn rtt(&self) -> RttSummary {
        RttSummary::of(&self.rtt)
    }
}

impl<const N: usize, D: HapticDevice<N>> Node for DeviceNode<N, D> {
    type Tick = DeviceTick<N>;

    /// A datagram from its VE's peer (anything from another is not its VE's, and dropped).
    fn handle_datagram(
        &mut self,
        now: Duration,
        from: PeerId,
        frame: &[u8],
    ) -> Result<(), NodeError> {
        if from != self.peer {
            return Ok(());
        }
        DeviceNode::handle_datagram(self, now, frame)
    }

    fn handshake(&mut self, now: Duration) -> bool {
        DeviceNode::handshake(self, now)
    }

    fn tick(&mut self, now: Duration) -> Result<(), NodeError> {
        DeviceNode::tick(self, now).map(drop)
    }

    fn last_tick(&self) -> &DeviceTick<N> {
        &self.last_tick
    }

    /// Everything goes to its one seat, the VE.
    fn poll_transmit(&mut self) -> Option<(Destination, Packet)> {
        DeviceNode::poll_transmit(self).map(|p| (Destination::Seat(0), p))
    }

    fn peer_for(&self, to: Destination) -> Option<PeerId> {
        match to {
            Destination::Seat(0) => Some(self.peer),
            Destination::Seat(_) => None,
            Destination::Peer(peer) => Some(peer),
        }
    }

    fn count_sent(&mut self, _to: Destination) {
        DeviceNode::count_sent(self);
    }

    fn bind_peer(&mut self, peer: PeerId, seat: usize) {
        if seat == 0 {
            self.peer = peer;
        }
    }

    fn close(&mut self, now: Duration) -> Result<(), NodeError> {
        DeviceNode::close(self, now)
    }

    fn seats(&self) -> usize {
        1
    }

    fn endpoint_stats(&self, _seat: usize) -> EndpointStats {
        DeviceNode::endpoint_stats(self)
    }

    fn rtt(&self) -> Option<RttSummary> {
        Some(DeviceNode::rtt(self))
    }

    fn answered(&self) -> bool {
        DeviceNode::answered(self)
    }

    #[cfg(feature = "record")]
    fn record_tick(&self, recorder: &crate::recording::NodeRecorder, delay: &dyn Fn(usize) -> f64) {
        recorder.device_tick(&self.last_tick, self.config.dt(), delay(0));
    }
}
