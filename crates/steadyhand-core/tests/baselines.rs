//! Each baseline compensator reproduces its textbook property:
//! - the classic Smith predictor equals MMSP with the exact delay estimate and constant delays,
//!   and degrades with a wrong estimate or a varying delay (paper §2–3);
//! - wave variables store non-negative energy in the channel for any constant delay
//!   (Niemeyer & Slotine), and do not under time-varying delay;
//! - TDPA keeps both passivity observers non-negative under time-varying delay, jitter and
//!   packet loss (Ryu & Hannaford; Artigas et al.).

use steadyhand_core::channel::DelayChannel;
use steadyhand_core::{
    BackwardSample, CompensatorKind, DelayProfile, DeviceHalf, EnvironmentHalf, ForwardSample,
    MassDamper, Metrics, Operator, Scenario, Simulator, TdpaDeviceHalf, TdpaEnvironmentHalf,
    VirtualEnvironment, WaveDeviceHalf, WaveEnvironmentHalf, simulate,
};

fn fig(name: &str) -> Scenario {
    Scenario::preset(name).unwrap()
}

fn metrics(s: &Scenario, kind: CompensatorKind) -> Metrics {
    Metrics::of(&simulate(s, kind).unwrap())
}

#[test]
fn smith_with_the_exact_estimate_is_mmsp_step_for_step() {
    // Constant delays, exact estimate τ̂ = τ1 + τ2 = 1.5 s: the VE-side buffer of figure 1
    // delays x_s exactly as the channel delays x_c in figure 3. With and without model error.
    for name in ["fig4", "fig6"] {
        let mut s = fig(name);
        s.baselines.smith.delay_estimate = Some(1.5);
        let smith = simulate(&s, CompensatorKind::Smith).unwrap();
        let mmsp = simulate(&s, CompensatorKind::Mmsp).unwrap();
        let worst =
            smith.x_mr.iter().zip(&mmsp.x_mr).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(worst <= 1e-9, "{name}: max |x_mr(smith) − x_mr(mmsp)| = {worst}");
        // Not vacuous: the reference does reach the wall, and the device sends x_m, not x_h.
        assert!(smith.x_mr.iter().any(|x| *x > 0.2), "{name}: the probe must touch the wall");
        assert!(smith.x_h.iter().zip(&mmsp.x_h).any(|(a, b)| (a - b).abs() > 1e-3));
        assert!(Metrics::of(&smith).bounded, "{name}: smith with the exact estimate is stable");
    }
}

#[test]
fn smith_degrades_with_a_wrong_delay_estimate() {
    let exact = metrics(&fig("fig4"), CompensatorKind::Smith);
    assert!(exact.bounded);
    // 1.0 s instead of 1.5 s: still bounded, but the force no longer tracks F_h(t − τ1).
    let mut s = fig("fig4");
    s.baselines.smith.delay_estimate = Some(1.0);
    let short = metrics(&s, CompensatorKind::Smith);
    assert!(
        short.force_error_rms > 2.0 * exact.force_error_rms,
        "force error {} vs {} with the exact estimate",
        short.force_error_rms,
        exact.force_error_rms
    );
    assert!(short.force_ratio > exact.force_ratio);
    // Far off in either direction: the delayed loop of eq. (1) is back and unstable.
    for wrong in [0.25, 4.0] {
        s.baselines.smith.delay_estimate = Some(wrong);
        let m = metrics(&s, CompensatorKind::Smith);
        assert!(
            !m.bounded,
            "estimate {wrong} s should destabilize (force ratio {})",
            m.force_ratio
        );
    }
}

#[test]
fn smith_suffers_from_time_varying_delay_where_mmsp_does_not() {
    // fig5-both: τ1(t), τ2(t) vary; the Smith predictor's fixed 1.5 s is right only on average.
    let s = fig("fig5-both");
    let smith = metrics(&s, CompensatorKind::Smith);
    let mmsp = metrics(&s, CompensatorKind::Mmsp);
    let still = metrics(&fig("fig4"), CompensatorKind::Smith);
    assert!(mmsp.bounded);
    assert!(
        smith.force_error_rms > 1.5 * mmsp.force_error_rms
            && smith.force_error_rms > 1.5 * still.force_error_rms,
        "smith {} vs mmsp {} (and smith at constant delay {})",
        smith.force_error_rms,
        mmsp.force_error_rms,
        still.force_error_rms
    );
}

/// Runs `s` with the wave halves and returns, per step, the energy stored in the channel
/// (what entered minus what left it, J) and the energy the device port put in, Σ F_m·ẋ_m·dt.
fn wave_energies(s: &Scenario) -> (Vec<f64>, Vec<f64>) {
    let p = s.compensator_params();
    let device = WaveDeviceHalf::<1>::new(&p, s.dt).unwrap();
    let env = WaveEnvironmentHalf::<1>::new(&p, s.dt).unwrap();
    let mut sim = Simulator::<1, _, _>::new(s, device, env).unwrap();
    let (mut stored, mut port) = (Vec::new(), Vec::new());
    let mut port_energy = 0.0;
    for _ in 0..s.steps() {
        let row = sim.step();
        port_energy += row.f_e_recv[0] * row.v_m[0] * s.dt;
        stored.push(
            sim.device_half().channel_energy_in() - sim.environment_half().channel_energy_out(),
        );
        port.push(port_energy);
    }
    (stored, port)
}

#[test]
fn wave_channel_energy_is_never_negative_for_any_constant_delay() {
    let delays =
        [(0.0, 0.0), (0.0004, 0.0013), (0.01, 0.003), (0.25, 0.05), (1.0, 0.5), (2.0, 3.0)];
    for (tau1, tau2) in delays {
        for (drift, cutoff, impedance) in
            [(0.0, 0.0, None), (5.0, 0.0, Some(40.0)), (2.0, 3.0, None)]
        {
            let mut s = fig("fig4");
            s.duration = 12.0;
            s.delays.tau1 = DelayProfile::Constant { delay: tau1 };
            s.delays.tau2 = DelayProfile::Constant { delay: tau2 };
            s.baselines.wave.drift_gain = drift;
            s.baselines.wave.filter_cutoff = cutoff;
            s.baselines.wave.impedance = impedance;
            let (stored, port) = wave_energies(&s);
            let label = format!("τ1 {tau1}, τ2 {tau2}, λ {drift}, f_c {cutoff}, b {impedance:?}");
            let (k, min) = stored
                .iter()
                .enumerate()
                .fold((0, f64::INFINITY), |m, (k, e)| if *e < m.1 { (k, *e) } else { m });
            assert!(
                min.is_finite() && min >= -1e-12,
                "{label}: channel energy {min} J at step {k}"
            );
            // Not vacuous: waves are in transit, and energy did flow through the device port.
            let most = stored.iter().fold(0.0f64, |m, e| m.max(*e));
            assert!(most > 1e-4 || tau1 + tau2 < 0.01, "{label}: nothing stored ({most} J)");
            assert!(port.iter().any(|e| e.abs() > 1e-3), "{label}: no energy exchanged");
            let metrics = metrics(&s, CompensatorKind::Wave);
            assert!(metrics.bounded, "{label}: wave variables must stay bounded");
        }
    }
}

#[test]
fn the_device_port_power_is_the_wave_power() {
    // F_m·ẋ_m = (u_m² − v_m²)/2 exactly (unfiltered): the power variables and the waves
    // describe the same energy flow.
    let s = fig("fig4");
    let (_, port) = wave_energies(&s);
    let p = s.compensator_params();
    let mut sim = Simulator::<1, _, _>::new(
        &s,
        WaveDeviceHalf::<1>::new(&p, s.dt).unwrap(),
        WaveEnvironmentHalf::<1>::new(&p, s.dt).unwrap(),
    )
    .unwrap();
    for (k, e) in port.iter().enumerate() {
        sim.step();
        let w = sim.device_half().channel_energy_in();
        assert!((w - e).abs() <= 1e-9 * (1.0 + e.abs()), "step {k}: wave {w} vs port {e}");
    }
}

#[test]
fn wave_variables_are_not_passive_under_time_varying_delay() {
    // The textbook caveat (Niemeyer & Slotine 2004; Lozano et al. 2002): a channel whose delay
    // varies holds some waves twice and drops others, so it can release energy it never got.
    let mut s = fig("fig4");
    let varying = DelayProfile::Sinusoid { mean: 0.3, amplitude: 0.25, period: 0.7, phase: 0.0 };
    s.delays.tau1 = varying.clone();
    s.delays.tau2 = varying;
    let (stored, _) = wave_energies(&s);
    let min = stored.iter().fold(0.0f64, |m, e| m.min(*e));
    assert!(min < -1e-3, "expected the varying channel to create energy (min {min} J)");
}

#[test]
fn wave_drift_correction_reduces_the_position_drift() {
    // Drift: x_m(t − τ1) − x_sd(t), the reference's offset from where the device was.
    let drift = |gain: f64| {
        let mut s = fig("fig4");
        s.duration = 40.0;
        s.baselines.wave.drift_gain = gain;
        let t = simulate(&s, CompensatorKind::Wave).unwrap();
        let d1 = 1000;
        let n = t.len();
        let last: f64 = (n - 4000..n).map(|k| (t.x_m[k - d1] - t.x_mr[k]).powi(2)).sum();
        (last / 4000.0).sqrt()
    };
    let (off, on) = (drift(0.0), drift(20.0));
    assert!(off > 0.01, "wave variables alone drift ({off} m)");
    assert!(on < off / 3.0, "drift correction: {on} m vs {off} m without");
}

/// A network direction with time-varying delay, jitter and Bernoulli loss (deterministic).
struct LossyChannel<T> {
    channel: DelayChannel<T>,
    state: u64,
    loss: f64,
    phase: f64,
    lost: u64,
}

impl<T: Copy> LossyChannel<T> {
    fn new(seed: u64, loss: f64, phase: f64) -> Self {
        Self { channel: DelayChannel::new(0.001, 1.0).unwrap(), state: seed, loss, phase, lost: 0 }
    }

    fn uniform(&mut self) -> f64 {
        // splitmix64
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        (z ^ (z >> 31)) as f64 / u64::MAX as f64
    }

    fn send(&mut self, k: u64, value: T) {
        // Losses come in bursts: a loss makes the next one likelier.
        let p = if self.lost > 0 && !self.lost.is_multiple_of(7) { 0.5 } else { self.loss };
        if self.uniform() < p {
            self.lost += 1;
            return;
        }
        let t = k as f64 * 0.001;
        let jitter = 0.04 * self.uniform();
        let delay = 0.25 + 0.2 * (std::f64::consts::TAU * t / 1.3 + self.phase).sin() + jitter;
        self.channel.send(k, delay, value);
    }
}

/// What a TDPA run over the bad network left behind.
struct TdpaRun {
    /// Lowest W_RL (device side) seen (J).
    w_rl: f64,
    /// Lowest W_LR (VE side) seen (J).
    w_lr: f64,
    /// Controller steps that hit a cap or floor.
    saturated: u64,
    /// Packets the network lost.
    lost: u64,
    /// Largest |F_e| (N).
    peak_force: f64,
    /// Energy that entered the channel through both ports, E_m^in + E_s^in (J).
    throughput: f64,
}

/// The loop of the simulator with TDPA halves over lossy, jittery, time-varying channels.
fn tdpa_over_a_bad_network(s: &Scenario) -> TdpaRun {
    let p = s.compensator_params();
    let mut device = TdpaDeviceHalf::<1>::new(&p, s.dt).unwrap();
    let mut env = TdpaEnvironmentHalf::<1>::new(&p, s.dt).unwrap();
    let mut plant = MassDamper::<1>::new(s.device, s.dt).unwrap();
    let mut operator = Operator::<1>::new(&s.operator).unwrap();
    let mut ve = VirtualEnvironment::<1>::new(&s.environment, s.dt).unwrap();
    let mut forward = LossyChannel::<ForwardSample<1>>::new(1, 0.2, 0.0);
    let mut backward = LossyChannel::<BackwardSample<1>>::new(2, 0.2, 1.0);
    let (mut w_rl, mut w_lr, mut peak) = (0.0f64, 0.0f64, 0.0f64);
    for k in 0..s.steps() as u64 {
        let t = k as f64 * s.dt;
        let (x_m, v_m) = (plant.x, plant.v);
        let cmd = device.step(&x_m, &v_m, backward.channel.receive(k));
        let f_h = operator.force(t, &x_m, &v_m);
        forward.send(k, cmd.sample);
        let (x_mr, v_mr) = env.reference(forward.channel.receive(k));
        let f_e = ve.step(&x_mr, &v_mr);
        backward.send(k, env.feedback(&f_e));
        plant.step(&(f_h - cmd.f_e_recv));
        w_rl = w_rl.min(device.observed_energy());
        w_lr = w_lr.min(env.observed_energy());
        peak = peak.max(f_e.norm());
        assert!(cmd.f_e_recv.iter().all(|f| f.is_finite()), "step {k}: non-finite force");
    }
    TdpaRun {
        w_rl,
        w_lr,
        saturated: device.saturated_steps() + env.saturated_steps(),
        lost: forward.lost + backward.lost,
        peak_force: peak,
        throughput: device.port_energies().0 + env.port_energies().0,
    }
}

fn unsaturated(mut s: Scenario) -> Scenario {
    s.baselines.tdpa.max_damping = Some(1e12);
    s.baselines.tdpa.max_admittance = Some(1e12);
    s.baselines.tdpa.min_velocity = 0.0;
    s.baselines.tdpa.min_force = 0.0;
    s
}

#[test]
fn tdpa_observers_stay_non_negative_under_varying_delay_jitter_and_loss() {
    for name in ["fig4", "fig6"] {
        // Controllers unsaturated (no cap, no floor): the guarantee is then exact.
        let run = tdpa_over_a_bad_network(&unsaturated(fig(name)));
        assert!(run.lost > 1000, "{name}: the network must lose packets ({})", run.lost);
        assert_eq!(run.saturated, 0, "{name}");
        assert!(
            run.w_rl >= -1e-12 && run.w_lr >= -1e-12,
            "{name}: W_RL {}, W_LR {}",
            run.w_rl,
            run.w_lr
        );
        assert!(run.peak_force > 0.5, "{name}: the wall must push back ({} N)", run.peak_force);
    }
}

#[test]
fn without_its_controllers_the_same_network_violates_passivity() {
    // Caps so small that the dampers do nothing: the observers alone see the channel
    // create energy — so the previous test's W ≥ 0 is the controllers' doing.
    let mut s = fig("fig4");
    s.baselines.tdpa.max_damping = Some(1e-12);
    s.baselines.tdpa.max_admittance = Some(1e-12);
    let run = tdpa_over_a_bad_network(&s);
    assert!(run.saturated > 0);
    assert!(run.w_rl.min(run.w_lr) < -1e-3, "W_RL {}, W_LR {}", run.w_rl, run.w_lr);
}

#[test]
fn tdpa_defaults_keep_the_energy_debt_small() {
    // With the real-world caps and floors the controllers do saturate on this network; the
    // debt they leave must stay a small share (< 5 %) of the energy that went through.
    let run = tdpa_over_a_bad_network(&fig("fig4"));
    assert!(run.saturated > 0, "the defaults are expected to saturate here");
    let debt = -run.w_rl.min(run.w_lr);
    assert!(debt < 0.05 * run.throughput, "debt {debt} J of {} J through", run.throughput);
    // …and the VE force stays of the order of the operator's (≤ 1.5 N), unlike without TDPA.
    assert!(run.peak_force < 20.0, "peak F_e {} N", run.peak_force);
}

#[test]
fn every_kind_builds_from_scenario_params_and_runs_finite() {
    for kind in CompensatorKind::ALL {
        for dof in [1usize, 3] {
            let mut s = fig("fig4");
            s.duration = 3.0;
            s.dof = dof;
            let pad = |v: Vec<f64>| {
                let mut v = v;
                v.resize(dof, 0.0);
                v
            };
            for w in &mut s.environment.walls {
                w.position = pad(w.position.clone());
                w.normal = pad(w.normal.clone());
            }
            let trace = simulate(&s, kind).unwrap();
            assert!(trace.f_e_recv.iter().chain(&trace.x_mr).all(|v| v.is_finite()), "{kind}");
            let half = kind.device_half::<3>(&s.compensator_params(), s.dt);
            assert!(half.is_ok(), "{kind}: {:?}", half.err());
        }
    }
}

#[test]
fn baselines_reject_invalid_settings_with_typed_errors() {
    let mut s = fig("fig4");
    s.baselines.wave.impedance = Some(-1.0);
    assert!(s.validate().is_err());
    assert!(CompensatorKind::Wave.device_half::<1>(&s.compensator_params(), s.dt).is_err());
    let mut s = fig("fig4");
    s.baselines.smith.delay_estimate = Some(f64::NAN);
    assert!(CompensatorKind::Smith.environment_half::<1>(&s.compensator_params(), s.dt).is_err());
    s.baselines.smith.delay_estimate = Some(1e9);
    assert!(CompensatorKind::Smith.environment_half::<1>(&s.compensator_params(), s.dt).is_err());
    let mut s = fig("fig4");
    s.baselines.tdpa.max_admittance = Some(0.0);
    assert!(CompensatorKind::Tdpa.environment_half::<1>(&s.compensator_params(), s.dt).is_err());
    // Without a scenario to fill them in, Smith and wave halves say what is missing.
    let bare = steadyhand_core::CompensatorParams::new(s.model.mass_damper(), 1.0);
    assert!(CompensatorKind::Smith.environment_half::<1>(&bare, 0.001).is_err());
    assert!(CompensatorKind::Wave.device_half::<1>(&bare, 0.001).is_err());
    assert!(CompensatorKind::Tdpa.environment_half::<1>(&bare, 0.001).is_err());
    assert!(CompensatorKind::Tdpa.device_half::<1>(&bare, 0.001).is_ok());
    assert!(CompensatorKind::Mmsp.environment_half::<1>(&bare, 0.001).is_ok());
}

#[test]
fn baselines_table_round_trips_through_toml() {
    let mut s = fig("fig4");
    assert!(!s.to_toml_string().unwrap().contains("baselines"), "defaults stay out of TOML");
    s.baselines.smith.delay_estimate = Some(1.25);
    s.baselines.wave.drift_gain = 2.0;
    s.baselines.tdpa.max_damping = Some(150.0);
    let text = s.to_toml_string().unwrap();
    let back = Scenario::from_toml_str(&text).unwrap();
    assert_eq!(back, s);
    let p = back.compensator_params();
    assert_eq!(p.baselines.smith.delay_estimate, Some(1.25));
    // The scenario-dependent defaults are filled in: b = 2 (B_c + K_c dt) = 22 N·s/m.
    assert_eq!(fig("fig4").compensator_params().baselines.wave.impedance, Some(22.0));
    assert_eq!(fig("fig4").compensator_params().baselines.smith.delay_estimate, Some(1.5));
    assert_eq!(fig("fig4").compensator_params().baselines.tdpa.max_admittance, Some(1.0 / 11.0));
    assert!(Scenario::from_toml_str(&text.replace("drift_gain", "drift_gian")).is_err());
}

#[test]
fn tdpa_does_not_believe_a_received_energy_that_grew_faster_than_the_peer_can_push() {
    // One forged backward sample claiming 10³⁰⁸ J (or NaN) must not lift the device's
    // passivity limit for the rest of the session; genuine energies, growing at most
    // max_power, are still believed after it.
    let s = fig("fig4");
    let p = s.compensator_params();
    let max_power = p.baselines.tdpa.max_power;
    let mut device = TdpaDeviceHalf::<1>::new(&p, s.dt).unwrap();
    let (x, v) = (steadyhand_core::Vector::<1>::zeros(), steadyhand_core::Vector::<1>::zeros());
    let sample = |energy: f64| {
        steadyhand_core::Latest::of(BackwardSample {
            f: steadyhand_core::Vector::<1>::zeros(),
            energy,
        })
    };
    for forged in [1e308, f64::NAN, f64::INFINITY] {
        device.step(&x, &v, &sample(forged));
        assert_eq!(device.observed_energy(), 0.0, "{forged} J is not believed");
    }
    assert_eq!(device.rejected_energies(), 3);
    // A genuine peer: 1 W for 100 ms, well under max_power.
    for k in 1..=100 {
        device.step(&x, &v, &sample(k as f64 * s.dt));
    }
    assert!((device.observed_energy() - 0.1).abs() < 1e-12, "{}", device.observed_energy());
    // Growth just above what max_power allows since the last believed value is not believed.
    device.step(&x, &v, &sample(0.1 + 2.0 * max_power * s.dt));
    assert!((device.observed_energy() - 0.1).abs() < 1e-12, "{}", device.observed_energy());
}
