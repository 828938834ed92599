//! Fuzz target `environment_node`: an [`EnvironmentNode`] of one user (the sans-IO VE side:
//! handshake, newest-wins device state, plausibility checks, smooth playout, non-finite guard,
//! the MMSP VE half) over fig4's wall, its device the peer bound to its seat (as over one
//! link), fed the op stream of the input (`steadyhand_fuzz` docs):
//! datagrams raw, CRC-repaired or built from fields (as frames, or already decoded through
//! `handle_packet`, which lets NaN and ∞ in), ticks at a monotone `now`, the handshake timer
//! and a close. The first byte picks 1 or 3 DOF.
//!
//! Asserts:
//! - every tick's F_e is finite, and so are the reference x_mr, ẋ_mr and the probe x_e, ẋ_e
//!   (a non-finite state must be caught and the session restarted, never sent on);
//! - an idle tick (no device sample held) has F_e = 0;
//! - every packet the node queues encodes (finite values, its own dof);
//! - the node fails only with `Closed`, on a tick after a close.
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use steadyhand_core::{Scenario, Vector, VirtualEnvironment};
use steadyhand_fuzz::{Input, Op, Ops, VE_SESSION, repair_crc};
use steadyhand_runtime::{EnvironmentNode, EnvironmentNodeConfig, NodeError, PeerId};
use steadyhand_transport::encode_to_vec;

fn finite<const N: usize>(v: &Vector<N>) -> bool {
    v.iter().all(|c| c.is_finite())
}

fn handled(result: Result<(), NodeError>) {
    if let Err(e) = result {
        panic!("handle_datagram/handle_packet failed: {e}");
    }
}

/// A fresh VE of `scenario` and the node's configuration.
fn setup<const N: usize>(scenario: &str) -> (VirtualEnvironment<N>, EnvironmentNodeConfig) {
    let scenario = Scenario::preset(scenario).expect("preset");
    let world =
        VirtualEnvironment::<N>::new(&scenario.environment, scenario.dt).expect("the preset's VE");
    let config = EnvironmentNodeConfig {
        session_id: VE_SESSION,
        ..EnvironmentNodeConfig::from_scenario(&scenario).unwrap()
    };
    (world, config)
}

/// The 1- and 3-DOF set-ups, made once (validating a scenario formats strings: slow).
struct Setups {
    one: (VirtualEnvironment<1>, EnvironmentNodeConfig),
    three: (VirtualEnvironment<3>, EnvironmentNodeConfig),
}

fn setups() -> &'static Setups {
    static SETUPS: OnceLock<Setups> = OnceLock::new();
    SETUPS.get_or_init(|| Setups { one: setup("fig4"), three: setup("fig4-3dof") })
}

fn run<const N: usize>(
    (world, config): &(VirtualEnvironment<N>, EnvironmentNodeConfig),
    input: Input<'_>,
) {
    let mut node = EnvironmentNode::new(world.clone(), config.clone()).expect("the preset's node");
    const DEVICE: PeerId = PeerId(0);
    node.bind_peer(DEVICE, 0);
    let mut closed = false;
    let mut ops = Ops::new(input, N as u8);
    while let Some(op) = ops.next() {
        let now = ops.now();
        match op {
            Op::Tick(_) => match node.tick(now).map(|ticks| ticks[0]) {
                Ok(t) => {
                    assert!(finite(&t.f_e), "non-finite F_e: {t:?}");
                    assert!(finite(&t.x_mr) && finite(&t.v_mr), "non-finite reference: {t:?}");
                    assert!(finite(&t.x_e) && finite(&t.v_e), "non-finite probe: {t:?}");
                    assert!(t.active || t.f_e == Vector::<N>::zeros(), "force while idle: {t:?}");
                }
                Err(NodeError::Closed) if closed => {}
                Err(e) => panic!("tick failed: {e}"),
            },
            Op::Wait(_) => {}
            Op::Raw { bytes, .. } => handled(node.handle_datagram(now, DEVICE, bytes)),
            Op::Repaired { bytes, .. } => {
                let mut frame = bytes.to_vec();
                repair_crc(&mut frame);
                handled(node.handle_datagram(now, DEVICE, &frame));
            }
            Op::Packet { packet, .. } => match encode_to_vec(&packet) {
                Ok(frame) => handled(node.handle_datagram(now, DEVICE, &frame)),
                Err(_) => handled(node.handle_user_packet(now, 0, packet)),
            },
            Op::Decoded { packet, .. } => handled(node.handle_user_packet(now, 0, packet)),
            Op::Control(_) => {
                node.handshake(now);
            }
            Op::Close => {
                node.close(now);
                closed = true;
            }
        }
        while let Some((to, p)) = node.poll_transmit() {
            assert_eq!(node.peer_for(to), Some(DEVICE), "one user's VE sends to its device");
            assert_eq!(usize::from(p.dof), N);
            if let Err(e) = encode_to_vec(&p) {
                panic!("the node queued a packet that does not encode ({e}): {p:?}");
            }
        }
    }
    assert!(node.stats(0).is_some_and(|s| s.peak_f_e.is_finite()));
}

fuzz_target!(|data: &[u8]| {
    let mut input = Input::new(data);
    if input.u8() & 1 == 0 {
        run(&setups().one, input);
    } else {
        run(&setups().three, input);
    }
});
