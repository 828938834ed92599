//! The VE node: one [`World`] with K ports, one per user, each user with their own session,
//! sequence state, plausibility checks, smooth playout and compensator VE half — the paper's
//! VE "shared by a group of distant users". One user's VE is K = 1. Sans-IO, quinn-proto
//! style: datagrams in (from a named peer, or for a named user), packets out (for a seat, or
//! for a refused peer), explicit `now`.
//!
//! Each user i is a port ([`World::ports`]): by eq. (8) the VE sees them as a passive
//! mass-damper (M̂ᵢ, B̂ᵢ) driven by F_hᵢ(t − τ1ᵢ), whatever their delays τ1ᵢ(t), τ2ᵢ(t) do, so
//! the world stays stable with any mix of users and networks.
//!
//! Per tick ([`EnvironmentNode::tick`]), in this order:
//! 1. every user, in index order: handshake timer, session start (the probe placed where that
//!    user's device is, see the port's docs), a user silent for
//!    [`EnvironmentNodeConfig::silence_timeout`] parked if
//!    [`EnvironmentNodeConfig::park_silent`] ([`World::park_port`]: their probe leaves the
//!    world, the others go on), and the VE half's reference (x_mr, ẋ_mr)ᵢ from the newest
//!    sample x_hᵢ(t − τ1ᵢ) (MMSP: eq. 5, x_mr = x_h(t − τ1) − x_s);
//! 2. the world steps once with every reference (a user without a session is parked: their
//!    probe is out of the world from the start until their first sample places it);
//! 3. every active user's F_eᵢ goes to their half and is queued for their device, echoing the
//!    device's timestamp.
//!
//! A user who says Bye is parked at once; a rejoin (a new Hello, or samples after silence)
//! gets a fresh half and a probe placed where the device is. Until a user's first DeviceState
//! their port idles and sends nothing but Hellos. Smooth playout of the samples and the
//! session start are the port's (`port.rs`: [`MAX_HOLD_TICKS`], [`PLAYOUT_GAIN`]).
//!
//! # Seats
//!
//! Which user a datagram belongs to is settled one of two ways:
//! - by the caller, with [`EnvironmentNode::handle_user_datagram`] (an app with one link per
//!   user): a datagram for a user the world has no port for is an error,
//!   [`NodeError::UnknownUser`];
//! - by the node, with [`EnvironmentNode::handle_datagram`] (a host's transport names each
//!   peer with a [`PeerId`], e.g. per source address). A peer **bound** to a user
//!   ([`EnvironmentNode::bind_peer`]: the one peer of a single-peer link, user i's iceoryx2
//!   service) holds that seat whenever no other peer does: what it sends goes to its user
//!   (Hello or not), and the seat's Hellos go to it, so a VE of one user over one link
//!   greets its device whatever order they start in. Any other peer's Hello asks for a user
//!   (or any, [`ANY_USER`](steadyhand_transport::ANY_USER)) and gets that **seat** if it is free — never given, its device
//!   said Bye, or no sample (nor, before the first sample, the Hello) came for the silence
//!   timeout — and a Refused otherwise (`server full: K users`, user taken, no such user). A
//!   seated peer's Hello of a *new* session (its device restarted at the same address) gives
//!   up its old seat and asks afresh once the old session has been silent for
//!   [`TAKEOVER_SILENCE`] (a stray Hello ends nothing); one of the same session for another
//!   user is refused (`OtherUser`). A bound peer can only be its user. What an unseated peer
//!   sends besides Hello is dropped (counted in [`EnvironmentNode::unseated_dropped`]); if
//!   its seat was given to another while it was silent, it is told so with a Refused
//!   (`Taken`, at most once per Hello interval), and its device fades its force out and
//!   ends. A device of another DOF is refused too (`OtherDof`, in a packet of its own DOF so
//!   that it can read it).
//!
//! [`EnvironmentNode::poll_transmit`] names where each packet goes: a seat
//! ([`Destination::Seat`], resolved by [`EnvironmentNode::peer_for`]) or, for a refusal, the
//! peer that asked ([`Destination::Peer`]).
//!
//! ```
//! use std::time::Duration;
//! use steadyhand_core::{Scenario, VirtualEnvironment};
//! use steadyhand_runtime::{Destination, EnvironmentNode, EnvironmentNodeConfig};
//!
//! let scenario = Scenario::preset("fig4").unwrap();
//! let world = VirtualEnvironment::<1>::new(&scenario.environment, scenario.dt).unwrap();
//! let config = EnvironmentNodeConfig::from_scenario(&scenario).unwrap();
//! let mut ve = EnvironmentNode::new(world, config).unwrap();
//! let ticks = ve.tick(Duration::ZERO).unwrap();
//! assert!(!ticks[0].active, "no device yet");
//! let (to, hello) = ve.poll_transmit().unwrap();
//! assert_eq!(to, Destination::Seat(0));
//! assert!(matches!(hello.body, steadyhand_transport::Body::Hello { .. }));
//! ```

use std::time::Duration;

use steadyhand_core::{
    CompensatorKind, CompensatorParams, ParamError, Scenario, Vector, VirtualEnvironment, World,
};
use steadyhand_transport::{
    Body, EndpointStats, Packet, PacketKind, Refusal, decode_expecting_dof,
};

use crate::NodeError;
use crate::connection::TAKEOVER_SILENCE;
use crate::node::{Destination, PeerId};
use crate::port::{DevicePort, PortEvent, PortRules};
pub use crate::port::{
    EnvironmentHalfFactory, EnvironmentNodeStats, EnvironmentTick, MAX_DRAW_BACK_TICKS,
    MAX_HOLD_TICKS, PLAYOUT_GAIN,
};
use crate::seats::Seats;
use crate::session::new_session_id;

/// How the VE node is set up.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvironmentNodeConfig {
    /// Which compensator's VE half to run (ignored by
    /// [`EnvironmentNode::with_half_factories`]).
    pub compensator: CompensatorKind,
    /// M̂, B̂, α of every user without their own in `user_params`.
    pub params: CompensatorParams,
    /// Each user's M̂ᵢ, B̂ᵢ, αᵢ (their VE half's model must be their device half's); empty:
    /// `params` for everyone.
    pub user_params: Vec<CompensatorParams>,
    /// Loop rate (Hz): the VE halves' models step at dt = 1 / rate, and Hello announces it.
    pub rate_hz: f64,
    /// This node's session id.
    pub session_id: u64,
    /// DeviceState samples with ‖x‖ above this (m) are implausible and dropped.
    pub max_plausible_position: f64,
    /// DeviceState samples with ‖ẋ‖ above this (m/s) are implausible and dropped (so are
    /// samples whose hand estimate lies outside the plausible stiffness and damping of
    /// `steadyhand_core::limits`).
    pub max_plausible_velocity: f64,
    /// Smooth the playout of device samples (the port's docs); off: newest sample as is.
    pub smooth_playout: bool,
    /// A seat whose device sent nothing for this long may be given to another device (and,
    /// with `park_silent`, its probe leaves the world).
    pub silence_timeout: Duration,
    /// Park a user silent for `silence_timeout` (their probe leaves the world and a return
    /// starts over where their device then is), so that the others' world goes on untouched.
    /// Off, a silent user's last sample is held (then extrapolated no further), as one user's
    /// VE waits for its device.
    pub park_silent: bool,
}

impl EnvironmentNodeConfig {
    /// MMSP at the scenario's rate 1/dt with the scenario's model (a shared scenario's: each
    /// user's own, [`Scenario::user_scenarios`]), a fresh session id, plausibility limits of
    /// 1 km and 1 km/s, smooth playout on, a seat free after 0.5 s of silence, silent users
    /// parked in a shared scenario; change any field afterwards.
    pub fn from_scenario(scenario: &Scenario) -> Result<Self, NodeError> {
        let user_params = if scenario.is_shared() {
            scenario.user_scenarios()?.iter().map(Scenario::compensator_params).collect()
        } else {
            Vec::new()
        };
        Ok(Self {
            compensator: CompensatorKind::Mmsp,
            params: scenario.compensator_params(),
            user_params,
            rate_hz: 1.0 / scenario.dt,
            session_id: new_session_id(),
            max_plausible_position: 1e3,
            max_plausible_velocity: 1e3,
            smooth_playout: true,
            silence_timeout: Duration::from_millis(500),
            park_silent: scenario.is_shared(),
        })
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

    /// User `user`'s M̂ᵢ, B̂ᵢ, αᵢ.
    pub fn params_of(&self, user: usize) -> CompensatorParams {
        self.user_params.get(user).copied().unwrap_or(self.params)
    }

    /// A factory of user `user`'s VE halves: `compensator` with their params at dt.
    pub fn half_factory<const N: usize>(&self, user: usize) -> EnvironmentHalfFactory<N> {
        let (kind, params, dt) = (self.compensator, self.params_of(user), self.dt());
        Box::new(move || kind.environment_half::<N>(&params, dt))
    }

    fn rules(&self) -> PortRules {
        PortRules {
            dt: self.dt(),
            max_plausible_position: self.max_plausible_position,
            max_plausible_velocity: self.max_plausible_velocity,
            smooth_playout: self.smooth_playout,
        }
    }
}

/// The VE node over any [`World`], one seat per port; see the module docs.
pub struct EnvironmentNode<const N: usize, W: World<N> = VirtualEnvironment<N>> {
    config: EnvironmentNodeConfig,
    rules: PortRules,
    /// User i's VE halves come from `make_half[i]`.
    make_half: Vec<EnvironmentHalfFactory<N>>,
    world: W,
    ports: Vec<DevicePort<N>>,
    references: Vec<(Vector<N>, Vector<N>)>,
    forces: Vec<Vector<N>>,
    ticks: Vec<EnvironmentTick<N>>,
    /// Where [`EnvironmentNode::poll_transmit`] looks first (round robin over users).
    next_user: usize,
    seats: Seats,
    /// Frames that failed to decode, every user's and unseated peers' together.
    undecodable: u64,
}

impl<const N: usize, W: World<N>> EnvironmentNode<N, W> {
    /// A VE for `world.ports()` users, each running the VE half of `config.compensator` with
    /// their own model (`config.user_params`: none, or one per user).
    pub fn new(world: W, config: EnvironmentNodeConfig) -> Result<Self, NodeError> {
        let k = world.ports();
        match config.user_params.len() {
            0 => {}
            n if n == k => {}
            n => {
                return Err(NodeError::Config(format!(
                    "{n} users' models for a world of {k} users"
                )));
            }
        }
        let make_half = (0..k).map(|i| config.half_factory(i)).collect();
        Self::with_half_factories(world, config, make_half)
    }

    /// A VE whose user i runs halves built by `make_half[i]` (one factory per user, any
    /// [`EnvironmentHalf`](steadyhand_core::EnvironmentHalf)).
    pub fn with_half_factories(
        world: W,
        config: EnvironmentNodeConfig,
        make_half: Vec<EnvironmentHalfFactory<N>>,
    ) -> Result<Self, NodeError> {
        config.validate()?;
        let k = world.ports();
        if k == 0 {
            return Err(NodeError::Config("a VE needs a world with ports".into()));
        }
        if make_half.len() != k {
            return Err(NodeError::Config(format!(
                "{} half factories for a world of {k} users",
                make_half.len()
            )));
        }
        let ports = (0..k)
            .map(|i| DevicePort::new(i, k, config.session_id, config.rate_hz, &make_half[i]))
            .collect::<Result<Vec<_>, _>>()?;
        let mut node = Self {
            rules: config.rules(),
            config,
            make_half,
            world,
            ports,
            references: vec![(Vector::zeros(), Vector::zeros()); k],
            forces: vec![Vector::zeros(); k],
            ticks: vec![EnvironmentTick::idle(); k],
            next_user: 0,
            seats: Seats::new(k),
            undecodable: 0,
        };
        // Nobody has joined yet: no user's probe is in the world (a free probe would be a
        // ghost the others bump into); a session start places it.
        for i in 0..k {
            node.world.park_port(i);
        }
        Ok(node)
    }

    /// How many users the VE serves (the world's ports).
    pub fn users(&self) -> usize {
        self.ports.len()
    }

    fn port_of(&self, user: usize) -> Result<(), NodeError> {
        if user < self.ports.len() {
            Ok(())
        } else {
            Err(NodeError::UnknownUser { user, users: self.ports.len() })
        }
    }

    /// One datagram for user `user` (the caller knows whose it is: one link per user) that
    /// arrived at node time `now`.
    pub fn handle_user_datagram(
        &mut self,
        now: Duration,
        user: usize,
        frame: &[u8],
    ) -> Result<(), NodeError> {
        self.port_of(user)?;
        let Self { rules, make_half, world, ports, .. } = self;
        let event = ports[user].handle_datagram(now, frame, rules, &make_half[user], world)?;
        self.after(user, event);
        Ok(())
    }

    /// One decoded packet for user `user` (same checks as a datagram).
    pub fn handle_user_packet(
        &mut self,
        now: Duration,
        user: usize,
        packet: Packet,
    ) -> Result<(), NodeError> {
        self.port_of(user)?;
        let Self { rules, make_half, world, ports, .. } = self;
        let event = ports[user].handle_packet(now, packet, rules, &make_half[user], world)?;
        self.after(user, event);
        Ok(())
    }

    fn after(&mut self, user: usize, event: PortEvent) {
        match event {
            PortEvent::Left => {
                self.world.park_port(user);
                self.ports[user].count_parked(false);
                self.seats.release(user);
            }
            // A new session: out of the world until its first sample places the probe.
            PortEvent::Joined => self.world.park_port(user),
            PortEvent::Undecodable => self.undecodable += 1,
            PortEvent::None => {}
        }
    }

    /// Lets `peer` only ever be user `user` (a link that is that user's alone: the one peer
    /// of a single-peer link, user i's iceoryx2 service): it holds that seat whenever no
    /// other peer does (module docs). A user the world has not binds nothing: the peer
    /// asks for a seat as any other does.
    pub fn bind_peer(&mut self, peer: PeerId, user: usize) {
        if user < self.users() {
            self.seats.bind(peer, user);
        }
    }

    /// Gives up user `user`'s seat: their probe leaves the world and their port starts over.
    fn release(&mut self, user: usize) -> Result<(), NodeError> {
        let Self { make_half, world, ports, .. } = self;
        ports[user].reset(&make_half[user], world)?;
        world.park_port(user);
        ports[user].count_parked(false);
        self.seats.release(user);
        Ok(())
    }

    /// How long seat `user` has gone without a sample: since the last one, or since it was
    /// given when none came.
    fn seat_idle(&self, now: Duration, user: usize) -> Duration {
        let since_given = now.saturating_sub(self.seats.given_at(user));
        self.ports[user].silence(now).map_or(since_given, |s| s.min(since_given))
    }

    /// Whether seat `user` may be given to a new peer at `now` (module docs).
    fn is_free(&self, now: Duration, user: usize) -> bool {
        self.seats.holder(user).is_none()
            || self.ports[user].peer().is_none()
            || self.seat_idle(now, user) > self.config.silence_timeout
    }

    /// One datagram from peer `peer` (named by the host) that arrived at `now`: routed to the
    /// user it is seated as or bound to, or, for an unseated peer's Hello, seated (module
    /// docs).
    pub fn handle_datagram(
        &mut self,
        now: Duration,
        peer: PeerId,
        frame: &[u8],
    ) -> Result<(), NodeError> {
        if let Some(user) = self.seats.seat_of(peer) {
            // A Hello of a new session from a seated peer: its device restarted (same
            // address), perhaps as another user. Its old seat is given up and the Hello asks
            // afresh; anything else goes to its user.
            // (Only once the running session went silent: a stray Hello does not end it.)
            let restarted = frame.get(5) == Some(&(PacketKind::Hello as u8))
                && matches!(
                    decode_expecting_dof(frame, N as u8).map(|p| p.body),
                    Ok(Body::Hello { session_id, .. }) if self.ports[user].peer() != Some(session_id)
                )
                && self.ports[user].silence(now).is_none_or(|s| s >= TAKEOVER_SILENCE);
            if !restarted {
                return self.handle_user_datagram(now, user, frame);
            }
            self.release(user)?;
        }
        if let Some(user) = self.seats.bound_user(peer)
            && self.seats.holder(user).is_none()
        {
            // Its own seat, free: it holds it again, Hello or not.
            self.seats.give(user, peer, now, None);
            return self.handle_user_datagram(now, user, frame);
        }
        let packet = match decode_expecting_dof(frame, N as u8) {
            Ok(packet) => packet,
            Err(_) => {
                self.seats.count_unseated();
                self.undecodable += 1;
                // A device of another DOF is told why it gets no seat, in its own DOF.
                if let Ok(p) = steadyhand_transport::decode(frame)
                    && let Body::Hello { session_id, user, .. } = p.body
                {
                    self.seats.refuse(peer, p.dof, session_id, user, Refusal::OtherDof);
                }
                return Ok(());
            }
        };
        let Body::Hello { session_id, user, .. } = packet.body else {
            self.seats.drop_unseated(now, peer, N as u8);
            return Ok(());
        };
        match self.seats.choose(peer, user, |i| self.is_free(now, i)) {
            Ok(seat) => {
                // Given away while its holder was silent: the holder is told if it returns.
                let old = self.ports[seat].peer();
                self.seats.give(seat, peer, now, old);
                self.handle_user_packet(now, seat, packet)
            }
            Err(reason) => {
                self.seats.refuse(peer, N as u8, session_id, user, reason);
                Ok(())
            }
        }
    }

    /// The peer a packet for `to` goes to: the one seated as that user (or bound to it), or
    /// the refused peer; `None` for a free seat nobody is bound to (its Hellos are for
    /// nobody).
    pub fn peer_for(&self, to: Destination) -> Option<PeerId> {
        match to {
            Destination::Seat(user) => {
                self.seats.holder(user).or_else(|| self.seats.bound_peer(user))
            }
            Destination::Peer(peer) => Some(peer),
        }
    }

    /// The peer seated as user `user`, if any.
    pub fn seat(&self, user: usize) -> Option<PeerId> {
        self.seats.holder(user)
    }

    /// Datagrams of unseated peers that were dropped (not a Hello, or undecodable).
    pub fn unseated_dropped(&self) -> u64 {
        self.seats.unseated_dropped()
    }

    /// Frames that failed to decode: every user's and unseated peers' together.
    pub fn undecodable(&self) -> u64 {
        self.undecodable
    }

    /// Runs only the handshake timers; returns whether any device is known.
    pub fn handshake(&mut self, now: Duration) -> bool {
        for port in &mut self.ports {
            port.poll(now);
        }
        self.ports.iter().any(|p| p.peer().is_some())
    }

    /// One tick at node time `now` for every user (module docs); returns each user's tick,
    /// in index order. Allocates nothing.
    pub fn tick(&mut self, now: Duration) -> Result<&[EnvironmentTick<N>], NodeError> {
        let Self { config, rules, make_half, world, ports, references, forces, ticks, .. } = self;
        for (i, port) in ports.iter_mut().enumerate() {
            let silent = port.silence(now).is_some_and(|s| s > config.silence_timeout);
            if config.park_silent && silent && port.is_active() {
                // (The seat stays the peer's until another asks for it: a peer back from a
                // short outage goes on; one that lost its seat meanwhile is told.)
                // Keep the others' world undisturbed: this user's probe leaves it, and a
                // return starts over from where their device then is.
                port.reset(&make_half[i], world)?;
                world.park_port(i);
                port.count_parked(true);
            }
            match port.begin(now, rules, &make_half[i], world)? {
                Some(reference) => {
                    references[i] = reference;
                    ticks[i].active = true;
                }
                None => {
                    let (x_e, _) = world.probe(i);
                    references[i] = (x_e, Vector::zeros());
                    ticks[i].active = false;
                }
            }
        }
        world.step(references, forces);
        let finite = world.is_finite();
        for (i, port) in ports.iter_mut().enumerate() {
            ticks[i] = if ticks[i].active {
                port.finish(now, references[i], forces[i], finite, &make_half[i], world)?
            } else {
                port.idle(now, world)
            };
        }
        if !finite {
            world.recover();
        }
        Ok(ticks)
    }

    /// Each user's tick from the last [`EnvironmentNode::tick`].
    pub fn last_ticks(&self) -> &[EnvironmentTick<N>] {
        &self.ticks
    }

    /// Queues user `user`'s last tick's EnvironmentForce again (the same F_e in a new packet)
    /// without stepping the world: how a device-clocked loop answers a DeviceState that a
    /// tick of its own clock already stood in for (`Host::run_clocked`), so that a device
    /// that waits for each answer gets one. Whether there was one to repeat (not before the
    /// session's first active tick, nor once closed).
    pub fn repeat_reply(&mut self, now: Duration, user: usize) -> bool {
        self.ports.get_mut(user).is_some_and(|p| p.repeat_reply(now))
    }

    /// The next packet to send and where it goes, if any; refusals first, then the users
    /// take turns.
    pub fn poll_transmit(&mut self) -> Option<(Destination, Packet)> {
        if let Some((peer, packet)) = self.seats.pop_refusal() {
            return Some((Destination::Peer(peer), packet));
        }
        let k = self.ports.len();
        for j in 0..k {
            let user = (self.next_user + j) % k;
            if let Some(packet) = self.ports[user].poll_transmit() {
                self.next_user = (user + 1) % k;
                return Some((Destination::Seat(user), packet));
            }
        }
        None
    }

    /// Ends every user's session: queues their Byes.
    pub fn close(&mut self, now: Duration) {
        for port in &mut self.ports {
            port.close(now);
        }
    }

    /// Whether user `user`'s device is known (its Hello arrived and it has not said Bye).
    pub fn peer_known(&self, user: usize) -> bool {
        self.ports.get(user).is_some_and(|p| p.peer().is_some())
    }

    /// Whether every device that joined has said Bye since (and one did join): a VE run
    /// `--until-bye` ends then.
    pub fn peers_left(&self) -> bool {
        let joined = self.ports.iter().filter(|p| p.stats().peer_joins > 0);
        let mut any = false;
        for port in joined {
            any = true;
            if !port.peer_left() {
                return false;
            }
        }
        any
    }

    /// Whether user `user` takes part in the world now (a sample of their session is held).
    pub fn is_active(&self, user: usize) -> bool {
        self.ports.get(user).is_some_and(DevicePort::is_active)
    }

    /// Time since user `user`'s last DeviceState, if one arrived.
    pub fn silence(&self, now: Duration, user: usize) -> Option<Duration> {
        self.ports.get(user).and_then(|p| p.silence(now))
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

    /// User `user`'s counters (steps, states, joins, Byes, parking, peaks …).
    pub fn stats(&self, user: usize) -> Option<EnvironmentNodeStats> {
        self.ports.get(user).map(DevicePort::stats)
    }

    /// User `user`'s receiving counters.
    pub fn endpoint_stats(&self, user: usize) -> Option<EndpointStats> {
        self.ports.get(user).map(DevicePort::endpoint_stats)
    }

    /// Counts a packet handed to user `user`'s link.
    pub fn count_sent(&mut self, user: usize) {
        if let Some(p) = self.ports.get_mut(user) {
            p.count_sent();
        }
    }
}

impl<const N: usize, W: World<N>> crate::node::Node for EnvironmentNode<N, W> {
    type Tick = [EnvironmentTick<N>];

    fn handle_datagram(
        &mut self,
        now: Duration,
        from: PeerId,
        frame: &[u8],
    ) -> Result<(), NodeError> {
        EnvironmentNode::handle_datagram(self, now, from, frame)
    }

    fn handshake(&mut self, now: Duration) -> bool {
        EnvironmentNode::handshake(self, now)
    }

    fn tick(&mut self, now: Duration) -> Result<(), NodeError> {
        EnvironmentNode::tick(self, now).map(drop)
    }

    fn last_tick(&self) -> &[EnvironmentTick<N>] {
        &self.ticks
    }

    fn poll_transmit(&mut self) -> Option<(Destination, Packet)> {
        EnvironmentNode::poll_transmit(self)
    }

    fn peer_for(&self, to: Destination) -> Option<PeerId> {
        EnvironmentNode::peer_for(self, to)
    }

    fn count_sent(&mut self, to: Destination) {
        if let Destination::Seat(user) = to {
            EnvironmentNode::count_sent(self, user);
        }
    }

    fn bind_peer(&mut self, peer: PeerId, seat: usize) {
        EnvironmentNode::bind_peer(self, peer, seat);
    }

    fn close(&mut self, now: Duration) -> Result<(), NodeError> {
        EnvironmentNode::close(self, now);
        Ok(())
    }

    fn seats(&self) -> usize {
        self.users()
    }

    fn undecodable(&self) -> u64 {
        EnvironmentNode::undecodable(self)
    }

    fn endpoint_stats(&self, seat: usize) -> EndpointStats {
        EnvironmentNode::endpoint_stats(self, seat).unwrap_or_default()
    }

    /// One user's VE answers that user (a device-clocked loop serves one user).
    fn repeat_reply(&mut self, now: Duration) {
        if self.users() == 1 {
            EnvironmentNode::repeat_reply(self, now, 0);
        }
    }

    /// Each active user's tick (under `/users/{i}/` in a shared recording), and every
    /// [`SCENE_EVERY`](steadyhand_record::shared::SCENE_EVERY) ticks of a recording that
    /// draws one the world's scene: its bodies, then every probe.
    #[cfg(feature = "record")]
    fn record_tick(&self, recorder: &crate::recording::NodeRecorder, delay: &dyn Fn(usize) -> f64) {
        use steadyhand_record::ScenePart;
        for (user, tick) in self.ticks.iter().enumerate() {
            recorder.environment_tick(user, tick, delay(user));
        }
        if recorder.scene_due() {
            self.world.body_poses(&mut |i, position, rotation| {
                let index = u16::try_from(i).unwrap_or(u16::MAX);
                recorder.scene(ScenePart::Body { index, position, rotation });
            });
            for (user, tick) in self.ticks.iter().enumerate() {
                let (x_e, _) = self.world.probe(user);
                let x_e = [0, 1, 2].map(|j| x_e.get(j).copied().unwrap_or(0.0));
                recorder.scene(ScenePart::Probe { user: user as u16, x_e, present: tick.active });
            }
            recorder.scene(ScenePart::End);
        }
    }
}
