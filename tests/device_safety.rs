//! Every force the device node commands is finite and within the device's limit, whatever
//! the peer sends (datagrams handed to the sans-IO node directly, on a manual clock): NaN/Inf (rejected by the decoder), implausibly huge values (rejected by
//! the node), and extreme but plausible values (clamped).

use std::time::Duration;

use steadyhand::runtime::{
    DeviceNode, DeviceNodeConfig, DeviceSpec, SimulatedDevice, WatchdogConfig,
};
use steadyhand::transport::{Body, EnvironmentForce, Packet, encode_to_vec};
use steadyhand::{CompensatorKind, MAX_DOF, Scenario};

const MAX_FORCE: f64 = 10.0;

fn node(kind: CompensatorKind) -> DeviceNode<1, SimulatedDevice<1>> {
    node_with(kind, WatchdogConfig { timeout: Duration::from_millis(50), ramp: Duration::ZERO })
}

fn node_with(kind: CompensatorKind, watchdog: WatchdogConfig) -> DeviceNode<1, SimulatedDevice<1>> {
    let scenario = Scenario::preset("fig4").unwrap();
    let device = SimulatedDevice::<1>::new(&scenario, DeviceSpec::new(MAX_FORCE)).unwrap();
    let config = DeviceNodeConfig {
        compensator: kind,
        session_id: 7,
        watchdog,
        ..DeviceNodeConfig::from_scenario(&scenario)
    };
    DeviceNode::new(device, config).unwrap()
}

fn ms(k: u64) -> Duration {
    Duration::from_millis(k)
}

fn force_frame(seq: u64, f: f64) -> Vec<u8> {
    let mut force = [0.0; MAX_DOF];
    force[0] = f;
    encode_to_vec(&Packet {
        dof: 1,
        sequence: seq,
        sent_ns: seq,
        echo_ns: 0,
        body: Body::EnvironmentForce(EnvironmentForce { f: force, energy: 0.0 }),
    })
    .unwrap()
}

/// A well-formed frame whose force is `bits` (NaN, ±Inf), with a correct checksum: only the
/// decoder's finiteness check can stop it.
fn poisoned_frame(seq: u64, value: f64) -> Vec<u8> {
    let mut frame = force_frame(seq, 1.0);
    let header = steadyhand::transport::packet::HEADER_LEN;
    frame[header..header + 8].copy_from_slice(&value.to_le_bytes());
    let body_end = frame.len() - 4;
    let crc = crc32c::crc32c(&frame[..body_end]);
    frame[body_end..].copy_from_slice(&crc.to_le_bytes());
    frame
}

#[test]
fn hostile_and_extreme_forces_never_leave_the_node_unbounded() {
    for kind in [CompensatorKind::Mmsp, CompensatorKind::None] {
        let mut node = node(kind);
        let mut seq = 0;
        let mut clamped_ticks = 0;
        for k in 0..20_000u64 {
            seq += 1;
            let frame = match k % 7 {
                0 => poisoned_frame(seq, f64::NAN),
                1 => poisoned_frame(seq, f64::INFINITY),
                2 => force_frame(seq, 1e12), // implausible: rejected
                3 => force_frame(seq, if k % 2 == 0 { 900.0 } else { -900.0 }), // clamped
                4 => vec![0xAB; (k % 90) as usize], // garbage
                5 => force_frame(seq, f64::MAX / 2.0), // implausible: rejected
                _ => force_frame(seq, 3.0),  // ordinary
            };
            let now = Duration::from_millis(k);
            node.handle_datagram(now, &frame).unwrap();
            let tick = node.tick(now).unwrap();
            let f = tick.force[0];
            assert!(f.is_finite(), "{kind}: tick {k} commanded {f}");
            assert!(f.abs() <= MAX_FORCE + 1e-12, "{kind}: tick {k} commanded {f} N");
            assert!(tick.x_h.iter().all(|x| x.is_finite()));
            if f.abs() >= MAX_FORCE - 1e-9 {
                clamped_ticks += 1;
            }
        }
        let stats = node.stats();
        let decode = node.endpoint_stats().decode_errors;
        assert!(decode.non_finite >= 2 * 20_000 / 7 - 2, "{kind}: {decode:?}");
        assert!(stats.forces_rejected >= 2 * 20_000 / 7 - 2, "{kind}: {stats:?}");
        assert!(stats.forces_clamped > 0 && clamped_ticks > 1000, "{kind}: {stats:?}");
        assert!(decode.malformed() > 0);
    }
}

#[test]
fn the_mmsp_model_integrates_exactly_the_force_the_device_felt() {
    // A clamped force must be clamped for the model too, or x_h = x_m + x_c stops
    // cancelling F_e (eq. 4): compare the x_h stream under a clamped push with free space.
    let mut pushed = node(CompensatorKind::Mmsp);
    let mut free = node(CompensatorKind::Mmsp);
    for k in 0..3000u64 {
        let now = Duration::from_millis(k);
        if k % 10 == 0 {
            pushed.handle_datagram(now, &force_frame(k + 1, 500.0)).unwrap();
        }
        let a = pushed.tick(now).unwrap();
        let b = free.tick(now).unwrap();
        assert!((a.x_h[0] - b.x_h[0]).abs() < 1e-12, "x_h diverged at tick {k}");
        assert!(a.force[0].abs() <= MAX_FORCE);
        if k > 100 {
            assert!((a.x_m[0] - b.x_m[0]).abs() > 0.0, "the push moved the device");
        }
    }
}

#[test]
fn a_silent_ve_fades_the_force_out_along_the_watchdog_ramp() {
    // 5 N from the VE every tick for 0.5 s, then silence: the force holds for the timeout,
    // then falls linearly to zero over the ramp — never a step — and rises the same way when
    // the VE is heard again.
    let watchdog = WatchdogConfig { timeout: ms(100), ramp: ms(200) };
    let mut node = node_with(CompensatorKind::Mmsp, watchdog);
    let mut forces = Vec::new();
    for k in 0..1500u64 {
        if !(500..1200).contains(&k) {
            node.handle_datagram(ms(k), &force_frame(k + 1, 5.0)).unwrap();
        }
        forces.push(node.tick(ms(k)).unwrap().force[0]);
    }
    let per_tick = 5.0 / 200.0;
    for (k, w) in forces.windows(2).enumerate() {
        assert!((w[1] - w[0]).abs() <= per_tick + 1e-12, "a step of {} N at tick {k}", w[1] - w[0]);
    }
    assert!((forces[300] + 5.0).abs() < 1e-12, "full force while packets arrive");
    assert!((forces[599] + 5.0).abs() < 1e-12, "held through the timeout");
    assert!((forces[700] - (-5.0 + 5.0 * 100.0 / 200.0)).abs() < 0.03, "halfway down");
    assert!(forces[800..1200].iter().all(|f| *f == 0.0), "zero once the ramp is over");
    assert!(forces[1250] < -1.0 && forces[1250] > -1.4, "ramping up again: {}", forces[1250]);
    assert_eq!(node.stats().link_events, 3, "waiting → connected → lost → connected");
}

fn control(body: Body) -> Vec<u8> {
    encode_to_vec(&Packet { dof: 1, sequence: 0, sent_ns: 0, echo_ns: 0, body }).unwrap()
}

#[test]
fn a_force_that_arrives_after_the_ves_bye_does_not_revive_the_link() {
    // With jitter, the VE's Byes can overtake its last EnvironmentForce.
    let mut node =
        node_with(CompensatorKind::Mmsp, WatchdogConfig { timeout: ms(100), ramp: ms(200) });
    node.handle_datagram(ms(0), &control(Body::hello(5, 1000.0))).unwrap();
    for k in 0..400u64 {
        node.handle_datagram(ms(k), &force_frame(k + 1, 3.0)).unwrap();
        node.tick(ms(k)).unwrap();
    }
    node.handle_datagram(ms(400), &control(Body::Bye { session_id: 5 })).unwrap();
    assert!(node.peer_left());
    let received = node.stats().forces_received;
    let mut last = node.tick(ms(400)).unwrap().force[0];
    for k in 401..800u64 {
        if k < 420 {
            // Stragglers of the closed session.
            node.handle_datagram(ms(k), &force_frame(k + 1, 3.0)).unwrap();
        }
        let tick = node.tick(ms(k)).unwrap();
        assert!((tick.force[0] - last).abs() <= 3.0 / 200.0 + 1e-9, "tick {k}: a step, not a fade");
        last = tick.force[0];
        if k >= 600 {
            assert_eq!(tick.force[0], 0.0, "tick {k}: the closed session still pushes");
            assert_eq!(tick.link, steadyhand::runtime::LinkState::Lost);
        }
    }
    assert_eq!(node.stats().forces_received, received, "stragglers were not taken");
}
