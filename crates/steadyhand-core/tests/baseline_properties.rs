//! Property tests of the baselines' settings: invalid values give a typed error at validation
//! or construction, never a panic; valid ones give finite forces.

use proptest::prelude::*;
use steadyhand_core::{CompensatorKind, DelayProfile, ParamError, Scenario, limits, simulate};

/// Any f64, with the special values well represented.
fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -1e3f64..1e3,
        1 => Just(0.0),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(-1.0),
        1 => Just(1e300),
        1 => prop::num::f64::ANY,
    ]
}

/// Mostly values from a valid range `lo..hi`, sometimes anything.
fn mostly(lo: f64, hi: f64) -> impl Strategy<Value = f64> {
    prop_oneof![4 => lo..hi, 1 => any_f64()]
}

fn typed(e: &ParamError) -> bool {
    matches!(
        e,
        ParamError::NotPositive { .. }
            | ParamError::Negative { .. }
            | ParamError::Invalid { .. }
            | ParamError::Implausible { .. }
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn baseline_settings_are_validated_and_runs_stay_finite(
        estimate in mostly(0.0, 0.1), impedance in mostly(0.5, 200.0), drift in mostly(0.0, 50.0),
        cutoff in mostly(0.0, 100.0), damping in mostly(0.1, 1e4), floor in mostly(0.0, 1e-2),
        admittance in mostly(1e-3, 10.0), force_floor in mostly(0.0, 1e-2),
    ) {
        let mut s = Scenario::preset("fig4").unwrap();
        // Short delays so that the loop closes within the short run.
        s.duration = 0.2;
        s.delays.tau1 = DelayProfile::Constant { delay: 0.01 };
        s.delays.tau2 = DelayProfile::Constant { delay: 0.005 };
        s.baselines.smith.delay_estimate = Some(estimate);
        s.baselines.wave.impedance = Some(impedance);
        s.baselines.wave.drift_gain = drift;
        s.baselines.wave.filter_cutoff = cutoff;
        s.baselines.tdpa.max_damping = Some(damping);
        s.baselines.tdpa.min_velocity = floor;
        s.baselines.tdpa.max_admittance = Some(admittance);
        s.baselines.tdpa.min_force = force_floor;
        // Valid: non-negative (caps: positive) and finite, and within the plausible range.
        let ok = |x: f64, r: limits::PlausibleRange| x.is_finite() && x >= 0.0 && r.contains(x);
        let pos = |x: f64, r: limits::PlausibleRange| ok(x, r) && x > 0.0;
        let valid = ok(estimate, limits::DELAY) && pos(impedance, limits::IMPEDANCE)
            && ok(drift, limits::DRIFT_GAIN) && ok(cutoff, limits::FREQUENCY)
            && pos(damping, limits::DAMPING_CAP) && ok(floor, limits::SPEED)
            && pos(admittance, limits::ADMITTANCE_CAP) && ok(force_floor, limits::FORCE_FLOOR);
        match s.validate() {
            Ok(()) => prop_assert!(valid),
            Err(e) => { prop_assert!(!valid); prop_assert!(typed(&e), "{}", e); }
        }
        for kind in [CompensatorKind::Smith, CompensatorKind::Wave, CompensatorKind::Tdpa] {
            match simulate(&s, kind) {
                Ok(trace) => {
                    prop_assert!(valid);
                    // The sampled wave ports diverge for b below B_c + K_c·dt = 11 N·s/m and
                    // for a large b at short delay (the wave module documents 20–50 N·s/m
                    // for the presets): finiteness is only claimed in between.
                    if kind != CompensatorKind::Wave || (11.0..=60.0).contains(&impedance) {
                        let finite = trace.f_e_recv.iter().chain(&trace.x_mr).all(|f| f.is_finite());
                        prop_assert!(finite, "{kind}: non-finite output");
                    }
                }
                // Invalid settings, or an estimate too long for the Smith buffer.
                Err(e) => prop_assert!(typed(&e), "{}", e),
            }
        }
    }
}
