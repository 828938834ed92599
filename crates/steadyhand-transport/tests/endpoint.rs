//! Receiving policy: `NewestWins` counters, and the `Endpoint` over in-process and emulated
//! links (newest state wins, control packets are kept, peer restarts reset the filter,
//! decode failures are counted by cause).

use std::time::Duration;

use steadyhand_core::delay::DelayProfile;
use steadyhand_transport::packet::{Body, DeviceState, EnvironmentForce, Packet, encode_to_vec};
use steadyhand_transport::{
    Arrival, Emulated, EmulatorConfig, Endpoint, EndpointError, InProcessLink, Jitter, Link,
    LinkError, ManualClock, NewestWins,
};

fn state(seq: u64) -> Packet {
    let mut s = DeviceState::default();
    s.x[0] = seq as f64;
    Packet { dof: 1, sequence: seq, sent_ns: seq * 10, echo_ns: 0, body: Body::DeviceState(s) }
}

fn control(seq: u64, body: Body) -> Packet {
    Packet { dof: 1, sequence: seq, sent_ns: seq * 10, echo_ns: 0, body }
}

#[test]
fn newest_wins_counts_stale_and_duplicates_separately() {
    let mut f = NewestWins::new();
    let verdicts: Vec<Arrival> = [1, 2, 2, 1, 5, 3, 6, 6, 0].iter().map(|&s| f.offer(s)).collect();
    use Arrival::*;
    assert_eq!(
        verdicts,
        [Accepted, Accepted, Duplicate, Stale, Accepted, Stale, Accepted, Duplicate, Stale]
    );
    let s = f.stats();
    assert_eq!((s.accepted, s.stale, s.duplicate), (4, 3, 2));
    assert_eq!(s.skipped, 2, "5 jumped over 3 and 4 (3 came late, and was stale)");
    assert_eq!(f.last_accepted(), Some(6));
    f.reset();
    assert_eq!(f.offer(0), Accepted);
    assert_eq!((f.stats().accepted, f.stats().skipped), (5, 2), "no gap across a reset");
    assert_eq!(f.offer(10), Accepted);
    assert_eq!(f.stats().skipped, 11);
}

fn endpoints() -> (Endpoint, Endpoint) {
    let (a, b) = InProcessLink::pair();
    (Endpoint::new(Box::new(a), 1).unwrap(), Endpoint::new(Box::new(b), 1).unwrap())
}

#[test]
fn endpoint_returns_the_newest_state_and_keeps_every_control_packet() {
    let (mut tx, mut rx) = endpoints();
    assert_eq!(rx.poll().unwrap(), None);
    tx.send_packet(&control(1, Body::hello(9, 1000.0))).unwrap();
    for seq in [3, 2, 5, 4, 5] {
        tx.send_packet(&state(seq)).unwrap();
    }
    tx.send_packet(&control(6, Body::Heartbeat)).unwrap();
    assert_eq!(rx.poll().unwrap(), Some(state(5)));
    let s = rx.stats();
    assert_eq!((s.state.accepted, s.state.stale, s.state.duplicate), (2, 2, 1));
    assert_eq!(s.state.skipped, 1, "5 jumped over 4, which came after it");
    assert_eq!(s.control_received, 2);
    assert_eq!(rx.pop_control().map(|p| p.sequence), Some(1));
    assert_eq!(rx.pop_control().map(|p| p.body), Some(Body::Heartbeat));
    assert_eq!(rx.pop_control(), None);
    assert_eq!(rx.peer_session(), Some(9));
    assert_eq!(rx.peer_sent_ns(), Some(60));

    // Older state later is dropped; the next poll has nothing new.
    tx.send_packet(&state(4)).unwrap();
    assert_eq!(rx.poll().unwrap(), None);
    assert_eq!(rx.stats().state.stale, 3);
    tx.send_packet(&state(7)).unwrap();
    assert_eq!(rx.poll().unwrap(), Some(state(7)));
}

#[test]
fn newest_wins_is_per_kind() {
    let (a, b) = InProcessLink::pair();
    let mut raw = a;
    let mut rx = Endpoint::new(Box::new(b), 1).unwrap();
    let force = Packet {
        body: Body::EnvironmentForce(EnvironmentForce::default()),
        ..state(1) // lower number than the DeviceState below, but its own stream
    };
    raw.send(&encode_to_vec(&state(10)).unwrap()).unwrap();
    assert_eq!(rx.poll().unwrap(), Some(state(10)));
    raw.send(&encode_to_vec(&force).unwrap()).unwrap();
    assert_eq!(rx.poll().unwrap(), Some(force));
}

#[test]
fn a_new_peer_session_restarts_the_numbering() {
    let (mut tx, mut rx) = endpoints();
    tx.send_packet(&control(0, Body::hello(1, 1000.0))).unwrap();
    tx.send_packet(&state(100)).unwrap();
    assert_eq!(rx.poll().unwrap(), Some(state(100)));
    // The peer restarts: new session, numbers from 0 again. In the same drain, the old
    // session's newer-numbered state must not win.
    tx.send_packet(&state(101)).unwrap();
    tx.send_packet(&control(0, Body::hello(2, 1000.0))).unwrap();
    tx.send_packet(&state(1)).unwrap();
    assert_eq!(rx.poll().unwrap(), Some(state(1)));
    assert_eq!(rx.stats().session_resets, 2);
    // The same Hello again (a duplicate) does not reset.
    tx.send_packet(&control(2, Body::hello(2, 1000.0))).unwrap();
    tx.send_packet(&state(1)).unwrap();
    assert_eq!(rx.poll().unwrap(), None);
    assert_eq!(rx.stats().session_resets, 2);
    assert_eq!(rx.stats().state.duplicate, 1);
    // After a Bye, a Hello with the same id is a new start.
    tx.send_packet(&control(3, Body::Bye { session_id: 2 })).unwrap();
    tx.send_packet(&control(0, Body::hello(2, 1000.0))).unwrap();
    tx.send_packet(&state(0)).unwrap();
    assert_eq!(rx.poll().unwrap(), Some(state(0)));
    assert_eq!(rx.peer_session(), Some(2));
}

#[test]
fn decode_failures_are_counted_by_cause() {
    let (a, b) = InProcessLink::pair();
    let mut raw = a;
    let mut rx = Endpoint::new(Box::new(b), 1).unwrap();
    let good = encode_to_vec(&state(1)).unwrap();
    let mut bad_crc = good.clone();
    bad_crc[38] ^= 4;
    let mut inf = good.clone();
    inf[36..44].copy_from_slice(&f64::INFINITY.to_le_bytes());
    let body = inf.len() - 4;
    let crc = crc32c::crc32c(&inf[..body]);
    inf[body..].copy_from_slice(&crc.to_le_bytes());
    let six = encode_to_vec(&Packet { dof: 6, ..state(2) }).unwrap();
    let mut long = good.clone();
    long.push(0);
    for f in [&b"nope"[..], &good[..10], &bad_crc, &inf, &six, &long, &good] {
        raw.send(f).unwrap();
    }
    assert_eq!(rx.poll().unwrap(), Some(state(1)));
    let e = rx.stats().decode_errors;
    assert_eq!(
        (e.bad_magic, e.truncated, e.bad_checksum, e.non_finite, e.dof_mismatch, e.bad_length),
        (1, 1, 1, 1, 1, 1)
    );
    assert_eq!(e.total(), 6);
    assert_eq!(rx.stats().frames_received, 7);
}

#[test]
fn endpoint_rejects_bad_dof_and_bad_packets() {
    let (a, _b) = InProcessLink::pair();
    assert!(matches!(Endpoint::new(Box::new(a), 7), Err(EndpointError::DofOutOfRange(7))));
    let (mut tx, _rx) = endpoints();
    let mut p = state(1);
    if let Body::DeviceState(s) = &mut p.body {
        s.v[0] = f64::NAN;
    }
    assert!(matches!(tx.send_packet(&p), Err(EndpointError::Encode(_))));
}

#[test]
fn link_errors_surface_from_poll() {
    let (tx, mut rx) = endpoints();
    drop(tx);
    assert!(matches!(rx.poll(), Err(LinkError::Disconnected)));
    assert_eq!(rx.stats().link_recv_errors, 1);
}

#[test]
fn newest_wins_over_an_emulated_network_never_goes_backwards() {
    let clock = ManualClock::new();
    let (a, b) = InProcessLink::pair();
    let config = EmulatorConfig {
        delay: DelayProfile::constant(0.005).unwrap(),
        jitter: Jitter::Uniform { low: 0.0, high: 0.004 },
        duplicate: 0.1,
        seed: 11,
        ..EmulatorConfig::default()
    };
    let emu = Emulated::with_clock(a, config, clock.clone()).unwrap();
    let mut tx = Endpoint::new(Box::new(emu), 1).unwrap();
    let mut rx = Endpoint::new(Box::new(b), 1).unwrap();
    let mut last = None;
    let mut accepted = 0;
    for seq in 0..3_000 {
        tx.send_packet(&state(seq)).unwrap();
        clock.advance(Duration::from_millis(1));
        if let Some(p) = rx.poll().unwrap() {
            assert!(last.is_none_or(|l| p.sequence > l), "{} after {last:?}", p.sequence);
            last = Some(p.sequence);
            accepted += 1;
        }
    }
    let s = rx.stats().state;
    assert!(s.stale > 0 && s.duplicate > 0, "{s:?}");
    assert!(accepted > 1_000);
}

#[test]
fn endpoint_works_through_a_trait_object_of_any_link() {
    let (a, b) = InProcessLink::pair();
    let links: Vec<Box<dyn Link>> = vec![Box::new(a), Box::new(b)];
    let mut eps: Vec<Endpoint> = links.into_iter().map(|l| Endpoint::new(l, 1).unwrap()).collect();
    eps[0].send_packet(&state(1)).unwrap();
    assert_eq!(eps[1].poll_timeout(Duration::from_secs(1)).unwrap(), Some(state(1)));
    assert_eq!(eps[1].link_stats().received, 1);
}

#[test]
fn a_bye_of_another_session_does_not_forget_the_peer() {
    use steadyhand_transport::{Inbound, Inbox};
    let packet = |body| Packet { dof: 1, sequence: 0, sent_ns: 0, echo_ns: 0, body };
    let mut inbox = Inbox::new(1).unwrap();
    let hello = inbox.handle_packet(packet(Body::hello(1, 1000.0)));
    let Inbound::Control(hello) = hello else { panic!("a Hello is a control packet") };
    // The inbox leaves it to its owner whether a Hello starts a new session.
    assert_eq!(inbox.peer_session(), None);
    inbox.begin_session(&hello);
    inbox.handle_packet(packet(Body::Bye { session_id: 2 }));
    assert_eq!(inbox.peer_session(), Some(1), "a stranger's Bye");
    inbox.handle_packet(packet(Body::Bye { session_id: 1 }));
    assert_eq!(inbox.peer_session(), None);
}
