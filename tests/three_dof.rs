//! A 3-DOF contact with a diagonal wall reproduces the 1-DOF result along the wall normal.

use steadyhand::{CompensatorKind, Scenario, simulate};

/// The preset `fig4-3dof` (fig4 with its wall and force on the diagonal) over as long as `one`.
fn diagonal(one: &Scenario) -> Scenario {
    let mut s = Scenario::preset("fig4-3dof").unwrap();
    s.duration = one.duration;
    s
}

#[test]
fn diagonal_wall_contact_matches_one_dof_along_the_normal() {
    for kind in [CompensatorKind::Mmsp, CompensatorKind::None] {
        let mut one = Scenario::preset("fig4").unwrap();
        one.duration = if kind == CompensatorKind::Mmsp { 20.0 } else { 4.0 };
        let three = diagonal(&one);
        let t1 = simulate(&one, kind).unwrap();
        let t3 = simulate(&three, kind).unwrap();
        assert_eq!(t3.len(), t1.len());
        let d = 1.0 / 3f64.sqrt();
        let mut worst_along = 0.0f64;
        let mut worst_across = 0.0f64;
        for name in ["x_m", "x_h", "x_mr", "x_e", "f_e", "f_e_recv"] {
            let c1 = t1.column(name).unwrap();
            let c3 = t3.column(name).unwrap();
            let scale = c1.iter().fold(1.0f64, |m, v| m.max(v.abs()));
            for k in 0..t1.len() {
                let v = &c3[3 * k..3 * k + 3];
                let along = (v[0] + v[1] + v[2]) * d;
                worst_along = worst_along.max((along - c1[k]).abs() / scale);
                let across = v.iter().map(|c| (c - along * d).abs()).fold(0.0, f64::max);
                worst_across = worst_across.max(across / scale);
            }
        }
        assert!(worst_along < 1e-9, "{kind}: along-normal mismatch {worst_along}");
        assert!(worst_across < 1e-9, "{kind}: motion left the diagonal {worst_across}");
        assert!(t1.x_e.iter().any(|x| *x > 0.2), "the 1-DOF probe must touch the wall");
    }
}
