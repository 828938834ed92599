//! The `[world]` table of a scenario: which world the users touch, as data.
//!
//! ```toml
//! [world]
//! kind = "rigid"                 # or "probes": one probe per user among environment.walls
//! gravity = [0.0, 0.0, -9.81]    # m/s², z up (default)
//! probe = { radius = 0.02 }      # each user's probe is a ball; mass and damping from [environment.probe]
//! solver = { iterations = 8, ccd = true, contact_frequency = 250.0, contact_damping_ratio = 5.0 }
//! target = { body = "box", position = [0.5, 0.0, 0.05], tolerance = 0.05 }   # optional goal
//! [[world.bodies]]
//! name = "floor"
//! shape = { kind = "ground" }    # the half-space z ≤ position[2]
//! friction = 0.4
//! [[world.bodies]]
//! name = "box"
//! motion = "dynamic"             # or "static" (default)
//! shape = { kind = "box", half_extents = [0.05, 0.05, 0.05] }
//! mass = 1.0
//! friction = 0.4
//! restitution = 0.0
//! position = [0.2, 0.0, 0.05]
//! rotation = [0.0, 0.0, 0.0]     # scaled axis (rad)
//! ```
//!
//! The rigid world itself (rapier3d-f64) lives in the `steadyhand-world` crate; the core only
//! holds and checks its description, so that a scenario file is read and validated the same
//! way wherever it is used. Coordinates are the world's: user i's probe sits at
//! `users[i].origin + x_e`, with x_e the probe position in that user's device coordinates.

use serde::{Deserialize, Serialize};

use crate::error::{ParamError, finite, non_negative, positive};

/// Which world the users of a scenario touch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum WorldConfig {
    /// One probe per user among the half-space walls of `[environment]`
    /// ([`crate::ProbeWorld`]); the probes do not touch each other.
    Probes,
    /// A rigid-body world (the `steadyhand-world` crate): bodies, a ground, gravity, and one
    /// ball probe per user, all of which touch each other. 3-DOF users only.
    Rigid(RigidWorldConfig),
}

/// A rigid-body world: bodies, gravity, the users' ball probes and the solver settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct RigidWorldConfig {
    /// Gravity (m/s²), three components; default `[0, 0, −9.81]` (z up).
    #[serde(default = "default_gravity")]
    pub gravity: Vec<f64>,
    /// The users' probes: balls of this radius, with the mass and damping of
    /// `[environment.probe]`, pulled toward each user's x_mr by the coupling C(s) of
    /// `[environment.coupling]`. Gravity does not act on them (a probe is a virtual pen).
    pub probe: BallProbeParams,
    /// The bodies of the world, in order.
    #[serde(default)]
    pub bodies: Vec<BodyConfig>,
    /// Contact and solver settings.
    #[serde(default)]
    pub solver: SolverParams,
    /// An optional goal: where a body should be brought (reported, and checked by tests).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target: Option<TargetConfig>,
}

fn default_gravity() -> Vec<f64> {
    vec![0.0, 0.0, -9.81]
}

/// Each user's probe in a rigid world.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct BallProbeParams {
    /// Radius (m), > 0.
    pub radius: f64,
}

/// One body of a rigid world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct BodyConfig {
    /// A name for reports, recordings and `target.body`; unique within the world.
    pub name: String,
    /// Its shape.
    pub shape: ShapeConfig,
    /// Whether it moves.
    #[serde(default)]
    pub motion: Motion,
    /// Mass (kg) of a dynamic body, > 0; a static body has none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mass: Option<f64>,
    /// Coulomb friction coefficient, ≥ 0 (default 0.5).
    #[serde(default = "default_friction")]
    pub friction: f64,
    /// Restitution, 0..=1 (default 0: contacts do not bounce).
    #[serde(default)]
    pub restitution: f64,
    /// Initial position of its centre (m); default the origin.
    #[serde(default = "zero3")]
    pub position: Vec<f64>,
    /// Initial orientation as a scaled rotation axis (rad); default none.
    #[serde(default = "zero3")]
    pub rotation: Vec<f64>,
}

fn default_friction() -> f64 {
    0.5
}

fn zero3() -> Vec<f64> {
    vec![0.0; 3]
}

/// Whether a body moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum Motion {
    /// Fixed in the world.
    #[default]
    Static,
    /// Moves under gravity, contacts and the probes.
    Dynamic,
}

/// The shape of a body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ShapeConfig {
    /// A box with these half extents (m) along its x, y, z.
    Box {
        /// Half extents (m), three components, each > 0.
        half_extents: Vec<f64>,
    },
    /// A ball.
    Ball {
        /// Radius (m), > 0.
        radius: f64,
    },
    /// A cylinder along the body's z axis.
    Cylinder {
        /// Radius (m), > 0.
        radius: f64,
        /// Half its height (m), > 0.
        half_height: f64,
    },
    /// The ground: the half-space below the horizontal plane through the body's position
    /// (z up). Static only.
    Ground,
}

/// Contact and solver settings of a rigid world. The defaults (8 iterations, CCD, 250 Hz,
/// ζ = 5) are chosen so that a probe pressed by a 1000 N/m coupling neither tunnels through
/// a 1 cm box nor buzzes on it at dt = 1 ms, sinking 1 mm under 50 N (see the
/// `steadyhand-world` crate's documentation for the measurements behind them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct SolverParams {
    /// Solver iterations per step, 1..=64.
    pub iterations: usize,
    /// Continuous collision detection on every dynamic body and probe.
    pub ccd: bool,
    /// Natural frequency of the contact constraints (Hz), > 0: their stiffness.
    pub contact_frequency: f64,
    /// Damping ratio of the contact constraints, ≥ 0.
    pub contact_damping_ratio: f64,
}

impl Default for SolverParams {
    fn default() -> Self {
        Self { iterations: 8, ccd: true, contact_frequency: 250.0, contact_damping_ratio: 5.0 }
    }
}

/// Where a body should be brought.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct TargetConfig {
    /// The body's name.
    pub body: String,
    /// The target position of its centre (m), three components.
    pub position: Vec<f64>,
    /// How close counts as reached (m), > 0; distances are measured in the horizontal plane
    /// (x, y).
    pub tolerance: f64,
}

impl WorldConfig {
    /// The `kind` as written in a scenario.
    pub fn kind(&self) -> &'static str {
        match self {
            WorldConfig::Probes => "probes",
            WorldConfig::Rigid(_) => "rigid",
        }
    }

    /// Checks the world for users with `dof` degrees of freedom; errors name the field under
    /// `world.`.
    pub fn validate(&self, dof: usize) -> Result<(), ParamError> {
        match self {
            WorldConfig::Probes => Ok(()),
            WorldConfig::Rigid(rigid) => {
                if dof != 3 {
                    return Err(ParamError::Invalid {
                        field: "world.kind".into(),
                        reason: format!("a rigid world needs 3-DOF users (the scenario has {dof})"),
                    });
                }
                rigid.validate()
            }
        }
    }
}

impl RigidWorldConfig {
    /// Checks every body, the probe, the solver and the target.
    pub fn validate(&self) -> Result<(), ParamError> {
        vector3("world.gravity", &self.gravity)?;
        crate::limits::ACCELERATION.check_all("world.gravity", &self.gravity)?;
        positive("world.probe.radius", self.probe.radius)?;
        crate::limits::LENGTH.check("world.probe.radius", self.probe.radius)?;
        if self.bodies.len() > MAX_BODIES {
            return Err(ParamError::Invalid {
                field: "world.bodies".into(),
                reason: format!("at most {MAX_BODIES} bodies (got {})", self.bodies.len()),
            });
        }
        for (i, body) in self.bodies.iter().enumerate() {
            body.validate(&format!("world.bodies[{i}]"))?;
            if let Some(j) = self.bodies[..i].iter().position(|b| b.name == body.name) {
                return Err(ParamError::Invalid {
                    field: format!("world.bodies[{i}].name"),
                    reason: format!("`{}` is already the name of world.bodies[{j}]", body.name),
                });
            }
        }
        let s = &self.solver;
        if s.iterations == 0 || s.iterations > 64 {
            return Err(ParamError::Invalid {
                field: "world.solver.iterations".into(),
                reason: format!("must be 1..=64 (got {})", s.iterations),
            });
        }
        positive("world.solver.contact_frequency", s.contact_frequency)?;
        crate::limits::FREQUENCY.check("world.solver.contact_frequency", s.contact_frequency)?;
        non_negative("world.solver.contact_damping_ratio", s.contact_damping_ratio)?;
        crate::limits::RATIO
            .check("world.solver.contact_damping_ratio", s.contact_damping_ratio)?;
        if let Some(t) = &self.target {
            let Some(body) = self.bodies.iter().find(|b| b.name == t.body) else {
                return Err(ParamError::Invalid {
                    field: "world.target.body".into(),
                    reason: format!("no body is called `{}`", t.body),
                });
            };
            if body.motion != Motion::Dynamic {
                return Err(ParamError::Invalid {
                    field: "world.target.body".into(),
                    reason: format!("`{}` is static and cannot be moved to a target", t.body),
                });
            }
            vector3("world.target.position", &t.position)?;
            crate::limits::POSITION.check_all("world.target.position", &t.position)?;
            positive("world.target.tolerance", t.tolerance)?;
            crate::limits::LENGTH.check("world.target.tolerance", t.tolerance)?;
        }
        Ok(())
    }

    /// The index of the body called `name`.
    pub fn body_index(&self, name: &str) -> Option<usize> {
        self.bodies.iter().position(|b| b.name == name)
    }
}

/// Largest number of bodies a rigid world may hold (a guard against a typo, not a limit of
/// the engine).
pub const MAX_BODIES: usize = 10_000;

impl BodyConfig {
    /// Checks the body; `field` prefixes errors.
    pub fn validate(&self, field: &str) -> Result<(), ParamError> {
        let f = |name: &str| format!("{field}.{name}");
        if self.name.is_empty() {
            return Err(ParamError::Invalid {
                field: f("name"),
                reason: "must not be empty".into(),
            });
        }
        match &self.shape {
            ShapeConfig::Box { half_extents } => {
                vector3(&f("shape.half_extents"), half_extents)?;
                for (i, h) in half_extents.iter().enumerate() {
                    positive(&format!("{field}.shape.half_extents[{i}]"), *h)?;
                    crate::limits::LENGTH.check(&format!("{field}.shape.half_extents[{i}]"), *h)?;
                }
            }
            ShapeConfig::Ball { radius } => {
                positive(&f("shape.radius"), *radius)?;
                crate::limits::LENGTH.check(&f("shape.radius"), *radius)?;
            }
            ShapeConfig::Cylinder { radius, half_height } => {
                positive(&f("shape.radius"), *radius)?;
                crate::limits::LENGTH.check(&f("shape.radius"), *radius)?;
                positive(&f("shape.half_height"), *half_height)?;
                crate::limits::LENGTH.check(&f("shape.half_height"), *half_height)?;
            }
            ShapeConfig::Ground => {
                if self.motion != Motion::Static {
                    return Err(ParamError::Invalid {
                        field: f("motion"),
                        reason: "the ground is static".into(),
                    });
                }
            }
        }
        match (self.motion, self.mass) {
            (Motion::Dynamic, None) => {
                return Err(ParamError::Invalid {
                    field: f("mass"),
                    reason: "a dynamic body needs a mass".into(),
                });
            }
            (Motion::Dynamic, Some(m)) => {
                positive(&f("mass"), m)?;
                crate::limits::MASS.check(&f("mass"), m)?;
            }
            (Motion::Static, Some(_)) => {
                return Err(ParamError::Invalid {
                    field: f("mass"),
                    reason: "a static body has no mass (set motion = \"dynamic\")".into(),
                });
            }
            (Motion::Static, None) => {}
        }
        non_negative(&f("friction"), self.friction)?;
        crate::limits::FRICTION.check(&f("friction"), self.friction)?;
        non_negative(&f("restitution"), self.restitution)?;
        if self.restitution > 1.0 {
            return Err(ParamError::Invalid {
                field: f("restitution"),
                reason: format!("must be 0..=1 (got {})", self.restitution),
            });
        }
        vector3(&f("position"), &self.position)?;
        crate::limits::POSITION.check_all(&f("position"), &self.position)?;
        vector3(&f("rotation"), &self.rotation)?;
        crate::limits::PHASE.check_all(&f("rotation"), &self.rotation)
    }
}

/// Checks that `v` has three finite components.
fn vector3(field: &str, v: &[f64]) -> Result<(), ParamError> {
    if v.len() != 3 {
        return Err(ParamError::Invalid {
            field: field.into(),
            reason: format!("needs 3 components (got {})", v.len()),
        });
    }
    v.iter().enumerate().try_for_each(|(i, x)| finite(&format!("{field}[{i}]"), *x).map(drop))
}
