//! Builders shared by the integration tests.
#![allow(dead_code)]

use steadyhand_core::environment::{CouplingParams, ProbeParams};
use steadyhand_core::world::config::{
    BallProbeParams, BodyConfig, Motion, RigidWorldConfig, ShapeConfig, SolverParams,
};
use steadyhand_core::{Vector, World};
use steadyhand_world::RigidWorld;

/// The presets' coupling: K_c = 1000 N/m, B_c = 10 N·s/m.
pub const COUPLING: CouplingParams = CouplingParams { stiffness: 1000.0, damping: 10.0 };
/// The presets' probe: m_e = 0.02 kg, b_e = 0.5 N·s/m.
pub const PROBE: ProbeParams = ProbeParams { mass: 0.02, damping: 0.5 };
/// The solver of the rigid presets.
pub const SOLVER: SolverParams = steadyhand_core::presets::rigid::SOLVER;

/// A body called `name` of `shape` at `position`, static without a mass, dynamic with one.
pub fn body(name: &str, shape: ShapeConfig, mass: Option<f64>, position: [f64; 3]) -> BodyConfig {
    BodyConfig {
        name: name.into(),
        shape,
        motion: if mass.is_some() { Motion::Dynamic } else { Motion::Static },
        mass,
        friction: 0.5,
        restitution: 0.0,
        position: position.to_vec(),
        rotation: vec![0.0; 3],
    }
}

/// A static box with half extents `half` at `position`.
pub fn plate(name: &str, half: [f64; 3], position: [f64; 3]) -> BodyConfig {
    body(name, ShapeConfig::Box { half_extents: half.to_vec() }, None, position)
}

/// The ground plane z = 0.
pub fn ground() -> BodyConfig {
    body("floor", ShapeConfig::Ground, None, [0.0; 3])
}

/// A world of `bodies` with probes of radius 1 cm at `origins`, the presets' coupling, probe
/// and `solver`, at 1 kHz.
pub fn world(bodies: Vec<BodyConfig>, origins: &[[f64; 3]], solver: SolverParams) -> RigidWorld {
    let config = RigidWorldConfig {
        gravity: vec![0.0, 0.0, -9.81],
        probe: BallProbeParams { radius: 0.01 },
        bodies,
        solver,
        target: None,
    };
    RigidWorld::new(&config, COUPLING, PROBE, 0.001, origins).unwrap()
}

/// A 3-vector.
pub fn v3(x: f64, y: f64, z: f64) -> Vector<3> {
    Vector::<3>::new(x, y, z)
}

/// Steps `world` once with every port held at its reference `(x_mr, 0)`; returns the F_e.
pub fn hold(world: &mut RigidWorld, x_mr: &[Vector<3>]) -> Vec<Vector<3>> {
    let refs: Vec<_> = x_mr.iter().map(|x| (*x, Vector::<3>::zeros())).collect();
    let mut f = vec![Vector::<3>::zeros(); refs.len()];
    world.step(&refs, &mut f);
    f
}

/// Largest minus smallest of `values`.
pub fn peak_to_peak(values: &[f64]) -> f64 {
    let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let min = values.iter().copied().fold(f64::INFINITY, f64::min);
    max - min
}
