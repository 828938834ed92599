//! An impedance hand in contact with fig4's wall: where plain MMSP chatters and operator-aware
//! MMSP ([`crate::hand`]) does not.
//!
//! The hand `F_h = K_h (x_d − x_m) + B_h (ẋ_d − ẋ_m)` (K_h = 1000 N/m, B_h = 5 N·s/m) brings
//! its target x_d from 0 to 5 cm inside the wall (0.25 m) over the first second and holds it
//! there; τ1 = τ2 = 25 ms (a 50 ms round trip). The VE is fig4's (coupling K_c = 1000 N/m,
//! wall K_e = 3000 N/m, in series 750 N/m), so the undelayed loop settles where the hand and
//! the series spring balance: `K_h (0.25 − x) = 750 (x − 0.2)`, x ≈ 0.2286 m, F_e ≈ 21.4 N.

use crate::delay::DelayProfile;
use crate::hand::HandParams;
use crate::operator::{OperatorConfig, Signal};
use crate::scenario::{Delays, Scenario};

/// K_h (N/m) and B_h (N·s/m) of the presets' hand.
pub const HAND: HandParams = HandParams::fixed(1000.0, 5.0);
/// Where the hand's target is held: 5 cm inside fig4's wall at 0.20 m (m).
pub const TARGET_DEPTH: f64 = 0.25;

/// `hand-contact`: the impedance hand above against fig4's wall, plain MMSP's model (no hand
/// estimate), τ1 = τ2 = 25 ms.
pub fn hand_contact() -> Scenario {
    let mut s = super::fig4();
    s.name = "hand-contact".into();
    s.description = "impedance hand (K_h = 1000 N/m, B_h = 5 N s/m) holding its target 5 cm \
                     inside fig4's wall, tau1 = tau2 = 25 ms"
        .into();
    s.duration = 10.0;
    s.operator = OperatorConfig::Impedance {
        stiffness: HAND.stiffness,
        damping: HAND.damping,
        target: Signal::Ramp { slope: TARGET_DEPTH, start: 0.0, duration: 1.0 },
        direction: None,
        origin: None,
    };
    s.delays = Delays {
        tau1: DelayProfile::Constant { delay: 0.025 },
        tau2: DelayProfile::Constant { delay: 0.025 },
    };
    s
}

/// `hand-contact-aware`: `hand-contact` with operator-aware MMSP, the hand estimate matched
/// (`[model.hand]` K̂_h = K_h, B̂_h = B_h).
pub fn hand_contact_aware() -> Scenario {
    let mut s = hand_contact();
    s.name = "hand-contact-aware".into();
    s.description =
        "hand-contact with operator-aware MMSP: a matched hand estimate in [model.hand]".into();
    s.model.hand = Some(HAND);
    s
}

/// `hand-contact-online`: `hand-contact` with operator-aware MMSP estimating the hand while
/// the session runs (`[model.hand] estimate = "online"`, from zero).
pub fn hand_contact_online() -> Scenario {
    let mut s = hand_contact();
    s.name = "hand-contact-online".into();
    s.description = "hand-contact with operator-aware MMSP estimating the hand online".into();
    s.model.hand = Some(HandParams::online());
    s
}
