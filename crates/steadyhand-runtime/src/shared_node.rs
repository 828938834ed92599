//! The VE of a shared scene: K users, each with their own session, sequence state, plausibility
//! checks and MMSP VE half, all touching one [`World`] with K ports — the paper's VE "shared by
//! a group of distant users". Sans-IO like the [`EnvironmentNode`]: datagrams in (tagged with
//! the user they came from), packets out (tagged with the user they go to), explicit `now`.
//!
//! Each user i is a port ([`World::ports`]): by eq. (8) the VE sees them as a passive
//! mass-damper (M̂ᵢ, B̂ᵢ) driven by F_hᵢ(t − τ1ᵢ), whatever their delays τ1ᵢ(t), τ2ᵢ(t) do, so
//! the shared world stays stable with any mix of users and networks.
//!
//! Per tick ([`SharedEnvironmentNode::tick`]), in this order:
//! 1. every user, in index order: handshake timer, session start (the probe placed where that
//!    user's device is), a user silent for [`SharedEnvironmentNodeConfig::silence_timeout`]
//!    is parked ([`World::park_port`]: their probe leaves the world, the others go on), and
//!    the VE half's reference (x_mr, ẋ_mr)ᵢ from the newest sample x_hᵢ(t − τ1ᵢ);
//! 2. the world steps once with every reference (a user without a session is parked: their
//!    probe is out of the world from the start until their first sample places it);
//! 3. every active user's F_eᵢ goes to their half and is queued for their device.
//!
//! A user who says Bye is parked at once; a rejoin (a new Hello, or samples after silence)
//! gets a fresh half and a probe placed where the device is.
//!
//! # Seats
//!
//! Which user a datagram belongs to is settled one of two ways:
//! - by the host, with [`SharedEnvironmentNode::handle_datagram`] (one link per user): a
//!   datagram for a user the world has no port for is an error, [`NodeError::UnknownUser`];
//! - by the node, with [`SharedEnvironmentNode::handle_datagram_from`] (one socket for
//!   everyone, each peer named by the host with a [`PeerId`], e.g. per source address): a
//!   peer's Hello asks for a user (or any, [`ANY_USER`]) and gets that **seat** if it is
//!   free — never given, its device said Bye, or no sample (nor, before the first sample, the
//!   Hello) came for the silence timeout — and a Refused otherwise (`server full: K users`,
//!   user taken, no such user). A seated peer's Hello of a *new* session (its device
//!   restarted at the same address) gives up its old seat and asks afresh once the old
//!   session has been silent for [`TAKEOVER_SILENCE`] (a stray Hello ends nothing); one of the same
//!   session for another user is refused (`OtherUser`). A peer bound to a user
//!   ([`SharedEnvironmentNode::bind_peer`], user i's iceoryx2 service) can only be that
//!   user. What an unseated peer sends besides Hello is dropped (counted in
//!   [`SharedEnvironmentNode::unseated_dropped`]); if its seat was given to another while it
//!   was silent, it is told so with a Refused (`Taken`, at most once per Hello interval), and
//!   its device fades its force out and ends. A device of another DOF is refused too
//!   (`OtherDof`, in a packet of its own DOF so that it can read it).
//!
//! [`SharedEnvironmentNode::poll_transmit`] names where each packet goes: a user
//! ([`Destination::User`], resolved by [`SharedEnvironmentNode::seat`] where seats are used)
//! or, for a refusal, the peer that asked ([`Destination::Peer`]).
//!
//! [`EnvironmentNode`]: crate::EnvironmentNode

use std::collections::VecDeque;
use std::time::Duration;

use steadyhand_core::{CompensatorParams, Scenario, Vector, World};
use steadyhand_transport::{
    ANY_USER, Body, EndpointStats, Packet, PacketKind, Refusal, decode_expecting_dof,
};

use crate::NodeError;
use crate::connection::TAKEOVER_SILENCE;
use crate::environment_node::{
    EnvironmentHalfFactory, EnvironmentNodeConfig, EnvironmentNodeStats, EnvironmentTick,
};
use crate::port::{DevicePort, PortEvent};

/// How a shared VE is set up.
#[derive(Debug, Clone, PartialEq)]
pub struct SharedEnvironmentNodeConfig {
    /// What every user's port runs (compensator, M̂, B̂, α, rate, session id, plausibility
    /// limits, playout).
    pub port: EnvironmentNodeConfig,
    /// A user whose samples stop for this long is parked (their probe leaves the world).
    pub silence_timeout: Duration,
    /// Each user's M̂ᵢ, B̂ᵢ, αᵢ (their VE half's model must be their device half's); empty:
    /// `port.params` for everyone.
    pub user_params: Vec<CompensatorParams>,
}

impl SharedEnvironmentNodeConfig {
    /// `port` for every user, parking a user after 0.5 s of silence.
    pub fn new(port: EnvironmentNodeConfig) -> Self {
        Self { port, silence_timeout: Duration::from_millis(500), user_params: Vec::new() }
    }

    /// `port` (compensator, rate, limits) with each user's own model from a shared
    /// `scenario` ([`Scenario::user_scenarios`]).
    pub fn from_scenario(
        scenario: &Scenario,
        port: EnvironmentNodeConfig,
    ) -> Result<Self, NodeError> {
        let user_params =
            scenario.user_scenarios()?.iter().map(Scenario::compensator_params).collect();
        Ok(Self { user_params, ..Self::new(port) })
    }
}

/// Per-user counters of a shared VE, beside the [`EnvironmentNodeStats`] of each port.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct SharedUserStats {
    /// Times the user was parked (Bye or silence).
    pub parked: u64,
    /// Of those, for silence.
    pub silent: u64,
}

/// A peer of a shared VE as its host names it (one per source address, say).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct PeerId(pub u64);

/// Where a packet of a shared VE goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Destination {
    /// To user i's device (its link, or the peer seated as user i).
    User(usize),
    /// To a peer that holds no seat (a refusal).
    Peer(PeerId),
}

/// Refusals queued for unseated peers, at most (a flood of Hellos loses the oldest).
const REFUSAL_QUEUE: usize = 16;

/// A VE serving K users in one world; see the module docs.
pub struct SharedEnvironmentNode<const N: usize, W: World<N>> {
    config: SharedEnvironmentNodeConfig,
    /// User i's VE halves come from `make_half[i]`.
    make_half: Vec<EnvironmentHalfFactory<N>>,
    world: W,
    ports: Vec<DevicePort<N>>,
    user_stats: Vec<SharedUserStats>,
    references: Vec<(Vector<N>, Vector<N>)>,
    forces: Vec<Vector<N>>,
    ticks: Vec<EnvironmentTick<N>>,
    /// Where [`SharedEnvironmentNode::poll_transmit`] looks first (round robin over users).
    next_user: usize,
    /// The peer seated as each user ([`SharedEnvironmentNode::handle_datagram_from`]).
    seats: Vec<Option<PeerId>>,
    /// When each seat was last given (a peer that never sends a sample frees it after the
    /// silence timeout too).
    seated_at: Vec<Duration>,
    /// Peers that may only ever be one user (user i's iceoryx2 link).
    bound: Vec<(PeerId, usize)>,
    /// Peers whose seat was given to another while they were silent: what they send next is
    /// answered with Refused (their session id, the user they had, when last told).
    evicted: VecDeque<(PeerId, u64, u16, Option<Duration>)>,
    refusals: VecDeque<(PeerId, Packet)>,
    unseated_dropped: u64,
}

impl<const N: usize, W: World<N>> SharedEnvironmentNode<N, W> {
    /// A VE for `world.ports()` users, each running the VE half of `config.port.compensator`
    /// with their own model (`config.user_params`).
    pub fn new(world: W, config: SharedEnvironmentNodeConfig) -> Result<Self, NodeError> {
        let k = world.ports();
        let make_half = match config.user_params.len() {
            0 => (0..k).map(|_| config.port.half_factory()).collect(),
            n if n == k => config
                .user_params
                .iter()
                .map(|params| {
                    EnvironmentNodeConfig { params: *params, ..config.port }.half_factory()
                })
                .collect(),
            n => {
                return Err(NodeError::Config(format!(
                    "{n} users' models for a world of {k} users"
                )));
            }
        };
        Self::with_half_factories(world, config, make_half)
    }

    /// A VE whose user i runs halves built by `make_half[i]` (one factory per user).
    pub fn with_half_factories(
        world: W,
        config: SharedEnvironmentNodeConfig,
        make_half: Vec<EnvironmentHalfFactory<N>>,
    ) -> Result<Self, NodeError> {
        config.port.validate()?;
        let k = world.ports();
        if k == 0 {
            return Err(NodeError::Config("a shared VE needs a world with ports".into()));
        }
        if make_half.len() != k {
            return Err(NodeError::Config(format!(
                "{} half factories for a world of {k} users",
                make_half.len()
            )));
        }
        let ports = (0..k)
            .map(|i| DevicePort::new(i, k, &config.port, &make_half[i]))
            .collect::<Result<Vec<_>, _>>()?;
        let idle = EnvironmentTick {
            now: Duration::ZERO,
            active: false,
            x_mr: Vector::zeros(),
            v_mr: Vector::zeros(),
            x_e: Vector::zeros(),
            v_e: Vector::zeros(),
            f_e: Vector::zeros(),
        };
        Ok(Self {
            config,
            make_half,
            world,
            ports,
            user_stats: vec![SharedUserStats::default(); k],
            references: vec![(Vector::zeros(), Vector::zeros()); k],
            forces: vec![Vector::zeros(); k],
            ticks: vec![idle; k],
            next_user: 0,
            seats: vec![None; k],
            seated_at: vec![Duration::ZERO; k],
            bound: Vec::new(),
            evicted: VecDeque::with_capacity(REFUSAL_QUEUE),
            refusals: VecDeque::with_capacity(REFUSAL_QUEUE),
            unseated_dropped: 0,
        })
        .map(|mut node| {
            // Nobody has joined yet: no user's probe is in the world (a free probe would be
            // a ghost the others bump into); a session start places it.
            for i in 0..k {
                node.world.park_port(i);
            }
            node
        })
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

    /// One datagram from user `user` that arrived at node time `now`.
    pub fn handle_datagram(
        &mut self,
        now: Duration,
        user: usize,
        frame: &[u8],
    ) -> Result<(), NodeError> {
        self.port_of(user)?;
        let Self { config, make_half, world, ports, .. } = self;
        let event =
            ports[user].handle_datagram(now, frame, &config.port, &make_half[user], world)?;
        self.after(user, event);
        Ok(())
    }

    /// One decoded packet from user `user` (same checks as a datagram).
    pub fn handle_packet(
        &mut self,
        now: Duration,
        user: usize,
        packet: Packet,
    ) -> Result<(), NodeError> {
        self.port_of(user)?;
        let Self { config, make_half, world, ports, .. } = self;
        let event =
            ports[user].handle_packet(now, packet, &config.port, &make_half[user], world)?;
        self.after(user, event);
        Ok(())
    }

    fn after(&mut self, user: usize, event: PortEvent) {
        match event {
            PortEvent::Left => {
                self.world.park_port(user);
                self.user_stats[user].parked += 1;
                self.seats[user] = None;
            }
            // A new session: out of the world until its first sample places the probe.
            PortEvent::Joined => self.world.park_port(user),
            PortEvent::None => {}
        }
    }

    /// Lets `peer` only ever be user `user` (a link that is that user's, like user i's
    /// iceoryx2 service): its Hello for any user seats it there, one for another user is
    /// refused.
    pub fn bind_peer(&mut self, peer: PeerId, user: usize) {
        self.bound.retain(|(p, _)| *p != peer);
        self.bound.push((peer, user));
    }

    /// Gives up user `user`'s seat: their probe leaves the world and their port starts over.
    fn release(&mut self, user: usize) -> Result<(), NodeError> {
        let Self { make_half, world, ports, .. } = self;
        ports[user].reset(&make_half[user], world)?;
        world.park_port(user);
        self.user_stats[user].parked += 1;
        self.seats[user] = None;
        Ok(())
    }

    /// How long seat `user` has gone without a sample: since the last one, or since it was
    /// given when none came.
    fn seat_idle(&self, now: Duration, user: usize) -> Duration {
        let since_seated = now.saturating_sub(self.seated_at[user]);
        self.ports[user].silence(now).map_or(since_seated, |s| s.min(since_seated))
    }

    /// One datagram from peer `peer` (named by the host) that arrived at `now`: routed to
    /// the user it is seated as, or, for an unseated peer's Hello, seated (module docs).
    pub fn handle_datagram_from(
        &mut self,
        now: Duration,
        peer: PeerId,
        frame: &[u8],
    ) -> Result<(), NodeError> {
        if let Some(user) = self.seats.iter().position(|s| *s == Some(peer)) {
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
                return self.handle_datagram(now, user, frame);
            }
            self.release(user)?;
        }
        let packet = match decode_expecting_dof(frame, N as u8) {
            Ok(packet) => packet,
            Err(_) => {
                self.unseated_dropped += 1;
                // A device of another DOF is told why it gets no seat, in its own DOF.
                if let Ok(p) = steadyhand_transport::decode(frame)
                    && let Body::Hello { session_id, user, .. } = p.body
                {
                    self.refuse_in(peer, p.dof, session_id, user, Refusal::OtherDof);
                }
                return Ok(());
            }
        };
        let Body::Hello { session_id, user, .. } = packet.body else {
            self.unseated_dropped += 1;
            self.tell_evicted(now, peer);
            return Ok(());
        };
        match self.free_seat(now, peer, user) {
            Ok(seat) => {
                if let Some(old) = self.seats[seat]
                    && let Some(old_session) = self.ports[seat].peer()
                {
                    // Given away while its holder was silent: tell the holder if it returns.
                    if self.evicted.len() == REFUSAL_QUEUE {
                        self.evicted.pop_front();
                    }
                    self.evicted.retain(|(p, ..)| *p != old && *p != peer);
                    self.evicted.push_back((old, old_session, seat as u16, None));
                }
                self.evicted.retain(|(p, ..)| *p != peer);
                self.seats[seat] = Some(peer);
                self.seated_at[seat] = now;
                self.handle_packet(now, seat, packet)
            }
            Err(reason) => {
                self.refuse(peer, session_id, user, reason);
                Ok(())
            }
        }
    }

    /// Queues a Refused for `peer`'s session `session_id`, which asked for `user`.
    fn refuse(&mut self, peer: PeerId, session_id: u64, user: u16, reason: Refusal) {
        self.refuse_in(peer, N as u8, session_id, user, reason);
    }

    /// [`Self::refuse`] in a packet of `dof` DOF (the refused device's).
    fn refuse_in(&mut self, peer: PeerId, dof: u8, session_id: u64, user: u16, reason: Refusal) {
        let users = self.ports.len() as u16;
        let refused = Body::Refused { session_id, user, users, reason };
        let packet = Packet { dof, sequence: 0, sent_ns: 0, echo_ns: 0, body: refused };
        if self.refusals.len() == REFUSAL_QUEUE {
            self.refusals.pop_front();
        }
        self.refusals.push_back((peer, packet));
    }

    /// An evicted peer sent something: tell it its seat is gone (at most once per Hello
    /// interval, so a peer streaming samples gets a refusal, not a flood of them).
    fn tell_evicted(&mut self, now: Duration, peer: PeerId) {
        let Some(i) = self.evicted.iter().position(|(p, ..)| *p == peer) else { return };
        let (_, session_id, user, told) = self.evicted[i];
        if told.is_some_and(|t| now.saturating_sub(t) < crate::session::HELLO_INTERVAL) {
            return;
        }
        self.evicted[i].3 = Some(now);
        self.refuse(peer, session_id, user, Refusal::Taken);
    }

    /// The seat for `peer`'s Hello asking for `user`, or why there is none.
    fn free_seat(&self, now: Duration, peer: PeerId, user: u16) -> Result<usize, Refusal> {
        let k = self.ports.len();
        let free = |i: usize| {
            self.seats[i].is_none()
                || self.ports[i].peer().is_none()
                || self.seat_idle(now, i) > self.config.silence_timeout
        };
        let bound = self.bound.iter().find(|(p, _)| *p == peer).map(|(_, u)| *u);
        let i = match (bound, user) {
            (None, ANY_USER) => return (0..k).find(|&i| free(i)).ok_or(Refusal::Full),
            (Some(b), ANY_USER) => b,
            (Some(b), u) if usize::from(u) != b => {
                return Err(if usize::from(u) < k {
                    Refusal::OtherUser
                } else {
                    Refusal::NoSuchUser
                });
            }
            (_, u) => usize::from(u),
        };
        if i >= k {
            Err(Refusal::NoSuchUser)
        } else if free(i) {
            Ok(i)
        } else {
            Err(Refusal::Taken)
        }
    }

    /// The peer a packet for `to` goes to: the one seated as that user, or the refused peer;
    /// `None` for a free seat (its Hellos are for nobody).
    pub fn peer_for(&self, to: Destination) -> Option<PeerId> {
        match to {
            Destination::User(user) => self.seat(user),
            Destination::Peer(peer) => Some(peer),
        }
    }

    /// The peer seated as user `user`, if any.
    pub fn seat(&self, user: usize) -> Option<PeerId> {
        self.seats.get(user).copied().flatten()
    }

    /// Datagrams of unseated peers that were not a Hello (dropped).
    pub fn unseated_dropped(&self) -> u64 {
        self.unseated_dropped
    }

    /// One tick at node time `now` for every user (module docs); returns each user's tick, in
    /// index order. Allocates nothing.
    pub fn tick(&mut self, now: Duration) -> Result<&[EnvironmentTick<N>], NodeError> {
        let Self { config, make_half, world, ports, user_stats, references, forces, ticks, .. } =
            self;
        for (i, port) in ports.iter_mut().enumerate() {
            let silent = port.silence(now).is_some_and(|s| s > config.silence_timeout);
            if silent && port.is_active() {
                // (The seat stays the peer's until another asks for it: a peer back from a
                // short outage goes on; one that lost its seat meanwhile is told.)
                // Keep the others' world undisturbed: this user's probe leaves it, and a
                // return starts over from where their device then is.
                port.reset(&make_half[i], world)?;
                world.park_port(i);
                user_stats[i].parked += 1;
                user_stats[i].silent += 1;
            }
            match port.begin(now, &config.port, &make_half[i], world)? {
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

    /// Each user's tick from the last [`SharedEnvironmentNode::tick`].
    pub fn last_ticks(&self) -> &[EnvironmentTick<N>] {
        &self.ticks
    }

    /// The next packet to send and where it goes, if any; refusals first, then the users
    /// take turns. Where peers are seated, a packet for a user nobody holds (a free seat's
    /// Hellos) is for nobody: the host drops it.
    pub fn poll_transmit(&mut self) -> Option<(Destination, Packet)> {
        if let Some((peer, packet)) = self.refusals.pop_front() {
            return Some((Destination::Peer(peer), packet));
        }
        let k = self.ports.len();
        for j in 0..k {
            let user = (self.next_user + j) % k;
            if let Some(packet) = self.ports[user].poll_transmit() {
                self.next_user = (user + 1) % k;
                return Some((Destination::User(user), packet));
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

    /// The world, to change it between ticks.
    pub fn world_mut(&mut self) -> &mut W {
        &mut self.world
    }

    /// The configuration.
    pub fn config(&self) -> &SharedEnvironmentNodeConfig {
        &self.config
    }

    /// User `user`'s counters (steps, states, joins, Byes, peaks …).
    pub fn stats(&self, user: usize) -> Option<EnvironmentNodeStats> {
        self.ports.get(user).map(DevicePort::stats)
    }

    /// User `user`'s parking counters.
    pub fn user_stats(&self, user: usize) -> Option<SharedUserStats> {
        self.user_stats.get(user).copied()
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
