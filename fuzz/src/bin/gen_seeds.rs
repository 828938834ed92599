//! Writes the seed corpus of every fuzz target into `fuzz/seeds/<target>/`:
//!
//! ```text
//! RUSTFLAGS="--cfg fuzzing" cargo run --manifest-path fuzz/Cargo.toml --features seedgen \
//!     --bin gen_seeds -- fuzz/seeds
//! ```
//!
//! (`--cfg fuzzing`, as `cargo fuzz` builds the targets: the handshake seeds' messages are then
//! made on the fuzz build's stand-in for X25519, so they read as genuine in the target.)
//!
//! Every seed is made by the project's own code: frames by the packet encoder, the node
//! targets' datagram streams by a real device node and VE node talking over a zero-delay
//! wire (written as op streams with [`OpWriter`], so they parse as the targets read them),
//! handshake messages by real [`SecureChannel`]s, scenario files by `to_toml_string` of the
//! presets. The handshake seeds hold fresh ephemeral keys and a clock, so they differ from
//! one generation to the next; everything else is the same every time.

use std::path::{Path, PathBuf};
use std::time::Duration;

use steadyhand_core::{ProbeWorld, Scenario, VirtualEnvironment, presets};
use steadyhand_fuzz::{DEVICE_SESSION, MAX_FORCE, OpWriter, VE_SESSION};
use steadyhand_runtime::{
    Destination, DeviceNode, DeviceNodeConfig, DeviceSpec, EnvironmentNode, EnvironmentNodeConfig,
    PeerId, SimulatedDevice,
};
use steadyhand_transport::secure::{KEY_LEN, Role, SecureChannel, SecureConfig, StaticKeys};
use steadyhand_transport::{
    ANY_USER, Body, DeviceState, EnvironmentForce, Packet, Refusal, encode_to_vec,
};

/// The frames that arrived at each end in each tick of a device–VE session.
struct Session {
    /// `to_device[k]`: the VE's frames the device handles before its tick k.
    to_device: Vec<Vec<Vec<u8>>>,
    /// `to_ve[k]`: the device's frames the VE handles before its tick k.
    to_ve: Vec<Vec<Vec<u8>>>,
}

fn ms(k: u64) -> Duration {
    Duration::from_millis(k)
}

fn frame(p: &Packet) -> Vec<u8> {
    encode_to_vec(p).expect("a node's packet encodes")
}

/// Runs fig4 (or fig4-3dof) for `ticks` ticks between a device node and a VE node, with the
/// ids the targets use; `bye_at`: the VE closes (sends its Byes) at that tick.
fn session<const N: usize>(scenario: &Scenario, ticks: u64, bye_at: Option<u64>) -> Session {
    let device = SimulatedDevice::<N>::new(scenario, DeviceSpec::new(MAX_FORCE)).unwrap();
    let config = DeviceNodeConfig {
        session_id: DEVICE_SESSION,
        ..DeviceNodeConfig::from_scenario(scenario)
    };
    let mut device = DeviceNode::new(device, config).unwrap();
    let world = VirtualEnvironment::<N>::new(&scenario.environment, scenario.dt).unwrap();
    let config = EnvironmentNodeConfig {
        session_id: VE_SESSION,
        ..EnvironmentNodeConfig::from_scenario(scenario).unwrap()
    };
    let mut ve = EnvironmentNode::new(world, config).unwrap();
    // Its device is the peer of its one link (as the `environment_node` target has it).
    ve.bind_peer(PeerId(0), 0);
    let mut out = Session { to_device: Vec::new(), to_ve: Vec::new() };
    let mut to_device: Vec<Vec<u8>> = Vec::new();
    for k in 0..ticks {
        for f in &to_device {
            device.handle_datagram(ms(k), f).unwrap();
        }
        out.to_device.push(std::mem::take(&mut to_device));
        device.tick(ms(k)).unwrap();
        let to_ve: Vec<_> =
            std::iter::from_fn(|| device.poll_transmit()).map(|p| frame(&p)).collect();
        for f in &to_ve {
            ve.handle_datagram(ms(k), PeerId(0), f).unwrap();
        }
        out.to_ve.push(to_ve);
        if bye_at == Some(k) {
            ve.close(ms(k));
        } else if bye_at.is_none_or(|b| k < b) {
            ve.tick(ms(k)).unwrap();
        }
        to_device = std::iter::from_fn(|| ve.poll_transmit()).map(|(_, p)| frame(&p)).collect();
    }
    out
}

/// An op stream: for each tick in `range`, the frames of `frames[k]`, then a 1 ms tick.
fn stream(setup: u8, frames: &[Vec<Vec<u8>>], range: std::ops::Range<usize>) -> Vec<u8> {
    let mut w = OpWriter::new();
    for tick in &frames[range] {
        for f in tick {
            w.raw(0, f);
        }
        w.tick(1);
    }
    let mut bytes = vec![setup];
    bytes.extend(w.finish());
    bytes
}

/// The VE's Hello answering the device (for a stream cut from the middle of a session).
fn ve_hello(dof: u8) -> Vec<u8> {
    let body = Body::Hello { session_id: VE_SESSION, rate_hz: 1000.0, user: 0, users: 1 };
    frame(&Packet { dof, sequence: 0, sent_ns: 0, echo_ns: 0, body })
}

/// The device's Hello (for a stream cut from the middle of a session).
fn device_hello(dof: u8) -> Vec<u8> {
    frame(&Packet {
        dof,
        sequence: 0,
        sent_ns: 0,
        echo_ns: 0,
        body: Body::hello(DEVICE_SESSION, 1000.0),
    })
}

/// A stream cut from the middle of a session: the peer's Hello, then the ticks of `range`.
fn mid_stream(
    setup: u8,
    hello: Vec<u8>,
    frames: &[Vec<Vec<u8>>],
    range: std::ops::Range<usize>,
) -> Vec<u8> {
    let mut w = OpWriter::new();
    w.raw(0, &hello).tick(1);
    let mut bytes = vec![setup];
    bytes.extend(w.finish());
    bytes.extend(stream(setup, frames, range).split_off(1));
    bytes
}

fn packet_seeds() -> Vec<(String, Vec<u8>)> {
    let mut state = DeviceState::default();
    let mut force = EnvironmentForce::default();
    for i in 0..6 {
        state.x[i] = 0.2 - 0.01 * i as f64;
        state.v[i] = -0.5 + 0.1 * i as f64;
        force.f[i] = 3.0 * i as f64 - 1.5;
    }
    state.energy = 0.25;
    force.energy = -0.125;
    let seeds = [
        ("hello", 1, Body::hello(DEVICE_SESSION, 1000.0)),
        (
            "hello_seated",
            3,
            Body::Hello { session_id: VE_SESSION, rate_hz: 1000.0, user: 1, users: 2 },
        ),
        ("bye", 1, Body::Bye { session_id: DEVICE_SESSION }),
        ("heartbeat", 2, Body::Heartbeat),
        ("device_state_1dof", 1, Body::DeviceState(state)),
        ("device_state_6dof", 6, Body::DeviceState(state)),
        ("force_1dof", 1, Body::EnvironmentForce(force)),
        ("force_3dof", 3, Body::EnvironmentForce(force)),
        (
            "refused",
            1,
            Body::Refused {
                session_id: DEVICE_SESSION,
                user: ANY_USER,
                users: 2,
                reason: Refusal::Full,
            },
        ),
    ];
    seeds
        .into_iter()
        .enumerate()
        .map(|(i, (name, dof, body))| {
            let p = Packet {
                dof,
                sequence: 1 + i as u64,
                sent_ns: 1_000_000 * i as u64,
                echo_ns: 0,
                body,
            };
            (name.to_owned(), frame(&p))
        })
        .collect()
}

fn node_seeds() -> [Vec<(String, Vec<u8>)>; 3] {
    let fig4 = presets::fig4();
    let fig4_3dof = presets::fig4_3dof();
    let start = session::<1>(&fig4, 40, None);
    // In contact with the wall (fig4 reaches it after about a second).
    let contact = session::<1>(&fig4, 1240, None);
    let bye = session::<1>(&fig4, 30, Some(20));
    let start3 = session::<3>(&fig4_3dof, 25, None);

    let device = vec![
        ("session_start".to_owned(), stream(0, &start.to_device, 0..40)),
        ("in_contact".to_owned(), mid_stream(0, ve_hello(1), &contact.to_device, 1200..1240)),
        ("ve_says_bye".to_owned(), {
            let mut s = stream(0, &bye.to_device, 0..30);
            // Then a long silence: the watchdog fades out and the model starts over.
            s.extend(OpWriter::new().wait(0xC4).tick(1).tick(1).finish());
            s
        }),
        ("session_start_3dof".to_owned(), stream(1, &start3.to_device, 0..25)),
    ];
    let environment = vec![
        ("session_start".to_owned(), stream(0, &start.to_ve, 0..40)),
        ("in_contact".to_owned(), mid_stream(0, device_hello(1), &contact.to_ve, 1200..1240)),
        ("session_start_3dof".to_owned(), stream(1, &start3.to_ve, 0..25)),
        ("closed".to_owned(), {
            let mut s = stream(0, &start.to_ve, 0..10);
            s.extend(OpWriter::new().close().tick(1).finish());
            s
        }),
    ];
    let endpoint = vec![
        ("device_states".to_owned(), stream(0, &start.to_ve, 0..40)),
        ("forces".to_owned(), stream(0, &start.to_device, 0..40)),
        ("forces_3dof".to_owned(), stream(2, &start3.to_device, 0..25)),
    ];
    [device, environment, endpoint]
}

/// Two devices and a shared VE of two users: the devices' frames as the VE got them, by
/// peer on one socket (`by_peer`) or by user on their own links.
fn shared_seed(by_peer: bool, ticks: u64) -> Vec<u8> {
    let s = presets::fig4();
    let mut devices: Vec<_> = (0..2u16)
        .map(|i| {
            let device = SimulatedDevice::<1>::new(&s, DeviceSpec::new(MAX_FORCE)).unwrap();
            let config = DeviceNodeConfig {
                session_id: u64::from(i) + 1,
                user: if by_peer { ANY_USER } else { i },
                ..DeviceNodeConfig::from_scenario(&s)
            };
            DeviceNode::new(device, config).unwrap()
        })
        .collect();
    let world = ProbeWorld::<1>::new(&s.environment, s.dt, 2).unwrap();
    let port = EnvironmentNodeConfig {
        session_id: VE_SESSION,
        ..EnvironmentNodeConfig::from_scenario(&s).unwrap()
    };
    let mut ve =
        EnvironmentNode::new(world, EnvironmentNodeConfig { park_silent: true, ..port }).unwrap();
    let route = |i: usize| if by_peer { 0x80 | i as u8 } else { i as u8 };
    let mut w = OpWriter::new();
    let mut to_devices: Vec<Vec<Vec<u8>>> = vec![Vec::new(), Vec::new()];
    for k in 0..ticks {
        for (i, device) in devices.iter_mut().enumerate() {
            for f in std::mem::take(&mut to_devices[i]) {
                device.handle_datagram(ms(k), &f).unwrap();
            }
            device.tick(ms(k)).unwrap();
            while let Some(p) = device.poll_transmit() {
                let f = frame(&p);
                w.raw(route(i), &f);
                if by_peer {
                    ve.handle_datagram(ms(k), PeerId(i as u64), &f).unwrap();
                } else {
                    ve.handle_user_datagram(ms(k), i, &f).unwrap();
                }
            }
        }
        ve.tick(ms(k)).unwrap();
        w.tick(1);
        while let Some((to, p)) = ve.poll_transmit() {
            let user = match to {
                Destination::Seat(u) if by_peer => ve.seat(u).map(|PeerId(p)| p as usize),
                Destination::Seat(u) => Some(u),
                Destination::Peer(PeerId(p)) => Some(p as usize),
            };
            if let Some(u) = user.filter(|&u| u < 2) {
                to_devices[u].push(frame(&p));
            }
        }
    }
    let mut bytes = vec![0];
    bytes.extend(w.finish());
    bytes
}

/// The handshake target's seeds (its modes in the target's docs).
fn handshake_seeds() -> Vec<(String, Vec<u8>)> {
    let responder = StaticKeys::from_private([1; KEY_LEN]).unwrap();
    let initiator = StaticKeys::from_private([2; KEY_LEN]).unwrap();
    let stranger = StaticKeys::from_private([3; KEY_LEN]).unwrap();
    let psk = [7; KEY_LEN];
    let first_message = |local: &StaticKeys, psk: Option<[u8; KEY_LEN]>| {
        let role = Role::Initiator { responder: responder.public };
        let mut c = SecureChannel::new(SecureConfig { local: local.clone(), role, psk }).unwrap();
        c.poll(Duration::ZERO).unwrap();
        c.poll_transmit().unwrap()
    };
    let answer = |init: &[u8]| {
        let role = Role::Responder { authorized: vec![initiator.public] };
        let mut c =
            SecureChannel::new(SecureConfig { local: responder.clone(), role, psk: None }).unwrap();
        c.handle_datagram(Duration::ZERO, init, &mut [0u8; 512]).unwrap();
        c.poll_transmit().unwrap()
    };
    // (mode byte, ops); a datagram op is 0, a length byte and the datagram.
    let datagram = |d: &[u8]| {
        let mut v = vec![0, u8::try_from(d.len()).unwrap()];
        v.extend_from_slice(d);
        v
    };
    let init = first_message(&initiator, None);
    let mut seeds = vec![
        (
            "responder_first_message".to_owned(),
            [vec![0], datagram(&init), vec![2, 3, b'a', b'b', b'c']].concat(),
        ),
        (
            "responder_stranger".to_owned(),
            [vec![0], datagram(&first_message(&stranger, None))].concat(),
        ),
        (
            "responder_psk".to_owned(),
            [vec![0x81], datagram(&first_message(&initiator, Some(psk)))].concat(),
        ),
        (
            "initiator_answer".to_owned(),
            [vec![1], datagram(&answer(&init)), vec![1, 0xC2]].concat(),
        ),
        (
            "initiator_reject".to_owned(),
            [vec![1], datagram(&[4, 1]), vec![1, 0xC1], datagram(&[4, 2])].concat(),
        ),
    ];
    // Mode 2 ops: 7 delivers until the wire is quiet, 5 | side << 3 seals a chunk at a side,
    // 6 replays, 2 alters the next datagram, 4 advances the clock.
    let data = |side: u8, text: &[u8]| {
        let mut v = vec![5 | side << 3, u8::try_from(text.len()).unwrap()];
        v.extend_from_slice(text);
        v
    };
    seeds.push((
        "pair_session".to_owned(),
        [vec![2, 7], data(0, b"device state"), vec![7], data(1, b"force"), vec![7, 6, 3, 4, 0x05]]
            .concat(),
    ));
    seeds.push((
        "pair_attacked".to_owned(),
        [
            vec![0x80, 2 | 8, 17, 1, 7],
            data(0, b"x"),
            vec![2 | 8, 20, 0x40, 7, 4, 0xCA, 7],
            data(0, b"y"),
            vec![6, 1, 7],
        ]
        .concat(),
    ));
    seeds
}

fn scenario_seeds() -> Vec<(String, Vec<u8>)> {
    let mut seeds: Vec<_> = presets::all()
        .iter()
        .map(|s| (s.name.clone(), s.to_toml_string().expect("a preset serialises").into_bytes()))
        .collect();
    // The module docs' example, as a person writes one.
    seeds.push((
        "handwritten".to_owned(),
        br#"name = "my-wall"
duration = 20.0
dt = 0.001
alpha = 1.0
device = { mass = 0.2, friction = 3.0 }
model  = { mass = 0.2, friction = 3.0 }
[operator]
kind = "force"
signal = { kind = "sinusoid", amplitude = 2.0, frequency = 0.1 }
[environment]
coupling = { stiffness = 1000.0, damping = 10.0 }
probe = { mass = 0.02, damping = 0.1 }
walls = [{ position = [0.2], normal = [-1.0], stiffness = 3000.0, damping = 0.0 }]
[delays]
tau1 = { kind = "constant", delay = 1.0 }
tau2 = { kind = "constant", delay = 0.5 }
[baselines]
smith = { delay_estimate = 1.5 }
"#
        .to_vec(),
    ));
    seeds
}

fn write(dir: &Path, target: &str, seeds: &[(String, Vec<u8>)]) {
    let dir = dir.join(target);
    if dir.exists() {
        std::fs::remove_dir_all(&dir).unwrap();
    }
    std::fs::create_dir_all(&dir).unwrap();
    for (name, bytes) in seeds {
        std::fs::write(dir.join(name), bytes).unwrap();
    }
    println!("{}: {} seeds", dir.display(), seeds.len());
}

fn main() {
    let out = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "fuzz/seeds".into()));
    let [device, environment, endpoint] = node_seeds();
    write(&out, "packet_decode", &packet_seeds());
    write(&out, "endpoint", &endpoint);
    write(&out, "device_node", &device);
    write(&out, "environment_node", &environment);
    write(
        &out,
        "shared_node",
        &[
            ("two_peers".to_owned(), shared_seed(true, 25)),
            ("two_links".to_owned(), shared_seed(false, 25)),
        ],
    );
    write(&out, "handshake", &handshake_seeds());
    write(&out, "scenario_toml", &scenario_seeds());
}
