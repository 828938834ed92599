//! The matched-model invariants (docs/ARCHITECTURE.md, "Discrete time: rules and
//! invariants"), which are exact in discrete time when
//! M̂ = M and B̂ = B (paper eq. 4–8).

use steadyhand::channel::delay_steps;
use steadyhand::{CompensatorKind, MassDamper, Scenario, Vector, VirtualEnvironment, simulate};

fn with_wall_stiffness(stiffness: Option<f64>) -> Scenario {
    let mut s = Scenario::preset("fig4").unwrap();
    s.duration = 30.0;
    match stiffness {
        None => s.environment.walls.clear(),
        Some(k) => s.environment.walls[0].stiffness = k,
    }
    s
}

#[test]
fn x_h_stream_does_not_depend_on_the_environment() {
    let free = simulate(&with_wall_stiffness(None), CompensatorKind::Mmsp).unwrap();
    let soft = simulate(&with_wall_stiffness(Some(200.0)), CompensatorKind::Mmsp).unwrap();
    let stiff = simulate(&with_wall_stiffness(Some(10_000.0)), CompensatorKind::Mmsp).unwrap();
    // The environments really differ: the stiff wall feeds back force, free space none.
    let peak = |t: &steadyhand::Trace| t.f_e_recv.iter().fold(0.0f64, |m, f| m.max(f.abs()));
    assert!(peak(&stiff) > 1.0 && peak(&soft) > 0.5, "walls must push back");
    assert!(peak(&free) < peak(&stiff) / 2.0, "free space feeds back less than a stiff wall");
    for other in [&soft, &stiff] {
        for (k, (a, b)) in free.x_h.iter().zip(&other.x_h).enumerate() {
            assert!((a - b).abs() <= 1e-12, "x_h differs at step {k}: {a} vs {b}");
        }
        for (a, b) in free.v_h.iter().zip(&other.v_h) {
            assert!((a - b).abs() <= 1e-12);
        }
    }
    // …while x_m itself does depend on what the device felt.
    let dx = free.x_m.iter().zip(&stiff.x_m).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(dx > 0.01, "x_m should differ between free space and a wall (max diff {dx})");
}

/// The device simulated locally, with no delay and no compensation, driven by F_h[k − d1]
/// against the same VE: the reference the VE should see under MMSP.
fn local_undelayed(s: &Scenario, f_h: &[f64]) -> Vec<f64> {
    let d1 = delay_steps(1.0, s.dt) as usize;
    let mut plant = MassDamper::<1>::new(s.device, s.dt).unwrap();
    let mut ve = VirtualEnvironment::<1>::new(&s.environment, s.dt).unwrap();
    let mut x = Vec::with_capacity(f_h.len());
    for k in 0..f_h.len() {
        x.push(plant.x[0]);
        let (xk, vk) = (plant.x, plant.v);
        let f_e = ve.step(&xk, &vk);
        let push = if k >= d1 { f_h[k - d1] } else { 0.0 };
        plant.step(&(Vector::<1>::new(push) - f_e * s.alpha));
    }
    x
}

#[test]
fn x_mr_is_the_undelayed_local_loop_driven_by_the_delayed_force() {
    for stiffness in [Some(3000.0), Some(200.0), None] {
        let s = with_wall_stiffness(stiffness);
        let trace = simulate(&s, CompensatorKind::Mmsp).unwrap();
        let local = local_undelayed(&s, &trace.f_h);
        let worst = trace.x_mr.iter().zip(&local).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(worst <= 1e-9, "wall {stiffness:?}: max |x_mr − x_local| = {worst}");
        // The comparison is not vacuous: the reference reaches and presses the wall.
        let reach = local.iter().fold(0.0f64, |m, x| m.max(*x));
        assert!(reach > 0.19, "the local loop should reach the wall region ({reach})");
    }
}

#[test]
fn the_environment_side_is_blind_to_tau2() {
    // With a matched model the VE sees eq. (8): no τ2 anywhere. fig5-tau2 varies τ2 only.
    let fixed = simulate(&Scenario::preset("fig4").unwrap(), CompensatorKind::Mmsp).unwrap();
    let varying = simulate(&Scenario::preset("fig5-tau2").unwrap(), CompensatorKind::Mmsp).unwrap();
    assert_ne!(fixed.tau2, varying.tau2);
    for (a, b) in fixed.f_e.iter().zip(&varying.f_e) {
        assert!((a - b).abs() <= 1e-9, "F_e differs: {a} vs {b}");
    }
    // The device side does see τ2: what it feels arrives at other times.
    assert!(fixed.f_e_recv.iter().zip(&varying.f_e_recv).any(|(a, b)| (a - b).abs() > 1e-3));
}
