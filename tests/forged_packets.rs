//! Forged datagrams injected into a running session of the sans-IO nodes (manual clock, a
//! deterministic wire with 25 ticks each way): the attacks of the hardening issue that need no
//! key to stop, since they hold with `--insecure` too. Pass means: no forged packet accepted,
//! no force at the clamp, the genuine stream keeps the link connected, and the session's
//! forces are exactly those of the same session without the attack.

mod common;

use common::{Wire, forged_force, forged_frame, ms, random_frames};

use steadyhand::runtime::{
    DeviceNode, DeviceNodeConfig, DeviceSpec, EnvironmentNode, EnvironmentNodeConfig, LinkState,
    SimulatedDevice, WatchdogConfig,
};
use steadyhand::transport::{Body, DeviceState};
use steadyhand::{MAX_DOF, Scenario, VirtualEnvironment};

const MAX_FORCE: f64 = 20.0;
const DELAY: u64 = 25;
const STEPS: u64 = 6000;

/// What one run of fig4 (6 s) gave: the force the device felt and the VE computed per tick,
/// how many ticks the device spent at its clamp or with the link not connected after the
/// start, and the device's counters.
struct Run {
    f_e_recv: Vec<f64>,
    f_e: Vec<f64>,
    clamped: usize,
    not_connected: usize,
    forces_received: u64,
    peer_joins: u64,
    hellos_ignored: u64,
}

/// fig4's device node: a 100 ms watchdog timeout and a 200 ms ramp.
fn device(s: &Scenario) -> DeviceNode<1, SimulatedDevice<1>> {
    let dev = SimulatedDevice::<1>::new(s, DeviceSpec::new(MAX_FORCE)).unwrap();
    let watchdog = WatchdogConfig { timeout: ms(100), ramp: ms(200) };
    let config = DeviceNodeConfig { session_id: 1, watchdog, ..DeviceNodeConfig::from_scenario(s) };
    DeviceNode::new(dev, config).unwrap()
}

/// fig4 between a device and a VE node; `forged(k)` is what an attacker with the VE's address
/// injects into the device at tick k.
fn run(forged: impl Fn(u64) -> Vec<Vec<u8>>) -> Run {
    let s = Scenario::preset("fig4").unwrap();
    let mut device = device(&s);
    let world = VirtualEnvironment::<1>::new(&s.environment, s.dt).unwrap();
    let config = EnvironmentNodeConfig {
        session_id: 2,
        ..EnvironmentNodeConfig::from_scenario(&s).unwrap()
    };
    let mut ve = EnvironmentNode::new(world, config).unwrap();
    let (mut forward, mut backward) = (Wire::default(), Wire::default());
    let mut out = Run {
        f_e_recv: Vec::new(),
        f_e: Vec::new(),
        clamped: 0,
        not_connected: 0,
        forces_received: 0,
        peer_joins: 0,
        hellos_ignored: 0,
    };
    for k in 0..STEPS {
        for frame in backward.due(k).into_iter().chain(forged(k)) {
            device.handle_datagram(ms(k), &frame).unwrap();
        }
        let tick = device.tick(ms(k)).unwrap();
        out.f_e_recv.push(tick.f_e_recv[0]);
        out.clamped += usize::from(tick.force[0].abs() >= MAX_FORCE);
        out.not_connected += usize::from(k > 200 && tick.link != LinkState::Connected);
        while let Some(p) = device.poll_transmit() {
            forward.send(k + DELAY, &p);
        }
        for frame in forward.due(k) {
            ve.handle_user_datagram(ms(k), 0, &frame).unwrap();
        }
        out.f_e.push(ve.tick(ms(k)).unwrap()[0].f_e[0]);
        while let Some((_, p)) = ve.poll_transmit() {
            backward.send(k + DELAY, &p);
        }
    }
    out.forces_received = device.stats().forces_received;
    out.peer_joins = device.stats().peer_joins;
    out.hellos_ignored = device.endpoint_stats().hellos_ignored;
    out
}

/// The attack left no trace: forces as without it, the link connected, nothing clamped.
fn assert_unharmed(attacked: &Run, what: &str) {
    let genuine = run(|_| Vec::new());
    assert!(genuine.f_e.iter().any(|f| *f > 1.0), "the session touches the wall");
    assert_eq!(attacked.clamped, 0, "{what}: ticks at the clamp");
    assert_eq!(attacked.not_connected, 0, "{what}: ticks with the link not connected");
    assert_eq!(attacked.forces_received, genuine.forces_received, "{what}: forces accepted");
    assert_eq!(attacked.peer_joins, genuine.peer_joins, "{what}: VE sessions");
    assert_eq!(attacked.f_e_recv, genuine.f_e_recv, "{what}: the force the device felt");
    assert_eq!(attacked.f_e, genuine.f_e, "{what}: the VE's F_e");
}

#[test]
fn a_thousand_forged_forces_far_ahead_in_sequence_are_all_dropped() {
    // 40 N with sequence numbers 10⁹ + i, one per tick from 2 s on.
    let attacked = run(|k| match k {
        2000..3000 => vec![forged_force(1_000_000_000 + k, 40.0)],
        _ => Vec::new(),
    });
    assert_unharmed(&attacked, "1000 forged forces");
}

#[test]
fn one_forged_force_with_the_last_sequence_number_does_not_end_the_stream() {
    let attacked = run(|k| if k == 2000 { vec![forged_force(u64::MAX, 40.0)] } else { Vec::new() });
    assert_unharmed(&attacked, "sequence 2⁶⁴ − 1");
}

#[test]
fn forged_device_states_sent_to_the_device_mask_nothing() {
    let state = |i: u64| {
        let x = [0.0; MAX_DOF];
        forged_frame(
            (1 << 62) + i,
            Body::DeviceState(DeviceState { x, v: x, energy: 0.0, hand: None }),
        )
    };
    let attacked = run(|k| if (2000..2500).contains(&k) { vec![state(k)] } else { Vec::new() });
    assert_unharmed(&attacked, "forged DeviceStates");
}

#[test]
fn implausible_forces_do_not_keep_a_held_force_alive() {
    // The VE is gone after one genuine 15 N; then 3000 packets of 10⁵ N (rejected as
    // implausible) must not feed the watchdog: the held 15 N fades out after the timeout.
    let s = Scenario::preset("fig4").unwrap();
    let mut device = device(&s);
    let hello = Body::Hello { session_id: 9, rate_hz: 1000.0, user: 0, users: 1 };
    device.handle_datagram(ms(0), &forged_frame(0, hello)).unwrap();
    device.handle_datagram(ms(0), &forged_force(1, 15.0)).unwrap();
    let mut forces = Vec::new();
    for k in 1..3001 {
        device.handle_datagram(ms(k), &forged_force(1 + k, 1e5)).unwrap();
        forces.push(device.tick(ms(k)).unwrap().force[0]);
    }
    // (The force ramps in with the watchdog's gain from the first packet on.)
    assert!(forces[50] < -1.0, "the genuine 15 N is rendered: {}", forces[50]);
    assert!(forces[400..].iter().all(|f| *f == 0.0), "faded out after timeout + ramp");
    assert_eq!(device.stats().forces_rejected, 3000);
}

#[test]
fn forged_hellos_of_new_sessions_do_not_reset_the_running_one() {
    // 40 Hellos with new session ids, one every 25 ms from 2 s on, from the VE's address.
    let hello = |i: u64| {
        forged_frame(0, Body::Hello { session_id: 1000 + i, rate_hz: 1000.0, user: 0, users: 1 })
    };
    let attacked = run(|k| match k {
        2000..3000 if k % 25 == 0 => vec![hello(k)],
        _ => Vec::new(),
    });
    assert_unharmed(&attacked, "40 forged Hellos");
    assert_eq!(attacked.hellos_ignored, 40, "each forged Hello ignored, and counted");
}

#[test]
fn twenty_thousand_random_frames_with_a_valid_checksum_change_nothing() {
    // Hellos, device states and forces with random fields (forces up to 1000 N) and low
    // sequence numbers, 4 a tick from 1 s to 6 s, from the VE's address: stale to a running
    // session, or another session's Hellos, or implausible.
    let frames = random_frames(7, 20_000);
    let attacked = run(|k| match k {
        1000..6000 => {
            let i = (k - 1000) as usize * 4;
            frames[i..i + 4].to_vec()
        }
        _ => Vec::new(),
    });
    assert_unharmed(&attacked, "20 000 random frames");
}
