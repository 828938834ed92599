//! K users in one world: the single-user simulator is the K = 1 case bit for bit, and each
//! user's side of the loop is theirs alone (the matched-model invariant per user).

use steadyhand_core::delay::DelayProfile;
use steadyhand_core::{
    CompensatorKind, Metrics, ProbeWorld, Scenario, SharedSimulator, Trace, VirtualEnvironment,
    World, simulate,
};

fn run(scenarios: &[Scenario], kinds: &[CompensatorKind]) -> Vec<Trace> {
    let s = &scenarios[0];
    let world = ProbeWorld::<1>::new(&s.environment, s.dt, scenarios.len()).unwrap();
    let sim = SharedSimulator::from_scenarios(scenarios, kinds, world).unwrap();
    sim.run(s.steps(), &s.environment.walls)
}

fn fig4(seconds: f64) -> Scenario {
    let mut s = Scenario::preset("fig4").unwrap();
    s.duration = seconds;
    s
}

fn assert_same(a: &Trace, b: &Trace, what: &str) {
    for (name, x, y) in [
        ("x_h", &a.x_h, &b.x_h),
        ("x_m", &a.x_m, &b.x_m),
        ("x_mr", &a.x_mr, &b.x_mr),
        ("x_e", &a.x_e, &b.x_e),
        ("f_e", &a.f_e, &b.f_e),
        ("f_e_recv", &a.f_e_recv, &b.f_e_recv),
        ("tau2", &a.tau2, &b.tau2),
    ] {
        assert_eq!(x.len(), y.len(), "{what}: {name} lengths");
        let i = x.iter().zip(y.iter()).position(|(p, q)| p.to_bits() != q.to_bits());
        assert!(i.is_none(), "{what}: {name} differs at step {}", i.unwrap_or(0));
    }
}

#[test]
fn one_user_is_the_single_user_simulator_bit_for_bit() {
    for kind in CompensatorKind::ALL {
        let s = fig4(8.0);
        let shared = run(std::slice::from_ref(&s), &[kind]);
        assert_same(&shared[0], &simulate(&s, kind).unwrap(), kind.name());
    }
}

#[test]
fn three_users_with_their_own_delays_each_get_their_own_loop() {
    // Three users on the fig4 walls: different delays (one time-varying), a lighter device
    // with its matched model, and an operator twice as strong. Each user's loop in the
    // shared world is that user's single-user loop: nothing leaks between the ports.
    let mut a = fig4(12.0);
    a.delays.tau1 = DelayProfile::constant(0.05).unwrap();
    a.delays.tau2 = DelayProfile::constant(0.02).unwrap();
    let mut b = Scenario::preset("fig5-both").unwrap();
    b.duration = 12.0;
    let mut c = fig4(12.0);
    c.device.mass = 0.1;
    c.model.mass = 0.1;
    if let steadyhand_core::OperatorConfig::Force {
        signal: steadyhand_core::Signal::Sinusoid { amplitude, .. },
        ..
    } = &mut c.operator
    {
        *amplitude = 2.0;
    }
    let users = [a, b, c];
    let kinds = [CompensatorKind::Mmsp; 3];
    let shared = run(&users, &kinds);
    for (i, s) in users.iter().enumerate() {
        let alone = simulate(s, CompensatorKind::Mmsp).unwrap();
        assert_same(&shared[i], &alone, &format!("user {i}"));
        assert!(Metrics::of(&shared[i]).bounded, "user {i} bounded");
        assert!(shared[i].f_e.iter().any(|f| *f > 1.0), "user {i} touched the wall");
    }
    // And they did not all do the same thing.
    assert!(shared[0].x_m.iter().zip(&shared[2].x_m).any(|(p, q)| (p - q).abs() > 0.01));
}

#[test]
fn without_compensation_a_delayed_user_is_unbounded_in_the_shared_world_too() {
    let users = [fig4(20.0), fig4(20.0)];
    let shared = run(&users, &[CompensatorKind::Mmsp, CompensatorKind::None]);
    assert!(Metrics::of(&shared[0]).bounded, "the MMSP user");
    assert!(!Metrics::of(&shared[1]).bounded, "the uncompensated user");
}

#[test]
fn a_world_must_have_one_port_per_user_and_users_one_step() {
    let s = fig4(1.0);
    let kinds = [CompensatorKind::Mmsp; 2];
    let one_port = ProbeWorld::<1>::new(&s.environment, s.dt, 1).unwrap();
    let err = SharedSimulator::from_scenarios(&[s.clone(), s.clone()], &kinds, one_port)
        .err()
        .expect("two users, one port");
    assert!(err.to_string().contains("2 users but the world has 1 ports"), "{err}");

    let mut fast = s.clone();
    fast.dt = 0.0005;
    let two = ProbeWorld::<1>::new(&s.environment, s.dt, 2).unwrap();
    let err = SharedSimulator::from_scenarios(&[s.clone(), fast], &kinds, two).err().unwrap();
    assert!(err.to_string().contains("users[1].dt"), "{err}");

    assert!(ProbeWorld::<1>::new(&s.environment, s.dt, 0).is_err(), "zero ports");
    let none = SharedSimulator::<1, VirtualEnvironment<1>>::from_scenarios(
        &[],
        &[],
        VirtualEnvironment::new(&s.environment, s.dt).unwrap(),
    );
    assert!(none.is_err(), "zero users");
}

#[test]
fn resetting_one_port_leaves_the_others_alone() {
    let s = fig4(1.0);
    let mut world = ProbeWorld::<1>::new(&s.environment, s.dt, 2).unwrap();
    let push = nalgebra::Vector1::new(0.3);
    let mut f = [nalgebra::Vector1::zeros(); 2];
    for _ in 0..500 {
        world.step(&[(push, nalgebra::Vector1::zeros()); 2], &mut f);
    }
    let (x1, _) = world.probe(1);
    world.reset_port(0);
    assert_eq!(world.probe(0).0[0], 0.0);
    assert_eq!(world.probe(1).0, x1, "port 1 untouched");
    assert!(x1[0] > 0.19, "port 1 was pressed on the wall: {}", x1[0]);
}

#[test]
fn shared_walls_keeps_three_users_with_varying_delays_bounded_for_60_s_and_none_does_not() {
    let s = Scenario::preset("shared-walls").unwrap();
    assert_eq!(s.duration, 60.0);
    let users = s.user_scenarios().unwrap();
    assert_eq!(users.len(), 3);
    // Every user's delays vary over time, and no two users share them.
    for (i, u) in users.iter().enumerate() {
        let varies = |d: &DelayProfile| (0..600).any(|k| d.at(k as f64 * 0.1) != d.at(0.0));
        assert!(varies(&u.delays.tau1), "user {i}: tau1 varies");
        assert!(u.delays.tau1.is_causal() && u.delays.tau2.is_causal(), "user {i}: causal");
        for other in &users[..i] {
            assert_ne!(u.delays, other.delays);
        }
    }
    let mmsp = run(&users, &[CompensatorKind::Mmsp; 3]);
    for (i, trace) in mmsp.iter().enumerate() {
        let m = Metrics::of(trace);
        assert!(m.bounded, "user {i} with MMSP: {m:?}");
        assert!(m.contact_fraction > 0.2, "user {i} presses on the wall: {m:?}");
        assert_eq!(m.steps, 60_000);
    }
    let none = run(&users, &[CompensatorKind::None; 3]);
    for (i, trace) in none.iter().enumerate() {
        let m = Metrics::of(trace);
        assert!(!m.bounded, "user {i} without compensation: {m:?}");
    }
}
