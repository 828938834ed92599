//! Authenticated, encrypted datagrams: [`SecureChannel`], a sans-IO Noise channel (the `snow`
//! crate) under the steadyhand frames, so that nobody but the peer whose key this end knows can
//! push a person's hand.
//!
//! # Handshake: Noise IK
//!
//! `Noise_IK_25519_ChaChaPoly_BLAKE2s` (`Noise_IKpsk1_…` with a pre-shared key): the device
//! (**initiator**) knows the VE's static public key; the VE (**responder**) learns the device's
//! static key from the first message, encrypted, and checks it against its list of authorised
//! device keys (one for a single-user VE, one per device for a shared VE; KK would need the VE
//! to know *which* device speaks before reading the first message). Both messages carry fresh
//! ephemeral keys, so a session's keys die with it (forward secrecy). The first message's
//! payload is the initiator's clock (ns since the Unix epoch): the responder accepts a first
//! message only if it is newer than the last it accepted from that key, so a captured
//! handshake replayed later starts nothing (as in WireGuard). The initiator repeats its first
//! message every [`HANDSHAKE_RETRY`] until the answer comes (the responder answers a repeat with
//! its stored answer), and starts a new handshake when it has heard nothing authenticated for
//! [`REHANDSHAKE_AFTER`] (the VE restarted and lost its keys). A session that has opened no
//! data frame yet waits longer ([`FIRST_DATA_WITHIN`], doubled for each session in a row that
//! heard none): its first data is a round trip of the session protocol away, which on a path
//! of seconds-long delays (the paper's) is longer than [`REHANDSHAKE_AFTER`].
//!
//! # Datagrams
//!
//! | byte 0 | then | what |
//! |---|---|---|
//! | 1 Init | Noise message 1 (e, es, s, ss, timestamp) | initiator → responder |
//! | 2 Response | Noise message 2 (e, ee, se) | responder → initiator |
//! | 3 Data | nonce (u64 LE), ChaCha20-Poly1305 ciphertext + 16-byte tag of one frame, with bytes 0..9 as additional data | both ways, after the handshake |
//! | 4 Reject | reason (1 not authorised, 2 unreadable handshake) | responder → initiator, in clear |
//!
//! Data uses snow's stateless transport mode with an explicit nonce (a counter per direction),
//! so lost and reordered datagrams still open; a [`ReplayWindow`] drops repeats. Anything that
//! does not authenticate is dropped and counted (`dropped_unauthenticated`), a repeat too
//! (`dropped_replayed`); neither ever ends or resets a session. A Reject is unauthenticated by
//! nature (the responder could not or would not talk): the initiator only believes it while
//! its handshake is pending, where it can end nothing but the attempt, and reports it as
//! `handshake failed: …`.

use std::collections::VecDeque;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use snow::params::NoiseParams;
use snow::{Builder, HandshakeState, StatelessTransportState};
use thiserror::Error;

use crate::replay::ReplayWindow;

/// The Noise pattern without a pre-shared key.
pub const NOISE_PATTERN: &str = "Noise_IK_25519_ChaChaPoly_BLAKE2s";
/// The Noise pattern with a pre-shared key, mixed in at the end of the first message: a
/// responder holding another pre-shared key cannot read that message and says so (a Reject,
/// counted in [`SecureStats::unreadable`]) — with the key mixed in later (`psk2`, as WireGuard
/// does) only the initiator would notice, and the VE would have nothing to report.
pub const NOISE_PATTERN_PSK: &str = "Noise_IKpsk1_25519_ChaChaPoly_BLAKE2s";
/// Length of a static key, public or private, and of a pre-shared key.
pub const KEY_LEN: usize = 32;
/// Bytes a sealed frame adds: the kind, the nonce and the tag.
pub const SEAL_OVERHEAD: usize = 1 + 8 + 16;
/// How often a pending first message is repeated.
pub const HANDSHAKE_RETRY: Duration = Duration::from_millis(100);
/// An initiator whose session has carried data and then heard nothing authenticated for
/// this long starts a new handshake (before the first data: [`FIRST_DATA_WITHIN`]).
pub const REHANDSHAKE_AFTER: Duration = Duration::from_millis(500);
/// How long an initiator's new session may wait for its first data frame before it starts
/// a new handshake; doubled for each session in a row that went silent before its first data,
/// up to [`FIRST_DATA_DOUBLINGS`] times (3, 6, 12, 24 s). The responder just proved it holds
/// the keys, so a restart is unlikely this early, while the first data is a round trip of the
/// session protocol away (the device's Hello there, the VE's answer back: τ1 + τ2, which the
/// network emulator, above the channel, adds to data but not to the handshake; the presets'
/// reach 2.25 s). A longer path costs a few handshakes that lose nothing, the doubling keeping
/// them few; the handshake's own round trip cannot say how long the path is, since the first
/// message is repeated every [`HANDSHAKE_RETRY`] (to a VE not up yet, say) and every copy is
/// the same. Waiting longer only delays the recovery from that unlikely restart; the device's
/// watchdog keeps the force at zero meanwhile.
pub const FIRST_DATA_WITHIN: Duration = Duration::from_secs(3);
/// How many times [`FIRST_DATA_WITHIN`] doubles at most.
pub const FIRST_DATA_DOUBLINGS: u32 = 3;
/// Refusals in a row (a Reject, or an answer that does not authenticate) that end a pending
/// handshake. Both come unauthenticated, so one could be forged: a single one only makes the
/// initiator try again, while a responder that really refuses says so to every retry (three
/// take about 200 ms).
pub const REFUSALS_TO_FAIL: u32 = 3;
/// Largest handshake message (IK message 1: 32 + 48 + 8 + 16 bytes, plus the kind).
const MAX_HANDSHAKE_LEN: usize = 128;

pub(crate) const INIT: u8 = 1;
const RESPONSE: u8 = 2;
const DATA: u8 = 3;
pub(crate) const REJECT: u8 = 4;

/// A static key pair (X25519).
#[derive(Clone, PartialEq, Eq)]
pub struct StaticKeys {
    /// The private key: never leaves this machine.
    pub private: [u8; KEY_LEN],
    /// The public key: what the peer is told.
    pub public: [u8; KEY_LEN],
}

impl std::fmt::Debug for StaticKeys {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "StaticKeys {{ public: {}, private: … }}", to_hex(&self.public))
    }
}

impl StaticKeys {
    /// A fresh key pair from the operating system's random source.
    pub fn generate() -> Result<Self, SecureError> {
        let keys = crypto::builder(params(false)).generate_keypair().map_err(noise)?;
        Ok(Self { private: key(&keys.private)?, public: key(&keys.public)? })
    }

    /// The key pair of a private key (its public key computed from it).
    pub fn from_private(private: [u8; KEY_LEN]) -> Result<Self, SecureError> {
        Ok(Self { private, public: crypto::public_key(&private)? })
    }
}

/// Which end of the handshake, and whom it trusts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Role {
    /// The device: starts the handshake with the VE whose static public key this is.
    Initiator {
        /// The responder's static public key.
        responder: [u8; KEY_LEN],
    },
    /// The VE: answers devices whose static public keys are among these.
    Responder {
        /// The authorised initiators' static public keys.
        authorized: Vec<[u8; KEY_LEN]>,
    },
}

/// What a [`SecureChannel`] needs.
#[derive(Debug, Clone)]
pub struct SecureConfig {
    /// This end's static keys.
    pub local: StaticKeys,
    /// Its role and the keys it trusts.
    pub role: Role,
    /// An optional pre-shared key both ends hold.
    pub psk: Option<[u8; KEY_LEN]>,
}

impl SecureConfig {
    /// A device's configuration: its keys `local`, the VE's public key `responder`, no
    /// pre-shared key.
    pub fn initiator(local: StaticKeys, responder: [u8; KEY_LEN]) -> Self {
        Self { local, role: Role::Initiator { responder }, psk: None }
    }

    /// A VE's configuration: its keys `local`, the public keys of the devices it lets in, no
    /// pre-shared key.
    pub fn responder(local: StaticKeys, authorized: Vec<[u8; KEY_LEN]>) -> Self {
        Self { local, role: Role::Responder { authorized }, psk: None }
    }
}

/// Why a secure channel failed.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum SecureError {
    /// The responder refused the handshake.
    #[error("handshake failed: {0}")]
    Rejected(RejectReason),
    /// A frame was offered for sealing before the handshake finished.
    #[error("the secure session is not established yet")]
    NotEstablished,
    /// A buffer is too small for what goes into it.
    #[error("buffer of {got} bytes, {needed} needed")]
    BufferTooSmall {
        /// Bytes needed.
        needed: usize,
        /// Bytes given.
        got: usize,
    },
    /// The Noise library failed (a bad key, the random source).
    #[error("noise: {0}")]
    Noise(String),
}

/// Why a responder refused a handshake (the Reject datagram's reason).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RejectReason {
    /// The initiator's key is not among the authorised ones.
    NotAuthorized,
    /// The first message did not decrypt: the initiator does not have this responder's
    /// public key.
    Unreadable,
    /// (Found by the initiator itself.) The answer did not authenticate: the pre-shared keys
    /// differ, or the answer was forged.
    BadAnswer,
}

impl std::fmt::Display for RejectReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            RejectReason::NotAuthorized => "peer key not authorised",
            RejectReason::Unreadable => {
                "the peer could not read our handshake (does it hold another public key for \
                 us, or another pre-shared key?)"
            }
            RejectReason::BadAnswer => {
                "the peer's answer did not authenticate (another pre-shared key?)"
            }
        })
    }
}

/// Counters of a [`SecureChannel`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SecureStats {
    /// Handshakes completed.
    pub handshakes: u64,
    /// Datagrams that did not authenticate (forged, corrupt, of an old session, or not ours).
    pub dropped_unauthenticated: u64,
    /// Datagrams whose nonce (or handshake timestamp) was seen before.
    pub dropped_replayed: u64,
    /// Handshakes the responder refused: the initiator's key is not authorised.
    pub rejected: u64,
    /// First messages the responder could not read: an initiator that holds another public
    /// key for this responder or another pre-shared key (or a forged message).
    pub unreadable: u64,
    /// Datagrams sealed.
    pub sealed: u64,
    /// Datagrams opened.
    pub opened: u64,
}

impl std::ops::AddAssign for SecureStats {
    fn add_assign(&mut self, o: Self) {
        self.handshakes += o.handshakes;
        self.dropped_unauthenticated += o.dropped_unauthenticated;
        self.dropped_replayed += o.dropped_replayed;
        self.rejected += o.rejected;
        self.unreadable += o.unreadable;
        self.sealed += o.sealed;
        self.opened += o.opened;
    }
}

/// A first message sent and its handshake state, waiting for the answer.
struct Pending {
    state: HandshakeState,
    init: Vec<u8>,
    /// When `init` was last sent.
    sent_at: Duration,
    /// This attempt's ephemeral private key and clock: what rebuilds `state` exactly as it
    /// was after writing `init` when an answer that does not authenticate has spent it.
    ephemeral: [u8; KEY_LEN],
    timestamp: u64,
}

impl Pending {
    /// The initiator's state after writing the first message with `ephemeral` and
    /// `timestamp`, and that message.
    fn write(
        config: &SecureConfig,
        ephemeral: &[u8; KEY_LEN],
        timestamp: u64,
    ) -> Result<(HandshakeState, Vec<u8>), SecureError> {
        // The "testing only" name warns against one ephemeral for several handshakes; each
        // attempt draws its own, and uses it again only to read another answer to the same
        // first message (the bytes written are the same, as a retransmission's are).
        let mut state = builder(config)?
            .fixed_ephemeral_key_for_testing_only(ephemeral)
            .build_initiator()
            .map_err(noise)?;
        let mut init = vec![0u8; MAX_HANDSHAKE_LEN];
        init[0] = INIT;
        let n = state.write_message(&timestamp.to_le_bytes(), &mut init[1..]).map_err(noise)?;
        init.truncate(1 + n);
        Ok((state, init))
    }
}

struct Established {
    state: StatelessTransportState,
    peer: [u8; KEY_LEN],
    send_nonce: u64,
    replay: ReplayWindow,
    last_heard: Duration,
    /// Whether the peer is known to hold these keys: always for the initiator (it read the
    /// answer); for the responder once a datagram opened with them.
    confirmed: bool,
    /// Whether a data frame opened with these keys.
    opened_data: bool,
}

impl Established {
    fn new(
        state: StatelessTransportState,
        peer: [u8; KEY_LEN],
        now: Duration,
        confirmed: bool,
    ) -> Self {
        Self {
            state,
            peer,
            send_nonce: 0,
            replay: ReplayWindow::new(),
            last_heard: now,
            confirmed,
            opened_data: false,
        }
    }

    /// Whether an initiator should start a new handshake at `now`: it heard nothing with
    /// these keys for [`REHANDSHAKE_AFTER`], or, before their first data frame, for
    /// `first_data_within`.
    fn is_stale(&self, now: Duration, first_data_within: Duration) -> bool {
        let silence = if self.opened_data { REHANDSHAKE_AFTER } else { first_data_within };
        now.saturating_sub(self.last_heard) >= silence
    }
}

/// What a responder remembers of an initiator it answered: the timestamp of the first
/// message it accepted and its answer (sent again to a repeat of that message).
#[derive(Clone)]
struct Answered {
    peer: [u8; KEY_LEN],
    timestamp: u64,
    init: Vec<u8>,
    response: Vec<u8>,
}

/// What a responder remembers of the handshakes it answered, one entry per initiator key: the
/// newest first message's timestamp (an older or equal one is a replay) and the answer to
/// repeat. A [`SecureChannel`] keeps its own; a server with a channel per device address
/// ([`crate::SecureServer`]) shares one between them, so a handshake captured at one address
/// and played back from another starts nothing either. It holds at most one entry per
/// authorised key.
#[derive(Clone, Default)]
pub struct HandshakeBook {
    answered: Vec<Answered>,
}

impl std::fmt::Debug for HandshakeBook {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HandshakeBook").field("initiators", &self.answered.len()).finish()
    }
}

/// One end of an authenticated, encrypted channel; see the module docs. Sans-IO: datagrams go
/// in with [`SecureChannel::handle_datagram`], frames are sealed with [`SecureChannel::seal`],
/// and handshake datagrams come out of [`SecureChannel::poll_transmit`].
pub struct SecureChannel {
    config: SecureConfig,
    pending: Option<Pending>,
    established: Option<Established>,
    /// The session before the newest handshake, kept until the peer shows it has the new
    /// keys (its first datagram under them): until then a responder still seals with the old
    /// keys, and both ends open with either, so nothing in flight is lost (as in WireGuard).
    previous: Option<Established>,
    book: HandshakeBook,
    outbox: VecDeque<Vec<u8>>,
    last_reject: Option<Duration>,
    /// Refusals heard in a row while the handshake is pending ([`REFUSALS_TO_FAIL`]).
    refusals: u32,
    /// An initiator's sessions in a row that went stale before their first data frame (at
    /// most [`FIRST_DATA_DOUBLINGS`]): the next one waits `FIRST_DATA_WITHIN · 2^this`.
    silent_sessions: u32,
    stats: SecureStats,
}

impl std::fmt::Debug for SecureChannel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SecureChannel")
            .field("role", &self.config.role)
            .field("established", &self.established.is_some())
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl SecureChannel {
    /// A channel for `config`; an initiator starts its handshake at the first
    /// [`SecureChannel::poll`].
    pub fn new(config: SecureConfig) -> Result<Self, SecureError> {
        // Fail on a bad key now rather than at the first datagram.
        builder(&config)?;
        Ok(Self {
            config,
            pending: None,
            established: None,
            previous: None,
            book: HandshakeBook::default(),
            outbox: VecDeque::new(),
            last_reject: None,
            refusals: 0,
            silent_sessions: 0,
            stats: SecureStats::default(),
        })
    }

    /// Whether data can flow (the handshake finished).
    pub fn is_established(&self) -> bool {
        self.established.is_some()
    }

    /// The static public key of the peer of the established session.
    pub fn peer_key(&self) -> Option<[u8; KEY_LEN]> {
        self.established.as_ref().map(|e| e.peer)
    }

    /// When the peer was last heard under the established session's keys (node time).
    pub fn last_heard(&self) -> Option<Duration> {
        self.established.as_ref().map(|e| e.last_heard)
    }

    /// The counters.
    pub fn stats(&self) -> SecureStats {
        self.stats
    }

    /// The timers at node time `now`: an initiator starts its handshake, repeats a pending
    /// first message every [`HANDSHAKE_RETRY`], and starts over when it has heard nothing
    /// authenticated for [`REHANDSHAKE_AFTER`] ([`FIRST_DATA_WITHIN`], or a multiple of it,
    /// before the session's first data frame).
    pub fn poll(&mut self, now: Duration) -> Result<(), SecureError> {
        if !matches!(self.config.role, Role::Initiator { .. }) {
            return Ok(());
        }
        let first_data_within = FIRST_DATA_WITHIN * (1 << self.silent_sessions);
        let stale = self.established.as_ref().is_some_and(|e| e.is_stale(now, first_data_within));
        match &mut self.pending {
            Some(p) if now.saturating_sub(p.sent_at) >= HANDSHAKE_RETRY => {
                p.sent_at = now;
                self.outbox.push_back(p.init.clone());
            }
            Some(_) => {}
            None if self.established.is_none() || stale => {
                if self.established.as_ref().is_some_and(|e| !e.opened_data) {
                    // Stale before its first data: the path may be longer than the window,
                    // so the next session waits twice as long.
                    self.silent_sessions = (self.silent_sessions + 1).min(FIRST_DATA_DOUBLINGS);
                }
                self.start_handshake(now)?
            }
            None => {}
        }
        Ok(())
    }

    fn start_handshake(&mut self, now: Duration) -> Result<(), SecureError> {
        let ephemeral = StaticKeys::generate()?.private;
        let timestamp = wall_clock_ns();
        let (state, init) = Pending::write(&self.config, &ephemeral, timestamp)?;
        self.outbox.push_back(init.clone());
        self.pending = Some(Pending { state, init, sent_at: now, ephemeral, timestamp });
        Ok(())
    }

    /// The next handshake datagram to send, if any.
    pub fn poll_transmit(&mut self) -> Option<Vec<u8>> {
        self.outbox.pop_front()
    }

    /// Seals `frame` into `out` (`frame.len() + SEAL_OVERHEAD` bytes); returns the length.
    pub fn seal(&mut self, frame: &[u8], out: &mut [u8]) -> Result<usize, SecureError> {
        let current = self.established.as_mut().ok_or(SecureError::NotEstablished)?;
        let e = match self.previous.as_mut() {
            Some(previous) if !current.confirmed => previous,
            _ => current,
        };
        let needed = frame.len() + SEAL_OVERHEAD;
        if out.len() < needed {
            return Err(SecureError::BufferTooSmall { needed, got: out.len() });
        }
        let nonce = e.send_nonce;
        e.send_nonce += 1;
        out[0] = DATA;
        out[1..9].copy_from_slice(&nonce.to_le_bytes());
        let (header, body) = out.split_at_mut(9);
        let n = e
            .state
            .write_message_with_additional_data(nonce, header, frame, body)
            .map_err(noise)?;
        self.stats.sealed += 1;
        Ok(9 + n)
    }

    /// One datagram that arrived at `now`: `Ok(Some(n))` when it was a data frame that opened
    /// (the frame is `out[..n]`), `Ok(None)` for a handshake message or anything dropped (and
    /// counted). Fails only when a pending handshake was refused
    /// ([`SecureError::Rejected`]).
    pub fn handle_datagram(
        &mut self,
        now: Duration,
        datagram: &[u8],
        out: &mut [u8],
    ) -> Result<Option<usize>, SecureError> {
        let mut book = std::mem::take(&mut self.book);
        let r = self.handle_datagram_with(now, datagram, out, &mut book);
        self.book = book;
        r
    }

    /// [`SecureChannel::handle_datagram`] with a responder's [`HandshakeBook`] shared with
    /// other channels (an initiator has no use for one).
    pub fn handle_datagram_with(
        &mut self,
        now: Duration,
        datagram: &[u8],
        out: &mut [u8],
        book: &mut HandshakeBook,
    ) -> Result<Option<usize>, SecureError> {
        match (datagram.first().copied(), &self.config.role) {
            (Some(DATA), _) => Ok(self.open(now, datagram, out)),
            (Some(INIT), Role::Responder { .. }) => {
                self.answer(now, datagram, book);
                Ok(None)
            }
            (Some(RESPONSE), Role::Initiator { .. }) => self.finish_handshake(now, datagram),
            (Some(REJECT), Role::Initiator { .. }) if self.pending.is_some() => {
                let reason = match datagram.get(1) {
                    Some(1) => RejectReason::NotAuthorized,
                    _ => RejectReason::Unreadable,
                };
                // Believed only while no session is established, and only when repeated: it
                // ends the attempt (the retry timer asks again meanwhile).
                if self.established.is_none() {
                    self.refusals += 1;
                    if self.refusals >= REFUSALS_TO_FAIL {
                        self.pending = None;
                        return Err(SecureError::Rejected(reason));
                    }
                    return Ok(None);
                }
                self.stats.dropped_unauthenticated += 1;
                Ok(None)
            }
            _ => {
                self.stats.dropped_unauthenticated += 1;
                Ok(None)
            }
        }
    }

    fn open(&mut self, now: Duration, datagram: &[u8], out: &mut [u8]) -> Option<usize> {
        if self.established.is_none()
            || datagram.len() < SEAL_OVERHEAD
            || out.len() + SEAL_OVERHEAD < datagram.len()
        {
            self.stats.dropped_unauthenticated += 1;
            return None;
        }
        let nonce = u64::from_le_bytes(datagram[1..9].try_into().expect("8 bytes"));
        let mut replayed = false;
        for current in [true, false] {
            let session = if current { self.established.as_mut() } else { self.previous.as_mut() };
            let Some(e) = session else { continue };
            match open_with(e, nonce, datagram, out) {
                Opened::Frame(n) => {
                    e.last_heard = now;
                    e.opened_data = true;
                    if current {
                        self.silent_sessions = 0;
                        // The peer has the new keys: the old ones can go.
                        e.confirmed = true;
                        self.previous = None;
                    }
                    self.stats.opened += 1;
                    return Some(n);
                }
                Opened::Replayed => replayed = true,
                Opened::Unauthenticated => {}
            }
        }
        if replayed {
            self.stats.dropped_replayed += 1;
        } else {
            self.stats.dropped_unauthenticated += 1;
        }
        None
    }

    /// A responder's answer to a first message (module docs).
    fn answer(&mut self, now: Duration, datagram: &[u8], book: &mut HandshakeBook) {
        let Role::Responder { authorized } = &self.config.role else { return };
        // A repeat of the first message we answered last: the same answer again.
        if let Some(a) = book.answered.iter().find(|a| a.init == datagram) {
            self.outbox.push_back(a.response.clone());
            return;
        }
        let Ok(mut state) = builder(&self.config).and_then(|b| b.build_responder().map_err(noise))
        else {
            return;
        };
        let mut payload = [0u8; MAX_HANDSHAKE_LEN];
        let Ok(n) = state.read_message(&datagram[1..], &mut payload) else {
            self.stats.dropped_unauthenticated += 1;
            self.stats.unreadable += 1;
            self.reject(now, RejectReason::Unreadable);
            return;
        };
        let Some(peer) = state.get_remote_static().and_then(|k| key(k).ok()) else {
            self.stats.dropped_unauthenticated += 1;
            return;
        };
        if !authorized.contains(&peer) {
            self.stats.rejected += 1;
            self.reject(now, RejectReason::NotAuthorized);
            return;
        }
        let timestamp = match payload[..n].try_into() {
            Ok(bytes) => u64::from_le_bytes(bytes),
            Err(_) => {
                self.stats.dropped_unauthenticated += 1;
                return;
            }
        };
        if book.answered.iter().any(|a| a.peer == peer && a.timestamp >= timestamp) {
            // A captured first message played back: it starts nothing.
            self.stats.dropped_replayed += 1;
            return;
        }
        let mut response = vec![0u8; MAX_HANDSHAKE_LEN];
        response[0] = RESPONSE;
        let Ok(n) = state.write_message(&[], &mut response[1..]) else { return };
        response.truncate(1 + n);
        let Ok(transport) = state.into_stateless_transport_mode() else { return };
        book.answered.retain(|a| a.peer != peer);
        book.answered.push(Answered {
            peer,
            timestamp,
            init: datagram.to_vec(),
            response: response.clone(),
        });
        self.outbox.push_back(response);
        let old = self.established.replace(Established::new(transport, peer, now, false));
        // (A session its initiator never confirmed is not worth keeping.)
        self.previous = old.filter(|o| o.confirmed && o.peer == peer);
        self.stats.handshakes += 1;
    }

    /// Queues a Reject, at most one per [`HANDSHAKE_RETRY`] (a flood of bad first messages
    /// gets few answers).
    fn reject(&mut self, now: Duration, reason: RejectReason) {
        if self.last_reject.is_some_and(|t| now.saturating_sub(t) < HANDSHAKE_RETRY) {
            return;
        }
        self.last_reject = Some(now);
        let code = match reason {
            RejectReason::NotAuthorized => 1,
            RejectReason::Unreadable | RejectReason::BadAnswer => 2,
        };
        self.outbox.push_back(vec![REJECT, code]);
    }

    /// An initiator reads the answer to its pending first message. One that does not
    /// authenticate is dropped and the attempt goes on waiting for the genuine answer; the
    /// [`REFUSALS_TO_FAIL`]th in a row while no session is established ends it with
    /// [`RejectReason::BadAnswer`].
    fn finish_handshake(
        &mut self,
        now: Duration,
        datagram: &[u8],
    ) -> Result<Option<usize>, SecureError> {
        let Some(mut pending) = self.pending.take() else {
            self.stats.dropped_unauthenticated += 1;
            return Ok(None);
        };
        let mut payload = [0u8; MAX_HANDSHAKE_LEN];
        if pending.state.read_message(&datagram[1..], &mut payload).is_err() {
            self.stats.dropped_unauthenticated += 1;
            if self.established.is_none() {
                self.refusals += 1;
                if self.refusals >= REFUSALS_TO_FAIL {
                    return Err(SecureError::Rejected(RejectReason::BadAnswer));
                }
            }
            // A failed read spends the handshake state. Starting over would make the genuine
            // answer, still on its way, the answer to a message no longer pending — and so
            // every answer after it, one forged datagram sufficing for a livelock
            // (fuzz/regressions/handshake). The same attempt goes on waiting instead.
            let (state, init) =
                Pending::write(&self.config, &pending.ephemeral, pending.timestamp)?;
            debug_assert_eq!(init, pending.init, "a rebuilt first message is the same message");
            self.pending = Some(Pending { state, ..pending });
            return Ok(None);
        }
        self.refusals = 0;
        let Role::Initiator { responder } = self.config.role else { return Ok(None) };
        let transport = pending.state.into_stateless_transport_mode().map_err(noise)?;
        let old = self.established.replace(Established::new(transport, responder, now, true));
        // Kept to open what the responder still seals with it until it hears us on the new.
        self.previous = old;
        self.stats.handshakes += 1;
        Ok(None)
    }
}

enum Opened {
    Frame(usize),
    Replayed,
    Unauthenticated,
}

/// Opens a data datagram with session `e`'s keys (its replay window first).
fn open_with(e: &mut Established, nonce: u64, datagram: &[u8], out: &mut [u8]) -> Opened {
    if !e.replay.is_new(nonce) {
        return Opened::Replayed;
    }
    let (header, body) = datagram.split_at(9);
    match e.state.read_message_with_additional_data(nonce, header, body, out) {
        Ok(n) => {
            e.replay.accept(nonce);
            Opened::Frame(n)
        }
        Err(_) => Opened::Unauthenticated,
    }
}

fn params(psk: bool) -> NoiseParams {
    let pattern = if psk { NOISE_PATTERN_PSK } else { NOISE_PATTERN };
    pattern.parse().expect("a valid Noise pattern")
}

fn builder(config: &SecureConfig) -> Result<Builder<'_>, SecureError> {
    let mut b = crypto::builder(params(config.psk.is_some()))
        .local_private_key(&config.local.private)
        .map_err(noise)?;
    if let Role::Initiator { responder } = &config.role {
        b = b.remote_public_key(responder).map_err(noise)?;
    }
    if let Some(psk) = &config.psk {
        b = b.psk(1, psk).map_err(noise)?;
    }
    Ok(b)
}

/// The primitives under the Noise handshake: snow's (ring's ChaCha20-Poly1305, BLAKE2s and
/// X25519 from snow's default resolver) in every build but a fuzzing one.
///
/// Under `cargo fuzz` (`--cfg fuzzing`) X25519 is swapped for `StandIn`, a cheap
/// commutative function with the same key sizes: the X25519 operations were 90 % of the
/// `handshake` target's time (about 10 per handshake, 80 µs each), and the target fuzzes this
/// module's state machine and snow's message processing, not the curve. Everything else
/// (AEAD, hash, the replay window, the timestamps) is the real code. docs/FUZZING.md says so.
mod crypto {
    use snow::Builder;
    use snow::params::NoiseParams;
    use snow::resolvers::CryptoResolver;

    use super::{KEY_LEN, SecureError, key};

    /// A handshake builder on this build's primitives.
    pub(super) fn builder<'a>(params: NoiseParams) -> Builder<'a> {
        #[cfg(not(fuzzing))]
        {
            Builder::new(params)
        }
        #[cfg(fuzzing)]
        {
            Builder::with_resolver(params, Box::new(stand_in::Resolver))
        }
    }

    /// The public key of `private` on this build's DH.
    pub(super) fn public_key(private: &[u8; KEY_LEN]) -> Result<[u8; KEY_LEN], SecureError> {
        #[cfg(not(fuzzing))]
        let resolver = snow::resolvers::DefaultResolver;
        #[cfg(fuzzing)]
        let resolver = stand_in::Resolver;
        let mut dh = resolver
            .resolve_dh(&snow::params::DHChoice::Curve25519)
            .ok_or_else(|| SecureError::Noise("no X25519 implementation".into()))?;
        dh.set(private);
        key(dh.pubkey())
    }

    #[cfg(fuzzing)]
    mod stand_in {
        use snow::params::{CipherChoice, DHChoice, HashChoice};
        use snow::resolvers::{CryptoResolver, DefaultResolver, FallbackResolver, RingResolver};
        use snow::types::{Cipher, Dh, Hash, Random};

        use super::KEY_LEN;

        /// snow's resolver with X25519 replaced by [`StandIn`].
        pub(in super::super) struct Resolver;

        impl CryptoResolver for Resolver {
            fn resolve_rng(&self) -> Option<Box<dyn Random>> {
                DefaultResolver.resolve_rng()
            }
            fn resolve_dh(&self, _choice: &DHChoice) -> Option<Box<dyn Dh>> {
                Some(Box::new(StandIn::default()))
            }
            fn resolve_hash(&self, choice: &HashChoice) -> Option<Box<dyn Hash>> {
                real().resolve_hash(choice)
            }
            fn resolve_cipher(&self, choice: &CipherChoice) -> Option<Box<dyn Cipher>> {
                real().resolve_cipher(choice)
            }
        }

        fn real() -> FallbackResolver {
            FallbackResolver::new(Box::new(RingResolver), Box::new(DefaultResolver))
        }

        /// A stand-in for X25519 for fuzzing only, with no security at all: the public key
        /// is the private key with its bits flipped, and the shared secret of a private key
        /// `a` and a public key `!b` is `a XOR b` byte by byte (rotated by one so that no
        /// secret is all zeros), so both ends compute the same secret, as with a real DH.
        #[derive(Default)]
        struct StandIn {
            private: [u8; KEY_LEN],
            public: [u8; KEY_LEN],
        }

        impl Dh for StandIn {
            fn name(&self) -> &'static str {
                "25519"
            }
            fn pub_len(&self) -> usize {
                KEY_LEN
            }
            fn priv_len(&self) -> usize {
                KEY_LEN
            }
            fn set(&mut self, privkey: &[u8]) {
                self.private.copy_from_slice(&privkey[..KEY_LEN]);
                for (p, s) in self.public.iter_mut().zip(&self.private) {
                    *p = !s;
                }
            }
            fn generate(&mut self, rng: &mut dyn Random) -> Result<(), snow::Error> {
                let mut private = [0u8; KEY_LEN];
                rng.try_fill_bytes(&mut private)?;
                self.set(&private);
                Ok(())
            }
            fn pubkey(&self) -> &[u8] {
                &self.public
            }
            fn privkey(&self) -> &[u8] {
                &self.private
            }
            fn dh(&self, pubkey: &[u8], out: &mut [u8]) -> Result<(), snow::Error> {
                for i in 0..KEY_LEN {
                    out[i] = (self.private[i] ^ !pubkey[i]).wrapping_add(i as u8 + 1);
                }
                Ok(())
            }
        }
    }
}

fn noise(e: snow::Error) -> SecureError {
    SecureError::Noise(e.to_string())
}

fn key(bytes: &[u8]) -> Result<[u8; KEY_LEN], SecureError> {
    bytes.try_into().map_err(|_| SecureError::Noise(format!("a key of {} bytes", bytes.len())))
}

/// Nanoseconds since the Unix epoch (the first message's timestamp).
fn wall_clock_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// `bytes` as lowercase hex.
pub fn to_hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// A key from 64 hex digits (surrounding whitespace ignored).
pub fn key_from_hex(text: &str) -> Result<[u8; KEY_LEN], String> {
    let text = text.trim();
    if text.len() != 2 * KEY_LEN || !text.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(format!("a key is {} hex digits, got {:?}", 2 * KEY_LEN, shorten(text)));
    }
    let mut out = [0u8; KEY_LEN];
    for (i, o) in out.iter_mut().enumerate() {
        *o = u8::from_str_radix(&text[2 * i..2 * i + 2], 16).expect("checked hex");
    }
    if out == [0; KEY_LEN] {
        // A placeholder, not a key: as a public key it is a point of small order (u = 0),
        // with which every Diffie-Hellman result is zero and known to anyone.
        return Err("a key of all zeros is a placeholder, not a key".into());
    }
    Ok(out)
}

fn shorten(text: &str) -> String {
    text.chars().take(20).collect()
}
