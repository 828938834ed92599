//! The live shared VE over the rigid world, on a manual clock: a user who has not joined, or
//! who left, has no probe in the world for the others to bump into, and one leaving the box
//! both push gives the other no jolt.

use std::time::Duration;

use steadyhand_core::Scenario;
use steadyhand_runtime::{
    DeviceNode, DeviceNodeConfig, DeviceSpec, EnvironmentNode, EnvironmentNodeConfig, PeerId,
    SimulatedDevice,
};
use steadyhand_transport::encode_to_vec;
use steadyhand_world::RigidWorld;

fn ms(k: u64) -> Duration {
    Duration::from_millis(k)
}

#[test]
fn only_the_users_who_are_there_have_a_probe_in_the_rigid_world() {
    let shared = Scenario::preset("shared-push").unwrap();
    let world = RigidWorld::from_scenario(&shared).unwrap();
    let config = EnvironmentNodeConfig::from_scenario(&shared).unwrap();
    let mut ve = EnvironmentNode::new(world, config).unwrap();
    assert!(ve.world().is_parked(0) && ve.world().is_parked(1), "nobody joined yet");

    // User 0's device joins and runs; user 1 never comes.
    let user0 = shared.user_scenarios().unwrap().remove(0);
    let dev = SimulatedDevice::<3>::new(&user0, DeviceSpec::new(20.0)).unwrap();
    let config =
        DeviceNodeConfig { session_id: 5, user: 0, ..DeviceNodeConfig::from_scenario(&user0) };
    let mut dev = DeviceNode::new(dev, config).unwrap();
    let mut to_dev: Vec<Vec<u8>> = Vec::new();
    for k in 0..300 {
        for frame in to_dev.drain(..) {
            dev.handle_datagram(ms(k), &frame).unwrap();
        }
        dev.tick(ms(k)).unwrap();
        while let Some(p) = dev.poll_transmit() {
            ve.handle_datagram(ms(k), PeerId(0), &encode_to_vec(&p).unwrap()).unwrap();
        }
        ve.tick(ms(k)).unwrap();
        while let Some((_, p)) = ve.poll_transmit() {
            to_dev.push(encode_to_vec(&p).unwrap());
        }
    }
    assert!(ve.is_active(0) && !ve.world().is_parked(0), "user 0's probe is in the world");
    assert!(ve.world().is_parked(1), "user 1 never came: no ghost probe");
    // User 0 leaves: their probe leaves the world with them.
    dev.close(ms(300)).unwrap();
    while let Some(p) = dev.poll_transmit() {
        ve.handle_datagram(ms(300), PeerId(0), &encode_to_vec(&p).unwrap()).unwrap();
    }
    assert!(ve.world().is_parked(0));
    assert_eq!(ve.seat(0), None);
}

/// Runs shared-push's two users through the live shared VE with no delay for `steps` ticks;
/// user 1 says Bye at `leave` (if any); at `poison` (if any) the app puts the box at a NaN
/// position before the VE's tick. Returns user 0's felt force α F_e(t − τ2) along x per tick
/// and each user's port resets.
fn push_through_the_node(
    steps: u64,
    leave: Option<u64>,
    poison: Option<u64>,
) -> (Vec<f64>, Vec<u64>) {
    let shared = Scenario::preset("shared-push").unwrap();
    let world = RigidWorld::from_scenario(&shared).unwrap();
    let config = EnvironmentNodeConfig::from_scenario(&shared).unwrap();
    let mut ve = EnvironmentNode::new(world, config).unwrap();
    let users = shared.user_scenarios().unwrap();
    let mut devices: Vec<_> = users
        .iter()
        .enumerate()
        .map(|(i, u)| {
            let dev = SimulatedDevice::<3>::new(u, DeviceSpec::new(20.0)).unwrap();
            let config = DeviceNodeConfig {
                session_id: 10 + i as u64,
                user: i as u16,
                ..DeviceNodeConfig::from_scenario(u)
            };
            Some(DeviceNode::new(dev, config).unwrap())
        })
        .collect();
    let mut inbox: Vec<Vec<Vec<u8>>> = vec![Vec::new(), Vec::new()];
    let mut felt = Vec::new();
    for k in 0..steps {
        for (i, slot) in devices.iter_mut().enumerate() {
            if leave == Some(k) && i == 1 {
                let mut dev = slot.take().unwrap();
                dev.close(ms(k)).unwrap();
                while let Some(p) = dev.poll_transmit() {
                    ve.handle_datagram(ms(k), PeerId(1), &encode_to_vec(&p).unwrap()).unwrap();
                }
            }
            let Some(dev) = slot.as_mut() else { continue };
            for frame in inbox[i].drain(..) {
                dev.handle_datagram(ms(k), &frame).unwrap();
            }
            let tick = dev.tick(ms(k)).unwrap();
            if i == 0 {
                felt.push(tick.f_e_recv[0]);
            }
            while let Some(p) = dev.poll_transmit() {
                ve.handle_datagram(ms(k), PeerId(i as u64), &encode_to_vec(&p).unwrap()).unwrap();
            }
        }
        if poison == Some(k) {
            let box_index = ve.world().body_index("box").unwrap();
            let at = ve.world().body(box_index).unwrap().position;
            let physics = ve.world_mut().physics_mut();
            let (_, body) =
                physics.bodies.iter_mut().find(|(_, b)| b.translation().to_array() == at).unwrap();
            body.set_translation(rapier3d_f64::prelude::Vector::NAN, true);
        }
        ve.tick(ms(k)).unwrap();
        while let Some((to, p)) = ve.poll_transmit() {
            if let Some(PeerId(i)) = ve.peer_for(to) {
                inbox[i as usize].push(encode_to_vec(&p).unwrap());
            }
        }
    }
    let resets = (0..2).map(|i| ve.stats(i).unwrap().resets).collect();
    (felt, resets)
}

#[test]
fn a_user_leaving_the_shared_box_gives_the_other_no_jolt() {
    // Both push the box (it reaches the stop in about 2 s); user 1 leaves at 3 s, in contact.
    let leave = 3000usize;
    let (felt, _) = push_through_the_node(5000, Some(leave as u64), None);
    let (stayed, _) = push_through_the_node(5000, None, None);
    let largest_step = |f: &[f64]| f.windows(2).map(|w| (w[1] - w[0]).abs()).fold(0.0, f64::max);
    // User 0's force from tick to tick in the half second after the leave, against the same
    // half second when user 1 stays: their probe leaves the world, it is not yanked out of
    // the box, so user 0 feels no step beyond what pushing gives anyway.
    let window = leave - 5..leave + 500;
    let (left, both) = (largest_step(&felt[window.clone()]), largest_step(&stayed[window]));
    assert!(left <= both + 0.01, "largest step {left} N after the leave, {both} N without it");
    assert!(felt[leave..].iter().all(|f| f.is_finite() && f.abs() < 10.0));
    // Before the leave the two runs are the same run.
    assert_eq!(felt[..leave], stayed[..leave]);
    // And user 0 is still pushing the box afterwards.
    assert!(felt[4000..].iter().any(|f| f.abs() > 0.5), "user 0 still presses on the box");
}

#[test]
fn a_box_gone_non_finite_resets_every_port_once_and_the_world_goes_on() {
    // At 3 s, pressed on the stop, the app leaves the box at a NaN position: no non-finite
    // force reaches anyone, each port starts over once, the world puts the box back, and the
    // users press on it again instead of feeling nothing for the rest of the session.
    let (felt, resets) = push_through_the_node(6000, None, Some(3000));
    assert!(felt.iter().all(|f| f.is_finite() && f.abs() < 20.0), "finite, within the limit");
    assert_eq!(resets, [1, 1], "each port started over once");
    // (A port that starts over has a fresh VE half: the force builds up again from there.)
    assert!(felt[5000..].iter().all(|f| f.abs() > 0.2), "user 0 presses on the box again");
}
