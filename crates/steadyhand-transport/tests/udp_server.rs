//! The shared VE's UDP socket on 127.0.0.1: peers named by address with ids never reused, a
//! full table that never pushes out a talking peer, and replies to the right address.

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use steadyhand_transport::udp_server::FORGET_AFTER;
use steadyhand_transport::{PeerServer, UdpServer, Wait};

fn client() -> UdpSocket {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    s
}

/// The next datagram at the server within 2 s (a hang bound): (peer id, bytes).
fn recv(server: &mut UdpServer) -> Option<(u64, Vec<u8>)> {
    let mut buf = [0u8; 256];
    let got = server.recv_timeout_from(&mut buf, Duration::from_secs(2)).unwrap();
    got.map(|(id, n)| (id, buf[..n].to_vec()))
}

/// The next datagram at the server, the table's rules applied as of `now`: polled at most
/// 2000 times 1 ms apart (a hang bound).
fn recv_at(server: &mut UdpServer, now: Instant) -> Option<(u64, Vec<u8>)> {
    let mut buf = [0u8; 256];
    for _ in 0..2000 {
        if let Some((id, n)) = server.try_recv_from_at(&mut buf, now).unwrap() {
            return Some((id, buf[..n].to_vec()));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    None
}

#[test]
fn peers_get_their_own_ids_and_replies_reach_the_right_address() {
    let mut server = UdpServer::bind("127.0.0.1:0", 8).unwrap();
    let addr = server.local_addr().unwrap();
    let (a, b) = (client(), client());
    a.send_to(b"from a", addr).unwrap();
    b.send_to(b"from b", addr).unwrap();
    let (ida, x) = recv(&mut server).unwrap();
    let (idb, y) = recv(&mut server).unwrap();
    assert_eq!((x.as_slice(), y.as_slice()), (&b"from a"[..], &b"from b"[..]));
    assert_ne!(ida, idb);
    assert_eq!(server.peer_addr(ida), Some(a.local_addr().unwrap()));
    // Again from a: the same id.
    a.send_to(b"again", addr).unwrap();
    assert_eq!(recv(&mut server).unwrap().0, ida);
    // Replies reach the right address.
    server.send_to(idb, b"to b").unwrap();
    server.send_to(ida, b"to a").unwrap();
    let mut buf = [0u8; 16];
    let (n, from) = b.recv_from(&mut buf).unwrap();
    assert_eq!((&buf[..n], from), (&b"to b"[..], addr));
    let (n, _) = a.recv_from(&mut buf).unwrap();
    assert_eq!(&buf[..n], b"to a");
    assert_eq!(server.stats().received, 3);
}

#[test]
fn a_full_table_drops_newcomers_while_its_peer_talks_and_takes_them_after_its_silence() {
    let mut server = UdpServer::bind("127.0.0.1:0", 1).unwrap();
    let addr = server.local_addr().unwrap();
    let (a, b) = (client(), client());
    a.send_to(b"a", addr).unwrap();
    let (ida, _) = recv(&mut server).unwrap();
    // b while a is talking: dropped and counted, a keeps its place.
    b.send_to(b"b", addr).unwrap();
    a.send_to(b"a", addr).unwrap();
    assert_eq!(recv(&mut server).unwrap().0, ida);
    assert_eq!(server.stats().dropped_foreign, 1);
    // a falls silent past FORGET_AFTER (an instant that far on, not a wait): b takes the
    // place, under a new id.
    let later = Instant::now() + FORGET_AFTER + Duration::from_millis(100);
    b.send_to(b"b", addr).unwrap();
    let (idb, _) = recv_at(&mut server, later).unwrap();
    assert_ne!(idb, ida, "ids are never reused");
    assert_eq!(server.peer_addr(ida), None);
    assert_eq!(server.peer_addr(idb), Some(b.local_addr().unwrap()));
    assert!(server.send_to(ida, b"x").is_err(), "a has left the table");
}

#[test]
fn a_server_s_wait_sleeps_until_a_datagram_comes_or_its_timeout_ends() {
    let mut server = UdpServer::bind("127.0.0.1:0", 8).unwrap();
    let addr = server.local_addr().unwrap();
    let mut buf = [0u8; 64];
    // Nothing comes: the wait ends, with nothing, no earlier than asked.
    let start = Instant::now();
    assert_eq!(server.recv_timeout_from(&mut buf, Duration::from_millis(30)).unwrap(), None);
    assert!(start.elapsed() >= Duration::from_millis(30), "{:?}", start.elapsed());
    // A datagram sent while it sleeps ends the wait with it (2 s: a hang bound).
    let a = client();
    let sender = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(20));
        a.send_to(b"late", addr).unwrap();
        a
    });
    let got = server.recv_wait_from(&mut buf, Duration::from_secs(2), Wait::Block).unwrap();
    let a = sender.join().unwrap();
    let (id, n) = got.expect("the datagram ended the wait");
    assert_eq!((&buf[..n], server.peer_addr(id)), (&b"late"[..], Some(a.local_addr().unwrap())));
}
