//! The linear analysis: Padé coefficients, polynomial roots, the characteristic polynomials
//! against the transfer functions they come from, and the verdict against the time domain.

use nalgebra::Complex;
use steadyhand_core::analysis::{
    DelayApproximation, HandImpedance, LinearLoop, LoopStability, Poly, StabilityMap,
    pade_coefficients,
};
use steadyhand_core::environment::WallParams;
use steadyhand_core::{
    CompensatorKind, DelayProfile, MassDamperParams, Metrics, OperatorConfig, Scenario, Signal,
    simulate,
};

fn factorial(n: u32) -> f64 {
    (1..=n as u128).product::<u128>() as f64
}

#[test]
fn pade_coefficients_match_the_closed_form_for_orders_1_to_6() {
    for n in 1..=6u32 {
        let c = pade_coefficients(n as usize);
        assert_eq!(c.len(), n as usize + 1);
        for k in 0..=n {
            let closed = factorial(2 * n - k) * factorial(n)
                / (factorial(2 * n) * factorial(k) * factorial(n - k));
            let got = c[k as usize];
            assert!((got - closed).abs() <= 1e-14 * closed, "n {n}, k {k}: {got} vs {closed}");
        }
    }
    // The textbook low orders, written out.
    assert_eq!(pade_coefficients(1), vec![1.0, 0.5]);
    let c2 = pade_coefficients(2);
    assert!((c2[1] - 0.5).abs() < 1e-16 && (c2[2] - 1.0 / 12.0).abs() < 1e-16);
}

#[test]
fn pade_approximant_is_an_all_pass_matching_the_delay_at_low_frequency() {
    let tau = 0.7;
    for order in 1..=6 {
        let (num, den) = DelayApproximation::Pade { order }.of_delay(tau).unwrap();
        assert_eq!((num.degree(), den.degree()), (order, order));
        for w in [0.01, 0.3, 1.0 / tau, 5.0, 50.0] {
            let s = Complex::new(0.0, w);
            let h = num.eval(s) / den.eval(s);
            assert!((h.norm() - 1.0).abs() < 1e-12, "order {order}, ω {w}: |H| = {}", h.norm());
        }
        // Error against e^{−jωτ} at ωτ = 0.5 shrinks like (ωτ)^{2n+1}.
        let s = Complex::new(0.0, 0.5 / tau);
        let err = (num.eval(s) / den.eval(s) - (-s * tau).exp()).norm();
        assert!(err < 0.5f64.powi(2 * order as i32 + 1), "order {order}: error {err}");
    }
    // The paper's cascade form is an all-pass too, and converges more slowly.
    let s = Complex::new(0.0, 2.0 / tau);
    let exact = (-s * tau).exp();
    let err = |a: DelayApproximation| {
        let (n, d) = a.of_delay(tau).unwrap();
        (n.eval(s) / d.eval(s) - exact).norm()
    };
    assert!(
        err(DelayApproximation::Pade { order: 4 }) < err(DelayApproximation::Cascade { order: 4 })
    );
    assert!(DelayApproximation::Pade { order: 0 }.of_delay(1.0).is_err());
    assert!(DelayApproximation::Pade { order: 4 }.of_delay(-1.0).is_err());
}

fn assert_roots(p: &Poly, expected: &[Complex<f64>]) {
    let mut got = p.roots().unwrap();
    assert_eq!(got.len(), expected.len());
    for e in expected {
        let (i, d) = got
            .iter()
            .enumerate()
            .map(|(i, g)| (i, (g - e).norm()))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        assert!(d <= 1e-9 * (1.0 + e.norm()), "root {e} recovered as {} (error {d})", got[i]);
        got.remove(i);
    }
}

#[test]
fn roots_of_known_polynomials_are_recovered_to_1e_9() {
    let c = |re: f64, im: f64| Complex::new(re, im);
    // (s + 1)(s + 2)(s + 3)
    assert_roots(
        &Poly::new(vec![6.0, 11.0, 6.0, 1.0]),
        &[c(-1.0, 0.0), c(-2.0, 0.0), c(-3.0, 0.0)],
    );
    // (s² + 2s + 5)(s − 3)(2s + 1): a complex pair, a right-half-plane root, a leading 2.
    let p = Poly::new(vec![5.0, 2.0, 1.0])
        .mul(&Poly::new(vec![-3.0, 1.0]))
        .mul(&Poly::new(vec![1.0, 2.0]));
    assert_roots(&p, &[c(-1.0, 2.0), c(-1.0, -2.0), c(3.0, 0.0), c(-0.5, 0.0)]);
    // Six orders of magnitude apart, as in a loop with a slow and a fast mode.
    let p = Poly::from_roots(&[-1e-3, -10.0, -1e3]);
    assert_roots(&p, &[c(-1e-3, 0.0), c(-10.0, 0.0), c(-1e3, 0.0)]);
    // Lightly damped pairs at 3 and 60 rad/s and exact roots at the origin.
    let pair = |z: f64, w: f64| Poly::new(vec![w * w, 2.0 * z * w, 1.0]);
    let p = pair(0.05, 3.0).mul(&pair(0.01, 60.0)).mul(&Poly::new(vec![0.0, 0.0, 1.0]));
    let r = |z: f64, w: f64, sign: f64| c(-z * w, sign * w * (1.0 - z * z).sqrt());
    assert_roots(
        &p,
        &[
            r(0.05, 3.0, 1.0),
            r(0.05, 3.0, -1.0),
            r(0.01, 60.0, 1.0),
            r(0.01, 60.0, -1.0),
            c(0.0, 0.0),
            c(0.0, 0.0),
        ],
    );
    // Integers 1..8.
    let roots: Vec<f64> = (1..=8).map(f64::from).collect();
    let expected: Vec<_> = roots.iter().map(|x| c(*x, 0.0)).collect();
    assert_roots(&Poly::from_roots(&roots), &expected);
}

fn fig4_loop() -> LinearLoop {
    LinearLoop::from_scenario(&Scenario::preset("fig4").unwrap()).unwrap()
}

/// 1 + α E M̂ + α E (M − M̂) e^{−sT} (MMSP), 1 + α e^{−sT} M E (none) and the Smith form,
/// evaluated directly from the transfer functions at a complex s, the delay replaced by its
/// rational approximation.
fn denominator(
    lp: &LinearLoop,
    kind: CompensatorKind,
    approx: DelayApproximation,
    s: Complex<f64>,
) -> Complex<f64> {
    let one = Complex::new(1.0, 0.0);
    let (kh, bh) = lp.hand.map_or((0.0, 0.0), |h| (h.stiffness, h.damping));
    let m = one / (s * s * lp.device.mass + s * (lp.device.friction + bh) + kh);
    let m_hat = one / (s * s * lp.model.mass + s * lp.model.friction);
    let e = &lp.environment;
    let coupling = s * e.coupling_damping + e.coupling_stiffness;
    let probe = s * s * e.probe_mass + s * (e.probe_damping + e.wall_damping) + e.wall_stiffness;
    let env = coupling * probe / (coupling + probe);
    let delay = |tau: f64| {
        let (n, d) = approx.of_delay(tau).unwrap();
        n.eval(s) / d.eval(s)
    };
    let a = lp.alpha;
    match kind {
        CompensatorKind::None => one + delay(lp.round_trip) * m * env * a,
        CompensatorKind::Mmsp => {
            one + env * m_hat * a + env * (m - m_hat) * delay(lp.round_trip) * a
        }
        CompensatorKind::Smith => {
            one + env * m_hat * (one - delay(lp.delay_estimate)) * a
                + env * m * delay(lp.round_trip) * a
        }
        _ => unreachable!(),
    }
}

#[test]
fn characteristic_polynomials_are_the_transfer_function_denominators() {
    // χ(s) must equal the denominator of F_e/F_h times the product of the denominators it was
    // multiplied by: compare χ(s₁)/χ(s₂) with the same ratio of the direct expressions times
    // that product, at points where nothing vanishes.
    let mut lp = fig4_loop().with_model_ratios(1.4, 0.6);
    lp.delay_estimate = 1.1;
    let approx = DelayApproximation::Pade { order: 3 };
    for hand in [None, Some(HandImpedance { stiffness: 200.0, damping: 2.0 })] {
        lp.hand = hand;
        for kind in [CompensatorKind::None, CompensatorKind::Mmsp, CompensatorKind::Smith] {
            let chi = lp.characteristic_polynomial(kind, approx).unwrap();
            let points =
                [Complex::new(0.3, 1.7), Complex::new(-2.0, 40.0), Complex::new(5.0, -0.5)];
            let scale: Vec<Complex<f64>> = points
                .iter()
                .map(|&s| {
                    let (kh, bh) = hand.map_or((0.0, 0.0), |h| (h.stiffness, h.damping));
                    let d = s * s * lp.device.mass + s * (lp.device.friction + bh) + kh;
                    let d_hat = s * s * lp.model.mass + s * lp.model.friction;
                    let e = &lp.environment;
                    let de = s * s * e.probe_mass
                        + s * (e.probe_damping + e.wall_damping + e.coupling_damping)
                        + e.wall_stiffness
                        + e.coupling_stiffness;
                    let den = |tau: f64| approx.of_delay(tau).unwrap().1.eval(s);
                    let mut product = d * de * den(lp.round_trip);
                    if kind != CompensatorKind::None {
                        product *= d_hat;
                    }
                    if kind == CompensatorKind::Smith {
                        product *= den(lp.delay_estimate);
                    }
                    denominator(&lp, kind, approx, s) * product
                })
                .collect();
            for (s, expected) in points.iter().zip(&scale) {
                let got = chi.eval(*s);
                let err = (got - expected).norm() / expected.norm();
                assert!(
                    err < 1e-9,
                    "{kind}, hand {hand:?}, s = {s}: χ = {got}, expected {expected}"
                );
            }
        }
    }
    assert!(lp.characteristic_polynomial(CompensatorKind::Wave, approx).is_err());
}

#[test]
fn mmsp_with_a_matched_model_is_stable_for_any_delay_and_none_is_not() {
    let approx = DelayApproximation::Pade { order: 6 };
    let mut lp = fig4_loop();
    for t in [0.01, 0.1, 0.5, 1.5, 5.0] {
        lp.round_trip = t;
        assert!(LoopStability::of(&lp, CompensatorKind::Mmsp, approx).unwrap().stable, "T {t}");
        lp.delay_estimate = t;
        assert!(LoopStability::of(&lp, CompensatorKind::Smith, approx).unwrap().stable, "T {t}");
        if t >= 0.1 {
            assert!(
                !LoopStability::of(&lp, CompensatorKind::None, approx).unwrap().stable,
                "T {t}"
            );
        }
    }
}

#[test]
fn smith_with_the_exact_estimate_shares_the_mmsp_roots() {
    let approx = DelayApproximation::Pade { order: 4 };
    let mut lp = fig4_loop().with_model_ratios(1.3, 0.7);
    lp.delay_estimate = lp.round_trip;
    let mmsp = lp.characteristic_polynomial(CompensatorKind::Mmsp, approx).unwrap();
    let smith = lp.characteristic_polynomial(CompensatorKind::Smith, approx).unwrap();
    for r in mmsp.roots().unwrap() {
        let size: f64 =
            smith.coeffs().iter().enumerate().map(|(i, c)| c.abs() * r.norm().powi(i as i32)).sum();
        assert!(smith.eval(r).norm() <= 1e-8 * size, "MMSP root {r} is not a Smith root");
    }
    // A wrong estimate moves them.
    lp.delay_estimate = 0.5 * lp.round_trip;
    let wrong = lp.characteristic_polynomial(CompensatorKind::Smith, approx).unwrap();
    let roots = mmsp.roots().unwrap();
    let moved = roots
        .iter()
        .filter(|r| {
            let size: f64 = wrong
                .coeffs()
                .iter()
                .enumerate()
                .map(|(i, c)| c.abs() * r.norm().powi(i as i32))
                .sum();
            wrong.eval(**r).norm() > 1e-6 * size
        })
        .count();
    assert!(2 * moved > roots.len(), "only {moved} of {} roots moved", roots.len());
}

#[test]
fn friction_overestimate_beyond_twice_b_is_unstable_once_the_delay_is_long() {
    // In the linear-loop docs' terms, the delayed term over the undelayed one tends to
    // (B̂ − B)/B as s → 0. With b̂ > 2b its magnitude exceeds 1 at low frequency, so once the
    // delay is long enough for the phase −ωT to reach −π there (ω = π/T), the loop is
    // unstable; b̂ < 2b (with m̂ = m) stays stable at every delay. Short delays tolerate more.
    let approx = DelayApproximation::Pade { order: 4 };
    let at = |t: f64, fr: f64| {
        let mut lp = fig4_loop().with_model_ratios(1.0, fr);
        lp.round_trip = t;
        LoopStability::of(&lp, CompensatorKind::Mmsp, approx).unwrap()
    };
    for t in [1.5, 5.0] {
        assert!(at(t, 1.8).stable, "T {t}: b̂ = 1.8 b should be stable ({:?})", at(t, 1.8));
        assert!(!at(t, 2.2).stable, "T {t}: b̂ = 2.2 b should be unstable ({:?})", at(t, 2.2));
    }
    assert!(at(0.2, 2.2).stable, "at T = 0.2 s, π/T lies where the ratio is below 1 again");
}

#[test]
fn the_impedance_hand_brings_the_delay_back_into_mmsp() {
    // With a pure force input a matched MMSP is stable at every delay; with a stiff hand the
    // model no longer matches the loop the device is in (D̂ − D_h = −(B_h s + K_h)).
    let approx = DelayApproximation::Pade { order: 8 };
    let mut lp = fig4_loop();
    lp.hand = Some(HandImpedance { stiffness: 200.0, damping: 2.0 });
    lp.round_trip = 0.02;
    assert!(LoopStability::of(&lp, CompensatorKind::Mmsp, approx).unwrap().stable);
    lp.round_trip = 0.2;
    assert!(!LoopStability::of(&lp, CompensatorKind::Mmsp, approx).unwrap().stable);
    lp.hand = None;
    assert!(LoopStability::of(&lp, CompensatorKind::Mmsp, approx).unwrap().stable);
}

/// fig4's device, coupling and probe against a *bilateral* linear spring: two opposing walls
/// at x = 0 (undamped, so that together they are exactly F = −K_e x), which the probe never
/// leaves; delays T/2 each; fine steps so that the continuous-time analysis applies.
fn spring_scenario(
    mass_ratio: f64,
    friction_ratio: f64,
    t: f64,
    hand: Option<HandImpedance>,
) -> Scenario {
    let mut s = Scenario::preset("fig4").unwrap();
    s.dt = 2e-4;
    s.duration = 8.0;
    s.model = MassDamperParams {
        mass: mass_ratio * s.device.mass,
        friction: friction_ratio * s.device.friction,
    }
    .into();
    s.environment.walls = vec![
        WallParams { position: vec![0.0], normal: vec![-1.0], stiffness: 3000.0, damping: 0.0 },
        WallParams { position: vec![0.0], normal: vec![1.0], stiffness: 3000.0, damping: 0.0 },
    ];
    s.operator = match hand {
        None => OperatorConfig::Force {
            signal: Signal::Sinusoid { amplitude: 1.0, frequency: 0.25, phase: 0.0, offset: 0.0 },
            direction: None,
        },
        Some(h) => OperatorConfig::Impedance {
            stiffness: h.stiffness,
            damping: h.damping,
            target: Signal::Sinusoid { amplitude: 0.01, frequency: 0.25, phase: 0.0, offset: 0.0 },
            direction: None,
            origin: None,
        },
    };
    s.delays.tau1 = DelayProfile::Constant { delay: t / 2.0 };
    s.delays.tau2 = DelayProfile::Constant { delay: t / 2.0 };
    s
}

/// Points closer to the boundary than this (|max Re s| in 1/s) are not compared: over the
/// 8 s run a mode growing or decaying that slowly changes by less than e^8, which the
/// bounded rule (10× the operator force) cannot tell from a transient, and Padé and sampling
/// errors move the boundary by about this much.
const BOUNDARY_MARGIN: f64 = 1.0;

#[test]
fn linear_analysis_agrees_with_the_time_domain_away_from_the_boundary() {
    // T up to 50 ms with Padé-4 keeps n/T ≥ 80 rad/s above the contact resonance (≈ 40–60
    // rad/s) where the model-error instability lives; see the pade module docs.
    let approx = DelayApproximation::Pade { order: 4 };
    let (mut compared, mut stable, mut unstable, mut skipped) = (0, 0, 0, 0);
    for t in [0.02, 0.05] {
        for mr in [0.5, 1.0, 1.5, 2.0, 3.0] {
            for fr in [0.5, 1.0, 2.0, 3.0] {
                let s = spring_scenario(mr, fr, t, None);
                let lp = LinearLoop::from_scenario(&s).unwrap();
                let predicted = LoopStability::of(&lp, CompensatorKind::Mmsp, approx).unwrap();
                if predicted.abscissa.abs() < BOUNDARY_MARGIN {
                    skipped += 1;
                    continue;
                }
                let m = Metrics::of(&simulate(&s, CompensatorKind::Mmsp).unwrap());
                assert_eq!(
                    predicted.stable, m.bounded,
                    "T {t}, m̂/m {mr}, b̂/b {fr}: abscissa {} but simulated force ratio {}",
                    predicted.abscissa, m.force_ratio
                );
                compared += 1;
                if predicted.stable { stable += 1 } else { unstable += 1 }
            }
        }
    }
    // Not vacuous: both verdicts occur, and most points were compared.
    assert!(stable >= 10 && unstable >= 10, "stable {stable}, unstable {unstable}");
    assert!(skipped <= compared / 4, "skipped {skipped} of {}", compared + skipped);
}

#[test]
fn the_impedance_hand_verdict_agrees_with_the_time_domain() {
    let approx = DelayApproximation::Pade { order: 8 };
    let hand = Some(HandImpedance { stiffness: 200.0, damping: 2.0 });
    let mut seen = [false, false];
    for (t, mr, fr) in
        [(0.02, 1.0, 1.0), (0.05, 1.0, 1.0), (0.2, 1.0, 1.0), (0.02, 2.0, 1.0), (0.1, 0.5, 0.5)]
    {
        let s = spring_scenario(mr, fr, t, hand);
        let lp = LinearLoop::from_scenario(&s).unwrap();
        assert!(lp.hand.is_some());
        let predicted = LoopStability::of(&lp, CompensatorKind::Mmsp, approx).unwrap();
        if predicted.abscissa.abs() < BOUNDARY_MARGIN {
            continue;
        }
        let m = Metrics::of(&simulate(&s, CompensatorKind::Mmsp).unwrap());
        assert_eq!(
            predicted.stable, m.bounded,
            "T {t}, {mr}, {fr}: {predicted:?}, ratio {}",
            m.force_ratio
        );
        seen[usize::from(predicted.stable)] = true;
    }
    assert_eq!(seen, [true, true], "both verdicts must occur");
}

#[test]
fn the_stability_map_of_figure_7() {
    let lp = fig4_loop();
    let ratios = [0.5, 1.0, 1.5, 2.5];
    let map = StabilityMap::compute(
        &lp,
        CompensatorKind::Mmsp,
        DelayApproximation::Pade { order: 4 },
        &ratios,
        &ratios,
    )
    .unwrap();
    assert_eq!(map.abscissa.len(), 16);
    assert!(map.stable_at(1, 1), "the matched model is stable");
    assert!(!map.stable_at(1, 3), "b̂ = 2.5 b is unstable at any delay");
    let frac = map.stable_fraction();
    assert!(frac > 0.0 && frac < 1.0, "{frac}");
    assert!(
        StabilityMap::compute(
            &lp,
            CompensatorKind::Mmsp,
            DelayApproximation::Pade { order: 4 },
            &[],
            &ratios
        )
        .is_err()
    );
    assert!(
        StabilityMap::compute(
            &lp,
            CompensatorKind::Mmsp,
            DelayApproximation::Pade { order: 4 },
            &[-1.0],
            &ratios
        )
        .is_err()
    );
}

#[test]
fn a_scenario_without_a_wall_has_no_contact_to_analyse() {
    let mut s = Scenario::preset("fig4").unwrap();
    s.environment.walls.clear();
    let e = LinearLoop::from_scenario(&s).unwrap_err().to_string();
    assert_eq!(
        e,
        "environment.walls: none: there is no contact to analyse (the margins are those of the \
         loop in contact with the first wall)"
    );
}

#[test]
fn the_map_over_the_hand_estimate_is_stable_where_the_estimate_is_close_and_needs_a_hand() {
    use steadyhand_core::analysis::MapAxes;
    let s = Scenario::preset("hand-contact").unwrap();
    let lp = LinearLoop::from_scenario(&s).unwrap();
    let pade = DelayApproximation::Pade { order: 8 };
    // Rows K̂_h/K_h, columns B̂_h/B_h: the matched estimate (1, 1) and its neighbourhood are
    // stable; an estimate of next to nothing is plain MMSP, which the hand destabilizes.
    let ratios = [0.01, 0.7, 1.0, 1.5];
    let map = StabilityMap::over(&lp, CompensatorKind::Mmsp, pade, MapAxes::Hand, &ratios, &ratios)
        .unwrap();
    assert_eq!((map.axes, map.rows.len(), map.columns.len()), (MapAxes::Hand, 4, 4));
    for i in 1..4 {
        for j in 1..4 {
            assert!(
                map.stable_at(i, j),
                "({}, {}) {}",
                ratios[i],
                ratios[j],
                map.abscissa_at(i, j)
            );
        }
    }
    assert!(!map.stable_at(0, 0), "{}", map.abscissa_at(0, 0));
    let mut plain = lp;
    plain.hand_estimate = None;
    assert!(!LoopStability::of(&plain, CompensatorKind::Mmsp, pade).unwrap().stable);
    // The matched estimate of the scenario's own hand is the model map's estimate too.
    let aware =
        LinearLoop::from_scenario(&Scenario::preset("hand-contact-aware").unwrap()).unwrap();
    assert!(LoopStability::of(&aware, CompensatorKind::Mmsp, pade).unwrap().stable);
    // No hand, or a scheme without a hand estimate: nothing to map, said in one line.
    let fig4 = fig4_loop();
    for (l, kind) in [(&fig4, CompensatorKind::Mmsp), (&lp, CompensatorKind::None)] {
        let err = StabilityMap::over(l, kind, pade, MapAxes::Hand, &ratios, &ratios).unwrap_err();
        assert!(err.to_string().contains("impedance hand and mmsp"), "{err}");
    }
}
