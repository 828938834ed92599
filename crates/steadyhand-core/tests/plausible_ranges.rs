//! Scenario values outside their plausible physical range are rejected with one line naming
//! the field and the range; every preset stays valid.

use steadyhand_core::delay::DelayProfile;
use steadyhand_core::operator::{OperatorConfig, Signal};
use steadyhand_core::{CompensatorKind, ParamError, Scenario, limits, presets, simulate};

fn fig4() -> Scenario {
    Scenario::preset("fig4").unwrap()
}

fn message(s: &Scenario) -> String {
    let e = s.validate().unwrap_err().to_string();
    assert!(!e.contains('\n'), "one line: {e}");
    e
}

#[test]
fn every_preset_validates() {
    assert!(presets::NAMES.contains(&"fig4-3dof"));
    for s in presets::all() {
        s.validate().unwrap_or_else(|e| panic!("{}: {e}", s.name));
        let back = Scenario::from_toml_str(&s.to_toml_string().unwrap()).unwrap();
        assert_eq!(back, s);
    }
}

#[test]
fn an_absurd_force_amplitude_names_the_field_and_the_range() {
    let mut s = fig4();
    s.operator = OperatorConfig::Force {
        signal: Signal::Sinusoid { amplitude: 1e308, frequency: 0.25, phase: 0.0, offset: 0.5 },
        direction: None,
    };
    assert_eq!(
        message(&s),
        "operator.signal.amplitude = 1e308 N is outside the plausible range [-1e4, 1e4] N"
    );
    let err = s.validate().unwrap_err();
    assert!(
        matches!(err, ParamError::Implausible { ref field, value, range }
            if field == "operator.signal.amplitude" && value == 1e308 && range == limits::FORCE),
        "{err:?}"
    );
    // The same from a scenario file.
    let text = fig4().to_toml_string().unwrap().replace("amplitude = 1.0", "amplitude = 1e308");
    assert_eq!(
        Scenario::from_toml_str(&text).unwrap_err().to_string(),
        "operator.signal.amplitude = 1e308 N is outside the plausible range [-1e4, 1e4] N"
    );
}

#[test]
fn masses_must_be_positive_and_plausible() {
    let mut s = fig4();
    s.device.mass = -0.2;
    assert_eq!(message(&s), "device.mass must be positive and finite (got -0.2)");
    s.device.mass = 5e3;
    assert_eq!(message(&s), "device.mass = 5e3 kg is outside the plausible range [1e-6, 1e3] kg");
    s.device.mass = 1e-300;
    assert_eq!(
        message(&s),
        "device.mass = 1e-300 kg is outside the plausible range [1e-6, 1e3] kg"
    );
    s.device.mass = 1e3;
    s.model.mass = 1e3;
    s.validate().expect("the upper end is included");
    let mut s = fig4();
    s.environment.probe.mass = 1e9;
    assert!(message(&s).starts_with("environment.probe.mass = 1e9 kg is outside"));
}

#[test]
fn nan_is_rejected_with_the_field_named() {
    let mut s = fig4();
    s.environment.walls[0].stiffness = f64::NAN;
    assert!(message(&s).starts_with("environment.walls[0].stiffness"), "{}", message(&s));
    let mut s = fig4();
    s.alpha = f64::NAN;
    assert_eq!(message(&s), "alpha must be finite (got NaN)");
}

#[test]
fn other_kinds_of_value_have_their_own_range() {
    let mut s = fig4();
    s.environment.walls[0].stiffness = 1e8;
    assert_eq!(
        message(&s),
        "environment.walls[0].stiffness = 1e8 N/m is outside the plausible range [0, 1e7] N/m"
    );
    let mut s = fig4();
    s.delays.tau2 = DelayProfile::Constant { delay: 500.0 };
    assert_eq!(message(&s), "delays.tau2.delay = 500 s is outside the plausible range [0, 60] s");
    let mut s = fig4();
    s.environment.walls[0].position = vec![1e6];
    assert_eq!(
        message(&s),
        "environment.walls[0].position[0] = 1e6 m is outside the plausible range [-100, 100] m"
    );
    let mut s = fig4();
    s.alpha = 100.5;
    assert_eq!(message(&s), "alpha = 100.5 is outside the plausible range (0, 100]");
    s.alpha = -1.0;
    assert!(message(&s).starts_with("alpha = -1 is outside"));
    // α = 0 feeds back nothing: the operator would feel no force whatever the VE does.
    s.alpha = 0.0;
    assert_eq!(message(&s), "alpha = 0 is outside the plausible range (0, 100]");
    let mut s = fig4();
    s.dt = 2.0;
    assert_eq!(message(&s), "dt = 2 s is outside the plausible range [1e-6, 1] s");
    let mut s = fig4();
    s.baselines.tdpa.max_damping = Some(1e12);
    s.validate().expect("a huge TDPA cap means no cap");
    s.baselines.tdpa.max_damping = Some(1e300);
    assert!(message(&s).starts_with("baselines.tdpa.max_damping = 1e300 N·s/m is outside"));
}

#[test]
fn the_longest_plausible_delay_runs_at_the_finest_step_and_anything_longer_is_an_error() {
    // 60 s at 1 µs steps is 6·10⁷ steps of delay: the channels reserve what a 2 ms run can
    // have in flight (2000 samples), not the delay's span (once an allocation abort).
    let mut s = fig4();
    s.dt = 1e-6;
    s.duration = 2e-3;
    s.delays.tau1 = DelayProfile::Constant { delay: 60.0 };
    s.delays.tau2 =
        DelayProfile::Sinusoid { mean: 30.0, amplitude: 30.0, period: 100.0, phase: 0.0 };
    let trace = simulate(&s, CompensatorKind::Mmsp).expect("a 60 s delay is in range");
    assert_eq!(trace.len(), 2000);
    // Nothing crossed the network in 2 ms: the VE saw no force and the device felt none.
    assert!(trace.f_e.iter().all(|&f| f == 0.0));
    for (name, delay, shown) in [("tau1", 60.001, "60.001"), ("tau2", 1e6, "1e6")] {
        let mut s = fig4();
        let too_long = DelayProfile::Constant { delay };
        if name == "tau1" {
            s.delays.tau1 = too_long
        } else {
            s.delays.tau2 = too_long
        }
        assert_eq!(
            message(&s),
            format!("delays.{name}.delay = {shown} s is outside the plausible range [0, 60] s")
        );
    }
}

#[test]
fn fig4_3dof_is_fig4_turned_onto_the_diagonal() {
    let (one, three) = (fig4(), Scenario::preset("fig4-3dof").unwrap());
    let d = 1.0 / 3f64.sqrt();
    assert_eq!((three.name.as_str(), three.dof), ("fig4-3dof", 3));
    assert_eq!(three.environment.walls.len(), 1);
    assert_eq!(three.environment.walls[0].position, vec![0.2 * d; 3]);
    assert_eq!(three.environment.walls[0].normal, vec![-d; 3]);
    let OperatorConfig::Force { signal, direction } = &three.operator else { panic!() };
    let OperatorConfig::Force { signal: signal_1, .. } = &one.operator else { panic!() };
    assert_eq!((signal, direction.as_deref()), (signal_1, Some(&[d; 3][..])));
    // Everything else is fig4's.
    let mut back = three.clone();
    back.name = one.name.clone();
    back.description = one.description.clone();
    back.dof = 1;
    back.operator = one.operator.clone();
    back.environment.walls = one.environment.walls.clone();
    assert_eq!(back, one);
}

#[test]
fn a_duration_shorter_than_half_a_step_is_refused_as_a_run_of_no_steps() {
    let mut s = fig4();
    s.duration = 1e-300;
    assert_eq!(
        message(&s),
        "duration: 1e-300 s is less than half a step (dt = 0.001 s): the run would have no steps"
    );
    s.duration = 0.0004;
    assert!(message(&s).contains("the run would have no steps"));
    // Half a step rounds to one: the shortest run there is.
    s.duration = 0.0005;
    s.validate().expect("one step");
    assert_eq!(s.steps(), 1);
    // A dt out of its range is named as such, not as a duration too short for it.
    s.duration = 2.0;
    s.dt = 5.0;
    assert_eq!(message(&s), "dt = 5 s is outside the plausible range [1e-6, 1] s");
}
