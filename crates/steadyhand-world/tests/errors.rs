//! Bad input is a one-line error, never a panic; probe worlds of any DOF run through the same
//! entry point as rigid ones.

use steadyhand_core::world::config::{Motion, WorldConfig};
use steadyhand_core::{CompensatorKind, ParamError, ProbeWorld, Scenario, SharedSimulator};
use steadyhand_world::{RigidWorld, simulate};

fn push() -> Scenario {
    let mut s = Scenario::preset("shared-push").unwrap();
    s.duration = 0.2;
    s
}

fn one_line(e: ParamError) -> String {
    let text = e.to_string();
    assert!(!text.contains('\n'), "one line: {text}");
    text
}

#[test]
fn a_rigid_world_needs_a_rigid_world_table() {
    let mut s = push();
    s.world = None;
    s.users.iter_mut().for_each(|u| u.origin = None);
    let e = one_line(RigidWorld::from_scenario(&s).unwrap_err());
    assert!(e.starts_with("world.kind"), "{e}");
    s.world = Some(WorldConfig::Probes);
    let e = one_line(RigidWorld::from_scenario(&s).unwrap_err());
    assert!(e.starts_with("world.kind") && e.contains("probes"), "{e}");
}

#[test]
fn a_rigid_world_with_1_dof_users_is_an_error() {
    let mut s = push();
    s.dof = 1;
    for u in &mut s.users {
        u.operator = None;
    }
    s.operator = steadyhand_core::OperatorConfig::Force {
        signal: steadyhand_core::Signal::Constant { value: 1.0 },
        direction: None,
    };
    let e = one_line(RigidWorld::from_scenario(&s).unwrap_err());
    assert!(e.contains("world.kind") && e.contains("3-DOF"), "{e}");
    assert!(simulate(&s, &[CompensatorKind::Mmsp]).is_err());
}

#[test]
fn a_negative_mass_or_a_broken_body_is_an_error() {
    let mut s = push();
    let Some(WorldConfig::Rigid(r)) = &mut s.world else { panic!() };
    r.bodies[1].mass = Some(-1.0);
    let e = one_line(simulate(&s, &[CompensatorKind::Mmsp]).unwrap_err());
    assert!(e.contains("world.bodies[1].mass"), "{e}");
    let Some(WorldConfig::Rigid(r)) = &mut s.world else { panic!() };
    r.bodies[1].mass = Some(1.0);
    r.bodies[1].motion = Motion::Static;
    assert!(RigidWorld::from_scenario(&s).is_err(), "a static body with a mass");
    let mut s = push();
    s.environment.probe.mass = -0.02;
    let e = one_line(RigidWorld::from_scenario(&s).unwrap_err());
    assert!(e.contains("environment.probe.mass"), "{e}");
    let mut s = push();
    s.dt = f64::NAN;
    assert!(RigidWorld::from_scenario(&s).is_err());
}

#[test]
fn compensators_must_be_one_or_one_per_user() {
    let s = push();
    let e = one_line(simulate(&s, &[CompensatorKind::Mmsp; 3]).unwrap_err());
    assert!(e.contains("3 compensators for 2 users"), "{e}");
    assert!(simulate(&s, &[]).is_err());
    let run = simulate(&s, &[CompensatorKind::Mmsp, CompensatorKind::None]).unwrap();
    assert_eq!(run.names, ["near", "far"]);
    assert_eq!(run.users.len(), 2);
    assert_eq!(run.bodies.len(), 3);
    assert_eq!(run.bodies[1].positions.len(), s.steps());
}

#[test]
fn non_finite_references_do_not_poison_the_world() {
    use steadyhand_core::{Vector, World};
    let mut w = RigidWorld::from_scenario(&push()).unwrap();
    let nan = Vector::<3>::from_element(f64::NAN);
    let mut f = [Vector::<3>::zeros(); 2];
    w.step(&[(nan, nan), (Vector::zeros(), Vector::zeros())], &mut f);
    assert!(f[0].iter().all(|x| x.is_nan()), "the port reports what it computed");
    assert!(World::is_finite(&w), "but nothing in the world moved by it");
    assert!(f[1].iter().all(|x| x.is_finite()));
    // Short slices and unknown ports are ignored, not a panic.
    w.step(&[], &mut []);
    w.place_probe(7, &Vector::zeros(), &Vector::zeros());
    w.reset_port(7);
    w.park(7);
    w.unpark(7);
    assert!(w.is_parked(7));
    assert_eq!(w.probe(7), (Vector::zeros(), Vector::zeros()));
}

#[test]
fn probe_worlds_of_any_dof_run_like_the_cores_shared_simulator() {
    let s = Scenario::preset("shared-walls").unwrap();
    let mut short = s.clone();
    short.duration = 3.0;
    let run = simulate(&short, &[CompensatorKind::Mmsp]).unwrap();
    assert!(run.bodies.is_empty() && run.energy.is_none() && run.target_distance.is_none());
    let users = short.user_scenarios().unwrap();
    let world = ProbeWorld::<1>::new(&short.environment, short.dt, users.len()).unwrap();
    let kinds = vec![CompensatorKind::Mmsp; users.len()];
    let core = SharedSimulator::from_scenarios(&users, &kinds, world)
        .unwrap()
        .run(short.steps(), &short.environment.walls);
    assert_eq!(run.users, core);
    // A 3-DOF single-user scenario without [world] is its one user in a probe world.
    let mut fig = Scenario::preset("fig4-3dof").unwrap();
    fig.duration = 1.0;
    let run = simulate(&fig, &[CompensatorKind::Mmsp]).unwrap();
    assert_eq!(run.users[0], steadyhand_core::simulate(&fig, CompensatorKind::Mmsp).unwrap());
    assert_eq!(run.names, ["user0"]);
}

#[test]
fn the_rigid_presets_validate_and_round_trip_through_toml() {
    for name in ["shared-push", "shared-squeeze"] {
        let s = Scenario::preset(name).unwrap();
        s.validate().unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(steadyhand_core::presets::NAMES.contains(&name));
        let back = Scenario::from_toml_str(&s.to_toml_string().unwrap()).unwrap();
        assert_eq!(back, s, "{name}");
        assert_eq!((s.user_count(), s.dof, s.duration), (2, 3, 60.0), "{name}");
        // Walls belong to probe worlds; the rigid presets have bodies instead.
        assert!(s.environment.walls.is_empty(), "{name}");
    }
}
