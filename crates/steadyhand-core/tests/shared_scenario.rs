//! Shared scenarios as data: `[[users]]` and `[world]` read, merged and checked, with one-line
//! errors naming the field.

use steadyhand_core::world::config::{Motion, ShapeConfig, WorldConfig};
use steadyhand_core::{CompensatorKind, ParamError, Scenario, simulate};

/// fig4's top level (a single-user scenario) followed by `extra`.
fn with(extra: &str) -> Result<Scenario, ParamError> {
    let base = Scenario::preset("fig4").unwrap().to_toml_string().unwrap();
    Scenario::from_toml_str(&format!("{base}\n{extra}"))
}

fn error(extra: &str) -> String {
    let e = with(extra).expect_err("should be rejected").to_string();
    assert!(!e.contains('\n'), "one line: {e}");
    e
}

const RIGID_3DOF: &str = r#"
[[users]]
dof = 3
origin = [-0.1, 0.0, 0.05]
operator = { kind = "force", signal = { kind = "constant", value = 1.0 }, direction = [1.0, 0.0, 0.0] }
[[users]]
dof = 3
origin = [0.1, 0.0, 0.05]
operator = { kind = "force", signal = { kind = "constant", value = 1.0 }, direction = [-1.0, 0.0, 0.0] }
[world]
kind = "rigid"
probe = { radius = 0.01 }
[[world.bodies]]
name = "floor"
shape = { kind = "ground" }
[[world.bodies]]
name = "box"
motion = "dynamic"
mass = 1.0
shape = { kind = "box", half_extents = [0.05, 0.05, 0.05] }
position = [0.0, 0.0, 0.05]
"#;

/// A 3-DOF, wall-less copy of fig4 with `extra` appended.
fn rigid(extra: &str) -> Result<Scenario, ParamError> {
    let mut s = Scenario::preset("fig4-3dof").unwrap();
    s.environment.walls.clear();
    let base = s.to_toml_string().unwrap();
    Scenario::from_toml_str(&format!("{base}\n{extra}"))
}

#[test]
fn a_scenario_without_users_or_world_is_one_user_read_as_before() {
    let s = with("").unwrap();
    assert_eq!(s, Scenario::preset("fig4").unwrap());
    assert!(!s.is_shared());
    assert_eq!(s.user_count(), 1);
    assert_eq!(s.user_scenarios().unwrap(), vec![s.clone()]);
    assert_eq!(s.user_names(), ["user0"]);
}

#[test]
fn users_take_the_top_level_for_what_they_leave_out() {
    let s = with(
        r#"
[[users]]
name = "near"
delays = { tau1 = { kind = "constant", delay = 0.025 }, tau2 = { kind = "constant", delay = 0.025 } }
[[users]]
model = { mass = 0.25, friction = 3.0 }
alpha = 0.5
"#,
    )
    .unwrap();
    let top = Scenario::preset("fig4").unwrap();
    assert!(s.is_shared());
    let users = s.user_scenarios().unwrap();
    assert_eq!(users.len(), 2);
    assert_eq!(s.user_names(), ["near", "user1"]);
    assert_eq!(users[0].name, "fig4/near");
    assert_eq!(users[0].delays.tau1.at(0.0), 0.025);
    assert_eq!((users[0].model, users[0].alpha), (top.model, top.alpha));
    assert_eq!(users[1].delays, top.delays);
    assert_eq!((users[1].model.mass, users[1].alpha), (0.25, 0.5));
    // Each user is a single-user scenario again.
    assert!(users.iter().all(|u| !u.is_shared() && u.validate().is_ok()));
}

#[test]
fn user_names_are_unique_and_safe_for_files_and_topics() {
    let e = error("[[users]]\nname = \"a\"\n[[users]]\nname = \"a\"\n");
    assert_eq!(e, "users: users 0 and 1 are both called `a`");
    // A default name counts too.
    let e = error("[[users]]\n[[users]]\nname = \"user0\"\n");
    assert_eq!(e, "users: users 0 and 1 are both called `user0`");
    for bad in ["../x", "a b", "", "é"] {
        let e = error(&format!("[[users]]\nname = \"{bad}\"\n"));
        assert!(e.starts_with("users[0].name: "), "{bad}: {e}");
    }
}

#[test]
fn explicit_indices_order_the_users() {
    let s =
        with("[[users]]\nindex = 1\nname = \"b\"\n[[users]]\nindex = 0\nname = \"a\"\n").unwrap();
    assert_eq!(s.user_names(), ["a", "b"]);
    let e = error("[[users]]\nindex = 0\n[[users]]\nindex = 0\n");
    assert!(e.starts_with("users[1].index: user 0 is already users[0]"), "{e}");
    let e = error("[[users]]\nindex = 2\n[[users]]\n");
    assert!(e.starts_with("users[0].index: 2 is not a user index"), "{e}");
}

#[test]
fn a_bad_user_field_is_named_under_its_user() {
    let e = error("[[users]]\n[[users]]\ndevice = { mass = -0.2, friction = 3.0 }\n");
    assert!(e.starts_with("users[1].device.mass must be positive"), "{e}");
    let e = error(
        "[[users]]\ndelays = { tau1 = { kind = \"constant\", delay = 1e300 }, tau2 = { kind = \"constant\", delay = 0.1 } }\n",
    );
    assert!(e.starts_with("users[0].delays.tau1"), "{e}");
    let e = error("[[users]]\ndof = 3\n");
    assert!(e.starts_with("users[0].dof: 3, but the scenario's users have 1"), "{e}");
    let e = error("[[users]]\nmass = 3\n");
    assert!(e.contains("unknown field `mass`"), "{e}");
}

#[test]
fn the_probe_world_is_the_default_and_has_no_origins() {
    let s = with("[[users]]\n[[users]]\n[world]\nkind = \"probes\"\n").unwrap();
    assert_eq!(s.world, Some(WorldConfig::Probes));
    let e = error("[[users]]\norigin = [0.0, 0.0, 0.0]\n");
    assert!(e.starts_with("users[0].origin: only a rigid world places probes"), "{e}");
}

#[test]
fn a_rigid_world_is_read_with_its_defaults() {
    let s = rigid(RIGID_3DOF).unwrap();
    let Some(WorldConfig::Rigid(w)) = &s.world else { panic!("{:?}", s.world) };
    assert_eq!(w.gravity, [0.0, 0.0, -9.81]);
    assert_eq!(w.bodies.len(), 2);
    assert_eq!((w.bodies[0].motion, &w.bodies[0].shape), (Motion::Static, &ShapeConfig::Ground));
    assert_eq!(
        (w.bodies[1].mass, w.bodies[1].friction, w.bodies[1].restitution),
        (Some(1.0), 0.5, 0.0)
    );
    assert_eq!(s.user_origins(), [[-0.1, 0.0, 0.05], [0.1, 0.0, 0.05]]);
    assert_eq!(w.body_index("box"), Some(1));
    // Round trip through TOML.
    assert_eq!(Scenario::from_toml_str(&s.to_toml_string().unwrap()).unwrap(), s);
}

#[test]
fn bad_worlds_are_one_line_errors_naming_the_field() {
    let cases: &[(&str, &str, &str)] = &[
        ("kind = \"rigid\"", "kind = \"jelly\"", "unknown variant `jelly`"),
        ("kind = \"box\"", "kind = \"torus\"", "unknown variant `torus`"),
        ("mass = 1.0\n", "mass = 0.0\n", "world.bodies[1].mass must be positive"),
        ("mass = 1.0\n", "mass = -1.0\n", "world.bodies[1].mass must be positive"),
        ("mass = 1.0\n", "", "world.bodies[1].mass: a dynamic body needs a mass"),
        ("mass = 1.0\n", "mass = 1e300\n", "world.bodies[1].mass = 1e300 kg is outside"),
        ("radius = 0.01", "radius = -0.01", "world.probe.radius must be positive"),
        ("name = \"box\"", "name = \"floor\"", "world.bodies[1].name: `floor` is already"),
        (
            "half_extents = [0.05, 0.05, 0.05]",
            "half_extents = [0.05, 0.05]",
            "world.bodies[1].shape.half_extents: needs 3",
        ),
        (
            "position = [0.0, 0.0, 0.05]",
            "position = [0.0, 0.0, nan]",
            "world.bodies[1].position[2] must be finite",
        ),
    ];
    for (from, to, expected) in cases {
        assert!(RIGID_3DOF.contains(from), "{from}");
        let text = RIGID_3DOF.replacen(from, to, 1);
        let e = rigid(&text).expect_err(expected).to_string();
        assert!(!e.contains('\n'), "{e}");
        assert!(e.contains(expected), "{to}: expected `{expected}` in: {e}");
    }
    // A rigid world needs 3-DOF users, and walls belong to the probe world.
    let e = error("[world]\nkind = \"rigid\"\nprobe = { radius = 0.01 }\n");
    assert!(e.starts_with("world.kind: a rigid world needs 3-DOF users"), "{e}");
    let mut walled = Scenario::preset("fig4-3dof").unwrap().to_toml_string().unwrap();
    walled.push_str("\n[world]\nkind = \"rigid\"\nprobe = { radius = 0.01 }\n");
    let e = Scenario::from_toml_str(&walled).unwrap_err().to_string();
    assert!(e.starts_with("environment.walls: a rigid world has bodies"), "{e}");
    // The ground cannot move, a static body has no mass, a target names a dynamic body.
    let e = rigid(&RIGID_3DOF.replacen(
        "shape = { kind = \"ground\" }",
        "shape = { kind = \"ground\" }\nmotion = \"dynamic\"\nmass = 1.0",
        1,
    ))
    .unwrap_err()
    .to_string();
    assert!(e.starts_with("world.bodies[0].motion: the ground is static"), "{e}");
    let target = "[world.target]\nbody = \"floor\"\nposition = [0.5, 0.0, 0.0]\ntolerance = 0.05\n";
    let e = rigid(&format!("{RIGID_3DOF}{target}")).unwrap_err().to_string();
    assert!(e.starts_with("world.target.body: `floor` is static"), "{e}");
    let e =
        rigid(&format!("{RIGID_3DOF}{}", target.replace("floor", "lid"))).unwrap_err().to_string();
    assert!(e.starts_with("world.target.body: no body is called `lid`"), "{e}");
}

#[test]
fn the_single_user_simulate_refuses_a_shared_scenario() {
    let s = Scenario::preset("shared-walls").unwrap();
    let e = simulate(&s, CompensatorKind::Mmsp).unwrap_err().to_string();
    assert!(
        e.contains("shared scenario (3 users, probes world), but the single-user simulator"),
        "{e}"
    );
}
