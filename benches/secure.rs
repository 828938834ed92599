//! What authentication costs, and what a flood costs the loop, each against its baseline in
//! the same run (docs/BENCHMARKS.md, "Authentication").
//!
//! 1. **seal + open**: one 64-byte DeviceState sealed by the device's channel and opened by the
//!    VE's (ChaCha20-Poly1305 under an explicit nonce, the replay window), per call;
//! 2. **UDP round trip** device → VE → device on 127.0.0.1 between two threads, three ways
//!    that wait the same way (both ends busy-poll a non-blocking socket): **sealed**
//!    ([`SecureLink`] over [`UdpLink`]), **insecure** ([`UdpLink`], what `--insecure` runs)
//!    and **bare** (`std::net::UdpSocket` send/recv of the same 64 and 56 bytes). Alternating
//!    blocks, every round trip in an `hdrhistogram`;
//! 3. **handshake**: a whole Noise IK handshake between two channels in memory (two X25519
//!    key pairs' worth of Diffie-Hellman on each side), and over UDP with [`SecureLink`]s from
//!    the first send to the first frame opened;
//! 4. **flood**: a 1 kHz paced loop that reads its peer's link each tick ([`UdpLink`], as a
//!    node's host does) while the peer sends it a datagram a tick, with and without a thread
//!    sending foreign datagrams at it as fast as it can (1 M/s asked for), at an unconnected
//!    link and at a connected one (the default): the loop's period error p50/p99/p99.9, the
//!    rate reached and the share of the peer's datagrams received.
//!
//! `cargo bench --bench secure`; `STEADYHAND_BENCH_RT_BLOCKS` (default 10 blocks of 1000 round
//! trips per way), `STEADYHAND_BENCH_FLOOD_S` (seconds per flood configuration, default 5).

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use criterion::Criterion;
use hdrhistogram::Histogram;
use steadyhand::runtime::Pacer;
use steadyhand::transport::secure::{SecureChannel, SecureConfig, StaticKeys};
use steadyhand::transport::{Link, SecureLink, UdpLink};

const REQUEST_LEN: usize = 64;
const REPLY_LEN: usize = 56;

fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 10_000_000_000, 3).expect("histogram bounds")
}

fn us(h: &Histogram<u64>, q: f64) -> f64 {
    h.value_at_quantile(q) as f64 / 1000.0
}

fn row(name: &str, h: &Histogram<u64>) {
    println!(
        "  {name:<28} p50 {:>8.2} µs  p99 {:>8.2}  p99.9 {:>8.2}  max {:>9.2}  (n = {})",
        us(h, 0.5),
        us(h, 0.99),
        us(h, 0.999),
        h.max() as f64 / 1000.0,
        h.len()
    );
}

/// A device and a VE channel that trust each other, not yet shaken hands.
fn channels() -> (SecureChannel, SecureChannel) {
    let (device, ve) = (StaticKeys::generate().unwrap(), StaticKeys::generate().unwrap());
    let d = SecureChannel::new(SecureConfig::initiator(device.clone(), ve.public)).unwrap();
    let v = SecureChannel::new(SecureConfig::responder(ve, vec![device.public])).unwrap();
    (d, v)
}

/// The handshake between `d` and `v` in memory.
fn handshake(d: &mut SecureChannel, v: &mut SecureChannel) {
    let mut out = [0u8; 256];
    d.poll(Duration::ZERO).unwrap();
    while let Some(m) = d.poll_transmit() {
        v.handle_datagram(Duration::ZERO, &m, &mut out).unwrap();
    }
    while let Some(m) = v.poll_transmit() {
        d.handle_datagram(Duration::ZERO, &m, &mut out).unwrap();
    }
    assert!(d.is_established() && v.is_established());
}

// ------------------------------------------------------------------------ round trips

/// One end of a round-trip pair: sends a frame, spins until one arrives.
trait End: Send {
    fn send(&mut self, frame: &[u8]);
    /// Busy-polls until a frame arrives (or 2 s pass: then 0).
    fn recv(&mut self, buf: &mut [u8]) -> usize;
}

impl<L: Link + Send> End for L {
    fn send(&mut self, frame: &[u8]) {
        Link::send(self, frame).expect("send");
    }
    fn recv(&mut self, buf: &mut [u8]) -> usize {
        let until = Instant::now() + Duration::from_secs(2);
        while Instant::now() < until {
            if let Some(n) = self.try_recv(buf).expect("recv") {
                return n;
            }
        }
        0
    }
}

/// A bare non-blocking socket connected to its peer.
struct Bare(UdpSocket);

impl End for Bare {
    fn send(&mut self, frame: &[u8]) {
        self.0.send(frame).expect("send");
    }
    fn recv(&mut self, buf: &mut [u8]) -> usize {
        let until = Instant::now() + Duration::from_secs(2);
        while Instant::now() < until {
            match self.0.recv(buf) {
                Ok(n) => return n,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                Err(e) => panic!("recv: {e}"),
            }
        }
        0
    }
}

fn sockets() -> (UdpSocket, UdpSocket) {
    let a = UdpSocket::bind("127.0.0.1:0").unwrap();
    let b = UdpSocket::bind("127.0.0.1:0").unwrap();
    (a, b)
}

/// The device and VE ends of one way to do the round trip.
fn pair(way: &str) -> (Box<dyn End>, Box<dyn End>) {
    let (a, b) = sockets();
    let (a_addr, b_addr): (SocketAddr, SocketAddr) =
        (a.local_addr().unwrap(), b.local_addr().unwrap());
    match way {
        "bare" => {
            for (s, peer) in [(&a, b_addr), (&b, a_addr)] {
                s.connect(peer).unwrap();
                s.set_nonblocking(true).unwrap();
            }
            (Box::new(Bare(a)), Box::new(Bare(b)))
        }
        "insecure" => (
            Box::new(UdpLink::from_socket(a, b_addr).unwrap()),
            Box::new(UdpLink::from_socket(b, a_addr).unwrap()),
        ),
        _ => {
            let (d, v) = channels();
            let mut device = SecureLink::new(UdpLink::from_socket(a, b_addr).unwrap(), d);
            let mut ve = SecureLink::new(UdpLink::from_socket(b, a_addr).unwrap(), v);
            // The handshake, then one frame each way so both ends hold confirmed keys.
            let mut buf = [0u8; 256];
            let until = Instant::now() + Duration::from_secs(5);
            while !device.channel().is_established() || !ve.channel().is_established() {
                assert!(Instant::now() < until, "no handshake");
                Link::send(&mut device, &[0; REQUEST_LEN]).unwrap();
                let _ = ve.try_recv(&mut buf).unwrap();
                let _ = device.try_recv(&mut buf).unwrap();
            }
            End::send(&mut device, &[0; REQUEST_LEN]);
            while End::recv(&mut ve, &mut buf) == 0 {}
            End::send(&mut ve, &[0; REPLY_LEN]);
            while End::recv(&mut device, &mut buf) == 0 {}
            (Box::new(device), Box::new(ve))
        }
    }
}

/// The VE end of way `way` in a thread: while `active` names it, busy-polls and answers every
/// request with a reply; otherwise sleeps (so only one pair spins at a time on the two
/// cores); ends with `stop`.
fn echo(
    mut ve: Box<dyn End>,
    way: usize,
    active: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let mut buf = [0u8; 512];
        while !stop.load(Ordering::Relaxed) {
            if active.load(Ordering::Relaxed) != way as u64 {
                std::thread::sleep(Duration::from_millis(1));
                continue;
            }
            if ve.recv(&mut buf) > 0 {
                ve.send(&[7u8; REPLY_LEN]);
            }
        }
    })
}

fn round_trips() {
    let blocks: usize =
        std::env::var("STEADYHAND_BENCH_RT_BLOCKS").ok().and_then(|v| v.parse().ok()).unwrap_or(10);
    let ways = ["bare", "insecure", "sealed"];
    let stop = Arc::new(AtomicBool::new(false));
    let active = Arc::new(AtomicU64::new(u64::MAX));
    let mut ends: Vec<(Box<dyn End>, std::thread::JoinHandle<()>)> = ways
        .iter()
        .enumerate()
        .map(|(i, w)| {
            let (device, ve) = pair(w);
            (device, echo(ve, i, Arc::clone(&active), Arc::clone(&stop)))
        })
        .collect();
    let mut hist: Vec<Histogram<u64>> = ways.iter().map(|_| histogram()).collect();
    let mut buf = [0u8; 512];
    for block in 0..blocks + 1 {
        for (i, (device, _)) in ends.iter_mut().enumerate() {
            active.store(i as u64, Ordering::Relaxed);
            // (Its echo thread wakes within a millisecond.)
            std::thread::sleep(Duration::from_millis(3));
            for _ in 0..1000 {
                let t = Instant::now();
                device.send(&[1u8; REQUEST_LEN]);
                let n = device.recv(&mut buf);
                assert_eq!(n, REPLY_LEN, "{}: lost reply", ways[i]);
                // The first block warms both ends up.
                if block > 0 {
                    hist[i].saturating_record(t.elapsed().as_nanos() as u64);
                }
            }
        }
    }
    println!("UDP round trip 127.0.0.1, two threads, both ends busy-polling (64 B there, 56 back)");
    for (w, h) in ways.iter().zip(&hist) {
        row(w, h);
    }
    println!(
        "  sealed − insecure: p50 {:+.2} µs, p99 {:+.2} µs; insecure / bare p50 {:.2}",
        us(&hist[2], 0.5) - us(&hist[1], 0.5),
        us(&hist[2], 0.99) - us(&hist[1], 0.99),
        us(&hist[1], 0.5) / us(&hist[0], 0.5)
    );
    stop.store(true, Ordering::Relaxed);
    for (_, handle) in ends.drain(..) {
        handle.join().unwrap();
    }
}

// ------------------------------------------------------------------------ handshakes

fn handshakes() {
    let mut memory = histogram();
    for _ in 0..500 {
        let (mut d, mut v) = channels();
        let t = Instant::now();
        handshake(&mut d, &mut v);
        memory.saturating_record(t.elapsed().as_nanos() as u64);
    }
    let mut udp = histogram();
    for _ in 0..100 {
        let (a, b) = sockets();
        let (a_addr, b_addr) = (a.local_addr().unwrap(), b.local_addr().unwrap());
        let (d, v) = channels();
        let mut device = SecureLink::new(UdpLink::from_socket(a, b_addr).unwrap(), d);
        let mut ve = SecureLink::new(UdpLink::from_socket(b, a_addr).unwrap(), v);
        let mut buf = [0u8; 256];
        let t = Instant::now();
        // The device's first send starts the handshake (the frame itself waits for it); it
        // sends again until the VE has opened one.
        loop {
            Link::send(&mut device, &[1u8; REQUEST_LEN]).unwrap();
            if ve.try_recv(&mut buf).unwrap().is_some() {
                break;
            }
            let _ = device.try_recv(&mut buf).unwrap();
            assert!(t.elapsed() < Duration::from_secs(5), "no handshake");
        }
        udp.saturating_record(t.elapsed().as_nanos() as u64);
    }
    println!("Noise IK handshake (X25519, ChaCha20-Poly1305, BLAKE2s)");
    row("in memory, both ends", &memory);
    row("UDP, first send → first open", &udp);
}

// ------------------------------------------------------------------------ flood

/// How the flood bench's loop is set up.
#[derive(Clone, Copy, PartialEq)]
enum Flood {
    /// No flood.
    None,
    /// A flood at a link that filters foreign datagrams itself ([`UdpLink::unconnected`]).
    AtUnconnected,
    /// A flood at a link connected to its peer ([`UdpLink::from_socket`], the default): the
    /// kernel drops the flood.
    AtConnected,
}

/// A 1 kHz paced loop reading its peer's link every tick for `seconds`, while the peer sends
/// it one datagram a tick and, unless `Flood::None`, a thread sends foreign datagrams at it
/// as fast as it can; returns the loop's period errors, the foreign datagrams sent per second
/// and the share of the peer's datagrams the loop received.
fn paced_under_flood(seconds: f64, flood: Flood) -> (Histogram<u64>, f64, f64) {
    let (loop_socket, peer) = sockets();
    let target = loop_socket.local_addr().unwrap();
    let peer_addr = peer.local_addr().unwrap();
    let mut link = match flood {
        Flood::AtUnconnected => UdpLink::unconnected(loop_socket, peer_addr).unwrap(),
        _ => UdpLink::from_socket(loop_socket, peer_addr).unwrap(),
    };
    let stop = Arc::new(AtomicBool::new(false));
    let flooder = (flood != Flood::None).then(|| {
        let stop = Arc::clone(&stop);
        std::thread::spawn(move || {
            let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
            socket.connect(target).unwrap();
            let junk = [0x5au8; 64];
            // 1 M/s asked for: 1000 datagrams per millisecond, as fast as the core allows.
            let start = Instant::now();
            let mut n: u64 = 0;
            while !stop.load(Ordering::Relaxed) {
                let due = (start.elapsed().as_secs_f64() * 1e6) as u64;
                while n < due {
                    // (A connected target's kernel answers with ICMP port unreachable, which
                    // fails a later send: count only what went.)
                    if socket.send(&junk).is_ok() {
                        n += 1;
                    } else {
                        break;
                    }
                }
                std::hint::spin_loop();
            }
            n as f64 / start.elapsed().as_secs_f64()
        })
    });
    let mut pacer = Pacer::new(1000.0).unwrap();
    let ticks = (seconds * 1000.0) as usize;
    let mut errors = histogram();
    let mut buf = [0u8; 512];
    let mut last: Option<Instant> = None;
    let mut genuine_sent = 0u64;
    for _ in 0..ticks {
        pacer.wait();
        // The period error as the pacer's summary counts it: |actual period − 1 ms|.
        let now = Instant::now();
        if let Some(prev) = last {
            let err = (now - prev).abs_diff(pacer.period()).as_nanos() as u64;
            errors.saturating_record(err.max(1));
        }
        last = Some(now);
        // The peer's datagram of this tick, then what a node's host does each tick: drain the
        // link (an unconnected one skips foreign datagrams, at most 64 per call, counted).
        if peer.send_to(&[0xa5; 56], target).is_ok() {
            genuine_sent += 1;
        }
        for _ in 0..64 {
            if link.try_recv(&mut buf).unwrap().is_none() {
                break;
            }
        }
    }
    stop.store(true, Ordering::Relaxed);
    let rate = flooder.map_or(0.0, |f| f.join().unwrap());
    if flood == Flood::AtUnconnected {
        assert!(link.stats().dropped_foreign > 0, "the flood reached the loop");
    }
    let delivered = link.stats().received as f64 / genuine_sent.max(1) as f64;
    (errors, rate, delivered)
}

fn floods() {
    let seconds: f64 =
        std::env::var("STEADYHAND_BENCH_FLOOD_S").ok().and_then(|v| v.parse().ok()).unwrap_or(5.0);
    println!("1 kHz paced loop reading its UDP link every tick: period error (how late each tick)");
    for (name, flood) in [
        ("no flood", Flood::None),
        ("unconnected", Flood::AtUnconnected),
        ("connected", Flood::AtConnected),
    ] {
        let (errors, rate, delivered) = paced_under_flood(seconds, flood);
        let what = match flood {
            Flood::None => name.to_owned(),
            _ => format!("{name}, flood {:.2} M/s", rate / 1e6),
        };
        row(&what, &errors);
        println!("  {:<28} peer's datagrams received {:.1} %", "", 100.0 * delivered);
    }
}

/// Seal and open of one 64-byte frame, timed per batch of 1000 (the per-call time), with
/// encode + decode of the same frame (what every datagram costs without a seal) beside it.
fn seal_open() {
    use steadyhand::transport::{Body, DeviceState, Packet, decode, encode};
    let (mut d, mut v) = channels();
    handshake(&mut d, &mut v);
    let frame = [3u8; REQUEST_LEN];
    let (mut sealed, mut opened) = ([0u8; 256], [0u8; 256]);
    let packet = Packet {
        dof: 1,
        sequence: 1,
        sent_ns: 1,
        echo_ns: 0,
        body: Body::DeviceState(DeviceState { x: [0.1; 6], v: [0.0; 6], energy: 0.0, hand: None }),
    };
    let mut wire = [0u8; 256];
    let (mut seal_h, mut open_h, mut codec_h) = (histogram(), histogram(), histogram());
    for _ in 0..200 {
        let t = Instant::now();
        let mut lens = [0usize; 1000];
        let mut batch = Vec::with_capacity(1000);
        for len in lens.iter_mut() {
            *len = d.seal(&frame, &mut sealed).unwrap();
            batch.push(sealed);
        }
        seal_h.saturating_record((t.elapsed().as_nanos() / 1000) as u64);
        let t = Instant::now();
        for (datagram, len) in batch.iter().zip(lens) {
            let n = v.handle_datagram(Duration::ZERO, &datagram[..len], &mut opened).unwrap();
            assert_eq!(n, Some(REQUEST_LEN));
        }
        open_h.saturating_record((t.elapsed().as_nanos() / 1000) as u64);
        let t = Instant::now();
        for _ in 0..1000 {
            let n = encode(&packet, &mut wire).unwrap();
            std::hint::black_box(decode(&wire[..n]).unwrap());
        }
        codec_h.saturating_record((t.elapsed().as_nanos() / 1000) as u64);
    }
    println!("Per datagram (64-byte frame), mean of each batch of 1000");
    row("seal", &seal_h);
    row("open (replay window + AEAD)", &open_h);
    row("encode + decode (no seal)", &codec_h);
}

fn main() {
    // `cargo test --benches` runs this with --bench absent: a smoke run only.
    let smoke = !std::env::args().any(|a| a == "--bench");
    if smoke {
        let (mut d, mut v) = channels();
        handshake(&mut d, &mut v);
        return;
    }
    seal_open();
    round_trips();
    handshakes();
    floods();

    let mut criterion = Criterion::default()
        .sample_size(20)
        .measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(500))
        .configure_from_args();
    let (mut d, mut v) = channels();
    handshake(&mut d, &mut v);
    let frame = [3u8; REQUEST_LEN];
    let (mut sealed, mut opened) = ([0u8; 256], [0u8; 256]);
    criterion.bench_function("secure/seal_open_64B", |b| {
        b.iter(|| {
            let n = d.seal(&frame, &mut sealed).unwrap();
            v.handle_datagram(Duration::ZERO, &sealed[..n], &mut opened).unwrap()
        })
    });
    criterion.bench_function("secure/handshake_in_memory", |b| {
        b.iter_batched(
            channels,
            |(mut d, mut v)| handshake(&mut d, &mut v),
            criterion::BatchSize::SmallInput,
        )
    });
    criterion.final_summary();
}
