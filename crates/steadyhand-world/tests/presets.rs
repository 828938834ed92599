//! The rigid presets show the paper's claims in a shared rigid world: with MMSP every user
//! stays bounded over 60 s and the task gets done; without compensation the same scenes go
//! unstable; and each user's x_h is theirs alone (eq. 4).

use steadyhand_core::{CompensatorKind, Metrics, Scenario, Trace, simulate as alone};
use steadyhand_world::{SharedRun, simulate};

fn run(name: &str, kind: CompensatorKind, duration: f64) -> SharedRun {
    let mut s = Scenario::preset(name).unwrap();
    s.duration = duration;
    simulate(&s, &[kind]).unwrap()
}

/// Checks of a bounded MMSP user: the verdict, finite values, the force kick.
fn assert_bounded(run: &SharedRun, what: &str) {
    for (name, trace) in run.names.iter().zip(&run.users) {
        let m = Metrics::of(trace);
        assert!(m.bounded, "{what}, {name}: {m:?}");
        assert_eq!(m.steps, 60_000, "{what}, {name}");
        assert!(trace.f_e.iter().chain(&trace.x_e).all(|x| x.is_finite()), "{what}, {name}");
        // Eq. (8): in steady contact F_e → F_h(t − τ1); the kicks stay well under the limit.
        assert!(m.force_ratio < 3.0, "{what}, {name}: force ratio {}", m.force_ratio);
    }
    let e = run.energy.as_ref().unwrap();
    assert!(e.generated_max <= 1e-9, "{what}: the world produced {} J", e.generated_max);
    assert!(e.burst_max <= 1e-3, "{what}: a burst of {} J", e.burst_max);
    println!("{what}: {e:?}");
}

/// Checks of the uncompensated run of a scene: every user unbounded.
fn assert_unbounded(run: &SharedRun, what: &str) {
    for (name, trace) in run.names.iter().zip(&run.users) {
        let m = Metrics::of(trace);
        assert!(!m.bounded, "{what}, {name} should be unbounded: {m:?}");
        println!(
            "{what}, {name}: peak F_e {:.1} N, force ratio {:.1}, peak x_m {:.2} m",
            m.peak_f_e, m.force_ratio, m.peak_x_m
        );
    }
}

/// The horizontal position of user i's probe in the world at step k (origin + x_e).
fn probe_x(s: &Scenario, trace: &Trace, i: usize, k: usize) -> f64 {
    s.user_origins()[i][0] + trace.x_e[3 * k]
}

#[test]
fn shared_push_with_mmsp_is_bounded_and_brings_the_box_to_the_target() {
    let run = run("shared-push", CompensatorKind::Mmsp, 60.0);
    assert_bounded(&run, "shared-push/mmsp");
    let target = run.target_distance.unwrap();
    assert!(target.reached(), "{target:?}");
    // It got there within 10 s and stayed: pressed on the stop, it does not bounce off.
    let box_track = run.bodies.iter().find(|b| b.name == "box").unwrap();
    for (k, p) in box_track.positions.iter().enumerate().skip(10_000) {
        assert!((p[0] - 0.30).abs() < 0.01, "step {k}: box at {p:?}");
        assert!((p[2] - 0.05).abs() < 0.002, "step {k}: the box stays on the floor: {p:?}");
    }
    // Both users pushed it: each one's probe is on the box at the end, pressing.
    for (name, trace) in run.names.iter().zip(&run.users) {
        let k = trace.t.len() - 1;
        assert!(trace.f_e[3 * k] > 1.0, "{name} presses at the end: {} N", trace.f_e[3 * k]);
        // The metrics see the contact the rigid world found: on the box nearly all the run,
        // never sunk in by more than a millimetre.
        let m = Metrics::of(trace);
        assert!(m.contact_fraction > 0.9, "{name}: in contact {} of the run", m.contact_fraction);
        assert!(m.peak_penetration < 1e-3, "{name}: sank {} m into the box", m.peak_penetration);
        assert!(trace.contacts[k].touching, "{name} touches the box at the end");
    }
}

#[test]
fn shared_push_without_compensation_is_not_bounded() {
    assert_unbounded(&run("shared-push", CompensatorKind::None, 60.0), "shared-push/none");
}

#[test]
fn shared_squeeze_with_mmsp_lifts_and_holds_the_box_until_the_release() {
    let s = Scenario::preset("shared-squeeze").unwrap();
    let run = run("shared-squeeze", CompensatorKind::Mmsp, 60.0);
    assert_bounded(&run, "shared-squeeze/mmsp");
    let z0 = 0.03;
    let box_track = run.bodies.iter().find(|b| b.name == "box").unwrap();
    let z = |k: usize| box_track.positions[k][2];
    // Lifted by a clear margin (≈ 13 cm planned by the squeeze profile)…
    let top = (0..60_000).map(z).fold(f64::MIN, f64::max);
    assert!(top > z0 + 0.10, "lifted to z = {top}");
    // …and held up from the end of the lift (6 s) to the release (50 s), hovering within
    // 1 cm, between the two probes, which still touch it.
    let (left, right) = (&run.users[0], &run.users[1]);
    for k in (7_000..50_000).step_by(100) {
        assert!(z(k) > z0 + 0.10 && (z(k) - z(7_000)).abs() < 0.01, "step {k}: z = {}", z(k));
        let x = box_track.positions[k][0];
        let (l, r) = (probe_x(&s, left, 0, k), probe_x(&s, right, 1, k));
        assert!(l < x - 0.03 && x + 0.03 < r, "step {k}: box at {x} not between {l} and {r}");
        assert!(r - l < 0.06 + 2.0 * 0.015 + 0.002, "step {k}: the probes let go ({l}, {r})");
        // The world's own contact solver says the same: both probes push on the box.
        assert!(left.contacts[k].touching && right.contacts[k].touching, "step {k}: contact");
    }
    // The scripted release (50–52 s) puts it back down.
    assert!((z(59_999) - z0).abs() < 0.002, "after the release: z = {}", z(59_999));
}

#[test]
fn shared_squeeze_without_compensation_is_not_bounded() {
    assert_unbounded(&run("shared-squeeze", CompensatorKind::None, 60.0), "shared-squeeze/none");
}

#[test]
fn with_matched_models_each_users_x_h_is_their_free_space_x_h() {
    // Eq. (4): with MMSP and M̂ = M, x_h is the model's answer to that user's F_h alone: the
    // same as that user alone in free space, whatever the rigid world and the other user do.
    for name in ["shared-push", "shared-squeeze"] {
        let mut s = Scenario::preset(name).unwrap();
        s.duration = 10.0;
        let shared = simulate(&s, &[CompensatorKind::Mmsp]).unwrap();
        for (i, user) in s.user_scenarios().unwrap().iter().enumerate() {
            let free = alone(user, CompensatorKind::Mmsp).unwrap();
            let worst = free
                .x_h
                .iter()
                .zip(&shared.users[i].x_h)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(worst < 1e-12, "{name}, user {i}: x_h differs by {worst} m");
            // …while the world pushed back on them (so the check is not vacuous).
            let felt = shared.users[i].f_e_recv.iter().fold(0.0f64, |m, f| m.max(f.abs()));
            assert!(felt > 1.0, "{name}, user {i} felt the world: {felt} N");
            let moved =
                shared.users[i].x_m.iter().zip(&free.x_m).any(|(a, b)| (a - b).abs() > 1e-3);
            assert!(moved, "{name}, user {i}: the device did feel the contact");
        }
    }
}
