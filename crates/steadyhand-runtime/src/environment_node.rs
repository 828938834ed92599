//! The VE-side node: the compensator's VE half and a physics [`World`], as a state machine
//! with no I/O (datagrams in, packets out, explicit `now`).
//!
//! Per tick, the caller (the [`Host`](crate::host::Host), or an app with its own link):
//! 1. hands every datagram that arrived to [`EnvironmentNode::handle_datagram`]: the newest
//!    DeviceState is held as the latest x_h(t − τ1); a new device session resets the VE half
//!    and the world (their state belongs to the old session);
//! 2. calls [`EnvironmentNode::tick`]: the VE half turns the latest sample into the reference
//!    (MMSP: eq. 5, x_mr = x_h(t − τ1) − x_s), the world steps and returns F_e, the VE half
//!    takes F_e and the node queues it for the device, echoing the device's timestamp;
//! 3. sends what [`EnvironmentNode::poll_transmit`] returns until it returns `None`.
//!
//! Until the first DeviceState of a session arrives the world idles and the node sends
//! nothing but Hellos.
//!
//! # Starting a session
//!
//! At the first sample of a session the probe is placed at the reference (moved out of any
//! wall it would be inside, its velocity into the wall removed). When it had to be moved, a
//! VE half that can ([`EnvironmentHalf::offset_reference`], MMSP) shifts its reference onto
//! the probe, position and velocity, so the coupling starts relaxed and at rest and F_e rises
//! from zero as the operator pushes: a VE restarted while the user presses on a wall brings
//! the force back smoothly instead of starting with the coupling stretched across the
//! penetration.
//!
//! # Smooth playout of device samples
//!
//! Two free-running 1 kHz loops on two machines do not tick in lockstep: from one VE tick to
//! the next, zero, one or two new device samples arrive. Under MMSP that matters more than
//! usual, because x_h is the device's *free* motion and keeps moving while the VE's x_mr rests
//! on a wall: holding a sample for a tick, then jumping two, shakes x_mr by ±ẋ_h·dt and the
//! stiff coupling turns that into a buzz of F_e.
//!
//! So the node keeps a playout index p, in device ticks, that advances by one per VE tick and
//! is pulled toward the newest sample's sequence number s when one arrives
//! (`p ← p + 1 + g·(s − p − 1)`, g = [`PLAYOUT_GAIN`]), and it feeds the VE half the newest
//! sample moved along its own velocity to p: `x_h + ẋ_h·(p − s)·dt`, with `p − s` limited to
//! [−[`MAX_DRAW_BACK_TICKS`], [`MAX_HOLD_TICKS`]]. With one sample per tick, as in the
//! simulator, p = s and the sample is used unchanged; a late sample is extrapolated, an early
//! one drawn back, and a silent link is held after [`MAX_HOLD_TICKS`].
//!
//! ```
//! use std::time::Duration;
//! use steadyhand_core::{Scenario, VirtualEnvironment};
//! use steadyhand_runtime::{EnvironmentNode, EnvironmentNodeConfig};
//!
//! let scenario = Scenario::preset("fig4").unwrap();
//! let world = VirtualEnvironment::<1>::new(&scenario.environment, scenario.dt).unwrap();
//! let mut ve = EnvironmentNode::new(world, EnvironmentNodeConfig::from_scenario(&scenario)).unwrap();
//! let tick = ve.tick(Duration::ZERO).unwrap();
//! assert!(!tick.active, "no device yet");
//! assert!(matches!(ve.poll_transmit().map(|p| p.body), Some(steadyhand_transport::Body::Hello { .. })));
//! ```

use std::time::Duration;

use serde::Serialize;
use steadyhand_core::compensator::BoxedEnvironmentHalf;
use steadyhand_core::{
    BackwardSample, CompensatorKind, CompensatorParams, EnvironmentHalf, ForwardSample, Latest,
    ParamError, Scenario, Vector, VirtualEnvironment, World,
};
use steadyhand_transport::{Body, EndpointStats, EnvironmentForce, Packet};

use crate::NodeError;
use crate::connection::{Connection, Received};
use crate::session::{PeerEvent, new_session_id};

/// The longest a received sample is extrapolated (ticks); after that it is held.
pub const MAX_HOLD_TICKS: f64 = 20.0;
/// The farthest a sample that arrived early is drawn back along its velocity (ticks): a
/// catch-up burst after a stall finds many samples at once.
pub const MAX_DRAW_BACK_TICKS: f64 = 50.0;
/// How strongly the playout index follows the arriving sequence numbers (per arrival).
pub const PLAYOUT_GAIN: f64 = 0.1;

/// The world port this node's device drives (a node serves one device: one-port worlds).
const PORT: usize = 0;

/// How the VE node is set up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvironmentNodeConfig {
    /// Which compensator's VE half to run (ignored by
    /// [`EnvironmentNode::with_half_factory`]).
    pub compensator: CompensatorKind,
    /// M̂, B̂, α.
    pub params: CompensatorParams,
    /// Loop rate (Hz): the VE half's model steps at dt = 1 / rate, and Hello announces it.
    pub rate_hz: f64,
    /// This node's session id.
    pub session_id: u64,
    /// DeviceState samples with ‖x‖ above this (m) are implausible and dropped.
    pub max_plausible_position: f64,
    /// DeviceState samples with ‖ẋ‖ above this (m/s) are implausible and dropped.
    pub max_plausible_velocity: f64,
    /// Smooth the playout of device samples (see the module docs); off: newest sample as is.
    pub smooth_playout: bool,
}

impl EnvironmentNodeConfig {
    /// MMSP with the scenario's model at its rate 1/dt, a fresh session id, plausibility
    /// limits of 1 km and 1 km/s, smooth playout on; change any field afterwards.
    pub fn from_scenario(scenario: &Scenario) -> Self {
        Self {
            compensator: CompensatorKind::Mmsp,
            params: scenario.compensator_params(),
            rate_hz: 1.0 / scenario.dt,
            session_id: new_session_id(),
            max_plausible_position: 1e3,
            max_plausible_velocity: 1e3,
            smooth_playout: true,
        }
    }

    /// The step dt = 1 / rate (s).
    pub fn dt(&self) -> f64 {
        1.0 / self.rate_hz
    }
}

/// Everything one VE tick did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvironmentTick<const N: usize> {
    /// Node time.
    pub now: Duration,
    /// Whether a device session is active (a DeviceState has arrived).
    pub active: bool,
    /// x_mr.
    pub x_mr: Vector<N>,
    /// ẋ_mr.
    pub v_mr: Vector<N>,
    /// x_e.
    pub x_e: Vector<N>,
    /// ẋ_e.
    pub v_e: Vector<N>,
    /// F_e.
    pub f_e: Vector<N>,
}

/// Counters of the VE node.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EnvironmentNodeStats {
    /// Ticks run.
    pub steps: u64,
    /// Ticks with an active device session.
    pub active_steps: u64,
    /// DeviceState packets accepted.
    pub states_received: u64,
    /// Device sessions joined.
    pub peer_joins: u64,
    /// Device sessions ended with Bye.
    pub peer_byes: u64,
    /// DeviceState samples dropped as implausibly large.
    pub states_rejected: u64,
    /// Times the world and the half were reset because their state became non-finite.
    pub resets: u64,
    /// Largest ‖F_e‖ sent (N).
    pub peak_f_e: f64,
    /// Largest ‖x_e‖ (m).
    pub peak_x_e: f64,
    /// Whether every F_e computed was finite.
    pub all_finite: bool,
}

impl Default for EnvironmentNodeStats {
    fn default() -> Self {
        Self {
            steps: 0,
            active_steps: 0,
            states_received: 0,
            peer_joins: 0,
            peer_byes: 0,
            states_rejected: 0,
            resets: 0,
            peak_f_e: 0.0,
            peak_x_e: 0.0,
            all_finite: true,
        }
    }
}

/// Builds a fresh VE half (at start and at every new session).
pub type EnvironmentHalfFactory<const N: usize> =
    Box<dyn Fn() -> Result<BoxedEnvironmentHalf<N>, ParamError> + Send>;

/// The held device sample of the current session and where its playout stands.
#[derive(Debug, Clone, Copy)]
struct HeldSample<const N: usize> {
    sample: ForwardSample<N>,
    /// Sequence number of `sample`.
    sequence: u64,
    /// Whether it arrived since the last tick.
    fresh: bool,
    /// Playout index p in device ticks (module docs); `None` before the first tick with it.
    playout: Option<f64>,
}

/// The VE-side runtime node over any [`World`]; see the module docs.
pub struct EnvironmentNode<const N: usize, W: World<N> = VirtualEnvironment<N>> {
    config: EnvironmentNodeConfig,
    make_half: EnvironmentHalfFactory<N>,
    half: BoxedEnvironmentHalf<N>,
    world: W,
    connection: Connection,
    latest: Option<HeldSample<N>>,
    /// The first sample of the session waits here for the tick that places the probe.
    starting: bool,
    last_heard: Option<Duration>,
    stats: EnvironmentNodeStats,
}

impl<const N: usize, W: World<N>> EnvironmentNode<N, W> {
    /// A VE node stepping `world` with the VE half of `config.compensator`.
    pub fn new(world: W, config: EnvironmentNodeConfig) -> Result<Self, NodeError> {
        let (kind, params, dt) = (config.compensator, config.params, config.dt());
        Self::with_half_factory(
            world,
            config,
            Box::new(move || kind.environment_half::<N>(&params, dt)),
        )
    }

    /// A VE node running halves built by `make_half` (any [`EnvironmentHalf`]).
    pub fn with_half_factory(
        world: W,
        config: EnvironmentNodeConfig,
        make_half: EnvironmentHalfFactory<N>,
    ) -> Result<Self, NodeError> {
        if world.ports() != 1 {
            return Err(NodeError::Config(format!(
                "an EnvironmentNode serves one device, but the world has {} ports",
                world.ports()
            )));
        }
        for (field, value) in [
            ("rate_hz", config.rate_hz),
            ("max_plausible_position", config.max_plausible_position),
            ("max_plausible_velocity", config.max_plausible_velocity),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ParamError::NotPositive { field: field.into(), value }.into());
            }
        }
        Ok(Self {
            half: make_half()?,
            make_half,
            world,
            connection: Connection::new(config.session_id, N, config.rate_hz)?,
            latest: None,
            starting: false,
            last_heard: None,
            stats: EnvironmentNodeStats::default(),
            config,
        })
    }

    fn reset(&mut self) -> Result<(), NodeError> {
        self.half = (self.make_half)()?;
        self.world.reset_port(PORT);
        self.latest = None;
        self.starting = false;
        Ok(())
    }

    /// One datagram that arrived at node time `now`.
    pub fn handle_datagram(&mut self, now: Duration, frame: &[u8]) -> Result<(), NodeError> {
        let received = self.connection.handle_datagram(now, frame);
        self.handle_received(now, received)
    }

    /// One already decoded packet that arrived at `now` (same checks as a datagram).
    pub fn handle_packet(&mut self, now: Duration, packet: Packet) -> Result<(), NodeError> {
        let received = self.connection.handle_packet(now, packet);
        self.handle_received(now, received)
    }

    fn handle_received(&mut self, now: Duration, received: Received) -> Result<(), NodeError> {
        match received {
            Received::State(p) => {
                let Body::DeviceState(s) = p.body else { return Ok(()) };
                if self.peer_left() {
                    // Late states of a session that said Bye: nothing to start.
                    return Ok(());
                }
                let sample = ForwardSample::<N>::from(&s);
                self.last_heard = Some(now);
                // `!(… <= …)`: a NaN (possible through `handle_packet`) is implausible too.
                if !(sample.x.norm() <= self.config.max_plausible_position
                    && sample.v.norm() <= self.config.max_plausible_velocity
                    && sample.energy.is_finite())
                {
                    self.stats.states_rejected += 1;
                    return Ok(());
                }
                self.stats.states_received += 1;
                if self.latest.is_none() {
                    self.starting = true;
                }
                let playout = self.latest.and_then(|l| l.playout);
                self.latest =
                    Some(HeldSample { sample, sequence: p.sequence, fresh: true, playout });
            }
            Received::Peer(PeerEvent::Joined(_)) => {
                self.reset()?;
                self.stats.peer_joins += 1;
            }
            Received::Peer(PeerEvent::Left(_)) => {
                // A state that came just before the Bye belongs to the session that ended.
                self.reset()?;
                self.stats.peer_byes += 1;
            }
            Received::Nothing => {}
        }
        Ok(())
    }

    /// The sample to feed the VE half this tick (module docs: smooth playout).
    fn playout(&mut self) -> Option<ForwardSample<N>> {
        let dt = self.config.dt();
        let smooth = self.config.smooth_playout;
        let latest = self.latest.as_mut()?;
        if !smooth {
            return Some(latest.sample);
        }
        let s = latest.sequence as f64;
        let p = match latest.playout {
            None => s,
            Some(p) if latest.fresh => p + 1.0 + PLAYOUT_GAIN * (s - p - 1.0),
            Some(p) => p + 1.0,
        };
        latest.playout = Some(p);
        latest.fresh = false;
        let lead = (p - s).clamp(-MAX_DRAW_BACK_TICKS, MAX_HOLD_TICKS);
        let sample = latest.sample;
        Some(ForwardSample { x: sample.x + sample.v * (lead * dt), ..sample })
    }

    /// Runs only the handshake timer; returns whether the device is known.
    pub fn handshake(&mut self, now: Duration) -> bool {
        self.connection.poll(now);
        self.peer_known()
    }

    /// One tick at node time `now`.
    pub fn tick(&mut self, now: Duration) -> Result<EnvironmentTick<N>, NodeError> {
        if self.connection.is_closed() {
            return Err(NodeError::Closed);
        }
        self.connection.poll(now);
        self.stats.steps += 1;
        if self.starting {
            self.starting = false;
            self.start_session()?;
        }
        let Some(sample) = self.playout() else {
            let (x_e, v_e) = self.world.probe(PORT);
            let zero = Vector::zeros();
            return Ok(EnvironmentTick {
                now,
                active: false,
                x_mr: zero,
                v_mr: zero,
                x_e,
                v_e,
                f_e: zero,
            });
        };
        let (x_mr, v_mr) = self.half.reference(&Latest::of(sample));
        let mut forces = [Vector::zeros()];
        self.world.step(&[(x_mr, v_mr)], &mut forces);
        let mut f_e = forces[0];
        if !(f_e.iter().all(|f| f.is_finite()) && self.world.is_finite()) {
            // Only reachable with absurd (yet finite and plausible) inputs; never send a
            // non-finite force, and start over from a clean state.
            self.stats.all_finite = false;
            self.stats.resets += 1;
            self.reset()?;
            f_e = Vector::zeros();
        }
        let mut reply = self.half.feedback(&f_e);
        if !(reply.f.iter().all(|c| c.is_finite()) && reply.energy.is_finite()) {
            // A half whose state overflowed (a passivity observer's energy, say): never send
            // it, start over.
            self.stats.all_finite = false;
            self.stats.resets += 1;
            self.reset()?;
            f_e = Vector::zeros();
            reply = BackwardSample { f: f_e, energy: 0.0 };
        }
        self.connection.send(now, Body::EnvironmentForce(EnvironmentForce::from(&reply)));
        let (x_e, v_e) = self.world.probe(PORT);
        self.stats.active_steps += 1;
        self.stats.peak_f_e = self.stats.peak_f_e.max(f_e.norm());
        self.stats.peak_x_e = self.stats.peak_x_e.max(x_e.norm());
        Ok(EnvironmentTick { now, active: true, x_mr, v_mr, x_e, v_e, f_e })
    }

    /// First sample of a session: the probe starts where the device is, so the coupling does
    /// not begin stretched from the origin (module docs: starting a session).
    fn start_session(&mut self) -> Result<(), NodeError> {
        let Some(latest) = self.latest else { return Ok(()) };
        let (x_mr, v_mr) = self.half.reference(&Latest::of(latest.sample));
        // `reference` may have advanced the half's state: start the session with a fresh one.
        self.half = (self.make_half)()?;
        self.world.place_probe(PORT, &x_mr, &v_mr);
        let (x_e, v_e) = self.world.probe(PORT);
        let (dx, dv) = (x_mr - x_e, v_mr - v_e);
        if dx.iter().chain(dv.iter()).any(|c| *c != 0.0) {
            self.half.offset_reference(&dx, &dv);
        }
        Ok(())
    }

    /// The next packet to send, if any.
    pub fn poll_transmit(&mut self) -> Option<Packet> {
        self.connection.poll_transmit()
    }

    /// Time since the last DeviceState, if one ever arrived.
    pub fn silence(&self, now: Duration) -> Option<Duration> {
        self.last_heard.map(|t| now.saturating_sub(t))
    }

    /// Whether the device said Bye after having joined.
    pub fn peer_left(&self) -> bool {
        self.stats.peer_byes > 0 && self.connection.peer().is_none()
    }

    /// Whether the device is known (its Hello arrived and it has not said Bye).
    pub fn peer_known(&self) -> bool {
        self.connection.peer().is_some()
    }

    /// Ends the session: queues the Byes.
    pub fn close(&mut self, now: Duration) {
        self.connection.close(now);
    }

    /// The world.
    pub fn world(&self) -> &W {
        &self.world
    }

    /// The world, to change it between ticks (move an object, add one).
    pub fn world_mut(&mut self) -> &mut W {
        &mut self.world
    }

    /// The configuration.
    pub fn config(&self) -> &EnvironmentNodeConfig {
        &self.config
    }

    /// Node counters.
    pub fn stats(&self) -> EnvironmentNodeStats {
        self.stats
    }

    /// Receiving counters.
    pub fn endpoint_stats(&self) -> EndpointStats {
        self.connection.stats()
    }

    /// Counts a packet handed to the link.
    pub fn count_sent(&mut self) {
        self.connection.count_sent();
    }
}
