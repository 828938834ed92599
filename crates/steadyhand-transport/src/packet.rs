//! The steadyhand wire format: one fixed header, a small payload of little-endian values and a
//! CRC-32C trailer.
//!
//! Every link ([`crate::link::Link`]) carries exactly these frames, so UDP, iceoryx2 and the
//! in-process link are interchangeable.
//!
//! # Layout
//!
//! All integers and floats are little-endian. Offsets are in bytes.
//!
//! | offset | size | field                                                          |
//! |-------:|-----:|----------------------------------------------------------------|
//! |      0 |    4 | magic, the ASCII bytes `SHND`                                  |
//! |      4 |    1 | version, [`VERSION`] (= 2)                                     |
//! |      5 |    1 | kind ([`PacketKind`]: 1 Hello, 2 Bye, 3 Heartbeat, 4 DeviceState, 5 EnvironmentForce, 6 Refused) |
//! |      6 |    1 | dof, degrees of freedom, `1..=`[`MAX_DOF`]                     |
//! |      7 |    1 | flags: bit 0 [`FLAG_HAND`] on a DeviceState (it carries a hand estimate); otherwise 0 |
//! |      8 |    8 | sequence number (u64), per sender; counts its state packets (one per tick), control packets repeat the current one |
//! |     16 |    8 | sender's monotonic timestamp in ns (u64)                       |
//! |     24 |    8 | echo of the peer's last timestamp in ns (u64), 0 if none yet   |
//! |     32 |    2 | payload length `n` in bytes (u16)                              |
//! |     34 |    2 | reserved, must be 0                                            |
//! |     36 |  `n` | payload (see below)                                            |
//! | 36 + n |    4 | CRC-32C (Castagnoli) of bytes `0 .. 36 + n` (u32)              |
//!
//! Payloads (`d` = dof; only the `d` used components of each vector are on the wire):
//!
//! | kind             | payload                                               | length        |
//! |------------------|-------------------------------------------------------|---------------|
//! | Hello            | `session_id: u64`, `rate_hz: f64`, seat word: `user: u16`, `users: u16`, 4 zero bytes | 24 |
//! | Bye              | `session_id: u64`                                     | 8             |
//! | Heartbeat        | (empty)                                               | 0             |
//! | DeviceState      | `x[0..d]: f64`, `v[0..d]: f64`, `energy: f64`; with [`FLAG_HAND`] then `K̂_h: f64`, `B̂_h: f64` | `8 (2d + 1)`, `+ 16` |
//! | EnvironmentForce | `f[0..d]: f64`, `energy: f64`                         | `8 (d + 1)`   |
//! | Refused          | `session_id: u64` (the refused one), word: `user: u16`, `users: u16`, `reason: u8` ([`Refusal`]: 1 full, 2 taken, 3 no such user, 4 another user's, 5 another DOF), 3 zero bytes | 16 |
//!
//! A Hello's seat says which user of a shared VE the session is: a device asks for `user`
//! ([`ANY_USER`] = the next free one) with `users` = 0; a VE answers with the user it gave
//! the device and how many it serves (a single-user VE: user 0 of 1). A VE that cannot seat
//! a device answers with Refused instead (server full, user taken, no such user).
//!
//! A DeviceState with [`FLAG_HAND`] carries the online hand estimate (K̂_h ≥ 0, B̂_h ≥ 0) the
//! device's model copy used for this sample (operator-aware MMSP, `[model.hand] estimate =
//! "online"`), so that the VE's copy applies the same one; without the flag a frame is
//! byte for byte what it was before the flag existed.
//!
//! The largest frame (a 6-DOF DeviceState with a hand estimate) is [`MAX_PACKET_LEN`] = 160
//! bytes.
//!
//! # Validation
//!
//! [`decode`] never panics. It checks, in this order: length, magic, version, kind, dof,
//! payload length for the kind and dof, total length (truncated / trailing bytes), checksum,
//! flags and reserved bytes, that every float is finite, that a hand estimate is not
//! negative, and that a seat word's padding is zero and a refusal's reason known; each failure
//! has its own
//! [`DecodeError`] variant. [`encode`] refuses non-finite values and a dof out of range, so an
//! encoder and decoder of this module always agree. Vector components beyond `dof` are not
//! sent; decoding fills them with zeros.

use steadyhand_core::analysis::HandImpedance;
use thiserror::Error;

/// The four magic bytes every frame starts with.
pub const MAGIC: [u8; 4] = *b"SHND";
/// The wire-format version this module writes and accepts.
pub const VERSION: u8 = 2;
/// A Hello's `user` asking for the next free user of a shared VE.
pub const ANY_USER: u16 = u16::MAX;
/// The most degrees of freedom a packet carries: the core's limit for scenarios and traces,
/// defined once there.
pub use steadyhand_core::MAX_DOF;
/// Size of the fixed header in bytes (everything before the payload).
pub const HEADER_LEN: usize = 36;
/// Size of the CRC-32C trailer in bytes.
pub const CRC_LEN: usize = 4;
/// The flags bit of a DeviceState that carries a hand estimate (K̂_h, B̂_h).
pub const FLAG_HAND: u8 = 1;
/// Payload bytes a hand estimate adds to a DeviceState.
pub const HAND_LEN: usize = 16;
/// The largest payload: a [`MAX_DOF`] DeviceState with a hand estimate,
/// `8 · (2 · 6 + 1) + 16` bytes.
pub const MAX_PAYLOAD_LEN: usize = 8 * (2 * MAX_DOF + 1) + HAND_LEN;
/// The largest encoded frame in bytes.
pub const MAX_PACKET_LEN: usize = HEADER_LEN + MAX_PAYLOAD_LEN + CRC_LEN;
/// The smallest encoded frame in bytes (a Heartbeat).
pub const MIN_PACKET_LEN: usize = HEADER_LEN + CRC_LEN;

/// The message kind byte at offset 5.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum PacketKind {
    /// Session start: announces session id and step rate.
    Hello = 1,
    /// Session end.
    Bye = 2,
    /// Keep-alive without payload.
    Heartbeat = 3,
    /// Device → VE: the master half's `x_h`, `ẋ_h` (and an energy value).
    DeviceState = 4,
    /// VE → device: the environment force `F_e` (and an energy value).
    EnvironmentForce = 5,
    /// VE → device: the device's session cannot be seated ([`Refusal`]).
    Refused = 6,
}

impl PacketKind {
    /// The kind for a wire byte, if it names one.
    pub fn from_byte(byte: u8) -> Option<Self> {
        match byte {
            1 => Some(Self::Hello),
            2 => Some(Self::Bye),
            3 => Some(Self::Heartbeat),
            4 => Some(Self::DeviceState),
            5 => Some(Self::EnvironmentForce),
            6 => Some(Self::Refused),
            _ => None,
        }
    }

    /// The kind's name in reports and the Python API: `hello`, `bye`, `heartbeat`,
    /// `device_state`, `environment_force`, `refused`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Hello => "hello",
            Self::Bye => "bye",
            Self::Heartbeat => "heartbeat",
            Self::DeviceState => "device_state",
            Self::EnvironmentForce => "environment_force",
            Self::Refused => "refused",
        }
    }

    /// Payload length in bytes for this kind at `dof` degrees of freedom (a DeviceState
    /// without a hand estimate: add [`HAND_LEN`] for one).
    pub fn payload_len(self, dof: usize) -> usize {
        match self {
            Self::Hello => 24,
            Self::Refused => 16,
            Self::Bye => 8,
            Self::Heartbeat => 0,
            Self::DeviceState => 8 * (2 * dof + 1),
            Self::EnvironmentForce => 8 * (dof + 1),
        }
    }

    /// Whether packets of this kind carry loop state (DeviceState, EnvironmentForce) rather
    /// than session control (Hello, Bye, Heartbeat, Refused).
    pub fn is_state(self) -> bool {
        matches!(self, Self::DeviceState | Self::EnvironmentForce)
    }
}

/// The master half's output, sent device → VE each step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DeviceState {
    /// Position `x_h = x_m + x_c`; the first `dof` entries are used.
    pub x: [f64; MAX_DOF],
    /// Velocity `ẋ_h`; the first `dof` entries are used.
    pub v: [f64; MAX_DOF],
    /// Energy value for passivity-based compensators, 0 otherwise.
    pub energy: f64,
    /// The online hand estimate (K̂_h, B̂_h), both ≥ 0, the device's model copy used for this
    /// sample ([`FLAG_HAND`]); none without one.
    pub hand: Option<HandImpedance>,
}

/// The environment's force, sent VE → device each step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EnvironmentForce {
    /// Force `F_e`; the first `dof` entries are used.
    pub f: [f64; MAX_DOF],
    /// Energy value for passivity-based compensators, 0 otherwise.
    pub energy: f64,
}

/// The kind-specific part of a packet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Body {
    /// Session start.
    Hello {
        /// Identifies the sender's session; a new id means the sender restarted.
        session_id: u64,
        /// The sender's step rate in Hz.
        rate_hz: f64,
        /// The user of a shared VE: asked for by a device ([`ANY_USER`]: any free one), given
        /// by a VE.
        user: u16,
        /// How many users the VE serves (a device sends 0).
        users: u16,
    },
    /// Session end.
    Bye {
        /// The session being ended.
        session_id: u64,
    },
    /// Keep-alive.
    Heartbeat,
    /// Device → VE state.
    DeviceState(DeviceState),
    /// VE → device force.
    EnvironmentForce(EnvironmentForce),
    /// VE → device: the session `session_id` asked for `user` and cannot be seated.
    Refused {
        /// The refused device session.
        session_id: u64,
        /// The user it asked for ([`ANY_USER`]: any).
        user: u16,
        /// How many users the VE serves.
        users: u16,
        /// Why.
        reason: Refusal,
    },
}

/// Why a VE refused a device session.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Refusal {
    /// Every user of the VE is taken.
    Full = 1,
    /// The user asked for is another device's.
    Taken = 2,
    /// The VE has no such user.
    NoSuchUser = 3,
    /// This device (its address, or its link) is another user of the VE.
    OtherUser = 4,
    /// The device has another number of degrees of freedom than the VE's users (the
    /// Refused carries the device's DOF in its header, so that the device can read it).
    OtherDof = 5,
}

impl Refusal {
    /// The refusal for a wire byte, if it names one.
    pub fn from_byte(byte: u8) -> Option<Self> {
        match byte {
            1 => Some(Self::Full),
            2 => Some(Self::Taken),
            3 => Some(Self::NoSuchUser),
            4 => Some(Self::OtherUser),
            5 => Some(Self::OtherDof),
            _ => None,
        }
    }

    /// The refusal in words, as a device reports it: `server full: 2 users`.
    pub fn describe(self, user: u16, users: u16) -> String {
        match self {
            Refusal::Full => format!("server full: {users} users"),
            Refusal::Taken => format!("user {user} is taken by another device"),
            Refusal::NoSuchUser if users == 0 => format!("no user {user}: the server has none"),
            Refusal::NoSuchUser => {
                format!("no user {user}: the server has {users} users (0..{})", users - 1)
            }
            Refusal::OtherUser => {
                format!("not user {user}: this device's address or link is another user's")
            }
            Refusal::OtherDof => {
                "the server's users have another number of degrees of freedom than this device"
                    .to_owned()
            }
        }
    }
}

impl Body {
    /// A device's Hello asking for any free user.
    pub fn hello(session_id: u64, rate_hz: f64) -> Self {
        Body::Hello { session_id, rate_hz, user: ANY_USER, users: 0 }
    }

    /// The wire kind of this body.
    pub fn kind(&self) -> PacketKind {
        match self {
            Body::Hello { .. } => PacketKind::Hello,
            Body::Bye { .. } => PacketKind::Bye,
            Body::Heartbeat => PacketKind::Heartbeat,
            Body::DeviceState(_) => PacketKind::DeviceState,
            Body::EnvironmentForce(_) => PacketKind::EnvironmentForce,
            Body::Refused { .. } => PacketKind::Refused,
        }
    }
}

/// One decoded (or to-be-encoded) message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Packet {
    /// Degrees of freedom, `1..=MAX_DOF`; also sent with control packets.
    pub dof: u8,
    /// Sender's sequence number; receivers keep the newest state (highest number).
    pub sequence: u64,
    /// Sender's monotonic clock at send time, in ns.
    pub sent_ns: u64,
    /// The `sent_ns` of the newest packet the sender had received from its peer, 0 if none.
    pub echo_ns: u64,
    /// Kind-specific contents.
    pub body: Body,
}

impl Packet {
    /// The wire kind of this packet.
    pub fn kind(&self) -> PacketKind {
        self.body.kind()
    }

    /// Encoded size in bytes (header + payload + checksum) if `dof` is valid.
    pub fn encoded_len(&self) -> usize {
        HEADER_LEN + self.payload_len(usize::from(self.dof)) + CRC_LEN
    }

    /// The flags byte this packet is sent with.
    pub fn flags(&self) -> u8 {
        match self.body {
            Body::DeviceState(DeviceState { hand: Some(_), .. }) => FLAG_HAND,
            _ => 0,
        }
    }

    fn payload_len(&self, dof: usize) -> usize {
        let hand = if self.flags() & FLAG_HAND != 0 { HAND_LEN } else { 0 };
        self.kind().payload_len(dof) + hand
    }
}

/// Why a packet could not be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum EncodeError {
    /// `dof` was 0 or above [`MAX_DOF`].
    #[error("dof {0} out of range 1..={MAX_DOF}")]
    DofOutOfRange(u8),
    /// A float to be sent was NaN or infinite; `index` counts the payload's 8-byte words.
    #[error("non-finite value in payload word {index}")]
    NonFinite {
        /// Index of the offending 8-byte payload word.
        index: usize,
    },
    /// A hand estimate to be sent was negative.
    #[error("negative hand estimate in payload word {index}")]
    NegativeHand {
        /// Index of the offending 8-byte payload word.
        index: usize,
    },
    /// The output buffer cannot hold the frame.
    #[error("buffer of {got} bytes is too small for a {needed}-byte frame")]
    BufferTooSmall {
        /// Bytes the frame needs.
        needed: usize,
        /// Bytes the buffer has.
        got: usize,
    },
}

/// Why a byte string was rejected as a frame. Each malformed input has its own variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// Fewer bytes than the header (or the header's declared length) requires.
    #[error("truncated frame: need {needed} bytes, got {got}")]
    Truncated {
        /// Bytes needed to go on.
        needed: usize,
        /// Bytes present.
        got: usize,
    },
    /// The first four bytes are not `SHND`.
    #[error("bad magic {0:02x?}")]
    BadMagic([u8; 4]),
    /// A version this decoder does not speak.
    #[error("unsupported version {0} (this decoder speaks {VERSION})")]
    UnsupportedVersion(u8),
    /// A kind byte naming no [`PacketKind`].
    #[error("unknown packet kind {0}")]
    UnknownKind(u8),
    /// `dof` was 0 or above [`MAX_DOF`].
    #[error("dof {0} out of range 1..={MAX_DOF}")]
    DofOutOfRange(u8),
    /// The payload-length field does not match what the kind and dof imply.
    #[error("payload length {got} does not match {kind:?} at dof {dof} (expected {expected})")]
    PayloadLength {
        /// The packet's kind.
        kind: PacketKind,
        /// The packet's dof.
        dof: u8,
        /// Length implied by kind and dof.
        expected: usize,
        /// Length in the header.
        got: usize,
    },
    /// More bytes than the header declares.
    #[error("{extra} trailing bytes after a {expected}-byte frame")]
    TrailingBytes {
        /// Frame length declared by the header.
        expected: usize,
        /// Bytes beyond it.
        extra: usize,
    },
    /// The CRC-32C trailer does not match the contents.
    #[error("bad checksum: frame says {stored:#010x}, contents give {computed:#010x}")]
    BadChecksum {
        /// Checksum in the trailer.
        stored: u32,
        /// Checksum of the received header and payload.
        computed: u32,
    },
    /// The flags byte has a bit its kind does not define, or the reserved field is not zero.
    #[error("flags {flags:#04x} / reserved {reserved:#06x}: unknown flags or non-zero reserved")]
    ReservedNotZero {
        /// The flags byte.
        flags: u8,
        /// The reserved u16.
        reserved: u16,
    },
    /// A float in the payload is NaN or infinite; `index` counts the payload's 8-byte words.
    #[error("non-finite value in payload word {index}")]
    NonFinite {
        /// Index of the offending 8-byte payload word.
        index: usize,
    },
    /// A DeviceState's hand estimate is negative; `index` counts the payload's 8-byte words.
    #[error("negative hand estimate in payload word {index}")]
    NegativeHand {
        /// Index of the offending 8-byte payload word.
        index: usize,
    },
    /// A Hello's seat word or a Refused's reason word has non-zero padding or an unknown
    /// reason.
    #[error("bad seat word {0:#018x}")]
    BadSeat(u64),
    /// A well-formed packet with a different dof than the receiver expects.
    #[error("packet has dof {got}, receiver expects {expected}")]
    DofMismatch {
        /// The receiver's dof.
        expected: u8,
        /// The packet's dof.
        got: u8,
    },
}

fn check_dof(dof: u8) -> Option<usize> {
    let d = usize::from(dof);
    (1..=MAX_DOF).contains(&d).then_some(d)
}

/// Payload writer over a slice that is known to be large enough.
struct Writer<'a> {
    buf: &'a mut [u8],
    pos: usize,
    word: usize,
}

impl Writer<'_> {
    fn bytes(&mut self, b: &[u8]) {
        self.buf[self.pos..self.pos + b.len()].copy_from_slice(b);
        self.pos += b.len();
    }

    fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
        self.word += 1;
    }

    fn f64(&mut self, v: f64) -> Result<(), EncodeError> {
        if !v.is_finite() {
            return Err(EncodeError::NonFinite { index: self.word });
        }
        self.bytes(&v.to_le_bytes());
        self.word += 1;
        Ok(())
    }

    fn f64s(&mut self, vs: &[f64]) -> Result<(), EncodeError> {
        vs.iter().try_for_each(|&v| self.f64(v))
    }
}

/// Encodes `packet` into the start of `out` and returns the frame length. Does not allocate.
pub fn encode(packet: &Packet, out: &mut [u8]) -> Result<usize, EncodeError> {
    let d = check_dof(packet.dof).ok_or(EncodeError::DofOutOfRange(packet.dof))?;
    let kind = packet.kind();
    let payload_len = packet.payload_len(d);
    let total = HEADER_LEN + payload_len + CRC_LEN;
    if out.len() < total {
        return Err(EncodeError::BufferTooSmall { needed: total, got: out.len() });
    }
    let mut w = Writer { buf: out, pos: 0, word: 0 };
    w.bytes(&MAGIC);
    w.bytes(&[VERSION, kind as u8, packet.dof, packet.flags()]);
    w.bytes(&packet.sequence.to_le_bytes());
    w.bytes(&packet.sent_ns.to_le_bytes());
    w.bytes(&packet.echo_ns.to_le_bytes());
    // payload_len ≤ MAX_PAYLOAD_LEN = 120, so the cast is lossless.
    w.bytes(&(payload_len as u16).to_le_bytes());
    w.bytes(&[0, 0]);
    match &packet.body {
        Body::Hello { session_id, rate_hz, user, users } => {
            w.u64(*session_id);
            w.f64(*rate_hz)?;
            w.u64(u64::from(*user) | u64::from(*users) << 16);
        }
        Body::Refused { session_id, user, users, reason } => {
            w.u64(*session_id);
            w.u64(u64::from(*user) | u64::from(*users) << 16 | u64::from(*reason as u8) << 32);
        }
        Body::Bye { session_id } => w.u64(*session_id),
        Body::Heartbeat => {}
        Body::DeviceState(s) => {
            w.f64s(&s.x[..d])?;
            w.f64s(&s.v[..d])?;
            w.f64(s.energy)?;
            if let Some(hand) = &s.hand {
                for value in [hand.stiffness, hand.damping] {
                    if value < 0.0 {
                        return Err(EncodeError::NegativeHand { index: w.word });
                    }
                    w.f64(value)?;
                }
            }
        }
        Body::EnvironmentForce(e) => {
            w.f64s(&e.f[..d])?;
            w.f64(e.energy)?;
        }
    }
    let crc = crate::checksum::crc32c(&w.buf[..w.pos]);
    w.bytes(&crc.to_le_bytes());
    Ok(w.pos)
}

/// Encodes `packet` into a new vector (convenience for tests and tools; allocates).
pub fn encode_to_vec(packet: &Packet) -> Result<Vec<u8>, EncodeError> {
    let mut buf = [0u8; MAX_PACKET_LEN];
    let n = encode(packet, &mut buf)?;
    Ok(buf[..n].to_vec())
}

fn read_u16(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

fn read_u64(b: &[u8], at: usize) -> u64 {
    let mut w = [0u8; 8];
    w.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(w)
}

/// Payload reader over a slice whose length was checked against the kind.
struct Reader<'a> {
    payload: &'a [u8],
    word: usize,
}

impl Reader<'_> {
    fn u64(&mut self) -> u64 {
        let v = read_u64(self.payload, self.word * 8);
        self.word += 1;
        v
    }

    fn f64(&mut self) -> Result<f64, DecodeError> {
        let index = self.word;
        let v = f64::from_bits(self.u64());
        if v.is_finite() { Ok(v) } else { Err(DecodeError::NonFinite { index }) }
    }

    fn f64s(&mut self, out: &mut [f64]) -> Result<(), DecodeError> {
        out.iter_mut().try_for_each(|o| {
            *o = self.f64()?;
            Ok(())
        })
    }
}

/// Decodes one frame. Returns a typed error for every malformed input; never panics.
pub fn decode(bytes: &[u8]) -> Result<Packet, DecodeError> {
    let got = bytes.len();
    let need = |needed: usize| {
        if got < needed { Err(DecodeError::Truncated { needed, got }) } else { Ok(()) }
    };
    need(MAGIC.len())?;
    let magic = [bytes[0], bytes[1], bytes[2], bytes[3]];
    if magic != MAGIC {
        return Err(DecodeError::BadMagic(magic));
    }
    need(HEADER_LEN)?;
    let (version, kind_byte, dof, flags) = (bytes[4], bytes[5], bytes[6], bytes[7]);
    if version != VERSION {
        return Err(DecodeError::UnsupportedVersion(version));
    }
    let kind = PacketKind::from_byte(kind_byte).ok_or(DecodeError::UnknownKind(kind_byte))?;
    let d = check_dof(dof).ok_or(DecodeError::DofOutOfRange(dof))?;
    let payload_len = usize::from(read_u16(bytes, 32));
    let hand = kind == PacketKind::DeviceState && flags & FLAG_HAND != 0;
    let expected = kind.payload_len(d) + if hand { HAND_LEN } else { 0 };
    if payload_len != expected {
        return Err(DecodeError::PayloadLength { kind, dof, expected, got: payload_len });
    }
    let total = HEADER_LEN + payload_len + CRC_LEN;
    need(total)?;
    if got > total {
        return Err(DecodeError::TrailingBytes { expected: total, extra: got - total });
    }
    let body_end = HEADER_LEN + payload_len;
    let stored = u32::from_le_bytes([
        bytes[body_end],
        bytes[body_end + 1],
        bytes[body_end + 2],
        bytes[body_end + 3],
    ]);
    let computed = crate::checksum::crc32c(&bytes[..body_end]);
    if stored != computed {
        return Err(DecodeError::BadChecksum { stored, computed });
    }
    let reserved = read_u16(bytes, 34);
    let known = if kind == PacketKind::DeviceState { FLAG_HAND } else { 0 };
    if flags & !known != 0 || reserved != 0 {
        return Err(DecodeError::ReservedNotZero { flags, reserved });
    }
    let mut r = Reader { payload: &bytes[HEADER_LEN..body_end], word: 0 };
    let body = match kind {
        PacketKind::Hello => {
            let session_id = r.u64();
            let rate_hz = r.f64()?;
            let seat = r.u64();
            if seat >> 32 != 0 {
                return Err(DecodeError::BadSeat(seat));
            }
            Body::Hello { session_id, rate_hz, user: seat as u16, users: (seat >> 16) as u16 }
        }
        PacketKind::Refused => {
            let session_id = r.u64();
            let word = r.u64();
            let reason = Refusal::from_byte((word >> 32) as u8)
                .filter(|_| word >> 40 == 0)
                .ok_or(DecodeError::BadSeat(word))?;
            Body::Refused { session_id, user: word as u16, users: (word >> 16) as u16, reason }
        }
        PacketKind::Bye => Body::Bye { session_id: r.u64() },
        PacketKind::Heartbeat => Body::Heartbeat,
        PacketKind::DeviceState => {
            let mut s = DeviceState::default();
            r.f64s(&mut s.x[..d])?;
            r.f64s(&mut s.v[..d])?;
            s.energy = r.f64()?;
            if hand {
                let index = r.word;
                let (stiffness, damping) = (r.f64()?, r.f64()?);
                if stiffness < 0.0 || damping < 0.0 {
                    let index = if stiffness < 0.0 { index } else { index + 1 };
                    return Err(DecodeError::NegativeHand { index });
                }
                s.hand = Some(HandImpedance { stiffness, damping });
            }
            Body::DeviceState(s)
        }
        PacketKind::EnvironmentForce => {
            let mut e = EnvironmentForce::default();
            r.f64s(&mut e.f[..d])?;
            e.energy = r.f64()?;
            Body::EnvironmentForce(e)
        }
    };
    Ok(Packet {
        dof,
        sequence: read_u64(bytes, 8),
        sent_ns: read_u64(bytes, 16),
        echo_ns: read_u64(bytes, 24),
        body,
    })
}

/// [`decode`], then rejects a valid packet whose dof is not `dof` with
/// [`DecodeError::DofMismatch`].
pub fn decode_expecting_dof(bytes: &[u8], dof: u8) -> Result<Packet, DecodeError> {
    let packet = decode(bytes)?;
    if packet.dof != dof {
        return Err(DecodeError::DofMismatch { expected: dof, got: packet.dof });
    }
    Ok(packet)
}
