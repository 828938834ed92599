//! The runtime's host: what it does at the edges of a session, over real links (in-process
//! pairs, UDP on 127.0.0.1 and iceoryx2), with the emulator in between.

use std::ops::ControlFlow;
use std::time::Duration;

use steadyhand::runtime::{
    DeviceNode, DeviceNodeConfig, DeviceSpec, EnvironmentNode, EnvironmentNodeConfig, Host,
    HostError, LOCK_STEP_WINDOW, LinkSpec, LocalHost, LoopSummary, SimulatedDevice,
};
use steadyhand::transport::{
    EmulatorConfig, InProcessLink, Link, SecureConfig, ShmRole, StaticKeys,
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
    let node = EnvironmentNode::new(world, EnvironmentNodeConfig::from_scenario(&s)).unwrap();
    let ve = Host::new(node, LinkSpec::custom(Box::new(b)));
    (dev.unwrap(), ve.unwrap())
}

/// `ticks` device ticks, each followed by the wait for the force that answers it (lock
/// step: `DeviceNode::answered`).
fn tick_and_wait_for_each_answer<L: Link>(
    dev: &mut Host<DeviceNode<1, SimulatedDevice<1>>, L>,
    ticks: u64,
) {
    for tick in 0..ticks {
        dev.step(dev.elapsed()).unwrap();
        wait_for_the_answer(dev, tick);
    }
}

/// Waits until the device took the answer to its newest state (`Host::wait_answer`; 2 s: a
/// hang bound, not a timing check).
fn wait_for_the_answer<L: Link>(dev: &mut Host<DeviceNode<1, SimulatedDevice<1>>, L>, tick: u64) {
    assert!(dev.wait_answer(Duration::from_secs(2)).unwrap(), "tick {tick}");
}

/// Hello and answer on one thread until each host knows the other.
fn handshake(dev: &mut DeviceHost, ve: &mut VeHost) {
    for _ in 0..1000 {
        let known = dev.handshake(dev.elapsed()).unwrap() & ve.handshake(ve.elapsed()).unwrap();
        if known {
            return;
        }
        std::thread::sleep(Duration::from_micros(100));
    }
    panic!("no handshake in 1000 rounds");
}

/// The VE clocked by the device's states (`run_clocked` at `period`) until the device's
/// Bye: its loop summary and its active steps. (60 s: a hang bound, not a timing check.)
fn clocked_until_bye(ve: &mut VeHost, period: Duration) -> (LoopSummary, u64) {
    let mut active = 0u64;
    let summary = ve.run_clocked(period, Some(Duration::from_secs(60)), None, |h, tick| {
        active += u64::from(tick.active);
        if h.node().peer_left() { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    });
    (summary.unwrap(), active)
}

fn ms(k: u64) -> Duration {
    Duration::from_millis(k)
}

#[test]
fn finish_delivers_the_byes_the_emulator_still_holds() {
    // Everything the device sends is held 150 ms; nobody steps the device after finish().
    let (mut dev, mut ve) = pair(0.15);
    for k in 0..400 {
        dev.step(ms(k)).unwrap();
        ve.step(ms(k)).unwrap();
        std::thread::sleep(Duration::from_micros(500));
    }
    assert!(dev.emulator_stats().held > 0, "frames in flight before the end");
    let report = dev.finish(ms(400)).unwrap();
    assert_eq!(report.emulator.held, 0, "finish() waited for the held frames");
    assert_eq!(report.emulator.delivered, report.emulator.sent, "{:?}", report.emulator);
    // The device end is gone now; its Byes are in the VE's queue.
    let tick = ve.step(ms(401)).expect("a peer that left is silence, not an error");
    assert!(!tick.active);
    assert!(ve.node().peer_left(), "the VE saw the Bye");
    assert_eq!(ve.node().stats().peer_byes, 1);
    // And the VE goes on ticking (its Hellos are lost, as datagrams to a host that left).
    for k in 402..600 {
        ve.step(ms(k)).unwrap();
    }
    let end = ve.elapsed();
    let report = ve.finish(end).unwrap();
    assert!(report.sends_dropped > 0, "what went to the vanished peer is counted");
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
    let node = EnvironmentNode::new(world, EnvironmentNodeConfig::from_scenario(&s)).unwrap();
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
    let node = EnvironmentNode::new(world, EnvironmentNodeConfig::from_scenario(&s)).unwrap();
    let mut ve: VeHost = Host::new(node, LinkSpec::custom(Box::new(b))).unwrap();
    for i in 0..200u8 {
        attacker.send(&[i; 40]).unwrap();
    }
    let undecodable = |ve: &VeHost| ve.node().endpoint_stats().decode_errors.total();
    for tick in 1..=3 {
        ve.step(ms(tick)).unwrap();
        assert_eq!(undecodable(&ve), tick * MAX_UNDECODABLE_PER_TICK, "tick {tick}");
    }
    ve.step(ms(4)).unwrap();
    assert_eq!(undecodable(&ve), 200, "the rest, and nothing left behind");
    assert_eq!(ve.node().endpoint_stats().frames_received, 200);
}

#[test]
fn a_device_clocked_ve_steps_once_per_device_tick_when_the_device_stalls_and_catches_up() {
    // The device runs 300 ticks at 1 kHz, stalls 40 ms, makes up the 40 ticks in a burst (as
    // its pacer does), and runs 300 more. The VE, clocked by its states, ticks on its own
    // clock through the stall; the burst's states, which those ticks stood in for, are taken
    // in without ticks of their own, so the world is stepped once per device tick in all
    // rather than 40 ticks ahead of the device for the rest of the session.
    let (mut dev, mut ve) = pair(0.0);
    let (summary, active) = std::thread::scope(|scope| {
        let ve_loop = scope.spawn(|| clocked_until_bye(&mut ve, ms(1)));
        dev.wait_for_peer(Duration::from_secs(60), None).unwrap();
        let mut k = 0;
        let mut run = |ticks: u64, sleep: bool| {
            for _ in 0..ticks {
                dev.step(ms(k)).unwrap();
                k += 1;
                if sleep {
                    std::thread::sleep(ms(1));
                }
            }
        };
        run(300, true);
        std::thread::sleep(ms(40));
        run(40, false);
        run(300, true);
        assert_eq!(dev.node().stats().steps, 640);
        let end = dev.elapsed();
        dev.finish(end).unwrap();
        ve_loop.join().unwrap()
    });
    // (How many own ticks the 40 ms make depends on how often the OS lets the VE's thread
    // run: 10–16 on two loaded cores, 38 on idle ones.)
    assert!(summary.skipped_ticks >= 5, "own ticks stood in for the stall's states: {summary:?}");
    assert!(summary.skipped_ticks <= summary.missed_deadlines, "{summary:?}");
    let clocked = summary.ticks - summary.missed_deadlines;
    let states = ve.node().endpoint_stats().state;
    assert_eq!(states.skipped, 0, "nothing is lost in process");
    assert_eq!(clocked + summary.skipped_ticks, states.accepted, "{summary:?}");
    // The own-clock ticks after the last state (before the Bye came) are not made up.
    assert!(active.abs_diff(640) <= 2, "{active} VE steps for 640 device ticks: {summary:?}");
}

#[test]
fn a_device_clocked_ve_answers_a_lock_step_device_after_a_pause() {
    // The VE's period is 50 ms. The device waits for each answer before its next tick; it
    // runs 10 ticks so, pauses 200 ms (the VE ticks on its own clock at 75, 125 and 175 ms),
    // and runs 30 more. The states after the pause, which those own ticks stood in for, are
    // taken in without a tick but answered with the last force again; without that answer
    // the device would wait for an own tick (75 ms) at each of its 30 states.
    let (mut dev, mut ve) = pair(0.0);
    let (summary, active) = std::thread::scope(|scope| {
        let ve_loop = scope.spawn(|| clocked_until_bye(&mut ve, ms(50)));
        dev.wait_for_peer(Duration::from_secs(60), None).unwrap();
        tick_and_wait_for_each_answer(&mut dev, 10);
        std::thread::sleep(ms(200));
        tick_and_wait_for_each_answer(&mut dev, 30);
        let end = dev.elapsed();
        dev.finish(end).unwrap();
        ve_loop.join().unwrap()
    });
    let stats = ve.node().stats();
    assert!(summary.skipped_ticks >= 1, "own ticks stood in for states: {summary:?}");
    assert_eq!(stats.replies_repeated, summary.skipped_ticks, "each answered: {summary:?}");
    // 3 or 4 in the pause, a few more where the OS held a thread for 75 ms; 30 without the
    // repeated answers (and, before the device's first state, none that count).
    assert!(summary.missed_deadlines <= 10, "own ticks: {summary:?}");
    // The world stepped once per device tick (its own ticks standing in for some).
    assert!(active.abs_diff(40) <= 2, "{active} VE steps for 40 device ticks: {summary:?}");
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
                    states.push(h.node().endpoint_stats().state.accepted);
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
    let last = ve.node().endpoint_stats().state.accepted;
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
    let node = EnvironmentNode::new(world, EnvironmentNodeConfig::from_scenario(&s)).unwrap();
    let mut ve = Host::new(node, LinkSpec::shm(ShmRole::Environment, &prefix)).unwrap();
    let device = SimulatedDevice::<1>::new(&s, DeviceSpec::new(20.0)).unwrap();
    let node = DeviceNode::new(device, DeviceNodeConfig::from_scenario(&s)).unwrap();
    let mut dev = LocalHost::new_local(node, LinkSpec::shm(ShmRole::Device, &prefix)).unwrap();
    assert_eq!((ve.transport(), dev.transport()), ("shm", "shm"));
    let ve_loop = std::thread::spawn(move || {
        // 60 s: a hang bound; the VE ends on the device's Bye.
        let summary = ve.run_clocked(ms(1), Some(Duration::from_secs(60)), None, |h, _| {
            if h.node().peer_left() { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
        });
        (summary.unwrap(), ve.node().stats().peer_byes)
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
    let spec = || LinkSpec::shm(ShmRole::Device, "steadyhand-test-keys").with_security(security());
    for error in [spec().open().err(), spec().open_local().err()] {
        let message = error.expect("refused").to_string();
        assert!(message.contains("not authenticated"), "{message}");
    }
}

#[test]
fn in_lock_step_the_tick_right_after_the_answer_leaves_the_link_to_the_next_wait() {
    // A lock-step device ticks right after the wait that handed it the answer to its newest
    // state, so its host does not read the link first (over UDP a read that finds nothing is
    // a system call, ~1 µs of a round trip of a few): a frame that came in between (here a
    // second force of the VE's) is the next wait's. After a pause longer than
    // LOCK_STEP_WINDOW, or after a wait that handed over something else, the step reads.
    let (mut dev, mut ve) = pair(0.0);
    handshake(&mut dev, &mut ve);
    let received = |d: &DeviceHost| d.node().endpoint_stats().frames_received;
    let (mut left_unread, rounds) = (0u64, 20);
    for round in 0..rounds {
        dev.step(dev.elapsed()).unwrap();
        ve.step(ve.elapsed()).unwrap(); // takes the state and answers it
        ve.step(ve.elapsed()).unwrap(); // one more force, behind the answer on the link
        wait_for_the_answer(&mut dev, round);
        let before = received(&dev);
        dev.step(dev.elapsed()).unwrap();
        left_unread += u64::from(received(&dev) == before);
        ve.step(ve.elapsed()).unwrap();
        // The force left on the link comes first and is not the answer: the wait goes on.
        wait_for_the_answer(&mut dev, round);
    }
    // (A thread the OS holds for more than the window between the wait and the step reads;
    // on loaded cores that happens now and then.)
    assert!(left_unread >= rounds * 3 / 4, "{left_unread} of {rounds} lock-step ticks");

    for round in 0..5 {
        ve.step(ve.elapsed()).unwrap(); // a force after the answer
        std::thread::sleep(LOCK_STEP_WINDOW * 20);
        let before = received(&dev);
        dev.step(dev.elapsed()).unwrap();
        assert_eq!(received(&dev), before + 1, "round {round}: a paused driver's tick reads");
        ve.step(ve.elapsed()).unwrap();
        wait_for_the_answer(&mut dev, round);
    }

    // With 20 ms on the way to the VE, the force a wait hands over answers the state before
    // the device's newest: not the answer, and the step after it reads.
    let (mut dev, mut ve) = pair(0.020);
    handshake(&mut dev, &mut ve);
    dev.step(dev.elapsed()).unwrap();
    std::thread::sleep(Duration::from_millis(25));
    // (The emulator lets the first state go at this step's read; the second is held.)
    dev.step(dev.elapsed()).unwrap();
    ve.step(ve.elapsed()).unwrap();
    // (2 s: a hang bound.)
    let now = dev.elapsed();
    assert!(dev.wait_datagram(now, Duration::from_secs(2)).unwrap(), "the VE's force came");
    assert!(!dev.node().answered(), "the state is still on its way");
    ve.step(ve.elapsed()).unwrap();
    let before = received(&dev);
    dev.step(dev.elapsed()).unwrap();
    assert_eq!(received(&dev), before + 1, "a tick after a force that is not the answer reads");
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
