//! UDP link tests on 127.0.0.1 with OS-assigned ports; every wait is bounded.

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use steadyhand_transport::packet::{Body, EnvironmentForce, Packet, encode_to_vec};
use steadyhand_transport::udp::{READ_TIMEOUT, TIMEOUT_ROUNDING, check_peer};
use steadyhand_transport::{Endpoint, Link, LinkError, MAX_FRAME_LEN, UdpLink};

const WAIT: Duration = Duration::from_secs(2);

fn socket() -> (UdpSocket, SocketAddr) {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    let a = s.local_addr().unwrap();
    (s, a)
}

fn linked_pair() -> (UdpLink, UdpLink) {
    let ((sa, aa), (sb, ab)) = (socket(), socket());
    (UdpLink::from_socket(sa, ab).unwrap(), UdpLink::from_socket(sb, aa).unwrap())
}

/// A connected link `a` and an unconnected one `b` that filters (and counts) foreign
/// datagrams itself.
fn unconnected_pair() -> (UdpLink, UdpLink) {
    let ((sa, aa), (sb, ab)) = (socket(), socket());
    let b = UdpLink::unconnected(sb, aa).unwrap();
    assert!(!b.is_connected());
    (UdpLink::from_socket(sa, ab).unwrap(), b)
}

fn force(seq: u64, f0: f64) -> Packet {
    let mut f = EnvironmentForce::default();
    f.f[0] = f0;
    Packet {
        dof: 1,
        sequence: seq,
        sent_ns: seq * 1000,
        echo_ns: 0,
        body: Body::EnvironmentForce(f),
    }
}

/// The next frame, waiting at most `WAIT`.
fn recv(link: &mut UdpLink) -> Option<Vec<u8>> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    link.recv_timeout(&mut buf, WAIT).unwrap().map(|n| buf[..n].to_vec())
}

#[test]
fn two_sockets_exchange_frames_both_ways() {
    let (mut a, mut b) = linked_pair();
    for i in 0..20u8 {
        a.send(&[i; 40]).unwrap();
        assert_eq!(recv(&mut b).unwrap(), vec![i; 40]);
        b.send(&[i + 100; 17]).unwrap();
        assert_eq!(recv(&mut a).unwrap(), vec![i + 100; 17]);
    }
    assert_eq!(a.stats().sent, 20);
    assert_eq!(a.stats().received, 20);
    assert_eq!(b.stats().received, 20);
    assert_eq!(b.stats().dropped_foreign, 0);
    let mut buf = [0u8; 64];
    assert_eq!(a.try_recv(&mut buf).unwrap(), None);
}

#[test]
fn recv_timeout_waits_for_a_late_datagram_and_ends_when_nothing_comes() {
    let (mut a, mut b) = linked_pair();
    // It waits: a datagram sent 20 ms into a 2 s wait is caught.
    let sender = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(20));
        b.send(b"late").unwrap();
        b
    });
    let (a, got) = returns_within(Duration::from_secs(5), move || {
        let mut buf = [0u8; 64];
        let got = a.recv_timeout(&mut buf, Duration::from_secs(2)).unwrap();
        (a, got)
    });
    assert_eq!(got, Some(4));
    drop(sender.join().unwrap());
    // It ends with None when nothing comes, and try_recv after it does not wait (the socket
    // is a blocking one; a read that must not wait says so).
    let got = returns_within(Duration::from_secs(5), move || {
        let mut a = a;
        let mut buf = [0u8; 64];
        let waited = a.recv_timeout(&mut buf, Duration::from_millis(50)).unwrap();
        (waited, a.try_recv(&mut buf).unwrap())
    });
    assert_eq!(got, (None, None));
}

#[test]
fn a_wait_longer_than_the_read_timeout_sleeps_catches_a_datagram_late_in_it_and_ends_on_time() {
    // A wait sleeps in blocking reads of at most READ_TIMEOUT while more than that plus
    // TIMEOUT_ROUNDING is left, then in ppoll: a datagram after several of those reads is
    // caught, the wait slept rather than polled (a socket left non-blocking would spin
    // through it), and a wait that nothing ends returns at its deadline, not before.
    assert!(READ_TIMEOUT * 4 < Duration::from_millis(90), "the datagram comes reads later");
    let (a, mut b) = linked_pair();
    let sender = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(90));
        b.send(b"after several reads").unwrap();
        b
    });
    let (mut a, got, cpu) = returns_within(Duration::from_secs(10), move || {
        let mut a = a;
        let mut buf = [0u8; 64];
        let cpu = thread_cpu_time();
        let got = a.recv_timeout(&mut buf, Duration::from_secs(5)).unwrap();
        (a, got.map(|n| buf[..n].to_vec()), thread_cpu_time() - cpu)
    });
    assert_eq!(got.as_deref(), Some(&b"after several reads"[..]));
    // (90 ms of waiting; a poll loop would have spent about all of it on the CPU.)
    assert!(cpu < Duration::from_millis(30), "the wait used {cpu:?} of CPU");
    drop(sender.join().unwrap());
    for wait in [READ_TIMEOUT + TIMEOUT_ROUNDING, Duration::from_millis(100)] {
        let (link, elapsed, got) = returns_within(Duration::from_secs(10), move || {
            let start = Instant::now();
            let mut buf = [0u8; 64];
            let got = a.recv_timeout(&mut buf, wait).unwrap();
            (a, start.elapsed(), got)
        });
        a = link;
        assert_eq!(got, None);
        assert!(elapsed >= wait, "a {wait:?} wait ended after {elapsed:?}");
    }
    // A read that must not wait does not, though the socket is a blocking one with a
    // 20 ms read timeout (the quickest of five, so that a preempted one does not count).
    let quickest = returns_within(Duration::from_secs(10), move || {
        let mut buf = [0u8; 64];
        (0..5)
            .map(|_| {
                let start = Instant::now();
                assert_eq!(a.try_recv(&mut buf).unwrap(), None);
                start.elapsed()
            })
            .min()
            .unwrap()
    });
    assert!(quickest < READ_TIMEOUT / 2, "try_recv took {quickest:?}");
}

/// CPU time this thread has used.
fn thread_cpu_time() -> Duration {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid timespec to write to.
    let r = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(r, 0, "clock_gettime: {}", std::io::Error::last_os_error());
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

#[test]
fn a_stranger_s_datagram_during_a_wait_does_not_end_it() {
    // The wait is on the socket (a blocking read): a foreign datagram wakes an unconnected
    // link, is dropped and counted, and the wait goes on for the peer's.
    let (a, mut b) = unconnected_pair();
    let target = b.local_addr().unwrap();
    let (intruder, _) = socket();
    let sender = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(10));
        intruder.send_to(b"stranger", target).unwrap();
        std::thread::sleep(Duration::from_millis(30));
        let mut a = a;
        a.send(b"peer!").unwrap();
        a
    });
    let (b, got) = returns_within(Duration::from_secs(5), move || {
        let mut buf = [0u8; 64];
        let got = b.recv_timeout(&mut buf, Duration::from_secs(2)).unwrap();
        (b, got.map(|n| buf[..n].to_vec()))
    });
    drop(sender.join().unwrap());
    assert_eq!(got.as_deref(), Some(&b"peer!"[..]));
    assert_eq!((b.stats().dropped_foreign, b.stats().received), (1, 1));
}

/// Runs `f` on its own thread and returns its result, failing the test if it has not returned
/// within `limit` (a hang, not a speed: the limit is far above any real duration).
fn returns_within<T: Send + 'static>(limit: Duration, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(limit).expect("the call hung")
}

#[test]
fn third_socket_is_dropped_and_counted_as_foreign() {
    let (mut a, mut b) = unconnected_pair();
    let (intruder, _) = socket();
    let target = b.local_addr().unwrap();
    intruder.send_to(b"spoofed", target).unwrap();
    intruder.send_to(b"spoofed again", target).unwrap();
    a.send(b"genuine").unwrap();
    assert_eq!(recv(&mut b).unwrap(), b"genuine");
    let deadline = Instant::now() + WAIT;
    while b.stats().dropped_foreign < 2 && Instant::now() < deadline {
        let mut buf = [0u8; 64];
        assert_eq!(b.recv_timeout(&mut buf, Duration::from_millis(10)).unwrap(), None);
    }
    assert_eq!(b.stats().dropped_foreign, 2);
    assert_eq!(b.stats().received, 1);
}

#[test]
fn oversize_datagrams_are_dropped_and_counted() {
    let (peer, peer_addr) = socket();
    let (sb, _) = socket();
    let mut b = UdpLink::from_socket(sb, peer_addr).unwrap();
    let target = b.local_addr().unwrap();
    peer.send_to(&[0u8; MAX_FRAME_LEN + 1], target).unwrap();
    peer.send_to(&[7u8; 9000], target).unwrap();
    peer.send_to(b"fits", target).unwrap();
    assert_eq!(recv(&mut b).unwrap(), b"fits");
    assert_eq!(b.stats().dropped_oversize, 2);
    // Sending one is refused locally.
    let err = b.send(&[0u8; MAX_FRAME_LEN + 1]).unwrap_err();
    assert!(matches!(err, LinkError::FrameTooLarge { .. }));
    assert_eq!(b.stats().send_errors, 1);
}

#[test]
fn endpoints_exchange_packets_over_udp() {
    let (a, b) = linked_pair();
    let mut a = Endpoint::new(Box::new(a), 1).unwrap();
    let mut b = Endpoint::new(Box::new(b), 1).unwrap();
    for seq in 1..=10 {
        a.send_packet(&force(seq, seq as f64)).unwrap();
        let got = b.poll_timeout(WAIT).unwrap().expect("packet");
        assert_eq!(got, force(seq, seq as f64));
    }
    assert_eq!(b.stats().state.accepted, 10);
    assert_eq!(b.peer_sent_ns(), Some(10_000));
}

#[test]
fn malformed_datagrams_from_the_real_peer_are_counted_by_the_endpoint() {
    let (peer, peer_addr) = socket();
    let (sb, _) = socket();
    let link = UdpLink::from_socket(sb, peer_addr).unwrap();
    let target = link.local_addr().unwrap();
    let mut ep = Endpoint::new(Box::new(link), 1).unwrap();

    let good = encode_to_vec(&force(5, 1.0)).unwrap();
    let mut bad_crc = good.clone();
    bad_crc[40] ^= 0xFF;
    let mut nan = good.clone();
    nan[36..44].copy_from_slice(&f64::NAN.to_le_bytes());
    let body = nan.len() - 4;
    let crc = crc32c::crc32c(&nan[..body]);
    nan[body..].copy_from_slice(&crc.to_le_bytes());
    let mut three_dof = force(6, 1.0);
    three_dof.dof = 3;
    let three_dof = encode_to_vec(&three_dof).unwrap();

    for frame in [
        &b"garbage"[..],
        &b"SHND"[..],
        &good[..good.len() - 1],
        &bad_crc[..],
        &nan[..],
        &three_dof[..],
        &good[..],
    ] {
        peer.send_to(frame, target).unwrap();
    }
    let deadline = Instant::now() + WAIT;
    let mut got = None;
    while ep.stats().frames_received < 7 && Instant::now() < deadline {
        if let Some(p) = ep.poll_timeout(Duration::from_millis(20)).unwrap() {
            got = Some(p);
        }
    }
    assert_eq!(got, Some(force(5, 1.0)));
    let e = ep.stats().decode_errors;
    assert_eq!(e.bad_magic, 1, "{e:?}");
    assert_eq!(e.truncated, 2, "{e:?}");
    assert_eq!(e.bad_checksum, 1, "{e:?}");
    assert_eq!(e.non_finite, 1, "{e:?}");
    assert_eq!(e.dof_mismatch, 1, "{e:?}");
    assert_eq!(e.malformed(), 3);
    assert_eq!(e.total(), 6);
    assert_eq!(ep.link_stats().dropped_foreign, 0);
}

#[test]
fn unusable_peer_addresses_are_refused_when_the_link_is_made() {
    let cases = [
        ("127.0.0.1:0", "port 0"),
        ("0.0.0.0:7700", "unspecified"),
        ("[::]:7700", "unspecified"),
        ("255.255.255.255:7700", "broadcast"),
        ("224.0.0.1:7700", "multicast"),
        ("[ff02::1]:7700", "multicast"),
        ("[::1]:7700", "IPv6 peer for a socket bound to IPv4"),
        ("10.1.2.3:7700", "loopback"),
    ];
    for (peer, why) in cases {
        let peer: SocketAddr = peer.parse().unwrap();
        for err in [
            UdpLink::bind("127.0.0.1:0", peer).unwrap_err(),
            UdpLink::from_socket(socket().0, peer).unwrap_err(),
        ] {
            let text = err.to_string();
            assert!(matches!(err, LinkError::InvalidPeer { peer: p, .. } if p == peer), "{text}");
            assert!(text.contains(&peer.to_string()) && text.contains(why), "{peer}: {text}");
            assert_eq!(text.lines().count(), 1, "{text}");
        }
    }
    // Usable: a loopback peer (nobody need listen), a remote peer of a wildcard socket.
    UdpLink::bind("127.0.0.1:0", "127.0.0.1:9".parse().unwrap()).unwrap();
    UdpLink::bind("0.0.0.0:0", "10.1.2.3:9".parse().unwrap()).unwrap();
}

#[test]
fn address_family_must_match_the_bound_socket() {
    let v6: SocketAddr = "[::1]:7700".parse().unwrap();
    let v4: SocketAddr = "127.0.0.1:7701".parse().unwrap();
    let wild6: SocketAddr = "[::]:7700".parse().unwrap();
    for (local, peer) in [(v6, v4), (wild6, v4), (v4, v6)] {
        let err = check_peer(local, peer).unwrap_err();
        assert!(err.to_string().contains("IPv"), "{local} → {peer}: {err}");
    }
    check_peer(v6, "[::1]:7701".parse().unwrap()).unwrap();
    check_peer(wild6, "[2001:db8::1]:7701".parse().unwrap()).unwrap();
    check_peer(v4, "127.0.0.2:7700".parse().unwrap()).unwrap();
}

/// 127.255.255.255 is the broadcast address of the loopback network (Linux puts it in the
/// local routing table), which the peer check cannot know: sending there without
/// SO_BROADCAST is refused with EACCES, and that must come back as an error naming the peer.
#[cfg(target_os = "linux")]
#[test]
fn a_refused_send_is_an_error_naming_the_peer_even_through_the_emulator() {
    use steadyhand_transport::{Emulated, EmulatorConfig};
    let peer: SocketAddr = "127.255.255.255:7700".parse().unwrap();
    let mut link = UdpLink::bind("127.0.0.1:0", peer).unwrap();
    let err = link.send(b"hello").unwrap_err();
    assert!(!err.is_transient(), "{err}");
    match &err {
        LinkError::Send { peer: p, source } => {
            assert_eq!(*p, peer);
            assert_eq!(source.kind(), std::io::ErrorKind::PermissionDenied, "{err}");
        }
        other => panic!("expected LinkError::Send, got {other:?}"),
    }
    assert!(err.to_string().contains("127.255.255.255:7700"), "{err}");
    assert_eq!(link.stats().send_errors, 1);

    // Through the emulator with no delay the frame is due at once: the same send fails.
    let mut emu = Emulated::new(link, EmulatorConfig::default()).unwrap();
    let err = emu.send(b"hello").unwrap_err();
    assert!(matches!(err, LinkError::Send { .. }), "{err}");
    assert_eq!(emu.emulator_stats().inner_send_errors, 1);
}

#[test]
fn a_flood_from_another_address_costs_each_receive_a_bounded_number_of_reads() {
    use steadyhand_transport::MAX_SKIPPED_PER_RECV;
    let (mut a, mut b) = unconnected_pair();
    let (intruder, _) = socket();
    let target = b.local_addr().unwrap();
    let flood = 3 * MAX_SKIPPED_PER_RECV;
    for _ in 0..flood {
        intruder.send_to(b"flood", target).unwrap();
    }
    a.send(b"genuine").unwrap();
    // Loopback delivers in order: the genuine datagram waits behind the flood.
    std::thread::sleep(Duration::from_millis(50));
    let mut buf = [0u8; 64];
    let mut calls = 0;
    let got = loop {
        calls += 1;
        let before = b.stats().dropped_foreign;
        let got = b.try_recv(&mut buf).unwrap();
        let read = b.stats().dropped_foreign - before;
        assert!(read as usize <= MAX_SKIPPED_PER_RECV, "one receive read {read} foreign datagrams");
        if let Some(n) = got {
            break n;
        }
        assert!(calls < 10, "the genuine datagram never came");
    };
    assert_eq!(&buf[..got], b"genuine");
    assert_eq!(b.stats().dropped_foreign, flood as u64);
    assert_eq!(calls, 4, "three bounded receives of the flood, then the genuine one");
}

#[test]
fn a_connected_link_never_sees_another_address_s_datagrams() {
    // The kernel drops them before the socket's buffer: the genuine datagram behind a flood
    // comes with the first receive, and there is nothing to count.
    let (mut a, mut b) = linked_pair();
    assert!(a.is_connected() && b.is_connected());
    let (intruder, _) = socket();
    let target = b.local_addr().unwrap();
    for _ in 0..200 {
        intruder.send_to(b"flood", target).unwrap();
    }
    a.send(b"genuine").unwrap();
    let mut buf = [0u8; 64];
    // (5 s: a hang bound. Loopback delivers in order, so nothing can come behind it.)
    let n = b.recv_timeout(&mut buf, Duration::from_secs(5)).unwrap();
    let n = n.expect("the genuine datagram, first");
    assert_eq!(&buf[..n], b"genuine");
    assert_eq!(b.try_recv(&mut buf).unwrap(), None, "nothing of the flood behind it");
    assert_eq!((b.stats().dropped_foreign, b.stats().received), (0, 1));
    // Changing the peer reconnects: the old peer is the stranger now.
    let (mut c, c_addr) = {
        let (sc, ac) = socket();
        (UdpLink::from_socket(sc, target).unwrap(), ac)
    };
    b.set_peer(c_addr);
    a.send(b"old peer").unwrap();
    c.send(b"new peer").unwrap();
    assert_eq!(recv(&mut b).unwrap(), b"new peer");
    std::thread::sleep(Duration::from_millis(20));
    assert_eq!(b.try_recv(&mut buf).unwrap(), None);
}
