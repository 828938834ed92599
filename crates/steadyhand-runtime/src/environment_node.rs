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
//! VE half that can ([`EnvironmentHalf::offset_reference`](steadyhand_core::EnvironmentHalf::offset_reference), MMSP) shifts its reference onto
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
    CompensatorKind, CompensatorParams, ParamError, Scenario, Vector, VirtualEnvironment, World,
};
use steadyhand_transport::{EndpointStats, Packet};

use crate::NodeError;
use crate::port::DevicePort;
use crate::session::new_session_id;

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
    /// DeviceState samples with ‖ẋ‖ above this (m/s) are implausible and dropped (so are
    /// samples whose hand estimate lies outside the plausible stiffness and damping of
    /// `steadyhand_core::limits`).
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

    /// Checks the rate and the plausibility limits.
    pub fn validate(&self) -> Result<(), ParamError> {
        for (field, value) in [
            ("rate_hz", self.rate_hz),
            ("max_plausible_position", self.max_plausible_position),
            ("max_plausible_velocity", self.max_plausible_velocity),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ParamError::NotPositive { field: field.into(), value });
            }
        }
        Ok(())
    }

    /// A factory of the VE halves of `compensator` with `params` at dt.
    pub fn half_factory<const N: usize>(&self) -> EnvironmentHalfFactory<N> {
        let (kind, params, dt) = (self.compensator, self.params, self.dt());
        Box::new(move || kind.environment_half::<N>(&params, dt))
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
    /// EnvironmentForces sent again without a tick ([`EnvironmentNode::repeat_reply`]).
    pub replies_repeated: u64,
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
            replies_repeated: 0,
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

/// The VE-side runtime node over any one-port [`World`]; see the module docs.
pub struct EnvironmentNode<const N: usize, W: World<N> = VirtualEnvironment<N>> {
    config: EnvironmentNodeConfig,
    make_half: EnvironmentHalfFactory<N>,
    world: W,
    port: DevicePort<N>,
}

impl<const N: usize, W: World<N>> EnvironmentNode<N, W> {
    /// A VE node stepping `world` with the VE half of `config.compensator`.
    pub fn new(world: W, config: EnvironmentNodeConfig) -> Result<Self, NodeError> {
        Self::with_half_factory(world, config, config.half_factory())
    }

    /// A VE node running halves built by `make_half` (any
    /// [`EnvironmentHalf`](steadyhand_core::EnvironmentHalf)).
    pub fn with_half_factory(
        world: W,
        config: EnvironmentNodeConfig,
        make_half: EnvironmentHalfFactory<N>,
    ) -> Result<Self, NodeError> {
        if world.ports() != 1 {
            return Err(NodeError::Config(format!(
                "an EnvironmentNode serves one device, but the world has {} ports \
                 (a SharedEnvironmentNode serves several)",
                world.ports()
            )));
        }
        config.validate()?;
        Ok(Self { port: DevicePort::new(PORT, 1, &config, &make_half)?, make_half, world, config })
    }

    /// One datagram that arrived at node time `now`.
    pub fn handle_datagram(&mut self, now: Duration, frame: &[u8]) -> Result<(), NodeError> {
        let Self { config, make_half, world, port } = self;
        port.handle_datagram(now, frame, config, make_half, world).map(drop)
    }

    /// One already decoded packet that arrived at `now` (same checks as a datagram).
    pub fn handle_packet(&mut self, now: Duration, packet: Packet) -> Result<(), NodeError> {
        let Self { config, make_half, world, port } = self;
        port.handle_packet(now, packet, config, make_half, world).map(drop)
    }

    /// Runs only the handshake timer; returns whether the device is known.
    pub fn handshake(&mut self, now: Duration) -> bool {
        self.port.poll(now);
        self.peer_known()
    }

    /// One tick at node time `now`.
    pub fn tick(&mut self, now: Duration) -> Result<EnvironmentTick<N>, NodeError> {
        let Self { config, make_half, world, port } = self;
        let Some(reference) = port.begin(now, config, make_half, world)? else {
            return Ok(port.idle(now, world));
        };
        let mut forces = [Vector::zeros()];
        world.step(std::slice::from_ref(&reference), &mut forces);
        let finite = world.is_finite();
        let tick = port.finish(now, reference, forces[0], finite, make_half, world);
        if !finite {
            world.recover();
        }
        tick
    }

    /// Queues the last tick's EnvironmentForce again (the same F_e in a new packet) without
    /// stepping the world: how a device-clocked loop answers a DeviceState that a tick of its
    /// own clock already stood in for (`Host::run_clocked`), so that a device that waits for
    /// each answer gets one. Whether there was one to repeat (not before the session's first
    /// active tick, nor once closed).
    pub fn repeat_reply(&mut self, now: Duration) -> bool {
        self.port.repeat_reply(now)
    }

    /// The next packet to send, if any.
    pub fn poll_transmit(&mut self) -> Option<Packet> {
        self.port.poll_transmit()
    }

    /// Time since the last DeviceState, if one ever arrived.
    pub fn silence(&self, now: Duration) -> Option<Duration> {
        self.port.silence(now)
    }

    /// Whether the device said Bye after having joined.
    pub fn peer_left(&self) -> bool {
        self.port.peer_left()
    }

    /// Whether the device is known (its Hello arrived and it has not said Bye).
    pub fn peer_known(&self) -> bool {
        self.port.peer().is_some()
    }

    /// Ends the session: queues the Byes.
    pub fn close(&mut self, now: Duration) {
        self.port.close(now);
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
        self.port.stats()
    }

    /// Receiving counters.
    pub fn endpoint_stats(&self) -> EndpointStats {
        self.port.endpoint_stats()
    }

    /// Counts a packet handed to the link.
    pub fn count_sent(&mut self) {
        self.port.count_sent();
    }
}
