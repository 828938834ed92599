//! The host's own rules on a manual clock (`Host::with_clock`): the drain at the end, lock
//! step, the device-clocked loop through a device's stall and through a lock-step device's
//! pause, and a shared VE's waits between ticks — each run in virtual time, so the counts are
//! exact whatever else the machine is doing. The same rules over real links and real time
//! are `tests/host.rs`'s smoke tests.

use std::collections::VecDeque;
use std::ops::ControlFlow;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use steadyhand::runtime::{
    DeviceNode, DeviceNodeConfig, DeviceSpec, EnvironmentNode, EnvironmentNodeConfig, Host,
    LOCK_STEP_WINDOW, LinkSpec, LoopSummary, Overrun, Pacer, SimulatedDevice, Transport,
};
use steadyhand::transport::{
    Clock, EmulatorConfig, InProcessLink, Link, LinkError, LinkSet, LinkStats, ManualClock,
    PeerServer, Wait, encode_to_vec,
};
use steadyhand::{DelayProfile, ProbeWorld, Scenario, VirtualEnvironment};

type Device = DeviceNode<1, SimulatedDevice<1>>;
type ManualHost<Nd> = Host<Nd, dyn PeerServer + Send, ManualClock>;

fn ms(k: u64) -> Duration {
    Duration::from_millis(k)
}

fn us(k: u64) -> Duration {
    Duration::from_micros(k)
}

fn fig4() -> Scenario {
    Scenario::preset("fig4").unwrap()
}

fn device(session_id: u64) -> Device {
    let s = fig4();
    let device = SimulatedDevice::<1>::new(&s, DeviceSpec::new(20.0)).unwrap();
    DeviceNode::new(device, DeviceNodeConfig { session_id, ..DeviceNodeConfig::from_scenario(&s) })
        .unwrap()
}

fn ve() -> EnvironmentNode<1> {
    let s = fig4();
    let world = VirtualEnvironment::new(&s.environment, s.dt).unwrap();
    EnvironmentNode::new(world, EnvironmentNodeConfig::from_scenario(&s).unwrap()).unwrap()
}

fn delayed(seconds: f64) -> EmulatorConfig {
    EmulatorConfig { delay: DelayProfile::constant(seconds).unwrap(), ..EmulatorConfig::default() }
}

/// A device host and a VE host on `clock`, over an in-process pair; what the device sends is
/// delayed `device_delay` seconds.
fn pair(
    clock: &ManualClock,
    device_delay: f64,
) -> (ManualHost<Device>, ManualHost<EnvironmentNode<1>>) {
    let (a, b) = InProcessLink::pair();
    let spec = LinkSpec::custom(Box::new(a)).with_emulator(delayed(device_delay));
    let dev = Host::with_clock(device(1), spec, clock.clone()).unwrap();
    let ve = Host::with_clock(ve(), LinkSpec::custom(Box::new(b)), clock.clone()).unwrap();
    (dev, ve)
}

/// The frames a device node sends when ticked at `times` (node time), each with its time:
/// a scripted device, its Bye at `bye`.
fn device_script(times: &[Duration], bye: Duration) -> VecDeque<(Duration, Vec<u8>)> {
    let mut dev = device(7);
    let mut out = VecDeque::new();
    for &t in times {
        dev.tick(t).unwrap();
        while let Some(p) = dev.poll_transmit() {
            out.push_back((t, encode_to_vec(&p).unwrap()));
        }
    }
    dev.close(bye).unwrap();
    while let Some(p) = dev.poll_transmit() {
        out.push_back((bye, encode_to_vec(&p).unwrap()));
    }
    out
}

/// A link whose frames arrive when a manual clock says so (each at its node time); what is
/// sent over it is kept.
struct Scheduled {
    clock: ManualClock,
    arrivals: VecDeque<(Duration, Vec<u8>)>,
    sent: Arc<Mutex<Vec<Vec<u8>>>>,
}

impl Link for Scheduled {
    fn send(&mut self, frame: &[u8]) -> Result<(), LinkError> {
        self.sent.lock().unwrap().push(frame.to_vec());
        Ok(())
    }

    fn try_recv(&mut self, buf: &mut [u8]) -> Result<Option<usize>, LinkError> {
        match self.arrivals.front() {
            Some((at, _)) if *at <= self.clock.now() => {
                let (_, frame) = self.arrivals.pop_front().unwrap();
                buf[..frame.len()].copy_from_slice(&frame);
                Ok(Some(frame.len()))
            }
            _ => Ok(None),
        }
    }

    fn recv_timeout(&mut self, buf: &mut [u8], _: Duration) -> Result<Option<usize>, LinkError> {
        self.try_recv(buf)
    }

    fn stats(&self) -> LinkStats {
        LinkStats::default()
    }
}

/// A device that waits for each answer before its next tick (a lock-step driver), inside a
/// link on a manual clock: it ticks when the answer to its last state came (1 µs after it, so
/// that each state has a stamp of its own), `pause` after the answer to tick `pause_after`,
/// and says Bye once `ticks` ticks were answered.
struct LockStepDevice {
    clock: ManualClock,
    node: Device,
    /// When the next tick may run (None: waiting for the answer).
    next: Option<Duration>,
    ticks: u64,
    total: u64,
    pause_after: u64,
    pause: Duration,
    outbox: VecDeque<Vec<u8>>,
}

impl LockStepDevice {
    fn new(clock: &ManualClock, total: u64, pause_after: u64, pause: Duration) -> Self {
        Self {
            clock: clock.clone(),
            node: device(3),
            next: Some(Duration::ZERO),
            ticks: 0,
            total,
            pause_after,
            pause,
            outbox: VecDeque::new(),
        }
    }

    fn take_transmits(&mut self) {
        while let Some(p) = self.node.poll_transmit() {
            self.outbox.push_back(encode_to_vec(&p).unwrap());
        }
    }
}

impl Link for LockStepDevice {
    fn send(&mut self, frame: &[u8]) -> Result<(), LinkError> {
        let now = self.clock.now();
        // A closed device's link is gone.
        if self.ticks == self.total && self.next.is_none() && self.node.peer_left() {
            return Ok(());
        }
        let _ = self.node.handle_datagram(now, frame);
        if self.node.answered() && self.next.is_none() {
            if self.ticks == self.total {
                self.node.close(now).unwrap();
                self.take_transmits();
            } else {
                let pause = if self.ticks == self.pause_after { self.pause } else { us(1) };
                self.next = Some(now + pause);
            }
        }
        Ok(())
    }

    fn try_recv(&mut self, buf: &mut [u8]) -> Result<Option<usize>, LinkError> {
        if self.outbox.is_empty() && self.next.is_some_and(|t| t <= self.clock.now()) {
            self.node.tick(self.clock.now()).unwrap();
            self.ticks += 1;
            self.next = None;
            self.take_transmits();
        }
        Ok(self.outbox.pop_front().map(|frame| {
            buf[..frame.len()].copy_from_slice(&frame);
            frame.len()
        }))
    }

    fn recv_timeout(&mut self, buf: &mut [u8], _: Duration) -> Result<Option<usize>, LinkError> {
        self.try_recv(buf)
    }

    fn stats(&self) -> LinkStats {
        LinkStats::default()
    }
}

/// The VE clocked by its device's states at `period` until the device's Bye: its loop
/// summary and its active steps. (A minute of virtual time: a hang bound.)
fn clocked_until_bye(
    ve: &mut ManualHost<EnvironmentNode<1>>,
    period: Duration,
) -> (LoopSummary, u64) {
    let mut active = 0u64;
    let summary = ve.run_clocked(period, Some(Duration::from_secs(60)), None, |h, ticks| {
        active += u64::from(ticks[0].active);
        if h.node().peers_left() { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    });
    (summary.unwrap(), active)
}

#[test]
fn finish_delivers_the_byes_the_emulation_still_holds() {
    // Everything the device sends is held 150 ms; nobody steps the device after finish(),
    // whose drain lets virtual time pass until the held frames are out.
    let clock = ManualClock::new();
    let (mut dev, mut ve) = pair(&clock, 0.15);
    for k in 0..400 {
        clock.set(ms(k));
        dev.step(ms(k)).unwrap();
        ve.step(ms(k)).unwrap();
    }
    let held = dev.emulator_stats(0).held;
    assert!(held >= 150, "150 ms of states in flight before the end: {held}");
    let report = dev.finish(ms(400)).unwrap();
    assert_eq!(report.emulator[0].held, 0, "finish() waited for the held frames");
    assert_eq!(report.emulator[0].delivered, report.emulator[0].sent, "{:?}", report.emulator);
    assert!(clock.now() >= ms(550), "the Byes left 150 ms after they were sent: {:?}", clock.now());
    // The device end is gone now; its Byes are in the VE's queue.
    let tick = ve.step(clock.now()).expect("a peer that left is silence, not an error")[0];
    assert!(!tick.active);
    assert!(ve.node().peers_left(), "the VE saw the Bye");
    assert_eq!(ve.node().stats(0).unwrap().peer_byes, 1);
}

#[test]
fn a_device_clocked_ve_steps_once_per_device_tick_when_the_device_stalls_and_catches_up() {
    // The device runs 300 ticks at 1 kHz, stalls, makes up the 40 ticks of its stall in a
    // burst at 339.2 ms (as its pacer does), runs 300 more, and says Bye. The VE, clocked by
    // its states, ticks on its own clock 1.5 periods after the last state and every period
    // after that: 39 times in the stall. The burst's first 39 states, which those ticks stood
    // in for, are answered without ticks of their own, so the world steps once per device
    // tick in all rather than 39 ticks ahead of the device for the rest of the session.
    let mut times: Vec<Duration> = (0..300).map(ms).collect();
    times.extend(std::iter::repeat_n(us(339_200), 40));
    times.extend((340..640).map(ms));
    let clock = ManualClock::new();
    let sent = Arc::new(Mutex::new(Vec::new()));
    let link = Scheduled {
        clock: clock.clone(),
        arrivals: device_script(&times, ms(640)),
        sent: Arc::clone(&sent),
    };
    let mut ve = Host::with_clock(ve(), LinkSpec::custom(Box::new(link)), clock.clone()).unwrap();
    let (summary, active) = clocked_until_bye(&mut ve, ms(1));
    assert_eq!(summary.skipped_ticks, 39, "own ticks stood in for the burst's states: {summary:?}");
    // The 39 of the stall, and one after the last state, which the Bye ended.
    assert_eq!(summary.missed_deadlines, 40, "{summary:?}");
    assert_eq!(active, 640, "one active step per device tick: {summary:?}");
    let stats = ve.node().stats(0).unwrap();
    assert_eq!(stats.replies_repeated, 39, "each state an own tick stood in for is answered");
    let states = ve.node().endpoint_stats(0).unwrap().state;
    assert_eq!((states.accepted, states.skipped), (640, 0));
    let forces = sent.lock().unwrap().len();
    assert!(forces >= 640, "every state got its answer ({forces} frames back)");
}

#[test]
fn a_device_clocked_ve_answers_a_lock_step_device_after_a_pause() {
    // The VE's period is 50 ms. The device waits for each answer before its next tick; it
    // runs 10 ticks so, pauses 200 ms (the VE ticks on its own clock 75, 125 and 175 ms after
    // the last state), and runs 30 more. The first three states after the pause, which those
    // own ticks stood in for, are taken in without a tick but answered with the last force
    // again: without that the device would wait for an own tick (50 ms) at each of them.
    let clock = ManualClock::new();
    let link = LockStepDevice::new(&clock, 40, 10, ms(200));
    let mut ve = Host::with_clock(ve(), LinkSpec::custom(Box::new(link)), clock.clone()).unwrap();
    let (summary, active) = clocked_until_bye(&mut ve, ms(50));
    let stats = ve.node().stats(0).unwrap();
    assert_eq!(summary.skipped_ticks, 3, "{summary:?}");
    assert_eq!(stats.replies_repeated, 3, "each answered: {summary:?}");
    // The three of the pause and one after the last state, which the Bye ended.
    assert_eq!(summary.missed_deadlines, 4, "{summary:?}");
    assert_eq!(active, 40, "the world stepped once per device tick: {summary:?}");
    // 30 ticks after the pause in microseconds, not in own ticks of 50 ms each; the Bye's
    // own tick 75 ms after the last state ends the loop.
    let end = clock.now();
    assert!(end < ms(290), "the session ended at {end:?}");
}

#[test]
fn in_lock_step_the_tick_right_after_the_answer_leaves_the_link_to_the_next_wait() {
    // A lock-step device ticks right after the wait that handed it the answer to its newest
    // state, so its host does not read the link first: a frame that came in between (here a
    // second force of the VE's) is the next wait's. A step more than LOCK_STEP_WINDOW of node
    // time after that wait, or after a wait that handed over something else, reads.
    let clock = ManualClock::new();
    clock.set(ms(1));
    let (mut dev, mut ve) = pair(&clock, 0.0);
    let received = |d: &ManualHost<Device>| d.node().endpoint_stats().frames_received;
    let wait = |d: &mut ManualHost<Device>| assert!(d.wait_answer(ms(100)).unwrap(), "answered");
    // The handshake, in lock step from the first state.
    dev.step(clock.now()).unwrap();
    ve.step(clock.now()).unwrap();
    wait(&mut dev);
    for round in 0..20 {
        clock.advance(ms(1));
        dev.step(clock.now()).unwrap();
        ve.step(clock.now()).unwrap(); // takes the state and answers it
        ve.step(clock.now()).unwrap(); // one more force, behind the answer on the link
        wait(&mut dev);
        clock.advance(us(10));
        let before = received(&dev);
        dev.step(clock.now()).unwrap();
        assert_eq!(received(&dev), before, "round {round}: the lock-step tick read nothing");
        ve.step(clock.now()).unwrap();
        // The force left on the link comes first and is not the answer: the wait goes on.
        wait(&mut dev);
        assert_eq!(received(&dev), before + 2, "round {round}");
    }
    // A paused driver's tick reads.
    clock.advance(ms(1));
    ve.step(clock.now()).unwrap();
    clock.advance(LOCK_STEP_WINDOW * 2);
    let before = received(&dev);
    dev.step(clock.now()).unwrap();
    assert_eq!(received(&dev), before + 1, "a tick after the window reads");

    // With 20 ms on the way to the VE, the force a wait hands over answers the state before
    // the device's newest: not the answer, and the step after it reads.
    let clock = ManualClock::new();
    let (mut dev, mut ve) = pair(&clock, 0.020);
    dev.step(clock.now()).unwrap();
    clock.advance(ms(25));
    // (The emulation lets the first state go at this step; the second is held.)
    dev.step(clock.now()).unwrap();
    ve.step(clock.now()).unwrap();
    assert!(dev.wait_datagram(ms(100)).unwrap(), "the VE's force came");
    assert!(!dev.node().answered(), "the state is still on its way");
    ve.step(clock.now()).unwrap();
    let before = received(&dev);
    dev.step(clock.now()).unwrap();
    assert!(received(&dev) > before, "a tick after a force that is not the answer reads");
}

#[test]
fn a_shared_ve_hands_over_what_comes_between_ticks_as_it_arrives() {
    // A VE of two users, over one link each, paced at 1 kHz with `Wait::Block`: between two
    // ticks it waits on its endpoint, and a state that arrives 0.3 ms after a tick is taken
    // in then, stamped with its arrival, not at the next tick.
    let s = fig4();
    let clock = ManualClock::new();
    let link = |times: &[Duration]| Scheduled {
        clock: clock.clone(),
        arrivals: device_script(times, Duration::from_secs(3600)),
        sent: Arc::new(Mutex::new(Vec::new())),
    };
    let links: Vec<Box<dyn Link + Send>> = vec![
        Box::new(link(&[Duration::ZERO, ms(1), ms(2), ms(3)])),
        Box::new(link(&[us(300), us(1_300), us(2_300), us(3_300)])),
    ];
    let network = Transport::CustomServer(Box::new(LinkSet::new(links, "custom")));
    let world = ProbeWorld::<1>::new(&s.environment, s.dt, 2).unwrap();
    let config = EnvironmentNodeConfig {
        park_silent: true,
        ..EnvironmentNodeConfig::from_scenario(&s).unwrap()
    };
    let node = EnvironmentNode::new(world, config).unwrap();
    let mut ve = Host::with_clock(node, LinkSpec::new(network), clock.clone()).unwrap();
    ve.set_wait(Wait::Block);
    let pacer = Pacer::with_clock(1000.0, Overrun::default(), clock.clone()).unwrap();
    let mut silences = Vec::new();
    ve.run(pacer, Some(ms(4)), None, |h, ticks| {
        let now = ticks[0].now;
        silences.push((h.node().silence(now, 0), h.node().silence(now, 1)));
        ControlFlow::Continue(())
    })
    .unwrap();
    // User 0's states come at the ticks; user 1's 0.3 ms after them, and were 0.7 ms old at
    // the next (to within the manual clock's 10 µs look).
    for (k, (user0, user1)) in silences.iter().enumerate().skip(2) {
        assert_eq!(*user0, Some(Duration::ZERO), "tick {k}: user 0 came with the tick");
        let age = user1.expect("user 1 came");
        assert!(age > us(690) && age <= us(700), "tick {k}: user 1's state was {age:?} old");
    }
}
