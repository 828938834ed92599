//! How a scenario on the 2-link arm ([`crate::arm`]) fares across the arm's workspace: the
//! same task started from every home pose of a grid, each run judged against its zero-delay
//! reference ([`crate::verdict`]).
//!
//! The arm's apparent mass Λ(q) changes with the pose while MMSP's model M̂ stays the one the
//! scenario gives (identified at one pose, `steadyhand identify`): the map shows where that
//! constant model is still good enough — the paper's margin (figure 7) read across a real
//! device's workspace instead of across a model error chosen by hand.

use serde::{Deserialize, Serialize};

use crate::error::ParamError;
use crate::limits::PlausibleRange;
use crate::metrics::Metrics;
use crate::verdict::{self, Judgement};
use crate::{CompensatorKind, Scenario, simulate};

/// What became of the task started at one pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "outcome", rename_all = "kebab-case")]
pub enum PoseOutcome {
    /// No elbow-up pose puts the handle there (or only a nearly singular one).
    OutOfReach,
    /// The run never touched a wall (the arm could not reach it from there): nothing to judge.
    NoContact,
    /// The run's verdict against its zero-delay reference.
    Judged {
        /// The verdict, chatter and force multiple.
        judgement: Judgement,
    },
}

/// One pose of the map.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WorkspaceCell {
    /// The handle's distance from the base (m).
    pub reach: f64,
    /// The handle's angle about the base (rad).
    pub angle: f64,
    /// The extreme apparent masses there (kg), the eigenvalues of Λ(q), smallest first; none
    /// out of reach.
    pub apparent_mass: Option<(f64, f64)>,
    /// What the run did.
    #[serde(flatten)]
    pub outcome: PoseOutcome,
}

/// The map: `reaches × angles` cells, reach-major.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorkspaceMap {
    /// The scenario's name.
    pub scenario: String,
    /// The compensator every run used.
    pub compensator: String,
    /// The model MMSP used everywhere: M̂ (kg), B̂ (N·s/m).
    pub model: (f64, f64),
    /// Rows: the handle's distance from the base (m).
    pub reaches: Vec<f64>,
    /// Columns: its angle about the base (rad).
    pub angles: Vec<f64>,
    /// `cells[r * angles.len() + a]`.
    pub cells: Vec<WorkspaceCell>,
}

impl WorkspaceMap {
    /// The cell at row `r`, column `a`.
    pub fn cell(&self, r: usize, a: usize) -> &WorkspaceCell {
        &self.cells[r * self.angles.len() + a]
    }
}

/// The reach of a workspace map's poses, handle from shoulder: a millimetre to 100 m, far
/// beyond any haptic arm (a pose out of the arm's reach is reported as such, not refused).
/// `workspace --reaches` and the Python `workspace_map` take this range.
pub const REACH: PlausibleRange = PlausibleRange::closed(1e-3, 100.0, "m");

/// Runs `scenario` (which must have an `[arm]`) with `kind` from the home pose at every
/// (reach, angle) of the grid and judges each run. At most 10 000 poses.
pub fn workspace_map(
    scenario: &Scenario,
    kind: CompensatorKind,
    reaches: &[f64],
    angles: &[f64],
) -> Result<WorkspaceMap, ParamError> {
    scenario.validate()?;
    let Some(arm) = scenario.arm else {
        return Err(ParamError::Invalid {
            field: "arm".into(),
            reason: format!("scenario `{}` has no [arm] to map the workspace of", scenario.name),
        });
    };
    let invalid = |field: &str, reason: &str| ParamError::Invalid {
        field: field.into(),
        reason: reason.into(),
    };
    if reaches.is_empty() || angles.is_empty() || reaches.len() * angles.len() > 10_000 {
        return Err(invalid("workspace", "the grid needs 1 to 10 000 poses"));
    }
    if let Some(r) = reaches.iter().find(|r| !(r.is_finite() && **r > 0.0)) {
        return Err(invalid("workspace.reaches", &format!("{r} is not a positive distance")));
    }
    REACH.check_all("workspace.reaches", reaches)?;
    if let Some(a) =
        angles.iter().find(|a| !(a.is_finite() && a.abs() <= 2.0 * std::f64::consts::PI))
    {
        return Err(invalid("workspace.angles", &format!("{a} rad is not within ±2π")));
    }
    let mut cells = Vec::with_capacity(reaches.len() * angles.len());
    for &reach in reaches {
        for &angle in angles {
            let Some(home) = arm.pose_at(reach, angle) else {
                cells.push(WorkspaceCell {
                    reach,
                    angle,
                    apparent_mass: None,
                    outcome: PoseOutcome::OutOfReach,
                });
                continue;
            };
            let mut s = scenario.clone();
            s.arm = Some(crate::arm::ArmParams { home, ..arm });
            let trace = simulate(&s, kind)?;
            let outcome = if Metrics::of(&trace).contact_fraction == 0.0 {
                PoseOutcome::NoContact
            } else {
                PoseOutcome::Judged { judgement: verdict::judge(&s, &trace)? }
            };
            cells.push(WorkspaceCell {
                reach,
                angle,
                apparent_mass: Some(arm.apparent_mass_range(home)),
                outcome,
            });
        }
    }
    Ok(WorkspaceMap {
        scenario: scenario.name.clone(),
        compensator: kind.name().to_owned(),
        model: (scenario.model.mass, scenario.model.friction),
        reaches: reaches.to_vec(),
        angles: angles.to_vec(),
        cells,
    })
}
