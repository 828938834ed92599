//! The device-side node: a haptic device, the compensator's device half and a link.
//!
//! Per [`DeviceNode::step`] (call it from the device's 1 kHz callback or use
//! [`crate::pacer::run`]):
//! 1. drain the link: the newest EnvironmentForce wins; control packets run the
//!    [`Session`] handshake (a new VE session resets the device half: its model state x_c
//!    belonged to the old VE);
//! 2. scale the newest F_e by the watchdog gain and limit it so that `α F_e` stays within the
//!    device's `max_force`;
//! 3. read x_m, ẋ_m from the device and step the device half with that force (MMSP: eq. 4,
//!    x_h = x_m + x_c) — the model must integrate exactly the force the device will feel, or
//!    x_h would no longer cancel F_e;
//! 4. command the device half's feedback through a final [`ForceLimiter`] — finite and within
//!    `max_force`, always, whatever a compensator computes;
//! 5. send x_h, ẋ_h to the VE.

use std::time::Duration;

use hdrhistogram::Histogram;
use serde::Serialize;
use steadyhand_core::compensator::BoxedDeviceHalf;
use steadyhand_core::{BackwardSample, CompensatorKind, CompensatorParams, Vector};
use steadyhand_transport::{Body, Endpoint, EndpointStats, LinkStats};

use crate::device::HapticDevice;
use crate::safety::{ForceLimiter, LinkEvent, LinkState, Watchdog, WatchdogConfig};
use crate::session::{PeerEvent, Session, send_best_effort};
use crate::{NodeError, RttSummary, wire};

/// How the device node is set up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceNodeConfig {
    /// Which compensator's device half to run.
    pub compensator: CompensatorKind,
    /// M̂, B̂, α.
    pub params: CompensatorParams,
    /// Step of the device half's model (s); normally 1 / rate.
    pub dt: f64,
    /// Loop rate announced in Hello (Hz).
    pub rate_hz: f64,
    /// This node's session id.
    pub session_id: u64,
    /// Link watchdog timing.
    pub watchdog: WatchdogConfig,
    /// Force samples with ‖F_e‖ above this (N) are implausible: dropped and counted, never
    /// fed to the compensator. A sensible value is 10–100 × the device's max force.
    pub max_plausible_force: f64,
}

/// Everything one device tick did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceTick<const N: usize> {
    /// Node time of the tick.
    pub now: Duration,
    /// x_m.
    pub x_m: Vector<N>,
    /// ẋ_m.
    pub v_m: Vector<N>,
    /// x_h sent.
    pub x_h: Vector<N>,
    /// ẋ_h sent.
    pub v_h: Vector<N>,
    /// Feedback from the device half (α F_e(t − τ2), after watchdog gain and limit).
    pub feedback: Vector<N>,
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
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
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
    /// Force commands clamped to the device limit.
    pub forces_clamped: u64,
    /// Non-finite force requests replaced by zero.
    pub forces_non_finite: u64,
    /// Force samples dropped as implausibly large.
    pub forces_rejected: u64,
    /// Times the device half was reset because its output became non-finite.
    pub compensator_resets: u64,
}

/// The device-side runtime node.
pub struct DeviceNode<const N: usize, D: HapticDevice<N>> {
    device: D,
    config: DeviceNodeConfig,
    half: BoxedDeviceHalf<N>,
    endpoint: Endpoint,
    session: Session,
    received: Option<BackwardSample<N>>,
    watchdog: Watchdog,
    /// Limits F_e before the compensator sees it (to max_force / |α|).
    input_limiter: ForceLimiter,
    /// The last guard on what is commanded.
    limiter: ForceLimiter,
    rtt: Histogram<u64>,
    stats: DeviceNodeStats,
}

impl<const N: usize, D: HapticDevice<N>> DeviceNode<N, D> {
    /// A node driving `device` over `endpoint`.
    pub fn new(device: D, endpoint: Endpoint, config: DeviceNodeConfig) -> Result<Self, NodeError> {
        device.spec().validate()?;
        if usize::from(endpoint.dof()) != N {
            return Err(NodeError::Config(format!(
                "endpoint carries {} DOF, device has {N}",
                endpoint.dof()
            )));
        }
        let half = config.compensator.device_half::<N>(&config.params, config.dt)?;
        let max_force = device.spec().max_force;
        let limiter = ForceLimiter::new(max_force);
        let alpha = config.params.alpha.abs();
        let input_limiter =
            ForceLimiter::new(if alpha > 0.0 { max_force / alpha } else { max_force });
        Ok(Self {
            input_limiter,
            device,
            half,
            session: Session::new(config.session_id, N as u8, config.rate_hz),
            endpoint,
            received: None,
            watchdog: Watchdog::new(config.watchdog),
            limiter,
            rtt: Histogram::new_with_bounds(1, 600_000_000_000, 3).expect("static bounds"),
            stats: DeviceNodeStats {
                steps: 0,
                forces_received: 0,
                peer_joins: 0,
                peer_byes: 0,
                link_events: 0,
                forces_clamped: 0,
                forces_non_finite: 0,
                forces_rejected: 0,
                compensator_resets: 0,
            },
            config,
        })
    }

    /// Runs only the session handshake (Hello until the VE answers) without touching the
    /// device; returns whether the VE is known. Lets an app wait for its peer before it
    /// starts the haptic loop.
    pub fn handshake(&mut self, now: Duration) -> Result<bool, NodeError> {
        self.endpoint.poll()?;
        if let Some(PeerEvent::Joined(_)) = self.session.handle_control(&mut self.endpoint, now)? {
            self.stats.peer_joins += 1;
        }
        Ok(self.session.peer().is_some())
    }

    /// One tick at node time `now` (monotonic, from the node's start).
    pub fn step(&mut self, now: Duration) -> Result<DeviceTick<N>, NodeError> {
        let newest = self.endpoint.poll()?;
        match self.session.handle_control(&mut self.endpoint, now)? {
            Some(PeerEvent::Joined(_)) => {
                // A new VE: its model copy x_s starts at zero, so must ours (x_c).
                self.half = self
                    .config
                    .compensator
                    .device_half::<N>(&self.config.params, self.config.dt)?;
                self.received = None;
                self.stats.peer_joins += 1;
            }
            Some(PeerEvent::Left(_)) => {
                self.watchdog.peer_left();
                self.stats.peer_byes += 1;
            }
            None => {}
        }
        if let Some(p) = newest
            && let Body::EnvironmentForce(f) = p.body
        {
            let sample = wire::backward_sample::<N>(&f);
            if sample.f.norm() > self.config.max_plausible_force {
                self.stats.forces_rejected += 1;
            } else {
                self.received = Some(sample);
                self.stats.forces_received += 1;
            }
            self.watchdog.heard(now);
            let now_ns = now.as_nanos() as u64;
            if p.echo_ns > 0 && now_ns > p.echo_ns {
                self.rtt.saturating_record(now_ns - p.echo_ns);
            }
        }

        let (gain, event) = self.watchdog.update(now);
        if event.is_some() {
            self.stats.link_events += 1;
        }
        let applied = self.received.map(|s| BackwardSample {
            f: self.input_limiter.limit(&(s.f * gain)),
            energy: s.energy,
        });
        let reading = self.device.read()?;
        let cmd = self.half.step(&reading.x, &reading.v, applied.as_ref());
        let force = self.limiter.limit(&(-cmd.feedback));
        self.device.command_force(&force)?;

        let sample = &cmd.sample;
        if sample.x.iter().chain(sample.v.iter()).all(|c| c.is_finite()) {
            let echo = self.endpoint.peer_sent_ns().unwrap_or(0);
            let state =
                self.session.packet(now, echo, Body::DeviceState(wire::device_state(sample)));
            send_best_effort(&mut self.endpoint, &state)?;
        } else {
            // The model state overflowed (absurd but plausible forces for a long time): start
            // the model over rather than stop the loop or send garbage.
            self.half =
                self.config.compensator.device_half::<N>(&self.config.params, self.config.dt)?;
            self.stats.compensator_resets += 1;
        }
        self.stats.steps += 1;
        self.stats.forces_clamped = self.input_limiter.clamped + self.limiter.clamped;
        self.stats.forces_non_finite = self.limiter.non_finite;
        Ok(DeviceTick {
            now,
            x_m: reading.x,
            v_m: reading.v,
            x_h: cmd.sample.x,
            v_h: cmd.sample.v,
            feedback: cmd.feedback,
            force,
            gain,
            link: self.watchdog.state(),
            event,
        })
    }

    /// Ends the session (sends Bye).
    pub fn finish(&mut self, now: Duration) -> Result<(), NodeError> {
        self.device.command_force(&Vector::zeros())?;
        Ok(self.session.send_bye(&mut self.endpoint, now)?)
    }

    /// The device.
    pub fn device(&self) -> &D {
        &self.device
    }

    /// Node counters.
    pub fn stats(&self) -> DeviceNodeStats {
        self.stats
    }

    /// Endpoint counters (packets, decode errors by cause, newest-wins drops).
    pub fn endpoint_stats(&self) -> EndpointStats {
        self.endpoint.stats()
    }

    /// Link counters (foreign datagrams and the like).
    pub fn link_stats(&self) -> LinkStats {
        self.endpoint.link_stats()
    }

    /// Round trip device → VE → device, from the echoed timestamps.
    pub fn rtt(&self) -> RttSummary {
        RttSummary::of(&self.rtt)
    }
}
