//! What `serve`, `device` and `demo` share: the link options (as flags: the runtime's
//! `LinkOptions` says what they mean, and renders its errors with these flags), the loop's
//! options, and the final report's tables.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use clap::{Args, ValueEnum};
use serde::Serialize;
use steadyhand::record::SessionInfo;
use steadyhand::runtime::link_options::{EmulationOptions, ZenohOptions, ZenohSessionMode};
use steadyhand::runtime::{
    Field, LinkOptions, LinkSpec, OptionsError, Pacer, Realtime, TransportKind,
};
use steadyhand::transport::keys::{KeyField, KeyOptions, Protection};
use steadyhand::transport::{LinkStats, Side, Wait};
use steadyhand::{CompensatorKind, Scenario};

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

impl Transport {
    /// As the runtime's options take it.
    pub fn kind(self) -> TransportKind {
        match self {
            Transport::Udp => TransportKind::Udp,
            Transport::Shm => TransportKind::Shm,
            Transport::Zenoh => TransportKind::Zenoh,
        }
    }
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
#[derive(Debug, Clone, PartialEq, Args)]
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

    /// The link options these flags say (`with_shm`: serve's `--with-shm`), the `--profile`
    /// scenario loaded.
    pub fn options(&self, with_shm: bool) -> Result<LinkOptions, Box<dyn std::error::Error>> {
        Ok(LinkOptions {
            transport: self.transport.kind(),
            bind: self.bind,
            peer: self.peer,
            service: Some(self.service.clone()),
            with_shm,
            zenoh: ZenohOptions {
                mode: match self.zenoh_mode {
                    ZenohModeArg::Peer => ZenohSessionMode::Peer,
                    ZenohModeArg::Client => ZenohSessionMode::Client,
                },
                connect: self.zenoh_connect.clone(),
                listen: self.zenoh_listen.clone(),
                scouting: self.zenoh_scouting,
                scene: self.zenoh_scene.clone(),
                user: self.zenoh_user.clone(),
            },
            emulation: EmulationOptions {
                delay: self.delay,
                profile: self.profile.as_deref().map(super::load_scenario).transpose()?,
                jitter: self.jitter,
                loss: self.loss,
                seed: self.seed,
            },
            keys: KeyOptions {
                key: self.key.clone(),
                peer_keys: self.peer_key.clone(),
                authorized_keys: self.authorized_keys.clone(),
                psk: self.psk.clone(),
                insecure: self.insecure,
            },
        })
    }

    /// The link `side` opens for `scenario` with `options` (the runtime's
    /// `LinkOptions::link_spec`), its errors said with these flags.
    pub fn link_spec(
        options: &LinkOptions,
        side: Side,
        scenario: &Scenario,
        udp: Option<std::net::UdpSocket>,
    ) -> Result<LinkSpec, String> {
        options.link_spec(side, scenario, udp).map_err(flagged)
    }

    /// The session metadata of a recording made by a node of `side` with `options`.
    pub fn session_info(
        &self,
        options: &LinkOptions,
        side: Side,
        scenario: &Scenario,
    ) -> Result<SessionInfo, Box<dyn std::error::Error>> {
        options.session_info(side, scenario, self.compensator, self.rate)
    }

    /// How this node's datagrams are protected (every report says it).
    pub fn protection(&self) -> Protection {
        KeyOptions { insecure: self.insecure, ..KeyOptions::default() }
            .protection(self.transport == Transport::Shm)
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

    /// The transport's name in reports and recordings.
    pub fn transport_name(&self) -> &'static str {
        self.transport.kind().name()
    }

    /// These flags as a command line (`serve`'s or `device`'s after its name): the inverse of
    /// parsing them, so a program that starts a node (the demo) passes its options on as
    /// they are. `--json` and `--realtime`'s priority included; the defaults left out.
    pub fn to_args(&self) -> Vec<String> {
        let mut a: Vec<String> = Vec::new();
        let mut flag = |name: &str, value: String| {
            a.push(name.to_owned());
            a.push(value);
        };
        flag("--transport", self.transport_name().to_owned());
        flag(
            "--zenoh-mode",
            match self.zenoh_mode {
                ZenohModeArg::Peer => "peer".to_owned(),
                ZenohModeArg::Client => "client".to_owned(),
            },
        );
        for e in &self.zenoh_connect {
            flag("--zenoh-connect", e.clone());
        }
        for e in &self.zenoh_listen {
            flag("--zenoh-listen", e.clone());
        }
        flag("--zenoh-scene", self.zenoh_scene.clone());
        if let Some(user) = &self.zenoh_user {
            flag("--zenoh-user", user.clone());
        }
        if let Some(bind) = self.bind {
            flag("--bind", bind.to_string());
        }
        if let Some(peer) = self.peer {
            flag("--peer", peer.to_string());
        }
        flag("--service", self.service.clone());
        flag("--rate", self.rate.to_string());
        flag("--scenario", self.scenario.clone());
        if let Some(delay) = self.delay {
            flag("--delay", delay.to_string());
        }
        if let Some(profile) = &self.profile {
            flag("--profile", profile.clone());
        }
        flag("--loss", self.loss.to_string());
        flag("--jitter", self.jitter.to_string());
        flag("--seed", self.seed.to_string());
        if let Some(duration) = self.duration {
            flag("--duration", duration.to_string());
        }
        flag("--compensator", self.compensator.name().to_owned());
        if let Some(path) = &self.trace {
            flag("--trace", path.display().to_string());
        }
        if let Some(path) = &self.record {
            flag("--record", path.display().to_string());
        }
        if let Some(key) = &self.key {
            flag("--key", key.display().to_string());
        }
        for key in &self.peer_key {
            flag("--peer-key", key.clone());
        }
        if let Some(path) = &self.authorized_keys {
            flag("--authorized-keys", path.display().to_string());
        }
        if let Some(path) = &self.psk {
            flag("--psk", path.display().to_string());
        }
        if let Some(cpu) = self.cpu {
            flag("--cpu", cpu.to_string());
        }
        flag("--wait", self.wait.name().to_owned());
        if self.json {
            a.push("--json".to_owned());
        }
        if self.zenoh_scouting {
            a.push("--zenoh-scouting".to_owned());
        }
        if self.insecure {
            a.push("--insecure".to_owned());
        }
        if let Some(priority) = self.realtime {
            a.push(format!("--realtime={priority}"));
        }
        a
    }
}

/// The flag of a link option.
pub fn flag(field: Field) -> &'static str {
    match field {
        Field::Transport => "--transport",
        Field::Bind => "--bind",
        Field::Peer => "--peer",
        Field::Service => "--service",
        Field::WithShm => "--with-shm",
        Field::ZenohMode => "--zenoh-mode",
        Field::ZenohConnect => "--zenoh-connect",
        Field::ZenohListen => "--zenoh-listen",
        Field::ZenohScene => "--zenoh-scene",
        Field::ZenohUser => "--zenoh-user",
        Field::Delay => "--delay",
        Field::Profile => "--profile",
        Field::Jitter => "--jitter",
        Field::Loss => "--loss",
        Field::Seed => "--seed",
        Field::Keys(KeyField::Key) => "--key",
        Field::Keys(KeyField::PeerKey) => "--peer-key",
        Field::Keys(KeyField::AuthorizedKeys) => "--authorized-keys",
        Field::Keys(KeyField::Psk) => "--psk",
        Field::Keys(KeyField::Insecure) => "--insecure",
    }
}

/// A link option's error, said with the flags.
pub fn flagged(e: OptionsError) -> String {
    e.describe(&flag, "`steadyhand keygen --out NAME`")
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
