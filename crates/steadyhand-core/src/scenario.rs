//! Scenarios as data: everything a simulation needs, loadable from TOML.
//!
//! ```toml
//! name = "my-wall"
//! duration = 20.0          # s
//! dt = 0.001               # s (default 1 kHz)
//! dof = 1                  # default 1
//! alpha = 1.0              # force gain α (default 1)
//! device = { mass = 0.2, friction = 3.0 }   # plant M, B
//! model  = { mass = 0.2, friction = 3.0 }   # M̂, B̂ used by the compensator
//! [operator]
//! kind = "force"
//! signal = { kind = "sinusoid", amplitude = 2.0, frequency = 0.1 }
//! [environment]
//! coupling = { stiffness = 1000.0, damping = 10.0 }
//! probe = { mass = 0.02, damping = 0.1 }
//! walls = [{ position = [0.2], normal = [-1.0], stiffness = 3000.0, damping = 0.0 }]
//! [delays]
//! tau1 = { kind = "constant", delay = 1.0 }
//! tau2 = { kind = "constant", delay = 0.5 }
//! # Optional: settings of the baseline compensators (every field has a default).
//! [baselines]
//! smith = { delay_estimate = 1.5 }     # s; default tau1(0) + tau2(0)
//! wave = { impedance = 22.0, drift_gain = 0.0, filter_cutoff = 0.0 }  # default b = 2 (B_c + K_c dt)
//! tdpa = { max_damping = 200.0, min_velocity = 1e-4, max_admittance = 0.09, min_force = 1e-4, max_power = 100.0 }
//! ```

use serde::{Deserialize, Serialize};

use crate::arm::ArmParams;
use crate::compensator::{BaselineParams, CompensatorParams};
use crate::delay::DelayProfile;
use crate::environment::EnvironmentConfig;
use crate::error::{ParamError, TomlError, finite, positive};
use crate::hand::ModelParams;
use crate::model::MassDamperParams;
use crate::operator::OperatorConfig;
use crate::users::UserConfig;
use crate::world::config::WorldConfig;

/// Largest number of steps a scenario may ask for (≈ 11.6 days at 1 kHz): a guard against a
/// typo allocating all memory for the trace.
pub const MAX_STEPS: u64 = 1_000_000_000;

/// The two channel delays.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct Delays {
    /// τ1(t): device → VE.
    pub tau1: DelayProfile,
    /// τ2(t): VE → device.
    pub tau2: DelayProfile,
}

/// One experiment: device, model, operator, VE and delays.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name (a preset's name, or the user's).
    pub name: String,
    /// One line on what it shows.
    #[serde(default)]
    pub description: String,
    /// Simulated time (s).
    pub duration: f64,
    /// Step (s); 0.001 = 1 kHz.
    #[serde(default = "default_dt")]
    pub dt: f64,
    /// Degrees of freedom, 1..=[`crate::MAX_DOF`].
    #[serde(default = "default_dof")]
    pub dof: usize,
    /// α, the gain on the fed-back force (paper eq. 3).
    #[serde(default = "default_alpha")]
    pub alpha: f64,
    /// The real device (plant): M, B. With an `[arm]`, the arm is the plant and `device`
    /// only stands for it where a mass-damper is needed (the linear analysis).
    pub device: MassDamperParams,
    /// A 2-link planar arm as the device (paper footnote 3, [`crate::arm`]; `dof` = 2): its
    /// apparent mass varies over the workspace. Absent: the mass-damper `device`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arm: Option<ArmParams>,
    /// The compensator's model of it: M̂, B̂, and optionally the operator's hand K̂_h, B̂_h
    /// (`[model.hand]`: operator-aware MMSP, [`crate::hand`]).
    pub model: ModelParams,
    /// Who pushes on the device.
    pub operator: OperatorConfig,
    /// The virtual environment.
    pub environment: EnvironmentConfig,
    /// Channel delays.
    pub delays: Delays,
    /// Settings of the classic Smith predictor, wave variables and TDPA (optional table).
    #[serde(default, skip_serializing_if = "BaselineParams::is_default")]
    pub baselines: BaselineParams,
    /// The users of a shared scenario ([`crate::users`]); empty: one user, the top level.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub users: Vec<UserConfig>,
    /// The world the users touch ([`crate::world::config`]); none: one probe per user among
    /// `environment.walls`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub world: Option<WorldConfig>,
}

fn default_dt() -> f64 {
    0.001
}

fn default_dof() -> usize {
    1
}

fn default_alpha() -> f64 {
    1.0
}

impl Scenario {
    /// Checks every field; the error names the first offending one.
    ///
    /// First what the constructors check (finite values, positive masses, vector lengths,
    /// …), then that every value lies in its plausible range ([`crate::limits`]).
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("duration", self.duration)?;
        positive("dt", self.dt)?;
        if self.dof == 0 || self.dof > crate::MAX_DOF {
            return Err(ParamError::Invalid {
                field: "dof".into(),
                reason: format!("must be 1..={} (got {})", crate::MAX_DOF, self.dof),
            });
        }
        let steps = self.duration / self.dt;
        if steps > MAX_STEPS as f64 {
            return Err(ParamError::Invalid {
                field: "duration".into(),
                reason: format!("{steps:.3e} steps exceed the limit of {MAX_STEPS}"),
            });
        }
        finite("alpha", self.alpha)?;
        self.device.validate("device")?;
        if let Some(arm) = &self.arm {
            arm.validate("arm")?;
            if self.dof != 2 {
                return Err(ParamError::Invalid {
                    field: "arm".into(),
                    reason: format!("the 2-link arm moves in 2 DOF, the scenario has {}", self.dof),
                });
            }
        }
        self.model.validate("model")?;
        self.operator.validate("operator", self.dof)?;
        self.environment.validate("environment", self.dof)?;
        self.delays.tau1.validate("delays.tau1")?;
        self.delays.tau2.validate("delays.tau2")?;
        self.baselines.validate("baselines")?;
        crate::limits::check_scenario(self)?;
        // (After the ranges, so that a dt out of its range is named as such, not as a
        // duration too short for it.)
        if self.steps() == 0 {
            // A run of no steps has nothing to judge: it would report `bounded` of nothing.
            return Err(ParamError::Invalid {
                field: "duration".into(),
                reason: format!(
                    "{} is less than half a step (dt = {}): the run would have no steps",
                    crate::limits::DURATION.quantity(self.duration),
                    crate::limits::DT.quantity(self.dt)
                ),
            });
        }
        self.validate_shared()
    }

    /// What is valid but breaks an assumption of the paper, one line each (empty when
    /// nothing does): today a non-causal delay profile, τ̇ ≥ 1 somewhere
    /// ([`DelayProfile::is_causal`]), of the top level or of a user. Such a run is simulated
    /// (a later sample then overtakes an earlier one, which the channel drops newest-wins),
    /// but the stability argument of eq. 8 assumes τ̇ < 1. `steadyhand sim` prints these on
    /// stderr; the Python package has them as `Scenario.warnings` and on every trace.
    pub fn warnings(&self) -> Vec<String> {
        let mut delays = vec![(String::from("delays"), &self.delays)];
        for (i, u) in self.users.iter().enumerate() {
            if let Some(d) = &u.delays {
                delays.push((format!("users[{i}].delays"), d));
            }
        }
        let mut out = Vec::new();
        for (path, d) in delays {
            for (name, profile) in [("tau1", &d.tau1), ("tau2", &d.tau2)] {
                if !profile.is_causal() {
                    out.push(format!(
                        "{path}.{name} is not causal: its rate reaches {:.3} (τ̇ ≥ 1), so later \
                         samples overtake earlier ones (dropped, newest wins) and the paper's \
                         stability argument (eq. 8, τ̇ < 1) does not hold",
                        profile.max_rate()
                    ));
                }
            }
        }
        out
    }

    /// The same scenario with τ1 = τ2 = 0 (its users' too): the undelayed loop that
    /// [`crate::verdict`] judges a run against.
    pub fn zero_delay_reference(&self) -> Scenario {
        let mut s = self.clone();
        let zero = Delays {
            tau1: DelayProfile::Constant { delay: 0.0 },
            tau2: DelayProfile::Constant { delay: 0.0 },
        };
        s.delays = zero.clone();
        for u in &mut s.users {
            if u.delays.is_some() {
                u.delays = Some(zero.clone());
            }
        }
        s
    }

    /// Number of steps the simulation runs: `round(duration / dt)`.
    pub fn steps(&self) -> usize {
        (self.duration / self.dt).round() as usize
    }

    /// The compensator parameters (M̂, B̂, α and the baselines' settings) of this scenario,
    /// with the defaults that depend on the scenario filled in: a missing Smith delay estimate
    /// becomes `τ1(0) + τ2(0)` (the round trip a ping at the start would measure), a missing
    /// wave impedance `2·(B_c + K_c·dt)` and a missing TDPA admittance cap `1/(B_c + K_c·dt)`
    /// (see [`crate::environment::CouplingParams::step_impedance`]).
    pub fn compensator_params(&self) -> CompensatorParams {
        let mut baselines = self.baselines;
        if baselines.smith.delay_estimate.is_none() {
            baselines.smith.delay_estimate =
                Some(self.delays.tau1.at(0.0) + self.delays.tau2.at(0.0));
        }
        // A coupling with neither stiffness nor damping has no one-step loop to respect:
        // then take 1 N·s/m and 1 m/(N·s).
        let z = self.environment.coupling.step_impedance(self.dt);
        if baselines.wave.impedance.is_none() {
            baselines.wave.impedance = Some(if z > 0.0 { 2.0 * z } else { 1.0 });
        }
        if baselines.tdpa.max_admittance.is_none() {
            baselines.tdpa.max_admittance = Some(if z > 0.0 { 1.0 / z } else { 1.0 });
        }
        CompensatorParams {
            model: self.model.mass_damper(),
            alpha: self.alpha,
            baselines,
            hand: self.model.hand,
        }
    }

    /// Parses and validates a scenario from TOML text.
    ///
    /// A syntax or type error is a [`ParamError::Toml`] whose message is one line naming the
    /// line and the key, e.g. ``line 12, key `device.mass`: invalid type: string "a",
    /// expected f64``; [`TomlError::detail`] has the parser's full report.
    pub fn from_toml_str(text: &str) -> Result<Self, ParamError> {
        let s = parse_toml(text).map_err(ParamError::Toml)?;
        s.validate()?;
        Ok(s)
    }

    /// The scenario as TOML text that [`Scenario::from_toml_str`] reads back.
    pub fn to_toml_string(&self) -> Result<String, ParamError> {
        toml::to_string(self)
            .map_err(|e| ParamError::Toml(TomlError::new(None, None, e.to_string(), e.to_string())))
    }

    /// A built-in scenario by name (see [`crate::presets`]).
    pub fn preset(name: &str) -> Result<Self, ParamError> {
        crate::presets::by_name(name)
    }
}

/// Deserializes a scenario, locating any error by line and dotted key.
fn parse_toml(text: &str) -> Result<Scenario, TomlError> {
    let de = toml::Deserializer::parse(text).map_err(|e| {
        // A syntax error: the parser knows where, not in which field.
        let line = e.span().map(|span| line_of(text, span.start));
        let key = line.and_then(|line| key_on_line(text, line));
        TomlError::new(line, key, e.message(), e.to_string())
    })?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let e = e.into_inner();
        // An error of the document itself (a missing top-level field) has no useful line.
        let root = path == ".";
        let line = if root { None } else { e.span().map(|span| line_of(text, span.start)) };
        TomlError::new(line, (!root).then_some(path), e.message(), e.to_string())
    })
}

/// The 1-based line holding byte `offset` of `text`.
fn line_of(text: &str, offset: usize) -> usize {
    let end = offset.min(text.len());
    text.as_bytes()[..end].iter().filter(|&&b| b == b'\n').count() + 1
}

/// The dotted key assigned on 1-based `line` (`key = …`), prefixed with the table header
/// above it: a best guess for syntax errors, for which the parser names no key.
fn key_on_line(text: &str, line: usize) -> Option<String> {
    fn bare_key(s: &str) -> Option<&str> {
        let s = s.trim();
        let valid = s.starts_with(|c: char| c.is_ascii_alphabetic() || c == '_')
            && s.chars().all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c));
        valid.then_some(s)
    }
    let (key, _) = text.lines().nth(line - 1)?.split_once('=')?;
    let key = bare_key(key)?;
    let table = text
        .lines()
        .take(line - 1)
        .filter_map(|l| {
            let l = l.split('#').next().unwrap_or_default().trim();
            let inner = l.strip_prefix('[')?.strip_suffix(']')?;
            bare_key(inner.trim_start_matches('[').trim_end_matches(']'))
        })
        .last();
    Some(match table {
        Some(table) => format!("{table}.{key}"),
        None => key.to_owned(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn syntax_errors_name_the_line_and_the_key_under_its_table() {
        let text = "name = \"x\"\nduration = 1.0\n[device]\nmass = \nfriction = 3.0\n";
        let Err(ParamError::Toml(e)) = Scenario::from_toml_str(text) else { panic!() };
        assert_eq!((e.line(), e.key()), (Some(4), Some("device.mass")), "{e}");
        assert!(e.to_string().starts_with("line 4, key `device.mass`: "), "{e}");
        assert!(!e.to_string().contains('\n'), "{e}");
        assert!(e.detail().lines().count() > 1, "{}", e.detail());
        // A line that assigns nothing has no key.
        let Err(ParamError::Toml(e)) = Scenario::from_toml_str("[device\n") else { panic!() };
        assert_eq!((e.line(), e.key()), (Some(1), None), "{e}");
    }

    #[test]
    fn a_non_causal_delay_is_valid_and_warned_about_by_its_path() {
        // The presets' time-varying delays are causal by construction.
        for s in crate::presets::all() {
            assert_eq!(s.warnings(), Vec::<String>::new(), "{}", s.name);
        }
        let mut s = crate::presets::fig5_tau1();
        // τ = 0.5 + 0.5·sin(2πt/2): τ̇ reaches 2π·0.5/2 ≈ 1.571.
        s.delays.tau2 =
            DelayProfile::Sinusoid { mean: 0.5, amplitude: 0.5, period: 2.0, phase: 0.0 };
        s.validate().expect("non-causal is allowed");
        let w = s.warnings();
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].starts_with("delays.tau2 is not causal: its rate reaches 1.571 (τ̇ ≥ 1)"),
            "{}",
            w[0]
        );
        // A user's own delays are named by the user's index.
        let text = format!(
            "{}\n[[users]]\n[[users]]\ndelays = {{ tau1 = {{ kind = \"piecewise-linear\", \
             points = [[0.0, 0.1], [1.0, 0.1], [1.1, 0.3]] }}, tau2 = {{ kind = \"constant\", \
             delay = 0.1 }} }}\n",
            crate::presets::fig4().to_toml_string().unwrap()
        );
        let shared = Scenario::from_toml_str(&text).unwrap();
        let w = shared.warnings();
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].starts_with("users[1].delays.tau1 is not causal: its rate reaches 2.000"),
            "{}",
            w[0]
        );
    }

    #[test]
    fn a_missing_top_level_field_names_neither_line_nor_key() {
        let Err(ParamError::Toml(e)) = Scenario::from_toml_str("name = \"x\"\n") else { panic!() };
        assert_eq!(e.to_string(), "missing field `duration`");
    }
}
