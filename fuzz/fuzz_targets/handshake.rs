//! Fuzz target `handshake`: the sans-IO Noise IK channel [`SecureChannel`]
//! (`steadyhand_transport::secure`), with fixed static keys so that inputs mean the same
//! thing on every run (the ephemeral keys and the first message's clock are still fresh each
//! time, as the channel makes them itself). The first byte picks the mode and whether both
//! ends hold a pre-shared key:
//!
//! - **responder** (mode 0): a VE's responder fed arbitrary datagrams, clock steps and seal
//!   attempts. It must never fail, never open a data datagram (none can authenticate without
//!   a session key nobody else holds), only ever send Response or Reject datagrams, and
//!   seal exactly when it is established (a seed's captured first message of the authorised
//!   device may legitimately establish it: a fresh responder has no newer timestamp to
//!   refuse it with).
//! - **initiator** (mode 1): a device's initiator, after it sent its first message, fed
//!   arbitrary datagrams and clock steps. Nothing unauthenticated may ever establish it or
//!   open as data; it may only fail with `Rejected` (Rejects and unreadable answers, which
//!   come unauthenticated, end a pending handshake by design once repeated), and it only ever
//!   sends first messages.
//! - **pair** (mode 2): a genuine initiator and responder on a network the input controls:
//!   deliver (one, or everything until the wire is quiet, at most [`DELIVERY_ROUNDS`] rounds),
//!   drop, replay, bit-flip or truncate the datagrams in flight, inject arbitrary ones,
//!   advance the clock, seal frames. Asserts authenticity: a datagram opens only if it
//!   is exactly one the peer sealed, to exactly the frame sealed, and at most once (replay
//!   window); the initiator is established only after it read a genuine Response, the
//!   responder only after it read a genuine first message; the responder never fails.
//!
//! Only `SecureChannel::{new, handle_datagram, poll, poll_transmit, seal, is_established,
//! stats}` are used.
//!
//! Built by `cargo fuzz` (`--cfg fuzzing`), the channel runs on a stand-in for X25519 (cheap,
//! commutative, no security: `crypto` in `steadyhand_transport::secure`); the AEAD, the hash,
//! snow's message processing and the channel's state machine are the real ones. Real X25519
//! was 90 % of this target's time (ten scalar multiplications per handshake): 405 exec/s with
//! it, about 10⁴ without (docs/FUZZING.md).
//!
//! Every mode also ends its input once [`HANDSHAKE_BUDGET`] handshake datagrams (first
//! messages and Responses, sent or handed to an end) have passed: an input that replays dozens
//! of handshakes explores little that two or three do not (a re-handshake, a forged answer in
//! the middle of one, a replayed first message).
#![no_main]

use std::collections::{HashSet, VecDeque};
use std::sync::OnceLock;
use std::time::Duration;

use libfuzzer_sys::fuzz_target;
use steadyhand_fuzz::{Input, advance};
use steadyhand_transport::secure::{
    KEY_LEN, Role, SEAL_OVERHEAD, SecureChannel, SecureConfig, SecureError, StaticKeys,
};

/// The datagram kinds (byte 0), as in the module docs of `secure`.
const INIT: u8 = 1;
const RESPONSE: u8 = 2;
const REJECT: u8 = 4;

/// Room for any datagram a 255-byte chunk can be, opened or sealed.
const BUF: usize = 512;
/// Datagrams kept in flight per direction and for replays.
const IN_FLIGHT: usize = 64;
/// Rounds (one datagram each way) of the deliver-everything op.
const DELIVERY_ROUNDS: usize = 8;
/// Handshake datagrams (sent or received) after which an input ends (module docs).
const HANDSHAKE_BUDGET: u32 = 12;

/// What is left of an input's [`HANDSHAKE_BUDGET`].
struct Budget(u32);

impl Budget {
    fn new() -> Self {
        Budget(HANDSHAKE_BUDGET)
    }

    /// Counts `datagram` if it is a first message or a Response (the kinds that cost X25519
    /// operations to write or read).
    fn count(&mut self, datagram: &[u8]) {
        if matches!(datagram.first(), Some(&INIT) | Some(&RESPONSE)) {
            self.0 = self.0.saturating_sub(1);
        }
    }

    fn is_spent(&self) -> bool {
        self.0 == 0
    }
}

/// The fixed keys: the VE's, the authorised device's, and the pre-shared key.
struct Keys {
    responder: StaticKeys,
    initiator: StaticKeys,
}

fn keys() -> &'static Keys {
    static KEYS: OnceLock<Keys> = OnceLock::new();
    KEYS.get_or_init(|| Keys {
        responder: StaticKeys::from_private([1; KEY_LEN]).expect("a key"),
        initiator: StaticKeys::from_private([2; KEY_LEN]).expect("a key"),
    })
}

const PSK: [u8; KEY_LEN] = [7; KEY_LEN];

fn responder(psk: Option<[u8; KEY_LEN]>) -> SecureChannel {
    let k = keys();
    let role = Role::Responder { authorized: vec![k.initiator.public] };
    SecureChannel::new(SecureConfig { local: k.responder.clone(), role, psk }).expect("valid keys")
}

fn initiator(psk: Option<[u8; KEY_LEN]>) -> SecureChannel {
    let k = keys();
    let role = Role::Initiator { responder: k.responder.public };
    SecureChannel::new(SecureConfig { local: k.initiator.clone(), role, psk }).expect("valid keys")
}

/// Mode 0: a responder fed anything.
fn lone_responder(mut input: Input<'_>, psk: Option<[u8; KEY_LEN]>) {
    let mut r = responder(psk);
    let (mut now, mut out, mut sealed) = (Duration::ZERO, [0u8; BUF], [0u8; BUF]);
    let mut budget = Budget::new();
    while !input.is_empty() && !budget.is_spent() {
        match input.u8() % 3 {
            0 => {
                let datagram = input.chunk();
                budget.count(datagram);
                let got = r.handle_datagram(now, datagram, &mut out);
                assert!(matches!(got, Ok(None)), "a responder fed garbage gave {got:?}");
            }
            1 => {
                now += advance(input.u8());
                r.poll(now).expect("a responder's timers never fail");
            }
            _ => {
                let sealed_ok = r.seal(input.chunk(), &mut sealed).is_ok();
                assert_eq!(sealed_ok, r.is_established());
            }
        }
        while let Some(d) = r.poll_transmit() {
            budget.count(&d);
            assert!(
                d.first() == Some(&RESPONSE) || (d.first() == Some(&REJECT) && d.len() == 2),
                "a responder sent {d:02x?}"
            );
        }
    }
    assert_eq!(r.stats().opened, 0, "garbage opened as data");
}

/// Mode 1: an initiator that sent its first message, fed anything.
fn lone_initiator(mut input: Input<'_>, psk: Option<[u8; KEY_LEN]>) {
    let mut i = initiator(psk);
    let (mut now, mut out, mut sealed) = (Duration::ZERO, [0u8; BUF], [0u8; BUF]);
    i.poll(now).expect("the first message");
    let first = i.poll_transmit().expect("the first message is queued");
    assert_eq!(first.first(), Some(&INIT));
    let mut budget = Budget::new();
    budget.count(&first);
    while !input.is_empty() && !budget.is_spent() {
        match input.u8() % 3 {
            0 => {
                let datagram = input.chunk();
                budget.count(datagram);
                match i.handle_datagram(now, datagram, &mut out) {
                    Ok(None) | Err(SecureError::Rejected(_)) => {}
                    got => panic!("an initiator fed garbage gave {got:?}"),
                }
            }
            1 => {
                now += advance(input.u8());
                i.poll(now).expect("an initiator's timers never fail");
            }
            _ => assert_eq!(i.seal(input.chunk(), &mut sealed), Err(SecureError::NotEstablished)),
        }
        assert!(!i.is_established(), "garbage established the initiator");
        while let Some(d) = i.poll_transmit() {
            budget.count(&d);
            assert_eq!(d.first(), Some(&INIT), "an initiator sent {d:02x?}");
        }
    }
    assert_eq!(i.stats().opened, 0, "garbage opened as data");
    assert_eq!(i.stats().handshakes, 0, "garbage completed a handshake");
}

/// One datagram on the wire of mode 2.
#[derive(Clone)]
struct Datagram {
    id: usize,
    bytes: Vec<u8>,
    /// The frame sealed into it (a data datagram), or `None` (a handshake datagram).
    sealed: Option<Vec<u8>>,
}

const I: usize = 0;
const R: usize = 1;

/// Mode 2: both ends on a network the input controls.
struct Pair {
    ends: [SecureChannel; 2],
    /// Datagrams in flight *to* end `I` and end `R`.
    to: [VecDeque<Datagram>; 2],
    /// Past genuine datagrams and their destination, for replays.
    history: VecDeque<(usize, Datagram)>,
    next_id: usize,
    /// (receiving end, datagram id) of every datagram that opened.
    opened: HashSet<(usize, usize)>,
    /// Whether end I read a genuine Response / end R a genuine first message.
    genuine_handshake: [bool; 2],
    now: Duration,
    out: [u8; BUF],
    budget: Budget,
}

impl Pair {
    fn new(psk: Option<[u8; KEY_LEN]>) -> Self {
        let mut pair = Pair {
            ends: [initiator(psk), responder(psk)],
            to: [VecDeque::new(), VecDeque::new()],
            history: VecDeque::new(),
            next_id: 0,
            opened: HashSet::new(),
            genuine_handshake: [false; 2],
            now: Duration::ZERO,
            out: [0u8; BUF],
            budget: Budget::new(),
        };
        pair.poll();
        pair
    }

    /// Puts `bytes`, sent by end `from`, on the wire to the other end.
    fn send(&mut self, from: usize, bytes: Vec<u8>, sealed: Option<Vec<u8>>) {
        self.budget.count(&bytes);
        let d = Datagram { id: self.next_id, bytes, sealed };
        self.next_id += 1;
        let to = 1 - from;
        if self.to[to].len() == IN_FLIGHT {
            self.to[to].pop_front();
        }
        if self.history.len() == IN_FLIGHT {
            self.history.pop_front();
        }
        self.history.push_back((to, d.clone()));
        self.to[to].push_back(d);
    }

    /// Moves what both ends want to send onto the wire.
    fn collect(&mut self) {
        for from in [I, R] {
            while let Some(bytes) = self.ends[from].poll_transmit() {
                self.send(from, bytes, None);
            }
        }
    }

    fn poll(&mut self) {
        for end in [I, R] {
            self.ends[end].poll(self.now).expect("timers never fail");
        }
        self.collect();
    }

    /// Hands `bytes` to end `to`; `genuine`: the datagram `d` exactly as its sender sent it.
    fn deliver(&mut self, to: usize, bytes: &[u8], genuine: Option<&Datagram>) {
        self.budget.count(bytes);
        match self.ends[to].handle_datagram(self.now, bytes, &mut self.out) {
            Ok(Some(n)) => {
                let d = genuine
                    .unwrap_or_else(|| panic!("a forged datagram {bytes:02x?} opened at end {to}"));
                let sealed = d.sealed.as_deref().expect("only data datagrams open");
                assert_eq!(&self.out[..n], sealed, "a datagram opened to another frame");
                assert!(self.opened.insert((to, d.id)), "datagram {} opened twice", d.id);
            }
            Ok(None) => {}
            // A Reject, or an answer that does not authenticate, ends a pending attempt.
            Err(SecureError::Rejected(_)) if to == I => {}
            Err(e) => panic!("end {to} failed: {e}"),
        }
        if genuine.is_some() {
            let kind = if to == I { RESPONSE } else { INIT };
            if bytes.first() == Some(&kind) {
                self.genuine_handshake[to] = true;
            }
        }
        for end in [I, R] {
            assert!(
                !self.ends[end].is_established() || self.genuine_handshake[end],
                "end {end} established without a genuine handshake message"
            );
        }
        self.collect();
    }

    fn deliver_front(&mut self, to: usize) {
        if let Some(d) = self.to[to].pop_front() {
            self.deliver(to, &d.bytes.clone(), Some(&d));
        }
    }

    fn step(&mut self, input: &mut Input<'_>) {
        let op = input.u8();
        let side = usize::from(op >> 3 & 1);
        match op % 8 {
            0 => self.deliver_front(side),
            1 => {
                self.to[side].pop_front();
            }
            2 => {
                // Intercepted and altered (the original stays in flight).
                let (at, xor, truncate) = (usize::from(input.u8()), input.u8(), op & 0x10 != 0);
                if let Some(d) = self.to[side].front() {
                    let mut bytes = d.bytes.clone();
                    if !bytes.is_empty() {
                        let at = at % bytes.len();
                        if truncate {
                            bytes.truncate(at);
                        } else {
                            bytes[at] ^= xor.max(1);
                        }
                    }
                    self.deliver(side, &bytes, None);
                }
            }
            3 => {
                let bytes = input.chunk().to_vec();
                self.deliver(side, &bytes, None);
            }
            4 => {
                self.now += advance(input.u8());
                self.poll();
            }
            5 => {
                let frame = input.chunk().to_vec();
                let mut sealed = [0u8; BUF];
                match self.ends[side].seal(&frame, &mut sealed) {
                    Ok(n) => {
                        assert!(self.ends[side].is_established());
                        assert_eq!(n, frame.len() + SEAL_OVERHEAD);
                        self.send(side, sealed[..n].to_vec(), Some(frame));
                    }
                    Err(SecureError::NotEstablished) => assert!(!self.ends[side].is_established()),
                    Err(e) => panic!("seal failed: {e}"),
                }
            }
            6 => {
                if !self.history.is_empty() {
                    let k = usize::from(input.u8()) % self.history.len();
                    let (to, d) = self.history[k].clone();
                    self.deliver(to, &d.bytes, Some(&d));
                }
            }
            _ => {
                // Everything in flight and the answers to it, until the wire is quiet or for
                // DELIVERY_ROUNDS rounds (a handshake needs two; more only multiply X25519
                // operations: fuzz/regressions/handshake/README.md).
                for _ in 0..DELIVERY_ROUNDS {
                    if self.to[I].is_empty() && self.to[R].is_empty() || self.budget.is_spent() {
                        break;
                    }
                    self.deliver_front(I);
                    self.deliver_front(R);
                }
            }
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let mut input = Input::new(data);
    let setup = input.u8();
    let psk = (setup & 0x80 != 0).then_some(PSK);
    match setup % 3 {
        0 => lone_responder(input, psk),
        1 => lone_initiator(input, psk),
        _ => {
            let mut pair = Pair::new(psk);
            while !input.is_empty() && !pair.budget.is_spent() {
                pair.step(&mut input);
            }
        }
    }
});
