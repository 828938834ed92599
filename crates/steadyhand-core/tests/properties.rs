//! Property tests: invalid input gives a typed error, never a panic; valid input gives
//! finite output.

use proptest::prelude::*;
use steadyhand_core::delay::DelayProfile;
use steadyhand_core::model::MassDamperZoh;
use steadyhand_core::operator::Signal;
use steadyhand_core::trace::Trace;
use steadyhand_core::{CompensatorKind, MassDamperParams, Metrics, ParamError, Scenario, simulate};

/// Any f64, with the special values well represented.
fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -1e3f64..1e3,
        1 => Just(0.0),
        1 => Just(-0.0),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(f64::MIN_POSITIVE),
        1 => Just(1e300),
        1 => prop::num::f64::ANY,
    ]
}

proptest! {
    #[test]
    fn mass_damper_params_are_accepted_exactly_when_valid(m in any_f64(), b in any_f64(), dt in any_f64()) {
        let valid = m.is_finite() && m > 0.0 && b.is_finite() && b >= 0.0;
        match MassDamperParams::new(m, b) {
            Ok(p) => {
                prop_assert!(valid);
                let zoh = MassDamperZoh::new(p, dt);
                prop_assert_eq!(zoh.is_ok(), dt.is_finite() && dt > 0.0);
            }
            Err(e) => {
                prop_assert!(!valid);
                let typed = matches!(e, ParamError::NotPositive { .. } | ParamError::Negative { .. });
                prop_assert!(typed, "unexpected error {}", e);
            }
        }
    }

    #[test]
    fn delay_profiles_reject_negative_or_non_finite(values in prop::collection::vec(any_f64(), 0..6), dt in any_f64()) {
        let valid_values = !values.is_empty() && values.iter().all(|v| v.is_finite() && *v >= 0.0);
        let per_step = DelayProfile::PerStep { dt, values: values.clone() };
        prop_assert_eq!(per_step.validate("tau1").is_ok(), valid_values && dt.is_finite() && dt > 0.0);
        if let Some(&d) = values.first() {
            let c = DelayProfile::Constant { delay: d };
            prop_assert_eq!(c.validate("tau1").is_ok(), d.is_finite() && d >= 0.0);
        }
        // Evaluating any valid profile gives a finite, non-negative delay.
        if per_step.validate("tau1").is_ok() {
            for t in [0.0, 0.5, 1e9] {
                let d = per_step.at(t);
                prop_assert!(d.is_finite() && d >= 0.0);
            }
        }
    }

    #[test]
    fn scenario_fields_are_validated_not_panicked_on(
        mass in any_f64(), friction in any_f64(), m_hat in any_f64(), b_hat in any_f64(),
        dt in any_f64(), duration in any_f64(), k_e in any_f64(), tau1 in any_f64(),
        force in any_f64(), alpha in any_f64(),
    ) {
        let mut s = Scenario::preset("fig4").unwrap();
        s.device = MassDamperParams { mass, friction };
        s.model = MassDamperParams { mass: m_hat, friction: b_hat }.into();
        s.dt = dt;
        // Keep valid runs short so the property test stays fast.
        s.duration = if duration.is_finite() { duration.clamp(-1.0, 0.05) } else { duration };
        s.alpha = alpha;
        s.environment.walls[0].stiffness = k_e;
        s.delays.tau1 = DelayProfile::Constant { delay: tau1 };
        s.operator = steadyhand_core::OperatorConfig::Force {
            signal: Signal::Sampled { dt: 0.001, values: vec![force; 8] },
            direction: None,
        };
        let result = simulate(&s, CompensatorKind::Mmsp);
        match &result {
            Ok(trace) => {
                prop_assert!(s.validate().is_ok());
                // Finite inputs within the validated ranges give finite outputs (a steps
                // count far beyond the clamp is impossible here).
                if dt >= 1e-6 && mass >= 1e-6 && m_hat >= 1e-6 && force.abs() < 1e6 && k_e < 1e9 && alpha.abs() < 1e3 {
                    prop_assert!(trace.f_e.iter().chain(&trace.x_m).all(|v| v.is_finite()));
                }
            }
            Err(e) => {
                prop_assert!(s.validate().is_err());
                prop_assert!(!e.to_string().is_empty());
            }
        }
    }
}

#[test]
fn toml_with_unknown_or_wrong_fields_is_rejected_with_a_message() {
    let good = Scenario::preset("fig4").unwrap().to_toml_string().unwrap();
    let typo = good.replace("friction = 3.0", "fricton = 3.0");
    let err = Scenario::from_toml_str(&typo).unwrap_err();
    assert!(matches!(err, ParamError::Toml(_)), "{err}");
    assert!(err.to_string().contains("fricton"), "{err}");
    let negative = good.replacen("mass = 0.2", "mass = -0.2", 1);
    let err = Scenario::from_toml_str(&negative).unwrap_err();
    assert_eq!(err.to_string(), "device.mass must be positive and finite (got -0.2)");
    assert!(Scenario::from_toml_str("not toml [").is_err());
}

#[test]
fn csv_round_trips_exactly_with_the_documented_header() {
    let mut s = Scenario::preset("fig4").unwrap();
    s.duration = 2.0;
    let trace = simulate(&s, CompensatorKind::Mmsp).unwrap();
    let mut buf = Vec::new();
    trace.write_csv(&mut buf).unwrap();
    let text = String::from_utf8(buf.clone()).unwrap();
    assert_eq!(
        text.lines().next().unwrap(),
        "t,f_h,x_m,v_m,x_h,v_h,x_mr,v_mr,x_e,v_e,f_e,f_e_recv,tau1,tau2"
    );
    assert_eq!(text.lines().count(), trace.len() + 1);
    let back = Trace::read_csv(buf.as_slice()).unwrap();
    assert_eq!(back.x_mr, trace.x_mr);
    assert_eq!(back.f_e_recv, trace.f_e_recv);
    assert_eq!(back.tau2, trace.tau2);

    let mut s3 = s.clone();
    s3.dof = 3;
    s3.environment.walls[0].position = vec![0.2, 0.0, 0.0];
    s3.environment.walls[0].normal = vec![-1.0, 0.0, 0.0];
    let t3 = simulate(&s3, CompensatorKind::Mmsp).unwrap();
    assert_eq!(t3.csv_header()[..5], ["t", "f_h_0", "f_h_1", "f_h_2", "x_m_0"]);
    assert_eq!(t3.csv_header().len(), 3 + 11 * 3);
    // Metrics of a 1-DOF-equivalent 3-DOF run match the 1-DOF run.
    let (m1, m3) = (Metrics::of(&trace), Metrics::of(&t3));
    assert!((m1.peak_f_e - m3.peak_f_e).abs() < 1e-9);
}
