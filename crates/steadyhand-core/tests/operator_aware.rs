//! Operator-aware MMSP (the hand estimate K̂_h, B̂_h in both model copies, `[model.hand]`)
//! against an impedance hand in contact with fig4's wall (presets `hand-contact`,
//! `hand-contact-aware`): plain MMSP chatters, the aware one holds the undelayed loop's force;
//! and the verdict against the zero-delay reference that tells them apart.

use steadyhand_core::analysis::HandImpedance;
use steadyhand_core::compensator::MmspEnvironmentHalf;
use steadyhand_core::delay::DelayProfile;
use steadyhand_core::operator::OperatorConfig;
use steadyhand_core::verdict::{self, Verdict};
use steadyhand_core::{
    CompensatorKind, CompensatorParams, EnvironmentHalf, ForwardSample, HandParams, Latest,
    Metrics, Scenario, Trace, Vector, simulate,
};

/// `hand-contact` with the hand (K_h, B_h), a round trip `round_trip` split evenly, and the
/// estimate `estimate` in `[model.hand]`.
fn scene(k_h: f64, b_h: f64, round_trip: f64, estimate: Option<HandParams>) -> Scenario {
    let mut s = Scenario::preset("hand-contact").unwrap();
    let OperatorConfig::Impedance { stiffness, damping, .. } = &mut s.operator else {
        panic!("hand-contact has an impedance hand");
    };
    (*stiffness, *damping) = (k_h, b_h);
    s.delays.tau1 = DelayProfile::Constant { delay: round_trip / 2.0 };
    s.delays.tau2 = DelayProfile::Constant { delay: round_trip / 2.0 };
    s.model.hand = estimate;
    s
}

/// Mean and standard deviation of F_e over the last 3 s (settled contact).
fn late_force(t: &Trace) -> (f64, f64) {
    let n = t.len();
    let late = &t.f_e[n - 3000..n];
    let mean = late.iter().sum::<f64>() / late.len() as f64;
    let var = late.iter().map(|f| (f - mean).powi(2)).sum::<f64>() / late.len() as f64;
    (mean, var.sqrt())
}

/// The undelayed loop's equilibrium force, from the scene's springs alone: the hand K_h pulls
/// toward 0.25 m, the coupling (1000 N/m) and the wall (3000 N/m at 0.20 m) push back in series.
fn equilibrium(k_h: f64) -> f64 {
    let series = 1.0 / (1.0 / 1000.0 + 1.0 / 3000.0);
    let x = (k_h * 0.25 + series * 0.2) / (k_h + series);
    k_h * (0.25 - x)
}

#[test]
fn a_matched_hand_estimate_holds_the_undelayed_force_where_plain_mmsp_chatters() {
    for (round_trip, k_h, b_h) in [
        (0.05, 200.0, 2.0),
        (0.05, 500.0, 5.0),
        (0.05, 1000.0, 5.0),
        (0.2, 200.0, 2.0),
        (0.2, 1000.0, 5.0),
    ] {
        let matched = Some(HandParams::fixed(k_h, b_h));
        let reference = simulate(&scene(k_h, b_h, 0.0, None), CompensatorKind::None).unwrap();
        let (f_ref, ref_std) = late_force(&reference);
        assert!(ref_std < 0.01 && (f_ref - equilibrium(k_h)).abs() < 0.01 * f_ref, "{f_ref}");

        let aware = simulate(&scene(k_h, b_h, round_trip, matched), CompensatorKind::Mmsp).unwrap();
        let (mean, std) = late_force(&aware);
        let case = format!("round trip {round_trip} s, K_h {k_h}, B_h {b_h}");
        assert!(std < 0.1, "{case}: aware F_e std {std} N");
        assert!((mean - f_ref).abs() < 0.05 * f_ref, "{case}: aware F_e {mean} N vs {f_ref} N");

        let plain = simulate(&scene(k_h, b_h, round_trip, None), CompensatorKind::Mmsp).unwrap();
        let (plain_mean, plain_std) = late_force(&plain);
        assert!(
            plain_std > 1.0 || (plain_mean - f_ref).abs() > 0.5 * f_ref,
            "{case}: plain MMSP was expected to chatter or feel a soft wall ({plain_mean} ± {plain_std} N)"
        );
    }
}

#[test]
fn with_a_matched_estimate_x_h_does_not_see_the_delay() {
    // M ẍ_h + B ẋ_h = K_h (x_d − x_h) + B_h (ẋ_d − ẋ_h): the same x_h at any round trip (to
    // rounding), although x_m and F_e differ.
    let hand = Some(HandParams::fixed(1000.0, 5.0));
    let near = simulate(&scene(1000.0, 5.0, 0.05, hand), CompensatorKind::Mmsp).unwrap();
    let far = simulate(&scene(1000.0, 5.0, 0.4, hand), CompensatorKind::Mmsp).unwrap();
    let worst = near.x_h.iter().zip(&far.x_h).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(worst < 1e-9, "x_h differs by {worst} m");
    let moved = near.x_m.iter().zip(&far.x_m).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(moved > 1e-4, "x_m should differ between the delays ({moved} m)");
}

#[test]
fn the_estimate_is_robust_from_sixty_percent_to_twice_the_true_hand() {
    // (At 1 kHz an estimate of half the hand loses stability in pockets of the round trip —
    // 50, 150 and 300 ms — where the linearized loop is only just stable, abscissa −0.9 1/s
    // at 50 ms; at 0.1 ms steps it holds there too. docs/ARCHITECTURE.md says so.)
    let reference = simulate(&scene(1000.0, 5.0, 0.0, None), CompensatorKind::None).unwrap();
    let (f_ref, _) = late_force(&reference);
    for round_trip in [0.05, 0.15, 0.2] {
        for ratio in [0.6, 2.0] {
            let estimate = HandParams::fixed(ratio * 1000.0, ratio * 5.0);
            let t =
                simulate(&scene(1000.0, 5.0, round_trip, Some(estimate)), CompensatorKind::Mmsp)
                    .unwrap();
            let (mean, std) = late_force(&t);
            let case = format!("round trip {round_trip} s, estimate ×{ratio}");
            assert!(std < 0.1, "{case}: F_e std {std} N");
            assert!((mean - f_ref).abs() < 0.05 * f_ref, "{case}: F_e {mean} N vs {f_ref} N");
        }
    }
}

#[test]
fn no_estimate_is_plain_mmsp_bit_for_bit_and_the_presets_say_what_they_are() {
    let plain = Scenario::preset("hand-contact").unwrap();
    assert_eq!(plain.model.hand, None);
    let aware = Scenario::preset("hand-contact-aware").unwrap();
    assert_eq!(aware.model.hand, Some(HandParams::fixed(1000.0, 5.0)));
    // A zero estimate is written out but is plain MMSP's arithmetic only up to signed zeros;
    // no estimate at all is plain MMSP exactly, which is what fig4–6 keep.
    let fig4 = Scenario::preset("fig4").unwrap();
    assert_eq!(fig4.model.hand, None);
    let text = aware.to_toml_string().unwrap();
    assert!(text.contains("[model.hand]"), "{text}");
    assert_eq!(Scenario::from_toml_str(&text).unwrap(), aware);
}

#[test]
fn a_bad_hand_estimate_is_a_one_line_error_naming_the_field() {
    for (text, expected) in [
        ("stiffness = -1.0", "model.hand.stiffness"),
        ("damping = nan", "model.hand.damping"),
        ("stiffness = 1e300", "model.hand.stiffness"),
        ("spring = 3.0", "spring"),
        ("estimate = \"learned\"", "learned"),
        ("estimate = \"online\"\nmax_stiffness = 1e300", "model.hand.max_stiffness"),
        ("estimate = \"online\"\nmax_damping = -1.0", "model.hand.max_damping"),
        ("estimate = \"online\"\nforgetting_time = inf", "model.hand.forgetting_time"),
        ("estimate = \"online\"\nrate_time = 0.0", "model.hand.rate_time"),
        ("estimate = \"online\"\nstiffness = 6000.0", "model.hand"),
    ] {
        let mut toml = Scenario::preset("hand-contact").unwrap().to_toml_string().unwrap();
        toml.push_str(&format!("\n[model.hand]\n{text}\n"));
        let err = Scenario::from_toml_str(&toml).unwrap_err().to_string();
        assert!(err.contains(expected) && !err.contains('\n'), "{text}: {err}");
    }
}

#[test]
fn the_reference_verdict_is_not_fooled_by_an_impedance_hand() {
    let plain = Scenario::preset("hand-contact").unwrap();
    let aware = Scenario::preset("hand-contact-aware").unwrap();
    let judged = |s: &Scenario, kind| {
        let trace = simulate(s, kind).unwrap();
        (Metrics::of(&trace), verdict::judge(s, &trace).unwrap())
    };
    // `none` against the hand: the force-ratio verdict says bounded (the hand's force grows
    // with the instability), the reference says divergent.
    let (none_metrics, none) = judged(&plain, CompensatorKind::None);
    assert!(none_metrics.bounded, "the ratio verdict is the one fooled here");
    assert_eq!(none.verdict, Verdict::Divergent, "{none:?}");
    let (_, mmsp) = judged(&plain, CompensatorKind::Mmsp);
    assert_eq!(mmsp.verdict, Verdict::LimitCycle, "{mmsp:?}");
    let (_, aware_mmsp) = judged(&aware, CompensatorKind::Mmsp);
    assert_eq!(aware_mmsp.verdict, Verdict::Stable, "{aware_mmsp:?}");
    assert!(aware_mmsp.chatter < 0.05 * mmsp.chatter, "{aware_mmsp:?} vs {mmsp:?}");
}

#[test]
fn the_papers_presets_keep_their_verdicts_under_the_reference() {
    for name in ["fig4", "fig5-tau1", "fig5-tau2", "fig5-both", "fig6"] {
        let s = Scenario::preset(name).unwrap();
        let mmsp = verdict::judge(&s, &simulate(&s, CompensatorKind::Mmsp).unwrap()).unwrap();
        assert_eq!(mmsp.verdict, Verdict::Stable, "{name}: {mmsp:?}");
        let none = verdict::judge(&s, &simulate(&s, CompensatorKind::None).unwrap()).unwrap();
        assert_eq!(none.verdict, Verdict::Divergent, "{name}: {none:?}");
        // A periodic force operator never lets the reference settle: the bounds judge alone.
        assert_eq!(mmsp.settled_steps, 0, "{name}");
    }
    // The hand holding its target settles the reference for most of the run.
    let s = Scenario::preset("hand-contact").unwrap();
    let mmsp = verdict::judge(&s, &simulate(&s, CompensatorKind::Mmsp).unwrap()).unwrap();
    assert!(mmsp.settled_steps > s.steps() / 2, "{mmsp:?}");
}

#[test]
fn an_online_estimate_finds_the_hand_and_then_holds_the_undelayed_force() {
    for (round_trip, k_h, b_h) in
        [(0.05, 200.0, 2.0), (0.05, 1000.0, 5.0), (0.2, 200.0, 2.0), (0.2, 1000.0, 5.0)]
    {
        let reference = simulate(&scene(k_h, b_h, 0.0, None), CompensatorKind::None).unwrap();
        let (f_ref, _) = late_force(&reference);
        let online = scene(k_h, b_h, round_trip, Some(HandParams::online()));
        let t = simulate(&online, CompensatorKind::Mmsp).unwrap();
        // After the 2 s convergence window (and the 1 s reach): the last 3 s of 10.
        let (mean, std) = late_force(&t);
        let case = format!("round trip {round_trip} s, K_h {k_h}, B_h {b_h}");
        assert!(std < 0.1, "{case}: online F_e std {std} N");
        assert!((mean - f_ref).abs() < 0.05 * f_ref, "{case}: online F_e {mean} N vs {f_ref} N");
    }
}

#[test]
fn an_online_estimate_against_a_pure_force_stays_near_zero_and_leaves_the_papers_runs_as_they_were()
{
    // The acceptance: a force-source operator with the estimator on gives fig4–6
    // within 2 % of plain MMSP, because the estimate stays near 0 (docs/ARCHITECTURE.md,
    // "Operator-aware MMSP": the fit sees only how F_h answers the device's quick motion).
    for name in ["fig4", "fig5-tau1", "fig5-tau2", "fig5-both", "fig6"] {
        let plain = Scenario::preset(name).unwrap();
        let mut online = plain.clone();
        online.model.hand = Some(HandParams::online());
        let t = simulate(&online, CompensatorKind::Mmsp).unwrap();
        assert_eq!(t.hand.len(), t.len(), "{name}: one estimate per step");
        let largest = t.hand.iter().map(|h| h.stiffness.max(10.0 * h.damping)).fold(0.0, f64::max);
        assert!(largest < 2.0, "{name}: the estimate reached {largest} N/m (or 10× N·s/m)");
        let (a, b) =
            (Metrics::of(&simulate(&plain, CompensatorKind::Mmsp).unwrap()), Metrics::of(&t));
        for (metric, x, y) in [
            ("peak_f_e", a.peak_f_e, b.peak_f_e),
            ("peak_x_m", a.peak_x_m, b.peak_x_m),
            ("peak_penetration", a.peak_penetration, b.peak_penetration),
            ("force_error_rms", a.force_error_rms, b.force_error_rms),
            ("contact_discrepancy_rms", a.contact_discrepancy_rms, b.contact_discrepancy_rms),
            ("contact_fraction", a.contact_fraction, b.contact_fraction),
        ] {
            assert!((y - x).abs() <= 0.02 * x.abs(), "{name}: {metric} {y} online vs {x} plain");
        }
    }
}

#[test]
fn an_online_estimate_finds_the_hand_it_is_coupled_to() {
    // Not only a force that holds (the test above): the estimate itself lands near the hand,
    // and it does so from the contact's transients — before contact (the free reach) it has
    // nothing to fit and stays low.
    for (round_trip, k_h, b_h) in [(0.05, 200.0, 2.0), (0.2, 200.0, 2.0), (0.2, 1000.0, 5.0)] {
        let t = simulate(
            &scene(k_h, b_h, round_trip, Some(HandParams::online())),
            CompensatorKind::Mmsp,
        )
        .unwrap();
        let last = t.hand[t.len() - 1];
        let case = format!("round trip {round_trip} s, K_h {k_h}");
        assert!(
            (0.5 * k_h..=1.5 * k_h).contains(&last.stiffness),
            "{case}: K̂_h {} N/m at the end",
            last.stiffness
        );
        assert!(last.damping <= 2.0 * b_h, "{case}: B̂_h {} N·s/m", last.damping);
        assert!(
            t.hand[200].stiffness < 0.2 * k_h,
            "{case}: K̂_h {} N/m at 0.2 s",
            t.hand[200].stiffness
        );
    }
}

#[test]
fn the_ve_copy_follows_the_estimate_each_sample_carries_within_its_own_limits() {
    // Live, the estimate reaches the VE in each DeviceState; its copy x_s must then run the
    // device copy's parameters whatever the VE was given itself, and no further than its own
    // [model.hand] limits (5000 N/m, 50 N·s/m by default), whatever a sample says.
    let dt = 0.001;
    let base = Scenario::preset("hand-contact").unwrap().compensator_params();
    let run = |params: &CompensatorParams, carried: Option<HandImpedance>| {
        let mut half = MmspEnvironmentHalf::<1>::new(params, dt).unwrap();
        let sample = ForwardSample {
            x: Vector::<1>::zeros(),
            v: Vector::<1>::zeros(),
            energy: 0.0,
            hand: carried,
        };
        (0..500)
            .map(|_| {
                let (x_mr, _) = half.reference(&Latest::of(sample));
                half.feedback(&Vector::<1>::from_element(5.0));
                x_mr[0]
            })
            .collect::<Vec<_>>()
    };
    let with_fixed = |k: f64, b: f64| {
        let mut p = base;
        p.hand = Some(HandParams::fixed(k, b));
        p
    };
    let sent = HandImpedance { stiffness: 800.0, damping: 4.0 };
    // No estimate of its own: the VE's copy runs the carried one, exactly.
    assert_eq!(run(&base, Some(sent)), run(&with_fixed(800.0, 4.0), None));
    assert_ne!(run(&base, Some(sent)), run(&base, None), "the estimate changes x_s");
    // An absurd estimate is held to the limits.
    let absurd = HandImpedance { stiffness: 1e12, damping: 1e9 };
    assert_eq!(run(&base, Some(absurd)), run(&with_fixed(5000.0, 50.0), None));
    let mut tight = base;
    tight.hand =
        Some(HandParams { max_stiffness: 300.0, max_damping: 1.0, ..HandParams::online() });
    assert_eq!(run(&tight, Some(sent)), run(&with_fixed(300.0, 1.0), None));
}
