//! Shared scenarios end to end: every user of a scenario in its world, for its duration.

use steadyhand_core::sim::Row;
use steadyhand_core::world::config::WorldConfig;
use steadyhand_core::{CompensatorKind, ParamError, ProbeWorld, Scenario, SharedSimulator, Trace};

use crate::rigid::RigidWorld;

/// One body's path through a run: its pose after every step.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyTrack {
    /// The body's name.
    pub name: String,
    /// Position of its centre (m) after each step.
    pub positions: Vec<[f64; 3]>,
    /// Orientation `[x, y, z, w]` after each step.
    pub rotations: Vec<[f64; 4]>,
}

/// The energy books of a rigid run at its end (see [`crate::energy`]), in J.
#[derive(Debug, Clone, PartialEq)]
pub struct EnergyReport {
    /// Energy that entered through each user's coupling, Σ F_e·ṗ dt.
    pub entered: Vec<f64>,
    /// Energy the world stores at the end, relative to the start.
    pub stored: f64,
    /// The largest energy the world held beyond what entered, over the run (≤ 0 ideally).
    pub generated_max: f64,
    /// The most energy the world produced over any interval of the run (≤ 0 ideally: 0).
    pub burst_max: f64,
    /// Energy dissipated by the end: entered − stored (− placed).
    pub dissipated: f64,
}

/// How close `world.target.body` came to `world.target.position` (horizontal distance, m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetReport {
    /// At the end.
    pub final_distance: f64,
    /// The smallest over the run.
    pub min_distance: f64,
    /// `world.target.tolerance`.
    pub tolerance: f64,
}

impl TargetReport {
    /// Whether the body ends within the tolerance.
    pub fn reached(&self) -> bool {
        self.final_distance <= self.tolerance
    }
}

/// A shared run: one trace per user and what the world did.
#[derive(Debug, Clone, PartialEq)]
pub struct SharedRun {
    /// User i's trace (their loop's signals, probe in their device coordinates).
    pub users: Vec<Trace>,
    /// The users' names, in index order.
    pub names: Vec<String>,
    /// Every body's path (empty for a probe world).
    pub bodies: Vec<BodyTrack>,
    /// The rigid world's energy books (none for a probe world).
    pub energy: Option<EnergyReport>,
    /// The target, if the world has one.
    pub target_distance: Option<TargetReport>,
}

/// Runs every user of `scenario` in its world for its duration: `world = None | Probes` is
/// the core's [`ProbeWorld`] (any DOF 1..=6), `Rigid` a [`RigidWorld`] (3 DOF). `kinds` has
/// one compensator per user, or one for all. The scenario is validated first; every error
/// is one line.
pub fn simulate(scenario: &Scenario, kinds: &[CompensatorKind]) -> Result<SharedRun, ParamError> {
    scenario.validate()?;
    let users = scenario.user_scenarios()?;
    let kinds = per_user(kinds, users.len())?;
    let names = scenario.user_names();
    match &scenario.world {
        Some(WorldConfig::Rigid(_)) => rigid(scenario, &users, &kinds, names),
        None | Some(WorldConfig::Probes) => {
            let users = match scenario.dof {
                1 => probes::<1>(scenario, &users, &kinds),
                2 => probes::<2>(scenario, &users, &kinds),
                3 => probes::<3>(scenario, &users, &kinds),
                4 => probes::<4>(scenario, &users, &kinds),
                5 => probes::<5>(scenario, &users, &kinds),
                6 => probes::<6>(scenario, &users, &kinds),
                n => Err(ParamError::Invalid {
                    field: "dof".into(),
                    reason: format!("must be 1..={} (got {n})", steadyhand_core::MAX_DOF),
                }),
            }?;
            Ok(SharedRun { users, names, bodies: Vec::new(), energy: None, target_distance: None })
        }
    }
}

/// One compensator per user: `kinds` as is, or its single entry for everyone.
fn per_user(kinds: &[CompensatorKind], users: usize) -> Result<Vec<CompensatorKind>, ParamError> {
    match kinds {
        [one] => Ok(vec![*one; users]),
        k if k.len() == users => Ok(k.to_vec()),
        k => Err(ParamError::Invalid {
            field: "compensators".into(),
            reason: format!(
                "{} compensators for {users} users (give one, or one per user)",
                k.len()
            ),
        }),
    }
}

fn probes<const N: usize>(
    scenario: &Scenario,
    users: &[Scenario],
    kinds: &[CompensatorKind],
) -> Result<Vec<Trace>, ParamError> {
    let world = ProbeWorld::<N>::new(&scenario.environment, scenario.dt, users.len())?;
    let sim = SharedSimulator::from_scenarios(users, kinds, world)?;
    Ok(sim.run(scenario.steps(), &scenario.environment.walls))
}

fn rigid(
    scenario: &Scenario,
    users: &[Scenario],
    kinds: &[CompensatorKind],
    names: Vec<String>,
) -> Result<SharedRun, ParamError> {
    let world = RigidWorld::from_scenario(scenario)?;
    let mut sim = SharedSimulator::from_scenarios(users, kinds, world)?;
    let steps = scenario.steps();
    let mut traces: Vec<Trace> =
        (0..users.len()).map(|_| Trace::with_capacity(3, scenario.dt, Vec::new(), steps)).collect();
    let mut bodies: Vec<BodyTrack> = sim
        .world()
        .bodies()
        .map(|b| BodyTrack {
            name: b.name.to_owned(),
            positions: Vec::with_capacity(steps),
            rotations: Vec::with_capacity(steps),
        })
        .collect();
    let mut rows = vec![Row::<3>::zero(); users.len()];
    let mut min_distance = f64::INFINITY;
    for _ in 0..steps {
        sim.step(&mut rows);
        sim.push_rows(&mut traces, &rows);
        for (track, body) in bodies.iter_mut().zip(sim.world().bodies()) {
            track.positions.push(body.position);
            track.rotations.push(body.rotation);
        }
        if let Some(d) = sim.world().target_distance() {
            min_distance = min_distance.min(d);
        }
    }
    let world = sim.world();
    let e = world.energy();
    let energy = EnergyReport {
        entered: (0..users.len()).map(|i| e.entered(i)).collect(),
        stored: e.stored(),
        generated_max: e.generated_max(),
        burst_max: e.burst_max(),
        dissipated: e.dissipated(),
    };
    let target_distance = world.target_distance().zip(world.target_tolerance()).map(|(d, tol)| {
        TargetReport { final_distance: d, min_distance: min_distance.min(d), tolerance: tol }
    });
    Ok(SharedRun { users: traces, names, bodies, energy: Some(energy), target_distance })
}
