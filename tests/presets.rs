//! The paper's scenarios: MMSP keeps every one bounded, no compensation does not. (The shared
//! presets' own claims are checked in crates/steadyhand-core/tests/shared.rs and
//! crates/steadyhand-world/tests/presets.rs.)

use steadyhand::{CompensatorKind, Metrics, Scenario, presets, simulate};

fn metrics(name: &str, kind: CompensatorKind, duration: f64) -> Metrics {
    let mut s = Scenario::preset(name).unwrap();
    s.duration = duration;
    Metrics::of(&simulate(&s, kind).unwrap())
}

#[test]
fn every_preset_is_bounded_over_60_s_with_mmsp() {
    for name in presets::NAMES {
        if Scenario::preset(name).unwrap().is_shared() {
            // Every user of a shared preset, in its world.
            let mut s = Scenario::preset(name).unwrap();
            s.duration = 60.0;
            let run = steadyhand::physics::simulate(&s, &[CompensatorKind::Mmsp]).unwrap();
            assert!(run.users.len() >= 2, "{name}");
            for (user, trace) in run.names.iter().zip(&run.users) {
                let m = Metrics::of(trace);
                assert!(m.bounded, "{name}/{user}: {m:?}");
                assert_eq!(m.steps, 60_000);
            }
            continue;
        }
        let m = metrics(name, CompensatorKind::Mmsp, 60.0);
        assert!(m.bounded, "{name}: {m:?}");
        assert_eq!(m.steps, 60_000);
        // Bounded and also meaningful: the probe spends a good part of the time on the wall.
        assert!(m.contact_fraction > 0.2, "{name}: contact {}", m.contact_fraction);
        assert!(m.peak_penetration > 0.0 && m.peak_penetration < 0.01, "{name}: {m:?}");
    }
}

#[test]
fn fig4_without_compensation_is_not_bounded() {
    let none = metrics("fig4", CompensatorKind::None, 60.0);
    let mmsp = metrics("fig4", CompensatorKind::Mmsp, 60.0);
    assert!(!none.bounded, "{none:?}");
    // The metric that says so: delayed kicks many times the operator force…
    assert!(none.force_ratio > 50.0, "force ratio {}", none.force_ratio);
    // …and the device thrown far outside any workspace.
    assert!(none.peak_x_m > 10.0, "peak x_m {}", none.peak_x_m);
    assert!(mmsp.force_ratio < 10.0 && mmsp.peak_x_m < 2.0, "{mmsp:?}");
}

#[test]
fn fig5_time_varying_delays_stay_bounded_and_differ_from_fig4() {
    let fig4 = metrics("fig4", CompensatorKind::Mmsp, 60.0);
    for name in ["fig5-tau1", "fig5-tau2", "fig5-both"] {
        let m = metrics(name, CompensatorKind::Mmsp, 60.0);
        assert!(m.bounded, "{name}: {m:?}");
        // The varying delay really acted on the run (the device side moves differently).
        assert!((m.peak_x_m - fig4.peak_x_m).abs() > 1e-3, "{name} looks like fig4");
    }
    for name in ["fig5-tau1", "fig5-both"] {
        let s = Scenario::preset(name).unwrap();
        assert!(s.delays.tau1.is_causal());
        assert!(s.delays.tau1.max_delay() <= 1.5 && s.delays.tau1.max_delay() >= 1.5 - 1e-12);
    }
}

#[test]
fn fig6_model_error_stays_bounded_but_tracks_force_worse() {
    let fig6 = metrics("fig6", CompensatorKind::Mmsp, 60.0);
    let fig4 = metrics("fig4", CompensatorKind::Mmsp, 60.0);
    let s = Scenario::preset("fig6").unwrap();
    assert_eq!((s.model.mass, s.model.friction), (0.3, 5.0));
    assert!(fig6.bounded, "{fig6:?}");
    assert!(fig6.force_error_rms > fig4.force_error_rms, "model error should cost tracking");
}

#[test]
fn presets_round_trip_through_toml() {
    for s in presets::all() {
        let text = s.to_toml_string().unwrap();
        let back = Scenario::from_toml_str(&text).unwrap();
        assert_eq!(back, s, "{}", s.name);
    }
}

#[test]
fn unknown_preset_is_a_typed_error() {
    let err = Scenario::preset("fig99").unwrap_err();
    assert!(matches!(err, steadyhand::ParamError::UnknownPreset(ref n) if n == "fig99"));
    assert!(err.to_string().contains("fig99"));
}
