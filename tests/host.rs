//! The runtime's host over real links (in-process pairs, UDP on 127.0.0.1 and iceoryx2) in
//! real time: what it does at the edges of a session, and smoke tests of the loops whose
//! rules `tests/host_clock.rs` runs on a manual clock.

use std::ops::ControlFlow;
use std::time::Duration;

use steadyhand::runtime::{
    DeviceNode, DeviceNodeConfig, DeviceSpec, EnvironmentNode, EnvironmentNodeConfig, Host,
    HostError, LinkSpec, LocalHost, SimulatedDevice,
};
use steadyhand::transport::{
    EmulatorConfig, InProcessLink, PeerServer, SecureConfig, Side, StaticKeys,
};
use steadyhand::{DelayProfile, Scenario, VirtualEnvironment};

type DeviceHost = Host<DeviceNode<1, SimulatedDevice<1>>>;
type VeHost = Host<EnvironmentNode<1>>;

fn delayed(seconds: f64) -> EmulatorConfig {
    EmulatorConfig { delay: DelayProfile::constant(seconds).unwrap(), ..EmulatorConfig::default() }
}

fn pair(device_delay: f64) -> (DeviceHost, VeHost) {
    let s = Scenario::preset("fig4").unwrap();
    let (a, b) = InProcessLink::pair();
    let device = SimulatedDevice::<1>::new(&s, DeviceSpec::new(20.0)).unwrap();
    let node = DeviceNode::new(device, DeviceNodeConfig::from_scenario(&s)).unwrap();
    let dev = Host::new(node, LinkSpec::custom(Box::new(a)).with_emulator(delayed(device_delay)));
    let world = VirtualEnvironment::new(&s.environment, s.dt).unwrap();
    let node =
        EnvironmentNode::new(world, EnvironmentNodeConfig::from_scenario(&s).unwrap()).unwrap();
    let ve = Host::new(node, LinkSpec::custom(Box::new(b)));
    (dev.unwrap(), ve.unwrap())
}

/// `ticks` device ticks, each followed by the wait for the force that answers it (lock
/// step: `DeviceNode::answered`).
fn tick_and_wait_for_each_answer<S: PeerServer + ?Sized>(
    dev: &mut Host<DeviceNode<1, SimulatedDevice<1>>, S>,
    ticks: u64,
) {
    for tick in 0..ticks {
        dev.step(dev.elapsed()).unwrap();
        wait_for_the_answer(dev, tick);
    }
}

/// Waits until the device took the answer to its newest state (`Host::wait_answer`; 2 s: a
/// hang bound, not a timing check).
fn wait_for_the_answer<S: PeerServer + ?Sized>(
    dev: &mut Host<DeviceNode<1, SimulatedDevice<1>>, S>,
    tick: u64,
) {
    assert!(dev.wait_answer(Duration::from_secs(2)).unwrap(), "tick {tick}");
}

fn ms(k: u64) -> Duration {
    Duration::from_millis(k)
}

#[test]
fn a_peer_no_datagram_can_reach_is_an_error_at_the_first_send() {
    // 127.255.255.255 passes the address checks (it is not the limited broadcast address) but
    // the kernel refuses to send to it: the host reports that instead of waiting for a peer
    // that can never answer.
    let s = Scenario::preset("fig4").unwrap();
    let device = SimulatedDevice::<1>::new(&s, DeviceSpec::new(20.0)).unwrap();
    let node = DeviceNode::new(device, DeviceNodeConfig::from_scenario(&s)).unwrap();
    let spec = LinkSpec::udp_insecure(
        "127.0.0.1:0".parse().unwrap(),
        "127.255.255.255:7700".parse().unwrap(),
    );
    let mut host = Host::new(node, spec).unwrap();
    let err = host.wait_for_peer(Duration::from_secs(2), None).unwrap_err();
    assert!(matches!(err, HostError::Send(_)), "{err}");
    assert!(err.to_string().contains("127.255.255.255"), "{err}");
}

#[test]
fn a_port_in_use_is_an_open_error_naming_it() {
    let taken = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap();
    let s = Scenario::preset("fig4").unwrap();
    let world = VirtualEnvironment::<1>::new(&s.environment, s.dt).unwrap();
    let node =
        EnvironmentNode::new(world, EnvironmentNodeConfig::from_scenario(&s).unwrap()).unwrap();
    let err = Host::new(node, LinkSpec::udp_insecure(addr, "127.0.0.1:9".parse().unwrap()))
        .err()
        .unwrap();
    assert!(matches!(err, HostError::Open { .. }), "{err}");
    assert!(err.to_string().contains(&addr.to_string()), "{err}");
}

#[test]
fn garbage_from_the_peer_costs_a_tick_a_bounded_number_of_frames() {
    use steadyhand::runtime::MAX_UNDECODABLE_PER_TICK;
    use steadyhand::transport::Link;
    // 200 undecodable frames, then a genuine session's, from the peer's end of the link (as
    // spoofed clear text would come): each tick takes at most 64 of them, and the rest of the
    // queue, the genuine frames among them, on the ticks after.
    let s = Scenario::preset("fig4").unwrap();
    let (mut attacker, b) = InProcessLink::pair();
    let world = VirtualEnvironment::new(&s.environment, s.dt).unwrap();
    let node =
        EnvironmentNode::new(world, EnvironmentNodeConfig::from_scenario(&s).unwrap()).unwrap();
    let mut ve: VeHost = Host::new(node, LinkSpec::custom(Box::new(b))).unwrap();
    for i in 0..200u8 {
        attacker.send(&[i; 40]).unwrap();
    }
    let undecodable = |ve: &VeHost| ve.node().endpoint_stats(0).unwrap().decode_errors.total();
    for tick in 1..=3 {
        ve.step(ms(tick)).unwrap();
        assert_eq!(undecodable(&ve), tick * MAX_UNDECODABLE_PER_TICK, "tick {tick}");
    }
    ve.step(ms(4)).unwrap();
    assert_eq!(undecodable(&ve), 200, "the rest, and nothing left behind");
    assert_eq!(ve.node().endpoint_stats(0).unwrap().frames_received, 200);
}

#[test]
fn a_device_clocked_ve_stops_while_it_waits_for_the_next_state() {
    // The VE's period is 1 s: after the device's last state it waits 1.5 s for the next
    // before ticking on its own clock. Told to stop meanwhile, it ends in that wait: the
    // last state's answer is its last tick.
    let (mut dev, mut ve) = pair(0.0);
    let stop = std::sync::atomic::AtomicBool::new(false);
    let states_at_each_tick = std::thread::scope(|scope| {
        // 60 s: a hang bound, not a timing check.
        let ve_loop = scope.spawn(|| {
            let mut states = Vec::new();
            let summary =
                ve.run_clocked(ms(1000), Some(Duration::from_secs(60)), Some(&stop), |h, _| {
                    states.push(h.node().endpoint_stats(0).unwrap().state.accepted);
                    ControlFlow::Continue(())
                });
            summary.unwrap();
            states
        });
        dev.wait_for_peer(Duration::from_secs(60), None).unwrap();
        tick_and_wait_for_each_answer(&mut dev, 20);
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        ve_loop.join().unwrap()
    });
    let last = ve.node().endpoint_stats(0).unwrap().state.accepted;
    assert_eq!(last, 20);
    let after_the_last = states_at_each_tick.iter().filter(|&&n| n == last).count();
    assert_eq!(after_the_last, 1, "no tick after the last state: {states_at_each_tick:?}");
}

#[test]
fn over_iceoryx2_a_host_moved_to_its_thread_and_a_local_host_answer_every_tick() {
    // The VE is a `Host::new` (thread-safe iceoryx2 ports), built here and moved to the
    // thread that runs it; the device a `LocalHost` (the plain `ipc` ports, as the CLI
    // builds them) on this thread. Each of the device's 300 ticks is answered (one more
    // force comes where the OS held a tick for 1.5 ms and the VE's own clock ticked).
    let s = Scenario::preset("fig4").unwrap();
    let prefix = format!("steadyhand-test-host-{}", std::process::id());
    let world = VirtualEnvironment::<1>::new(&s.environment, s.dt).unwrap();
    let node =
        EnvironmentNode::new(world, EnvironmentNodeConfig::from_scenario(&s).unwrap()).unwrap();
    let mut ve = Host::new(node, LinkSpec::shm(Side::Environment, &prefix)).unwrap();
    let device = SimulatedDevice::<1>::new(&s, DeviceSpec::new(20.0)).unwrap();
    let node = DeviceNode::new(device, DeviceNodeConfig::from_scenario(&s)).unwrap();
    let mut dev = LocalHost::new_local(node, LinkSpec::shm(Side::Device, &prefix)).unwrap();
    assert_eq!((ve.transport(), dev.transport()), ("shm", "shm"));
    let ve_loop = std::thread::spawn(move || {
        // 60 s: a hang bound; the VE ends on the device's Bye.
        let summary = ve.run_clocked(ms(1), Some(Duration::from_secs(60)), None, |h, _| {
            if h.node().peers_left() { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
        });
        (summary.unwrap(), ve.node().stats(0).unwrap().peer_byes)
    });
    dev.wait_for_peer(Duration::from_secs(60), None).unwrap();
    tick_and_wait_for_each_answer(&mut dev, 300);
    let end = dev.elapsed();
    dev.finish(end).unwrap();
    let (summary, byes) = ve_loop.join().unwrap();
    assert_eq!(byes, 1, "the VE saw the device leave");
    assert!(summary.ticks >= 300, "{summary:?}");
}

#[test]
fn keys_with_iceoryx2_are_refused_by_either_host() {
    let keys = StaticKeys::generate().unwrap();
    let security = || SecureConfig::initiator(keys.clone(), keys.public);
    let spec = || LinkSpec::shm(Side::Device, "steadyhand-test-keys").with_security(security());
    let s = Scenario::preset("fig4").unwrap();
    let node = || {
        let device = SimulatedDevice::<1>::new(&s, DeviceSpec::new(20.0)).unwrap();
        DeviceNode::new(device, DeviceNodeConfig::from_scenario(&s)).unwrap()
    };
    let errors = [Host::new(node(), spec()).err(), LocalHost::new_local(node(), spec()).err()];
    for error in errors {
        let message = error.expect("refused").to_string();
        assert!(message.contains("not authenticated"), "{message}");
    }
}

#[test]
fn a_lock_step_wait_for_an_answer_that_never_comes_ends_at_its_deadline() {
    // Two ticks at the same instant: the VE's answer echoes a timestamp that does not say
    // which state it answers, so no force counts as the answer, as for a state lost on the
    // way. The VE's own clock (5 ms period) keeps sending forces meanwhile; each ends one
    // wait for a datagram, and only the whole wait's deadline ends `wait_answer`.
    let (mut dev, mut ve) = pair(0.0);
    let stop = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|scope| {
        let ve_loop = scope.spawn(|| {
            // 60 s: a hang bound; the VE ends when told.
            ve.run_clocked(ms(5), Some(Duration::from_secs(60)), Some(&stop), |_, _| {
                ControlFlow::Continue(())
            })
            .unwrap()
        });
        dev.wait_for_peer(Duration::from_secs(60), None).unwrap();
        tick_and_wait_for_each_answer(&mut dev, 5);
        let now = dev.elapsed();
        dev.step(now).unwrap();
        dev.step(now).unwrap();
        let (before, start) = (dev.node().stats().forces_received, std::time::Instant::now());
        assert!(!dev.wait_answer(Duration::from_millis(200)).unwrap(), "no answer to count");
        // (A hang bound: the VE's loop would keep a wait per datagram going for 60 s.)
        let waited = start.elapsed();
        assert!(waited < Duration::from_secs(10), "a 200 ms wait took {waited:?}");
        let during = dev.node().stats().forces_received - before;
        assert!(during >= 2, "the VE's forces kept coming ({during}) and did not end the wait");
        // The next tick has a stamp of its own, and its answer counts again.
        tick_and_wait_for_each_answer(&mut dev, 1);
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        ve_loop.join().unwrap();
    });
}

#[test]
fn garbage_to_a_shared_ve_costs_a_tick_a_bounded_number_of_frames_too() {
    use steadyhand::ProbeWorld;
    use steadyhand::runtime::{MAX_UNDECODABLE_PER_TICK, Transport};
    // A VE of two users on one clear-text UDP socket: 200 undecodable datagrams from one
    // address (spoofed clear text looks so) are taken 64 a tick, as by one user's VE.
    let s = Scenario::preset("fig4").unwrap();
    let world = ProbeWorld::<1>::new(&s.environment, s.dt, 2).unwrap();
    let node =
        EnvironmentNode::new(world, EnvironmentNodeConfig::from_scenario(&s).unwrap()).unwrap();
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = socket.local_addr().unwrap();
    let spec = LinkSpec::new(Transport::UdpServerSocket { socket });
    let mut ve = Host::new(node, spec).unwrap();
    let attacker = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    for i in 0..200u8 {
        attacker.send_to(&[i; 40], addr).unwrap();
    }
    // (The kernel hands them over as they come: wait, bounded, until all 200 are there; the
    // bound is a count of ticks each a 1 ms sleep apart, so at least 10 s.)
    let (mut tick, mut seen) = (0, 0);
    while seen < 200 {
        assert!(tick < 10_000, "{seen} of 200 arrived in {tick} ticks");
        tick += 1;
        ve.step(ms(tick)).unwrap();
        let now = ve.node().undecodable();
        assert!(now - seen <= MAX_UNDECODABLE_PER_TICK, "tick {tick} took {}", now - seen);
        seen = now;
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(tick >= 4, "200 frames take at least four ticks ({tick})");
    assert_eq!(ve.node().unseated_dropped(), 200, "nobody was seated");
}
