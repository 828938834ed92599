//! The secure channel: a Noise IK handshake and sealed frames between two ends, over an
//! in-process link and over UDP on 127.0.0.1; forged, replayed and wrongly keyed datagrams are
//! dropped and counted, never accepted; a wrong key is a clear error within a second.

use std::time::{Duration, Instant};

use steadyhand_transport::secure::{
    FIRST_DATA_DOUBLINGS, FIRST_DATA_WITHIN, REFUSALS_TO_FAIL, REHANDSHAKE_AFTER, RejectReason,
    Role, SecureChannel, SecureConfig, StaticKeys,
};
use steadyhand_transport::{InProcessLink, Link, LinkError, ManualClock, SecureLink, UdpLink};

fn keys() -> StaticKeys {
    StaticKeys::generate().unwrap()
}

fn ms(k: u64) -> Duration {
    Duration::from_millis(k)
}

/// A device (initiator) and VE (responder) channel that trust each other.
fn pair() -> (SecureChannel, SecureChannel, StaticKeys, StaticKeys) {
    let (device, ve) = (keys(), keys());
    let d = SecureChannel::new(SecureConfig {
        local: device.clone(),
        role: Role::Initiator { responder: ve.public },
        psk: None,
    })
    .unwrap();
    let v = SecureChannel::new(SecureConfig {
        local: ve.clone(),
        role: Role::Responder { authorized: vec![device.public] },
        psk: None,
    })
    .unwrap();
    (d, v, device, ve)
}

/// Moves every handshake datagram queued at `from` into `to` (at time `now`).
fn deliver(from: &mut SecureChannel, to: &mut SecureChannel, now: Duration) -> Vec<Vec<u8>> {
    let mut sent = Vec::new();
    while let Some(d) = from.poll_transmit() {
        let mut out = [0u8; 256];
        assert_eq!(to.handle_datagram(now, &d, &mut out).unwrap(), None);
        sent.push(d);
    }
    sent
}

fn handshake(d: &mut SecureChannel, v: &mut SecureChannel) {
    d.poll(ms(0)).unwrap();
    deliver(d, v, ms(1));
    deliver(v, d, ms(2));
    assert!(d.is_established() && v.is_established());
}

/// A handshake, then the VE's first data frame, opened by the device at 3 ms: a session past
/// its start, which [`REHANDSHAKE_AFTER`] of silence makes stale.
fn session(d: &mut SecureChannel, v: &mut SecureChannel) {
    handshake(d, v);
    assert_eq!(open(d, &seal(v, b"first")), Some(b"first".to_vec()));
}

fn seal(ch: &mut SecureChannel, frame: &[u8]) -> Vec<u8> {
    let mut out = [0u8; 256];
    let n = ch.seal(frame, &mut out).unwrap();
    out[..n].to_vec()
}

fn open(ch: &mut SecureChannel, datagram: &[u8]) -> Option<Vec<u8>> {
    let mut out = [0u8; 256];
    ch.handle_datagram(ms(3), datagram, &mut out).unwrap().map(|n| out[..n].to_vec())
}

#[test]
fn both_ends_agree_and_frames_open_in_any_order_exactly_once() {
    let (mut d, mut v, device, ve) = pair();
    handshake(&mut d, &mut v);
    assert_eq!(v.peer_key(), Some(device.public), "the VE knows whom it talks to");
    assert_eq!(d.peer_key(), Some(ve.public));
    let sealed: Vec<Vec<u8>> = (0..5u8).map(|i| seal(&mut d, &[i; 40])).collect();
    assert!(sealed.iter().all(|s| s[9..].iter().take(40).ne(&[0u8; 40])), "encrypted");
    // Reordered: each opens, once.
    for i in [3usize, 0, 4, 1, 2] {
        assert_eq!(open(&mut v, &sealed[i]), Some(vec![i as u8; 40]));
    }
    for s in &sealed {
        assert_eq!(open(&mut v, s), None, "a replay");
    }
    assert_eq!(v.stats().dropped_replayed, 5);
    // And back.
    let reply = seal(&mut v, b"force");
    assert_eq!(open(&mut d, &reply), Some(b"force".to_vec()));
}

#[test]
fn forged_and_altered_datagrams_are_dropped_and_counted() {
    let (mut d, mut v, ..) = pair();
    handshake(&mut d, &mut v);
    let good = seal(&mut d, b"x_h = 0.1 m");
    for i in 0..good.len() {
        let mut bad = good.clone();
        bad[i] ^= 0x40;
        assert_eq!(open(&mut v, &bad), None, "byte {i} altered");
    }
    // A frame an attacker sealed with keys of its own (another session).
    let (mut other_d, mut other_v, ..) = pair();
    handshake(&mut other_d, &mut other_v);
    assert_eq!(open(&mut v, &seal(&mut other_d, b"push!")), None);
    assert_eq!(open(&mut v, b""), None);
    assert_eq!(open(&mut v, &[3, 0, 0]), None);
    assert_eq!(v.stats().dropped_unauthenticated as usize, good.len() + 3);
    // The genuine frame still opens: nothing burned its nonce.
    assert_eq!(open(&mut v, &good), Some(b"x_h = 0.1 m".to_vec()));
    assert_eq!(v.stats().handshakes, 1, "nothing reset the session");
}

#[test]
fn a_replayed_handshake_starts_nothing_and_a_new_one_replaces_the_session() {
    let (mut d, mut v, device, ve) = pair();
    d.poll(ms(0)).unwrap();
    let init = deliver(&mut d, &mut v, ms(1));
    deliver(&mut v, &mut d, ms(2));
    let old = seal(&mut d, b"old");
    assert_eq!(open(&mut v, &old), Some(b"old".to_vec()));
    // The device restarts (new channel, same keys) and handshakes again.
    let mut d2 = SecureChannel::new(SecureConfig {
        local: device.clone(),
        role: Role::Initiator { responder: ve.public },
        psk: None,
    })
    .unwrap();
    std::thread::sleep(Duration::from_millis(2)); // a later clock in its first message
    handshake(&mut d2, &mut v);
    assert_eq!(v.stats().handshakes, 2);
    assert_eq!(open(&mut v, &seal(&mut d2, b"new")), Some(b"new".to_vec()));
    assert_eq!(open(&mut v, &seal(&mut d, b"stale")), None, "the old session's keys are gone");
    // The first session's captured handshake, played back: no new session.
    let mut out = [0u8; 256];
    assert_eq!(v.handle_datagram(ms(9), &init[0], &mut out).unwrap(), None);
    assert_eq!(v.stats().handshakes, 2);
    assert_eq!(v.stats().dropped_replayed, 1);
    assert_eq!(v.poll_transmit(), None, "and no answer");
}

#[test]
fn a_lost_answer_is_repeated_and_the_handshake_completes() {
    let (mut d, mut v, ..) = pair();
    d.poll(ms(0)).unwrap();
    deliver(&mut d, &mut v, ms(1));
    while v.poll_transmit().is_some() {} // the answer is lost
    d.poll(ms(50)).unwrap();
    assert!(d.poll_transmit().is_none(), "not yet due");
    d.poll(ms(100)).unwrap();
    deliver(&mut d, &mut v, ms(101)); // the same first message again …
    deliver(&mut v, &mut d, ms(102)); // … gets the same answer
    assert!(d.is_established());
    assert_eq!(v.stats().handshakes, 1, "one session, not two");
    assert_eq!(open(&mut v, &seal(&mut d, b"hi")), Some(b"hi".to_vec()));
}

#[test]
fn a_device_key_the_ve_does_not_know_is_refused_with_the_reason() {
    let ve = keys();
    let stranger = keys();
    let mut d = SecureChannel::new(SecureConfig {
        local: stranger,
        role: Role::Initiator { responder: ve.public },
        psk: None,
    })
    .unwrap();
    let mut v = SecureChannel::new(SecureConfig {
        local: ve,
        role: Role::Responder { authorized: vec![keys().public] },
        psk: None,
    })
    .unwrap();
    // The VE refuses every retry; the third refusal in a row ends the attempt (a single one
    // could be forged: it only makes the device ask again).
    let mut out = [0u8; 256];
    for retry in 0..REFUSALS_TO_FAIL as u64 {
        let now = ms(200 * retry);
        d.poll(now).unwrap();
        deliver(&mut d, &mut v, now);
        assert!(!v.is_established());
        assert_eq!(v.stats().rejected, retry + 1);
        let reject = v.poll_transmit().expect("a Reject");
        let answer = d.handle_datagram(now, &reject, &mut out);
        if retry + 1 < REFUSALS_TO_FAIL as u64 {
            assert_eq!(answer.unwrap(), None, "refusal {} is not yet believed", retry + 1);
            continue;
        }
        let e = answer.unwrap_err();
        assert_eq!(e.to_string(), "handshake failed: peer key not authorised");
        assert!(matches!(
            e,
            steadyhand_transport::SecureError::Rejected(RejectReason::NotAuthorized)
        ));
    }
}

#[test]
fn one_forged_reject_or_answer_does_not_end_a_pending_handshake() {
    let (mut d, mut v, ..) = pair();
    d.poll(ms(0)).unwrap();
    let init = d.poll_transmit().unwrap();
    let mut out = [0u8; 256];
    // Forged while the first message is on its way: a Reject, and an answer of garbage.
    assert_eq!(d.handle_datagram(ms(1), &[4, 1], &mut out).unwrap(), None);
    let mut forged_answer = vec![2u8];
    forged_answer.extend([7u8; 48]);
    assert_eq!(d.handle_datagram(ms(2), &forged_answer, &mut out).unwrap(), None);
    // The same attempt goes on: no new first message, and the genuine answer to the one on
    // its way still completes it.
    assert!(d.poll_transmit().is_none(), "no new first message");
    assert_eq!(v.handle_datagram(ms(3), &init, &mut out).unwrap(), None);
    deliver(&mut v, &mut d, ms(4));
    assert!(d.is_established() && v.is_established(), "the genuine answer still counts");
    // A retry repeats the very same first message.
    let (mut d2, ..) = pair();
    d2.poll(ms(0)).unwrap();
    let first = d2.poll_transmit().unwrap();
    d2.handle_datagram(ms(1), &forged_answer, &mut out).unwrap();
    d2.poll(ms(150)).unwrap();
    assert_eq!(d2.poll_transmit().unwrap(), first, "retransmitted, not replaced");
}

#[test]
fn a_forged_answer_during_a_re_handshake_does_not_desynchronise_the_ends() {
    // fuzz/regressions/handshake/rehandshake-livelock: a forged one-byte answer while the
    // device re-handshakes used to start a new attempt, so that every genuine answer came one
    // attempt late, forever, and data stopped both ways.
    let (mut d, mut v, ..) = pair();
    session(&mut d, &mut v);
    let mut out = [0u8; 256];
    let sealed = seal(&mut d, b"a");
    assert!(open(&mut v, &sealed).is_some());
    d.poll(ms(600)).unwrap();
    let init = d.poll_transmit().expect("a re-handshake after 500 ms of silence");
    assert_eq!(d.handle_datagram(ms(601), &[2], &mut out).unwrap(), None, "forged, dropped");
    // Lossless, in order, for a while: the ends settle on one session.
    assert_eq!(v.handle_datagram(ms(602), &init, &mut out).unwrap(), None);
    for k in 0..20 {
        deliver(&mut v, &mut d, ms(603 + k));
        d.poll(ms(603 + k)).unwrap();
        deliver(&mut d, &mut v, ms(603 + k));
    }
    assert_eq!(d.stats().handshakes, 2, "{:?}", d.stats());
    assert_eq!(v.stats().handshakes, 2, "{:?}", v.stats());
    let b = seal(&mut d, b"b");
    assert_eq!(
        v.handle_datagram(ms(700), &b, &mut out).unwrap().map(|n| out[..n].to_vec()),
        Some(b"b".to_vec())
    );
    let c = seal(&mut v, b"c");
    assert_eq!(
        d.handle_datagram(ms(701), &c, &mut out).unwrap().map(|n| out[..n].to_vec()),
        Some(b"c".to_vec())
    );
}

#[test]
fn a_wrong_ve_key_or_psk_is_refused_as_unreadable() {
    let (device, ve) = (keys(), keys());
    let authorized = vec![device.public];
    for (responder, psk_d, psk_v) in
        [(keys().public, None, None), (ve.public, Some([1u8; 32]), Some([2u8; 32]))]
    {
        let mut d = SecureChannel::new(SecureConfig {
            local: device.clone(),
            role: Role::Initiator { responder },
            psk: psk_d,
        })
        .unwrap();
        let mut v = SecureChannel::new(SecureConfig {
            local: ve.clone(),
            role: Role::Responder { authorized: authorized.clone() },
            psk: psk_v,
        })
        .unwrap();
        // The VE's Reject to every retry: it cannot read a first message sealed for another
        // key, nor one that mixed in another pre-shared key.
        let mut out = [0u8; 256];
        let mut failed = None;
        for retry in 0..u64::from(REFUSALS_TO_FAIL) {
            let now = ms(200 * retry);
            d.poll(now).unwrap();
            deliver(&mut d, &mut v, now);
            let reply = v.poll_transmit().expect("a reply");
            match d.handle_datagram(now, &reply, &mut out) {
                Ok(None) => {}
                Ok(Some(_)) => panic!("a reply is no frame"),
                Err(e) => failed = Some((retry, e.to_string())),
            }
        }
        let (retry, e) = failed.expect("the handshake failed");
        assert_eq!(retry + 1, u64::from(REFUSALS_TO_FAIL), "at the third refusal, not before");
        assert_eq!(
            e,
            "handshake failed: the peer could not read our handshake (does it hold another \
             public key for us, or another pre-shared key?)"
        );
        // The VE knows too, and counts it apart from a key it does not authorise.
        assert_eq!(v.stats().unreadable, u64::from(REFUSALS_TO_FAIL), "{psk_d:?}");
        assert_eq!(v.stats().rejected, 0);
        assert_eq!(v.stats().handshakes, 0);
        assert!(!d.is_established());
    }
}

#[test]
fn a_reject_cannot_end_an_established_session() {
    let (mut d, mut v, ..) = pair();
    session(&mut d, &mut v);
    // The device re-handshakes after silence; a forged Reject arrives meanwhile.
    d.poll(ms(600)).unwrap();
    assert!(d.poll_transmit().is_some(), "a new first message after 500 ms of silence");
    let mut out = [0u8; 256];
    assert_eq!(d.handle_datagram(ms(601), &[4, 1], &mut out).unwrap(), None);
    assert!(d.is_established(), "still established");
}

/// A session over secure links on one manual clock; after the device read the VE's data, it
/// reads nothing for 600 ms (its last frames draining), is told it is closing if `closing`,
/// and sends once more. What the VE opened of that, and the handshakes it answered.
fn last_send_after_silence(closing: bool) -> (Option<Vec<u8>>, u64) {
    let (d, v, ..) = pair();
    let (a, b) = InProcessLink::pair();
    let clock = ManualClock::new();
    let mut dev = SecureLink::with_clock(a, d, clock.clone());
    let mut ve = SecureLink::with_clock(b, v, clock.clone());
    let mut buf = [0u8; 256];
    dev.send(b"before the handshake").unwrap();
    assert_eq!(ve.try_recv(&mut buf).unwrap(), None, "the first message, answered");
    assert_eq!(dev.try_recv(&mut buf).unwrap(), None, "the answer");
    dev.send(b"state").unwrap();
    assert_eq!(ve.try_recv(&mut buf).unwrap(), Some(5));
    ve.send(b"force").unwrap();
    assert_eq!(dev.try_recv(&mut buf).unwrap(), Some(5));
    clock.advance(ms(600));
    if closing {
        dev.closing();
    }
    dev.send(b"bye").unwrap();
    let got = ve.try_recv(&mut buf).unwrap().map(|n| buf[..n].to_vec());
    (got, ve.secure_stats().handshakes)
}

#[test]
fn a_closing_device_starts_no_handshake_while_its_last_frames_go_out() {
    // Host::finish stops reading while the emulator drains: without `closing`, that silence
    // looks like a VE that lost its keys, and the VE answers a handshake nobody finishes.
    assert_eq!(last_send_after_silence(false), (Some(b"bye".to_vec()), 2), "deaf: a new handshake");
    assert_eq!(last_send_after_silence(true), (Some(b"bye".to_vec()), 1), "closing: none");
}

/// The ends of a secure link pair over `a` and `b`, device first.
fn links<L: Link>(a: L, b: L) -> (SecureLink<L>, SecureLink<L>) {
    let (d, v, ..) = pair();
    (SecureLink::new(a, d), SecureLink::new(b, v))
}

/// Sends `frame` from `tx` until `rx` gets it (the handshake runs meanwhile), within 2 s.
fn exchange<L: Link>(tx: &mut SecureLink<L>, rx: &mut SecureLink<L>, frame: &[u8]) -> Vec<u8> {
    let deadline = Instant::now() + Duration::from_secs(2);
    let mut buf = [0u8; 256];
    loop {
        tx.send(frame).unwrap();
        let _ = tx.try_recv(&mut buf).unwrap();
        if let Some(n) = rx.recv_timeout(&mut buf, Duration::from_millis(5)).unwrap() {
            return buf[..n].to_vec();
        }
        assert!(Instant::now() < deadline, "no frame through the secure link within 2 s");
    }
}

#[test]
fn secure_links_carry_frames_over_an_in_process_pair_and_over_udp() {
    let (a, b) = InProcessLink::pair();
    let (mut d, mut v) = links(a, b);
    assert_eq!(exchange(&mut d, &mut v, b"state"), b"state");
    assert_eq!(exchange(&mut v, &mut d, b"force"), b"force");
    assert!(d.dropped_before_handshake() >= 1, "the first frame went before the handshake");

    let sa = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let sb = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let (aa, ab) = (sa.local_addr().unwrap(), sb.local_addr().unwrap());
    let (mut d, mut v) =
        links(UdpLink::from_socket(sa, ab).unwrap(), UdpLink::from_socket(sb, aa).unwrap());
    assert_eq!(exchange(&mut d, &mut v, b"state"), b"state");
    assert_eq!(exchange(&mut v, &mut d, b"force"), b"force");
    assert_eq!(v.secure_stats().handshakes, 1);
}

#[test]
fn a_refused_secure_link_fails_within_a_few_retries_with_the_reason() {
    let (a, b) = InProcessLink::pair();
    let ve = keys();
    let d = SecureChannel::new(SecureConfig {
        local: keys(),
        role: Role::Initiator { responder: ve.public },
        psk: None,
    })
    .unwrap();
    let v = SecureChannel::new(SecureConfig {
        local: ve,
        role: Role::Responder { authorized: vec![keys().public] },
        psk: None,
    })
    .unwrap();
    let (mut d, mut v) = (SecureLink::new(a, d), SecureLink::new(b, v));
    // No waiting for a timeout: the refusals are the answers to the first message and its
    // retries (every 100 ms), so it fails in about 0.2 s.
    let mut buf = [0u8; 256];
    d.send(b"state").unwrap(); // sends the first message (the frame waits for the handshake)
    // (Bounded: 1000 polls 5 ms apart, many times the retries needed.)
    let mut failed = None;
    for _ in 0..1000 {
        assert_eq!(v.try_recv(&mut buf).unwrap(), None, "the VE refuses it");
        match d.try_recv(&mut buf) {
            Ok(None) => {}
            Ok(Some(_)) => panic!("nothing opens before the handshake"),
            Err(e) => {
                failed = Some(e);
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let e = failed.expect("no refusal believed");
    // The device gave up only after three refusals in a row (the VE may have refused a retry
    // more, whose Reject its rate limit held back).
    assert!(v.secure_stats().rejected >= u64::from(REFUSALS_TO_FAIL), "{:?}", v.secure_stats());
    assert!(matches!(e, LinkError::Secure(_)), "{e:?}");
    assert_eq!(e.to_string(), "handshake failed: peer key not authorised");
    assert!(!e.is_transient());
}

#[test]
fn after_the_ve_restarts_the_device_handshakes_again_once_it_heard_nothing_for_500_ms() {
    let (mut d, mut v, device, ve) = pair();
    session(&mut d, &mut v);
    // The VE process restarts: same keys, no session.
    let mut v2 = SecureChannel::new(SecureConfig {
        local: ve,
        role: Role::Responder { authorized: vec![device.public] },
        psk: None,
    })
    .unwrap();
    assert_eq!(open(&mut v2, &seal(&mut d, b"old keys")), None, "the old session is gone");
    // Last heard at 3 ms.
    d.poll(ms(502)).unwrap();
    assert!(d.poll_transmit().is_none(), "heard from within 500 ms: no new handshake yet");
    d.poll(ms(503)).unwrap();
    deliver(&mut d, &mut v2, ms(504));
    deliver(&mut v2, &mut d, ms(505));
    assert_eq!(open(&mut v2, &seal(&mut d, b"new keys")), Some(b"new keys".to_vec()));
    assert_eq!(d.stats().handshakes, 2);
}

#[test]
fn a_new_session_waits_longer_for_its_first_data_than_a_running_one_for_the_next() {
    // Over a path of seconds-long delays the first data is a round trip of the session
    // protocol away, which a handshake through a network emulator above the channel did not
    // see: the device must not take that silence for a VE that lost its keys.
    let (mut d, mut v, ..) = pair();
    handshake(&mut d, &mut v);
    assert!(FIRST_DATA_WITHIN > REHANDSHAKE_AFTER);
    let established = ms(2);
    d.poll(established + FIRST_DATA_WITHIN - ms(1)).unwrap();
    assert!(d.poll_transmit().is_none(), "no data yet, but within FIRST_DATA_WITHIN");
    d.poll(established + FIRST_DATA_WITHIN).unwrap();
    assert!(d.poll_transmit().is_some(), "still no data: a new handshake");
    // Once data came, the next silence is REHANDSHAKE_AFTER long.
    let (mut d, mut v, ..) = pair();
    session(&mut d, &mut v);
    d.poll(ms(3) + REHANDSHAKE_AFTER - ms(1)).unwrap();
    assert!(d.poll_transmit().is_none());
    d.poll(ms(3) + REHANDSHAKE_AFTER).unwrap();
    assert!(d.poll_transmit().is_some(), "a new handshake after REHANDSHAKE_AFTER of silence");
    assert_eq!(d.stats().handshakes, 1);
}

#[test]
fn each_session_in_a_row_without_data_waits_twice_as_long_for_it() {
    // A path longer than FIRST_DATA_WITHIN (`--delay 5`): a few handshakes, not one every 3 s.
    let (mut d, mut v, ..) = pair();
    let mut out = [0u8; 256];
    // Times out after `window` without data: the new handshake, answered at once (the
    // emulator does not delay it). Returns when the next session started.
    let mut times_out = |d: &mut SecureChannel, v: &mut SecureChannel, at, window| {
        d.poll(at + window - ms(1)).unwrap();
        assert!(d.poll_transmit().is_none(), "{window:?} after {at:?}: not yet");
        let at = at + window;
        d.poll(at).unwrap();
        let init = d.poll_transmit().expect("a new handshake");
        assert_eq!(v.handle_datagram(at, &init, &mut out).unwrap(), None);
        deliver(v, d, at);
        at
    };
    handshake(&mut d, &mut v);
    let mut at = ms(2);
    assert_eq!(FIRST_DATA_DOUBLINGS, 3);
    for doubling in [1, 2, 4, 8, 8] {
        at = times_out(&mut d, &mut v, at, FIRST_DATA_WITHIN * doubling);
    }
    assert_eq!(d.stats().handshakes, 6);
    // Data at last: the path works. After a silence of REHANDSHAKE_AFTER (the VE restarted,
    // say), the next session waits FIRST_DATA_WITHIN again.
    let mut out = [0u8; 256];
    let data = seal(&mut v, b"at last");
    assert_eq!(d.handle_datagram(at, &data, &mut out).unwrap(), Some(7));
    at = times_out(&mut d, &mut v, at, REHANDSHAKE_AFTER);
    times_out(&mut d, &mut v, at, FIRST_DATA_WITHIN);
}

#[test]
fn a_re_handshake_loses_nothing_in_flight_either_way() {
    let (mut d, mut v, ..) = pair();
    session(&mut d, &mut v);
    assert_eq!(open(&mut v, &seal(&mut d, b"confirm")), Some(b"confirm".to_vec()));
    // Silence: the device starts a new handshake; the VE answers and switches, but the device
    // has not read the answer yet: both still seal with the old keys meanwhile.
    d.poll(ms(600)).unwrap();
    deliver(&mut d, &mut v, ms(601));
    let answer: Vec<Vec<u8>> = std::iter::from_fn(|| v.poll_transmit()).collect();
    let from_device = seal(&mut d, b"old keys, device");
    let from_ve = seal(&mut v, b"old keys, ve");
    assert_eq!(open(&mut v, &from_device), Some(b"old keys, device".to_vec()));
    let mut out = [0u8; 256];
    for a in &answer {
        d.handle_datagram(ms(602), a, &mut out).unwrap();
    }
    assert_eq!(d.stats().handshakes, 2);
    assert_eq!(open(&mut d, &from_ve), Some(b"old keys, ve".to_vec()), "sealed before the switch");
    // The device speaks with the new keys; from then on the old ones are gone on both ends.
    assert_eq!(open(&mut v, &seal(&mut d, b"new")), Some(b"new".to_vec()));
    assert_eq!(open(&mut d, &seal(&mut v, b"new too")), Some(b"new too".to_vec()));
    assert_eq!(open(&mut v, &from_device), None, "its keys are gone");
    assert_eq!(v.stats().dropped_unauthenticated, 1, "only that late repeat");
    assert_eq!(d.stats().dropped_unauthenticated, 0);
}
