//! Frames over Zenoh (feature `zenoh`): [`ZenohLink`] to one peer, [`ZenohServer`] for a
//! shared VE that serves many. Zenoh brings what UDP to a known address cannot: discovery,
//! routing through routers, client connections out through NATs, fan-out between sites.
//!
//! **Key expressions**, per scene and user ([`state_key`], [`force_key`]):
//! `steadyhand/{scene}/{user}/state` carries what the device sends (DeviceState, Hello,
//! Bye), `steadyhand/{scene}/{user}/force` what the VE sends back. A [`ZenohServer`]
//! subscribes to `steadyhand/{scene}/*/state` and names each user it hears with a peer id
//! ([`crate::peer_server`]); users are told apart by their key alone, so each device of a
//! scene needs a name of its own. The payload is the frame, byte for byte: the same packets,
//! and the same authentication ([`crate::SecureLink`], [`crate::SecureServer`]) end to end on
//! top of Zenoh's own transport security.
//!
//! **Never blocking the loop.** Zenoh runs its own async runtime. What arrives is copied by
//! Zenoh's thread into a bounded hand-off queue ([`ZenohConfig::inbox`] frames,
//! preallocated); when it is full the *oldest* frame is dropped and counted
//! ([`LinkStats::dropped_queue`]): the newest sample wins, as every receiver of this crate
//! wants. The loop only takes from the queue (a lock held for one copy) and
//! waits on its condition variable ([`crate::Wait::Block`]). Sending publishes with
//! congestion control *drop* and express (not batched), and waits at most
//! [`WAIT_BEFORE_DROP_US`] for room in Zenoh's transmit queue before the frame is dropped
//! (Zenoh's default is 1 ms, a whole period; with 0 a burst loses its frames, since each
//! express frame needs a batch the transmit task has not yet given back).
//!
//! **Configuration** ([`ZenohConfig`]): peer or client mode, the endpoints to connect to
//! and to listen on, exactly as given (no listening unless asked; Zenoh's default would
//! listen on every interface), multicast scouting off unless asked, and reconnection to a
//! connect endpoint retried every 100 ms to 1 s, so a peer that restarts is found again
//! within about a second.
//!
//! Frames longer than [`MAX_FRAME_LEN`] are dropped and counted
//! ([`LinkStats::dropped_oversize`]), and so are samples on a server's key expression whose
//! user chunk is not a valid name ([`LinkStats::dropped_foreign`]). Everything else is the
//! decoder's business: a malformed payload is counted as undecodable like any other.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::time::{Duration, Instant};

use zenoh::Wait as _;
use zenoh::bytes::ZBytes;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;

use crate::link::{Link, LinkError, LinkStats, MAX_FRAME_LEN, Side};
use crate::peer_table::PeerTable;

/// The first chunk of every steadyhand key expression.
pub const KEY_PREFIX: &str = "steadyhand";

/// The longest scene or user name, in bytes.
pub const MAX_NAME_LEN: usize = 64;

/// Where a VE listens and a device connects when no endpoint is given
/// ([`ZenohConfig::or_loopback`]).
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// Frames a hand-off queue holds by default (64 ms of a 1 kHz stream).
pub const DEFAULT_INBOX: usize = 64;

/// How long a send waits for room in Zenoh's transmit queue before the frame is dropped
/// (µs); see the module docs.
pub const WAIT_BEFORE_DROP_US: u32 = 50;

/// The largest hand-off queue ([`ZenohConfig::inbox`]).
pub const MAX_INBOX: usize = 65_536;

/// Whether this Zenoh node is a peer (talks to other peers and routers directly) or a
/// client (talks to one router or peer it connects to).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ZenohMode {
    /// A peer.
    #[default]
    Peer,
    /// A client: needs an endpoint to connect to.
    Client,
}

impl ZenohMode {
    /// Its name in Zenoh's configuration and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ZenohMode::Peer => "peer",
            ZenohMode::Client => "client",
        }
    }
}

impl std::str::FromStr for ZenohMode {
    type Err = LinkError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "peer" => Ok(ZenohMode::Peer),
            "client" => Ok(ZenohMode::Client),
            other => Err(LinkError::Zenoh(format!("unknown mode `{other}` (peer or client)"))),
        }
    }
}

/// How a Zenoh session is opened; see the module docs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ZenohConfig {
    /// Peer or client.
    pub mode: ZenohMode,
    /// Endpoints to connect to, e.g. `tcp/127.0.0.1:7447`.
    pub connect: Vec<String>,
    /// Endpoints to listen on; none by default.
    pub listen: Vec<String>,
    /// Multicast scouting (discovery on the local network); off by default.
    pub multicast_scouting: bool,
    /// Frames the hand-off queue holds (1 to [`MAX_INBOX`]).
    pub inbox: usize,
}

impl Default for ZenohConfig {
    fn default() -> Self {
        Self {
            mode: ZenohMode::Peer,
            connect: Vec::new(),
            listen: Vec::new(),
            multicast_scouting: false,
            inbox: DEFAULT_INBOX,
        }
    }
}

fn zenoh_err(what: &str, e: impl std::fmt::Display) -> LinkError {
    LinkError::Zenoh(format!("{what}: {e}"))
}

/// `items` as a JSON array of strings (each already checked to be an endpoint, which holds
/// no quote or backslash).
fn json_strings(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("\"{s}\"")).collect();
    format!("[{}]", quoted.join(","))
}

impl ZenohConfig {
    /// These settings, or, when they name no endpoint at all, the loopback default for
    /// `role`: the VE listens on [`DEFAULT_ENDPOINT`] and the device connects to it.
    pub fn or_loopback(mut self, role: Side) -> Self {
        if self.connect.is_empty() && self.listen.is_empty() {
            let endpoints = match role {
                Side::Device => &mut self.connect,
                Side::Environment => &mut self.listen,
            };
            endpoints.push(DEFAULT_ENDPOINT.to_owned());
        }
        self
    }

    /// Zenoh's configuration for these settings, checked: every endpoint parses, a client
    /// has somewhere to connect to, the queue size is in range.
    pub fn session_config(&self) -> Result<zenoh::Config, LinkError> {
        if !(1..=MAX_INBOX).contains(&self.inbox) {
            return Err(LinkError::Zenoh(format!(
                "hand-off queue of {} frames: must be in [1, {MAX_INBOX}]",
                self.inbox
            )));
        }
        if self.mode == ZenohMode::Client && self.connect.is_empty() {
            return Err(LinkError::Zenoh("client mode needs an endpoint to connect to".into()));
        }
        for endpoint in self.connect.iter().chain(&self.listen) {
            check_endpoint(endpoint)?;
        }
        let mut config = zenoh::Config::default();
        let mut set = |key: &str, value: String| {
            config.insert_json5(key, &value).map_err(|e| zenoh_err(&format!("setting {key}"), e))
        };
        set("mode", format!("\"{}\"", self.mode.name()))?;
        set("connect/endpoints", json_strings(&self.connect))?;
        set("listen/endpoints", json_strings(&self.listen))?;
        set("scouting/multicast/enabled", self.multicast_scouting.to_string())?;
        set(
            "connect/retry",
            "{ period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2 }".into(),
        )?;
        set(
            "transport/link/tx/queue/congestion_control/drop/wait_before_drop",
            WAIT_BEFORE_DROP_US.to_string(),
        )?;
        Ok(config)
    }

    /// Opens a session with these settings.
    pub fn open(&self) -> Result<zenoh::Session, LinkError> {
        let config = self.session_config()?;
        zenoh::open(config).wait().map_err(|e| zenoh_err("cannot open a session", e))
    }
}

/// Checks a Zenoh endpoint (`tcp/127.0.0.1:7447`).
pub fn check_endpoint(endpoint: &str) -> Result<(), LinkError> {
    let parsed: Result<zenoh::config::EndPoint, _> = endpoint.parse();
    if parsed.is_err() || endpoint.contains(['"', '\\']) {
        return Err(LinkError::Zenoh(format!(
            "bad endpoint `{endpoint}` (expected e.g. tcp/127.0.0.1:7447)"
        )));
    }
    Ok(())
}

/// Checks a scene or user name: 1 to [`MAX_NAME_LEN`] bytes of ASCII letters, digits, `-`,
/// `_` and `.` (nothing a key expression gives a meaning to: no `/`, `*`, `$`, `?`, `#`).
pub fn check_name(what: &str, name: &str) -> Result<(), LinkError> {
    let ok = !name.is_empty()
        && name.len() <= MAX_NAME_LEN
        && name.bytes().all(|b| b.is_ascii_alphanumeric() || b"-_.".contains(&b));
    if ok {
        Ok(())
    } else {
        Err(LinkError::Zenoh(format!(
            "bad {what} name `{}`: 1 to {MAX_NAME_LEN} of A-Z a-z 0-9 - _ .",
            name.escape_debug()
        )))
    }
}

/// `steadyhand/{scene}/{user}/state`: what user `user`'s device sends.
pub fn state_key(scene: &str, user: &str) -> Result<String, LinkError> {
    check_name("scene", scene)?;
    check_name("user", user)?;
    Ok(format!("{KEY_PREFIX}/{scene}/{user}/state"))
}

/// `steadyhand/{scene}/{user}/force`: what the VE sends to user `user`'s device.
pub fn force_key(scene: &str, user: &str) -> Result<String, LinkError> {
    check_name("scene", scene)?;
    check_name("user", user)?;
    Ok(format!("{KEY_PREFIX}/{scene}/{user}/force"))
}

/// A user's name as a server's queue carries it (no allocation on either side).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Name {
    len: u8,
    bytes: [u8; MAX_NAME_LEN],
}

impl Name {
    const NONE: Name = Name { len: 0, bytes: [0; MAX_NAME_LEN] };

    fn new(s: &str) -> Option<Name> {
        check_name("user", s).ok()?;
        let mut bytes = [0; MAX_NAME_LEN];
        bytes[..s.len()].copy_from_slice(s.as_bytes());
        Some(Name { len: s.len() as u8, bytes })
    }

    fn as_str(&self) -> &str {
        // Only ever made from a checked (ASCII) name.
        std::str::from_utf8(&self.bytes[..self.len as usize]).unwrap_or("")
    }
}

/// One frame in the hand-off queue, with the user it came from (servers only).
struct Slot {
    from: Name,
    len: usize,
    bytes: [u8; MAX_FRAME_LEN],
}

/// The bounded hand-off queue between Zenoh's threads and the loop; see the module docs.
struct Inbox {
    queue: Mutex<VecDeque<Slot>>,
    arrived: Condvar,
    capacity: usize,
    dropped_queue: AtomicU64,
    dropped_oversize: AtomicU64,
    unnamed_dropped: AtomicU64,
}

impl Inbox {
    fn new(capacity: usize) -> Arc<Self> {
        Arc::new(Inbox {
            queue: Mutex::new(VecDeque::with_capacity(capacity)),
            arrived: Condvar::new(),
            capacity,
            dropped_queue: AtomicU64::new(0),
            dropped_oversize: AtomicU64::new(0),
            unnamed_dropped: AtomicU64::new(0),
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, VecDeque<Slot>> {
        // A panic while holding the lock leaves a queue of whole slots: still usable.
        self.queue.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// On Zenoh's thread: queues `payload` from `from`, dropping the oldest when full.
    fn push(&self, from: Name, payload: &ZBytes) {
        let len = payload.len();
        if len > MAX_FRAME_LEN {
            self.dropped_oversize.fetch_add(1, Ordering::Relaxed);
            return;
        }
        let mut slot = Slot { from, len, bytes: [0; MAX_FRAME_LEN] };
        slot.bytes[..len].copy_from_slice(&payload.to_bytes());
        {
            let mut queue = self.lock();
            if queue.len() >= self.capacity {
                queue.pop_front();
                self.dropped_queue.fetch_add(1, Ordering::Relaxed);
            }
            queue.push_back(slot);
        }
        self.arrived.notify_one();
    }

    /// The oldest queued frame, copied into `buf`: `(from, length)`.
    fn pop(&self, buf: &mut [u8]) -> Result<Option<(Name, usize)>, LinkError> {
        let Some(slot) = self.lock().pop_front() else { return Ok(None) };
        self.deliver(slot, buf)
    }

    /// Like [`Inbox::pop`], waiting up to `timeout` for a frame on the condition variable.
    fn pop_wait(
        &self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<Option<(Name, usize)>, LinkError> {
        let deadline = Instant::now().checked_add(timeout);
        let mut queue = self.lock();
        loop {
            if let Some(slot) = queue.pop_front() {
                drop(queue);
                return self.deliver(slot, buf);
            }
            let left = match deadline {
                Some(d) => match d.checked_duration_since(Instant::now()) {
                    Some(left) if !left.is_zero() => left,
                    _ => return Ok(None),
                },
                // Beyond what an Instant holds: wait a day at a time.
                None => Duration::from_secs(86_400),
            };
            queue =
                self.arrived.wait_timeout(queue, left).unwrap_or_else(PoisonError::into_inner).0;
        }
    }

    fn deliver(&self, slot: Slot, buf: &mut [u8]) -> Result<Option<(Name, usize)>, LinkError> {
        if slot.len > buf.len() {
            self.dropped_oversize.fetch_add(1, Ordering::Relaxed);
            return Err(LinkError::BufferTooSmall { needed: slot.len, got: buf.len() });
        }
        buf[..slot.len].copy_from_slice(&slot.bytes[..slot.len]);
        Ok(Some((slot.from, slot.len)))
    }

    /// `stats` with the queue's drop counters.
    fn add_to(&self, stats: LinkStats) -> LinkStats {
        LinkStats {
            dropped_queue: self.dropped_queue.load(Ordering::Relaxed),
            dropped_oversize: stats.dropped_oversize
                + self.dropped_oversize.load(Ordering::Relaxed),
            dropped_foreign: stats.dropped_foreign + self.unnamed_dropped.load(Ordering::Relaxed),
            ..stats
        }
    }
}

/// A publisher as this module declares them: congestion control drop, express.
fn declare_publisher(
    session: &zenoh::Session,
    key: String,
) -> Result<Publisher<'static>, LinkError> {
    session
        .declare_publisher(key.clone())
        .congestion_control(CongestionControl::Drop)
        .express(true)
        .wait()
        .map_err(|e| zenoh_err(&format!("cannot publish on {key}"), e))
}

/// Publishes one frame (at most [`MAX_FRAME_LEN`] bytes).
fn publish(
    publisher: &Publisher<'_>,
    frame: &[u8],
    stats: &mut LinkStats,
) -> Result<(), LinkError> {
    if frame.len() > MAX_FRAME_LEN {
        stats.send_errors += 1;
        return Err(LinkError::FrameTooLarge { len: frame.len(), max: MAX_FRAME_LEN });
    }
    match publisher.put(frame).wait() {
        Ok(()) => {
            stats.sent += 1;
            Ok(())
        }
        Err(e) => {
            stats.send_errors += 1;
            Err(zenoh_err("publish", e))
        }
    }
}

/// One end of a link to one peer over Zenoh; see the module docs.
pub struct ZenohLink {
    // Field order is drop order: the ports before their session.
    publisher: Publisher<'static>,
    _subscriber: Subscriber<()>,
    inbox: Arc<Inbox>,
    _session: zenoh::Session,
    stats: LinkStats,
}

impl std::fmt::Debug for ZenohLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohLink")
            .field("publishes", &self.publisher.key_expr().as_str())
            .field("stats", &self.stats())
            .finish_non_exhaustive()
    }
}

impl ZenohLink {
    /// `role`'s end of user `user`'s link in scene `scene` ([`state_key`], [`force_key`]).
    pub fn open(
        config: &ZenohConfig,
        role: Side,
        scene: &str,
        user: &str,
    ) -> Result<Self, LinkError> {
        let (state, force) = (state_key(scene, user)?, force_key(scene, user)?);
        let (publish, subscribe) = match role {
            Side::Device => (state, force),
            Side::Environment => (force, state),
        };
        Self::with_keys(config, publish, subscribe)
    }

    /// A link that publishes on key expression `publish` and receives what is published on
    /// `subscribe`.
    pub fn with_keys(
        config: &ZenohConfig,
        publish: String,
        subscribe: String,
    ) -> Result<Self, LinkError> {
        let session = config.open()?;
        let inbox = Inbox::new(config.inbox);
        let sink = Arc::clone(&inbox);
        let subscriber = session
            .declare_subscriber(subscribe.clone())
            .callback(move |sample: Sample| sink.push(Name::NONE, sample.payload()))
            .wait()
            .map_err(|e| zenoh_err(&format!("cannot subscribe to {subscribe}"), e))?;
        let publisher = declare_publisher(&session, publish)?;
        Ok(Self {
            publisher,
            _subscriber: subscriber,
            inbox,
            _session: session,
            stats: LinkStats::default(),
        })
    }
}

impl Link for ZenohLink {
    fn send(&mut self, frame: &[u8]) -> Result<(), LinkError> {
        publish(&self.publisher, frame, &mut self.stats)
    }

    fn try_recv(&mut self, buf: &mut [u8]) -> Result<Option<usize>, LinkError> {
        let got = self.inbox.pop(buf)?.map(|(_, n)| n);
        self.stats.received += got.is_some() as u64;
        Ok(got)
    }

    /// Waits on the hand-off queue's condition variable.
    fn recv_timeout(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<Option<usize>, LinkError> {
        let got = self.inbox.pop_wait(buf, timeout)?.map(|(_, n)| n);
        self.stats.received += got.is_some() as u64;
        Ok(got)
    }

    fn stats(&self) -> LinkStats {
        self.inbox.add_to(self.stats)
    }
}

/// The Zenoh end of a shared VE: subscribes to `steadyhand/{scene}/*/state`, names each user
/// it hears with a peer id (never reused; a full table refuses new names until one has been
/// silent for [`crate::udp_server::FORGET_AFTER`], as a UDP server's) and publishes to a user on
/// `steadyhand/{scene}/{user}/force`; see the module docs.
pub struct ZenohServer {
    // Field order is drop order: the ports before their session.
    peers: PeerTable<Name, Arc<Publisher<'static>>>,
    _subscriber: Subscriber<()>,
    inbox: Arc<Inbox>,
    session: zenoh::Session,
    scene: String,
    stats: LinkStats,
}

impl std::fmt::Debug for ZenohServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohServer")
            .field("scene", &self.scene)
            .field("stats", &crate::PeerServer::stats(self))
            .finish_non_exhaustive()
    }
}

/// The user chunk of `steadyhand/{scene}/{user}/state`.
fn user_of(key: &str, scene: &str) -> Option<Name> {
    let rest = key.strip_prefix(KEY_PREFIX)?.strip_prefix('/')?.strip_prefix(scene)?;
    Name::new(rest.strip_prefix('/')?.strip_suffix("/state")?)
}

impl ZenohServer {
    /// Opens a session and subscribes to every user of `scene`, naming at most `max_peers`.
    pub fn open(config: &ZenohConfig, scene: &str, max_peers: usize) -> Result<Self, LinkError> {
        check_name("scene", scene)?;
        let session = config.open()?;
        let inbox = Inbox::new(config.inbox);
        let sink = Arc::clone(&inbox);
        let owned_scene = scene.to_owned();
        let pattern = format!("{KEY_PREFIX}/{scene}/*/state");
        let subscriber = session
            .declare_subscriber(pattern.clone())
            .callback(move |sample: Sample| {
                match user_of(sample.key_expr().as_str(), &owned_scene) {
                    Some(user) => sink.push(user, sample.payload()),
                    None => {
                        sink.unnamed_dropped.fetch_add(1, Ordering::Relaxed);
                    }
                }
            })
            .wait()
            .map_err(|e| zenoh_err(&format!("cannot subscribe to {pattern}"), e))?;
        Ok(Self {
            peers: PeerTable::new(max_peers),
            _subscriber: subscriber,
            inbox,
            session,
            scene: scene.to_owned(),
            stats: LinkStats::default(),
        })
    }

    /// The user name of peer `id`, while it is in the table.
    pub fn user_name(&self, id: u64) -> Option<&str> {
        self.peers.get(id).map(|(name, _)| name.as_str())
    }

    /// The id of `user`, named now (with a publisher on its force key) if it is new and the
    /// table has room.
    fn id_of(&mut self, user: Name) -> Option<u64> {
        let now = Instant::now();
        if let Some(id) = self.peers.heard(&user, now) {
            return Some(id);
        }
        if !self.peers.has_room(now) {
            return None;
        }
        let key = force_key(&self.scene, user.as_str()).ok()?;
        let publisher = declare_publisher(&self.session, key).ok()?;
        self.peers.insert(user, Arc::new(publisher), now)
    }
}

impl ZenohServer {
    /// The frame `got` popped from the hand-off queue with its peer id, if its user has one
    /// (a full table drops it, counted).
    fn named(&mut self, got: Option<(Name, usize)>) -> Option<Option<(u64, usize)>> {
        let Some((user, n)) = got else { return Some(None) };
        match self.id_of(user) {
            Some(id) => {
                self.stats.received += 1;
                Some(Some((id, n)))
            }
            None => {
                self.stats.dropped_foreign += 1;
                None
            }
        }
    }
}

impl crate::PeerServer for ZenohServer {
    fn try_recv_from(&mut self, buf: &mut [u8]) -> Result<Option<(u64, usize)>, LinkError> {
        loop {
            let got = self.inbox.pop(buf)?;
            if let Some(named) = self.named(got) {
                return Ok(named);
            }
        }
    }

    /// Waits on the hand-off queue's condition variable.
    fn recv_timeout_from(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<Option<(u64, usize)>, LinkError> {
        let deadline = crate::link::deadline_after(timeout);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let got = self.inbox.pop_wait(buf, left)?;
            if let Some(named) = self.named(got) {
                return Ok(named);
            }
        }
    }

    fn send_to(&mut self, id: u64, frame: &[u8]) -> Result<(), LinkError> {
        let publisher = Arc::clone(self.peers.get(id).ok_or(LinkError::Disconnected)?.1);
        publish(&publisher, frame, &mut self.stats)
    }

    fn knows(&self, id: u64) -> bool {
        self.peers.get(id).is_some()
    }

    fn stats(&self) -> LinkStats {
        self.inbox.add_to(self.stats)
    }

    fn transport(&self) -> &'static str {
        "zenoh"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_keys_refuse_what_a_key_expression_would_read_as_a_pattern() {
        assert_eq!(state_key("lab", "alice").unwrap(), "steadyhand/lab/alice/state");
        assert_eq!(force_key("lab", "user-1.b_2").unwrap(), "steadyhand/lab/user-1.b_2/force");
        for bad in ["", "*", "**", "a/b", "a*", "$x", "a?b", "a#", "é", &"x".repeat(65)] {
            let e = state_key("lab", bad).unwrap_err().to_string();
            assert!(e.contains("bad user name"), "{bad}: {e}");
            assert!(force_key(bad, "alice").is_err(), "{bad}");
        }
        assert_eq!(user_of("steadyhand/lab/alice/state", "lab").map(|n| n.len), Some(5));
        for other in [
            "steadyhand/lab/alice/force",
            "steadyhand/lab2/alice/state",
            "steadyhand/lab/a/b/state",
            "steadyhand/lab//state",
            "other/lab/alice/state",
        ] {
            assert!(user_of(other, "lab").is_none(), "{other}");
        }
    }

    #[test]
    fn settings_that_cannot_work_are_refused_before_anything_opens() {
        let client = ZenohConfig { mode: ZenohMode::Client, ..ZenohConfig::default() };
        let e = client.session_config().unwrap_err().to_string();
        assert!(e.contains("client mode needs an endpoint to connect to"), "{e}");
        for bad in ["127.0.0.1:7447", "tcp", "", "tcp/\"x\""] {
            let c = ZenohConfig { connect: vec![bad.into()], ..ZenohConfig::default() };
            let e = c.session_config().unwrap_err().to_string();
            assert!(e.contains("bad endpoint"), "{bad}: {e}");
        }
        for inbox in [0, MAX_INBOX + 1] {
            let c = ZenohConfig { inbox, ..ZenohConfig::default() };
            assert!(c.session_config().unwrap_err().to_string().contains("hand-off queue"));
        }
        assert!("router".parse::<ZenohMode>().is_err());
        // No endpoint at all: the VE listens on loopback and the device connects there;
        // endpoints that are given are kept as they are.
        let none = ZenohConfig::default();
        let ve = none.clone().or_loopback(Side::Environment);
        assert_eq!((ve.listen, ve.connect), (vec![DEFAULT_ENDPOINT.to_owned()], vec![]));
        let device = none.or_loopback(Side::Device);
        assert_eq!((device.listen, device.connect), (vec![], vec![DEFAULT_ENDPOINT.to_owned()]));
        let given = ZenohConfig { listen: vec!["tcp/127.0.0.1:9".into()], ..Default::default() };
        assert_eq!(given.clone().or_loopback(Side::Device), given);
        let ok = ZenohConfig {
            connect: vec!["tcp/127.0.0.1:7447".into()],
            listen: vec!["tcp/127.0.0.1:0".into()],
            ..ZenohConfig::default()
        };
        if let Err(e) = ok.session_config() {
            panic!("{e}");
        }
    }

    #[test]
    fn a_full_queue_drops_the_oldest_frame_and_counts_it() {
        let inbox = Inbox::new(2);
        for b in [1u8, 2, 3] {
            inbox.push(Name::NONE, &ZBytes::from(vec![b; 10]));
        }
        inbox.push(Name::NONE, &ZBytes::from(vec![0; MAX_FRAME_LEN + 1]));
        let mut buf = [0u8; MAX_FRAME_LEN];
        assert_eq!(inbox.pop(&mut buf).unwrap().map(|(_, n)| (n, buf[0])), Some((10, 2)));
        assert_eq!(inbox.pop(&mut buf).unwrap().map(|(_, n)| (n, buf[0])), Some((10, 3)));
        assert!(inbox.pop(&mut buf).unwrap().is_none());
        assert!(inbox.pop_wait(&mut buf, Duration::from_millis(5)).unwrap().is_none());
        let stats = inbox.add_to(LinkStats::default());
        assert_eq!((stats.dropped_queue, stats.dropped_oversize), (1, 1));
    }
}
