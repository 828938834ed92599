//! The secure server of a shared VE: one Noise channel per device address, answering a list
//! of authorised device keys. Devices with authorised keys get a channel each and their
//! frames open only on their own; a stranger is refused and holds no channel; a first message
//! captured at one address and played back from another starts nothing; the table of
//! channels stays bounded.

use std::time::Duration;

use steadyhand_transport::secure::{SecureChannel, SecureConfig, StaticKeys};
use steadyhand_transport::{InProcessLink, Link, LinkSet, PeerServer, SealedServer, SecureServer};

fn ms(k: u64) -> Duration {
    Duration::from_millis(k)
}

/// A device channel trusting `ve`.
fn device(ve: &StaticKeys) -> (SecureChannel, StaticKeys) {
    let keys = StaticKeys::generate().unwrap();
    (SecureChannel::new(SecureConfig::initiator(keys.clone(), ve.public)).unwrap(), keys)
}

/// Runs `d`'s handshake with the server as peer `peer`: every datagram both ways.
fn connect(server: &mut SecureServer, d: &mut SecureChannel, peer: u64, now: Duration) {
    d.poll(now).unwrap();
    while let Some(init) = d.poll_transmit() {
        let mut out = [0u8; 256];
        assert_eq!(server.handle_datagram(now, peer, &init, &mut out), None);
    }
    while let Some((to, answer)) = server.poll_transmit() {
        assert_eq!(to, peer, "the answer goes back where the question came from");
        let mut out = [0u8; 256];
        let _ = d.handle_datagram(now, &answer, &mut out);
    }
}

fn seal(ch: &mut SecureChannel, frame: &[u8]) -> Vec<u8> {
    let mut out = [0u8; 256];
    let n = ch.seal(frame, &mut out).unwrap();
    out[..n].to_vec()
}

fn open_at(server: &mut SecureServer, peer: u64, datagram: &[u8]) -> Option<Vec<u8>> {
    let mut out = [0u8; 256];
    server.handle_datagram(ms(5), peer, datagram, &mut out).map(|n| out[..n].to_vec())
}

#[test]
fn two_authorised_devices_each_get_their_own_channel_and_a_stranger_none() {
    let ve = StaticKeys::generate().unwrap();
    let (mut alice, alice_keys) = device(&ve);
    let (mut bob, bob_keys) = device(&ve);
    let (mut stranger, _) = device(&ve);
    let config = SecureConfig::responder(ve, vec![alice_keys.public, bob_keys.public]);
    let mut server = SecureServer::new(config, 8).unwrap();

    connect(&mut server, &mut alice, 1, ms(0));
    connect(&mut server, &mut bob, 2, ms(1));
    assert!(alice.is_established() && bob.is_established());
    assert_eq!(server.channels(), 2);
    assert_eq!(server.peer_key(1), Some(alice_keys.public));
    assert_eq!(server.peer_key(2), Some(bob_keys.public));

    // Each opens at its own address only.
    let from_alice = seal(&mut alice, b"alice's state");
    assert_eq!(open_at(&mut server, 2, &from_alice), None, "not under bob's keys");
    assert_eq!(open_at(&mut server, 1, &from_alice).as_deref(), Some(&b"alice's state"[..]));
    assert_eq!(open_at(&mut server, 1, &from_alice), None, "and only once");
    let from_bob = seal(&mut bob, b"bob's state");
    assert_eq!(open_at(&mut server, 2, &from_bob).as_deref(), Some(&b"bob's state"[..]));

    // What the VE sends each is sealed for them alone, as it leaves: alice opens hers, bob
    // cannot.
    let mut wire = [0u8; 256];
    let len = server.seal(1, b"F_e for alice", &mut wire).unwrap().unwrap();
    let mut out = [0u8; 256];
    assert_eq!(bob.handle_datagram(ms(6), &wire[..len], &mut out).unwrap(), None);
    let n = alice.handle_datagram(ms(6), &wire[..len], &mut out).unwrap().unwrap();
    assert_eq!(&out[..n], b"F_e for alice");

    // A stranger: refused with the reason, and holds no channel.
    connect(&mut server, &mut stranger, 3, ms(2));
    assert!(!stranger.is_established());
    assert_eq!(server.channels(), 2);
    assert_eq!(server.stats().rejected, 1);
    assert_eq!(server.stats().handshakes, 2);
}

#[test]
fn a_first_message_captured_at_one_address_starts_nothing_from_another() {
    let ve = StaticKeys::generate().unwrap();
    let (mut alice, alice_keys) = device(&ve);
    let mut server =
        SecureServer::new(SecureConfig::responder(ve, vec![alice_keys.public]), 8).unwrap();
    alice.poll(ms(0)).unwrap();
    let init = alice.poll_transmit().unwrap();
    let mut out = [0u8; 256];
    server.handle_datagram(ms(0), 1, &init, &mut out);
    assert_eq!(server.channels(), 1);
    let answered = server.poll_transmit().unwrap();
    assert_eq!(answered.0, 1);

    // The attacker plays it back from address 7: no new channel there (the server's book of
    // handshakes is shared by every address), at most the same useless answer.
    server.handle_datagram(ms(10), 7, &init, &mut out);
    assert_eq!(server.channels(), 1, "no channel for the replayer");
    assert!(!server.has_channel(7));
    // Data from an address without a channel is dropped and counted, never opened.
    assert_eq!(open_at(&mut server, 7, &[3u8; 60]), None);
    assert!(server.stats().dropped_unauthenticated >= 1);
}

#[test]
fn the_table_of_channels_is_bounded_and_forgets_the_longest_silent() {
    let ve = StaticKeys::generate().unwrap();
    let devices: Vec<(SecureChannel, StaticKeys)> = (0..5).map(|_| device(&ve)).collect();
    let keys = devices.iter().map(|(_, k)| k.public).collect();
    let mut server = SecureServer::new(SecureConfig::responder(ve, keys), 3).unwrap();
    let mut devices: Vec<SecureChannel> = devices.into_iter().map(|(c, _)| c).collect();
    for (i, d) in devices.iter_mut().enumerate() {
        connect(&mut server, d, i as u64, ms(i as u64 * 10));
        assert!(d.is_established());
    }
    assert_eq!(server.channels(), 3, "never more than max_channels");
    // The two heard from longest ago (addresses 0 and 1) went.
    assert!(!server.has_channel(0) && !server.has_channel(1));
    assert!((2..5).all(|i| server.has_channel(i)));
    // Their counters stay in the totals.
    assert_eq!(server.stats().handshakes, 5);
    server.retain(|id| id != 4);
    assert_eq!(server.channels(), 2);
    assert_eq!(server.stats().handshakes, 5);
}

#[test]
fn a_sealed_server_hands_up_what_opens_and_seals_what_it_sends() {
    // A device over an in-process link, seen by the VE as a server with one fixed peer.
    let ve = StaticKeys::generate().unwrap();
    let (mut device, device_keys) = device(&ve);
    let (mut to_ve, at_ve) = InProcessLink::pair();
    let config = SecureConfig::responder(ve, vec![device_keys.public]);
    let mut server =
        SealedServer::new(LinkSet::one(at_ve, "custom"), SecureServer::new(config, 4).unwrap());
    let mut buf = [0u8; 256];
    // Nothing goes out clear before the handshake.
    assert!(matches!(
        server.send_to(0, b"early"),
        Err(steadyhand_transport::LinkError::Disconnected)
    ));
    device.poll(ms(0)).unwrap();
    let init = device.poll_transmit().unwrap();
    to_ve.send(&init).unwrap();
    assert_eq!(server.try_recv_from(&mut buf).unwrap(), None, "a handshake hands up nothing");
    let answer_len = to_ve.try_recv(&mut buf).unwrap().expect("answered at once");
    let answer = buf[..answer_len].to_vec();
    let mut out = [0u8; 256];
    let _ = device.handle_datagram(ms(1), &answer, &mut out);
    assert!(device.is_established());
    // A sealed frame opens; garbage and a replay are dropped and counted.
    let sealed = seal(&mut device, b"x_h");
    to_ve.send(&[9u8; 60]).unwrap();
    to_ve.send(&sealed).unwrap();
    to_ve.send(&sealed).unwrap();
    let got = server.try_recv_from(&mut buf).unwrap();
    assert_eq!(got.map(|(id, n)| (id, buf[..n].to_vec())), Some((0, b"x_h".to_vec())));
    assert_eq!(server.try_recv_from(&mut buf).unwrap(), None);
    let stats = server.stats();
    assert!(stats.authenticated && stats.handshakes == 1, "{stats:?}");
    assert_eq!((stats.dropped_unauthenticated, stats.dropped_replayed), (1, 1), "{stats:?}");
    // What it sends is sealed: the device opens it, and it is not the frame in clear.
    server.send_to(0, b"F_e").unwrap();
    let n = to_ve.try_recv(&mut buf).unwrap().unwrap();
    assert_ne!(&buf[..n], b"F_e");
    let opened = device.handle_datagram(ms(2), &buf[..n], &mut out).unwrap().unwrap();
    assert_eq!(&out[..opened], b"F_e");
}
