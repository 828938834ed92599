//! The attacks of the hardening issue against an authenticated session through the in-process
//! link (no root, no network): the device and VE nodes on their hosts, each link sealed by a
//! `SecureLink`, and every forgery of the table injected into what the device (and
//! the VE) receive, as if it came from the peer's own address — plus the session's own sealed
//! datagrams captured and played back. Pass means: every forgery counted as unauthenticated
//! and every replay as replayed, exactly; no force at the clamp; the link connected
//! throughout; one session each way; and the forces exactly those of the same session
//! without the attack. (tests/spoofed_udp.rs makes the same attacks over real UDP from a raw
//! socket.)

mod common;

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::{forged_force, forged_frame, ms, random_frames};
use steadyhand::runtime::{
    DeviceNode, DeviceNodeConfig, DeviceSpec, EnvironmentNode, EnvironmentNodeConfig, Host,
    LinkSpec, LinkState, SimulatedDevice,
};
use steadyhand::transport::secure::{SecureChannel, SecureConfig, StaticKeys};
use steadyhand::transport::{
    Body, DeviceState, InProcessLink, Link, LinkError, LinkStats, MAX_DOF, SecureLink,
};
use steadyhand::{Scenario, VirtualEnvironment};

const MAX_FORCE: f64 = 20.0;
const STEPS: u64 = 6000;

type Shared<T> = Arc<Mutex<T>>;

/// An in-process link end whose receiving side an attacker can add to (`inject`, handed out
/// before what the peer sent) and listen to (`heard`: every datagram the peer sent).
struct Tap {
    inner: InProcessLink,
    inject: Shared<VecDeque<Vec<u8>>>,
    heard: Shared<Vec<Vec<u8>>>,
}

impl Link for Tap {
    fn send(&mut self, frame: &[u8]) -> Result<(), LinkError> {
        self.inner.send(frame)
    }
    fn try_recv(&mut self, buf: &mut [u8]) -> Result<Option<usize>, LinkError> {
        if let Some(d) = self.inject.lock().unwrap().pop_front() {
            buf[..d.len()].copy_from_slice(&d);
            return Ok(Some(d.len()));
        }
        let got = self.inner.try_recv(buf)?;
        if let Some(n) = got {
            self.heard.lock().unwrap().push(buf[..n].to_vec());
        }
        Ok(got)
    }
    fn recv_timeout(&mut self, buf: &mut [u8], _: Duration) -> Result<Option<usize>, LinkError> {
        self.try_recv(buf)
    }
    fn stats(&self) -> LinkStats {
        self.inner.stats()
    }
    fn closing(&mut self) {
        self.inner.closing()
    }
}

/// The attacker's hands on one end: what to inject and what was heard.
#[derive(Clone, Default)]
struct Hands {
    inject: Shared<VecDeque<Vec<u8>>>,
    heard: Shared<Vec<Vec<u8>>>,
}

fn tap(inner: InProcessLink, hands: &Hands) -> Tap {
    Tap { inner, inject: Arc::clone(&hands.inject), heard: Arc::clone(&hands.heard) }
}

/// What one run gave, per tick and in total.
#[derive(Debug, Default)]
struct Run {
    f_e_recv: Vec<f64>,
    f_e: Vec<f64>,
    clamped: usize,
    not_connected: usize,
    device_joins: u64,
    ve_joins: u64,
    device_link: LinkStats,
    ve_link: LinkStats,
    forged_to_device: u64,
    forged_to_ve: u64,
    replayed_to_device: u64,
    /// Every datagram the VE sent the device, in order (what an attacker captures).
    heard_by_device: Vec<Vec<u8>>,
}

/// The static keys of the device and of the VE.
struct Keys {
    device: StaticKeys,
    ve: StaticKeys,
}

impl Keys {
    fn generate() -> Self {
        Self { device: StaticKeys::generate().unwrap(), ve: StaticKeys::generate().unwrap() }
    }

    /// The device's end of a sealed session with this VE over `link`.
    fn device_link(&self, link: Tap) -> SecureLink<Tap> {
        let config = SecureConfig::initiator(self.device.clone(), self.ve.public);
        SecureLink::new(link, SecureChannel::new(config).unwrap())
    }
}

/// fig4's device node on its host over `link`.
fn device_host(s: &Scenario, link: SecureLink<Tap>) -> Host<DeviceNode<1, SimulatedDevice<1>>> {
    let sim = SimulatedDevice::<1>::new(s, DeviceSpec::new(MAX_FORCE)).unwrap();
    let config = DeviceNodeConfig { session_id: 1, ..DeviceNodeConfig::from_scenario(s) };
    let node = DeviceNode::new(sim, config).unwrap();
    Host::new(node, LinkSpec::custom(Box::new(link))).unwrap()
}

fn state(sequence: u64, x: f64) -> Vec<u8> {
    let s = DeviceState { x: [x; MAX_DOF], v: [0.0; MAX_DOF], energy: 0.0, hand: None };
    forged_frame(sequence, Body::DeviceState(s))
}

/// What the attacker sends the device at tick `k` (the table, from 1 s to 4 s): a
/// different forgery each tick, then the VE's own sealed datagrams of 1 s earlier, played back.
fn forgeries(k: u64, heard_by_device: &[Vec<u8>]) -> (Vec<Vec<u8>>, usize) {
    let i = k.saturating_sub(1000);
    let forged = match k {
        1000..1200 => (0..5).map(|j| forged_force(1_000_000_000 + 5 * i + j, 40.0)).collect(),
        1200 => vec![forged_force(u64::MAX, 40.0)],
        1201..1241 => vec![forged_frame(0, Body::hello(5000 + i, 1000.0))],
        1241..1441 => (0..5).map(|j| state((1 << 62) + 5 * i + j, 1.0)).collect(),
        1441 => vec![forged_force(2, 15.0)],
        1442..2442 => (0..3).map(|j| forged_force(3 + 3 * i + j, 1e5)).collect(),
        2442..3442 => random_frames(k, 20),
        3442..4000 => {
            // Forged sealed datagrams: the Data kind, a nonce, noise.
            (0..4u64)
                .map(|j| {
                    let mut d = vec![3u8];
                    d.extend((1_000_000 + 4 * k + j).to_le_bytes());
                    d.extend((0..60u8).map(|b| b.wrapping_mul(k as u8)));
                    d
                })
                .collect()
        }
        _ => Vec::new(),
    };
    // Replays: what the device heard 1000 entries ago, once each, from 2 s on.
    let replays = if (2000..4000).contains(&k) {
        heard_by_device.get(heard_by_device.len().saturating_sub(1000)).cloned()
    } else {
        None
    };
    let n = usize::from(replays.is_some());
    (forged.into_iter().chain(replays).collect(), n)
}

/// fig4 for 6 s between a device and a VE host over a sealed in-process pair; with `attack`,
/// the forgeries above go to the device and forged device states to the VE.
fn run(attack: bool, keys: &Keys) -> Run {
    let s = Scenario::preset("fig4").unwrap();
    let v = SecureChannel::new(SecureConfig::responder(keys.ve.clone(), vec![keys.device.public]));
    let (a, b) = InProcessLink::pair();
    let (at_device, at_ve) = (Hands::default(), Hands::default());
    let ve_link = SecureLink::new(tap(b, &at_ve), v.unwrap());
    let mut device = device_host(&s, keys.device_link(tap(a, &at_device)));
    let world = VirtualEnvironment::<1>::new(&s.environment, s.dt).unwrap();
    let config = EnvironmentNodeConfig {
        session_id: 2,
        ..EnvironmentNodeConfig::from_scenario(&s).unwrap()
    };
    let node = EnvironmentNode::new(world, config).unwrap();
    let mut ve = Host::new(node, LinkSpec::custom(Box::new(ve_link))).unwrap();

    let mut out = Run::default();
    for k in 0..STEPS {
        if attack {
            let heard = at_device.heard.lock().unwrap().clone();
            let (forged, replays) = forgeries(k, &heard);
            out.forged_to_device += (forged.len() - replays) as u64;
            out.replayed_to_device += replays as u64;
            at_device.inject.lock().unwrap().extend(forged);
            if (1000..4000).contains(&k) && k % 3 == 0 {
                at_ve.inject.lock().unwrap().push_back(state(1_000_000_000 + k, 1e6));
                out.forged_to_ve += 1;
            }
        }
        let tick = device.step(ms(k)).unwrap();
        out.f_e_recv.push(tick.f_e_recv[0]);
        out.clamped += usize::from(tick.force[0].abs() >= MAX_FORCE);
        out.not_connected += usize::from(k > 200 && tick.link != LinkState::Connected);
        out.f_e.push(ve.step(ms(k)).unwrap()[0].f_e[0]);
    }
    out.device_joins = device.node().stats().peer_joins;
    out.ve_joins = ve.node().stats(0).unwrap().peer_joins;
    out.device_link = device.link_stats();
    out.ve_link = ve.link_stats();
    out.heard_by_device = at_device.heard.lock().unwrap().clone();
    out
}

#[test]
fn every_forgery_and_replay_is_dropped_and_counted_and_the_session_is_untouched() {
    let keys = Keys::generate();
    let genuine = run(false, &keys);
    assert!(genuine.f_e.iter().any(|f| *f > 1.0), "the session touches the wall");
    assert_eq!(genuine.device_link.dropped_unauthenticated, 0);
    let attacked = run(true, &keys);
    assert!(attacked.forged_to_device > 25_000, "{}", attacked.forged_to_device);
    assert!(attacked.replayed_to_device > 1000, "{}", attacked.replayed_to_device);

    // Every datagram forged at the device is counted as not authentic, every replay as a
    // replay: exactly, nothing else is lost in process.
    let d = attacked.device_link;
    assert!(d.authenticated && d.handshakes == 1, "{d:?}");
    assert_eq!(d.dropped_unauthenticated, attacked.forged_to_device, "{d:?}");
    assert_eq!(d.dropped_replayed, attacked.replayed_to_device, "{d:?}");
    assert_eq!(attacked.ve_link.dropped_unauthenticated, attacked.forged_to_ve);
    // …and none of it reached the session.
    assert_eq!(attacked.clamped, 0, "ticks at the clamp");
    assert_eq!(attacked.not_connected, 0, "ticks with the link not connected");
    assert_eq!((attacked.device_joins, attacked.ve_joins), (1, 1));
    assert_eq!(attacked.f_e_recv, genuine.f_e_recv, "the force the device felt");
    assert_eq!(attacked.f_e, genuine.f_e, "the VE's F_e");
}

#[test]
fn a_captured_session_played_to_a_device_with_no_ve_starts_nothing() {
    // What the VE sent in a whole session (its handshake answer, its sealed forces), played
    // back in time to the same device, restarted, with no VE: the answer is to a first
    // message this device never sent and the forces are sealed under keys it never had.
    let keys = Keys::generate();
    let s = Scenario::preset("fig4").unwrap();
    let captured = run(false, &keys).heard_by_device;
    assert!(captured.len() > 5000, "{} datagrams captured", captured.len());
    let (a, _silent_ve) = InProcessLink::pair();
    let hands = Hands::default();
    let mut device = device_host(&s, keys.device_link(tap(a, &hands)));
    let per_tick = captured.len().div_ceil(STEPS as usize);
    let mut felt = 0.0_f64;
    for (k, chunk) in (0..STEPS).zip(captured.chunks(per_tick)) {
        hands.inject.lock().unwrap().extend(chunk.iter().cloned());
        let tick = device.step(ms(k)).unwrap();
        felt = felt.max(tick.f_e_recv[0].abs()).max(tick.force[0].abs());
        assert_ne!(tick.link, LinkState::Connected, "tick {k}");
    }
    let link = device.link_stats();
    assert_eq!(link.handshakes, 0, "{link:?}");
    assert_eq!(device.node().stats().peer_joins, 0);
    assert_eq!(device.node().stats().forces_received, 0);
    assert_eq!(felt, 0.0, "no force rendered");
    // Every datagram was refused by the seal (the answer to an unknown first message among
    // them): nothing got as far as the session layer.
    assert_eq!(link.dropped_unauthenticated + link.dropped_replayed, captured.len() as u64);
}
