//! The sans-IO VE node, driven datagram by datagram on a manual clock.

use std::time::Duration;

use steadyhand::runtime::{EnvironmentNode, EnvironmentNodeConfig};
use steadyhand::transport::{Body, DeviceState, Packet, encode_to_vec};
use steadyhand::{Scenario, VirtualEnvironment, World};

fn frame(seq: u64, body: Body) -> Vec<u8> {
    encode_to_vec(&Packet { dof: 1, sequence: seq, sent_ns: seq, echo_ns: 0, body }).unwrap()
}

fn state(seq: u64, x: f64, v: f64) -> Vec<u8> {
    let mut s = DeviceState::default();
    s.x[0] = x;
    s.v[0] = v;
    frame(seq, Body::DeviceState(s))
}

fn node() -> EnvironmentNode<1> {
    let scenario = Scenario::preset("fig4").unwrap();
    let config = EnvironmentNodeConfig {
        session_id: 11,
        ..EnvironmentNodeConfig::from_scenario(&scenario).unwrap()
    };
    let world = VirtualEnvironment::new(&scenario.environment, scenario.dt).unwrap();
    EnvironmentNode::new(world, config).unwrap()
}

fn hello(seq: u64, session_id: u64) -> Vec<u8> {
    frame(seq, Body::hello(session_id, 1000.0))
}

fn ms(k: u64) -> Duration {
    Duration::from_millis(k)
}

#[test]
fn a_session_ending_mid_contact_does_not_kick_the_probe() {
    let mut ve = node();
    ve.handle_user_datagram(ms(0), 0, &hello(1, 5)).unwrap();
    // The device's free motion x_h runs far past the wall at 0.2 m, as it does under MMSP.
    let mut seq = 1;
    let mut peak: f64 = 0.0;
    for k in 0..3000u64 {
        seq += 1;
        let x_h = (k as f64 * 0.0003).min(0.7);
        ve.handle_user_datagram(ms(k), 0, &state(seq, x_h, 0.3)).unwrap();
        if k == 2999 {
            // The last state and the Bye arrive together.
            ve.handle_user_datagram(ms(k), 0, &frame(seq + 1, Body::Bye { session_id: 5 }))
                .unwrap();
        }
        let tick = ve.tick(ms(k)).unwrap()[0];
        peak = peak.max(tick.f_e[0].abs());
        if k == 2999 {
            assert!(!tick.active, "the ended session's last state is not a new session");
        }
    }
    assert!(ve.peers_left());
    assert!(peak < 50.0, "F_e peaked at {peak} N");
    // A late state of the ended session starts nothing.
    ve.handle_user_datagram(ms(3000), 0, &state(seq + 2, 0.7, 0.3)).unwrap();
    assert!(!ve.tick(ms(3000)).unwrap()[0].active);
}

#[test]
fn a_new_session_inside_the_wall_starts_on_the_surface_with_a_relaxed_coupling() {
    // MMSP rebases its model copy x_s so that x_mr starts on the probe: the force rises from
    // zero instead of starting at K_c times the penetration (what a restarted VE would
    // otherwise throw at a user pressing on the wall).
    let mut ve = node();
    ve.handle_user_datagram(ms(0), 0, &hello(1, 9)).unwrap();
    ve.handle_user_datagram(ms(0), 0, &state(2, 0.5, 0.0)).unwrap();
    let tick = ve.tick(ms(0)).unwrap()[0];
    assert!(tick.active);
    assert!((tick.x_e[0] - 0.2).abs() < 1e-3, "probe on the surface, at {}", tick.x_e[0]);
    assert!(tick.f_e[0].abs() < 1e-9, "coupling relaxed, F_e = {}", tick.f_e[0]);
    assert!((tick.x_mr[0] - 0.2).abs() < 1e-9, "x_mr on the probe: {}", tick.x_mr[0]);
    // The device's free motion then moves 1 cm further in at 5 cm/s: by eq. (8) the VE sees
    // the model (M̂, B̂) pushed by the force that motion takes, about B̂ · 0.05 m/s = 0.15 N,
    // and F_e settles there smoothly, with no kick on the way.
    let (mut last, mut peak) = (0.0, 0.0f64);
    for k in 1..200u64 {
        ve.handle_user_datagram(ms(k), 0, &state(2 + k, 0.5 + 0.05 * k as f64 * 1e-3, 0.05))
            .unwrap();
        last = ve.tick(ms(k)).unwrap()[0].f_e[0];
        peak = peak.max(last.abs());
    }
    assert!(last > 0.1 && last < 0.2, "F_e = {last}");
    // (The first ticks see the velocity step from 0 to 5 cm/s through B_c: 0.5 N.)
    assert!(peak < 1.0, "F_e peaked at {peak}");

    // A half that cannot rebase (no compensation) keeps the stretched coupling: a real
    // contact force K_c · 0.3 m, not the wall flinging a buried probe out.
    let scenario = Scenario::preset("fig4").unwrap();
    let config = EnvironmentNodeConfig {
        compensator: steadyhand::CompensatorKind::None,
        ..EnvironmentNodeConfig::from_scenario(&scenario).unwrap()
    };
    let world = VirtualEnvironment::new(&scenario.environment, scenario.dt).unwrap();
    let mut plain = EnvironmentNode::<1>::new(world, config).unwrap();
    plain.handle_user_datagram(ms(0), 0, &hello(1, 9)).unwrap();
    plain.handle_user_datagram(ms(0), 0, &state(2, 0.5, 0.0)).unwrap();
    let tick = plain.tick(ms(0)).unwrap()[0];
    assert!(tick.x_e[0] > 0.2 && tick.x_e[0] < 0.21, "probe at {}", tick.x_e[0]);
    assert!(tick.f_e[0] > 200.0 && tick.f_e[0] < 1000.0 * 0.31, "{}", tick.f_e[0]);
}

/// A VE node without compensation, so x_mr is exactly the sample the playout fed it.
fn playout_node(smooth: bool) -> EnvironmentNode<1> {
    let scenario = Scenario::preset("fig4").unwrap();
    let config = EnvironmentNodeConfig {
        compensator: steadyhand::CompensatorKind::None,
        smooth_playout: smooth,
        ..EnvironmentNodeConfig::from_scenario(&scenario).unwrap()
    };
    let world = VirtualEnvironment::new(&scenario.environment, scenario.dt).unwrap();
    EnvironmentNode::new(world, config).unwrap()
}

/// Feeds a device moving at 0.1 m/s (sample s at x = 0.1 · s · dt), `arrivals[k % len]`
/// samples before tick k; returns x_mr per tick.
fn play(smooth: bool, arrivals: &[u64], ticks: u64) -> Vec<f64> {
    let mut ve = playout_node(smooth);
    ve.handle_user_datagram(ms(0), 0, &hello(1, 3)).unwrap();
    let mut seq = 1;
    let mut out = Vec::new();
    for k in 0..ticks {
        for _ in 0..arrivals[(k as usize) % arrivals.len()] {
            seq += 1;
            ve.handle_user_datagram(ms(k), 0, &state(seq, 0.1 * seq as f64 * 1e-3, 0.1)).unwrap();
        }
        out.push(ve.tick(ms(k)).unwrap()[0].x_mr[0]);
    }
    out
}

#[test]
fn playout_uses_one_sample_per_tick_as_it_is() {
    for smooth in [true, false] {
        let x = play(smooth, &[1], 300);
        for (k, x) in x.iter().enumerate() {
            let expected = 0.1 * (k as f64 + 2.0) * 1e-3;
            assert!((x - expected).abs() < 1e-15, "smooth {smooth}: tick {k}: {x} vs {expected}");
        }
    }
}

#[test]
fn playout_smooths_two_samples_then_none() {
    // Without smoothing the reference stands still one tick and jumps two the next.
    let raw = play(false, &[2, 0], 400);
    let step = 0.1e-3;
    let raw_steps: Vec<f64> = raw.windows(2).map(|w| w[1] - w[0]).collect();
    assert!(raw_steps[100..].iter().all(|d| d.abs() < 1e-12 || (d - 2.0 * step).abs() < 1e-12));
    // With it, every tick moves the reference by about one sample's worth.
    let smooth = play(true, &[2, 0], 400);
    let worst = smooth.windows(2).skip(100).map(|w| (w[1] - w[0] - step).abs()).fold(0.0, f64::max);
    assert!(worst < 0.15 * step, "largest deviation {worst} of a {step} step");
}

#[test]
fn playout_extrapolates_a_silent_link_then_holds() {
    // Samples for 100 ticks, then silence: the reference keeps moving along ẋ_h for
    // MAX_HOLD_TICKS ticks and then stands still (no runaway on a dead link).
    let mut arrivals = vec![1u64; 100];
    arrivals.extend([0; 200]);
    let x = play(true, &arrivals, 300);
    let last_sample = 0.1 * 101.0 * 1e-3;
    let hold = steadyhand::runtime::environment_node::MAX_HOLD_TICKS;
    let held = last_sample + 0.1 * hold * 1e-3;
    assert!((x[99] - last_sample).abs() < 1e-15);
    assert!((x[110] - (last_sample + 0.1 * 11.0 * 1e-3)).abs() < 1e-12, "extrapolated");
    assert!(x[150..].iter().all(|v| (v - held).abs() < 1e-12), "held at {held}: {}", x[150]);
}

#[test]
fn a_device_restart_resets_the_session() {
    let mut ve = node();
    ve.handle_user_datagram(ms(0), 0, &hello(1, 21)).unwrap();
    for k in 0..500u64 {
        ve.handle_user_datagram(ms(k), 0, &state(k + 2, 0.25, 0.0)).unwrap();
        ve.tick(ms(k)).unwrap();
        while ve.poll_transmit().is_some() {}
    }
    assert!(ve.world().x_e[0] > 0.19, "in contact");
    // A Hello of another session while the device still speaks is a stray: ignored.
    ve.handle_user_datagram(ms(500), 0, &hello(1, 22)).unwrap();
    assert!(ve.poll_transmit().is_none(), "no answer to a stray Hello");
    assert_eq!(ve.stats(0).unwrap().peer_joins, 1);
    // The device restarts: silent for the takeover time, then a new session id, sequence
    // numbers from 1 again, in free space.
    let back = 499 + steadyhand::runtime::connection::TAKEOVER_SILENCE.as_millis() as u64;
    ve.handle_user_datagram(ms(back), 0, &hello(1, 22)).unwrap();
    // The new device is answered at once, before anything else is sent.
    assert!(matches!(
        ve.poll_transmit().map(|(_, p)| p.body),
        Some(Body::Hello { session_id: 11, .. })
    ));
    ve.handle_user_datagram(ms(back), 0, &state(2, 0.05, 0.0)).unwrap();
    let tick = ve.tick(ms(back)).unwrap()[0];
    assert!(tick.active && (tick.x_e[0] - 0.05).abs() < 1e-3, "fresh probe at {}", tick.x_e[0]);
    assert!(tick.f_e[0].abs() < 1e-6, "the old contact is gone: {}", tick.f_e[0]);
    let stats = ve.stats(0).unwrap();
    assert_eq!(stats.peer_joins, 2);
    assert_eq!(
        ve.endpoint_stats(0).unwrap().state.stale,
        0,
        "the new numbering was not judged stale"
    );
    // The tick's reply is a force, echoing the new device's timestamp.
    let (_, reply) = ve.poll_transmit().expect("a reply");
    assert!(matches!(reply.body, Body::EnvironmentForce(_)) && reply.echo_ns == 2);
}

#[test]
fn a_state_with_an_implausible_hand_estimate_is_dropped_and_counted() {
    // A hand estimate travels with each DeviceState (operator-aware MMSP online); one beyond
    // any hand (1e300 N/m) or negative is refused like an implausible position, not clamped
    // into the VE's model copy.
    use steadyhand::analysis::HandImpedance;
    let with_hand = |seq: u64, stiffness: f64, damping: f64| {
        let mut s = DeviceState::default();
        s.x[0] = 0.01;
        s.hand = Some(HandImpedance { stiffness, damping });
        frame(seq, Body::DeviceState(s))
    };
    let mut ve = node();
    ve.handle_user_datagram(ms(0), 0, &hello(1, 5)).unwrap();
    ve.handle_user_datagram(ms(1), 0, &with_hand(2, 800.0, 4.0)).unwrap();
    ve.handle_user_datagram(ms(2), 0, &with_hand(3, 1e300, 4.0)).unwrap();
    ve.handle_user_datagram(ms(3), 0, &with_hand(4, 800.0, 1e9)).unwrap();
    let stats = ve.stats(0).unwrap();
    assert_eq!((stats.states_received, stats.states_rejected), (1, 2), "{stats:?}");
}

/// The EnvironmentForces the node has queued, in order.
fn forces_sent(ve: &mut EnvironmentNode<1>) -> Vec<(u64, f64)> {
    std::iter::from_fn(|| ve.poll_transmit())
        .filter_map(|(_, p)| match p.body {
            Body::EnvironmentForce(f) => Some((p.sequence, f.f[0])),
            _ => None,
        })
        .collect()
}

#[test]
fn a_repeated_reply_is_the_last_force_in_a_new_packet_and_steps_nothing() {
    let mut ve = node();
    ve.handle_user_datagram(ms(0), 0, &hello(1, 5)).unwrap();
    assert!(!ve.repeat_reply(ms(0), 0), "nothing to repeat before the first active tick");
    // The device presses into the wall (at 0.2 m): F_e is not zero.
    let mut last = 0.0;
    for k in 0..200u64 {
        ve.handle_user_datagram(ms(k), 0, &state(k + 2, 0.19 + k as f64 * 1e-4, 0.1)).unwrap();
        last = ve.tick(ms(k)).unwrap()[0].f_e[0];
    }
    assert!(last.abs() > 1e-3, "F_e = {last}");
    let sent = forces_sent(&mut ve);
    let (seq, f) = *sent.last().unwrap();
    assert_eq!(f, last);
    let (steps, probe) = (ve.stats(0).unwrap().steps, ve.world().probe(0));
    // A state the world was already stepped for: answered, without a step.
    ve.handle_user_datagram(ms(200), 0, &state(300, 0.25, 0.1)).unwrap();
    assert!(ve.repeat_reply(ms(200), 0));
    let again = forces_sent(&mut ve);
    assert_eq!(again.len(), 1);
    assert!(again[0].0 > seq, "a packet of its own: {again:?} after {seq}");
    assert_eq!(again[0].1, last, "the same F_e");
    assert_eq!(
        (ve.stats(0).unwrap().steps, ve.world().probe(0)),
        (steps, probe),
        "the world did not move"
    );
    assert_eq!(ve.stats(0).unwrap().replies_repeated, 1);
    // Once closed, nothing more.
    ve.close(ms(201));
    assert!(!ve.repeat_reply(ms(201), 0));
    assert_eq!(ve.stats(0).unwrap().replies_repeated, 1);
}
