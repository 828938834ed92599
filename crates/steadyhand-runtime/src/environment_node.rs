//! The VE-side node: the compensator's VE half, the virtual environment and a link.
//!
//! Per [`EnvironmentNode::step`] (call it from the physics engine's loop):
//! 1. drain the link: the newest DeviceState wins; a new device session resets the VE half
//!    and the VE (their state belongs to the old session);
//! 2. the VE half turns the newest x_h(t − τ1) into the reference (MMSP: eq. 5,
//!    x_mr = x_h(t − τ1) − x_s); the VE steps and returns F_e;
//! 3. the VE half takes F_e and the node sends it back, echoing the device's timestamp.
//!
//! Until the first DeviceState of a session arrives the VE idles and sends nothing but
//! Hellos.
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
//! [−[`MAX_DRAW_BACK_TICKS`], [`MAX_HOLD_TICKS`]]. With one sample per tick, as in the simulator, p = s and the
//! sample is used unchanged; a late sample is extrapolated, an early one drawn back, and a
//! silent link is held after [`MAX_HOLD_TICKS`].

use std::time::Duration;

use serde::Serialize;
use steadyhand_core::compensator::BoxedEnvironmentHalf;
use steadyhand_core::{
    CompensatorKind, CompensatorParams, EnvironmentConfig, ForwardSample, Vector,
    VirtualEnvironment,
};
use steadyhand_transport::{Body, Endpoint, EndpointStats, LinkStats};

use crate::session::{PeerEvent, Session, send_best_effort};
use crate::{NodeError, wire};

/// The longest a received sample is extrapolated (ticks); after that it is held.
pub const MAX_HOLD_TICKS: f64 = 20.0;
/// The farthest a sample that arrived early is drawn back along its velocity (ticks): a
/// catch-up burst after a stall finds many samples at once.
pub const MAX_DRAW_BACK_TICKS: f64 = 50.0;
/// How strongly the playout index follows the arriving sequence numbers (per arrival).
pub const PLAYOUT_GAIN: f64 = 0.1;

/// How the VE node is set up.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvironmentNodeConfig {
    /// Which compensator's VE half to run.
    pub compensator: CompensatorKind,
    /// M̂, B̂, α.
    pub params: CompensatorParams,
    /// The virtual environment.
    pub environment: EnvironmentConfig,
    /// Step (s).
    pub dt: f64,
    /// Loop rate announced in Hello (Hz).
    pub rate_hz: f64,
    /// This node's session id.
    pub session_id: u64,
    /// DeviceState samples with ‖x‖ or ‖ẋ‖ above this are implausible and dropped (m, m/s).
    pub max_plausible: f64,
    /// Smooth the playout of device samples (see the module docs); off: newest sample as is.
    pub smooth_playout: bool,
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
    /// Times the VE and its half were reset because their state became non-finite.
    pub resets: u64,
    /// Largest ‖F_e‖ sent (N).
    pub peak_f_e: f64,
    /// Largest ‖x_e‖ (m).
    pub peak_x_e: f64,
    /// Whether every F_e computed was finite.
    pub all_finite: bool,
}

/// The VE-side runtime node.
pub struct EnvironmentNode<const N: usize> {
    config: EnvironmentNodeConfig,
    half: BoxedEnvironmentHalf<N>,
    ve: VirtualEnvironment<N>,
    endpoint: Endpoint,
    session: Session,
    received: Option<ForwardSample<N>>,
    /// Sequence number of `received`.
    received_seq: u64,
    /// Playout index p in device ticks (module docs); `None` before the session's first sample.
    playout: Option<f64>,
    last_heard: Option<Duration>,
    stats: EnvironmentNodeStats,
}

impl<const N: usize> EnvironmentNode<N> {
    /// A VE node over `endpoint`.
    pub fn new(endpoint: Endpoint, config: EnvironmentNodeConfig) -> Result<Self, NodeError> {
        if usize::from(endpoint.dof()) != N {
            return Err(NodeError::Config(format!(
                "endpoint carries {} DOF, environment has {N}",
                endpoint.dof()
            )));
        }
        let half = config.compensator.environment_half::<N>(&config.params, config.dt)?;
        let ve = VirtualEnvironment::new(&config.environment, config.dt)?;
        Ok(Self {
            half,
            ve,
            session: Session::new(config.session_id, N as u8, config.rate_hz),
            endpoint,
            received: None,
            received_seq: 0,
            playout: None,
            last_heard: None,
            stats: EnvironmentNodeStats {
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
            },
            config,
        })
    }

    fn reset(&mut self) -> Result<(), NodeError> {
        self.half =
            self.config.compensator.environment_half::<N>(&self.config.params, self.config.dt)?;
        self.ve = VirtualEnvironment::new(&self.config.environment, self.config.dt)?;
        self.received = None;
        self.playout = None;
        Ok(())
    }

    /// One tick at node time `now`.
    pub fn step(&mut self, now: Duration) -> Result<EnvironmentTick<N>, NodeError> {
        let newest = self.endpoint.poll()?;
        let mut arrived = false;
        let mut ended = false;
        match self.session.handle_control(&mut self.endpoint, now)? {
            Some(PeerEvent::Joined(_)) => {
                self.reset()?;
                self.stats.peer_joins += 1;
            }
            Some(PeerEvent::Left(_)) => {
                self.reset()?;
                self.stats.peer_byes += 1;
                ended = true;
            }
            None => {}
        }
        // A state that came with the Bye belongs to the session that just ended: taking it as
        // the first sample of a new one would start the VE half from scratch mid-motion.
        if let Some(p) = newest.filter(|_| !ended)
            && let Body::DeviceState(s) = p.body
        {
            let sample = wire::forward_sample::<N>(&s);
            self.last_heard = Some(now);
            if sample.x.norm() > self.config.max_plausible
                || sample.v.norm() > self.config.max_plausible
            {
                self.stats.states_rejected += 1;
            } else {
                self.stats.states_received += 1;
                if self.received.is_none() {
                    // First sample of a session: start the probe where the device is, so the
                    // coupling does not begin stretched from the origin.
                    let (x_mr, v_mr) = self.half.reference(Some(&sample));
                    self.half = self
                        .config
                        .compensator
                        .environment_half::<N>(&self.config.params, self.config.dt)?;
                    self.ve.place_probe(&x_mr, &v_mr);
                }
                self.received = Some(sample);
                self.received_seq = p.sequence;
                arrived = true;
            }
        }
        self.stats.steps += 1;
        let Some(sample) = self.received else {
            let zero = Vector::zeros();
            return Ok(EnvironmentTick {
                now,
                active: false,
                x_mr: zero,
                v_mr: zero,
                x_e: self.ve.x_e,
                v_e: self.ve.v_e,
                f_e: zero,
            });
        };
        let sample = if self.config.smooth_playout {
            let s = self.received_seq as f64;
            let p = match self.playout {
                None => s,
                Some(p) if arrived => p + 1.0 + PLAYOUT_GAIN * (s - p - 1.0),
                Some(p) => p + 1.0,
            };
            self.playout = Some(p);
            let lead = (p - s).clamp(-MAX_DRAW_BACK_TICKS, MAX_HOLD_TICKS);
            ForwardSample { x: sample.x + sample.v * (lead * self.config.dt), ..sample }
        } else {
            sample
        };
        let (x_mr, v_mr) = self.half.reference(Some(&sample));
        let mut f_e = self.ve.step(&x_mr, &v_mr);
        if !(f_e.iter().all(|f| f.is_finite()) && self.ve.is_finite()) {
            // Only reachable with absurd (yet finite and plausible) inputs; never send a
            // non-finite force, and start over from a clean state.
            self.stats.all_finite = false;
            self.stats.resets += 1;
            self.reset()?;
            f_e = Vector::zeros();
        }
        let reply = self.half.feedback(&f_e);
        let echo = self.endpoint.peer_sent_ns().unwrap_or(0);
        let packet =
            self.session.packet(now, echo, Body::EnvironmentForce(wire::environment_force(&reply)));
        send_best_effort(&mut self.endpoint, &packet)?;
        self.stats.active_steps += 1;
        self.stats.peak_f_e = self.stats.peak_f_e.max(f_e.norm());
        self.stats.peak_x_e = self.stats.peak_x_e.max(self.ve.x_e.norm());
        Ok(EnvironmentTick {
            now,
            active: true,
            x_mr,
            v_mr,
            x_e: self.ve.x_e,
            v_e: self.ve.v_e,
            f_e,
        })
    }

    /// Time since the last DeviceState, if one ever arrived.
    pub fn silence(&self, now: Duration) -> Option<Duration> {
        self.last_heard.map(|t| now.saturating_sub(t))
    }

    /// Whether the device said Bye after having joined.
    pub fn peer_left(&self) -> bool {
        self.stats.peer_byes > 0 && self.session.peer().is_none()
    }

    /// Ends the session (sends Bye).
    pub fn finish(&mut self, now: Duration) -> Result<(), NodeError> {
        Ok(self.session.send_bye(&mut self.endpoint, now)?)
    }

    /// Node counters.
    pub fn stats(&self) -> EnvironmentNodeStats {
        self.stats
    }

    /// Endpoint counters.
    pub fn endpoint_stats(&self) -> EndpointStats {
        self.endpoint.stats()
    }

    /// Link counters.
    pub fn link_stats(&self) -> LinkStats {
        self.endpoint.link_stats()
    }
}
