//! The host of a shared VE: a [`SharedEnvironmentNode`] driven over one network endpoint for
//! every user — a UDP socket ([`UdpServer`], peers by source address) or any other
//! [`PeerServer`] (a Zenoh session subscribed to the scene's every user,
//! `steadyhand_transport::ZenohServer`) — and/or one iceoryx2 link per user (service
//! `{prefix}/user{i}`, feature `shm`), with each user's outgoing frames emulated on their own
//! link (τ2ᵢ) — per-peer delay emulation stays on each side's own link, as for one user.
//!
//! With [`SharedLinks::security`] every network frame is sealed: a [`SecureServer`] keeps one
//! Noise channel per peer (device address, Zenoh user), answering the authorised device keys;
//! only what opens reaches the node, and each user's frames are sealed for the peer seated
//! there as they leave that user's emulator. iceoryx2 stays local and clear.
//!
//! Per [`SharedHost::step`] at node time `now`:
//! 1. every waiting frame (at most [`MAX_DRAIN`] per link, and per user on the UDP socket) is
//!    handed to the node with the peer it came from (on a secure network endpoint: every
//!    frame that opens; handshake answers go straight back);
//! 2. the node ticks every user and the world once;
//! 3. everything the node transmits goes to the peer seated as its user (through that user's
//!    emulator) or, for a refusal, straight to the peer that asked; packets for a free seat
//!    are for nobody and dropped;
//! 4. with a recording ([`SharedHost::record`]): every frame received and sent (on
//!    `/packets/rx`, `/packets/tx`), each active user's tick under `/users/{i}/`, the loop
//!    timing, every [`LINK_EVERY_TICKS`](crate::recording::LINK_EVERY_TICKS) ticks each user's
//!    counters, and every [`SCENE_EVERY`](steadyhand_record::shared::SCENE_EVERY) ticks the
//!    world's scene (its bodies, then every probe).

use std::net::{SocketAddr, UdpSocket};
use std::ops::ControlFlow;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use steadyhand_core::World;
use steadyhand_transport::{
    Emulated, EmulatorConfig, EmulatorStats, EndpointStats, Link, LinkError, LinkStats,
    MAX_FRAME_LEN, MAX_PACKET_LEN, PeerServer, SealingLink, SecureConfig, SecureServer,
    SharedChannel, UdpServer, encode,
};

use crate::NodeError;
use crate::environment_node::EnvironmentTick;
use crate::host::{DRAIN_MARGIN, HostError, MAX_DRAIN};
use crate::pacer::{LoopSummary, Pacer};
#[cfg(feature = "record")]
use crate::recording::{NodeRecorder, RecordingReport};
use crate::shared_node::{Destination, PeerId, SharedEnvironmentNode};

/// Peer ids from this one on name the iceoryx2 links (user i's link is `SHM_PEER + i`); those
/// below name the network endpoint's peers (it counts them up from 0, never near this).
const SHM_PEER: u64 = 1 << 63;

/// How a shared VE reaches its users.
#[derive(Debug, Default)]
pub struct SharedLinks {
    /// One UDP socket for every user (seated by source address), bound by the caller.
    pub udp: Option<UdpSocket>,
    /// Another network endpoint for every user, instead of `udp` (a `ZenohServer`).
    pub network: Option<Box<dyn PeerServer>>,
    /// iceoryx2: user i's device talks on service `{prefix}/user{i}` (feature `shm`).
    pub shm: Option<String>,
    /// Emulation of what the VE sends to user i (τ2ᵢ, loss, jitter): one per user, or empty
    /// for none.
    pub emulators: Vec<EmulatorConfig>,
    /// Seal every network frame (a responder's configuration: the authorised device keys);
    /// `None` is clear text.
    pub security: Option<SecureConfig>,
}

/// What a finished shared host reports, per user.
#[derive(Debug, Clone)]
pub struct SharedHostReport {
    /// Each user's receiving counters (and packets sent).
    pub endpoint: Vec<EndpointStats>,
    /// Each user's outgoing emulator: what it sent, lost, still held after the drain (the
    /// emulators of every peer the user's seat had, added up).
    pub emulator: Vec<EmulatorStats>,
    /// The network endpoint's own counters (foreign and oversize frames, refusals sent;
    /// with security, handshakes and what did not authenticate).
    pub network: Option<LinkStats>,
    /// Which network endpoint: `udp`, `zenoh`, or none.
    pub network_transport: Option<&'static str>,
    /// Send attempts that would have blocked (the frame was dropped).
    pub sends_dropped: u64,
    /// The recording, if there was one.
    #[cfg(feature = "record")]
    pub recording: Option<RecordingReport>,
}

/// One user's emulated link to the network peer seated there (sealed with that peer's
/// channel).
struct NetOut {
    peer: PeerId,
    sealer: Option<SharedChannel>,
    link: Emulated<Box<dyn Link + Send>>,
}

/// Drives a [`SharedEnvironmentNode`] over its users' links; see the module docs.
pub struct SharedHost<const N: usize, W: World<N>> {
    node: SharedEnvironmentNode<N, W>,
    network: Option<Box<dyn PeerServer>>,
    /// The UDP socket's address, when the network endpoint is one.
    udp_addr: Option<SocketAddr>,
    secure: Option<SecureServer>,
    net_out: Vec<Option<NetOut>>,
    /// Emulator counters of network out-links replaced by a new peer's (per user).
    net_retired: Vec<EmulatorStats>,
    shm: Vec<Emulated<Box<dyn Link + Send>>>,
    emulators: Vec<EmulatorConfig>,
    origin: Instant,
    rx: [u8; MAX_FRAME_LEN],
    opened: [u8; MAX_FRAME_LEN],
    tx: [u8; MAX_PACKET_LEN],
    sealed: [u8; MAX_FRAME_LEN],
    sends_dropped: u64,
    #[cfg(feature = "record")]
    recorder: Option<SharedRecording>,
}

/// A shared host's recording and whether it draws a scene.
#[cfg(feature = "record")]
struct SharedRecording {
    recorder: NodeRecorder,
    scene: bool,
    ticks: u64,
}

impl<const N: usize, W: World<N>> SharedHost<N, W> {
    /// Opens `links` for `node`'s users.
    pub fn new(node: SharedEnvironmentNode<N, W>, links: SharedLinks) -> Result<Self, HostError> {
        let k = node.users();
        let emulators = match links.emulators.len() {
            0 => vec![EmulatorConfig::default(); k],
            n if n == k => links.emulators,
            n => {
                return Err(HostError::Node(NodeError::Config(format!(
                    "{n} emulators for {k} users"
                ))));
            }
        };
        let (network, udp_addr): (Option<Box<dyn PeerServer>>, _) = match (links.udp, links.network)
        {
            (Some(_), Some(_)) => {
                return Err(HostError::Node(NodeError::Config(
                    "a shared VE takes one network endpoint: a UDP socket or another".into(),
                )));
            }
            (Some(socket), None) => {
                let server = UdpServer::from_socket(socket, 64 * k.max(1)).map_err(|e| {
                    HostError::Open { what: "cannot use the UDP socket".into(), source: e }
                })?;
                let addr = server.local_addr().ok();
                (Some(Box::new(server)), addr)
            }
            (None, network) => (network, None),
        };
        if network.is_none() && links.shm.is_none() {
            return Err(HostError::Node(NodeError::Config(
                "a shared VE needs a network endpoint (UDP, Zenoh) or an iceoryx2 service".into(),
            )));
        }
        let secure = match (links.security, &network) {
            (Some(config), Some(_)) => Some(
                // Room for every user twice over (a device restarted at a new port).
                SecureServer::new(config, 2 * k.max(1) + 2)
                    .map_err(|e| HostError::Node(NodeError::Config(e.to_string())))?,
            ),
            (Some(_), None) => {
                return Err(HostError::Node(NodeError::Config(
                    "keys without a network endpoint: iceoryx2 stays on this machine and is \
                     not authenticated"
                        .into(),
                )));
            }
            (None, _) => None,
        };
        let shm = match &links.shm {
            Some(prefix) => open_shm(prefix, &emulators)?,
            None => Vec::new(),
        };
        let mut node = node;
        for i in 0..shm.len() {
            // User i's service carries user i only (its emulator is user i's τ2).
            node.bind_peer(PeerId(SHM_PEER + i as u64), i);
        }
        Ok(Self {
            node,
            network,
            udp_addr,
            secure,
            net_out: (0..k).map(|_| None).collect(),
            net_retired: vec![EmulatorStats::default(); k],
            shm,
            emulators,
            origin: Instant::now(),
            rx: [0; MAX_FRAME_LEN],
            opened: [0; MAX_FRAME_LEN],
            tx: [0; MAX_PACKET_LEN],
            sealed: [0; MAX_FRAME_LEN],
            sends_dropped: 0,
            #[cfg(feature = "record")]
            recorder: None,
        })
    }

    /// Records the session to `recorder` from now on (made with
    /// [`NodeRecorder::create_shared`] for this node's users); `scene` says whether to draw
    /// the world's bodies and probes on `/scene` (a rigid world).
    #[cfg(feature = "record")]
    pub fn record(&mut self, recorder: NodeRecorder, scene: bool) {
        self.recorder = Some(SharedRecording { recorder, scene, ticks: 0 });
    }

    /// The base delay τ2ᵢ(t) (s) of what goes to user `user` now (without jitter): the
    /// emulator of their current link, else of their configuration at its start.
    #[cfg(feature = "record")]
    fn delay_now(&self, user: usize) -> f64 {
        let link = match (self.net_out[user].as_ref(), self.shm.get(user)) {
            (Some(out), _) => Some(&out.link),
            (None, Some(link)) => Some(link),
            (None, None) => None,
        };
        match link {
            Some(l) => {
                use steadyhand_transport::Clock;
                l.config().delay.at(l.clock().now().as_secs_f64())
            }
            None => self.emulators[user].delay.at(0.0),
        }
    }

    /// Time since the host was made (the node's clock).
    pub fn elapsed(&self) -> Duration {
        self.origin.elapsed()
    }

    /// The node.
    pub fn node(&self) -> &SharedEnvironmentNode<N, W> {
        &self.node
    }

    /// The node, to change its world between steps.
    pub fn node_mut(&mut self) -> &mut SharedEnvironmentNode<N, W> {
        &mut self.node
    }

    /// The UDP socket's local address, if there is one.
    pub fn udp_addr(&self) -> Option<SocketAddr> {
        self.udp_addr
    }

    fn receive(&mut self, now: Duration) -> Result<(), HostError> {
        if let Some(net) = &mut self.network {
            for _ in 0..MAX_DRAIN * self.node.users() {
                let Some((peer, n)) = net.try_recv_from(&mut self.rx).map_err(HostError::Recv)?
                else {
                    break;
                };
                let frame = match &mut self.secure {
                    Some(secure) => {
                        let opened =
                            secure.handle_datagram(now, peer, &self.rx[..n], &mut self.opened);
                        while let Some((to, datagram)) = secure.poll_transmit() {
                            // A lost answer is asked for again by the device's retries.
                            let _ = net.send_to(to, &datagram);
                        }
                        match opened {
                            Some(m) => &self.opened[..m],
                            None => continue,
                        }
                    }
                    None => &self.rx[..n],
                };
                #[cfg(feature = "record")]
                if let Some(r) = &self.recorder {
                    r.recorder.frame_received(frame);
                }
                self.node.handle_datagram_from(now, PeerId(peer), frame)?;
            }
            if let Some(secure) = &mut self.secure
                && secure.channels() > self.node.users()
            {
                secure.retain(|id| net.knows(id));
            }
        }
        for (i, link) in self.shm.iter_mut().enumerate() {
            for _ in 0..MAX_DRAIN {
                let n = match link.try_recv(&mut self.rx) {
                    Ok(Some(n)) => n,
                    Ok(None) | Err(LinkError::Disconnected) => break,
                    Err(LinkError::BufferTooSmall { .. }) => continue,
                    Err(e) => return Err(HostError::Recv(e)),
                };
                #[cfg(feature = "record")]
                if let Some(r) = &self.recorder {
                    r.recorder.frame_received(&self.rx[..n]);
                }
                self.node.handle_datagram_from(now, PeerId(SHM_PEER + i as u64), &self.rx[..n])?;
            }
        }
        Ok(())
    }

    fn transmit(&mut self) -> Result<(), HostError> {
        while let Some((to, packet)) = self.node.poll_transmit() {
            let n = encode(&packet, &mut self.tx).map_err(NodeError::from)?;
            let frame = &self.tx[..n];
            // A free seat's Hellos are for nobody.
            let Some(peer) = self.node.peer_for(to) else { continue };
            let user = match to {
                Destination::User(user) => Some(user),
                Destination::Peer(_) => None,
            };
            let sent = match (peer, user) {
                (PeerId(p), _) if p >= SHM_PEER => self.shm[(p - SHM_PEER) as usize].send(frame),
                // A user's frames go through that user's emulator (τ2ᵢ); a refusal straight.
                (peer, Some(user)) => match net_link(
                    &mut self.net_out[user],
                    &mut self.net_retired[user],
                    self.network.as_deref(),
                    self.secure.as_ref(),
                    peer,
                    &self.emulators[user],
                )? {
                    Some(link) => link.send(frame),
                    // Not authenticated (yet): nothing is sent to it.
                    None => Err(LinkError::Disconnected),
                },
                (PeerId(p), None) => match (&mut self.network, &self.secure) {
                    (Some(net), None) => net.send_to(p, frame),
                    (Some(net), Some(secure)) => match secure.sealer(p) {
                        Some(channel) => {
                            let sealed = channel
                                .lock()
                                .unwrap_or_else(std::sync::PoisonError::into_inner)
                                .seal(frame, &mut self.sealed);
                            match sealed {
                                Ok(m) => net.send_to(p, &self.sealed[..m]),
                                Err(_) => Err(LinkError::Disconnected),
                            }
                        }
                        None => Err(LinkError::Disconnected),
                    },
                    (None, _) => Ok(()),
                },
            };
            if let (Ok(()), Some(user)) = (&sent, user) {
                self.node.count_sent(user);
            }
            #[cfg(feature = "record")]
            if let (Ok(()), Some(r)) = (&sent, &self.recorder) {
                r.recorder.frame_sent(frame);
            }
            match sent {
                Ok(()) => {}
                Err(e) if e.is_transient() || matches!(e, LinkError::Disconnected) => {
                    self.sends_dropped += 1
                }
                Err(e) => return Err(HostError::Send(e)),
            }
        }
        // Frames the network out-links hold fall due between sends.
        for out in self.net_out.iter_mut().flatten() {
            out.link.poll();
        }
        Ok(())
    }

    /// One tick at node time `now`: receive, tick every user and the world, transmit (module
    /// docs). Returns each user's tick.
    pub fn step(&mut self, now: Duration) -> Result<&[EnvironmentTick<N>], HostError> {
        #[cfg(feature = "record")]
        let started = self.recorder.as_mut().map(|r| r.recorder.begin_tick(now));
        self.receive(now)?;
        self.node.tick(now)?;
        self.transmit()?;
        #[cfg(feature = "record")]
        if let Some(started) = started {
            self.record_tick(started);
        }
        Ok(self.node.last_ticks())
    }

    /// Step 4 of the module docs.
    #[cfg(feature = "record")]
    fn record_tick(&mut self, started: Instant) {
        let users = self.node.users();
        for user in 0..users {
            let tau2 = self.delay_now(user);
            let (Some(r), Some(tick)) = (&self.recorder, self.node.last_ticks().get(user)) else {
                continue;
            };
            r.recorder.user_environment_tick(user as u16, tick, tau2);
        }
        let Some(r) = self.recorder.as_mut() else { return };
        if r.scene && r.ticks % steadyhand_record::shared::SCENE_EVERY as u64 == 0 {
            let recorder = &r.recorder;
            self.node.world().body_poses(&mut |i, position, rotation| {
                let index = u16::try_from(i).unwrap_or(u16::MAX);
                recorder.scene(steadyhand_record::ScenePart::Body { index, position, rotation });
            });
            for (user, tick) in self.node.last_ticks().iter().enumerate() {
                let (x_e, _) = self.node.world().probe(user);
                let x_e = [0, 1, 2].map(|j| x_e.get(j).copied().unwrap_or(0.0));
                let present = tick.active;
                let part = steadyhand_record::ScenePart::Probe { user: user as u16, x_e, present };
                recorder.scene(part);
            }
            recorder.scene(steadyhand_record::ScenePart::End);
        }
        r.ticks += 1;
        if r.recorder.end_tick(started)
            && let Some(r) = &self.recorder
        {
            self.record_links(&r.recorder);
        }
    }

    /// Each user's link counters, on `/users/{i}/link` (the network endpoint's are
    /// everyone's).
    #[cfg(feature = "record")]
    fn record_links(&self, recorder: &NodeRecorder) {
        let link = self.network_stats().unwrap_or_default();
        for user in 0..self.node.users() {
            let (endpoint, emulator) = self.user_counters(user);
            recorder.user_link(user as u16, endpoint, link, emulator);
        }
    }

    /// The network endpoint's counters, with the secure server's (handshakes, frames that did
    /// not authenticate, handshakes refused) when it seals.
    pub fn network_stats(&self) -> Option<LinkStats> {
        let link = self.network.as_ref()?.stats();
        Some(match &self.secure {
            Some(secure) => link.sealed_by(secure.stats()),
            None => link,
        })
    }

    /// User `user`'s receiving counters and the emulator counters of every link their seat
    /// had.
    fn user_counters(&self, user: usize) -> (EndpointStats, EmulatorStats) {
        let mut e = self.net_retired[user];
        if let Some(out) = &self.net_out[user] {
            e = add_stats(e, out.link.emulator_stats());
        }
        if let Some(link) = self.shm.get(user) {
            e = add_stats(e, link.emulator_stats());
        }
        (self.node.endpoint_stats(user).unwrap_or_default(), e)
    }

    /// Runs [`SharedHost::step`] paced by `pacer` until `duration` has passed, `stop` is set,
    /// or `on_tick` breaks. `on_tick` gets the host (its node, its network counters) and every
    /// user's tick.
    pub fn run(
        &mut self,
        pacer: Pacer,
        duration: Option<Duration>,
        stop: Option<&AtomicBool>,
        mut on_tick: impl FnMut(&Self, &[EnvironmentTick<N>]) -> ControlFlow<()>,
    ) -> Result<LoopSummary, HostError> {
        let offset = self.elapsed();
        let mut failed = None;
        let summary = crate::pacer::run_with(pacer, duration, stop, |scheduled| {
            match self.step(offset + scheduled) {
                Ok(_) => on_tick(self, self.node.last_ticks()),
                Err(e) => {
                    failed = Some(e);
                    ControlFlow::Break(())
                }
            }
        });
        failed.map_or(Ok(summary), Err)
    }

    /// Ends every user's session at `now`: the Byes go out, the emulators' held frames are
    /// delivered (waiting at most the largest emulated delay plus [`DRAIN_MARGIN`]) and the
    /// recording is closed.
    pub fn finish(mut self, now: Duration) -> Result<SharedHostReport, HostError> {
        #[cfg(feature = "record")]
        if let Some(r) = &self.recorder {
            r.recorder.set_time(now);
        }
        self.node.close(now);
        let sent = self.transmit();
        let longest = self.emulators.iter().map(EmulatorConfig::max_hold).fold(0.0, f64::max);
        let limit = Duration::try_from_secs_f64(longest)
            .unwrap_or(Duration::MAX)
            .saturating_add(DRAIN_MARGIN);
        let start = Instant::now();
        let held = |h: &Self| {
            h.shm.iter().map(Emulated::held).sum::<usize>()
                + h.net_out.iter().flatten().map(|o| o.link.held()).sum::<usize>()
        };
        while held(&self) > 0 && start.elapsed() < limit {
            self.shm.iter_mut().for_each(|l| {
                l.poll();
            });
            self.net_out.iter_mut().flatten().for_each(|o| {
                o.link.poll();
            });
            std::thread::sleep(Duration::from_millis(1));
        }
        #[cfg(feature = "record")]
        let recording = match self.recorder.take() {
            Some(r) => {
                self.record_links(&r.recorder);
                let network = self.network_stats();
                let finished = r.recorder.finish(network.as_ref());
                Some(finished.map_err(|e| HostError::Record(e.to_string()))?)
            }
            None => None,
        };
        sent?;
        let (endpoint, emulator) = (0..self.node.users()).map(|i| self.user_counters(i)).unzip();
        Ok(SharedHostReport {
            endpoint,
            emulator,
            network: self.network_stats(),
            network_transport: self.network.as_ref().map(|n| n.transport()),
            sends_dropped: self.sends_dropped,
            #[cfg(feature = "record")]
            recording,
        })
    }
}

/// User `user`'s emulated link to network peer `peer`: the one it has, or a new one when the
/// seat changed hands or the peer's secure channel was made anew (the old link's counters are
/// kept in `retired`). `None` on a secure endpoint when the peer has no channel.
fn net_link<'a>(
    out: &'a mut Option<NetOut>,
    retired: &mut EmulatorStats,
    network: Option<&dyn PeerServer>,
    secure: Option<&SecureServer>,
    peer: PeerId,
    emulator: &EmulatorConfig,
) -> Result<Option<&'a mut Emulated<Box<dyn Link + Send>>>, HostError> {
    let sealer = match secure {
        Some(secure) => match secure.sealer(peer.0) {
            Some(channel) => Some(channel),
            None => return Ok(None),
        },
        None => None,
    };
    let same = |o: &NetOut| {
        o.peer == peer
            && match (&o.sealer, &sealer) {
                (Some(a), Some(b)) => std::sync::Arc::ptr_eq(a, b),
                (a, b) => a.is_none() && b.is_none(),
            }
    };
    if out.as_ref().is_none_or(|o| !same(o)) {
        if let Some(old) = out.take() {
            *retired = add_stats(*retired, old.link.emulator_stats());
        }
        let link = network
            .and_then(|n| n.link_to(peer.0))
            .ok_or(HostError::Send(LinkError::Disconnected))?;
        let link: Box<dyn Link + Send> = match &sealer {
            Some(channel) => Box::new(SealingLink::new(link, std::sync::Arc::clone(channel))),
            None => link,
        };
        *out = Some(NetOut { peer, sealer, link: Emulated::new(link, emulator.clone())? });
    }
    Ok(out.as_mut().map(|o| &mut o.link))
}

fn add_stats(a: EmulatorStats, b: EmulatorStats) -> EmulatorStats {
    EmulatorStats {
        sent: a.sent + b.sent,
        lost: a.lost + b.lost,
        duplicated: a.duplicated + b.duplicated,
        delivered: a.delivered + b.delivered,
        reordered: a.reordered + b.reordered,
        overflow_dropped: a.overflow_dropped + b.overflow_dropped,
        inner_send_errors: a.inner_send_errors + b.inner_send_errors,
        held: a.held + b.held,
        max_held: a.max_held.max(b.max_held),
    }
}

#[cfg(feature = "shm")]
fn open_shm(
    prefix: &str,
    emulators: &[EmulatorConfig],
) -> Result<Vec<Emulated<Box<dyn Link + Send>>>, HostError> {
    emulators
        .iter()
        .enumerate()
        .map(|(i, emulator)| {
            let service = format!("{prefix}/user{i}");
            let link = steadyhand_transport::ShmLinkThreadsafe::with_config(
                steadyhand_transport::ShmRole::Environment,
                &steadyhand_transport::ShmConfig::new(&service),
            )
            .map_err(|e| HostError::Open {
                what: format!("cannot open iceoryx2 service {service}"),
                source: e,
            })?;
            let link: Box<dyn Link + Send> = Box::new(link);
            Ok(Emulated::new(link, emulator.clone())?)
        })
        .collect()
}

#[cfg(not(feature = "shm"))]
fn open_shm(
    _prefix: &str,
    _emulators: &[EmulatorConfig],
) -> Result<Vec<Emulated<Box<dyn Link + Send>>>, HostError> {
    Err(HostError::Node(NodeError::Config(
        "iceoryx2 needs the `shm` feature of steadyhand-runtime".into(),
    )))
}
