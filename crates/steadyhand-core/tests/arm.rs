//! The 2-link planar arm (paper footnote 3, `steadyhand_core::arm`) and the workspace map of
//! MMSP with a constant model on it (`steadyhand_core::workspace`, preset `arm2`).

use steadyhand_core::arm::{Arm, ArmParams};
use steadyhand_core::verdict::Verdict;
use steadyhand_core::workspace::{PoseOutcome, workspace_map};
use steadyhand_core::{CompensatorKind, Scenario, simulate};

fn arm2_arm() -> ArmParams {
    Scenario::preset("arm2").unwrap().arm.unwrap()
}

fn kinetic_energy(p: &ArmParams, arm: &Arm) -> f64 {
    let (m, _) = p.mass_matrix(arm.q);
    let qd = arm.qd;
    0.5 * (m[0][0] * qd[0] * qd[0] + 2.0 * m[0][1] * qd[0] * qd[1] + m[1][1] * qd[1] * qd[1])
}

#[test]
fn without_friction_or_force_the_arm_keeps_its_energy() {
    // M(q) q̈ + C(q, q̇) q̇ = 0 conserves ½ q̇ᵀ M q̇ exactly; RK4 at 1 ms to ~1e-9 over 5 s of
    // whirling (a wrong Coriolis term or mass matrix loses or gains percent within a second).
    let p = ArmParams { joint_friction: [0.0, 0.0], ..arm2_arm() };
    let mut arm = Arm::new(p, 0.001).unwrap();
    arm.qd = [3.0, -5.0];
    let e0 = kinetic_energy(&p, &arm);
    for _ in 0..5000 {
        arm.step([0.0, 0.0]);
    }
    let drift = (kinetic_energy(&p, &arm) - e0).abs() / e0;
    assert!(drift < 1e-8, "energy drifted by {drift}");
    // With friction it only loses energy.
    let mut damped = Arm::new(arm2_arm(), 0.001).unwrap();
    damped.qd = [3.0, -5.0];
    let mut last = kinetic_energy(&arm2_arm(), &damped);
    for _ in 0..1000 {
        damped.step([0.0, 0.0]);
        let e = kinetic_energy(&arm2_arm(), &damped);
        assert!(e <= last + 1e-15);
        last = e;
    }
}

#[test]
fn a_push_from_rest_accelerates_the_handle_by_the_inverse_apparent_mass() {
    // ẍ = Λ(q)⁻¹ F at rest (no velocity terms): Λ is the handle's weight along each direction,
    // heavier along the forearm's line than across it.
    let p = ArmParams { joint_friction: [0.0, 0.0], ..arm2_arm() };
    let lambda = p.apparent_mass(p.home);
    assert!((lambda[0][1] - lambda[1][0]).abs() < 1e-12, "Λ is symmetric: {lambda:?}");
    let (lo, hi) = p.apparent_mass_range(p.home);
    assert!(0.0 < lo && lo < hi && hi < 2.0, "{lo} … {hi} kg");
    let dt = 1e-5;
    for f in [[1.0, 0.0], [0.0, 1.0], [0.6, -0.8]] {
        let mut arm = Arm::new(p, dt).unwrap();
        arm.step(f);
        let v = arm.v();
        let a = [v[0] / dt, v[1] / dt];
        let back =
            [lambda[0][0] * a[0] + lambda[0][1] * a[1], lambda[1][0] * a[0] + lambda[1][1] * a[1]];
        for i in 0..2 {
            assert!((back[i] - f[i]).abs() < 1e-3, "Λ ẍ = {back:?} for F = {f:?}");
        }
    }
    // The handle starts at x_m = 0 and the poses are where they say.
    assert_eq!(Arm::new(p, dt).unwrap().x(), [0.0, 0.0]);
    for (reach, angle) in [(0.12, -1.2), (0.28, 0.0), (0.38, 0.7)] {
        let q = p.pose_at(reach, angle).unwrap();
        let [x, y] = p.position(q);
        assert!((x.hypot(y) - reach).abs() < 1e-12 && (y.atan2(x) - angle).abs() < 1e-12);
    }
    assert_eq!(p.pose_at(0.41, 0.0), None, "beyond the stretched arm");
    assert_eq!(p.pose_at(0.3999, 0.0), None, "too close to the stretched arm");
}

#[test]
fn a_scenario_on_the_arm_is_checked_like_any_other() {
    let mut s = Scenario::preset("arm2").unwrap();
    s.dof = 1;
    s.operator = Scenario::preset("fig4").unwrap().operator;
    s.environment = Scenario::preset("fig4").unwrap().environment;
    let err = s.validate().unwrap_err().to_string();
    assert!(err.contains("arm") && err.contains("2 DOF"), "{err}");
    for (edit, field) in [
        (&(|a: &mut ArmParams| a.lengths[1] = 1e300) as &dyn Fn(&mut ArmParams), "arm.lengths[1]"),
        (&|a: &mut ArmParams| a.masses[0] = -0.25, "arm.masses[0]"),
        (&|a: &mut ArmParams| a.joint_friction[1] = f64::NAN, "arm.joint_friction[1]"),
        (&|a: &mut ArmParams| a.home[1] = 0.01, "arm.home[1]"),
        (&|a: &mut ArmParams| a.handle_mass = f64::INFINITY, "arm.handle_mass"),
    ] {
        let mut s = Scenario::preset("arm2").unwrap();
        edit(s.arm.as_mut().unwrap());
        let err = s.validate().unwrap_err().to_string();
        assert!(err.contains(field) && !err.contains('\n'), "{field}: {err}");
    }
    // Through TOML: the table round-trips, and a list with a third link is refused, not cut
    // down to two.
    let s = Scenario::preset("arm2").unwrap();
    let text = s.to_toml_string().unwrap();
    assert_eq!(Scenario::from_toml_str(&text).unwrap(), s);
    for key in ["lengths", "masses", "joint_friction", "home"] {
        let table = text.split("[arm]").nth(1).expect("an [arm] table");
        let line = table.lines().find(|l| l.starts_with(&format!("{key} ="))).expect(key);
        let longer = text.replacen(line, &line.replacen(']', ", -5.0]", 1), 1);
        let err = Scenario::from_toml_str(&longer).unwrap_err().to_string();
        assert!(err.contains("invalid length 3") && err.contains("one per link"), "{key}: {err}");
        assert!(!err.contains('\n'), "{key}: {err}");
    }
}

#[test]
fn arm2_holds_the_contact_at_home_and_chatters_near_the_stretched_arm() {
    // What `steadyhand workspace arm2` maps: the constant model identified at the home pose
    // (28 cm) holds the contact there, but near full extension, where the arm is more than
    // twice as heavy along the push, the same model leaves a limit cycle; beyond reach there
    // is no pose, and from 39 cm straight ahead the wall is out of the arm's reach.
    let s = Scenario::preset("arm2").unwrap();
    let map = workspace_map(&s, CompensatorKind::Mmsp, &[0.28, 0.36, 0.39, 0.45], &[0.0]).unwrap();
    let verdict = |r: usize| match map.cell(r, 0).outcome {
        PoseOutcome::Judged { judgement } => Some(judgement.verdict),
        _ => None,
    };
    assert_eq!(verdict(0), Some(Verdict::Stable), "{:?}", map.cell(0, 0));
    assert_eq!(verdict(1), Some(Verdict::LimitCycle), "{:?}", map.cell(1, 0));
    assert_eq!(map.cell(2, 0).outcome, PoseOutcome::NoContact);
    assert_eq!(map.cell(3, 0).outcome, PoseOutcome::OutOfReach);
    let (_, heavy_home) = map.cell(0, 0).apparent_mass.unwrap();
    let (_, heavy_edge) = map.cell(1, 0).apparent_mass.unwrap();
    assert!(heavy_edge > 1.2 * heavy_home, "{heavy_home} → {heavy_edge} kg");
    // A scenario without an arm has no workspace.
    let err =
        workspace_map(&Scenario::preset("fig4").unwrap(), CompensatorKind::Mmsp, &[0.2], &[0.0])
            .unwrap_err()
            .to_string();
    assert!(err.contains("no [arm]"), "{err}");
    // And at home the run is the preset itself.
    let t = simulate(&s, CompensatorKind::Mmsp).unwrap();
    assert_eq!(t.dof, 2);
}
