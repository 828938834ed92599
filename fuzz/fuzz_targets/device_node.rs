//! Fuzz target `device_node`: a [`DeviceNode`] (the sans-IO device side: handshake, newest-wins
//! force, plausibility check, watchdog ramp, input and output force limiters, the MMSP device
//! half) driving a simulated fig4 device, fed the op stream of the input
//! (`steadyhand_fuzz` docs): datagrams raw, CRC-repaired or built from fields (as frames, or
//! through `handle_packet` already decoded — the only way a NaN or ∞ force gets in), ticks at
//! a monotone `now` with time jumps across the watchdog timeout, the handshake timer, and a
//! close. The first byte picks 1 or 3 DOF.
//!
//! Asserts the safety contract of the module docs:
//! - every force commanded on the device (checked inside the device, on every
//!   `command_force`, the close's included) is finite with a norm within `max_force`
//!   (relative slack [`FORCE_TOLERANCE`] for the limiter's rounding);
//! - every tick's `force` is that bounded too, its watchdog gain in [0, 1] and its `α F_e`
//!   input finite;
//! - every packet the node queues encodes (finite values, its own dof);
//! - the node fails only as documented: `handle_*` with `Refused` (the VE refused the seat),
//!   `tick` with `Closed` after a close; anything else (a device error, a compensator that
//!   cannot be rebuilt) is a bug.
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use steadyhand_core::{Scenario, Vector};
use steadyhand_fuzz::{
    DEVICE_SESSION, DEVICE_USER, FORCE_TOLERANCE, Input, MAX_FORCE, Op, Ops, repair_crc,
};
use steadyhand_runtime::{
    DeviceError, DeviceNode, DeviceNodeConfig, DeviceReading, DeviceSpec, HapticDevice, NodeError,
    SimulatedDevice,
};
use steadyhand_transport::encode_to_vec;

/// The simulated device, checking every force commanded on it.
struct CheckedDevice<const N: usize>(SimulatedDevice<N>);

fn assert_bounded<const N: usize>(force: &Vector<N>, what: &str) {
    assert!(force.iter().all(|f| f.is_finite()), "{what}: non-finite force {force:?}");
    assert!(
        force.norm() <= MAX_FORCE * (1.0 + FORCE_TOLERANCE),
        "{what}: force {force:?} of norm {} beyond max_force {MAX_FORCE}",
        force.norm()
    );
}

impl<const N: usize> HapticDevice<N> for CheckedDevice<N> {
    fn spec(&self) -> &DeviceSpec {
        self.0.spec()
    }

    fn read(&mut self) -> Result<DeviceReading<N>, DeviceError> {
        self.0.read()
    }

    fn command_force(&mut self, force: &Vector<N>) -> Result<(), DeviceError> {
        assert_bounded(force, "command_force");
        self.0.command_force(force)
    }
}

fn handled(result: Result<(), NodeError>) {
    match result {
        Ok(()) | Err(NodeError::Refused(_)) => {}
        Err(e) => panic!("handle_datagram/handle_packet failed: {e}"),
    }
}

/// A fresh simulated device of `scenario` and the node's configuration.
fn setup<const N: usize>(scenario: &str) -> (SimulatedDevice<N>, DeviceNodeConfig) {
    let scenario = Scenario::preset(scenario).expect("preset");
    let device = SimulatedDevice::<N>::new(&scenario, DeviceSpec::new(MAX_FORCE))
        .expect("the preset's device");
    let config = DeviceNodeConfig {
        session_id: DEVICE_SESSION,
        user: DEVICE_USER,
        ..DeviceNodeConfig::from_scenario(&scenario)
    };
    (device, config)
}

/// The 1- and 3-DOF set-ups, made once (validating a scenario formats strings: slow).
struct Setups {
    one: (SimulatedDevice<1>, DeviceNodeConfig),
    three: (SimulatedDevice<3>, DeviceNodeConfig),
}

fn setups() -> &'static Setups {
    static SETUPS: OnceLock<Setups> = OnceLock::new();
    SETUPS.get_or_init(|| Setups { one: setup("fig4"), three: setup("fig4-3dof") })
}

fn run<const N: usize>(
    (device, config): &(SimulatedDevice<N>, DeviceNodeConfig),
    input: Input<'_>,
) {
    let mut node =
        DeviceNode::new(CheckedDevice(device.clone()), *config).expect("the preset's node");
    let mut closed = false;
    let mut ops = Ops::new(input, N as u8);
    while let Some(op) = ops.next() {
        let now = ops.now();
        match op {
            Op::Tick(_) => match node.tick(now) {
                Ok(tick) => {
                    assert_bounded(&tick.force, "tick.force");
                    assert!((0.0..=1.0).contains(&tick.gain), "gain {}", tick.gain);
                    assert!(tick.f_e_recv.iter().all(|f| f.is_finite()), "{tick:?}");
                }
                Err(NodeError::Closed) if closed => {}
                Err(e) => panic!("tick failed: {e}"),
            },
            Op::Wait(_) => {}
            Op::Raw { bytes, .. } => handled(node.handle_datagram(now, bytes)),
            Op::Repaired { bytes, .. } => {
                let mut frame = bytes.to_vec();
                repair_crc(&mut frame);
                handled(node.handle_datagram(now, &frame));
            }
            Op::Packet { packet, .. } => match encode_to_vec(&packet) {
                Ok(frame) => handled(node.handle_datagram(now, &frame)),
                Err(_) => handled(node.handle_packet(now, packet)),
            },
            Op::Decoded { packet, .. } => handled(node.handle_packet(now, packet)),
            Op::Control(_) => {
                node.handshake(now);
            }
            Op::Close => {
                node.close(now).expect("the simulated device takes the zero force");
                closed = true;
            }
        }
        while let Some(p) = node.poll_transmit() {
            assert_eq!(usize::from(p.dof), N);
            if let Err(e) = encode_to_vec(&p) {
                panic!("the node queued a packet that does not encode ({e}): {p:?}");
            }
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let mut input = Input::new(data);
    if input.u8() & 1 == 0 {
        run(&setups().one, input);
    } else {
        run(&setups().three, input);
    }
});
