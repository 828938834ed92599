//! The VE half at the transport level: an app that keeps its own loop and its own physics
//! and uses only the MMSP VE half and an [`Endpoint`] (packets, checks, newest wins) over
//! real UDP, against a steadyhand device node.
//!
//! - The app's physics: a 1-DOF spring wall at 0.15 m computed straight from the reference
//!   x_mr (F_e = K (x_mr − wall) inside, 0 outside) — no probe, no `World`.
//! - The app's loop: every millisecond it polls the endpoint, feeds the VE half the newest
//!   device sample *held* by the endpoint (`latest_device_state`: ticks without a packet keep
//!   the last one, which is what the half expects), computes F_e, and sends it back echoing
//!   the device's timestamp.
//! - The device: a simulated fig4 device node on the runtime's host, in a thread, 20 ms of
//!   emulated delay each way.
//! - Both ends authenticate: the app's endpoint reads through a [`SecureLink`] that answers
//!   only the device's key, so nothing but that device can reach the app's physics.
//!
//! Run: `cargo run --release --example ve_over_endpoint`

use std::ops::ControlFlow;
use std::time::{Duration, Instant};

use steadyhand::runtime::{
    DeviceNode, DeviceNodeConfig, DeviceSpec, Host, LinkSpec, Pacer, SimulatedDevice,
};
use steadyhand::transport::{
    Body, EmulatorConfig, Endpoint, EnvironmentForce, Packet, SecureChannel, SecureConfig,
    SecureLink, StaticKeys, UdpLink,
};
use steadyhand::{
    BackwardSample, DelayProfile, EnvironmentHalf, MmspEnvironmentHalf, Scenario, Vector,
};

const WALL: f64 = 0.15;
const STIFFNESS: f64 = 400.0;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let scenario = Scenario::preset("fig4")?;
    let (ve_addr, device_addr) = ("127.0.0.1:7820".parse()?, "127.0.0.1:7821".parse()?);

    // The device: a node on the runtime's host, as `steadyhand device` runs it.
    let device = SimulatedDevice::<1>::new(&scenario, DeviceSpec::new(10.0))?;
    let node = DeviceNode::new(device, DeviceNodeConfig::from_scenario(&scenario))?;
    let emulator =
        EmulatorConfig { delay: DelayProfile::constant(0.02)?, ..EmulatorConfig::default() };
    let (ve_keys, device_keys) = (StaticKeys::generate()?, StaticKeys::generate()?);
    let security = SecureConfig::initiator(device_keys.clone(), ve_keys.public);
    let mut host =
        Host::new(node, LinkSpec::udp(device_addr, ve_addr, security).with_emulator(emulator))?;
    let device_thread = std::thread::spawn(move || -> Result<f64, String> {
        host.wait_for_peer(Duration::from_secs(5), None).map_err(|e| e.to_string())?;
        let mut x_m = 0.0;
        let pacer = Pacer::new(1000.0).map_err(|e| e.to_string())?;
        host.run(pacer, Some(Duration::from_secs(4)), None, |_, tick| {
            x_m = tick.x_m[0];
            ControlFlow::Continue(())
        })
        .map_err(|e| e.to_string())?;
        let end = host.elapsed();
        host.finish(end).map_err(|e| e.to_string())?;
        Ok(x_m)
    });

    // The app's VE: its own loop over an Endpoint.
    let channel = SecureChannel::new(SecureConfig::responder(ve_keys, vec![device_keys.public]))?;
    let link = SecureLink::new(UdpLink::bind(ve_addr, device_addr)?, channel);
    let mut endpoint = Endpoint::new(Box::new(link), 1)?;
    let mut half = MmspEnvironmentHalf::<1>::new(&scenario.compensator_params(), scenario.dt)?;
    let start = Instant::now();
    let ns = |t: Duration| u64::try_from(t.as_nanos()).unwrap_or(u64::MAX);
    // The device node says Hello until the VE answers with one, and only then starts its
    // loop; it repeats its Hello while it hears none (the answer may be lost, or, here, not
    // sendable until the handshake is done), so answer every Hello.
    let hello = Packet { dof: 1, sequence: 0, sent_ns: 0, echo_ns: 0, body: Body::hello(42, 1e3) };
    let (mut sequence, mut peak) = (0u64, 0.0f64);
    while start.elapsed() < Duration::from_secs(8) {
        endpoint.poll()?;
        match endpoint.pop_control().map(|p| p.body) {
            Some(Body::Hello { .. }) => endpoint.send_packet(&hello)?,
            Some(Body::Bye { .. }) => break,
            _ => {}
        }
        let latest = endpoint.latest_device_state::<1>();
        if latest.get().is_some() {
            let (x_mr, _v_mr) = half.reference(&latest);
            let f_e = Vector::<1>::new(STIFFNESS * (x_mr[0] - WALL).max(0.0));
            peak = peak.max(f_e[0]);
            let reply: BackwardSample<1> = half.feedback(&f_e);
            sequence += 1;
            endpoint.send_packet(&Packet {
                dof: 1,
                sequence,
                sent_ns: ns(start.elapsed()),
                echo_ns: endpoint.peer_sent_ns().unwrap_or(0),
                body: Body::EnvironmentForce(EnvironmentForce::from(&reply)),
            })?;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let x_m = device_thread.join().map_err(|_| "the device thread panicked")??;
    println!(
        "device at x_m = {x_m:.4} m against the app's spring wall at {WALL} m; peak F_e \
         {peak:.3} N; {} packets from the device, {} dropped undecodable",
        endpoint.stats().state.accepted,
        endpoint.stats().decode_errors.total()
    );
    Ok(())
}
