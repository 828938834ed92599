//! What `serve`, `device` and `demo` share: link options, the link they give the host, and
//! the final report.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use clap::{Args, ValueEnum};
use serde::Serialize;
use steadyhand::record::SessionInfo;
use steadyhand::runtime::host::{LinkSpec, Transport as HostTransport};
use steadyhand::runtime::{Pacer, Realtime};
use steadyhand::transport::keys::{KeyOptions, Protection};
use steadyhand::transport::{EmulatorConfig, LinkStats, SecureConfig, ShmRole, Wait};
use steadyhand::{CompensatorKind, DelayProfile, Scenario};

use super::args;
use super::sim::parse_compensator;

/// Which transport carries the packets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Transport {
    /// UDP datagrams (default 127.0.0.1).
    Udp,
    /// iceoryx2 shared memory between two processes on this machine.
    Shm,
    /// Zenoh publish/subscribe, across sites (a build with `--features zenoh`).
    Zenoh,
}

/// `--zenoh-mode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ZenohModeArg {
    /// Talks to other peers and routers directly.
    Peer,
    /// Talks to the one router or peer it connects to (--zenoh-connect).
    Client,
}

/// What `--transport zenoh` says in a build without the feature.
#[cfg(not(feature = "zenoh"))]
pub const NO_ZENOH: &str = "--transport zenoh: this steadyhand was built without Zenoh; build \
                            it with `cargo build --release --features zenoh`";

/// The Zenoh end of `role`.
#[cfg(feature = "zenoh")]
fn zenoh_role(role: Role) -> steadyhand::transport::ZenohRole {
    match role {
        Role::Device => steadyhand::transport::ZenohRole::Device,
        Role::Environment => steadyhand::transport::ZenohRole::Environment,
    }
}

/// How a live node waits for datagrams (`--wait`): the runtime's [`Wait`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum WaitArg {
    /// Poll the link the whole wait: the fastest wake-up, a core busy.
    Spin,
    /// Sleep in the kernel until a datagram comes: no CPU while waiting.
    Block,
    /// Poll for 100 µs after each tick (for the answer to what it sent), then sleep.
    SpinThenBlock,
}

impl WaitArg {
    /// As the runtime takes it.
    pub fn wait(self) -> Wait {
        match self {
            WaitArg::Spin => Wait::Spin,
            WaitArg::Block => Wait::Block,
            WaitArg::SpinThenBlock => Wait::default(),
        }
    }

    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            WaitArg::Spin => "spin",
            WaitArg::Block => "block",
            WaitArg::SpinThenBlock => "spin-then-block",
        }
    }
}

/// Options of a live node.
#[derive(Debug, Clone, Args)]
pub struct LiveArgs {
    /// Transport: udp | shm | zenoh.
    #[arg(long, value_enum, default_value = "udp")]
    pub transport: Transport,
    /// Zenoh mode: peer | client (a client needs --zenoh-connect).
    #[arg(long, value_enum, default_value = "peer")]
    pub zenoh_mode: ZenohModeArg,
    /// A Zenoh endpoint to connect to (repeatable), e.g. tcp/127.0.0.1:7447. Without this or
    /// --zenoh-listen, a device connects to tcp/127.0.0.1:7447 and a VE listens there.
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh_connect: Vec<String>,
    /// A Zenoh endpoint to listen on (repeatable); none unless given (see --zenoh-connect).
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh_listen: Vec<String>,
    /// Zenoh multicast scouting (discovery on the local network); off by default.
    #[arg(long)]
    pub zenoh_scouting: bool,
    /// The scene's name in Zenoh key expressions (`steadyhand/{scene}/{user}/…`).
    #[arg(long, value_name = "NAME", default_value = "default")]
    pub zenoh_scene: String,
    /// This user's name in Zenoh key expressions: a device's own (each device of a shared
    /// scene needs its own name), a single-user VE's device's. Default `user{I}` with
    /// `--user I`, else `user0`.
    #[arg(long, value_name = "NAME")]
    pub zenoh_user: Option<String>,
    /// Local UDP address to bind (default: serve 127.0.0.1:7700, device 127.0.0.1:7701).
    #[arg(long)]
    pub bind: Option<SocketAddr>,
    /// The peer's UDP address; datagrams from any other address are dropped and counted.
    #[arg(long)]
    pub peer: Option<SocketAddr>,
    /// iceoryx2 service name prefix (both sides must agree).
    #[arg(long, default_value = "steadyhand")]
    pub service: String,
    /// Loop rate (Hz).
    #[arg(long, default_value_t = 1000.0, value_parser = args::rate)]
    pub rate: f64,
    /// Scenario (preset or TOML file): device, model, operator, VE and default delays.
    #[arg(long, default_value = "fig4")]
    pub scenario: String,
    /// Constant emulated delay of what this node sends (s); overrides the scenario's.
    #[arg(long, value_name = "S", conflicts_with = "profile", value_parser = args::one_way_delay)]
    pub delay: Option<f64>,
    /// Take this node's outgoing delay profile from another scenario (preset or TOML file):
    /// τ1 on the device, τ2 on the VE.
    #[arg(long, value_name = "SCENARIO")]
    pub profile: Option<String>,
    /// Probability that an outgoing packet is lost (Bernoulli).
    #[arg(long, default_value_t = 0.0, value_parser = args::loss)]
    pub loss: f64,
    /// Random extra delay, uniform in [0, J] seconds (may reorder packets).
    #[arg(long, value_name = "J", default_value_t = 0.0, value_parser = args::jitter)]
    pub jitter: f64,
    /// Seed of the emulator's random generator.
    #[arg(long, default_value_t = 1, value_parser = args::seed)]
    pub seed: u64,
    /// Stop after this many seconds (default: run until interrupted).
    #[arg(long, value_name = "S", value_parser = args::live_duration)]
    pub duration: Option<f64>,
    /// Compensator: none | smith | wave | tdpa | mmsp.
    #[arg(long, default_value = "mmsp", value_parser = parse_compensator)]
    pub compensator: CompensatorKind,
    /// Print the final report as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Write every tick of this node as CSV to FILE.
    #[arg(long, value_name = "FILE")]
    pub trace: Option<PathBuf>,
    /// Record the session to an MCAP file: every tick's signals, loop timing, link counters,
    /// watchdog events and the raw packets (see `steadyhand inspect`).
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// This node's private key (`steadyhand keygen --out NAME`). Every UDP datagram is sealed
    /// and authenticated (Noise IK), so UDP needs it with --peer-key, or --insecure.
    #[arg(long, value_name = "NAME")]
    pub key: Option<PathBuf>,
    /// The peer's public key: a file (`NAME.pub`) or the key in hex. A VE may take several,
    /// one per device it lets in.
    #[arg(long, value_name = "PEER.pub")]
    pub peer_key: Vec<String>,
    /// A VE's file of authorised device public keys: one hex key per line (`#` comments),
    /// added to --peer-key.
    #[arg(long, value_name = "FILE")]
    pub authorized_keys: Option<PathBuf>,
    /// A pre-shared key file (64 hex digits, mode 0600) both ends hold, mixed into the
    /// handshake.
    #[arg(long, value_name = "FILE")]
    pub psk: Option<PathBuf>,
    /// Clear-text UDP, for debugging only: nothing is sealed or authenticated, so anyone who
    /// can send from the peer's address can push the device. Every report says so.
    #[arg(long)]
    pub insecure: bool,
    /// Run the loop thread in real time: SCHED_FIFO at PRIORITY (1–99; 50 without a value),
    /// memory locked. An error if the system refuses (no silent fallback).
    #[arg(long, value_name = "PRIORITY", num_args = 0..=1, require_equals = true,
          default_missing_value = "50", value_parser = args::realtime_priority)]
    pub realtime: Option<u8>,
    /// Pin the loop thread to this CPU.
    #[arg(long, value_name = "N")]
    pub cpu: Option<usize>,
    /// How the loop waits for datagrams: spin | block | spin-then-block.
    #[arg(long, value_enum, default_value = "spin-then-block")]
    pub wait: WaitArg,
}

/// Which end of the loop a node is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The device side; sends through τ1.
    Device,
    /// The VE side; sends through τ2.
    Environment,
}

impl LiveArgs {
    /// `--realtime` and `--cpu` as the runtime takes them.
    pub fn realtime(&self) -> Realtime {
        Realtime { priority: self.realtime, cpu: self.cpu }
    }

    /// Applies `--realtime` / `--cpu` to the calling thread (the loop's), before anything is
    /// opened; the mode for the report.
    pub fn enter_realtime(&self) -> Result<String, Box<dyn std::error::Error>> {
        if self.realtime.is_some() && self.wait == WaitArg::Spin {
            // The kernel stops SCHED_FIFO threads that use more than 95 % of a second
            // (`sched_rt_runtime_us`), for 50 ms at a time: a haptic loop must never be.
            return Err("--wait spin with --realtime: a real-time loop that never sleeps is \
                        throttled by the kernel for 50 ms at a time; use --wait \
                        spin-then-block or block"
                .into());
        }
        Ok(self.realtime().apply()?.to_string())
    }

    /// The loop's pacer at `--rate`, spinning as a `--realtime` loop should.
    pub fn pacer(&self) -> Result<Pacer, Box<dyn std::error::Error>> {
        let pacer = Pacer::new(self.rate)?;
        let window = self.realtime().spin_window(pacer.period());
        Ok(pacer.with_spin_window(window))
    }

    /// The scenario, with `--rate` setting its step (a shared one too).
    pub fn load_scenario(&self) -> Result<Scenario, Box<dyn std::error::Error>> {
        let mut s = super::load_scenario(&self.scenario)?;
        s.dt = 1.0 / self.rate;
        Ok(s)
    }

    /// The delay profile of what `role` sends.
    pub fn outgoing_delay(
        &self,
        role: Role,
        scenario: &Scenario,
    ) -> Result<DelayProfile, Box<dyn std::error::Error>> {
        let from = match &self.profile {
            Some(p) => super::load_scenario(p)?,
            None => scenario.clone(),
        };
        let profile = match (self.delay, role) {
            (Some(d), _) => DelayProfile::constant(d)?,
            (None, Role::Device) => from.delays.tau1,
            (None, Role::Environment) => from.delays.tau2,
        };
        Ok(profile)
    }

    /// The session metadata of a recording made by this node (`role` is `device` or `ve`).
    pub fn session_info(
        &self,
        role: &str,
        scenario: &Scenario,
    ) -> Result<SessionInfo, Box<dyn std::error::Error>> {
        let mut info =
            SessionInfo::live(role, scenario, self.compensator, self.rate, Some(self.seed))?;
        let direction = if role == "device" { Role::Device } else { Role::Environment };
        let delay = serde_json::to_string(&self.outgoing_delay(direction, scenario)?)?;
        let transport = self.transport_name();
        for (k, v) in [
            ("transport", transport.to_owned()),
            ("outgoing_delay", delay),
            ("loss", self.loss.to_string()),
            ("jitter", self.jitter.to_string()),
            // How the session's datagrams were protected; `/link` counts the handshakes.
            ("security", self.protection().name().to_owned()),
        ] {
            info.extra.insert(k.to_owned(), v);
        }
        Ok(info)
    }

    /// The emulator settings for `role`.
    pub fn emulator(
        &self,
        role: Role,
        scenario: &Scenario,
    ) -> Result<EmulatorConfig, Box<dyn std::error::Error>> {
        let delay = self.outgoing_delay(role, scenario)?;
        Ok(EmulatorConfig::live(delay, self.jitter, self.loss, self.seed)?)
    }

    /// The key options as the transport crate takes them.
    fn key_options(&self) -> KeyOptions {
        KeyOptions {
            key: self.key.clone(),
            peer_keys: self.peer_key.clone(),
            authorized_keys: self.authorized_keys.clone(),
            psk: self.psk.clone(),
            insecure: self.insecure,
        }
    }

    /// The secure channel of `role` on UDP (`--key` / `--peer-key` / `--authorized-keys` /
    /// `--psk`; an error without them unless `--insecure`): the device initiates to its VE's
    /// key, the VE answers the devices whose keys it was given. `None` on iceoryx2 (local,
    /// keys refused) and with `--insecure`.
    pub fn security(&self, role: Role) -> Result<Option<SecureConfig>, String> {
        let options = self.key_options();
        match self.transport {
            // Sealed end to end on top of Zenoh's own transport, as UDP.
            Transport::Udp | Transport::Zenoh => options.udp_security(role == Role::Device),
            Transport::Shm => options.check_local().map(|()| None),
        }
    }

    /// How this node's datagrams are protected (every report says it).
    pub fn protection(&self) -> Protection {
        self.key_options().protection(self.transport == Transport::Shm)
    }

    /// Says on stderr, at start, when the session is clear text on purpose.
    pub fn warn_if_insecure(&self, program: &str) {
        if self.protection() == Protection::Insecure {
            eprintln!(
                "steadyhand {program}: --insecure: UDP datagrams are clear text and \
                 unauthenticated; anyone who can send from the peer's address can push the device"
            );
        }
    }

    /// The UDP address `role` binds and its peer's: `--bind` and `--peer`, or the defaults
    /// (VE 127.0.0.1:7700, device 127.0.0.1:7701).
    pub fn udp_addresses(&self, role: Role) -> (SocketAddr, SocketAddr) {
        let (default_bind, default_peer) = match role {
            Role::Environment => ("127.0.0.1:7700", "127.0.0.1:7701"),
            Role::Device => ("127.0.0.1:7701", "127.0.0.1:7700"),
        };
        (
            self.bind.unwrap_or_else(|| default_bind.parse().expect("literal")),
            self.peer.unwrap_or_else(|| default_peer.parse().expect("literal")),
        )
    }

    /// The transport's name in reports and recordings.
    pub fn transport_name(&self) -> &'static str {
        match self.transport {
            Transport::Udp => "udp",
            Transport::Shm => "shm",
            Transport::Zenoh => "zenoh",
        }
    }

    /// This node's Zenoh user name (`--zenoh-user`, else `user{I}` for `--user I`, else
    /// `user0`).
    pub fn zenoh_user(&self, user: Option<u16>) -> String {
        match (&self.zenoh_user, user) {
            (Some(name), _) => name.clone(),
            (None, Some(i)) => format!("user{i}"),
            (None, None) => "user0".to_owned(),
        }
    }

    /// The Zenoh session settings of `role` (endpoints as given, or the loopback default:
    /// the VE listens, the device connects).
    #[cfg(feature = "zenoh")]
    pub fn zenoh_config(&self, role: Role) -> steadyhand::transport::ZenohConfig {
        use steadyhand::transport::{ZenohConfig, ZenohMode};
        let mode = match self.zenoh_mode {
            ZenohModeArg::Peer => ZenohMode::Peer,
            ZenohModeArg::Client => ZenohMode::Client,
        };
        ZenohConfig {
            mode,
            connect: self.zenoh_connect.clone(),
            listen: self.zenoh_listen.clone(),
            multicast_scouting: self.zenoh_scouting,
            ..Default::default()
        }
        .or_loopback(zenoh_role(role))
    }

    /// The Zenoh transport of `role` as user `--zenoh-user` of `--zenoh-scene`; a shared
    /// scene's VE subscribes to every user of the scene.
    #[cfg(feature = "zenoh")]
    fn zenoh_transport(&self, role: Role, shared: bool) -> Result<HostTransport, String> {
        let config = self.zenoh_config(role);
        Ok(match (role, shared) {
            (Role::Environment, true) => {
                HostTransport::ZenohServer { config, scene: self.zenoh_scene.clone() }
            }
            _ => HostTransport::Zenoh {
                role: zenoh_role(role),
                config,
                scene: self.zenoh_scene.clone(),
                user: self.zenoh_user(None),
            },
        })
    }

    #[cfg(not(feature = "zenoh"))]
    fn zenoh_transport(&self, _role: Role, _shared: bool) -> Result<HostTransport, String> {
        Err(NO_ZENOH.into())
    }

    /// The link of `role` for `scenario`: the transport (UDP on `udp` if given, else bound to
    /// `--bind`; iceoryx2; Zenoh) — for a shared scene's VE one socket, one Zenoh session or
    /// one iceoryx2 service per user for every user, with `with_shm` per-user services
    /// beside the socket — the emulator on what this node sends (a shared VE: each user's
    /// own τ2ᵢ, and their own random stream), and the secure channel.
    pub fn link_spec(
        &self,
        role: Role,
        scenario: &Scenario,
        udp: Option<std::net::UdpSocket>,
        with_shm: bool,
    ) -> Result<LinkSpec, Box<dyn std::error::Error>> {
        // A shared scene's VE serves every user; its devices each run one user's scenario.
        let shared = role == Role::Environment && scenario.is_shared();
        let emulators = if shared {
            scenario
                .user_scenarios()?
                .iter()
                .enumerate()
                .map(|(i, user)| {
                    self.emulator(role, user)
                        .map(|e| EmulatorConfig { seed: e.seed.wrapping_add(i as u64), ..e })
                })
                .collect::<Result<Vec<_>, _>>()?
        } else {
            vec![self.emulator(role, scenario)?]
        };
        let transport = match (self.transport, shared) {
            (Transport::Udp, false) => {
                let (bind, peer) = self.udp_addresses(role);
                match udp {
                    Some(socket) => HostTransport::UdpSocket { socket, peer },
                    None => HostTransport::Udp { bind, peer },
                }
            }
            (Transport::Udp, true) => match udp {
                Some(socket) => HostTransport::UdpServerSocket { socket },
                None => HostTransport::UdpServer { bind: self.udp_addresses(role).0 },
            },
            (Transport::Shm, false) => HostTransport::Shm {
                role: match role {
                    Role::Device => ShmRole::Device,
                    Role::Environment => ShmRole::Environment,
                },
                service: self.service.clone(),
            },
            (Transport::Shm, true) => HostTransport::ShmUsers { service: self.service.clone() },
            (Transport::Zenoh, shared) => self.zenoh_transport(role, shared)?,
        };
        let shm_users =
            (shared && with_shm && self.transport != Transport::Shm).then(|| self.service.clone());
        Ok(LinkSpec { transport, shm_users, emulators, security: self.security(role)? })
    }
}

/// Tells whoever runs the VE that a device's handshake failed, as the device is told: a key
/// not authorised, or a first message it could not read (the device holds another key for
/// this VE, or another `--psk`). At most one line per kind a second, since a device repeats
/// its first message until it gives up (and forgeries could be many).
pub struct HandshakeNotices {
    keys_flags: &'static str,
    seen: [u64; 2],
    said: [Option<Instant>; 2],
}

impl HandshakeNotices {
    /// How often one kind of failure is said at most.
    const EVERY: Duration = Duration::from_secs(1);

    /// `keys_flags` names the options that authorise devices (e.g. `--peer-key`).
    pub fn new(keys_flags: &'static str) -> Self {
        Self { keys_flags, seen: [0; 2], said: [None; 2] }
    }

    /// Says what the counters in `link` add since the last call.
    pub fn update(&mut self, link: &LinkStats) {
        let counts = [link.peers_refused, link.peers_unreadable];
        for (i, &count) in counts.iter().enumerate() {
            if count <= self.seen[i] {
                continue;
            }
            self.seen[i] = count;
            if self.said[i].is_some_and(|t| t.elapsed() < Self::EVERY) {
                continue;
            }
            self.said[i] = Some(Instant::now());
            if i == 0 {
                eprintln!(
                    "steadyhand serve: refused a device's handshake: peer key not authorised \
                     (its key is not among {})",
                    self.keys_flags
                );
            } else {
                eprintln!(
                    "steadyhand serve: refused a device's handshake: unreadable (the device \
                     holds another key for this VE, or another --psk)"
                );
            }
        }
    }
}

/// Prints `(key, value)` rows as an aligned table, recursing into objects.
pub fn print_table(title: &str, value: &serde_json::Value) {
    println!("{title}");
    fn rows(prefix: &str, v: &serde_json::Value) {
        match v {
            serde_json::Value::Object(map) => {
                for (k, v) in map {
                    let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                    rows(&key, v);
                }
            }
            serde_json::Value::Number(n) => match n.as_f64() {
                Some(f) if n.is_f64() => println!("  {prefix:<36} {f:>14.4}"),
                _ => println!("  {prefix:<36} {:>14}", n.to_string()),
            },
            other => println!("  {prefix:<36} {:>14}", other.to_string().trim_matches('"')),
        }
    }
    rows("", value);
}

/// Seconds as a Duration, rejecting negative and non-finite values.
pub fn seconds(name: &str, s: Option<f64>) -> Result<Option<Duration>, String> {
    match s {
        None => Ok(None),
        Some(v) if v.is_finite() && v >= 0.0 => Ok(Some(Duration::from_secs_f64(v))),
        Some(v) => Err(format!("--{name} must be a non-negative number of seconds (got {v})")),
    }
}

/// `name` for 1 DOF, `name_0..name_{n-1}` otherwise.
pub fn columns(names: &[&str], dof: usize) -> Vec<String> {
    let mut out = Vec::new();
    for n in names {
        if dof == 1 {
            out.push((*n).to_owned());
        } else {
            out.extend((0..dof).map(|i| format!("{n}_{i}")));
        }
    }
    out
}
