//! The live shared VE over the rigid world: a user who has not joined, or who left, has no
//! probe in the world for the others to bump into.

use std::time::Duration;

use steadyhand_core::Scenario;
use steadyhand_runtime::{
    DeviceNode, DeviceNodeConfig, DeviceSpec, EnvironmentNodeConfig, PeerId, SharedEnvironmentNode,
    SharedEnvironmentNodeConfig, SimulatedDevice,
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
    let port = EnvironmentNodeConfig::from_scenario(&shared);
    let config = SharedEnvironmentNodeConfig::from_scenario(&shared, port).unwrap();
    let mut ve = SharedEnvironmentNode::new(world, config).unwrap();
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
            ve.handle_datagram_from(ms(k), PeerId(0), &encode_to_vec(&p).unwrap()).unwrap();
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
        ve.handle_datagram_from(ms(300), PeerId(0), &encode_to_vec(&p).unwrap()).unwrap();
    }
    assert!(ve.world().is_parked(0));
    assert_eq!(ve.seat(0), None);
}
