//! Wire-format tests: golden bytes, round trips, one test per error variant, and properties
//! over random and mutated input.

use proptest::prelude::*;
use steadyhand_core::analysis::HandImpedance;
use steadyhand_transport::packet::{
    ANY_USER, Body, DecodeError, DeviceState, EncodeError, EnvironmentForce, FLAG_HAND, HAND_LEN,
    HEADER_LEN, MAX_DOF, MAX_PACKET_LEN, MIN_PACKET_LEN, Packet, PacketKind, Refusal, decode,
    decode_expecting_dof, encode, encode_to_vec,
};

fn with_crc(mut bytes: Vec<u8>) -> Vec<u8> {
    let crc = crc32c::crc32c(&bytes);
    bytes.extend_from_slice(&crc.to_le_bytes());
    bytes
}

/// Rewrites the trailer of a complete frame after a deliberate edit.
fn fix_crc(frame: &mut [u8]) {
    let body = frame.len() - 4;
    let crc = crc32c::crc32c(&frame[..body]);
    frame[body..].copy_from_slice(&crc.to_le_bytes());
}

fn device_state(dof: u8, seq: u64) -> Packet {
    let mut s = DeviceState::default();
    for i in 0..usize::from(dof) {
        s.x[i] = 0.1 * (i as f64 + 1.0);
        s.v[i] = -0.25 * (i as f64 + 1.0);
    }
    s.energy = 1.5;
    Packet { dof, sequence: seq, sent_ns: 1_000 + seq, echo_ns: 7, body: Body::DeviceState(s) }
}

#[test]
fn crc_is_castagnoli() {
    // The standard CRC-32C check value.
    assert_eq!(crc32c::crc32c(b"123456789"), 0xE306_9283);
}

#[test]
fn golden_bytes_one_dof_device_state() {
    let mut state = DeviceState::default();
    state.x[0] = 1.0;
    state.v[0] = -2.0;
    state.energy = 0.5;
    let packet =
        Packet { dof: 1, sequence: 1, sent_ns: 1000, echo_ns: 0, body: Body::DeviceState(state) };
    #[rustfmt::skip]
    let expected = with_crc(vec![
        b'S', b'H', b'N', b'D',                         // 0: magic
        0x02,                                           // 4: version
        0x04,                                           // 5: kind = DeviceState
        0x01,                                           // 6: dof
        0x00,                                           // 7: flags
        0x01, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // 8: sequence = 1
        0xE8, 0x03, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // 16: sent_ns = 1000
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // 24: echo_ns = 0
        0x18, 0x00,                                     // 32: payload length = 24
        0x00, 0x00,                                     // 34: reserved
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xF0, 0x3F, // 36: x[0] = 1.0
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xC0, // 44: v[0] = -2.0
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xE0, 0x3F, // 52: energy = 0.5
    ]);
    assert_eq!(expected.len(), 64);
    assert_eq!(encode_to_vec(&packet).unwrap(), expected);
    assert_eq!(decode(&expected).unwrap(), packet);
}

#[test]
fn golden_bytes_hello() {
    let packet = Packet {
        dof: 3,
        sequence: 0x0102,
        sent_ns: 0,
        echo_ns: 0x0A0B,
        body: Body::Hello { session_id: 0x1122_3344_5566_7788, rate_hz: 1000.0, user: 2, users: 5 },
    };
    #[rustfmt::skip]
    let expected = with_crc(vec![
        b'S', b'H', b'N', b'D', 0x02, 0x01, 0x03, 0x00, // magic, version 2, kind = Hello, dof 3
        0x02, 0x01, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // sequence = 0x0102
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // sent_ns = 0
        0x0B, 0x0A, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // echo_ns = 0x0A0B
        0x18, 0x00, 0x00, 0x00,                         // payload length 24, reserved
        0x88, 0x77, 0x66, 0x55, 0x44, 0x33, 0x22, 0x11, // session_id
        0x00, 0x00, 0x00, 0x00, 0x00, 0x40, 0x8F, 0x40, // rate_hz = 1000.0
        0x02, 0x00, 0x05, 0x00, 0x00, 0x00, 0x00, 0x00, // seat: user 2 of 5
    ]);
    assert_eq!(encode_to_vec(&packet).unwrap(), expected);
    assert_eq!(decode(&expected).unwrap(), packet);
    // A device asking for any user sends 0xFFFF of 0.
    let any = encode_to_vec(&Packet { body: Body::hello(1, 1000.0), ..packet }).unwrap();
    assert_eq!(&any[52..60], &[0xFF, 0xFF, 0, 0, 0, 0, 0, 0]);
    // Padding of the seat word must be zero.
    let mut bad = expected.clone();
    bad[56] = 1;
    let n = bad.len();
    let crc = crc32c::crc32c(&bad[..n - 4]).to_le_bytes();
    bad[n - 4..].copy_from_slice(&crc);
    assert!(matches!(decode(&bad), Err(DecodeError::BadSeat(_))), "{:?}", decode(&bad));
}

#[test]
fn golden_bytes_refused() {
    let packet = Packet {
        dof: 1,
        sequence: 0,
        sent_ns: 0,
        echo_ns: 0,
        body: Body::Refused { session_id: 7, user: ANY_USER, users: 2, reason: Refusal::Full },
    };
    #[rustfmt::skip]
    let expected = with_crc(vec![
        b'S', b'H', b'N', b'D', 0x02, 0x06, 0x01, 0x00, // magic, version 2, kind = Refused, dof 1
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // sequence
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // sent_ns
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // echo_ns
        0x10, 0x00, 0x00, 0x00,                         // payload length 16, reserved
        0x07, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // the refused session
        0xFF, 0xFF, 0x02, 0x00, 0x01, 0x00, 0x00, 0x00, // any user, 2 users, reason 1 = full
    ]);
    assert_eq!(encode_to_vec(&packet).unwrap(), expected);
    assert_eq!(decode(&expected).unwrap(), packet);
    assert_eq!(Refusal::Full.describe(ANY_USER, 2), "server full: 2 users");
    assert_eq!(Refusal::NoSuchUser.describe(5, 2), "no user 5: the server has 2 users (0..1)");
    // Reason 4: the device's address or link is another user's.
    let mut other = expected.clone();
    other[48] = 4;
    let n = other.len();
    let crc = crc32c::crc32c(&other[..n - 4]).to_le_bytes();
    other[n - 4..].copy_from_slice(&crc);
    assert!(matches!(
        decode(&other).unwrap().body,
        Body::Refused { reason: Refusal::OtherUser, .. }
    ));
    // An unknown reason is refused by the decoder.
    for (at, byte) in [(48, 9), (49, 1)] {
        let mut bad = expected.clone();
        bad[at] = byte;
        let n = bad.len();
        let crc = crc32c::crc32c(&bad[..n - 4]).to_le_bytes();
        bad[n - 4..].copy_from_slice(&crc);
        assert!(matches!(decode(&bad), Err(DecodeError::BadSeat(_))), "{:?}", decode(&bad));
    }
}

#[test]
fn sizes() {
    assert_eq!(HEADER_LEN, 36);
    assert_eq!(MIN_PACKET_LEN, 40);
    assert_eq!(MAX_PACKET_LEN, 160);
    assert_eq!(encode_to_vec(&device_state(6, 0)).unwrap().len(), 144);
    assert_eq!(
        encode_to_vec(&with_hand(device_state(6, 0), 1.0, 2.0)).unwrap().len(),
        MAX_PACKET_LEN
    );
}

#[test]
fn the_dof_limit_is_the_cores() {
    // One limit for scenarios and packets: a scenario of the core's largest DOF fits in a
    // packet, one more does not.
    let core_max = steadyhand_core::MAX_DOF;
    assert_eq!(MAX_DOF, core_max);
    assert_eq!(DeviceState::default().x.len(), core_max);
    assert_eq!(EnvironmentForce::default().f.len(), core_max);
    assert!(encode_to_vec(&device_state(core_max as u8, 0)).is_ok());
    let too_many = Packet { dof: core_max as u8 + 1, ..device_state(1, 0) };
    assert_eq!(encode_to_vec(&too_many), Err(EncodeError::DofOutOfRange(core_max as u8 + 1)));
}

fn all_kinds(dof: u8) -> Vec<Packet> {
    let mut f = EnvironmentForce::default();
    for i in 0..usize::from(dof) {
        f.f[i] = 3.0 - i as f64;
    }
    f.energy = -0.75;
    let base = Packet { dof, sequence: 42, sent_ns: u64::MAX, echo_ns: 99, body: Body::Heartbeat };
    vec![
        Packet { body: Body::hello(5, 1000.0), ..base },
        Packet { body: Body::Bye { session_id: u64::MAX }, ..base },
        base,
        device_state(dof, 43),
        Packet { body: Body::EnvironmentForce(f), ..base },
    ]
}

#[test]
fn round_trip_every_kind_at_dof_1_3_6() {
    for dof in [1, 3, 6] {
        for p in all_kinds(dof) {
            let mut buf = [0u8; MAX_PACKET_LEN];
            let n = encode(&p, &mut buf).unwrap();
            assert_eq!(n, p.encoded_len());
            assert_eq!(decode(&buf[..n]).unwrap(), p, "{:?} dof {dof}", p.kind());
            assert_eq!(decode_expecting_dof(&buf[..n], dof).unwrap(), p);
        }
    }
}

#[test]
fn components_beyond_dof_are_not_sent() {
    let mut p = device_state(2, 1);
    if let Body::DeviceState(s) = &mut p.body {
        s.x[5] = 123.0;
    }
    let frame = encode_to_vec(&p).unwrap();
    assert_eq!(frame.len(), HEADER_LEN + 8 * 5 + 4);
    match decode(&frame).unwrap().body {
        Body::DeviceState(s) => assert_eq!(s.x[5], 0.0),
        other => panic!("{other:?}"),
    }
}

#[test]
fn encode_errors() {
    let mut buf = [0u8; MAX_PACKET_LEN];
    let mut p = device_state(3, 1);
    p.dof = 0;
    assert_eq!(encode(&p, &mut buf), Err(EncodeError::DofOutOfRange(0)));
    p.dof = 7;
    assert_eq!(encode(&p, &mut buf), Err(EncodeError::DofOutOfRange(7)));
    let mut p = device_state(3, 1);
    if let Body::DeviceState(s) = &mut p.body {
        s.v[1] = f64::NAN; // payload word 3 + 1
    }
    assert_eq!(encode(&p, &mut buf), Err(EncodeError::NonFinite { index: 4 }));
    let hello = Packet { body: Body::hello(1, f64::INFINITY), ..device_state(1, 1) };
    assert_eq!(encode(&hello, &mut buf), Err(EncodeError::NonFinite { index: 1 }));
    let p = device_state(6, 1);
    assert_eq!(
        encode(&p, &mut buf[..100]),
        Err(EncodeError::BufferTooSmall { needed: 144, got: 100 })
    );
}

fn with_hand(mut p: Packet, stiffness: f64, damping: f64) -> Packet {
    if let Body::DeviceState(s) = &mut p.body {
        s.hand = Some(HandImpedance { stiffness, damping });
    }
    p
}

#[test]
fn a_hand_estimate_rides_on_a_device_state_behind_its_flag() {
    // Without an estimate a DeviceState is what it always was (flags 0, golden bytes above);
    // with one, flag bit 0 is set and K̂_h, B̂_h follow the energy.
    let plain = encode_to_vec(&device_state(2, 3)).unwrap();
    let p = with_hand(device_state(2, 3), 812.5, 4.25);
    let bytes = encode_to_vec(&p).unwrap();
    assert_eq!(bytes.len(), plain.len() + HAND_LEN);
    assert_eq!(bytes[7], FLAG_HAND);
    assert_eq!(&bytes[..7], &plain[..7]);
    assert_eq!(u16::from_le_bytes([bytes[32], bytes[33]]) as usize, 8 * 5 + HAND_LEN);
    let at = HEADER_LEN + 8 * 5;
    assert_eq!(&bytes[at..at + 8], &812.5f64.to_le_bytes());
    assert_eq!(&bytes[at + 8..at + 16], &4.25f64.to_le_bytes());
    assert_eq!(decode(&bytes), Ok(p));
    assert_eq!(decode(&plain).map(|q| q.body), Ok(device_state(2, 3).body));

    // A negative estimate is refused on both sides, naming its payload word; so is NaN.
    let mut buf = [0u8; MAX_PACKET_LEN];
    assert_eq!(
        encode(&with_hand(device_state(2, 3), -1.0, 4.0), &mut buf),
        Err(EncodeError::NegativeHand { index: 5 })
    );
    assert_eq!(
        encode(&with_hand(device_state(2, 3), 1.0, f64::NAN), &mut buf),
        Err(EncodeError::NonFinite { index: 6 })
    );
    for (word, value) in [(5, -1.0f64), (6, -1e-300)] {
        let mut v = bytes.clone();
        let at = HEADER_LEN + 8 * word;
        v[at..at + 8].copy_from_slice(&value.to_le_bytes());
        fix_crc(&mut v);
        assert_eq!(decode(&v), Err(DecodeError::NegativeHand { index: word }), "{value}");
    }
    let mut v = bytes.clone();
    v[at..at + 8].copy_from_slice(&f64::INFINITY.to_le_bytes());
    fix_crc(&mut v);
    assert_eq!(decode(&v), Err(DecodeError::NonFinite { index: 5 }));
}

fn valid() -> Vec<u8> {
    encode_to_vec(&device_state(3, 9)).unwrap()
}

#[test]
fn decode_error_truncated() {
    assert_eq!(decode(&[]), Err(DecodeError::Truncated { needed: 4, got: 0 }));
    assert_eq!(decode(b"SHND\x01"), Err(DecodeError::Truncated { needed: HEADER_LEN, got: 5 }));
    let v = valid();
    assert_eq!(
        decode(&v[..v.len() - 1]),
        Err(DecodeError::Truncated { needed: v.len(), got: v.len() - 1 })
    );
}

#[test]
fn decode_error_bad_magic() {
    let mut v = valid();
    v[0] = b'X';
    assert_eq!(decode(&v), Err(DecodeError::BadMagic(*b"XHND")));
}

#[test]
fn decode_error_version() {
    // Version 1 (before seats and Refused) and anything newer are refused.
    for version in [1u8, 3] {
        let mut v = valid();
        v[4] = version;
        fix_crc(&mut v);
        assert_eq!(decode(&v), Err(DecodeError::UnsupportedVersion(version)));
    }
}

#[test]
fn decode_error_unknown_kind() {
    for kind in [0u8, 7, 255] {
        let mut v = valid();
        v[5] = kind;
        fix_crc(&mut v);
        assert_eq!(decode(&v), Err(DecodeError::UnknownKind(kind)));
    }
}

#[test]
fn decode_error_dof_out_of_range() {
    for dof in [0u8, 7, 255] {
        let mut v = valid();
        v[6] = dof;
        fix_crc(&mut v);
        assert_eq!(decode(&v), Err(DecodeError::DofOutOfRange(dof)));
    }
}

#[test]
fn decode_error_payload_length_mismatch() {
    // dof 3 DeviceState says 56 bytes; claim dof 2 instead (expects 40).
    let mut v = valid();
    v[6] = 2;
    fix_crc(&mut v);
    assert_eq!(
        decode(&v),
        Err(DecodeError::PayloadLength {
            kind: PacketKind::DeviceState,
            dof: 2,
            expected: 40,
            got: 56
        })
    );
    // A Heartbeat claiming a payload.
    let hb = Packet { body: Body::Heartbeat, ..device_state(1, 1) };
    let mut v = encode_to_vec(&hb).unwrap();
    v[32] = 8;
    assert!(matches!(decode(&v), Err(DecodeError::PayloadLength { expected: 0, got: 8, .. })));
}

#[test]
fn decode_error_trailing_bytes() {
    let mut v = valid();
    let n = v.len();
    v.push(0);
    assert_eq!(decode(&v), Err(DecodeError::TrailingBytes { expected: n, extra: 1 }));
}

#[test]
fn decode_error_bad_checksum() {
    let mut v = valid();
    v[40] ^= 0x01;
    assert!(matches!(decode(&v), Err(DecodeError::BadChecksum { .. })));
    let mut v = valid();
    let last = v.len() - 1;
    v[last] ^= 0x80;
    assert!(matches!(decode(&v), Err(DecodeError::BadChecksum { .. })));
}

#[test]
fn decode_error_reserved_and_flags() {
    // A bit no kind defines.
    let mut v = valid();
    v[7] = 2;
    fix_crc(&mut v);
    assert_eq!(decode(&v), Err(DecodeError::ReservedNotZero { flags: 2, reserved: 0 }));
    // FLAG_HAND on a kind that carries no hand estimate.
    let force = Packet {
        dof: 1,
        sequence: 1,
        sent_ns: 1,
        echo_ns: 0,
        body: Body::EnvironmentForce(EnvironmentForce { f: [1.0; MAX_DOF], energy: 0.0 }),
    };
    let mut v = encode_to_vec(&force).unwrap();
    v[7] = FLAG_HAND;
    fix_crc(&mut v);
    assert_eq!(decode(&v), Err(DecodeError::ReservedNotZero { flags: 1, reserved: 0 }));
    // FLAG_HAND on a DeviceState without the estimate's 16 bytes.
    let mut v = valid();
    v[7] = FLAG_HAND;
    fix_crc(&mut v);
    assert!(matches!(decode(&v), Err(DecodeError::PayloadLength { expected: 72, got: 56, .. })));
    let mut v = valid();
    v[35] = 1;
    fix_crc(&mut v);
    assert_eq!(decode(&v), Err(DecodeError::ReservedNotZero { flags: 0, reserved: 0x100 }));
}

#[test]
fn decode_error_non_finite_anywhere() {
    let words = (valid().len() - HEADER_LEN - 4) / 8;
    for index in 0..words {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut v = valid();
            let at = HEADER_LEN + 8 * index;
            v[at..at + 8].copy_from_slice(&bad.to_le_bytes());
            fix_crc(&mut v);
            assert_eq!(decode(&v), Err(DecodeError::NonFinite { index }));
        }
    }
    let hello = Packet { body: Body::hello(1, 1.0), ..device_state(1, 1) };
    let mut v = encode_to_vec(&hello).unwrap();
    v[HEADER_LEN + 8..HEADER_LEN + 16].copy_from_slice(&f64::NAN.to_le_bytes());
    fix_crc(&mut v);
    assert_eq!(decode(&v), Err(DecodeError::NonFinite { index: 1 }));
}

#[test]
fn decode_error_dof_mismatch() {
    let v = valid();
    assert_eq!(decode_expecting_dof(&v, 1), Err(DecodeError::DofMismatch { expected: 1, got: 3 }));
    assert!(decode_expecting_dof(&v, 3).is_ok());
}

fn finite() -> impl Strategy<Value = f64> {
    prop_oneof![
        -1e6..1e6f64,
        Just(0.0),
        Just(-0.0),
        Just(f64::MAX),
        Just(f64::MIN_POSITIVE),
        Just(-f64::MAX)
    ]
}

fn arb_packet() -> impl Strategy<Value = Packet> {
    let dof = 1..=MAX_DOF as u8;
    let vec6 = || prop::array::uniform6(finite());
    let body = (0u8..7, any::<u64>(), finite(), vec6(), vec6(), finite(), any::<(u16, u16)>());
    (dof, any::<u64>(), any::<u64>(), any::<u64>(), body).prop_map(
        |(dof, sequence, sent_ns, echo_ns, (k, id, r, mut a, mut b, e, (user, users)))| {
            for i in usize::from(dof)..MAX_DOF {
                a[i] = 0.0;
                b[i] = 0.0;
            }
            let body = match k {
                0 => Body::Hello { session_id: id, rate_hz: r, user, users },
                5 => Body::Refused { session_id: id, user, users, reason: Refusal::Taken },
                1 => Body::Bye { session_id: id },
                2 => Body::Heartbeat,
                3 => Body::DeviceState(DeviceState { x: a, v: b, energy: e, hand: None }),
                6 => Body::DeviceState(DeviceState {
                    x: a,
                    v: b,
                    energy: e,
                    hand: Some(HandImpedance { stiffness: e.abs(), damping: r.abs() }),
                }),
                _ => Body::EnvironmentForce(EnvironmentForce { f: a, energy: e }),
            };
            Packet { dof, sequence, sent_ns, echo_ns, body }
        },
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..300)) {
        let _ = decode(&bytes);
        let _ = decode_expecting_dof(&bytes, 3);
    }

    #[test]
    fn random_bytes_behind_a_valid_magic_never_panic(
        tail in prop::collection::vec(any::<u8>(), 0..200)
    ) {
        let mut bytes = b"SHND\x01".to_vec();
        bytes.extend_from_slice(&tail);
        let _ = decode(&bytes);
    }

    #[test]
    fn round_trip(p in arb_packet()) {
        let frame = encode_to_vec(&p).unwrap();
        prop_assert_eq!(frame.len(), p.encoded_len());
        let back = decode(&frame).unwrap();
        prop_assert_eq!(back, p);
        // Bit-exact, so -0.0 stays -0.0.
        prop_assert_eq!(encode_to_vec(&back).unwrap(), frame);
    }

    #[test]
    fn single_bit_flips_are_rejected(p in arb_packet(), bit in any::<prop::sample::Index>()) {
        let mut frame = encode_to_vec(&p).unwrap();
        let bit = bit.index(frame.len() * 8);
        frame[bit / 8] ^= 1 << (bit % 8);
        prop_assert!(decode(&frame).is_err(), "flip of bit {} accepted", bit);
    }

    #[test]
    fn single_byte_mutations_never_yield_another_packet(
        p in arb_packet(),
        at in any::<prop::sample::Index>(),
        value in any::<u8>(),
    ) {
        let original = encode_to_vec(&p).unwrap();
        let mut frame = original.clone();
        let at = at.index(frame.len());
        frame[at] = value;
        match decode(&frame) {
            Err(_) => {}
            Ok(q) => {
                prop_assert_eq!(&frame, &original, "a changed frame was accepted");
                prop_assert_eq!(q, p);
            }
        }
    }

    #[test]
    fn truncations_are_rejected(p in arb_packet(), cut in any::<prop::sample::Index>()) {
        let frame = encode_to_vec(&p).unwrap();
        let len = cut.index(frame.len());
        let is_truncated = matches!(decode(&frame[..len]), Err(DecodeError::Truncated { .. }));
        prop_assert!(is_truncated);
    }

    #[test]
    fn extensions_are_rejected(p in arb_packet(), extra in prop::collection::vec(any::<u8>(), 1..16)) {
        let mut frame = encode_to_vec(&p).unwrap();
        frame.extend_from_slice(&extra);
        let is_trailing = matches!(decode(&frame), Err(DecodeError::TrailingBytes { .. }));
        prop_assert!(is_trailing);
    }
}
