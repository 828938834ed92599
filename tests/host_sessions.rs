//! Whole keyed sessions of hosts on manual clocks: device hosts and a VE host, every frame
//! sealed (Noise) and carried by in-process links, every delay emulated by the hosts, all
//! stepped tick by tick in one thread, each host's clock set to the same instant at every
//! tick. The rules that the process tests
//! (`tests/live_session.rs`, `tests/live_shared.rs`) can only see through wall-clock sleeps
//! are exact here: a VE killed in contact and replaced (the device's watchdog, its
//! re-handshake with the new VE, the force coming back), and a shared VE's users coming, being
//! refused, leaving and rejoining while another user's force does not change by a bit.

mod common;

use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::{ms, three_users};

use steadyhand::runtime::{
    DeviceNode, DeviceNodeConfig, DeviceSpec, DeviceTick, EnvironmentNode, EnvironmentNodeConfig,
    Host, HostError, LinkSpec, LinkState, NodeError, SimulatedDevice, Transport,
};
use steadyhand::transport::{
    Clock, EmulatorConfig, InProcessLink, Link, LinkError, LinkSet, LinkStats, ManualClock,
    PeerServer, SecureConfig, StaticKeys,
};
use steadyhand::{DelayProfile, ProbeWorld, Scenario, VirtualEnvironment};

const MAX_FORCE: f64 = 20.0;

type Device = DeviceNode<1, SimulatedDevice<1>>;
type ManualHost<Nd> = Host<Nd, dyn PeerServer + Send, ManualClock>;

/// One end of an in-process pair standing for a UDP port: a VE binds it, and what arrives
/// while no VE holds it is lost, as datagrams to a closed port are.
#[derive(Clone)]
struct Port(Arc<Mutex<InProcessLink>>);

impl Port {
    /// Two ports that send to each other (a device's and a VE's).
    fn pair() -> (Self, Self) {
        let (a, b) = InProcessLink::pair_with_capacity(4096);
        (Self(Arc::new(Mutex::new(a))), Self(Arc::new(Mutex::new(b))))
    }

    /// The port bound anew (by a new process): what came while it was closed is gone.
    fn bind(&self) -> Box<dyn Link + Send> {
        let mut buf = [0u8; steadyhand::transport::MAX_FRAME_LEN];
        while let Ok(Some(_)) = self.0.lock().unwrap().try_recv(&mut buf) {}
        Box::new(self.clone())
    }
}

impl Link for Port {
    fn send(&mut self, frame: &[u8]) -> Result<(), LinkError> {
        self.0.lock().unwrap().send(frame)
    }

    fn try_recv(&mut self, buf: &mut [u8]) -> Result<Option<usize>, LinkError> {
        self.0.lock().unwrap().try_recv(buf)
    }

    fn recv_timeout(&mut self, buf: &mut [u8], _: Duration) -> Result<Option<usize>, LinkError> {
        // The manual clock's host never waits on a link; it polls.
        self.try_recv(buf)
    }

    fn stats(&self) -> LinkStats {
        self.0.lock().unwrap().stats()
    }
}

fn delayed(profile: &DelayProfile) -> EmulatorConfig {
    EmulatorConfig { delay: profile.clone(), ..EmulatorConfig::default() }
}

fn keys() -> StaticKeys {
    StaticKeys::generate().unwrap()
}

/// A device host of user `user` of `s` (a one-user scenario: the user's own), sending over
/// `link` through τ1 of `s`, sealed to the VE's key.
fn device_host(
    s: &Scenario,
    user: u16,
    session_id: u64,
    link: Box<dyn Link + Send>,
    (own, ve): (&StaticKeys, &StaticKeys),
    clock: &ManualClock,
) -> ManualHost<Device> {
    let device = SimulatedDevice::<1>::new(s, DeviceSpec::new(MAX_FORCE)).unwrap();
    let config = DeviceNodeConfig { session_id, user, ..DeviceNodeConfig::from_scenario(s) };
    let node = DeviceNode::new(device, config).unwrap();
    let spec = LinkSpec::custom(link)
        .with_emulator(delayed(&s.delays.tau1))
        .with_security(SecureConfig::initiator(own.clone(), ve.public));
    Host::with_clock(node, spec, clock.clone()).unwrap()
}

/// Steps a device host: its tick, and how many forces it had taken in by then.
fn step_device(host: &mut ManualHost<Device>, now: Duration) -> (DeviceTick<1>, u64) {
    let tick = *host.step(now).unwrap();
    (tick, host.node().stats().forces_received)
}

/// fig4 with 20 ms each way, keyed, run for 10 s on one manual clock; the VE is killed at
/// tick `kill` (no Bye: its emulated frames in flight die with it) and a new one with the
/// same keys (session id 8) binds the port at tick `restart`.
struct RestartRun {
    /// The device's ticks.
    ticks: Vec<DeviceTick<1>>,
    /// Forces the device had taken in by each tick.
    forces: Vec<u64>,
    /// Whichever VE ran: its F_e at each tick (0 while none ran).
    f_e: Vec<f64>,
    stats: steadyhand::runtime::DeviceNodeStats,
    report: steadyhand::runtime::HostReport,
}

fn restart_run(kill: usize, restart: usize) -> RestartRun {
    let mut s = Scenario::preset("fig4").unwrap();
    s.delays.tau1 = DelayProfile::constant(0.02).unwrap();
    s.delays.tau2 = DelayProfile::constant(0.02).unwrap();
    let clock = ManualClock::new();
    let (device_keys, ve_keys) = (keys(), keys());
    let (port, device_link) = Port::pair();
    let ve_host = |session_id: u64| {
        let world = VirtualEnvironment::<1>::new(&s.environment, s.dt).unwrap();
        let config = EnvironmentNodeConfig {
            session_id,
            ..EnvironmentNodeConfig::from_scenario(&s).unwrap()
        };
        let spec = LinkSpec::custom(port.bind())
            .with_emulator(delayed(&s.delays.tau2))
            .with_security(SecureConfig::responder(ve_keys.clone(), vec![device_keys.public]));
        let node = EnvironmentNode::new(world, config).unwrap();
        Host::with_clock(node, spec, clock.clone()).unwrap()
    };
    let mut device = device_host(&s, 0, 1, device_link.bind(), (&device_keys, &ve_keys), &clock);
    let mut ve = Some(ve_host(7));
    let (mut ticks, mut forces, mut f_e) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..10_000 {
        clock.set(ms(k as u64));
        if k == kill {
            ve = None; // SIGKILL
        }
        if k == restart {
            ve = Some(ve_host(8));
        }
        let (tick, received) = step_device(&mut device, clock.now());
        ticks.push(tick);
        forces.push(received);
        f_e.push(ve.as_mut().map_or(0.0, |ve| ve.step(clock.now()).unwrap()[0].f_e[0]));
    }
    let stats = device.node().stats();
    let report = device.finish(clock.now()).unwrap();
    RestartRun { ticks, forces, f_e, stats, report }
}

#[test]
fn a_keyed_ve_killed_in_contact_and_replaced_fades_the_force_and_brings_it_back_smoothly() {
    // The operator presses on the wall from about 2 s (F_h = 0.5 + sin(π t / 2) N); the VE
    // is killed at 5.5 s and a new one binds the port 0.6 s later.
    let (kill, restart) = (5_500, 6_100);
    let run = restart_run(kill, restart);
    let steady = restart_run(usize::MAX, usize::MAX);
    let RestartRun { ticks, forces, stats, report, .. } = &run;

    for (k, t) in ticks.iter().enumerate() {
        let f = t.force[0];
        assert!(f.is_finite() && f.abs() < MAX_FORCE, "tick {k}: force {f}, never at the clamp");
        if k > 0 {
            // A ramp, never a step: at most 1/200 of full gain per 1 ms tick.
            let step = (t.gain - ticks[k - 1].gain).abs();
            assert!(step <= 1.0 / 200.0 + 1e-12, "gain step {step} at tick {k}");
        }
    }
    let pos = |from: usize, state: LinkState| {
        from + ticks[from..].iter().position(|t| t.link == state).expect("the state comes")
    };
    let connected = pos(0, LinkState::Connected);
    let lost = pos(connected, LinkState::Lost);
    let back = pos(lost, LinkState::Connected);
    // The first VE was in contact for the 300 ms before it died, every tick of them.
    assert!(ticks[kill - 300..kill].iter().all(|t| t.f_e_recv[0] > 0.2), "contact before");
    // What was in its emulation died with it: its last force is the one it handed over at
    // its last step, kill − 1, which the device (stepped first in each tick) took in at the
    // next. Lost is the first tick more than the watchdog's 100 ms after it.
    let last_force = (1..lost).rev().find(|&k| forces[k] > forces[k - 1]).unwrap();
    assert_eq!(last_force, kill, "the last force of the first VE");
    assert_eq!(lost, last_force + 101, "Lost once the silence exceeds 100 ms");
    assert!(ticks[lost - 1].gain > 0.99, "full force until then");
    // The gain is zero 200 ms after Lost and stays zero, the force with it, until the new
    // VE's session is up.
    for t in &ticks[lost + 200..back] {
        assert_eq!((t.gain, t.force[0]), (0.0, 0.0), "tick {}: in the dark", t.tick);
    }
    // The new VE binds at 6.1 s: the device's re-handshake (it starts over after 0.5 s of
    // silence and repeats its first message every 0.1 s) reaches it within one retry, and
    // the session is up within the 20 ms + 20 ms of a round trip after that.
    assert!(back > restart && back <= restart + 100 + 2 * 20 + 2, "Connected again at {back}");
    assert_eq!(report.link.handshakes, 2, "one handshake with each VE: {:?}", report.link);
    assert_eq!(report.link.dropped_unauthenticated, 0);
    assert_eq!(stats.peer_joins, 2, "the device saw each VE join: {stats:?}");
    assert_eq!(stats.link_events, 3, "Waiting → Connected → Lost → Connected: {stats:?}");
    // The device pressed on in the dark; the new VE brings the force back: full gain again
    // within the ramp, no more than twice what the operator pushes with in its first second,
    // and from then on no more than the uninterrupted session's.
    assert!(ticks[back + 200].gain == 1.0, "full force 200 ms after the session is up");
    let peak = |f: &[f64]| f.iter().fold(0.0f64, |m, f| m.max(f.abs()));
    let peak_f_h = ticks.iter().map(|t| t.f_h.unwrap()[0].abs()).fold(0.0, f64::max);
    let resumed = peak(&run.f_e[restart..restart + 1000]);
    assert!(resumed <= 2.0 * peak_f_h, "the new VE's first second: {resumed} N");
    let (after, steady_after) =
        (peak(&run.f_e[restart + 1000..]), peak(&steady.f_e[restart + 1000..]));
    assert!(after > 0.5, "the wall is felt again: {after} N");
    assert!(after <= 1.05 * steady_after, "{after} N after the restart, {steady_after} N without");
}

/// A device of a shared session: which user it asks for, over which of the VE's links
/// (link i < 3 is user i's address), with which key, and when it runs (it says Bye at
/// `until`).
#[derive(Clone, Copy)]
struct Plan {
    user: u16,
    link: usize,
    key: usize,
    from: u64,
    until: u64,
}

struct SharedRun {
    /// Each plan's device ticks.
    ticks: Vec<Vec<DeviceTick<1>>>,
    /// Each plan's error, if its host failed.
    errors: Vec<Option<HostError>>,
    /// Each user's VE counters.
    ve: Vec<steadyhand::runtime::EnvironmentNodeStats>,
}

/// Runs `plans` against a keyed VE of [`three_users`] over five links until tick `end`, each
/// host on its own manual clock, all set to the same instant every tick.
fn run_shared(plans: &[Plan], end: u64) -> SharedRun {
    let s = three_users();
    let scenarios = s.user_scenarios().unwrap();
    let device_keys: Vec<StaticKeys> = (0..4).map(|_| keys()).collect();
    let ve_keys = keys();
    let (device_ports, ve_ports): (Vec<Port>, Vec<Port>) = (0..5).map(|_| Port::pair()).unzip();
    let links: Vec<Box<dyn Link + Send>> = ve_ports.iter().map(Port::bind).collect();
    let world = ProbeWorld::<1>::new(&s.environment, s.dt, 3).unwrap();
    let config = EnvironmentNodeConfig {
        session_id: 9,
        ..EnvironmentNodeConfig::from_scenario(&s).unwrap()
    };
    let spec = LinkSpec::new(Transport::CustomServer(Box::new(LinkSet::new(links, "custom"))))
        .with_emulators(scenarios.iter().map(|u| delayed(&u.delays.tau2)).collect())
        .with_security(SecureConfig::responder(
            ve_keys.clone(),
            device_keys.iter().map(|k| k.public).collect(),
        ));
    let ve_clock = ManualClock::new();
    let node = EnvironmentNode::new(world, config).unwrap();
    let mut ve = Host::with_clock(node, spec, ve_clock.clone()).unwrap();
    let mut devices: Vec<Option<(ManualClock, ManualHost<Device>)>> =
        plans.iter().map(|_| None).collect();
    let mut run = SharedRun {
        ticks: plans.iter().map(|_| Vec::new()).collect(),
        errors: plans.iter().map(|_| None).collect(),
        ve: Vec::new(),
    };
    for k in 0..end {
        for (i, plan) in plans.iter().enumerate() {
            if k == plan.from {
                let clock = ManualClock::new();
                clock.set(ms(k));
                let user = &scenarios[usize::from(plan.user)];
                let link = device_ports[plan.link].bind();
                let keys = (&device_keys[plan.key], &ve_keys);
                let host = device_host(user, plan.user, 100 + i as u64, link, keys, &clock);
                devices[i] = Some((clock, host));
            }
            if k == plan.until {
                // Bye, and what the emulation still held, on the device's own clock.
                if let Some((_, host)) = devices[i].take() {
                    host.finish(ms(k)).unwrap();
                }
            }
            let Some((clock, host)) = devices[i].as_mut() else { continue };
            clock.set(ms(k));
            match host.step(ms(k)) {
                Ok(tick) => run.ticks[i].push(*tick),
                Err(e) => {
                    run.errors[i] = Some(e);
                    devices[i] = None;
                }
            }
        }
        ve_clock.set(ms(k));
        ve.step(ms(k)).unwrap();
    }
    run.ve = (0..3).map(|user| ve.node().stats(user).unwrap()).collect();
    run
}

#[test]
fn a_shared_ves_users_come_are_refused_leave_and_rejoin_without_changing_another_users_force() {
    // Users 0 and 2 push for 8 s; user 1 leaves with Bye at 2.5 s and comes back as a new
    // session at 3.2 s for 3 s; at 1 s a fourth device (its key is let in) asks for user 0.
    let (u0, u2) = (
        Plan { user: 0, link: 0, key: 0, from: 0, until: 8_000 },
        Plan { user: 2, link: 2, key: 2, from: 0, until: 8_000 },
    );
    let plans = [
        u0,
        Plan { user: 1, link: 1, key: 1, from: 0, until: 2_500 },
        u2,
        Plan { user: 0, link: 3, key: 3, from: 1_000, until: 2_000 },
        Plan { user: 1, link: 1, key: 1, from: 3_200, until: 6_200 },
    ];
    let shared = run_shared(&plans, 8_100);
    let alone = run_shared(&[u0], 8_100);

    let refused = shared.errors[3].as_ref().expect("the fourth device is refused");
    assert!(matches!(refused, HostError::Node(NodeError::Refused(_))), "{refused:?}");
    assert_eq!(refused.to_string(), "user 0 is taken by another device");
    for (i, e) in shared.errors.iter().enumerate().filter(|(i, _)| *i != 3) {
        assert!(e.is_none(), "device {i}: {e:?}");
    }
    // Every seated device touched the wall and stayed within the force limit.
    for i in [0, 1, 2, 4] {
        let ticks = &shared.ticks[i];
        assert!(ticks.iter().all(|t| t.force[0].is_finite() && t.force[0].abs() < MAX_FORCE));
        assert!(ticks.iter().any(|t| t.f_e_recv[0] > 0.5), "device {i} felt the wall");
    }
    let users = &shared.ve;
    assert_eq!((users[0].peer_joins, users[0].peer_byes), (1, 1), "{:?}", users[0]);
    assert_eq!((users[2].peer_joins, users[2].peer_byes), (1, 1), "{:?}", users[2]);
    assert_eq!((users[1].peer_joins, users[1].peer_byes), (2, 2), "user 1 came twice");
    assert_eq!((users[1].parked, users[1].parked_silent), (2, 0), "parked at each Bye");
    assert!(users.iter().all(|u| u.all_finite && u.states_rejected == 0), "{users:?}");
    // User 1 was there for its two sessions only: 2.5 s and 3 s of ticks, less the time
    // to come in (handshake and delays) — and not while it was away.
    let active = users[1].active_steps;
    assert!(active > 5_000 && active <= 5_500, "user 1 active {active} ticks");

    // User 0 felt exactly what they feel alone: the others' coming, the refusal and the
    // leaving did not change their force, nor what the VE counted of them, by a bit.
    assert_eq!(shared.ticks[0].len(), alone.ticks[0].len());
    for (k, (a, b)) in shared.ticks[0].iter().zip(&alone.ticks[0]).enumerate() {
        assert_eq!(a.f_e_recv, b.f_e_recv, "tick {k}");
        assert_eq!(a.force, b.force, "tick {k}");
    }
    assert_eq!(users[0], alone.ve[0]);
}
