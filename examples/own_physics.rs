//! An application with its own device driver and its own physics, on steadyhand's runtime.
//!
//! - The device: `Knob`, a stand-in for a vendor SDK (here a 1-DOF mass-damper the "hand"
//!   pushes with 1 N), implementing [`HapticDevice`].
//! - The physics: `SpringWall`, the app's own 1-DOF world — a probe on a virtual coupling and
//!   a wall at 0.1 m — implementing [`World`]. The VE node gives it the session handling,
//!   plausibility checks, non-finite guard, timestamp echo and smooth playout.
//! - The network: real UDP on 127.0.0.1 with 50 ms of emulated delay each way; each node runs
//!   on its own thread, driven by the runtime's [`Host`] (built on the main thread, then moved:
//!   nodes and hosts are `Send`).
//!
//! Run: `cargo run --release --example own_physics`

use std::ops::ControlFlow;
use std::time::Duration;

use steadyhand::runtime::{
    DeviceError, DeviceNode, DeviceNodeConfig, DeviceReading, DeviceSpec, EnvironmentNode,
    EnvironmentNodeConfig, HapticDevice, Host, LinkSpec, Pacer,
};
use steadyhand::transport::{EmulatorConfig, SecureConfig, StaticKeys};
use steadyhand::{DelayProfile, MassDamper, MassDamperParams, Scenario, Vector, World};

const DT: f64 = 0.001;

/// The app's device driver.
struct Knob {
    spec: DeviceSpec,
    plant: MassDamper<1>,
}

impl HapticDevice<1> for Knob {
    fn spec(&self) -> &DeviceSpec {
        &self.spec
    }

    fn read(&mut self) -> Result<DeviceReading<1>, DeviceError> {
        Ok(DeviceReading { x: self.plant.x, v: self.plant.v, f_h: Some(Vector::<1>::new(1.0)) })
    }

    fn command_force(&mut self, force: &Vector<1>) -> Result<(), DeviceError> {
        // The hand pushes with 1 N; the actuator adds what the node commands.
        self.plant.step(&(Vector::<1>::new(1.0) + force));
        Ok(())
    }
}

/// The app's physics: a probe (mass m) on a spring-damper coupling to x_mr, and a wall.
struct SpringWall {
    x: f64,
    v: f64,
}

impl SpringWall {
    const WALL: f64 = 0.1;
    const K_WALL: f64 = 2000.0;
    const K_C: f64 = 800.0;
    const B_C: f64 = 8.0;
    const MASS: f64 = 0.02;
}

/// One port: the device's probe.
impl World<1> for SpringWall {
    fn ports(&self) -> usize {
        1
    }

    fn step(&mut self, references: &[(Vector<1>, Vector<1>)], f_e: &mut [Vector<1>]) {
        // Semi-implicit Euler; F_e is the coupling's pull on the probe toward x_mr.
        let (x_mr, v_mr) = references[0];
        let f = Self::K_C * (x_mr[0] - self.x) + Self::B_C * (v_mr[0] - self.v);
        let wall = if self.x > Self::WALL { -Self::K_WALL * (self.x - Self::WALL) } else { 0.0 };
        self.v += (f + wall) / Self::MASS * DT;
        self.x += self.v * DT;
        f_e[0] = Vector::<1>::new(f);
    }

    fn place_probe(&mut self, _port: usize, x: &Vector<1>, v: &Vector<1>) {
        self.x = x[0].min(Self::WALL);
        self.v = if x[0] > Self::WALL { v[0].min(0.0) } else { v[0] };
    }

    fn reset_port(&mut self, _port: usize) {
        (self.x, self.v) = (0.0, 0.0);
    }

    fn probe(&self, _port: usize) -> (Vector<1>, Vector<1>) {
        (Vector::<1>::new(self.x), Vector::<1>::new(self.v))
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // The scenario supplies the model (M̂, B̂, α) both halves use; the plant matches it.
    let scenario = Scenario::preset("fig4")?;
    let delayed = |s: f64| EmulatorConfig {
        delay: DelayProfile::constant(s).expect("a valid delay"),
        ..EmulatorConfig::default()
    };
    let (ve_addr, device_addr) = ("127.0.0.1:7810".parse()?, "127.0.0.1:7811".parse()?);

    let ve_node = EnvironmentNode::new(
        SpringWall { x: 0.0, v: 0.0 },
        EnvironmentNodeConfig::from_scenario(&scenario)?,
    )?;
    // Each end's static key pair (an app would read them with `steadyhand::transport::keys`):
    // the VE lets in this device's key, the device talks to this VE's.
    let (ve_keys, device_keys) = (StaticKeys::generate()?, StaticKeys::generate()?);
    let ve_security = SecureConfig::responder(ve_keys.clone(), vec![device_keys.public]);
    let device_security = SecureConfig::initiator(device_keys, ve_keys.public);
    let mut ve = Host::new(
        ve_node,
        LinkSpec::udp(ve_addr, device_addr, ve_security).with_emulator(delayed(0.05)),
    )?;

    let knob = Knob {
        spec: DeviceSpec::new(10.0),
        plant: MassDamper::new(MassDamperParams::new(0.2, 3.0)?, DT)?,
    };
    let device_node = DeviceNode::new(knob, DeviceNodeConfig::from_scenario(&scenario))?;
    let mut device = Host::new(
        device_node,
        LinkSpec::udp(device_addr, ve_addr, device_security).with_emulator(delayed(0.05)),
    )?;

    type Failure = Box<dyn std::error::Error + Send + Sync>;
    let ve_thread = std::thread::spawn(move || -> Result<f64, Failure> {
        let mut peak = 0.0f64;
        ve.run(Pacer::new(1000.0)?, Some(Duration::from_secs(8)), None, |host, ticks| {
            // (One user: the VE's tick of its one seat.)
            peak = peak.max(ticks[0].f_e[0].abs());
            let left = host.node().peers_left();
            if left { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
        })?;
        let end = ve.elapsed();
        ve.finish(end)?; // Byes sent and drained, recording closed
        Ok(peak)
    });

    device.wait_for_peer(Duration::from_secs(5), None)?;
    let mut last = None;
    device.run(Pacer::new(1000.0)?, Some(Duration::from_secs(3)), None, |_, tick| {
        last = Some(*tick);
        ControlFlow::Continue(())
    })?;
    let end = device.elapsed();
    let report = device.finish(end)?;
    let ve_peak =
        ve_thread.join().map_err(|_| "the VE thread panicked")?.map_err(|e| e.to_string())?;
    let last = last.ok_or("no tick ran")?;
    println!(
        "device at x_m = {:.4} m pressing the app's wall at 0.1 m with {:.3} N (hand: 1 N); \
         VE peak F_e {ve_peak:.3} N; {} packets sent, {} received",
        last.x_m[0],
        -last.force[0],
        report.endpoint[0].packets_sent,
        report.endpoint[0].frames_received
    );
    Ok(())
}
