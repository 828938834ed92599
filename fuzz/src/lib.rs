//! What the steadyhand fuzz targets share: a reader over libFuzzer's bytes, the *op stream*
//! the endpoint and node targets decode their input into, and the fixed set-ups (scenario,
//! device limits, session ids) they fuzz. `gen_seeds` writes its seeds with [`OpWriter`],
//! the inverse of [`Ops`], so the seeds and the targets cannot drift apart.
//!
//! # The op stream
//!
//! The input is a sequence of ops, each an opcode byte (taken modulo [`OP_COUNT`]) and its
//! arguments; bytes missing at the end read as zeros, so every input is a valid stream.
//!
//! | opcode | op | arguments |
//! |---:|---|---|
//! | 0 | [`Op::Tick`]: advance the clock, then run one tick / poll | time byte ([`advance`]) |
//! | 1 | [`Op::Wait`]: advance the clock only (datagrams arriving between ticks) | time byte |
//! | 2 | [`Op::Raw`]: one datagram, exactly these bytes | route byte, length byte, bytes |
//! | 3 | [`Op::Repaired`]: one datagram whose last 4 bytes are replaced by the CRC-32C of the others | route byte, length byte, bytes |
//! | 4 | [`Op::Packet`]: a well-formed packet built from fields ([`PacketBuilder`]), encoded | route byte, fields |
//! | 5 | [`Op::Decoded`]: the same, handed over already decoded (it may hold NaN, ∞ or a bad dof, which no frame can) | route byte, fields |
//! | 6 | [`Op::Control`]: a target-specific control action (a node's handshake timer, a shared VE's `bind_peer`) | one byte |
//! | 7 | [`Op::Close`]: the node ends its session (later ticks must be refused) | none |
//!
//! Raw datagrams reach the decoder's early checks; the CRC repair gets mutated frames past
//! the checksum to the semantic checks; built packets reach the nodes' session, newest-wins,
//! plausibility and safety logic, which random bytes almost never would.

use std::time::Duration;

use steadyhand_core::analysis::HandImpedance;
use steadyhand_transport::{
    ANY_USER, Body, DeviceState, EnvironmentForce, MAX_DOF, Packet, PacketKind, Refusal,
};

/// Number of opcodes; an opcode byte is taken modulo this.
pub const OP_COUNT: u8 = 8;

/// The device node's session id in every target (so a built packet can name it).
pub const DEVICE_SESSION: u64 = 0xD0_0001;
/// The VE node's session id in every target.
pub const VE_SESSION: u64 = 0xE0_0001;
/// The device's force limit (N) in the device-node target.
pub const MAX_FORCE: f64 = 20.0;
/// Relative slack on `‖force‖ ≤ max_force`: the limiter scales a vector by
/// `max_force / ‖f‖`, whose norm may exceed `max_force` by a rounding error.
pub const FORCE_TOLERANCE: f64 = 1e-9;

/// A reader over the fuzzer's bytes that never fails: past the end, everything reads as 0.
#[derive(Debug, Clone)]
pub struct Input<'a> {
    data: &'a [u8],
}

impl<'a> Input<'a> {
    /// A reader over `data`.
    pub fn new(data: &'a [u8]) -> Self {
        Self { data }
    }

    /// Whether every byte was read.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Up to `n` bytes (fewer at the end).
    pub fn bytes(&mut self, n: usize) -> &'a [u8] {
        let (head, tail) = self.data.split_at(n.min(self.data.len()));
        self.data = tail;
        head
    }

    /// One byte.
    pub fn u8(&mut self) -> u8 {
        self.bytes(1).first().copied().unwrap_or(0)
    }

    /// A little-endian u16.
    pub fn u16(&mut self) -> u16 {
        let mut b = [0u8; 2];
        let got = self.bytes(2);
        b[..got.len()].copy_from_slice(got);
        u16::from_le_bytes(b)
    }

    /// A little-endian u64.
    pub fn u64(&mut self) -> u64 {
        let mut b = [0u8; 8];
        let got = self.bytes(8);
        b[..got.len()].copy_from_slice(got);
        u64::from_le_bytes(b)
    }

    /// A length byte, then that many bytes: one datagram.
    pub fn chunk(&mut self) -> &'a [u8] {
        let n = usize::from(self.u8());
        self.bytes(n)
    }

    /// A float that is usually a plausible physical value (a 16-bit mantissa times a power
    /// of ten from 10⁻⁵ to 10²), and for a tag byte ≥ 0xE0 any 64 bits (NaN, ∞, 1e308 …).
    pub fn f64(&mut self) -> f64 {
        let tag = self.u8();
        if tag >= 0xE0 {
            return f64::from_bits(self.u64());
        }
        let mantissa = f64::from(self.u16() as i16);
        mantissa * 10f64.powi(i32::from(tag % 8) - 5)
    }
}

/// The clock step a time byte encodes: 0–15 ms for most values (ticks are 1 ms), and for a
/// byte ≥ 0xC0 a multiple of 50 ms up to 3.2 s, to cross the watchdog, silence, takeover and
/// re-handshake timeouts.
pub fn advance(byte: u8) -> Duration {
    if byte >= 0xC0 {
        Duration::from_millis(50 * u64::from(byte - 0xBF))
    } else {
        Duration::from_millis(u64::from(byte & 0x0F))
    }
}

/// Writes the CRC-32C of `frame[..len − 4]` into its last 4 bytes (as the packet module
/// does), so a mutated frame gets past the checksum; frames shorter than 4 bytes stay as
/// they are.
pub fn repair_crc(frame: &mut [u8]) {
    if let Some(body_len) = frame.len().checked_sub(4) {
        let crc = crc32c::crc32c(&frame[..body_len]);
        frame[body_len..].copy_from_slice(&crc.to_le_bytes());
    }
}

/// One op of the stream (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Op<'a> {
    /// Advance the clock by this much, then tick.
    Tick(Duration),
    /// Advance the clock by this much.
    Wait(Duration),
    /// A datagram as given, from `route`.
    Raw {
        /// Which peer or user it comes from (targets with one peer ignore it).
        route: u8,
        /// The datagram.
        bytes: &'a [u8],
    },
    /// A datagram to hand over after [`repair_crc`].
    Repaired {
        /// Which peer or user it comes from.
        route: u8,
        /// The datagram before the repair.
        bytes: &'a [u8],
    },
    /// A packet built from fields, to be encoded (handed over decoded if it cannot be).
    Packet {
        /// Which peer or user it comes from.
        route: u8,
        /// The packet.
        packet: Packet,
    },
    /// A packet built from fields, handed over decoded.
    Decoded {
        /// Which peer or user it comes from.
        route: u8,
        /// The packet.
        packet: Packet,
    },
    /// A target-specific control action with its argument.
    Control(u8),
    /// End the session.
    Close,
}

/// Decodes an op stream; an iterator over [`Op`]s until the input is used up.
#[derive(Debug)]
pub struct Ops<'a> {
    input: Input<'a>,
    builder: PacketBuilder,
    now: Duration,
}

impl<'a> Ops<'a> {
    /// The ops of `input`, for packets of `dof` degrees of freedom.
    pub fn new(input: Input<'a>, dof: u8) -> Self {
        Self { input, builder: PacketBuilder::new(dof), now: Duration::ZERO }
    }

    /// The clock: the sum of every advance so far (monotone by construction).
    pub fn now(&self) -> Duration {
        self.now
    }
}

impl<'a> Iterator for Ops<'a> {
    type Item = Op<'a>;

    fn next(&mut self) -> Option<Op<'a>> {
        if self.input.is_empty() {
            return None;
        }
        let input = &mut self.input;
        Some(match input.u8() % OP_COUNT {
            0 => {
                let d = advance(input.u8());
                self.now += d;
                Op::Tick(d)
            }
            1 => {
                let d = advance(input.u8());
                self.now += d;
                Op::Wait(d)
            }
            2 => Op::Raw { route: input.u8(), bytes: input.chunk() },
            3 => Op::Repaired { route: input.u8(), bytes: input.chunk() },
            4 => {
                let route = input.u8();
                Op::Packet { route, packet: self.builder.read(input, self.now) }
            }
            5 => {
                let route = input.u8();
                Op::Decoded { route, packet: self.builder.read(input, self.now) }
            }
            6 => Op::Control(input.u8()),
            _ => Op::Close,
        })
    }
}

/// Builds packets from the fuzzer's bytes, most of them plausible: the node's dof, sequence
/// numbers near the previous one, timestamps near the clock, one of a few session ids, and
/// floats of physical size ([`Input::f64`]); each field has an escape to any value.
#[derive(Debug, Clone)]
pub struct PacketBuilder {
    dof: u8,
    sequence: u64,
}

/// Session ids a built packet names, by a selector byte below 0xF0.
pub const SESSIONS: [u64; 4] = [DEVICE_SESSION, VE_SESSION, 1, 2];

impl PacketBuilder {
    /// A builder of packets of `dof` degrees of freedom, numbering from 0.
    pub fn new(dof: u8) -> Self {
        Self { dof, sequence: 0 }
    }

    fn session(input: &mut Input<'_>) -> u64 {
        match input.u8() {
            b @ 0..0xF0 => SESSIONS[usize::from(b) % SESSIONS.len()],
            _ => input.u64(),
        }
    }

    fn timestamp(input: &mut Input<'_>, now: Duration) -> u64 {
        let now_ns = u64::try_from(now.as_nanos()).unwrap_or(u64::MAX);
        match input.u8() {
            b @ 0..0x80 => now_ns.saturating_sub(u64::from(b) * 1_000_000),
            _ => input.u64(),
        }
    }

    /// One packet: kind, dof, sequence, timestamps and the kind's body (module docs).
    pub fn read(&mut self, input: &mut Input<'_>, now: Duration) -> Packet {
        let kind = input.u8() % 6 + 1;
        let dof = match input.u8() {
            0..0xF0 => self.dof,
            b => b & 0x0F,
        };
        self.sequence = match input.u8() {
            b @ 0..0x80 => self.sequence.wrapping_add_signed(i64::from(b) - 0x20),
            _ => input.u64(),
        };
        let sent_ns = Self::timestamp(input, now);
        let echo_ns = Self::timestamp(input, now);
        let d = usize::from(dof).min(MAX_DOF);
        let body = match PacketKind::from_byte(kind).expect("1..=6 is a kind") {
            PacketKind::Hello => Body::Hello {
                session_id: Self::session(input),
                rate_hz: input.f64(),
                user: input.u16(),
                users: input.u16(),
            },
            PacketKind::Bye => Body::Bye { session_id: Self::session(input) },
            PacketKind::Heartbeat => Body::Heartbeat,
            PacketKind::DeviceState => {
                let mut s = DeviceState::default();
                s.x[..d].iter_mut().for_each(|c| *c = input.f64());
                s.v[..d].iter_mut().for_each(|c| *c = input.f64());
                s.energy = input.f64();
                if input.u8() % 2 == 1 {
                    s.hand = Some(HandImpedance { stiffness: input.f64(), damping: input.f64() });
                }
                Body::DeviceState(s)
            }
            PacketKind::EnvironmentForce => {
                let mut e = EnvironmentForce::default();
                e.f[..d].iter_mut().for_each(|c| *c = input.f64());
                e.energy = input.f64();
                Body::EnvironmentForce(e)
            }
            PacketKind::Refused => Body::Refused {
                session_id: Self::session(input),
                user: input.u16(),
                users: input.u16(),
                reason: Refusal::from_byte(input.u8() % 5 + 1).expect("1..=5 is a refusal"),
            },
        };
        Packet { dof, sequence: self.sequence, sent_ns, echo_ns, body }
    }
}

/// Writes op streams that [`Ops`] reads back (the seed generator's side).
#[derive(Debug, Default, Clone)]
pub struct OpWriter {
    bytes: Vec<u8>,
}

impl OpWriter {
    /// An empty stream.
    pub fn new() -> Self {
        Self::default()
    }

    /// [`Op::Tick`] of `ms` milliseconds (0–15).
    pub fn tick(&mut self, ms: u8) -> &mut Self {
        self.bytes.extend([0, ms & 0x0F]);
        self
    }

    /// [`Op::Wait`] of a time byte (see [`advance`]).
    pub fn wait(&mut self, time_byte: u8) -> &mut Self {
        self.bytes.extend([1, time_byte]);
        self
    }

    /// [`Op::Raw`]: `frame` (at most 255 bytes) from `route`.
    pub fn raw(&mut self, route: u8, frame: &[u8]) -> &mut Self {
        let len = u8::try_from(frame.len()).expect("a frame of at most 255 bytes");
        self.bytes.extend([2, route, len]);
        self.bytes.extend_from_slice(frame);
        self
    }

    /// [`Op::Close`].
    pub fn close(&mut self) -> &mut Self {
        self.bytes.push(7);
        self
    }

    /// The stream.
    pub fn finish(&self) -> Vec<u8> {
        self.bytes.clone()
    }
}

/// The user a device asks for in the node targets' Hellos: any free one.
pub const DEVICE_USER: u16 = ANY_USER;

/// Whether every component a packet carries is finite (what every packet a node hands up or
/// sends must be).
pub fn packet_is_finite(p: &Packet) -> bool {
    let d = usize::from(p.dof).min(MAX_DOF);
    match &p.body {
        Body::Hello { rate_hz, .. } => rate_hz.is_finite(),
        Body::DeviceState(s) => {
            s.x[..d].iter().chain(&s.v[..d]).all(|c| c.is_finite())
                && s.energy.is_finite()
                && s.hand.is_none_or(|h| h.stiffness.is_finite() && h.damping.is_finite())
        }
        Body::EnvironmentForce(e) => e.f[..d].iter().all(|c| c.is_finite()) && e.energy.is_finite(),
        Body::Bye { .. } | Body::Heartbeat | Body::Refused { .. } => true,
    }
}
