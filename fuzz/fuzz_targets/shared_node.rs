//! Fuzz target `shared_node`: an [`EnvironmentNode`] of K users (the VE of a shared scene: K users'
//! ports in one world, seats given to peers by their Hellos, parking on Bye or silence,
//! takeover after a restart, refusals) over a [`ProbeWorld`] of 2 or 3 users among fig4's
//! walls, fed the op stream of the input (`steadyhand_fuzz` docs).
//!
//! A datagram op's route byte says who sent it: with bit 7 set, peer `route & 3` on a shared
//! socket (`handle_datagram`, seats decided by the node); otherwise user `route & 7` on its
//! own link (`handle_user_datagram`; users beyond K must be refused with `UnknownUser`). A
//! Control op binds a peer to a user (`bind_peer`, as a user's iceoryx2 service is). The
//! first byte picks 1 or 3 DOF and the number of users.
//!
//! Asserts:
//! - every tick reports every user, and every user's F_e, reference and probe are finite;
//! - an idle user (no sample held) gets F_e = 0;
//! - every packet the node queues encodes, and goes to a user the world has or to a peer
//!   that spoke;
//! - the node fails only as documented: `UnknownUser` exactly for a user beyond K, `Closed`
//!   on a tick after a close.
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use steadyhand_core::{ProbeWorld, Scenario, Vector};
use steadyhand_fuzz::{Input, Op, Ops, VE_SESSION, repair_crc};
use steadyhand_runtime::{Destination, EnvironmentNode, EnvironmentNodeConfig, NodeError, PeerId};
use steadyhand_transport::{Packet, encode_to_vec};

/// Peers are `PeerId(0..PEERS)`.
const PEERS: u64 = 4;

fn finite<const N: usize>(v: &Vector<N>) -> bool {
    v.iter().all(|c| c.is_finite())
}

struct Run<const N: usize> {
    node: EnvironmentNode<N, ProbeWorld<N>>,
    users: usize,
    closed: bool,
}

impl<const N: usize> Run<N> {
    fn datagram(&mut self, now: std::time::Duration, route: u8, frame: &[u8]) {
        if route & 0x80 != 0 {
            let peer = PeerId(u64::from(route) % PEERS);
            if let Err(e) = self.node.handle_datagram(now, peer, frame) {
                panic!("handle_datagram failed: {e}");
            }
        } else {
            let user = usize::from(route & 7);
            let result = self.node.handle_user_datagram(now, user, frame);
            self.user_result(user, result);
        }
    }

    fn packet(&mut self, now: std::time::Duration, route: u8, packet: Packet) {
        let user = usize::from(route & 7);
        let result = self.node.handle_user_packet(now, user, packet);
        self.user_result(user, result);
    }

    fn user_result(&self, user: usize, result: Result<(), NodeError>) {
        match result {
            Ok(()) => assert!(user < self.users, "user {user} of {} accepted", self.users),
            Err(NodeError::UnknownUser { user: u, users }) => {
                assert!(u == user && users == self.users && user >= users);
            }
            Err(e) => panic!("handle_datagram/handle_packet for user {user} failed: {e}"),
        }
    }

    fn tick(&mut self, now: std::time::Duration) {
        match self.node.tick(now) {
            Ok(ticks) => {
                assert_eq!(ticks.len(), self.users);
                for t in ticks {
                    assert!(finite(&t.f_e), "non-finite F_e: {t:?}");
                    assert!(finite(&t.x_mr) && finite(&t.v_mr), "non-finite reference: {t:?}");
                    assert!(finite(&t.x_e) && finite(&t.v_e), "non-finite probe: {t:?}");
                    assert!(t.active || t.f_e == Vector::<N>::zeros(), "force while idle: {t:?}");
                }
            }
            Err(NodeError::Closed) if self.closed => {}
            Err(e) => panic!("tick failed: {e}"),
        }
    }

    fn drain(&mut self) {
        while let Some((to, p)) = self.node.poll_transmit() {
            match to {
                Destination::Seat(u) => assert!(u < self.users, "a packet for user {u}"),
                Destination::Peer(PeerId(p)) => assert!(p < PEERS, "a packet for peer {p}"),
            }
            if let Err(e) = encode_to_vec(&p) {
                panic!("the node queued a packet that does not encode ({e}): {p:?}");
            }
        }
    }
}

/// Fresh worlds of `scenario` for 2 and 3 users and the ports' configuration.
fn setup<const N: usize>(scenario: &str) -> ([ProbeWorld<N>; 2], EnvironmentNodeConfig) {
    let scenario = Scenario::preset(scenario).expect("preset");
    let world = |users| {
        ProbeWorld::<N>::new(&scenario.environment, scenario.dt, users).expect("the preset's VE")
    };
    let port = EnvironmentNodeConfig {
        session_id: VE_SESSION,
        ..EnvironmentNodeConfig::from_scenario(&scenario).unwrap()
    };
    ([world(2), world(3)], port)
}

/// The 1- and 3-DOF set-ups, made once (validating a scenario formats strings: slow).
struct Setups {
    one: ([ProbeWorld<1>; 2], EnvironmentNodeConfig),
    three: ([ProbeWorld<3>; 2], EnvironmentNodeConfig),
}

fn setups() -> &'static Setups {
    static SETUPS: OnceLock<Setups> = OnceLock::new();
    SETUPS.get_or_init(|| Setups { one: setup("fig4"), three: setup("fig4-3dof") })
}

fn run<const N: usize>(
    (worlds, port): &([ProbeWorld<N>; 2], EnvironmentNodeConfig),
    users: usize,
    input: Input<'_>,
) {
    let world = worlds[users - 2].clone();
    let node =
        EnvironmentNode::new(world, EnvironmentNodeConfig { park_silent: true, ..port.clone() })
            .expect("the preset's node");
    let mut run = Run { node, users, closed: false };
    let mut ops = Ops::new(input, N as u8);
    while let Some(op) = ops.next() {
        let now = ops.now();
        match op {
            Op::Tick(_) => run.tick(now),
            Op::Wait(_) => {}
            Op::Raw { route, bytes } => run.datagram(now, route, bytes),
            Op::Repaired { route, bytes } => {
                let mut frame = bytes.to_vec();
                repair_crc(&mut frame);
                run.datagram(now, route, &frame);
            }
            Op::Packet { route, packet } => match encode_to_vec(&packet) {
                Ok(frame) => run.datagram(now, route, &frame),
                Err(_) => run.packet(now, route, packet),
            },
            Op::Decoded { route, packet } => run.packet(now, route, packet),
            Op::Control(arg) => {
                run.node.bind_peer(PeerId(u64::from(arg) % PEERS), usize::from(arg >> 2) % 4);
            }
            Op::Close => {
                run.node.close(now);
                run.closed = true;
            }
        }
        run.drain();
    }
}

fuzz_target!(|data: &[u8]| {
    let mut input = Input::new(data);
    let setup = input.u8();
    let users = 2 + usize::from(setup >> 1 & 1);
    if setup & 1 == 0 {
        run(&setups().one, users, input);
    } else {
        run(&setups().three, users, input);
    }
});
