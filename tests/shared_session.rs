//! A shared VE on a manual clock: two sans-IO device nodes and one `EnvironmentNode`
//! over a probe world, joined by deterministic wires with each user's own delays. Each user's
//! loop is theirs alone; users leave (Bye or silence) and rejoin without touching the others.

mod common;

use common::{Wire, ms};

use steadyhand::runtime::{
    Destination, DeviceNode, DeviceNodeConfig, DeviceSpec, DeviceTick, EnvironmentNode,
    EnvironmentNodeConfig, NodeError, PeerId, SimulatedDevice,
};
use steadyhand::transport::{ANY_USER, Body, Refusal, encode_to_vec};
use steadyhand::{ProbeWorld, Scenario, VirtualEnvironment};

/// fig4 for `seconds`; user 1 pushes half as hard.
fn users(seconds: f64) -> [Scenario; 2] {
    let mut a = Scenario::preset("fig4").unwrap();
    a.duration = seconds;
    let mut b = a.clone();
    if let steadyhand::OperatorConfig::Force {
        signal: steadyhand::Signal::Sinusoid { amplitude, offset, .. },
        ..
    } = &mut b.operator
    {
        *amplitude *= 0.5;
        *offset *= 0.5;
    }
    [a, b]
}

fn device(s: &Scenario, session_id: u64) -> DeviceNode<1, SimulatedDevice<1>> {
    let dev = SimulatedDevice::<1>::new(s, DeviceSpec::new(20.0)).unwrap();
    DeviceNode::new(dev, DeviceNodeConfig { session_id, ..DeviceNodeConfig::from_scenario(s) })
        .unwrap()
}

/// What a user's device does at a tick.
#[derive(Clone, Copy, PartialEq)]
enum Plan {
    /// Runs (a device with this session id).
    Run(u64),
    /// Says Bye and stops.
    Leave,
    /// Is gone (no device, nothing sent).
    Gone,
    /// Runs, but its network is down both ways (everything sent or due is lost).
    Mute,
}

struct User {
    device: Option<(u64, DeviceNode<1, SimulatedDevice<1>>)>,
    forward: Wire,
    backward: Wire,
    d1: u64,
    d2: u64,
}

/// Runs two users with delays `delays[i]` (ticks) for `steps` ticks; `plan(i, k)` says what
/// user i's device does at tick k. Returns each user's device ticks (None while gone) and
/// the VE.
fn run_shared(
    scenarios: &[Scenario; 2],
    delays: [(u64, u64); 2],
    steps: u64,
    plan: impl Fn(usize, u64) -> Plan,
) -> (Vec<Vec<Option<DeviceTick<1>>>>, EnvironmentNode<1, ProbeWorld<1>>) {
    let s = &scenarios[0];
    let world = ProbeWorld::<1>::new(&s.environment, s.dt, 2).unwrap();
    let config = EnvironmentNodeConfig {
        session_id: 100,
        ..EnvironmentNodeConfig::from_scenario(s).unwrap()
    };
    let mut ve =
        EnvironmentNode::new(world, EnvironmentNodeConfig { park_silent: true, ..config }).unwrap();
    let mut users: Vec<User> = delays
        .iter()
        .map(|&(d1, d2)| User {
            device: None,
            forward: Wire::default(),
            backward: Wire::default(),
            d1,
            d2,
        })
        .collect();
    let mut out = vec![Vec::new(), Vec::new()];
    for k in 0..steps {
        for (i, u) in users.iter_mut().enumerate() {
            match plan(i, k) {
                Plan::Run(id) => {
                    if u.device.as_ref().map(|(d, _)| *d) != Some(id) {
                        u.device = Some((id, device(&scenarios[i], id)));
                    }
                }
                Plan::Leave => {
                    if let Some((_, mut dev)) = u.device.take() {
                        dev.close(ms(k)).unwrap();
                        while let Some(p) = dev.poll_transmit() {
                            u.forward.send(k + u.d1, &p);
                        }
                    }
                }
                Plan::Gone => u.device = None,
                Plan::Mute => {}
            }
            let mute = plan(i, k) == Plan::Mute;
            let arrived = if mute { Vec::new() } else { u.backward.due(k) };
            let tick = match u.device.as_mut() {
                Some((_, dev)) => {
                    for frame in arrived {
                        dev.handle_datagram(ms(k), &frame).unwrap();
                    }
                    let tick = dev.tick(ms(k)).unwrap();
                    while let Some(p) = dev.poll_transmit() {
                        if !mute {
                            u.forward.send(k + u.d1, &p);
                        }
                    }
                    Some(tick)
                }
                None => None,
            };
            out[i].push(tick);
            for frame in u.forward.due(k) {
                ve.handle_user_datagram(ms(k), i, &frame).unwrap();
            }
        }
        ve.tick(ms(k)).unwrap();
        while let Some((to, p)) = ve.poll_transmit() {
            let Destination::Seat(i) = to else { panic!("a refusal: {p:?}") };
            if plan(i, k) != Plan::Mute {
                let u = &mut users[i];
                u.backward.send(k + u.d2, &p);
            }
        }
    }
    (out, ve)
}

/// The same user alone with a single-user VE node, for comparison.
fn run_alone(s: &Scenario, (d1, d2): (u64, u64), steps: u64) -> Vec<DeviceTick<1>> {
    let world = VirtualEnvironment::<1>::new(&s.environment, s.dt).unwrap();
    let config = EnvironmentNodeConfig {
        session_id: 100,
        ..EnvironmentNodeConfig::from_scenario(s).unwrap()
    };
    let mut ve = EnvironmentNode::new(world, config).unwrap();
    let mut dev = device(s, 1);
    let (mut forward, mut backward) = (Wire::default(), Wire::default());
    let mut out = Vec::new();
    for k in 0..steps {
        for frame in backward.due(k) {
            dev.handle_datagram(ms(k), &frame).unwrap();
        }
        out.push(dev.tick(ms(k)).unwrap());
        while let Some(p) = dev.poll_transmit() {
            forward.send(k + d1, &p);
        }
        for frame in forward.due(k) {
            ve.handle_user_datagram(ms(k), 0, &frame).unwrap();
        }
        ve.tick(ms(k)).unwrap();
        while let Some((_, p)) = ve.poll_transmit() {
            backward.send(k + d2, &p);
        }
    }
    out
}

fn f_e_recv(ticks: &[Option<DeviceTick<1>>]) -> Vec<f64> {
    ticks.iter().map(|t| t.map_or(0.0, |t| t.f_e_recv[0])).collect()
}

#[test]
fn each_user_of_a_shared_ve_gets_their_own_loop_exactly() {
    let scenarios = users(6.0);
    let delays = [(20, 10), (150, 60)];
    let (shared, ve) = run_shared(&scenarios, delays, 6000, |i, _| Plan::Run(i as u64 + 1));
    for i in 0..2 {
        let alone = run_alone(&scenarios[i], delays[i], 6000);
        let ours: Vec<_> = shared[i].iter().map(|t| t.unwrap()).collect();
        assert_eq!(ours, alone, "user {i}'s loop in the shared VE is their loop alone");
        assert!(alone.iter().any(|t| t.f_e_recv[0] > 0.5), "user {i} touched the wall");
        let stats = ve.stats(i).unwrap();
        assert_eq!((stats.peer_joins, stats.peer_byes), (1, 0), "user {i}: {stats:?}");
    }
    // The users pushed differently, so their forces differ.
    assert_ne!(f_e_recv(&shared[0]), f_e_recv(&shared[1]));
}

#[test]
fn a_user_who_leaves_and_rejoins_leaves_the_other_untouched() {
    let scenarios = users(8.0);
    let delays = [(20, 10), (40, 40)];
    let steady = |i: usize, _k: u64| Plan::Run(i as u64 + 1);
    // User 1: says Bye at 2 s, comes back as a new session at 3 s; its network goes down at
    // 5 s and back up at 6.5 s (the same session's samples after silence).
    let churn = |i: usize, k: u64| match (i, k) {
        (0, _) => Plan::Run(1),
        (_, 2000) => Plan::Leave,
        (_, 2001..3000) => Plan::Gone,
        (_, 3000..5000) => Plan::Run(7),
        (_, 5000..6500) => Plan::Mute,
        _ => Plan::Run(7),
    };
    let (base, _) = run_shared(&scenarios, delays, 8000, steady);
    let (ours, ve) = run_shared(&scenarios, delays, 8000, churn);
    // User 0 feels exactly what they felt when user 1 stayed: no jolt, not even a bit.
    assert_eq!(f_e_recv(&ours[0]), f_e_recv(&base[0]));
    // User 1 was parked twice (Bye, then silence) and joined twice.
    let parked = ve.stats(1).unwrap();
    assert_eq!((parked.parked, parked.parked_silent), (2, 1), "{parked:?}");
    let stats = ve.stats(1).unwrap();
    assert_eq!((stats.peer_joins, stats.peer_byes), (2, 1), "{stats:?}");
    assert!(ve.is_active(1) && ve.peer_known(1));
    // Each return starts where the device then is: the felt force rises from zero, with no
    // kick from a coupling stretched between the old probe and the new device.
    for start in [3000, 6500] {
        let first: Vec<f64> =
            ours[1][start..start + 300].iter().map(|t| t.unwrap().f_e_recv[0]).collect();
        let peak = first.iter().fold(0.0_f64, |m, f| m.max(f.abs()));
        assert!(peak < 1.5, "rejoin at {start} ms: first 300 ms peak {peak} N");
    }
    assert_eq!(ve.stats(0).unwrap().parked, 0);
}

#[test]
fn a_datagram_for_a_user_the_world_has_not_is_refused() {
    let scenarios = users(1.0);
    let s = &scenarios[0];
    let world = ProbeWorld::<1>::new(&s.environment, s.dt, 2).unwrap();
    let config = EnvironmentNodeConfig {
        park_silent: true,
        ..EnvironmentNodeConfig::from_scenario(s).unwrap()
    };
    let mut ve = EnvironmentNode::new(world, config).unwrap();
    let mut dev = device(s, 1);
    dev.tick(ms(0)).unwrap();
    let hello = encode_to_vec(&dev.poll_transmit().unwrap()).unwrap();
    let err = ve.handle_user_datagram(ms(0), 2, &hello).unwrap_err();
    assert!(matches!(err, NodeError::UnknownUser { user: 2, users: 2 }), "{err}");
    assert_eq!(err.to_string(), "no user 2: the world serves 2 users (0..1)");
    // Nothing happened to the users it has.
    assert!(!ve.peer_known(0) && !ve.peer_known(1));
    ve.handle_user_datagram(ms(0), 1, &hello).unwrap();
    assert!(ve.peer_known(1) && !ve.peer_known(0));
}

/// A shared VE for `users` users that seats its peers itself.
fn seating_ve(s: &Scenario, users: usize) -> EnvironmentNode<1, ProbeWorld<1>> {
    let world = ProbeWorld::<1>::new(&s.environment, s.dt, users).unwrap();
    let config = EnvironmentNodeConfig {
        park_silent: true,
        ..EnvironmentNodeConfig::from_scenario(s).unwrap()
    };
    EnvironmentNode::new(world, config).unwrap()
}

/// Runs `devices` (peer i is `PeerId(i)`) against `ve` for `ticks` ms with no delay; returns
/// each device's first error, if any.
fn seat_devices(
    ve: &mut EnvironmentNode<1, ProbeWorld<1>>,
    devices: &mut [DeviceNode<1, SimulatedDevice<1>>],
    ticks: u64,
) -> Vec<Option<NodeError>> {
    let mut errors: Vec<Option<NodeError>> = devices.iter().map(|_| None).collect();
    let mut to_device: Vec<Vec<Vec<u8>>> = devices.iter().map(|_| Vec::new()).collect();
    for k in 0..ticks {
        for (i, dev) in devices.iter_mut().enumerate() {
            if errors[i].is_some() {
                continue;
            }
            for frame in to_device[i].drain(..) {
                if let Err(e) = dev.handle_datagram(ms(k), &frame) {
                    errors[i] = Some(e);
                    break;
                }
            }
            if errors[i].is_some() {
                continue;
            }
            dev.tick(ms(k)).unwrap();
            while let Some(p) = dev.poll_transmit() {
                ve.handle_datagram(ms(k), PeerId(i as u64), &encode_to_vec(&p).unwrap()).unwrap();
            }
        }
        ve.tick(ms(k)).unwrap();
        while let Some((to, p)) = ve.poll_transmit() {
            // A free seat's Hellos are for nobody.
            let Some(peer) = ve.peer_for(to) else { continue };
            to_device[peer.0 as usize].push(encode_to_vec(&p).unwrap());
        }
    }
    errors
}

fn device_asking(s: &Scenario, session_id: u64, user: u16) -> DeviceNode<1, SimulatedDevice<1>> {
    let dev = SimulatedDevice::<1>::new(s, DeviceSpec::new(20.0)).unwrap();
    let config = DeviceNodeConfig { session_id, user, ..DeviceNodeConfig::from_scenario(s) };
    DeviceNode::new(dev, config).unwrap()
}

#[test]
fn peers_take_free_seats_and_a_third_device_hears_the_server_is_full() {
    let s = &users(1.0)[0];
    let mut ve = seating_ve(s, 2);
    let mut devices: Vec<_> = (0..3).map(|i| device_asking(s, 10 + i, ANY_USER)).collect();
    let errors = seat_devices(&mut ve, &mut devices, 300);
    assert_eq!((ve.seat(0), ve.seat(1)), (Some(PeerId(0)), Some(PeerId(1))));
    assert!(errors[0].is_none() && errors[1].is_none(), "{errors:?}");
    assert_eq!(devices[0].seat(), Some((0, 2)), "told which user it is, of how many");
    assert_eq!(devices[1].seat(), Some((1, 2)));
    let refused = errors[2].as_ref().expect("the third device is refused");
    assert!(matches!(refused, NodeError::Refused(_)), "{refused:?}");
    assert_eq!(refused.to_string(), "server full: 2 users");
    // The seated two run: their samples reach the world.
    assert!(ve.is_active(0) && ve.is_active(1));
    assert!(!devices[2].peer_known());
}

#[test]
fn asking_for_a_taken_or_missing_user_is_refused_and_a_bye_frees_the_seat() {
    let s = &users(1.0)[0];
    let mut ve = seating_ve(s, 2);
    // Peer 0 takes user 1 by name; peer 1 asks for user 1 too; peer 2 for user 5.
    let mut devices =
        vec![device_asking(s, 10, 1), device_asking(s, 11, 1), device_asking(s, 12, 5)];
    let errors = seat_devices(&mut ve, &mut devices, 300);
    assert_eq!(ve.seat(1), Some(PeerId(0)));
    assert_eq!(ve.seat(0), None, "nobody asked for user 0");
    assert_eq!(errors[1].as_ref().unwrap().to_string(), "user 1 is taken by another device");
    assert_eq!(errors[2].as_ref().unwrap().to_string(), "no user 5: the server has 2 users (0..1)");
    // A seated peer that asks for another user is refused too, and keeps its seat.
    let hello = steadyhand::transport::Packet {
        dof: 1,
        sequence: 0,
        sent_ns: 0,
        echo_ns: 0,
        body: Body::Hello { session_id: 10, rate_hz: 1000.0, user: 0, users: 0 },
    };
    ve.handle_datagram(ms(300), PeerId(0), &encode_to_vec(&hello).unwrap()).unwrap();
    let refusal = std::iter::from_fn(|| ve.poll_transmit())
        .find(|(_, p)| matches!(p.body, Body::Refused { .. }))
        .expect("refused");
    assert_eq!(refusal.0, Destination::Seat(1));
    assert!(matches!(
        refusal.1.body,
        Body::Refused { session_id: 10, user: 0, reason: Refusal::OtherUser, .. }
    ));
    assert_eq!(ve.seat(1), Some(PeerId(0)));
    // What an unseated peer sends besides Hello goes nowhere.
    let state = encode_to_vec(&steadyhand::transport::Packet {
        body: Body::DeviceState(Default::default()),
        ..hello
    })
    .unwrap();
    let dropped = ve.unseated_dropped();
    assert!(dropped > 0, "the refused devices' first samples came before their refusal");
    ve.handle_datagram(ms(300), PeerId(9), &state).unwrap();
    assert_eq!(ve.unseated_dropped(), dropped + 1);
    // Peer 0's device says Bye: user 1 is free again, and a newcomer gets it.
    devices[0].close(ms(301)).unwrap();
    while let Some(p) = devices[0].poll_transmit() {
        ve.handle_datagram(ms(301), PeerId(0), &encode_to_vec(&p).unwrap()).unwrap();
    }
    assert_eq!(ve.seat(1), None);
    let mut newcomer = vec![device_asking(s, 20, 1)];
    let errors = seat_devices(&mut ve, &mut newcomer, 100);
    assert!(errors[0].is_none(), "{errors:?}");
    assert_eq!(ve.seat(1), Some(PeerId(0)), "the newcomer is peer 0 of its own run");
    assert_eq!(newcomer[0].seat(), Some((1, 2)));
}

/// A DeviceState frame (what a device sends every tick).
fn state_frame() -> Vec<u8> {
    let p = steadyhand::transport::Packet {
        dof: 1,
        sequence: 1,
        sent_ns: 0,
        echo_ns: 0,
        body: Body::DeviceState(Default::default()),
    };
    encode_to_vec(&p).unwrap()
}

fn hello_frame(session_id: u64, user: u16) -> Vec<u8> {
    let p = steadyhand::transport::Packet {
        dof: 1,
        sequence: 0,
        sent_ns: 0,
        echo_ns: 0,
        body: Body::Hello { session_id, rate_hz: 1000.0, user, users: 0 },
    };
    encode_to_vec(&p).unwrap()
}

/// The refusals queued for `peer`, as (session id, reason).
fn refusals_for(ve: &mut EnvironmentNode<1, ProbeWorld<1>>, peer: PeerId) -> Vec<(u64, Refusal)> {
    std::iter::from_fn(|| ve.poll_transmit())
        .filter_map(|(to, p)| match (to, p.body) {
            (Destination::Peer(q), Body::Refused { session_id, reason, .. }) if q == peer => {
                Some((session_id, reason))
            }
            _ => None,
        })
        .collect()
}

#[test]
fn a_seat_whose_peer_only_said_hello_is_free_again_after_the_silence_timeout() {
    let s = &users(1.0)[0];
    let mut ve = seating_ve(s, 1);
    // Peer 0 says Hello for user 0 and then nothing (a script, or a device that died).
    ve.handle_datagram(ms(0), PeerId(0), &hello_frame(10, 0)).unwrap();
    assert_eq!(ve.seat(0), Some(PeerId(0)));
    // Within the timeout the seat is still theirs…
    ve.handle_datagram(ms(400), PeerId(1), &hello_frame(20, 0)).unwrap();
    assert_eq!(refusals_for(&mut ve, PeerId(1)), [(20, Refusal::Taken)]);
    // …after it, a newcomer gets it, and the old peer is told when it speaks again.
    ve.handle_datagram(ms(600), PeerId(1), &hello_frame(20, 0)).unwrap();
    assert_eq!(ve.seat(0), Some(PeerId(1)));
    ve.handle_datagram(ms(700), PeerId(0), &state_frame()).unwrap();
    assert_eq!(refusals_for(&mut ve, PeerId(0)), [(10, Refusal::Taken)]);
    // Told at most once per Hello interval, however fast it streams.
    ve.handle_datagram(ms(701), PeerId(0), &state_frame()).unwrap();
    assert!(refusals_for(&mut ve, PeerId(0)).is_empty());
}

#[test]
fn a_peer_bound_to_a_user_the_world_has_not_asks_for_a_seat_as_any_other() {
    // (The fuzz target `shared_node` found the VE indexing past its seats here.)
    let s = &users(1.0)[0];
    let mut ve = seating_ve(s, 2);
    ve.bind_peer(PeerId(0), 2);
    ve.handle_datagram(ms(0), PeerId(0), &state_frame()).unwrap();
    assert_eq!((ve.seat(0), ve.seat(1)), (None, None), "a state is no Hello: no seat");
    ve.handle_datagram(ms(1), PeerId(0), &hello_frame(10, 1)).unwrap();
    assert_eq!((ve.seat(0), ve.seat(1)), (None, Some(PeerId(0))), "its Hello seats it");
}

#[test]
fn a_device_restarted_at_the_same_address_as_another_user_gets_that_user() {
    let s = &users(1.0)[0];
    let mut ve = seating_ve(s, 2);
    ve.handle_datagram(ms(0), PeerId(0), &hello_frame(10, 1)).unwrap();
    assert_eq!((ve.seat(0), ve.seat(1)), (None, Some(PeerId(0))));
    // The same address, a new session (the device restarted without a Bye), now user 0.
    ve.handle_datagram(ms(50), PeerId(0), &hello_frame(30, 0)).unwrap();
    assert_eq!((ve.seat(0), ve.seat(1)), (Some(PeerId(0)), None), "the old seat is given up");
    assert!(refusals_for(&mut ve, PeerId(0)).is_empty());
    assert_eq!(ve.stats(1).unwrap().parked, 1);
}

#[test]
fn a_device_whose_seat_went_to_another_while_its_link_was_down_ends_with_the_reason() {
    let s = &users(3.0)[0];
    let mut ve = seating_ve(s, 1);
    let mut a = device_asking(s, 10, 0);
    let mut b = device_asking(s, 20, 0);
    let (mut to_a, mut to_b): (Vec<Vec<u8>>, Vec<Vec<u8>>) = (Vec::new(), Vec::new());
    let mut a_error = None;
    for k in 0..2500u64 {
        // A runs throughout; its network is down from 0.5 s to 1.5 s. B arrives at 1.2 s.
        let a_down = (500..1500).contains(&k);
        if a_error.is_none() {
            for frame in to_a.drain(..) {
                if let Err(e) = a.handle_datagram(ms(k), &frame) {
                    a_error = Some(e);
                    break;
                }
            }
            if a_error.is_none() {
                a.tick(ms(k)).unwrap();
                while let Some(p) = a.poll_transmit() {
                    if !a_down {
                        ve.handle_datagram(ms(k), PeerId(0), &encode_to_vec(&p).unwrap()).unwrap();
                    }
                }
            }
        }
        if k >= 1200 {
            for frame in to_b.drain(..) {
                b.handle_datagram(ms(k), &frame).unwrap();
            }
            b.tick(ms(k)).unwrap();
            while let Some(p) = b.poll_transmit() {
                ve.handle_datagram(ms(k), PeerId(1), &encode_to_vec(&p).unwrap()).unwrap();
            }
        }
        ve.tick(ms(k)).unwrap();
        while let Some((to, p)) = ve.poll_transmit() {
            // A free seat's Hellos are for nobody.
            let Some(peer) = ve.peer_for(to) else { continue };
            if peer == PeerId(0) && !a_down {
                to_a.push(encode_to_vec(&p).unwrap());
            } else if peer == PeerId(1) {
                to_b.push(encode_to_vec(&p).unwrap());
            }
        }
    }
    assert_eq!(ve.seat(0), Some(PeerId(1)), "B holds the seat");
    assert!(b.peer_known() && ve.is_active(0));
    let e = a_error.expect("A learns that its seat is gone");
    assert_eq!(e.to_string(), "user 0 is taken by another device");
}

#[test]
fn a_device_of_another_dof_is_told_why_in_its_own_dof() {
    let s = &users(1.0)[0];
    let mut ve = seating_ve(s, 2);
    let mut s3 = Scenario::preset("fig4-3dof").unwrap();
    s3.duration = 1.0;
    let dev = SimulatedDevice::<3>::new(&s3, DeviceSpec::new(20.0)).unwrap();
    let mut dev = DeviceNode::new(
        dev,
        DeviceNodeConfig { session_id: 9, ..DeviceNodeConfig::from_scenario(&s3) },
    )
    .unwrap();
    dev.tick(ms(0)).unwrap();
    let hello = encode_to_vec(&dev.poll_transmit().unwrap()).unwrap();
    ve.handle_datagram(ms(0), PeerId(3), &hello).unwrap();
    assert_eq!((ve.seat(0), ve.seat(1)), (None, None));
    let (to, refusal) = ve.poll_transmit().expect("a refusal");
    assert_eq!(to, Destination::Peer(PeerId(3)));
    let err = dev.handle_datagram(ms(1), &encode_to_vec(&refusal).unwrap()).unwrap_err();
    assert!(err.to_string().contains("another number of degrees of freedom"), "{err}");
}
