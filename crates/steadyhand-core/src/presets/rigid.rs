//! `shared-push` and `shared-squeeze`: two users in one rigid world (the `steadyhand-world`
//! crate runs them; the core only describes them).
//!
//! Both presets share, beside fig4's coupling (K_c = 1000 N/m, B_c = 10 N·s/m) and probe
//! (m_e = 0.02 kg, b_e = 0.5 N·s/m):
//!
//! - **Users**: the paper's device (M = 0.2 kg, B = 3 N·s/m) with the matched model
//!   (M̂ = M, B̂ = B), α = 1 and force operators (eq. 8 holds for an exogenous F_h). `near` has
//!   τ1 = τ2 = 25 ms (50 ms round trip, a continental link), `far` τ1 = τ2 = 150 ms (300 ms,
//!   an intercontinental one). With such delays the uncompensated loop of eq. (1) is
//!   unstable on any stiff contact (the device's 0.2 kg on the 1000 N/m coupling swings at
//!   ≈ 11 Hz, a period shorter than either round trip), so each preset also shows the claim.
//! - **Solver**: [`SOLVER`]: 8 iterations, CCD, contacts at 250 Hz with damping ratio 5 (see
//!   the `steadyhand-world` crate docs for the measurements: a probe pressed 5 cm into a 1 cm
//!   plate sinks 1 mm and does not buzz, where 60 Hz contacts let it sink 13 mm); these are
//!   also the defaults of [`SolverParams`], spelled out so the presets do not move with them.
//! - z is up; the floor is the ground plane z = 0.

use crate::delay::DelayProfile;
use crate::environment::{CouplingParams, EnvironmentConfig, ProbeParams};
use crate::model::MassDamperParams;
use crate::operator::{OperatorConfig, Signal};
use crate::scenario::{Delays, Scenario};
use crate::users::UserConfig;
use crate::world::config::{
    BallProbeParams, BodyConfig, Motion, RigidWorldConfig, ShapeConfig, SolverParams, TargetConfig,
    WorldConfig,
};

/// The solver settings of both presets: 8 iterations, CCD, 250 Hz contacts, ζ = 5.
pub const SOLVER: SolverParams =
    SolverParams { iterations: 8, ccd: true, contact_frequency: 250.0, contact_damping_ratio: 5.0 };

/// Constant delays τ1 = τ2 = `one_way` s.
fn symmetric(one_way: f64) -> Delays {
    Delays {
        tau1: DelayProfile::Constant { delay: one_way },
        tau2: DelayProfile::Constant { delay: one_way },
    }
}

/// The top level both presets share: 3 DOF, 1 kHz, the paper's device and matched model,
/// fig4's coupling and probe, no walls; `users` and `world` are filled in by each preset.
fn two_user_base(name: &str, description: &str, duration: f64) -> Scenario {
    let device = MassDamperParams { mass: 0.2, friction: 3.0 };
    Scenario {
        name: name.into(),
        description: description.into(),
        duration,
        dt: 0.001,
        dof: 3,
        alpha: 1.0,
        device,
        arm: None,
        model: device.into(),
        operator: OperatorConfig::Force {
            signal: Signal::Constant { value: 0.0 },
            direction: None,
        },
        environment: EnvironmentConfig {
            coupling: CouplingParams { stiffness: 1000.0, damping: 10.0 },
            probe: ProbeParams { mass: 0.02, damping: 0.5 },
            walls: Vec::new(),
        },
        delays: symmetric(0.025),
        baselines: Default::default(),
        users: Vec::new(),
        world: None,
    }
}

/// A user called `name` with τ1 = τ2 = `one_way`, the probe at `origin` and `operator`.
fn user(name: &str, one_way: f64, origin: [f64; 3], operator: OperatorConfig) -> UserConfig {
    UserConfig {
        name: Some(name.into()),
        delays: Some(symmetric(one_way)),
        origin: Some(origin.to_vec()),
        operator: Some(operator),
        ..UserConfig::default()
    }
}

/// The ground plane z = 0 with friction `friction`.
fn floor(friction: f64) -> BodyConfig {
    BodyConfig {
        name: "floor".into(),
        shape: ShapeConfig::Ground,
        motion: Motion::Static,
        mass: None,
        friction,
        restitution: 0.0,
        position: vec![0.0; 3],
        rotation: vec![0.0; 3],
    }
}

/// A box called `name` with half extents `half` at `position`; dynamic with `mass` if given.
fn cuboid(
    name: &str,
    half: [f64; 3],
    position: [f64; 3],
    mass: Option<f64>,
    friction: f64,
) -> BodyConfig {
    BodyConfig {
        name: name.into(),
        shape: ShapeConfig::Box { half_extents: half.to_vec() },
        motion: if mass.is_some() { Motion::Dynamic } else { Motion::Static },
        mass,
        friction,
        restitution: 0.0,
        position: position.to_vec(),
        rotation: vec![0.0; 3],
    }
}

/// Two users push a 1 kg box 0.30 m across the floor, up against a fixed stop, and keep
/// pressing it there (60 s).
///
/// - **Box**: 1 kg, a 10 cm cube (half extents 0.05 m) resting at the origin; friction 0.4
///   with the floor (also 0.4), so sliding it takes μ m g = 3.9 N: more than either user
///   ever pushes alone, less than both together.
/// - **Stop**: a fixed block (half extents 0.02 × 0.15 × 0.05 m) whose face is at x = 0.35 m,
///   so the box's centre comes to rest at the target x = 0.30 m (`world.target`, tolerance
///   2 cm). Pressing the box on the stop makes the contact chain probe–box–stop rigid: the
///   stiff contact on which the uncompensated delayed loop goes unstable.
/// - **Users**: `near` and `far` stand behind the box at y = ∓2.5 cm, their probes (radius
///   1 cm) 1 cm behind its back face (origins x = −0.07 m, z = 0.05 m, the box's mid-height).
///   Each pushes along +x with F_h = 2.5 N + 1.0 N · sin(2π · 0.25 Hz · t), `far` half a
///   period later: each alone 1.5–3.5 N, together a steady 5 N, so the box slides at
///   ≈ (5 − 3.9) N / (2 B̂) = 0.18 m/s and reaches the stop within ≈ 2 s (the users' hands
///   carry it: at the VE each is the mass-damper (M̂, B̂) of eq. 8); then the two press it on
///   the stop in turn, a fig4-like repeated press for each.
pub fn shared_push() -> Scenario {
    let mut s = two_user_base(
        "shared-push",
        "two users (50 ms and 300 ms round trips) push a 1 kg box 0.3 m across a floor onto a stop",
        60.0,
    );
    let push = |phase: f64| OperatorConfig::Force {
        signal: Signal::Sinusoid { amplitude: 1.0, frequency: 0.25, phase, offset: 2.5 },
        direction: Some(vec![1.0, 0.0, 0.0]),
    };
    s.users = vec![
        user("near", 0.025, [-0.07, -0.025, 0.05], push(0.0)),
        user("far", 0.150, [-0.07, 0.025, 0.05], push(std::f64::consts::PI)),
    ];
    s.world = Some(WorldConfig::Rigid(RigidWorldConfig {
        gravity: vec![0.0, 0.0, -9.81],
        probe: BallProbeParams { radius: 0.01 },
        bodies: vec![
            floor(0.4),
            cuboid("box", [0.05; 3], [0.0, 0.0, 0.05], Some(1.0), 0.4),
            cuboid("stop", [0.02, 0.15, 0.05], [0.37, 0.0, 0.05], None, 0.4),
        ],
        solver: SOLVER,
        target: Some(TargetConfig {
            body: "box".into(),
            position: vec![0.30, 0.0, 0.05],
            tolerance: 0.02,
        }),
    }));
    s
}

/// Mass (kg) of the box of `shared-squeeze`.
const SQUEEZE_MASS: f64 = 0.2;
/// Lift per unit squeeze in each user's force direction (±1, 0, LIFT).
const LIFT: f64 = 0.4;

/// The squeeze s(t) (N) of `shared-squeeze` at the knots (t, s), linear in between.
///
/// With each user's F_h = s(t) · (±1, 0, 0.4), the box of mass m rises at
/// `v = 0.4 (s − s_hold) / B̂` once s exceeds `s_hold = m g / (2 · 0.4) = 2.45 N` (the lift
/// of both users equals the weight; each hand's B̂ = 3 N·s/m takes the rest), hovers at
/// `s = s_hold`, and slips when the grip `μ s` of a side falls below half its weight,
/// s < m g / (2 μ) = 1.23 N.
pub const SQUEEZE_KNOTS: [(f64, f64); 7] =
    [(0.0, 0.0), (2.0, 2.0), (4.0, 3.0), (5.0, 3.0), (6.0, 2.4525), (50.0, 2.4525), (52.0, 0.0)];

/// Spacing (s) of the sampled squeeze.
const SQUEEZE_SPACING: f64 = 0.05;

/// [`SQUEEZE_KNOTS`] sampled every 50 ms for `duration` s (zero-order hold in between: steps
/// of at most 0.025 N), rounded to 0.1 mN.
fn squeeze_signal(duration: f64) -> Signal {
    let n = (duration / SQUEEZE_SPACING).round() as usize + 1;
    let at = |t: f64| {
        let k = SQUEEZE_KNOTS;
        let i = k.iter().rposition(|&(tk, _)| tk <= t).unwrap_or(0);
        match k.get(i + 1) {
            Some(&(t1, s1)) => {
                let (t0, s0) = k[i];
                s0 + (s1 - s0) * (t - t0) / (t1 - t0)
            }
            None => k[i].1,
        }
    };
    let values = (0..n).map(|j| (at(j as f64 * SQUEEZE_SPACING) * 1e4).round() / 1e4).collect();
    Signal::Sampled { dt: SQUEEZE_SPACING, values }
}

/// Two users grasp a 0.2 kg box between their probes, lift it about 13 cm, hold it up for
/// 44 s and let it go (60 s): a cooperative grasp, held by friction alone.
///
/// - **Box**: 0.2 kg, a 6 cm cube (half extents 0.03 m) on the floor at the origin;
///   friction 0.8 (rubbery), which a probe's contact takes as is, and 0.65 with the floor
///   (friction 0.5).
/// - **Users**: `near` (left, origin x = −0.05 m) and `far` (right, x = +0.05 m) hold their
///   probes (radius 1.5 cm) 5 mm off the box's sides at its mid-height (z = 0.03 m). Each
///   pushes with F_h = s(t) · (±1, 0, 0.4): a squeeze s toward the box and a lift 0.4 s.
///   The phases of s(t) ([`SQUEEZE_KNOTS`]): 0–2 s grasp (s to 2 N: the lift, 0.8 N each,
///   is below the weight, 1.96 N, and the floor still holds the box); 2–4 s to 3 N, lift-off
///   at s_hold = 2.45 N; 4–5 s held at 3 N, rising ≈ 7 cm/s; 5–6 s back to s_hold; 6–50 s
///   hover (each grip μ s = 1.96 N carries twice its share of the weight); 50–52 s release:
///   below 1.23 N the grip slips and the box drops to the floor.
pub fn shared_squeeze() -> Scenario {
    let duration = 60.0;
    let mut s = two_user_base(
        "shared-squeeze",
        "two users (50 ms and 300 ms round trips) squeeze a 0.2 kg box between their probes and lift it",
        duration,
    );
    let grip = |side: f64| OperatorConfig::Force {
        signal: squeeze_signal(duration),
        direction: Some(vec![side, 0.0, LIFT]),
    };
    let half = 0.03;
    let radius = 0.015;
    let reach = half + radius + 0.005;
    s.users = vec![
        user("near", 0.025, [-reach, 0.0, half], grip(1.0)),
        user("far", 0.150, [reach, 0.0, half], grip(-1.0)),
    ];
    s.world = Some(WorldConfig::Rigid(RigidWorldConfig {
        gravity: vec![0.0, 0.0, -9.81],
        probe: BallProbeParams { radius },
        bodies: vec![
            floor(0.5),
            cuboid("box", [half; 3], [0.0, 0.0, half], Some(SQUEEZE_MASS), 0.8),
        ],
        solver: SOLVER,
        target: None,
    }));
    s
}
