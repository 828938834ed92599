//! `shared-walls`: the probe world with three users on fig4's wall, each with their own
//! time-varying delays.

use crate::delay::DelayProfile;
use crate::operator::{OperatorConfig, Signal};
use crate::scenario::{Delays, Scenario};
use crate::users::UserConfig;
use crate::world::config::WorldConfig;

use super::{fig4, varying_delay};

/// Three users share fig4's VE (wall at 0.20 m, K_e = 3000 N/m), one probe each
/// ([`crate::ProbeWorld`]), for 60 s. Each has their own delays, all time-varying:
///
/// - `user0`: fig5-both's τ1(t) ∈ [0.5, 1.5] s and τ2(t) ∈ [0.25, 0.75] s;
/// - `user1`: a sinusoidal round trip, τ1 = τ2 = 0.2 ± 0.1 s over 7 s (slope ≤ 0.09);
/// - `user2`: a short, varying τ1(t) ∈ [0.05, 0.15] s and a constant τ2 = 0.1 s, with an
///   operator out of phase with the others (they press on the wall at different times).
///
/// Device, model, coupling and probe are fig4's. By eq. (8) each user is a passive port of
/// the world whatever their delays do, so every user stays bounded with MMSP; without
/// compensation each user's delayed loop of eq. (1) is unstable on the wall, as in fig4.
pub fn shared_walls() -> Scenario {
    let mut s = fig4();
    s.name = "shared-walls".into();
    s.description =
        "three users on fig4's wall in one probe world, each with time-varying delays".into();
    s.duration = 60.0;
    let sinusoid =
        |mean, amplitude, period| DelayProfile::Sinusoid { mean, amplitude, period, phase: 0.0 };
    let out_of_phase = OperatorConfig::Force {
        signal: Signal::Sinusoid {
            amplitude: 1.0,
            frequency: 0.25,
            phase: std::f64::consts::PI,
            offset: 0.5,
        },
        direction: None,
    };
    s.users = vec![
        UserConfig {
            delays: Some(Delays { tau1: varying_delay(0.5, 1.5), tau2: varying_delay(0.25, 0.75) }),
            ..UserConfig::default()
        },
        UserConfig {
            delays: Some(Delays { tau1: sinusoid(0.2, 0.1, 7.0), tau2: sinusoid(0.2, 0.1, 7.0) }),
            ..UserConfig::default()
        },
        UserConfig {
            operator: Some(out_of_phase),
            delays: Some(Delays {
                tau1: varying_delay(0.05, 0.15),
                tau2: DelayProfile::Constant { delay: 0.1 },
            }),
            ..UserConfig::default()
        },
    ];
    s.world = Some(WorldConfig::Probes);
    s
}
