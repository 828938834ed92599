//! Ports come and go: parking a user's probe leaves the others alone, resetting brings it
//! home, and the world never gives back more energy than entered through the couplings.

mod common;

use common::{SOLVER, body, ground, hold, plate, v3, world};
use steadyhand_core::world::config::ShapeConfig;
use steadyhand_core::{Vector, World};
use steadyhand_world::RigidWorld;

/// Two probes pressing on a static plate 20 cm apart, and a third one in the air.
fn three_ports() -> RigidWorld {
    let origins = [[-0.1, 0.0, 0.05], [0.1, 0.0, 0.05], [0.0, 0.2, 0.05]];
    world(vec![plate("plate", [0.3, 0.3, 0.005], [0.0; 3])], &origins, SOLVER)
}

/// Port 0 and 1 press 2 cm deep, port 2 swings in free space, at step `k`.
fn references(k: usize) -> Vec<Vector<3>> {
    let t = k as f64 * 0.001;
    vec![
        v3(0.0, 0.0, -0.055 + 0.005 * (3.0 * t).sin()),
        v3(0.0, 0.0, -0.055),
        v3(0.02 * (2.0 * t).sin(), 0.0, 0.0),
    ]
}

#[test]
fn parking_a_user_leaves_the_other_users_forces_alone() {
    let (mut parked, mut reference) = (three_ports(), three_ports());
    let mut jolt = 0.0f64;
    let mut previous: Vec<Vector<3>> = Vec::new();
    for k in 0..3000 {
        if k == 1000 {
            parked.park(0);
            assert!(parked.is_parked(0) && !parked.is_parked(1));
        }
        if k == 2000 {
            parked.unpark(0);
            assert!(!parked.is_parked(0));
            // Back at its origin, at rest (its origin is free space).
            assert_eq!(parked.probe(0), (Vector::<3>::zeros(), Vector::<3>::zeros()));
        }
        let x = references(k);
        let f = hold(&mut parked, &x);
        let g = hold(&mut reference, &x);
        // The others feel exactly what they feel without the park.
        for i in 1..3 {
            assert!((f[i] - g[i]).norm() < 1e-9, "step {k}, port {i}: {:?} vs {:?}", f[i], g[i]);
        }
        if (1000..2000).contains(&k) {
            assert_eq!(f[0], Vector::<3>::zeros(), "a parked port feels nothing");
            let p = parked.probe_position(0).unwrap();
            assert!((p[2] - 0.015).abs() < 2e-3, "parked where it was, on the plate: {p:?}");
        }
        if k > 100 && !previous.is_empty() {
            jolt = jolt.max((f[1] - previous[1]).norm());
        }
        previous = f;
    }
    // Port 1 presses steadily all along: not even a small jump at the park or the unpark.
    assert!(jolt < 1e-4, "port 1's F_e jumped by {jolt} N");
}

#[test]
fn a_parked_probe_stops_colliding() {
    // A dynamic ball rolls onto where a parked probe stands: it passes through it.
    let bodies = vec![
        ground(),
        body("ball", ShapeConfig::Ball { radius: 0.02 }, Some(0.1), [-0.2, 0.0, 0.02]),
    ];
    let mut w = world(bodies, &[[0.0, 0.0, 0.02], [-0.3, 0.0, 0.02]], SOLVER);
    w.park(0);
    // Port 1 pushes the ball along +x across the parked probe's spot.
    for k in 0..3000 {
        let x = (k as f64 * 0.001 * 0.3).min(0.6);
        hold(&mut w, &[Vector::<3>::zeros(), v3(x, 0.0, 0.0)]);
    }
    let ball = w.body(1).unwrap().position;
    assert!(ball[0] > 0.1, "the ball went past the parked probe: {ball:?}");
    assert_eq!(w.probe_position(0).unwrap(), [0.0, 0.0, 0.02], "and it did not move");
    // Unparked inside the ball's old path it is placed out of the ground.
    w.unpark(0);
    assert!(w.probe_position(0).unwrap()[2] >= 0.01 - 1e-9);
}

#[test]
fn place_probe_brings_a_parked_probe_back_where_it_is_told() {
    let mut w = three_ports();
    World::park_port(&mut w, 2);
    assert!(w.is_parked(2));
    w.reset_port(2);
    assert!(w.is_parked(2), "a reset does not bring a user back");
    w.place_probe(2, &v3(0.01, 0.0, -0.048), &v3(0.0, 0.0, -0.5));
    assert!(!w.is_parked(2));
    // Placed out of the plate (origin z = 0.05, top at 0.005, radius 0.01), falling no more.
    let (x, v) = w.probe(2);
    assert!((x - v3(0.01, 0.0, -0.035)).norm() < 1e-9 && v.norm() < 1e-12, "{x:?} {v:?}");
    let f = hold(&mut w, &[Vector::zeros(), Vector::zeros(), x]);
    assert!(f[2].norm() < 1e-6, "touching, not buried: {:?}", f[2]);
}

#[test]
fn reset_port_brings_the_probe_home_at_rest() {
    let mut w = three_ports();
    for k in 0..500 {
        hold(&mut w, &references(k));
    }
    let other = w.probe(1);
    w.reset_port(2);
    assert_eq!(w.probe(2), (Vector::<3>::zeros(), Vector::<3>::zeros()));
    assert_eq!(w.probe(1), other, "the other ports are not touched");
}

/// A small deterministic generator (xorshift64*), so the test needs no dependency.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

/// Bound of the random test on the energy the world produces over any interval (J): the
/// contact solver's position correction gives back up to ≈ 2.4 mJ (measured 0.5, 2.4 and
/// 1.2 mJ for the three seeds, against 2–7 J entered); see the crate docs.
const BURST_BOUND: f64 = 5e-3;

#[test]
fn a_contact_rich_random_world_generates_no_energy_beyond_what_entered() {
    for seed in [1u64, 2, 3] {
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15 ^ seed);
        let mut bodies = vec![ground()];
        for i in 0..12 {
            let shape = match i % 3 {
                0 => ShapeConfig::Box { half_extents: vec![rng.range(0.01, 0.03); 3] },
                1 => ShapeConfig::Ball { radius: rng.range(0.01, 0.03) },
                _ => ShapeConfig::Cylinder {
                    radius: rng.range(0.01, 0.03),
                    half_height: rng.range(0.01, 0.03),
                },
            };
            // A 4 × 3 grid 11 cm apart at random heights: nothing starts overlapping.
            let (gx, gy) = ((i % 4) as f64 - 1.5, (i / 4) as f64 - 1.0);
            let at = [0.11 * gx, 0.11 * gy, rng.range(0.06, 0.2)];
            let mut b = body(&format!("b{i}"), shape, Some(rng.range(0.05, 0.5)), at);
            b.rotation = vec![rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)];
            b.friction = rng.range(0.0, 1.0);
            bodies.push(b);
        }
        let origins =
            [[-0.055, 0.0, 0.1], [0.055, 0.0, 0.1], [0.0, 0.055, 0.1], [0.0, -0.055, 0.1]];
        let mut w = world(bodies, &origins, SOLVER);
        // Each probe stirs the pile along a random smooth path (three sines per axis).
        let paths: Vec<[(f64, f64, f64); 3]> = (0..4 * 3)
            .map(|_| {
                [(); 3].map(|_| (rng.range(0.0, 0.05), rng.range(0.5, 3.0), rng.range(0.0, 6.3)))
            })
            .collect();
        let mut f = vec![Vector::<3>::zeros(); 4];
        for k in 0..2500 {
            let t = k as f64 * 0.001;
            let refs: Vec<_> = (0..4)
                .map(|i| {
                    let axis = |a: usize| -> (f64, f64) {
                        paths[i * 3 + a].iter().fold((0.0, 0.0), |(x, v), &(amp, w, ph)| {
                            (x + amp * (w * t + ph).sin(), v + amp * w * (w * t + ph).cos())
                        })
                    };
                    let (ax, ay, az) = (axis(0), axis(1), axis(2));
                    (v3(ax.0, ay.0, az.0 - 0.08), v3(ax.1, ay.1, az.1))
                })
                .collect();
            w.step(&refs, &mut f);
        }
        let e = w.energy();
        assert!(World::is_finite(&w));
        assert!(
            e.total_entered() > 0.01,
            "seed {seed}: the probes did work ({})",
            e.total_entered()
        );
        // Counted from the start, the world never holds more than entered (the pile's fall
        // and the probes' b_e dissipate far more than the solver gives back).
        assert!(
            e.generated_max() <= 1e-9,
            "seed {seed}: the world produced {} J beyond the {} J that entered",
            e.generated_max(),
            e.total_entered()
        );
        assert!(
            e.burst_max() <= BURST_BOUND,
            "seed {seed}: the world produced {} J over some interval",
            e.burst_max()
        );
        assert!(e.dissipated() > 0.0, "seed {seed}: friction and b_e dissipate");
        println!(
            "seed {seed}: entered {:.4} J, stored {:.4} J, generated_max {:.3e} J, burst_max {:.3e} J, dissipated {:.4} J",
            e.total_entered(),
            e.stored(),
            e.generated_max(),
            e.burst_max(),
            e.dissipated()
        );
    }
}

#[test]
fn a_world_whose_box_went_non_finite_recovers_it_and_goes_on() {
    // A box on the ground between two probes pressing on it; the app's own code (or a solver
    // blow-up) leaves the box at a NaN position.
    let mut w = world(
        vec![
            ground(),
            body(
                "box",
                ShapeConfig::Box { half_extents: vec![0.05; 3] },
                Some(1.0),
                [0.0, 0.0, 0.05],
            ),
        ],
        &[[-0.07, 0.0, 0.05], [0.07, 0.0, 0.05]],
        SOLVER,
    );
    let mut f = vec![Vector::zeros(); 2];
    let press = [(v3(0.02, 0.0, 0.0), Vector::zeros()), (v3(-0.02, 0.0, 0.0), Vector::zeros())];
    for _ in 0..300 {
        w.step(&press, &mut f);
    }
    let at = w.body(1).unwrap().position;
    let pose = w.body(1).unwrap().rotation;
    let (handle, _) = w
        .physics()
        .bodies
        .iter()
        .find(|(_, b)| b.translation().to_array() == at)
        .expect("the box's rapier body");
    w.physics_mut().bodies[handle].set_translation(rapier3d_f64::prelude::Vector::NAN, true);
    assert!(!w.is_finite(), "the box is not finite");
    w.recover();
    assert!(w.is_finite(), "recovered");
    let back = w.body(1).unwrap();
    assert_eq!((back.position, back.rotation), (at, pose), "the box is back where it last was");
    assert_eq!(back.linear_velocity, [0.0; 3], "at rest");
    // It goes on: the probes press again with finite forces, the books are finite again.
    for _ in 0..500 {
        w.step(&press, &mut f);
        assert!(f.iter().all(|f| f.iter().all(|c| c.is_finite())), "{f:?}");
    }
    assert!(w.is_finite());
    assert!(f[0][0] > 1.0 && f[1][0] < -1.0, "both press on the box again: {f:?}");
    assert!(w.energy().total_entered().is_finite() && w.energy().generated_max() <= 1e-9);
}
