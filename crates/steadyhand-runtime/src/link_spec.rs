//! [`LinkSpec`]: what a [`Host`](crate::Host) opens — the transport, the network emulation
//! of what each seat is sent, and the keys that seal it — for one peer or for many.
//!
//! Opened, every transport is one [`PeerServer`]: a link to one peer (UDP, iceoryx2, Zenoh,
//! in-process, the app's own) is a [`LinkSet`] of one link, its peer fixed; a shared VE's
//! socket, Zenoh session or per-user iceoryx2 services serve many, and
//! [`LinkSpec::shm_users`] joins per-user services to a network endpoint. With keys a link
//! to one peer is a [`SecureLink`] and a server a [`SealedServer`]; iceoryx2 stays on this
//! machine and takes none.

use std::net::{SocketAddr, UdpSocket};

#[cfg(feature = "shm")]
use steadyhand_transport::Joined;
use steadyhand_transport::{
    Clock, EmulatorConfig, Link, LinkError, LinkSet, PeerServer, SealedServer, SecureChannel,
    SecureConfig, SecureLink, SecureServer, UdpLink, UdpServer,
};

use crate::HostError;
use crate::NodeError;

/// Which transport carries the frames.
pub enum Transport {
    /// UDP datagrams to `peer` from a socket bound to `bind`.
    Udp {
        /// Local address.
        bind: SocketAddr,
        /// The peer; datagrams from any other source are dropped and counted.
        peer: SocketAddr,
    },
    /// UDP datagrams to `peer` over a socket the caller already bound (e.g. to learn its
    /// port before starting the peer). The link sets the socket's blocking mode and read
    /// timeout ([`UdpLink::from_socket`]); a clone the caller keeps shares them.
    UdpSocket {
        /// The bound socket.
        socket: UdpSocket,
        /// The peer.
        peer: SocketAddr,
    },
    /// One UDP socket bound to `bind` for every device of a shared VE, peers by source
    /// address ([`UdpServer`]).
    UdpServer {
        /// Local address.
        bind: SocketAddr,
    },
    /// [`Transport::UdpServer`] over a socket the caller already bound.
    UdpServerSocket {
        /// The bound socket.
        socket: UdpSocket,
    },
    /// iceoryx2 shared memory on this machine, one peer (feature `shm`).
    #[cfg(feature = "shm")]
    Shm {
        /// Which end.
        role: steadyhand_transport::Side,
        /// Service name prefix both ends agree on.
        service: String,
    },
    /// A VE's iceoryx2 services, one per user: user i's device talks on `{service}/user{i}`
    /// (feature `shm`).
    #[cfg(feature = "shm")]
    ShmUsers {
        /// Service name prefix.
        service: String,
    },
    /// Zenoh publish/subscribe (feature `zenoh`): user `user` of scene `scene`
    /// (`steadyhand/{scene}/{user}/state` and `…/force`).
    #[cfg(feature = "zenoh")]
    Zenoh {
        /// Which end.
        role: steadyhand_transport::Side,
        /// Mode, endpoints, scouting, hand-off queue.
        config: steadyhand_transport::ZenohConfig,
        /// The scene's name.
        scene: String,
        /// The user's name.
        user: String,
    },
    /// A shared VE's Zenoh session, subscribed to every user of `scene` (feature `zenoh`).
    #[cfg(feature = "zenoh")]
    ZenohServer {
        /// Mode, endpoints, scouting, hand-off queue.
        config: steadyhand_transport::ZenohConfig,
        /// The scene's name.
        scene: String,
    },
    /// Any link the app built (an in-process pair, a transport of its own), to one peer.
    Custom(Box<dyn Link + Send>),
    /// Any many-peer endpoint the app built.
    CustomServer(Box<dyn PeerServer + Send>),
}

impl std::fmt::Debug for Transport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Transport::Udp { bind, peer } => write!(f, "Udp {{ bind: {bind}, peer: {peer} }}"),
            Transport::UdpSocket { peer, .. } => write!(f, "UdpSocket {{ peer: {peer} }}"),
            Transport::UdpServer { bind } => write!(f, "UdpServer {{ bind: {bind} }}"),
            Transport::UdpServerSocket { .. } => f.write_str("UdpServerSocket"),
            #[cfg(feature = "shm")]
            Transport::Shm { role, service } => write!(f, "Shm {{ {role:?}, {service} }}"),
            #[cfg(feature = "shm")]
            Transport::ShmUsers { service } => write!(f, "ShmUsers {{ {service}/user{{i}} }}"),
            #[cfg(feature = "zenoh")]
            Transport::Zenoh { role, scene, user, .. } => {
                write!(f, "Zenoh {{ {role:?}, {scene}/{user} }}")
            }
            #[cfg(feature = "zenoh")]
            Transport::ZenohServer { scene, .. } => write!(f, "ZenohServer {{ {scene}/* }}"),
            Transport::Custom(_) => f.write_str("Custom"),
            Transport::CustomServer(_) => f.write_str("CustomServer"),
        }
    }
}

impl Transport {
    /// Its name in reports and recordings.
    pub fn name(&self) -> &'static str {
        match self {
            Transport::Udp { .. }
            | Transport::UdpSocket { .. }
            | Transport::UdpServer { .. }
            | Transport::UdpServerSocket { .. } => "udp",
            #[cfg(feature = "shm")]
            Transport::Shm { .. } | Transport::ShmUsers { .. } => "shm",
            #[cfg(feature = "zenoh")]
            Transport::Zenoh { .. } | Transport::ZenohServer { .. } => "zenoh",
            Transport::Custom(_) | Transport::CustomServer(_) => "custom",
        }
    }

    /// Whether it is iceoryx2 (local, never sealed).
    fn is_shm(&self) -> bool {
        self.name() == "shm"
    }
}

/// A transport, the network emulation of what each seat is sent over it, and its keys; see
/// the module docs.
#[derive(Debug)]
pub struct LinkSpec {
    /// The transport.
    pub transport: Transport,
    /// Beside a network endpoint of a VE, one iceoryx2 service per user as well
    /// (`{prefix}/user{i}`, feature `shm`): devices may come over either.
    pub shm_users: Option<String>,
    /// Delay, jitter, loss and duplication of what each seat is sent: one per seat (a VE's
    /// user i's τ2ᵢ), one for every seat alike, or none (no emulation).
    pub emulators: Vec<EmulatorConfig>,
    /// Seal every frame on the network ([`SecureLink`] to one peer, [`SealedServer`] for
    /// many): UDP, Zenoh (end to end, on top of Zenoh's own transport) and custom links;
    /// iceoryx2 stays on this machine and is not authenticated.
    pub security: Option<SecureConfig>,
}

/// What a [`LinkSpec`] opens to: the endpoint and each seat's emulation.
pub(crate) struct Opened<S: ?Sized> {
    pub(crate) network: Box<S>,
    pub(crate) emulators: Vec<EmulatorConfig>,
    pub(crate) transport: &'static str,
    /// [`LinkSpec::security_name`].
    pub(crate) security: &'static str,
}

impl LinkSpec {
    /// `transport`, no emulation, no keys.
    pub fn new(transport: Transport) -> Self {
        Self { transport, shm_users: None, emulators: Vec::new(), security: None }
    }

    /// UDP from `bind` to `peer`, every datagram sealed and authenticated by a channel of
    /// `security` (a device initiates to its VE's key; a VE answers the devices it lets in),
    /// no emulation.
    pub fn udp(bind: SocketAddr, peer: SocketAddr, security: SecureConfig) -> Self {
        Self::new(Transport::Udp { bind, peer }).with_security(security)
    }

    /// Clear-text UDP from `bind` to `peer`, no emulation: for debugging only, since anyone
    /// who can send from the peer's address can then push the device (the CLI's
    /// `--insecure`).
    pub fn udp_insecure(bind: SocketAddr, peer: SocketAddr) -> Self {
        Self::new(Transport::Udp { bind, peer })
    }

    /// iceoryx2 shared memory for `role` on the services under `service`, no emulation (and
    /// no keys: the link stays on this machine).
    #[cfg(feature = "shm")]
    pub fn shm(role: steadyhand_transport::Side, service: &str) -> Self {
        Self::new(Transport::Shm { role, service: service.into() })
    }

    /// An app's own link, no emulation.
    pub fn custom(link: Box<dyn Link + Send>) -> Self {
        Self::new(Transport::Custom(link))
    }

    /// The same transport with every frame sealed by a channel of `security`.
    pub fn with_security(mut self, security: SecureConfig) -> Self {
        self.security = Some(security);
        self
    }

    /// The same transport with `emulator` applied to what every seat is sent.
    pub fn with_emulator(mut self, emulator: EmulatorConfig) -> Self {
        self.emulators = vec![emulator];
        self
    }

    /// The same transport with `emulators[i]` applied to what seat i is sent.
    pub fn with_emulators(mut self, emulators: Vec<EmulatorConfig>) -> Self {
        self.emulators = emulators;
        self
    }

    /// How the frames will be protected, as reports and recordings name it: `authenticated`
    /// (sealed), `local` (iceoryx2), `insecure` (clear text on a network), `custom` (an app's
    /// own link, as the app protects it).
    pub fn security_name(&self) -> &'static str {
        match (&self.security, self.transport.name()) {
            (Some(_), _) => "authenticated",
            (None, "shm") => "local",
            (None, "custom") => "custom",
            (None, _) => "insecure",
        }
    }

    /// Each of `seats` seats' emulation.
    fn seat_emulators(&self, seats: usize) -> Result<Vec<EmulatorConfig>, HostError> {
        let configs = match self.emulators.len() {
            0 => vec![EmulatorConfig::default(); seats],
            1 => vec![self.emulators[0].clone(); seats],
            n if n == seats => self.emulators.clone(),
            n => return Err(config(format!("{n} emulators for {seats} seats"))),
        };
        for c in &configs {
            c.validate()?;
        }
        Ok(configs)
    }

    /// Opens the endpoint for a node of `seats` seats; one that may move to another thread
    /// (over iceoryx2 the thread-safe `ipc_threadsafe` ports), what [`Host::new`] runs over.
    /// The keyed channels' timers (handshake retries, re-handshakes) read `clock`, the host's.
    ///
    /// [`Host::new`]: crate::Host::new
    pub(crate) fn open<C: Clock + Clone + Send + 'static>(
        self,
        seats: usize,
        clock: &C,
    ) -> Result<Opened<dyn PeerServer + Send>, HostError> {
        let emulators = self.seat_emulators(seats)?;
        let (transport, security) = (self.transport.name(), self.security_name());
        let network = self.endpoint(seats, clock)?;
        Ok(Opened { network, emulators, transport, security })
    }

    /// Opens the endpoint for a node of `seats` seats that stays on this thread: over
    /// iceoryx2 its ports are the plain `ipc` service's, which take no locks (a round trip
    /// about a microsecond shorter, docs/BENCHMARKS.md) and cannot move to another thread;
    /// every other transport is the one [`LinkSpec::open`] opens. What [`Host::new_local`]
    /// runs over.
    ///
    /// [`Host::new_local`]: crate::Host::new_local
    pub(crate) fn open_local<C: Clock + Clone + Send + 'static>(
        self,
        seats: usize,
        clock: &C,
    ) -> Result<Opened<dyn PeerServer>, HostError> {
        let emulators = self.seat_emulators(seats)?;
        let (transport, security) = (self.transport.name(), self.security_name());
        #[cfg(feature = "shm")]
        if let Transport::Shm { role, service } = &self.transport {
            refuse_keys_over_shm(&self.security)?;
            let link = steadyhand_transport::ShmLink::open(*role, service)
                .map_err(|e| shm_open_error(service, e))?;
            let network: Box<dyn PeerServer> = Box::new(LinkSet::one(link, "shm"));
            return Ok(Opened { network, emulators, transport, security });
        }
        let network: Box<dyn PeerServer> = self.endpoint(seats, clock)?;
        Ok(Opened { network, emulators, transport, security })
    }

    /// The transport as one endpoint, sealed if there are keys, with the per-user iceoryx2
    /// services joined to it.
    fn endpoint<C: Clock + Clone + Send + 'static>(
        self,
        seats: usize,
        clock: &C,
    ) -> Result<Box<dyn PeerServer + Send>, HostError> {
        let LinkSpec { transport, shm_users, security, .. } = self;
        if transport.is_shm() {
            refuse_keys_over_shm(&security)?;
        }
        let k = seats.max(1);
        let network: Box<dyn PeerServer + Send> = match transport {
            Transport::Udp { bind, peer } => {
                let link = UdpLink::bind(bind, peer).map_err(|e| match e {
                    // Names the address and what is wrong with it already.
                    LinkError::InvalidPeer { .. } => HostError::Link(e),
                    e => HostError::Open { what: format!("cannot bind UDP {bind}"), source: e },
                })?;
                one_peer(link, "udp", security, clock)?
            }
            Transport::UdpSocket { socket, peer } => {
                let link = UdpLink::from_socket(socket, peer).map_err(|e| match e {
                    LinkError::InvalidPeer { .. } => HostError::Link(e),
                    e => HostError::Open { what: "cannot use the UDP socket".into(), source: e },
                })?;
                one_peer(link, "udp", security, clock)?
            }
            Transport::UdpServer { bind } => {
                let server = UdpServer::bind(bind, 64 * k).map_err(|e| HostError::Open {
                    what: format!("cannot bind UDP {bind}"),
                    source: e,
                })?;
                many_peers(server, k, security, clock)?
            }
            Transport::UdpServerSocket { socket } => {
                let server = UdpServer::from_socket(socket, 64 * k).map_err(|e| {
                    HostError::Open { what: "cannot use the UDP socket".into(), source: e }
                })?;
                many_peers(server, k, security, clock)?
            }
            #[cfg(feature = "shm")]
            Transport::Shm { role, service } => {
                let link = steadyhand_transport::ShmLinkThreadsafe::with_config(
                    role,
                    &steadyhand_transport::ShmConfig::new(&service),
                )
                .map_err(|e| shm_open_error(&service, e))?;
                Box::new(LinkSet::one(link, "shm"))
            }
            #[cfg(feature = "shm")]
            Transport::ShmUsers { service } => Box::new(shm_users_links(&service, k)?),
            #[cfg(feature = "zenoh")]
            Transport::Zenoh { role, config, scene, user } => {
                let link = steadyhand_transport::ZenohLink::open(&config, role, &scene, &user)
                    .map_err(|e| HostError::Open {
                        what: format!("cannot open Zenoh for {scene}/{user}"),
                        source: e,
                    })?;
                one_peer(link, "zenoh", security, clock)?
            }
            #[cfg(feature = "zenoh")]
            Transport::ZenohServer { config, scene } => {
                // Room for every user several times over (devices restarted under new names).
                let server = steadyhand_transport::ZenohServer::open(&config, &scene, 8 * k)
                    .map_err(|e| HostError::Open {
                        what: format!("cannot open Zenoh for {scene}/*"),
                        source: e,
                    })?;
                many_peers(server, k, security, clock)?
            }
            Transport::Custom(link) => one_peer(link, "custom", security, clock)?,
            Transport::CustomServer(server) => many_peers(server, k, security, clock)?,
        };
        match shm_users {
            None => Ok(network),
            Some(prefix) => join_shm_users(network, &prefix, k),
        }
    }
}

fn config(message: String) -> HostError {
    HostError::Node(NodeError::Config(message))
}

/// `link` to one fixed peer, sealed by a channel of `security` (timed by `clock`) if there
/// is one.
fn one_peer<L: Link + Send + 'static, C: Clock + Clone + Send + 'static>(
    link: L,
    transport: &'static str,
    security: Option<SecureConfig>,
    clock: &C,
) -> Result<Box<dyn PeerServer + Send>, HostError> {
    Ok(match security {
        Some(security) => {
            let channel = SecureChannel::new(security).map_err(|e| config(e.to_string()))?;
            let sealed = SecureLink::with_clock(link, channel, clock.clone());
            Box::new(LinkSet::one(sealed, transport))
        }
        None => Box::new(LinkSet::one(link, transport)),
    })
}

/// `server` for `users` users, sealed by a [`SecureServer`] of `security` (timed by
/// `clock`) if there is one (room for every user twice over: a device restarted at a new
/// port).
fn many_peers<S: PeerServer + Send + 'static, C: Clock + Clone + Send + 'static>(
    server: S,
    users: usize,
    security: Option<SecureConfig>,
    clock: &C,
) -> Result<Box<dyn PeerServer + Send>, HostError> {
    Ok(match security {
        Some(security) => {
            let secure =
                SecureServer::new(security, 2 * users + 2).map_err(|e| config(e.to_string()))?;
            Box::new(SealedServer::with_clock(server, secure, clock.clone()))
        }
        None => Box::new(server),
    })
}

/// Keys with iceoryx2 are a mistake to say, not to ignore.
fn refuse_keys_over_shm(security: &Option<SecureConfig>) -> Result<(), HostError> {
    match security {
        Some(_) => Err(config(
            "iceoryx2 stays on this machine and is not authenticated: it takes no keys".into(),
        )),
        None => Ok(()),
    }
}

/// The error of an iceoryx2 service that did not open.
#[cfg(feature = "shm")]
fn shm_open_error(service: &str, source: LinkError) -> HostError {
    HostError::Open { what: format!("cannot open iceoryx2 service {service}"), source }
}

/// A VE's per-user iceoryx2 links: user i's on `{prefix}/user{i}`.
#[cfg(feature = "shm")]
fn shm_users_links(
    prefix: &str,
    users: usize,
) -> Result<LinkSet<steadyhand_transport::ShmLinkThreadsafe>, HostError> {
    let links = (0..users)
        .map(|i| {
            let service = format!("{prefix}/user{i}");
            steadyhand_transport::ShmLinkThreadsafe::with_config(
                steadyhand_transport::Side::Environment,
                &steadyhand_transport::ShmConfig::new(&service),
            )
            .map_err(|e| shm_open_error(&service, e))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(LinkSet::new(links, "shm"))
}

/// `network` with one iceoryx2 service per user beside it.
#[cfg(feature = "shm")]
fn join_shm_users(
    network: Box<dyn PeerServer + Send>,
    prefix: &str,
    users: usize,
) -> Result<Box<dyn PeerServer + Send>, HostError> {
    Ok(Box::new(Joined::new(network, shm_users_links(prefix, users)?)))
}

#[cfg(not(feature = "shm"))]
fn join_shm_users(
    _network: Box<dyn PeerServer + Send>,
    _prefix: &str,
    _users: usize,
) -> Result<Box<dyn PeerServer + Send>, HostError> {
    Err(config("iceoryx2 needs the `shm` feature of steadyhand-runtime".into()))
}
