//! `arm2`: `hand-contact-aware`'s task on a nonlinear device, a 2-link planar arm (paper
//! footnote 3, [`crate::arm`]) whose apparent mass varies over the workspace, with MMSP's
//! constant model identified at the home pose (docs/ARCHITECTURE.md, "A nonlinear device").

use crate::arm::ArmParams;
use crate::delay::DelayProfile;
use crate::environment::WallParams;
use crate::hand::{HandParams, ModelParams};
use crate::model::MassDamperParams;
use crate::operator::{OperatorConfig, Signal};
use crate::scenario::{Delays, Scenario};

/// The handle's distance from the base at the home pose (m), straight ahead (angle 0).
pub const HOME_REACH: f64 = 0.28;

/// Two 20 cm links of 250 g (uniform rods), a 50 g handle, 0.12 N·m·s/rad in each joint: a
/// desktop device's proportions, at home [`HOME_REACH`] from the base, straight ahead.
pub fn arm() -> ArmParams {
    let mut arm = ArmParams {
        lengths: [0.2, 0.2],
        masses: [0.25, 0.25],
        handle_mass: 0.05,
        joint_friction: [0.12, 0.12],
        home: [0.0, std::f64::consts::FRAC_PI_2],
    };
    arm.home = arm.pose_at(HOME_REACH, 0.0).expect("the home reach is inside the workspace");
    arm
}

/// M̂, B̂ as `steadyhand identify --scenario arm2 --amplitude 0.5 --f-min 2` measures them at
/// the home pose (independent multisines on the two axes, pooled; small and quick, so that the
/// arm stays near home): one constant model for the whole workspace.
pub const IDENTIFIED: MassDamperParams = MassDamperParams { mass: 0.219, friction: 3.57 };

/// The hand holding the arm: K_h = 300 N/m, B_h = 3 N·s/m, its target 2 cm inside the wall.
pub const HAND: HandParams = HandParams::fixed(300.0, 3.0);

/// `arm2`: an impedance hand (K_h = 300 N/m, B_h = 3 N·s/m) reaching 5 cm ahead of the home
/// pose, 2 cm into a wall 3 cm ahead, τ1 = τ2 = 0.1 s, on the arm; operator-aware MMSP with the
/// matched hand estimate and the constant model identified at the home pose.
pub fn arm2() -> Scenario {
    let mut s = super::hand::hand_contact_aware();
    s.name = "arm2".into();
    s.description = "a hand pressing the handle of a 2-link planar arm (apparent mass varying \
                     over the workspace) into a wall, operator-aware MMSP with a constant model \
                     identified at the home pose"
        .into();
    s.dof = 2;
    s.arm = Some(arm());
    s.device = IDENTIFIED;
    s.model = ModelParams { hand: Some(HAND), ..IDENTIFIED.into() };
    s.operator = OperatorConfig::Impedance {
        stiffness: HAND.stiffness,
        damping: HAND.damping,
        target: Signal::Ramp { slope: 0.05, start: 0.0, duration: 1.0 },
        direction: Some(vec![1.0, 0.0]),
        origin: None,
    };
    s.delays = Delays {
        tau1: DelayProfile::Constant { delay: 0.1 },
        tau2: DelayProfile::Constant { delay: 0.1 },
    };
    s.environment.walls = vec![WallParams {
        position: vec![0.03, 0.0],
        normal: vec![-1.0, 0.0],
        stiffness: 3000.0,
        damping: 2.0,
    }];
    s
}
