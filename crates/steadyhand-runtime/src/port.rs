//! One device's side of a VE: the session, the held sample and its playout, and the
//! compensator's VE half, for world port `index`. The [`EnvironmentNode`] is K such ports
//! (one per user) around one world; one user's VE is K = 1.
//!
//! A port's tick is split in two around the world's step, so that K ports can share one:
//! [`DevicePort::begin`] turns the newest device sample x_h(t − τ1) into the reference
//! (MMSP: eq. 5, x_mr = x_h(t − τ1) − x_s), the world steps with every port's reference, and
//! [`DevicePort::finish`] hands the port's F_e to the half and queues it for the device.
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
//! So the port keeps a playout index p, in device ticks, that advances by one per VE tick and
//! is pulled toward the newest sample's sequence number s when one arrives
//! (`p ← p + 1 + g·(s − p − 1)`, g = [`PLAYOUT_GAIN`]), and it feeds the VE half the newest
//! sample moved along its own velocity to p: `x_h + ẋ_h·(p − s)·dt`, with `p − s` limited to
//! [−[`MAX_DRAW_BACK_TICKS`], [`MAX_HOLD_TICKS`]]. With one sample per tick, as in the
//! simulator, p = s and the sample is used unchanged; a late sample is extrapolated, an early
//! one drawn back, and a silent link is held after [`MAX_HOLD_TICKS`].
//!
//! [`EnvironmentNode`]: crate::EnvironmentNode

use std::time::Duration;

use serde::Serialize;
use steadyhand_core::compensator::BoxedEnvironmentHalf;
use steadyhand_core::limits;
use steadyhand_core::{
    BackwardSample, EnvironmentHalf, ForwardSample, Latest, ParamError, Vector, World,
};
use steadyhand_transport::{ANY_USER, Body, EndpointStats, EnvironmentForce, Packet};

use crate::NodeError;
use crate::connection::{Connection, Received};
use crate::session::PeerEvent;

/// The longest a received sample is extrapolated (ticks); after that it is held.
pub const MAX_HOLD_TICKS: f64 = 20.0;
/// The farthest a sample that arrived early is drawn back along its velocity (ticks): a
/// catch-up burst after a stall finds many samples at once.
pub const MAX_DRAW_BACK_TICKS: f64 = 50.0;
/// How strongly the playout index follows the arriving sequence numbers (per arrival).
pub const PLAYOUT_GAIN: f64 = 0.1;

/// Builds a fresh VE half (at start and at every new session).
pub type EnvironmentHalfFactory<const N: usize> =
    Box<dyn Fn() -> Result<BoxedEnvironmentHalf<N>, ParamError> + Send>;

/// What a port checks of the samples it takes, and how it plays them out (the node's
/// configuration, the same for every port).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PortRules {
    /// The step (s).
    pub(crate) dt: f64,
    /// Samples with ‖x‖ above this (m) are implausible and dropped.
    pub(crate) max_plausible_position: f64,
    /// Samples with ‖ẋ‖ above this (m/s) are implausible and dropped.
    pub(crate) max_plausible_velocity: f64,
    /// Smooth playout (module docs); off: the newest sample as is.
    pub(crate) smooth_playout: bool,
}

/// Everything one user's VE tick did.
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

impl<const N: usize> EnvironmentTick<N> {
    /// The tick of a port that has not ticked yet.
    pub(crate) fn idle() -> Self {
        let zero = Vector::zeros();
        EnvironmentTick {
            now: Duration::ZERO,
            active: false,
            x_mr: zero,
            v_mr: zero,
            x_e: zero,
            v_e: zero,
            f_e: zero,
        }
    }
}

/// One user's counters of a VE node.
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
    /// EnvironmentForces sent again without a tick ([`crate::EnvironmentNode::repeat_reply`]).
    pub replies_repeated: u64,
    /// Times the world and the half were reset because their state became non-finite.
    pub resets: u64,
    /// Times the user's probe was parked: they left (Bye), their seat was given up, or
    /// (with [`crate::EnvironmentNodeConfig::park_silent`]) they fell silent.
    pub parked: u64,
    /// Of those, for silence.
    pub parked_silent: u64,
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
            parked: 0,
            parked_silent: 0,
            peak_f_e: 0.0,
            peak_x_e: 0.0,
            all_finite: true,
        }
    }
}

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

/// What a received datagram did to the port's session.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum PortEvent {
    /// Nothing changed but perhaps the held sample.
    None,
    /// A device session started (its probe was reset).
    Joined,
    /// The device said Bye (its probe was reset).
    Left,
    /// Not a valid frame (dropped and counted).
    Undecodable,
}

/// One device's session and VE half at world port `index`.
pub(crate) struct DevicePort<const N: usize> {
    index: usize,
    half: BoxedEnvironmentHalf<N>,
    connection: Connection,
    latest: Option<HeldSample<N>>,
    /// The first sample of the session waits here for the tick that places the probe.
    starting: bool,
    last_heard: Option<Duration>,
    /// The reply of this session's last active tick (F_e and the half's energy), for
    /// [`DevicePort::repeat_reply`].
    last_reply: Option<EnvironmentForce>,
    /// The probe is parked and counted so: a seat given up after its device said Bye or
    /// fell silent is not counted again. A sample of a session (a new one, or one back from
    /// silence) brings the probe back.
    parked: bool,
    stats: EnvironmentNodeStats,
}

impl<const N: usize> DevicePort<N> {
    /// Port `index` of `users` announcing `session_id` at `rate_hz`, with a half from
    /// `make_half`.
    pub(crate) fn new(
        index: usize,
        users: usize,
        session_id: u64,
        rate_hz: f64,
        make_half: &EnvironmentHalfFactory<N>,
    ) -> Result<Self, NodeError> {
        let seat = |n: usize| {
            u16::try_from(n).ok().filter(|&u| u != ANY_USER).ok_or_else(|| {
                NodeError::Config(format!("at most {} users (got {n})", ANY_USER - 1))
            })
        };
        let mut connection = Connection::new(session_id, N, rate_hz)?;
        connection.set_seat(seat(index)?, seat(users)?);
        Ok(Self {
            index,
            half: make_half()?,
            connection,
            latest: None,
            starting: false,
            last_heard: None,
            last_reply: None,
            parked: false,
            stats: EnvironmentNodeStats::default(),
        })
    }

    /// A fresh half, the probe back to its start, no sample: what belonged to a session is
    /// gone.
    pub(crate) fn reset<W: World<N>>(
        &mut self,
        make_half: &EnvironmentHalfFactory<N>,
        world: &mut W,
    ) -> Result<(), NodeError> {
        self.half = make_half()?;
        world.reset_port(self.index);
        self.latest = None;
        self.starting = false;
        self.last_reply = None;
        Ok(())
    }

    /// One datagram that arrived at `now`.
    pub(crate) fn handle_datagram<W: World<N>>(
        &mut self,
        now: Duration,
        frame: &[u8],
        rules: &PortRules,
        make_half: &EnvironmentHalfFactory<N>,
        world: &mut W,
    ) -> Result<PortEvent, NodeError> {
        let received = self.connection.handle_datagram(now, frame);
        self.handle_received(now, received, rules, make_half, world)
    }

    /// One decoded packet that arrived at `now`.
    pub(crate) fn handle_packet<W: World<N>>(
        &mut self,
        now: Duration,
        packet: Packet,
        rules: &PortRules,
        make_half: &EnvironmentHalfFactory<N>,
        world: &mut W,
    ) -> Result<PortEvent, NodeError> {
        let received = self.connection.handle_packet(now, packet);
        self.handle_received(now, received, rules, make_half, world)
    }

    fn handle_received<W: World<N>>(
        &mut self,
        now: Duration,
        received: Received,
        rules: &PortRules,
        make_half: &EnvironmentHalfFactory<N>,
        world: &mut W,
    ) -> Result<PortEvent, NodeError> {
        match received {
            Received::State(p) => {
                let Body::DeviceState(s) = p.body else { return Ok(PortEvent::None) };
                if self.peer_left() {
                    // Late states of a session that said Bye: nothing to start.
                    return Ok(PortEvent::None);
                }
                let sample = ForwardSample::<N>::from(&s);
                self.last_heard = Some(now);
                // `!(… <= …)`: a NaN (possible through `handle_packet`) is implausible too. A
                // hand estimate must lie in the plausible ranges of a hand
                // (`steadyhand_core::limits`, the table scenarios are checked against).
                let hand_plausible = sample.hand.is_none_or(|h| {
                    limits::STIFFNESS.contains(h.stiffness) && limits::DAMPING.contains(h.damping)
                });
                if !(sample.x.norm() <= rules.max_plausible_position
                    && sample.v.norm() <= rules.max_plausible_velocity
                    && sample.energy.is_finite()
                    && hand_plausible)
                {
                    self.stats.states_rejected += 1;
                    return Ok(PortEvent::None);
                }
                self.stats.states_received += 1;
                if self.latest.is_none() {
                    // The probe comes (back) into the world at the next tick.
                    self.starting = true;
                    self.parked = false;
                }
                let playout = self.latest.and_then(|l| l.playout);
                self.latest =
                    Some(HeldSample { sample, sequence: p.sequence, fresh: true, playout });
                Ok(PortEvent::None)
            }
            Received::Peer(PeerEvent::Joined(_)) => {
                self.reset(make_half, world)?;
                self.stats.peer_joins += 1;
                Ok(PortEvent::Joined)
            }
            Received::Peer(PeerEvent::Left(_)) => {
                // A state that came just before the Bye belongs to the session that ended.
                self.reset(make_half, world)?;
                self.stats.peer_byes += 1;
                Ok(PortEvent::Left)
            }
            // (A VE is never refused: only its devices are.)
            Received::Peer(PeerEvent::Refused { .. }) | Received::Nothing => Ok(PortEvent::None),
            Received::Undecodable => Ok(PortEvent::Undecodable),
        }
    }

    /// The sample to feed the VE half this tick (smooth playout, module docs).
    fn playout(&mut self, rules: &PortRules) -> Option<ForwardSample<N>> {
        let dt = rules.dt;
        let latest = self.latest.as_mut()?;
        if !rules.smooth_playout {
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

    /// Runs the handshake timer.
    pub(crate) fn poll(&mut self, now: Duration) {
        self.connection.poll(now);
    }

    /// First half of a tick: the handshake timer, the session start (probe placed where the
    /// device is) and the reference (x_mr, ẋ_mr) for the world, or `None` while no device
    /// sample has arrived.
    pub(crate) fn begin<W: World<N>>(
        &mut self,
        now: Duration,
        rules: &PortRules,
        make_half: &EnvironmentHalfFactory<N>,
        world: &mut W,
    ) -> Result<Option<(Vector<N>, Vector<N>)>, NodeError> {
        if self.connection.is_closed() {
            return Err(NodeError::Closed);
        }
        self.connection.poll(now);
        self.stats.steps += 1;
        if self.starting {
            self.starting = false;
            self.start_session(make_half, world)?;
        }
        let Some(sample) = self.playout(rules) else { return Ok(None) };
        Ok(Some(self.half.reference(&Latest::of(sample))))
    }

    /// Second half of an active tick: the world's F_e for this port (`world_finite`: whether
    /// the world's state is finite) to the half, and the half's reply queued for the device.
    /// A non-finite F_e, world or reply is never sent: the port starts over and sends zero.
    pub(crate) fn finish<W: World<N>>(
        &mut self,
        now: Duration,
        reference: (Vector<N>, Vector<N>),
        mut f_e: Vector<N>,
        world_finite: bool,
        make_half: &EnvironmentHalfFactory<N>,
        world: &mut W,
    ) -> Result<EnvironmentTick<N>, NodeError> {
        if !(f_e.iter().all(|f| f.is_finite()) && world_finite) {
            // Only reachable with absurd (yet finite and plausible) inputs; never send a
            // non-finite force, and start over from a clean state.
            self.stats.all_finite = false;
            self.stats.resets += 1;
            self.reset(make_half, world)?;
            f_e = Vector::zeros();
        }
        let mut reply = self.half.feedback(&f_e);
        if !(reply.f.iter().all(|c| c.is_finite()) && reply.energy.is_finite()) {
            // A half whose state overflowed (a passivity observer's energy, say): never send
            // it, start over.
            self.stats.all_finite = false;
            self.stats.resets += 1;
            self.reset(make_half, world)?;
            f_e = Vector::zeros();
            reply = BackwardSample { f: f_e, energy: 0.0 };
        }
        let reply = EnvironmentForce::from(&reply);
        self.last_reply = Some(reply);
        self.connection.send(now, Body::EnvironmentForce(reply));
        let (x_e, v_e) = world.probe(self.index);
        self.stats.active_steps += 1;
        self.stats.peak_f_e = self.stats.peak_f_e.max(f_e.norm());
        self.stats.peak_x_e = self.stats.peak_x_e.max(x_e.norm());
        let (x_mr, v_mr) = reference;
        Ok(EnvironmentTick { now, active: true, x_mr, v_mr, x_e, v_e, f_e })
    }

    /// Queues the last active tick's reply again, without a tick: the answer to a state the
    /// world was already stepped for (a device-clocked loop's own tick stood in for it, see
    /// `Host::run_clocked`). A new packet (its own sequence number, echoing the newest state),
    /// the same F_e: the world has not moved since. Whether there was a reply to repeat (none
    /// before the session's first active tick, after a reset or once closed).
    pub(crate) fn repeat_reply(&mut self, now: Duration) -> bool {
        let Some(reply) = self.last_reply.filter(|_| !self.connection.is_closed()) else {
            return false;
        };
        self.connection.send(now, Body::EnvironmentForce(reply));
        self.stats.replies_repeated += 1;
        true
    }

    /// The tick of a port without a device sample: the probe as it is, no force.
    pub(crate) fn idle<W: World<N>>(&self, now: Duration, world: &W) -> EnvironmentTick<N> {
        let (x_e, v_e) = world.probe(self.index);
        let zero = Vector::zeros();
        EnvironmentTick { now, active: false, x_mr: zero, v_mr: zero, x_e, v_e, f_e: zero }
    }

    /// First sample of a session: the probe starts where the device is, so the coupling does
    /// not begin stretched from the origin (module docs: starting a session).
    fn start_session<W: World<N>>(
        &mut self,
        make_half: &EnvironmentHalfFactory<N>,
        world: &mut W,
    ) -> Result<(), NodeError> {
        let Some(latest) = self.latest else { return Ok(()) };
        let (x_mr, v_mr) = self.half.reference(&Latest::of(latest.sample));
        // `reference` may have advanced the half's state: start the session with a fresh one.
        self.half = make_half()?;
        world.place_probe(self.index, &x_mr, &v_mr);
        let (x_e, v_e) = world.probe(self.index);
        let (dx, dv) = (x_mr - x_e, v_mr - v_e);
        if dx.iter().chain(dv.iter()).any(|c| *c != 0.0) {
            self.half.offset_reference(&dx, &dv);
        }
        Ok(())
    }

    /// The next packet to send, if any.
    pub(crate) fn poll_transmit(&mut self) -> Option<Packet> {
        self.connection.poll_transmit()
    }

    /// Time since the last DeviceState, if one arrived in this session.
    pub(crate) fn silence(&self, now: Duration) -> Option<Duration> {
        self.last_heard.map(|t| now.saturating_sub(t))
    }

    /// Whether the device said Bye after having joined.
    pub(crate) fn peer_left(&self) -> bool {
        self.stats.peer_byes > 0 && self.connection.peer().is_none()
    }

    /// The device's session id, once its Hello arrived (None again after its Bye).
    pub(crate) fn peer(&self) -> Option<u64> {
        self.connection.peer()
    }

    /// Whether a device sample of the current session is held (the port takes part in the
    /// world).
    pub(crate) fn is_active(&self) -> bool {
        self.latest.is_some()
    }

    /// Ends the session: queues the Byes.
    pub(crate) fn close(&mut self, now: Duration) {
        self.connection.close(now);
    }

    /// Counters.
    pub(crate) fn stats(&self) -> EnvironmentNodeStats {
        self.stats
    }

    /// Receiving counters.
    pub(crate) fn endpoint_stats(&self) -> EndpointStats {
        self.connection.stats()
    }

    /// Counts a packet handed to the link.
    pub(crate) fn count_sent(&mut self) {
        self.connection.count_sent();
    }

    /// The user's probe is out of the world (they left, fell silent, or their seat was given
    /// up): counted once per session.
    pub(crate) fn count_parked(&mut self, silent: bool) {
        if !std::mem::replace(&mut self.parked, true) {
            self.stats.parked += 1;
            self.stats.parked_silent += u64::from(silent);
        }
    }
}
