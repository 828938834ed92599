//! The paper's scenarios (its §4, figures 4–6) as ready-made [`Scenario`]s, plus `fig4-3dof`,
//! figure 4 on a 3-DOF device, the shared scenes (`shared-walls`, `shared-push`,
//! `shared-squeeze`) and an impedance hand against fig4's wall ([`hand`]: `hand-contact`,
//! `hand-contact-aware`, `hand-contact-online`).
//!
//! The paper fixes the device (m = 0.2 kg, b = 3 N·s/m), the wall position (0.20 m) and the
//! delays; it gives no wall stiffness, coupling gains or force amplitude. The values chosen
//! here, shared by every preset:
//!
//! - **Wall**: K_e = 3000 N/m, B_e = 2 N·s/m — in the 10³–10⁴ N/m range commercial
//!   impedance devices render stably at 1 kHz.
//! - **Virtual coupling**: K_c = 1000 N/m, B_c = 10 N·s/m. Adams–Hannaford passivity of the
//!   sampled coupling needs B_c ≥ K_c·dt/2 = 0.5 N·s/m; 10 N·s/m keeps the coupled model mass
//!   (0.2 kg) well damped (ζ ≈ 0.35) while staying transparent at hand speeds.
//! - **Probe**: m_e = 0.02 kg, b_e = 0.5 N·s/m: a light pen, so that x_e follows x_mr closely
//!   in free space.
//! - **Operator**: F_h = 0.5 N + 1.0 N · sin(2π · 0.25 Hz · t), between −0.5 and 1.5 N. The
//!   mean pushes the free device toward the wall (steady speed ≈ 0.17 m/s plus the swing
//!   A/(bω) ≈ 0.21 m), so it reaches 0.20 m in about a second, then each period presses on the
//!   wall with up to 1.5 N and pulls back off it for a moment: a contact every 4 s, not just
//!   one (with a zero-mean force the free mass would be pushed back out of reach by the first
//!   contact's impulse, since a force-driven mass-damper integrates force into position).

use crate::delay::DelayProfile;
use crate::environment::{CouplingParams, EnvironmentConfig, ProbeParams, WallParams};
use crate::error::ParamError;
use crate::model::MassDamperParams;
use crate::operator::{OperatorConfig, Signal};
use crate::scenario::{Delays, Scenario};

pub mod arm;
pub use arm::arm2;
pub mod hand;
pub use hand::{hand_contact, hand_contact_aware, hand_contact_online};
mod shared;
pub use shared::shared_walls;
pub mod rigid;
pub use rigid::{shared_push, shared_squeeze};

/// Names of all presets, in the order `steadyhand presets` lists them.
pub const NAMES: [&str; 13] = [
    "fig4",
    "fig5-tau1",
    "fig5-tau2",
    "fig5-both",
    "fig6",
    "fig4-3dof",
    "shared-walls",
    "shared-push",
    "shared-squeeze",
    "hand-contact",
    "hand-contact-aware",
    "hand-contact-online",
    "arm2",
];

/// The preset called `name`.
pub fn by_name(name: &str) -> Result<Scenario, ParamError> {
    match name {
        "fig4" => Ok(fig4()),
        "fig5-tau1" => Ok(fig5_tau1()),
        "fig5-tau2" => Ok(fig5_tau2()),
        "fig5-both" => Ok(fig5_both()),
        "fig6" => Ok(fig6()),
        "fig4-3dof" => Ok(fig4_3dof()),
        "shared-walls" => Ok(shared::shared_walls()),
        "shared-push" => Ok(rigid::shared_push()),
        "shared-squeeze" => Ok(rigid::shared_squeeze()),
        "hand-contact" => Ok(hand::hand_contact()),
        "hand-contact-aware" => Ok(hand::hand_contact_aware()),
        "hand-contact-online" => Ok(hand::hand_contact_online()),
        "arm2" => Ok(arm::arm2()),
        other => Err(ParamError::UnknownPreset(other.to_owned())),
    }
}

/// All presets.
pub fn all() -> Vec<Scenario> {
    NAMES.iter().map(|n| by_name(n).expect("every listed preset exists")).collect()
}

/// Paper figure 4: contact with a stiff wall under constant delays τ1 = 1 s, τ2 = 0.5 s,
/// matched model (M̂ = M, B̂ = B).
pub fn fig4() -> Scenario {
    let device = MassDamperParams { mass: 0.2, friction: 3.0 };
    Scenario {
        name: "fig4".into(),
        description:
            "stiff wall at 0.20 m, constant delays tau1 = 1 s, tau2 = 0.5 s, matched model".into(),
        duration: 20.0,
        dt: 0.001,
        dof: 1,
        alpha: 1.0,
        device,
        arm: None,
        model: device.into(),
        operator: OperatorConfig::Force {
            signal: Signal::Sinusoid { amplitude: 1.0, frequency: 0.25, phase: 0.0, offset: 0.5 },
            direction: None,
        },
        environment: EnvironmentConfig {
            coupling: CouplingParams { stiffness: 1000.0, damping: 10.0 },
            probe: ProbeParams { mass: 0.02, damping: 0.5 },
            walls: vec![WallParams {
                position: vec![0.2],
                normal: vec![-1.0],
                stiffness: 3000.0,
                damping: 2.0,
            }],
        },
        delays: Delays {
            tau1: DelayProfile::Constant { delay: 1.0 },
            tau2: DelayProfile::Constant { delay: 0.5 },
        },
        baselines: Default::default(),
        users: Vec::new(),
        world: None,
    }
}

/// A causal delay that alternates constant and varying stretches between `low` and `high`
/// seconds, repeating every 20 s for 10 minutes: hold the middle value 3 s, rise to `high`
/// over 3 s, hold 4 s, fall to `low` over 6 s, hold 2 s, return to the middle over 2 s.
/// The steepest slope is (high − low)/6 s·… ≤ 0.25 for the values used here, far from the
/// causality limit τ̇ < 1.
fn varying_delay(low: f64, high: f64) -> DelayProfile {
    let mid = 0.5 * (low + high);
    let cycle = [(0.0, mid), (3.0, mid), (6.0, high), (10.0, high), (16.0, low), (18.0, low)];
    let mut points = Vec::new();
    for period in 0..30 {
        let t0 = 20.0 * f64::from(period);
        points.extend(cycle.iter().map(|&(t, d)| [t0 + t, d]));
    }
    points.push([600.0, mid]);
    DelayProfile::PiecewiseLinear { points }
}

/// Paper figure 5, case 1: τ1(t) varying in [0.5, 1.5] s, τ2 = 0.5 s constant.
pub fn fig5_tau1() -> Scenario {
    let mut s = fig4();
    s.name = "fig5-tau1".into();
    s.description = "as fig4 with tau1(t) varying causally in [0.5, 1.5] s".into();
    s.delays.tau1 = varying_delay(0.5, 1.5);
    s
}

/// Paper figure 5, case 2: τ1 = 1 s constant, τ2(t) varying in [0.25, 0.75] s (around
/// fig4's 0.5 s; the paper gives no range for τ2).
pub fn fig5_tau2() -> Scenario {
    let mut s = fig4();
    s.name = "fig5-tau2".into();
    s.description = "as fig4 with tau2(t) varying causally in [0.25, 0.75] s".into();
    s.delays.tau2 = varying_delay(0.25, 0.75);
    s
}

/// Paper figure 5, case 3: both delays varying.
pub fn fig5_both() -> Scenario {
    let mut s = fig4();
    s.name = "fig5-both".into();
    s.description = "as fig4 with tau1(t) in [0.5, 1.5] s and tau2(t) in [0.25, 0.75] s".into();
    s.delays.tau1 = varying_delay(0.5, 1.5);
    s.delays.tau2 = varying_delay(0.25, 0.75);
    s
}

/// Paper figure 6: fig4 with a wrong model, m̂ = 0.3 kg, b̂ = 5 N·s/m (paper §4.1).
pub fn fig6() -> Scenario {
    let mut s = fig4();
    s.name = "fig6".into();
    s.description = "as fig4 with model error: m_hat = 0.3 kg, b_hat = 5 N s/m".into();
    s.model = MassDamperParams { mass: 0.3, friction: 5.0 }.into();
    s
}

/// Figure 4 on a 3-DOF device: the same device, model, delays, coupling, probe and wall, with
/// the wall plane and the operator force turned onto the diagonal `d = (1, 1, 1)/√3`. The
/// wall passes through `0.2·d` with outward normal `−d`, and F_h(t) acts along `d`. The
/// device, model and probe are isotropic, so the motion stays on the diagonal and its
/// component along `d` is fig4's 1-DOF run (to rounding): a 3-DOF check of the whole loop,
/// VE solve included.
pub fn fig4_3dof() -> Scenario {
    let mut s = fig4();
    let d = 1.0 / 3f64.sqrt();
    s.name = "fig4-3dof".into();
    s.description =
        "fig4 in 3 DOF: wall and operator force along the diagonal (1,1,1)/sqrt(3)".into();
    s.dof = 3;
    let wall = &mut s.environment.walls[0];
    wall.position = vec![0.2 * d; 3];
    wall.normal = vec![-d; 3];
    if let OperatorConfig::Force { direction, .. } = &mut s.operator {
        *direction = Some(vec![d; 3]);
    }
    s
}
