//! `identify`: the device model (M̂, B̂) measured by driving a device with a known force
//! (docs/ARCHITECTURE.md, "Identification"), on the simulated device of the paper's presets.

use steadyhand::identify::{Excitation, ExcitationKind, fit};
use steadyhand::runtime::{DeviceSpec, NoisySensor, SimulatedDevice, identify_device};
use steadyhand::{MassDamperParams, OperatorConfig, Scenario, Signal};

/// fig4's device (m = 0.2 kg, b = 3 N·s/m), or `device`, with nobody holding it.
fn unheld(device: MassDamperParams) -> Scenario {
    let mut s = Scenario::preset("fig4").unwrap();
    s.device = device;
    s.operator = OperatorConfig::Force { signal: Signal::Constant { value: 0.0 }, direction: None };
    s
}

/// `s` as TOML with its `[model]` table replaced by `table`, parsed back.
fn with_model_table(s: &Scenario, table: &str) -> Scenario {
    let text = s.to_toml_string().unwrap();
    let start = text.find("[model]\n").expect("a [model] table");
    let end = text[start + 1..].find("\n[").map_or(text.len(), |i| start + 2 + i);
    Scenario::from_toml_str(&format!("{}{}\n{table}", &text[..start], &text[end..])).unwrap()
}

#[test]
fn recovers_the_simulated_devices_mass_and_friction_within_one_percent_without_noise() {
    for (device, kind) in [
        (MassDamperParams { mass: 0.2, friction: 3.0 }, ExcitationKind::Multisine),
        (MassDamperParams { mass: 0.2, friction: 3.0 }, ExcitationKind::Chirp),
        (MassDamperParams { mass: 1.5, friction: 0.4 }, ExcitationKind::Multisine),
    ] {
        let s = unheld(device);
        let mut sim = SimulatedDevice::<1>::new(&s, DeviceSpec::new(20.0)).unwrap();
        let excitation = Excitation { kind, ..Excitation::default() };
        let id = identify_device(&mut sim, &excitation, s.dt).unwrap();
        let case = format!("{device:?} {kind:?}");
        assert!((id.mass - device.mass).abs() < 0.01 * device.mass, "{case}: M̂ {}", id.mass);
        assert!(
            (id.friction - device.friction).abs() < 0.01 * device.friction,
            "{case}: B̂ {}",
            id.friction
        );
        assert!(id.mass_interval < 1e-6 && id.friction_interval < 1e-6, "{case}: {id:?}");
        // The printed table is a scenario's [model] that parses back to the same values.
        let scenario = with_model_table(&s, &id.model_toml());
        assert!((scenario.model.mass / id.mass - 1.0).abs() < 1e-5, "{}", id.model_toml());
        assert!((scenario.model.friction / id.friction - 1.0).abs() < 1e-5, "{}", id.model_toml());
    }
}

#[test]
fn with_sensor_noise_the_truth_lies_within_the_stated_interval() {
    let device = MassDamperParams { mass: 0.2, friction: 3.0 };
    let s = unheld(device);
    let mut inside = 0;
    for seed in 1..=20u64 {
        let sim = SimulatedDevice::<1>::new(&s, DeviceSpec::new(20.0)).unwrap();
        // An encoder's 10 µm and a differentiated velocity's 2 mm/s.
        let mut noisy = NoisySensor::new(sim, 1e-5, 2e-3, seed);
        let id = identify_device(&mut noisy, &Excitation::default(), s.dt).unwrap();
        assert!(id.mass_interval > 0.0 && id.mass_interval < 0.05 * device.mass, "{id:?}");
        assert!(id.friction_interval < 0.05 * device.friction, "{id:?}");
        if (id.mass - device.mass).abs() <= id.mass_interval
            && (id.friction - device.friction).abs() <= id.friction_interval
        {
            inside += 1;
        }
    }
    // 95 % intervals for each of two parameters: most seeds must cover both.
    assert!(inside >= 16, "the truth was inside both intervals for {inside} of 20 seeds");
}

#[test]
fn bad_data_and_bad_excitations_are_one_line_errors() {
    // A run too long to keep in memory is refused before it starts.
    let s = unheld(MassDamperParams { mass: 0.2, friction: 3.0 });
    let mut sim = SimulatedDevice::<1>::new(&s, DeviceSpec::new(20.0)).unwrap();
    let long = Excitation { duration: 3600.0, ..Excitation::default() };
    let err = identify_device(&mut sim, &long, 1e-6).unwrap_err().to_string();
    assert!(err.contains("at most 10000000") && !err.contains('\n'), "{err}");
    // Above half the sampling rate a sine reads as a slower one.
    let fast = Excitation { f_max: 600.0, ..Excitation::default() };
    let err = identify_device(&mut sim, &fast, 0.001).unwrap_err().to_string();
    assert_eq!(
        err,
        "excitation.f_max: 600 Hz is not below 500 Hz, half the rate of dt = 0.001 s (the \
         Nyquist frequency)"
    );
    let v = vec![0.0; 100];
    let err = fit(0.001, 1, &v, &v).unwrap_err().to_string();
    assert!(err.contains("did not move the device"), "{err}");
    let mut nan = vec![0.1; 100];
    nan[7] = f64::NAN;
    assert!(fit(0.001, 1, &nan, &v).unwrap_err().to_string().contains("non-finite"));
    assert!(fit(0.001, 2, &v[..99], &v[..99]).unwrap_err().to_string().contains("steps × dof"));
    assert!(fit(0.0, 1, &v, &v).unwrap_err().to_string().contains("dt"));
    for (excitation, field) in [
        (Excitation { amplitude: -1.0, ..Excitation::default() }, "excitation.amplitude"),
        (Excitation { f_max: 0.1, ..Excitation::default() }, "excitation.f_max"),
        (Excitation { duration: f64::INFINITY, ..Excitation::default() }, "excitation.duration"),
        (Excitation { duration: 1e300, ..Excitation::default() }, "excitation.duration"),
        (Excitation { amplitude: 1e300, ..Excitation::default() }, "excitation.amplitude"),
        (Excitation { f_max: 1e300, ..Excitation::default() }, "excitation.f_max"),
    ] {
        let err = excitation.validate().unwrap_err().to_string();
        assert!(err.contains(field) && !err.contains('\n'), "{err}");
    }
}

#[test]
fn arm2s_constant_model_is_what_identify_measures_at_its_home_pose() {
    // The 2-link arm is heavier along some directions than others (apparent mass 0.13–0.38 kg
    // at home); the axes are excited independently and pooled, and the preset's model is what
    // that gives at the home pose (`steadyhand identify --scenario arm2 --amplitude 0.5
    // --f-min 2`: small and quick, so that the arm stays near home).
    let mut s = Scenario::preset("arm2").unwrap();
    s.operator = OperatorConfig::Force { signal: Signal::Constant { value: 0.0 }, direction: None };
    let mut arm = SimulatedDevice::<2>::new(&s, DeviceSpec::new(20.0)).unwrap();
    let excitation = Excitation { amplitude: 0.5, f_min: 2.0, ..Excitation::default() };
    let id = identify_device(&mut arm, &excitation, s.dt).unwrap();
    // What the arm's equations say it must be, whatever any run printed: pooled over the two
    // axes, each a diagonal element of the Cartesian mass Λ(q) = (J M⁻¹ Jᵀ)⁻¹ and damping
    // D(q) = J⁻ᵀ diag(b) J⁻¹ at home, so between their eigenvalues.
    let p = s.arm.unwrap();
    let (light, heavy) = p.apparent_mass_range(p.home);
    assert!(light < id.mass && id.mass < heavy, "M̂ {} outside [{light}, {heavy}] kg", id.mass);
    let [[a, b], [c, d]] = p.jacobian(p.home);
    let det = a * d - b * c;
    let inv = [[d / det, -b / det], [-c / det, a / det]];
    let damping = |i: usize, j: usize| {
        (0..2).map(|k| inv[k][i] * p.joint_friction[k] * inv[k][j]).sum::<f64>()
    };
    let (dxx, dxy, dyy) = (damping(0, 0), damping(0, 1), damping(1, 1));
    let spread = ((dxx - dyy).powi(2) / 4.0 + dxy * dxy).sqrt();
    let (least, most) = ((dxx + dyy) / 2.0 - spread, (dxx + dyy) / 2.0 + spread);
    assert!(
        least < id.friction && id.friction < most,
        "B̂ {} outside [{least}, {most}]",
        id.friction
    );
    // And the preset's constant is that measurement, to the digits it was written with.
    let model = steadyhand::presets::arm::IDENTIFIED;
    assert!((id.mass / model.mass - 1.0).abs() < 0.01, "M̂ {} vs {}", id.mass, model.mass);
    assert!((id.friction / model.friction - 1.0).abs() < 0.01, "B̂ {}", id.friction);
}
