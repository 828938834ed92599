//! Fuzz target `packet_decode`: the wire format's decoder and encoder
//! (`steadyhand_transport::packet`).
//!
//! Each input is used three ways:
//! 1. decoded as it is: [`decode`] must never panic, and whatever it accepts must re-encode
//!    to exactly the same bytes — the format has no slack (zero flags, reserved and padding,
//!    exact length, checksum), so a decoder that accepts two spellings of one packet, or an
//!    encoder that writes one the decoder reads differently, fails here;
//! 2. decoded after [`repair_crc`], so mutated frames get past the checksum to the length,
//!    flag, seat and finiteness checks (same assertion);
//! 3. read as packet fields ([`PacketBuilder`]) and encoded: whatever [`encode`] accepts must
//!    decode back to the same packet, and what it refuses must hold a non-finite value or a
//!    dof out of range (the only reasons the module documents).
//!
//! [`decode_expecting_dof`] must agree with [`decode`] on every frame.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::time::Duration;
use steadyhand_fuzz::{Input, PacketBuilder, packet_is_finite, repair_crc};
use steadyhand_transport::packet::{Body, DecodeError, DeviceState, EncodeError, MAX_PACKET_LEN};
use steadyhand_transport::{MAX_DOF, decode, decode_expecting_dof, encode};

/// Decodes `frame`; if it decodes, checks the packet and that it re-encodes to `frame`.
fn check_frame(frame: &[u8]) {
    let decoded = decode(frame);
    if let Ok(packet) = &decoded {
        assert!(packet_is_finite(packet), "decode accepted a non-finite value: {packet:?}");
        assert!((1..=MAX_DOF).contains(&usize::from(packet.dof)));
        let mut out = [0u8; MAX_PACKET_LEN];
        let n = encode(packet, &mut out).expect("a decoded packet encodes");
        assert_eq!(&out[..n], frame, "re-encoding {packet:?} changed the bytes");
        assert_eq!(packet.encoded_len(), n);
    }
    // The dof-checking variant: the same verdict, or a mismatch for a valid packet.
    let dof = frame.get(6).copied().unwrap_or(1);
    match (&decoded, decode_expecting_dof(frame, dof)) {
        (Ok(a), Ok(b)) => assert_eq!(*a, b),
        (Err(a), Err(b)) => assert_eq!(*a, b),
        (a, b) => panic!("decode gave {a:?}, decode_expecting_dof({dof}) gave {b:?}"),
    }
    if let Ok(p) = &decoded {
        let other = if p.dof == 1 { 2 } else { 1 };
        assert_eq!(
            decode_expecting_dof(frame, other),
            Err(DecodeError::DofMismatch { expected: other, got: p.dof })
        );
    }
}

fuzz_target!(|data: &[u8]| {
    check_frame(data);

    let mut repaired = data.to_vec();
    repair_crc(&mut repaired);
    check_frame(&repaired);

    let mut input = Input::new(data);
    let dof = input.u8() % 7; // 0 (out of range) ..= 6
    let now = Duration::from_nanos(input.u64());
    let packet = PacketBuilder::new(dof).read(&mut input, now);
    let mut out = [0u8; MAX_PACKET_LEN];
    match encode(&packet, &mut out) {
        Ok(n) => {
            let back = decode(&out[..n]).expect("an encoded packet decodes");
            assert_eq!(back, packet, "decode(encode(p)) != p");
        }
        Err(EncodeError::DofOutOfRange(d)) => assert!(!(1..=MAX_DOF).contains(&usize::from(d))),
        Err(EncodeError::NonFinite { .. }) => assert!(!packet_is_finite(&packet)),
        Err(EncodeError::NegativeHand { .. }) => assert!(matches!(
            packet.body,
            Body::DeviceState(DeviceState { hand: Some(h), .. }) if h.stiffness < 0.0 || h.damping < 0.0
        )),
        Err(e @ EncodeError::BufferTooSmall { .. }) => panic!("{e} with a MAX_PACKET_LEN buffer"),
    }
});
