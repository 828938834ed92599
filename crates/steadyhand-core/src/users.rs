//! The `[[users]]` array of a scenario: several distant users in one world.
//!
//! Each entry is one user with their own device (M, B), model (M̂, B̂), α, operator and
//! delays τ1ᵢ(t), τ2ᵢ(t); a field left out is taken from the top level of the scenario, so a
//! shared scenario states once what its users have in common. User i drives port i of the
//! world.
//!
//! ```toml
//! [[users]]
//! name = "near"
//! delays = { tau1 = { kind = "constant", delay = 0.025 }, tau2 = { kind = "constant", delay = 0.025 } }
//! origin = [-0.1, 0.0, 0.05]    # rigid world: where this user's probe is when the device is at 0
//! [[users]]
//! name = "far"
//! index = 1                     # optional; default its place in the array
//! model = { mass = 0.25, friction = 3.0 }
//! ```

use serde::{Deserialize, Serialize};

use crate::error::ParamError;
use crate::hand::ModelParams;
use crate::model::MassDamperParams;
use crate::operator::OperatorConfig;
use crate::scenario::{Delays, Scenario};

/// Largest number of users one scenario may hold.
pub const MAX_USERS: usize = 64;

/// One user of a shared scenario; every field but `origin` defaults to the scenario's own.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct UserConfig {
    /// The user's port in the world, 0..K; default the entry's place in `[[users]]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub index: Option<usize>,
    /// A name for reports; default `user{i}`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Degrees of freedom; must equal the scenario's (all users of a world share them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dof: Option<usize>,
    /// α of this user.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha: Option<f64>,
    /// This user's device: M, B.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub device: Option<MassDamperParams>,
    /// This user's model: M̂, B̂.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<ModelParams>,
    /// Who pushes on this user's device.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub operator: Option<OperatorConfig>,
    /// This user's τ1ᵢ(t), τ2ᵢ(t).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delays: Option<Delays>,
    /// Rigid world only: the world position (m) of this user's probe when the device is at
    /// x = 0, three components; default the origin.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub origin: Option<Vec<f64>>,
}

impl Scenario {
    /// How many users the scenario has: the length of `[[users]]`, or 1 without it.
    pub fn user_count(&self) -> usize {
        self.users.len().max(1)
    }

    /// Whether the scenario is a shared one (`[[users]]` or `[world]` given).
    pub fn is_shared(&self) -> bool {
        !self.users.is_empty() || self.world.is_some()
    }

    /// `Ok` for a single-user scenario; for a shared one an error saying that `what` (e.g. "a
    /// live session", with a hint where to go instead) takes one user: a guard where only one user can be served, so that the
    /// other users of a shared scenario are never silently dropped.
    pub fn require_single_user(&self, what: &str) -> Result<(), ParamError> {
        if !self.is_shared() {
            return Ok(());
        }
        Err(ParamError::Invalid {
            field: "users".into(),
            reason: format!(
                "`{}` is a shared scenario ({} users, {} world), but {what} takes one user",
                self.name,
                self.user_count(),
                self.world.as_ref().map_or("probes", |w| w.kind()),
            ),
        })
    }

    /// The users in index order, each as a single-user scenario: the top level with the
    /// user's own fields put in, named `{scenario}/{user}`, without `[[users]]` and
    /// `[world]`. A scenario without `[[users]]` is its one user.
    pub fn user_scenarios(&self) -> Result<Vec<Scenario>, ParamError> {
        let order = self.user_order()?;
        let mut base = self.clone();
        base.users.clear();
        base.world = None;
        if self.users.is_empty() {
            return Ok(vec![base]);
        }
        Ok(order.iter().map(|&j| self.merged_user(&base, j)).collect())
    }

    /// Entry `j` of `[[users]]` put into `base` (the top level without users and world).
    fn merged_user(&self, base: &Scenario, j: usize) -> Scenario {
        let u = &self.users[j];
        let mut s = base.clone();
        s.name = format!("{}/{}", self.name, self.user_name(j));
        s.dof = u.dof.unwrap_or(self.dof);
        s.alpha = u.alpha.unwrap_or(self.alpha);
        s.device = u.device.unwrap_or(self.device);
        s.model = u.model.unwrap_or(self.model);
        if let Some(op) = &u.operator {
            s.operator = op.clone();
        }
        if let Some(d) = &u.delays {
            s.delays = d.clone();
        }
        s
    }

    /// The users' names in index order (`user{i}` where none is given).
    pub fn user_names(&self) -> Vec<String> {
        match self.user_order() {
            Ok(order) if !self.users.is_empty() => {
                order.iter().map(|&j| self.user_name(j)).collect()
            }
            _ => vec!["user0".into()],
        }
    }

    /// The users' probe origins in index order (zeros where none is given).
    pub fn user_origins(&self) -> Vec<[f64; 3]> {
        let origin = |u: &UserConfig| match u.origin.as_deref() {
            Some([x, y, z]) => [*x, *y, *z],
            _ => [0.0; 3],
        };
        match self.user_order() {
            Ok(order) if !self.users.is_empty() => {
                order.iter().map(|&j| origin(&self.users[j])).collect()
            }
            _ => vec![[0.0; 3]],
        }
    }

    fn user_name(&self, j: usize) -> String {
        let u = &self.users[j];
        u.name.clone().unwrap_or_else(|| format!("user{}", u.index.unwrap_or(j)))
    }

    /// `order[i]` = the entry of `[[users]]` that is user i.
    fn user_order(&self) -> Result<Vec<usize>, ParamError> {
        let k = self.users.len();
        let mut order = vec![usize::MAX; k];
        for (j, u) in self.users.iter().enumerate() {
            let i = u.index.unwrap_or(j);
            if i >= k {
                return Err(ParamError::Invalid {
                    field: format!("users[{j}].index"),
                    reason: format!("{i} is not a user index of a scenario with {k} users"),
                });
            }
            if order[i] != usize::MAX {
                return Err(ParamError::Invalid {
                    field: format!("users[{j}].index"),
                    reason: format!("user {i} is already users[{}]", order[i]),
                });
            }
            order[i] = j;
        }
        Ok(order)
    }

    /// Checks `[[users]]` and `[world]`: indices, DOF, origins, each user's own fields (as a
    /// single-user scenario) and the world for the users' DOF.
    pub(crate) fn validate_shared(&self) -> Result<(), ParamError> {
        if self.users.len() > MAX_USERS {
            return Err(ParamError::Invalid {
                field: "users".into(),
                reason: format!("at most {MAX_USERS} users (got {})", self.users.len()),
            });
        }
        self.user_order()?;
        for (j, u) in self.users.iter().enumerate() {
            let Some(name) = &u.name else { continue };
            // Names become file names (`sim --csv`), topic parts and entity ids.
            let valid = !name.is_empty()
                && name.len() <= 64
                && name.chars().all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c));
            if !valid {
                return Err(ParamError::Invalid {
                    field: format!("users[{j}].name"),
                    reason: format!("`{name}`: 1 to 64 letters, digits, `_`, `-` or `.`"),
                });
            }
        }
        let names = self.user_names();
        for (i, name) in names.iter().enumerate() {
            if let Some(j) = names[..i].iter().position(|n| n == name) {
                return Err(ParamError::Invalid {
                    field: "users".into(),
                    reason: format!("users {j} and {i} are both called `{name}`"),
                });
            }
        }
        let rigid = matches!(self.world, Some(crate::world::config::WorldConfig::Rigid(_)));
        for (j, u) in self.users.iter().enumerate() {
            if let Some(dof) = u.dof
                && dof != self.dof
            {
                return Err(ParamError::Invalid {
                    field: format!("users[{j}].dof"),
                    reason: format!(
                        "{dof}, but the scenario's users have {} (all users of a world share their DOF)",
                        self.dof
                    ),
                });
            }
            if let Some(origin) = &u.origin {
                if !rigid {
                    return Err(ParamError::Invalid {
                        field: format!("users[{j}].origin"),
                        reason: "only a rigid world places probes (set [world] kind = \"rigid\")"
                            .into(),
                    });
                }
                crate::environment::check_vector(&format!("users[{j}].origin"), origin, 3)?;
                crate::limits::POSITION.check_all(&format!("users[{j}].origin"), origin)?;
            }
        }
        let mut base = self.clone();
        base.users.clear();
        base.world = None;
        for j in 0..self.users.len() {
            self.merged_user(&base, j).validate().map_err(|e| e.within(&format!("users[{j}]")))?;
        }
        if let Some(world) = &self.world {
            world.validate(self.dof)?;
            if rigid && !self.environment.walls.is_empty() {
                return Err(ParamError::Invalid {
                    field: "environment.walls".into(),
                    reason: "a rigid world has bodies, not walls (see [[world.bodies]])".into(),
                });
            }
        }
        Ok(())
    }
}
