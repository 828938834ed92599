//! Contact quality: a probe pressed hard into a thin plate neither tunnels nor buzzes, a fast
//! one does not pass through, and a placed probe never starts inside a solid.

mod common;

use common::{SOLVER, body, ground, hold, peak_to_peak, plate, v3, world};
use steadyhand_core::World;
use steadyhand_core::world::config::{ShapeConfig, SolverParams};

/// The 1 cm plate: half extents 0.1 × 0.1 × 0.005 m at the origin, top face at z = 0.005.
fn thin_plate() -> Vec<steadyhand_core::world::config::BodyConfig> {
    vec![plate("plate", [0.1, 0.1, 0.005], [0.0; 3])]
}

/// A probe 5 cm above the plate pressed down: the reference moves at `speed` (m/s; infinite:
/// a step) to 5 cm below the contact position and stays there for 3 s. Returns the probe
/// centre's height and F_e's z component per step.
fn press(solver: SolverParams, speed: f64) -> (Vec<f64>, Vec<f64>) {
    let mut w = world(thin_plate(), &[[0.0, 0.0, 0.05]], solver);
    // In device coordinates the probe touches the plate at z = 0.015 − 0.05.
    let goal = (0.005 + 0.01 - 0.05) - 0.05;
    let (mut z, mut f) = (Vec::new(), Vec::new());
    for k in 0..3000 {
        let x = (-speed * k as f64 * 0.001).max(goal);
        let fe = hold(&mut w, &[v3(0.0, 0.0, if x.is_nan() { goal } else { x })]);
        z.push(w.probe_position(0).unwrap()[2]);
        f.push(fe[0][2]);
    }
    (z, f)
}

#[test]
fn a_probe_pressed_5_cm_into_a_1_cm_plate_neither_tunnels_nor_buzzes() {
    for speed in [0.1, 1.0, f64::INFINITY] {
        let (z, f) = press(SOLVER, speed);
        let lowest = z.iter().copied().fold(f64::INFINITY, f64::min);
        // The centre stays above the top face less 1 mm (1 mm under 50 N: m_e ω² of 250 Hz
        // contacts is 49 kN/m, in series with K_c = 1 kN/m).
        let penetration = 0.015 - lowest;
        assert!(penetration < 0.0012, "speed {speed}: sank {penetration} m");
        assert!(z[2999] > 0.0, "speed {speed}: went through the plate");
        // Pressing with (almost) the full K_c · 5 cm = 50 N, steadily: no ripple after 2 s.
        let tail = &f[2000..];
        assert!((tail[0] + 49.0).abs() < 0.5, "speed {speed}: F_e {}", tail[0]);
        assert!(peak_to_peak(tail) < 1e-6, "speed {speed}: ripple {}", peak_to_peak(tail));
    }
}

#[test]
fn the_softer_60_hz_contact_lets_the_same_press_sink_13_mm() {
    // Why the contacts default to 250 Hz, not 60 Hz: the contact stiffness is
    // m_e (2π f)² = 2.8 kN/m for the 20 g probe, and 37 N sink it 13 mm, more than the plate
    // is thick (the centre still stays above its middle).
    let soft = SolverParams { contact_frequency: 60.0, ..SOLVER };
    let (z, f) = press(soft, f64::INFINITY);
    let sunk = 0.015 - z[2999];
    assert!((0.012..0.014).contains(&sunk), "sank {sunk} m");
    assert!(peak_to_peak(&f[2000..]) < 1e-6);
}

#[test]
fn a_probe_flung_at_a_thin_plate_does_not_pass_through() {
    // The reference 35 cm under the plate pulls with 400 N, far more than a device renders:
    // the probe reaches 25 m/s within two steps and hits the plate; CCD and the 250 Hz
    // contact stop it on top, sunk 6 mm under the ≈ 360 N it keeps pressing with.
    let mut w = world(thin_plate(), &[[0.0, 0.0, 0.05]], SOLVER);
    let mut lowest = f64::INFINITY;
    for _ in 0..1000 {
        hold(&mut w, &[v3(0.0, 0.0, -0.35)]);
        lowest = lowest.min(w.probe_position(0).unwrap()[2]);
    }
    assert!(lowest > 0.0, "the centre reached z = {lowest}: through the plate");
    assert!(w.probe_position(0).unwrap()[2] > 0.005, "it rests on top");
}

#[test]
fn place_probe_moves_the_probe_out_of_every_kind_of_solid() {
    let bodies = vec![
        ground(),
        plate("box", [0.05, 0.05, 0.05], [0.0, 0.0, 0.05]),
        body("ball", ShapeConfig::Ball { radius: 0.05 }, None, [0.3, 0.0, 0.05]),
        body(
            "cylinder",
            ShapeConfig::Cylinder { radius: 0.03, half_height: 0.1 },
            None,
            [0.6, 0.0, 0.1],
        ),
    ];
    // Every probe's origin sits 0.3 m up; x is chosen to bury it.
    let origins = [[0.0, 0.0, 0.3], [0.3, 0.0, 0.3], [0.6, 0.0, 0.3], [1.0, 0.0, 0.3]];
    let mut w = world(bodies, &origins, SOLVER);
    let cases = [
        // (port, x in device coordinates, what must hold afterwards)
        (0, v3(0.01, 0.0, -0.22), "box: out through the top"),
        (1, v3(0.0, 0.0, -0.26), "ball: out through the top"),
        (2, v3(0.0, 0.0, -0.12), "cylinder: out through the top"),
        (3, v3(0.0, 0.0, -0.4), "ground: up to z = radius"),
    ];
    for (port, x, what) in cases {
        w.place_probe(port, &x, &v3(0.0, 0.0, -1.0));
        let p = w.probe_position(port).unwrap();
        let (_, v) = w.probe(port);
        assert!(v[2] >= -1e-12, "{what}: the velocity into the solid is removed ({v:?})");
        match port {
            0 => assert!((p[2] - 0.11).abs() < 1e-9, "{what}: {p:?}"),
            1 => {
                let d = ((p[0] - 0.3).powi(2) + (p[2] - 0.05).powi(2)).sqrt();
                assert!((d - 0.06).abs() < 1e-9, "{what}: {p:?}");
            }
            // The cylinder stands along z, top at z = 0.2 (along y it would not hold z = 0.18).
            2 => assert!((p[2] - 0.21).abs() < 1e-9, "{what}: {p:?}"),
            _ => assert!((p[2] - 0.01).abs() < 1e-9, "{what}: {p:?}"),
        }
    }
    // Touching, not buried: a step of the world does not kick any probe out.
    let here: Vec<_> = (0..4).map(|i| w.probe(i).0).collect();
    let f = hold(&mut w, &here);
    for (i, f) in f.iter().enumerate() {
        let (_, v) = w.probe(i);
        assert!(v.norm() < 0.05, "port {i} was flung: {v:?} ({f:?})");
    }
}

#[test]
fn cylinders_stand_along_z() {
    // A probe lowered onto a cylinder of half height 0.1 m rests on its top at z = 0.2 + r,
    // not on its side (rapier's own cylinders lie along y).
    let cylinder = ShapeConfig::Cylinder { radius: 0.03, half_height: 0.1 };
    let mut w =
        world(vec![body("post", cylinder, None, [0.0, 0.0, 0.1])], &[[0.0, 0.0, 0.3]], SOLVER);
    for _ in 0..500 {
        hold(&mut w, &[v3(0.0, 0.0, -0.1)]);
    }
    let z = w.probe_position(0).unwrap()[2];
    assert!((z - 0.21).abs() < 0.002, "rests at z = {z}");
}
