//! Zenoh links between sessions on loopback (real TCP, real Zenoh runtimes, in one process):
//! frames both ways, a shared VE's server telling users apart by their key, what is too
//! large dropped and counted, a full hand-off queue keeping the newest.

use std::time::{Duration, Instant};

use steadyhand_transport::zenoh_link::{force_key, state_key};
use steadyhand_transport::{
    Link, MAX_FRAME_LEN, PeerServer, Side, ZenohConfig, ZenohLink, ZenohServer,
};

/// A loopback endpoint on a port that was free a moment ago.
fn free_endpoint() -> String {
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    format!("tcp/127.0.0.1:{port}")
}

fn listening(endpoint: &str) -> ZenohConfig {
    ZenohConfig { listen: vec![endpoint.into()], ..ZenohConfig::default() }
}

fn connecting(endpoint: &str) -> ZenohConfig {
    ZenohConfig { connect: vec![endpoint.into()], ..ZenohConfig::default() }
}

/// Sends `frame` from `tx` every 10 ms until `rx` gets something, for at most 10 s; what came.
fn until_received(tx: &mut dyn Link, frame: &[u8], rx: &mut dyn Link) -> Vec<u8> {
    let start = Instant::now();
    let mut buf = [0u8; MAX_FRAME_LEN];
    while start.elapsed() < Duration::from_secs(10) {
        tx.send(frame).unwrap();
        if let Some(n) = rx.recv_timeout(&mut buf, Duration::from_millis(10)).unwrap() {
            return buf[..n].to_vec();
        }
    }
    panic!("nothing arrived within 10 s");
}

#[test]
fn frames_cross_both_ways_and_oversize_payloads_are_dropped_and_counted() {
    let endpoint = free_endpoint();
    let mut ve = ZenohLink::open(&listening(&endpoint), Side::Environment, "lab", "alice").unwrap();
    let mut device = ZenohLink::open(&connecting(&endpoint), Side::Device, "lab", "alice").unwrap();
    assert_eq!(until_received(&mut device, b"x_h", &mut ve), b"x_h");
    assert_eq!(until_received(&mut ve, b"F_e", &mut device), b"F_e");
    // A frame larger than any link carries is refused at the sender...
    let big = [7u8; MAX_FRAME_LEN + 1];
    assert!(device.send(&big).is_err());
    assert_eq!(device.stats().send_errors, 1);
    // ... and one published by anybody else on the key is dropped at the receiver (the
    // intruder's own link would refuse it: it publishes through Zenoh directly).
    let key = state_key("lab", "alice").unwrap();
    let intruder = connecting(&endpoint).open().unwrap();
    let before = ve.stats().dropped_oversize;
    let mut buf = [0u8; MAX_FRAME_LEN];
    // A hang bound: 1000 tries, 10 ms apart.
    for tries in 0.. {
        if ve.stats().dropped_oversize > before {
            break;
        }
        assert!(tries < 1000, "the oversize sample never came");
        intruder_put(&intruder, &key, &big);
        while ve.try_recv(&mut buf).unwrap().is_some() {}
        std::thread::sleep(Duration::from_millis(10));
    }
    // Nothing of it reached the receiver as a frame.
    assert!(ve.recv_timeout(&mut buf, Duration::from_millis(50)).unwrap().is_none());
}

#[test]
fn a_full_hand_off_queue_keeps_the_newest_frames() {
    let endpoint = free_endpoint();
    let small = ZenohConfig { inbox: 4, ..listening(&endpoint) };
    let mut ve = ZenohLink::open(&small, Side::Environment, "lab", "q").unwrap();
    let mut device = ZenohLink::open(&connecting(&endpoint), Side::Device, "lab", "q").unwrap();
    until_received(&mut device, &[0], &mut ve);
    // Empty the queue until the first frames still in flight have landed: 40 looks in a row,
    // 5 ms apart, found nothing (a loaded machine only makes that quiet longer). A hang
    // bound: 2000 looks.
    let mut buf = [0u8; MAX_FRAME_LEN];
    let mut quiet = 0;
    for looks in 0.. {
        assert!(looks < 2000, "frames kept coming");
        let mut any = false;
        while ve.try_recv(&mut buf).unwrap().is_some() {
            any = true;
        }
        quiet = if any { 0 } else { quiet + 1 };
        if quiet == 40 {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // 100 frames in bursts of ten. Zenoh's sender may itself drop some when its transmit
    // queue is full for 50 µs (a loaded machine: once the last burst), so what arrives is
    // counted, not assumed.
    for i in 1..=100u8 {
        device.send(&[i]).unwrap();
        if i % 10 == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let mut settled = (u64::MAX, Instant::now());
    // A hang bound: 2000 looks, 5 ms apart.
    for looks in 0.. {
        assert!(looks < 2000, "the counter never settled: {:?}", ve.stats());
        let dropped = ve.stats().dropped_queue;
        if dropped != settled.0 {
            settled = (dropped, Instant::now());
        } else if settled.1.elapsed() > Duration::from_millis(200) {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let mut got = Vec::new();
    while let Some(n) = ve.try_recv(&mut buf).unwrap() {
        assert_eq!(n, 1);
        got.push(buf[0]);
    }
    let dropped = ve.stats().dropped_queue;
    let arrived = dropped + got.len() as u64;
    assert!(dropped >= 1 && arrived <= 100, "{arrived} of 100 arrived: {:?}", ve.stats());
    assert_eq!(got.len(), 4, "the queue held its four");
    assert!(got.windows(2).all(|w| w[0] < w[1]), "in order: {got:?}");
    // The oldest went: the kept frames come after every dropped one (a queue that dropped
    // the newest would keep 1, 2, 3, 4).
    assert!(u64::from(got[0]) > dropped, "kept {got:?} with {dropped} dropped");
}

#[test]
fn a_server_tells_users_apart_by_their_key_and_answers_each_alone() {
    let endpoint = free_endpoint();
    let mut server = ZenohServer::open(&listening(&endpoint), "lab", 8).unwrap();
    let mut alice = ZenohLink::open(&connecting(&endpoint), Side::Device, "lab", "alice").unwrap();
    let mut bob = ZenohLink::open(&connecting(&endpoint), Side::Device, "lab", "bob").unwrap();
    let mut elsewhere =
        ZenohLink::open(&connecting(&endpoint), Side::Device, "other", "carol").unwrap();
    let mut buf = [0u8; MAX_FRAME_LEN];
    let mut ids = std::collections::BTreeMap::new();
    // A hang bound: 1000 rounds, 10 ms apart.
    for rounds in 0.. {
        if ids.len() >= 2 {
            break;
        }
        assert!(rounds < 1000, "heard {ids:?}");
        alice.send(b"alice").unwrap();
        bob.send(b"bob").unwrap();
        elsewhere.send(b"carol").unwrap();
        std::thread::sleep(Duration::from_millis(10));
        while let Some((id, n)) = server.try_recv_from(&mut buf).unwrap() {
            let name = server.user_name(id).unwrap().to_owned();
            assert_eq!(name.as_bytes(), &buf[..n], "peer {id} is named after its key");
            assert_eq!(*ids.entry(name).or_insert(id), id, "one id per user");
        }
    }
    assert_ne!(ids["alice"], ids["bob"]);
    assert!(!ids.contains_key("carol"), "another scene is not this server's");
    // What goes to alice reaches alice only; a server's wait hands over what comes.
    // (At most 1000 tries, each waiting 10 ms at least: a hang bound, not a speed.)
    let for_alice = (0..1000)
        .find_map(|_| {
            server.send_to(ids["alice"], b"for alice").unwrap();
            let got = alice.recv_timeout(&mut buf, Duration::from_millis(10)).unwrap();
            got.map(|n| buf[..n].to_vec())
        })
        .expect("nothing reached alice in 1000 tries");
    assert_eq!(for_alice, b"for alice");
    alice.send(b"alice").unwrap();
    let got = server.recv_timeout_from(&mut buf, Duration::from_secs(5)).unwrap();
    assert_eq!(got.map(|(id, n)| (id, buf[..n].to_vec())), Some((ids["alice"], b"alice".to_vec())));
    server.send_to(ids["bob"], b"for bob").unwrap();
    assert_eq!(bob.recv_timeout(&mut buf, Duration::from_secs(5)).unwrap(), Some(7));
    assert_eq!(&buf[..7], b"for bob");
    std::thread::sleep(Duration::from_millis(50));
    while let Some(n) = alice.try_recv(&mut buf).unwrap() {
        assert_eq!(&buf[..n], b"for alice", "bob's frame never reaches alice");
    }
    assert!(server.send_to(999, b"x").is_err(), "an unknown peer");
    let _ = force_key("lab", "alice").unwrap();
}

/// Publishes `payload` on `key` through a bare Zenoh session.
fn intruder_put(session: &steadyhand_transport::zenoh::Session, key: &str, payload: &[u8]) {
    use steadyhand_transport::zenoh::Wait as _;
    session.put(key, payload.to_vec()).wait().unwrap();
}
