//! [`LinkOptions`]: a node's link options as plain data — the transport and its addresses, the
//! network emulation of what the node sends, its keys — as the command line's flags and the
//! Python nodes' keyword arguments say them, with one set of defaults, checked in one place
//! ([`LinkOptions::link_spec`]) with typed errors ([`OptionsError`]) that name the option they
//! are about ([`Field`]) in nobody's words: the command line says them with its flags, Python
//! with its argument names ([`OptionsError::describe`]).
//!
//! The defaults are the command line's: UDP, a VE bound to 127.0.0.1:7700 answering a device
//! at 127.0.0.1:7701 and the reverse, iceoryx2 services under `steadyhand`, Zenoh in peer mode
//! on loopback in scene `default`, and what a node sends delayed as its scenario says (a
//! device by the scenario's τ1, a VE by its τ2; a shared VE each user's by that user's τ2ᵢ),
//! with no jitter or loss, seed 1, sealed by the keys given.

use std::net::{SocketAddr, UdpSocket};

use steadyhand_core::{DelayProfile, Scenario};
use steadyhand_transport::keys::{KeyError, KeyField, KeyOptions, Protection};
use steadyhand_transport::{EmulatorConfig, EmulatorConfigError, SecureConfig, Side};

use crate::link_spec::{LinkSpec, Transport};

/// Which transport a node's options name.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TransportKind {
    /// UDP datagrams.
    #[default]
    Udp,
    /// iceoryx2 shared memory, on this machine.
    Shm,
    /// Zenoh publish/subscribe, across sites (feature `zenoh`).
    Zenoh,
}

impl TransportKind {
    /// Its name on the command line, in Python and in reports.
    pub fn name(self) -> &'static str {
        match self {
            TransportKind::Udp => "udp",
            TransportKind::Shm => "shm",
            TransportKind::Zenoh => "zenoh",
        }
    }
}

impl std::str::FromStr for TransportKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "udp" => Ok(TransportKind::Udp),
            "shm" => Ok(TransportKind::Shm),
            "zenoh" => Ok(TransportKind::Zenoh),
            other => Err(format!("unknown transport `{other}` (udp, shm or zenoh)")),
        }
    }
}

/// A Zenoh session's mode.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum ZenohSessionMode {
    /// Talks to other peers and routers directly.
    #[default]
    Peer,
    /// Talks to the one router or peer it connects to.
    Client,
}

impl std::str::FromStr for ZenohSessionMode {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "peer" => Ok(ZenohSessionMode::Peer),
            "client" => Ok(ZenohSessionMode::Client),
            other => Err(format!("unknown mode `{other}` (peer or client)")),
        }
    }
}

/// The Zenoh options of a node.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ZenohOptions {
    /// Peer or client.
    pub mode: ZenohSessionMode,
    /// Endpoints to connect to (`tcp/127.0.0.1:7447`); with neither these nor `listen`, a
    /// device connects to the loopback default and a VE listens there.
    pub connect: Vec<String>,
    /// Endpoints to listen on.
    pub listen: Vec<String>,
    /// Multicast scouting (discovery on the local network).
    pub scouting: bool,
    /// The scene's name in key expressions (`steadyhand/{scene}/{user}/…`).
    pub scene: String,
    /// This user's name (default `user{I}` for user I of a shared scene, else `user0`).
    pub user: Option<String>,
}

impl Default for ZenohOptions {
    fn default() -> Self {
        Self {
            mode: ZenohSessionMode::Peer,
            connect: Vec::new(),
            listen: Vec::new(),
            scouting: false,
            scene: "default".to_owned(),
            user: None,
        }
    }
}

/// How what a node sends is delayed, jittered and lost (its network emulator).
#[derive(Debug, Clone, PartialEq)]
pub struct EmulationOptions {
    /// A constant one-way delay (s) instead of the scenario's.
    pub delay: Option<f64>,
    /// The scenario whose delays apply instead of the node's own (a device's τ1, a VE's τ2).
    pub profile: Option<Scenario>,
    /// Extra delay uniform in [0, jitter] s (may reorder).
    pub jitter: f64,
    /// Probability that a packet is lost.
    pub loss: f64,
    /// Seed of the random generator.
    pub seed: u64,
}

impl Default for EmulationOptions {
    fn default() -> Self {
        Self { delay: None, profile: None, jitter: 0.0, loss: 0.0, seed: 1 }
    }
}

/// A node's link options; see the module docs.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LinkOptions {
    /// The transport.
    pub transport: TransportKind,
    /// Local UDP address (default by side: module docs).
    pub bind: Option<SocketAddr>,
    /// The peer's UDP address (a VE of one user, a device); a shared VE serves any.
    pub peer: Option<SocketAddr>,
    /// iceoryx2 service name prefix, `steadyhand` unless given.
    pub service: Option<String>,
    /// A shared VE: one iceoryx2 service per user beside its network endpoint as well.
    pub with_shm: bool,
    /// Zenoh's options.
    pub zenoh: ZenohOptions,
    /// What is done to what the node sends.
    pub emulation: EmulationOptions,
    /// Keys.
    pub keys: KeyOptions,
}

/// Which option an [`OptionsError`] is about. [`Field::name`] is the plain name, the
/// Python argument's; the command line's flag is `--` and the name with `-` for `_`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Field {
    /// [`LinkOptions::transport`].
    Transport,
    /// [`LinkOptions::bind`].
    Bind,
    /// [`LinkOptions::peer`].
    Peer,
    /// [`LinkOptions::service`].
    Service,
    /// [`LinkOptions::with_shm`].
    WithShm,
    /// [`ZenohOptions::mode`].
    ZenohMode,
    /// [`ZenohOptions::connect`].
    ZenohConnect,
    /// [`ZenohOptions::listen`].
    ZenohListen,
    /// [`ZenohOptions::scene`].
    ZenohScene,
    /// [`ZenohOptions::user`].
    ZenohUser,
    /// [`EmulationOptions::delay`].
    Delay,
    /// [`EmulationOptions::profile`].
    Profile,
    /// [`EmulationOptions::jitter`].
    Jitter,
    /// [`EmulationOptions::loss`].
    Loss,
    /// [`EmulationOptions::seed`].
    Seed,
    /// A key option.
    Keys(KeyField),
}

impl Field {
    /// The plain name (Python's argument).
    pub fn name(self) -> &'static str {
        match self {
            Field::Transport => "transport",
            Field::Bind => "bind",
            Field::Peer => "peer",
            Field::Service => "service",
            Field::WithShm => "with_shm",
            Field::ZenohMode => "zenoh_mode",
            Field::ZenohConnect => "zenoh_connect",
            Field::ZenohListen => "zenoh_listen",
            Field::ZenohScene => "zenoh_scene",
            Field::ZenohUser => "zenoh_user",
            Field::Delay => "delay",
            Field::Profile => "profile",
            Field::Jitter => "jitter",
            Field::Loss => "loss",
            Field::Seed => "seed",
            Field::Keys(key) => key.name(),
        }
    }
}

/// What is wrong with an option.
#[derive(Debug, Clone, PartialEq)]
enum Problem {
    /// The key options' own error.
    Keys(KeyError),
    /// The option's value, and why it is refused (naming no option).
    Invalid(String),
    /// A delay and a profile both given.
    DelayWithProfile,
}

/// Why a node's link options cannot work: [`OptionsError::field`] names the option,
/// [`OptionsError::describe`] says it in the caller's names. `Display` uses the plain
/// names ([`Field::name`]).
#[derive(Debug, Clone, PartialEq)]
pub struct OptionsError {
    field: Field,
    problem: Problem,
}

impl OptionsError {
    fn invalid(field: Field, reason: impl std::fmt::Display) -> Self {
        Self { field, problem: Problem::Invalid(reason.to_string()) }
    }

    /// The option the error is about.
    pub fn field(&self) -> Field {
        self.field
    }

    /// The message, naming each option with `name` (the command line's `--peer-key`,
    /// Python's `peer_key=`) and the way to make a key pair with `keygen`.
    pub fn describe(&self, name: &dyn Fn(Field) -> &'static str, keygen: &str) -> String {
        match &self.problem {
            Problem::Keys(e) => e.describe(&|k| name(Field::Keys(k)), keygen),
            Problem::Invalid(reason) => format!("{}: {reason}", name(self.field)),
            Problem::DelayWithProfile => {
                format!("give {} or {}, not both", name(Field::Delay), name(Field::Profile))
            }
        }
    }
}

impl std::fmt::Display for OptionsError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.describe(&|field| field.name(), "keygen"))
    }
}

impl std::error::Error for OptionsError {}

impl From<KeyError> for OptionsError {
    fn from(e: KeyError) -> Self {
        Self { field: Field::Keys(e.field()), problem: Problem::Keys(e) }
    }
}

/// What a node of `side` and `scenario` opens: one link to its peer, or — a shared scene's
/// VE — an endpoint for every user.
fn serves_users(side: Side, scenario: &Scenario) -> bool {
    side == Side::Environment && scenario.is_shared()
}

impl LinkOptions {
    /// The iceoryx2 service prefix.
    pub fn service(&self) -> &str {
        self.service.as_deref().unwrap_or("steadyhand")
    }

    /// The options of user `user`'s device of a shared scene: its own iceoryx2 service
    /// (`{service}/user{I}`) and, unless named, its Zenoh name `user{I}`.
    pub fn for_user(&self, user: u16) -> Self {
        let mut own = self.clone();
        own.service = Some(format!("{}/user{user}", self.service()));
        own.zenoh.user = Some(self.zenoh_user(Some(user)));
        own
    }

    /// The UDP address `side` binds and its peer's: as given, or the defaults (module docs).
    pub fn udp_addresses(&self, side: Side) -> (SocketAddr, SocketAddr) {
        let (bind, peer) = match side {
            Side::Environment => (([127, 0, 0, 1], 7700), ([127, 0, 0, 1], 7701)),
            Side::Device => (([127, 0, 0, 1], 7701), ([127, 0, 0, 1], 7700)),
        };
        (self.bind.unwrap_or_else(|| bind.into()), self.peer.unwrap_or_else(|| peer.into()))
    }

    /// This node's Zenoh user name: as given, else `user{I}` for user I, else `user0`.
    pub fn zenoh_user(&self, user: Option<u16>) -> String {
        match (&self.zenoh.user, user) {
            (Some(name), _) => name.clone(),
            (None, Some(i)) => format!("user{i}"),
            (None, None) => "user0".to_owned(),
        }
    }

    /// How the node's frames are protected, as reports and recordings name it.
    pub fn protection(&self) -> Protection {
        self.keys.protection(self.transport == TransportKind::Shm)
    }

    /// The secure channel of `side`: the device initiates to its VE's key, the VE answers the
    /// devices whose keys it was given; `None` on iceoryx2 and in clear text.
    pub fn security(&self, side: Side) -> Result<Option<SecureConfig>, OptionsError> {
        let local = self.transport == TransportKind::Shm;
        Ok(self.keys.security(side == Side::Device, local)?)
    }

    /// The delay profile of what `side` sends for `scenario`.
    pub fn outgoing_delay(
        &self,
        side: Side,
        scenario: &Scenario,
    ) -> Result<DelayProfile, OptionsError> {
        let e = &self.emulation;
        let from = match (e.delay, &e.profile) {
            (Some(_), Some(_)) => {
                return Err(OptionsError {
                    field: Field::Delay,
                    problem: Problem::DelayWithProfile,
                });
            }
            (Some(d), None) => {
                return DelayProfile::constant(d)
                    .map_err(|e| OptionsError::invalid(Field::Delay, e));
            }
            (None, Some(profile)) => profile,
            (None, None) => scenario,
        };
        Ok(match side {
            Side::Device => from.delays.tau1.clone(),
            Side::Environment => from.delays.tau2.clone(),
        })
    }

    /// The emulator of what `side` sends for `scenario`.
    pub fn emulator(
        &self,
        side: Side,
        scenario: &Scenario,
    ) -> Result<EmulatorConfig, OptionsError> {
        let delay = self.outgoing_delay(side, scenario)?;
        let e = &self.emulation;
        EmulatorConfig::live(delay, e.jitter, e.loss, e.seed).map_err(|err| {
            let field = match err {
                EmulatorConfigError::Delay(_) if e.delay.is_some() => Field::Delay,
                EmulatorConfigError::Delay(_) => Field::Profile,
                EmulatorConfigError::Jitter { .. } => Field::Jitter,
                EmulatorConfigError::Probability { .. } => Field::Loss,
                EmulatorConfigError::ZeroCapacity => Field::Delay,
            };
            OptionsError::invalid(field, err)
        })
    }

    /// Checks what can be checked before anything opens: the service name and the Zenoh
    /// options.
    pub fn validate(&self) -> Result<(), OptionsError> {
        let service = self.service();
        if service.is_empty() || service.chars().any(|c| c.is_whitespace() || c.is_control()) {
            return Err(OptionsError::invalid(
                Field::Service,
                format!("`{service}` is not a service name (letters, digits, `/`, `-`, `_`)"),
            ));
        }
        if self.transport == TransportKind::Zenoh {
            self.validate_zenoh()?;
        }
        Ok(())
    }

    #[cfg(feature = "zenoh")]
    fn validate_zenoh(&self) -> Result<(), OptionsError> {
        use steadyhand_transport::zenoh_link::{check_endpoint, check_name};
        let z = &self.zenoh;
        if z.mode == ZenohSessionMode::Client && z.connect.is_empty() {
            let reason = "client mode needs an endpoint to connect to";
            return Err(OptionsError::invalid(Field::ZenohConnect, reason));
        }
        for (field, endpoints) in
            [(Field::ZenohConnect, &z.connect), (Field::ZenohListen, &z.listen)]
        {
            for endpoint in endpoints {
                check_endpoint(endpoint).map_err(|e| OptionsError::invalid(field, e))?;
            }
        }
        check_name("scene", &z.scene).map_err(|e| OptionsError::invalid(Field::ZenohScene, e))?;
        if let Some(user) = &z.user {
            check_name("user", user).map_err(|e| OptionsError::invalid(Field::ZenohUser, e))?;
        }
        Ok(())
    }

    #[cfg(not(feature = "zenoh"))]
    fn validate_zenoh(&self) -> Result<(), OptionsError> {
        Err(OptionsError::invalid(
            Field::Transport,
            "zenoh: this steadyhand was built without Zenoh (cargo feature `zenoh`)",
        ))
    }

    /// The Zenoh transport of `side`: a shared scene's VE subscribes to every user of the
    /// scene; otherwise user [`LinkOptions::zenoh_user`] of it.
    #[cfg(feature = "zenoh")]
    fn zenoh_transport(&self, side: Side, serves_users: bool) -> Transport {
        use steadyhand_transport::{ZenohConfig, ZenohMode};
        let z = &self.zenoh;
        let config = ZenohConfig {
            mode: match z.mode {
                ZenohSessionMode::Peer => ZenohMode::Peer,
                ZenohSessionMode::Client => ZenohMode::Client,
            },
            connect: z.connect.clone(),
            listen: z.listen.clone(),
            multicast_scouting: z.scouting,
            ..ZenohConfig::default()
        }
        .or_loopback(side);
        let scene = z.scene.clone();
        if serves_users {
            Transport::ZenohServer { config, scene }
        } else {
            Transport::Zenoh { role: side, config, scene, user: self.zenoh_user(None) }
        }
    }

    /// The link `side` opens for `scenario` (module docs): the transport — over UDP on
    /// `udp` if given (a socket the caller bound), else bound to [`LinkOptions::bind`] —, the
    /// emulator of what it sends (a shared VE's user i: their own τ2ᵢ and their own random
    /// stream, seed + i) and the secure channel.
    pub fn link_spec(
        &self,
        side: Side,
        scenario: &Scenario,
        udp: Option<UdpSocket>,
    ) -> Result<LinkSpec, OptionsError> {
        self.validate()?;
        let users = serves_users(side, scenario);
        let emulators = if users {
            let each =
                scenario.user_scenarios().map_err(|e| OptionsError::invalid(Field::Profile, e))?;
            each.iter()
                .enumerate()
                .map(|(i, user)| {
                    let e = self.emulator(side, user)?;
                    Ok(EmulatorConfig { seed: e.seed.wrapping_add(i as u64), ..e })
                })
                .collect::<Result<Vec<_>, OptionsError>>()?
        } else {
            vec![self.emulator(side, scenario)?]
        };
        let transport = match (self.transport, users) {
            (TransportKind::Udp, false) => {
                let (bind, peer) = self.udp_addresses(side);
                match udp {
                    Some(socket) => Transport::UdpSocket { socket, peer },
                    None => Transport::Udp { bind, peer },
                }
            }
            (TransportKind::Udp, true) => match udp {
                Some(socket) => Transport::UdpServerSocket { socket },
                None => Transport::UdpServer { bind: self.udp_addresses(side).0 },
            },
            #[cfg(feature = "shm")]
            (TransportKind::Shm, false) => {
                Transport::Shm { role: side, service: self.service().to_owned() }
            }
            #[cfg(feature = "shm")]
            (TransportKind::Shm, true) => {
                Transport::ShmUsers { service: self.service().to_owned() }
            }
            #[cfg(not(feature = "shm"))]
            (TransportKind::Shm, _) => {
                let reason =
                    "shm: this steadyhand was built without iceoryx2 (cargo feature `shm`)";
                return Err(OptionsError::invalid(Field::Transport, reason));
            }
            #[cfg(feature = "zenoh")]
            (TransportKind::Zenoh, users) => self.zenoh_transport(side, users),
            #[cfg(not(feature = "zenoh"))]
            (TransportKind::Zenoh, _) => unreachable!("validate refuses Zenoh without the feature"),
        };
        let shm_users = (users && self.with_shm && self.transport != TransportKind::Shm)
            .then(|| self.service().to_owned());
        Ok(LinkSpec { transport, shm_users, emulators, security: self.security(side)? })
    }

    /// The session metadata of a recording made by a node of `side` (`device`, `ve`): the
    /// scenario, compensator and rate, and this link's transport, outgoing delay, loss,
    /// jitter and protection, as every recording of a live node holds them.
    #[cfg(feature = "record")]
    pub fn session_info(
        &self,
        side: Side,
        scenario: &Scenario,
        compensator: steadyhand_core::CompensatorKind,
        rate_hz: f64,
    ) -> Result<steadyhand_record::SessionInfo, Box<dyn std::error::Error>> {
        let role = match side {
            Side::Device => "device",
            Side::Environment => "ve",
        };
        let e = &self.emulation;
        let mut info = steadyhand_record::SessionInfo::live(
            role,
            scenario,
            compensator,
            rate_hz,
            Some(e.seed),
        )?;
        let delay = serde_json::to_string(&self.outgoing_delay(side, scenario)?)?;
        for (k, v) in [
            ("transport", self.transport.name().to_owned()),
            ("outgoing_delay", delay),
            ("loss", e.loss.to_string()),
            ("jitter", e.jitter.to_string()),
            // How the session's datagrams were protected; `/link` counts the handshakes.
            ("security", self.protection().name().to_owned()),
        ] {
            info.extra.insert(k.to_owned(), v);
        }
        Ok(info)
    }
}
