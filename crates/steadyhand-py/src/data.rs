//! Scenarios as plain data: the bridge between the Python dataclasses and
//! [`steadyhand_core::Scenario`], plus the pieces the sweep needs (dotted field paths) and the
//! metrics as named columns.
//!
//! Python hands a scenario over as nested dicts/lists/numbers, converted into a
//! [`toml::Value`] tree (unlike JSON, a TOML float can hold NaN and ±inf, so a NaN in a force
//! array reaches the core's validation and gets its message naming the field). The tree is then
//! deserialized with serde (the core's own `Deserialize` impls, so the accepted shape is exactly
//! the TOML file format) and validated by [`Scenario::validate`].
//!
//! One addition to the file format: a per-step array given **without `dt`**
//! (`{kind = "sampled", values = [...]}` for an operator signal, `{kind = "per-step", values =
//! [...]}` for a delay) means "one value per simulation step": `dt` is taken from the scenario
//! and the array must have exactly `round(duration / dt)` values.

use steadyhand_core::{DelayProfile, Metrics, ParamError, Scenario};
use toml::Value;

/// The scenario's step when the data leaves `dt` out (the core's default).
const DEFAULT_DT: f64 = 0.001;

/// Where a [`steadyhand_core::Signal`] or [`steadyhand_core::DelayProfile`] may sit, with the
/// `kind` that marks it as a per-step array.
const PER_STEP_SITES: [(&str, &str, &str); 4] = [
    ("operator", "signal", "sampled"),
    ("operator", "target", "sampled"),
    ("delays", "tau1", "per-step"),
    ("delays", "tau2", "per-step"),
];

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> ParamError {
    ParamError::Invalid { field: field.into(), reason: reason.into() }
}

fn as_f64(v: &Value) -> Option<f64> {
    match v {
        Value::Float(f) => Some(*f),
        Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

/// Number of steps `round(duration / dt)` as [`Scenario::steps`] computes it, or `None` when
/// either value is not positive and finite (the core's validation reports that).
pub fn step_count(duration: f64, dt: f64) -> Option<usize> {
    let ok = |x: f64| x.is_finite() && x > 0.0;
    if ok(duration) && ok(dt) {
        let steps = (duration / dt).round();
        (steps <= steadyhand_core::scenario::MAX_STEPS as f64).then_some(steps as usize)
    } else {
        None
    }
}

/// Fills in `dt` of per-step arrays given without one and checks that they have one value per
/// step (see the module docs).
fn fill_per_step(table: &mut toml::Table) -> Result<(), ParamError> {
    let dt = table.get("dt").and_then(as_f64).unwrap_or(DEFAULT_DT);
    let steps = table.get("duration").and_then(as_f64).and_then(|d| step_count(d, dt));
    for (outer, inner, kind) in PER_STEP_SITES {
        let Some(Value::Table(site)) =
            table.get_mut(outer).and_then(|o| o.as_table_mut()).and_then(|o| o.get_mut(inner))
        else {
            continue;
        };
        if site.get("kind").and_then(Value::as_str) != Some(kind) || site.contains_key("dt") {
            continue;
        }
        site.insert("dt".into(), Value::Float(dt));
        let (Some(steps), Some(Value::Array(values))) = (steps, site.get("values")) else {
            continue;
        };
        if values.len() != steps {
            return Err(invalid(
                format!("{outer}.{inner}.values"),
                format!(
                    "has {} values but the scenario has {steps} steps (duration / dt); an \
                     array given without its own dt needs exactly one value per step",
                    values.len()
                ),
            ));
        }
    }
    Ok(())
}

/// Builds and validates a scenario from its data tree.
pub fn scenario_from_value(mut value: Value) -> Result<Scenario, ParamError> {
    let Value::Table(table) = &mut value else {
        return Err(invalid("scenario", "must be a table (dict) of fields"));
    };
    fill_per_step(table)?;
    let scenario: Scenario = deserialize(value, None)?;
    scenario.validate()?;
    Ok(scenario)
}

/// Deserializes a data tree with the core's serde impls; the error names the field by its
/// path, under `prefix` (a tree that is one part of a scenario) or from the scenario's root.
fn deserialize<T: serde::de::DeserializeOwned>(
    value: Value,
    prefix: Option<&str>,
) -> Result<T, ParamError> {
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let field = match (prefix, path.as_str()) {
            (None, ".") => "scenario".to_owned(),
            (None, _) => path,
            (Some(prefix), ".") => prefix.to_owned(),
            (Some(prefix), _) => format!("{prefix}.{path}"),
        };
        // toml's message may add a line naming the table; the path already says where.
        let msg = e.into_inner().to_string();
        invalid(field, msg.lines().next().unwrap_or_default().trim().to_owned())
    })
}

/// The largest rate τ̇ of one delay profile's data tree; `dt` is the step of a per-step
/// array that has none of its own.
pub fn delay_rate(mut value: Value, dt: Option<f64>) -> Result<f64, ParamError> {
    if let Value::Table(t) = &mut value {
        let per_step = t.get("kind").and_then(Value::as_str) == Some("per-step");
        if per_step && !t.contains_key("dt") {
            let dt = dt.ok_or_else(|| {
                invalid(
                    "delay.dt",
                    "a per-step array without its own dt steps with the scenario: give dt \
                     (or ask the scenario, Scenario.warnings)",
                )
            })?;
            t.insert("dt".into(), Value::Float(dt));
        }
    }
    let profile: DelayProfile = deserialize(value, Some("delay"))?;
    profile.validate("delay")?;
    Ok(profile.max_rate())
}

/// The data tree of a scenario (what [`scenario_from_value`] reads back).
pub fn scenario_to_value(scenario: &Scenario) -> Result<Value, ParamError> {
    Value::try_from(scenario).map_err(|e| invalid("scenario", e.to_string()))
}

/// One step of a dotted field path: a table key or an array index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Segment {
    /// A table key, e.g. `delays`.
    Key(String),
    /// An array index, e.g. `0` in `environment.walls.0` or `environment.walls[0]`.
    Index(usize),
}

/// Parses `environment.walls.0.stiffness` or `environment.walls[0].stiffness`.
pub fn parse_path(path: &str) -> Result<Vec<Segment>, ParamError> {
    let bad = |why: &str| invalid(format!("sweep path `{path}`"), why.to_owned());
    let mut out = Vec::new();
    for part in path.split('.') {
        let (name, mut rest) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        if name.is_empty() && rest.is_empty() {
            return Err(bad("empty segment"));
        }
        if !name.is_empty() {
            out.push(match name.parse::<usize>() {
                Ok(i) => Segment::Index(i),
                Err(_) => Segment::Key(name.to_owned()),
            });
        }
        while !rest.is_empty() {
            let close = rest.find(']').ok_or_else(|| bad("unclosed `[`"))?;
            let index = rest[1..close].parse::<usize>().map_err(|_| bad("bad array index"))?;
            out.push(Segment::Index(index));
            rest = &rest[close + 1..];
            if !rest.is_empty() && !rest.starts_with('[') {
                return Err(bad("unexpected text after `]`"));
            }
        }
    }
    Ok(out)
}

/// Sets the field at `path` in `root` to `value`. A missing table key is added, as an empty
/// table where the path goes on: optional fields and optional tables left at their defaults
/// can be set (`baselines.smith.delay_estimate` on a preset without `[baselines]`), and a
/// misspelt key is then rejected by the scenario's `deny_unknown_fields`, which names it. A
/// numeric segment indexes an array (or is a key of a table).
pub fn set_path(root: &mut Value, path: &[Segment], value: Value) -> Result<(), ParamError> {
    let shown = display_path(path);
    let mut here = root;
    for (i, seg) in path.iter().enumerate() {
        let last = i + 1 == path.len();
        let so_far = display_path(&path[..i]);
        let so_far = if so_far.is_empty() { "the scenario".to_owned() } else { so_far };
        here = match (here, seg) {
            (Value::Table(t), Segment::Key(k)) => {
                if last {
                    t.insert(k.clone(), value);
                    return Ok(());
                }
                t.entry(k.clone()).or_insert_with(|| Value::Table(toml::Table::new()))
            }
            (Value::Table(t), Segment::Index(n)) => {
                let k = n.to_string();
                if last {
                    t.insert(k, value);
                    return Ok(());
                }
                t.get_mut(&k).ok_or_else(|| {
                    invalid(format!("sweep path `{shown}`"), format!("{so_far} has no field `{k}`"))
                })?
            }
            (Value::Array(a), Segment::Index(n)) => {
                let len = a.len();
                let slot = a.get_mut(*n).ok_or_else(|| {
                    invalid(
                        format!("sweep path `{shown}`"),
                        format!("{so_far} has {len} entries, index {n} is out of range"),
                    )
                })?;
                if last {
                    *slot = value;
                    return Ok(());
                }
                slot
            }
            (_, seg) => {
                let what = match seg {
                    Segment::Key(k) => format!("field `{k}`"),
                    Segment::Index(n) => format!("entry {n}"),
                };
                return Err(invalid(
                    format!("sweep path `{shown}`"),
                    format!("{so_far} is a single value, it has no {what}"),
                ));
            }
        };
    }
    Err(invalid("sweep path", "must not be empty"))
}

/// `environment.walls[0].stiffness` (the core's own field-path style).
pub fn display_path(path: &[Segment]) -> String {
    let mut s = String::new();
    for seg in path {
        match seg {
            Segment::Key(k) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(k);
            }
            Segment::Index(n) => s.push_str(&format!("[{n}]")),
        }
    }
    s
}

/// A short rendering of a value for error messages.
pub fn display_value(v: &Value) -> String {
    match v {
        Value::String(s) => format!("{s:?}"),
        Value::Float(f) => f.to_string(),
        Value::Integer(i) => i.to_string(),
        Value::Boolean(b) => b.to_string(),
        other => {
            let s = other.to_string();
            if s.chars().count() > 60 {
                format!("{}…", s.chars().take(57).collect::<String>())
            } else {
                s
            }
        }
    }
}

/// One metric value, typed as in [`Metrics`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MetricValue {
    /// A verdict.
    Bool(bool),
    /// A count.
    Int(i64),
    /// A measurement.
    Float(f64),
}

/// Every field of [`Metrics`] by name, in [`Metrics::table`] order (a unit test pins the two
/// lists together, so a new metric in the core cannot be forgotten here).
pub fn metric_fields(m: &Metrics) -> [(&'static str, MetricValue); 15] {
    use MetricValue::{Bool, Float, Int};
    [
        ("bounded", Bool(m.bounded)),
        ("steps", Int(i64::try_from(m.steps).unwrap_or(i64::MAX))),
        ("peak_f_e", Float(m.peak_f_e)),
        ("peak_f_h", Float(m.peak_f_h)),
        ("force_ratio", Float(m.force_ratio)),
        ("peak_x_m", Float(m.peak_x_m)),
        ("peak_penetration", Float(m.peak_penetration)),
        ("contact_fraction", Float(m.contact_fraction)),
        ("contact_discrepancy_rms", Float(m.contact_discrepancy_rms)),
        ("contact_discrepancy_max", Float(m.contact_discrepancy_max)),
        ("force_error_rms", Float(m.force_error_rms)),
        ("free_motion_force_rms", Float(m.free_motion_force_rms)),
        ("felt_stiffness", Float(m.felt_stiffness)),
        ("felt_stiffness_ratio", Float(m.felt_stiffness_ratio)),
        ("energy_injected", Float(m.energy_injected)),
    ]
}

/// Metrics of many runs, one growing column per metric.
#[derive(Debug, Clone, PartialEq)]
pub enum MetricColumn {
    /// Verdicts.
    Bool(Vec<bool>),
    /// Counts.
    Int(Vec<i64>),
    /// Measurements.
    Float(Vec<f64>),
}

/// Turns per-run metrics into `(name, column)` pairs.
pub fn metric_columns(runs: &[Metrics]) -> Vec<(&'static str, MetricColumn)> {
    let template = metric_fields(&Metrics::of(&steadyhand_core::Trace::default()));
    let mut cols: Vec<(&'static str, MetricColumn)> = template
        .iter()
        .map(|(name, v)| {
            let col = match v {
                MetricValue::Bool(_) => MetricColumn::Bool(Vec::with_capacity(runs.len())),
                MetricValue::Int(_) => MetricColumn::Int(Vec::with_capacity(runs.len())),
                MetricValue::Float(_) => MetricColumn::Float(Vec::with_capacity(runs.len())),
            };
            (*name, col)
        })
        .collect();
    for m in runs {
        for ((_, col), (_, v)) in cols.iter_mut().zip(metric_fields(m)) {
            match (col, v) {
                (MetricColumn::Bool(c), MetricValue::Bool(x)) => c.push(x),
                (MetricColumn::Int(c), MetricValue::Int(x)) => c.push(x),
                (MetricColumn::Float(c), MetricValue::Float(x)) => c.push(x),
                _ => unreachable!("metric_fields returns the same types for every run"),
            }
        }
    }
    cols
}

#[cfg(test)]
mod tests {
    use super::*;
    use steadyhand_core::{CompensatorKind, DelayProfile, Signal, simulate};

    fn fig4_value() -> Value {
        scenario_to_value(&Scenario::preset("fig4").unwrap()).unwrap()
    }

    #[test]
    fn every_preset_round_trips_through_the_data_tree() {
        for s in steadyhand_core::presets::all() {
            let back = scenario_from_value(scenario_to_value(&s).unwrap()).unwrap();
            assert_eq!(back, s);
        }
    }

    #[test]
    fn metric_names_match_the_core_table() {
        let m = Metrics::of(
            &simulate(&Scenario::preset("fig4").unwrap(), CompensatorKind::Mmsp).unwrap(),
        );
        let ours: Vec<_> = metric_fields(&m).iter().map(|(n, _)| *n).collect();
        let core: Vec<_> = m.table().iter().map(|(n, _, _)| *n).collect();
        assert_eq!(ours, core, "update metric_fields() when the core adds a metric");
        let cols = metric_columns(&[m, m]);
        assert_eq!(cols.len(), 15);
        assert_eq!(cols[0].1, MetricColumn::Bool(vec![true, true]));
    }

    #[test]
    fn nan_reaches_the_core_validation_with_its_field_name() {
        let mut v = fig4_value();
        let t = v.as_table_mut().unwrap();
        let steps = 20_000;
        let mut values = vec![Value::Float(0.0); steps];
        values[3] = Value::Float(f64::NAN);
        let mut signal = toml::Table::new();
        signal.insert("kind".into(), Value::String("sampled".into()));
        signal.insert("values".into(), Value::Array(values));
        t["operator"].as_table_mut().unwrap().insert("signal".into(), Value::Table(signal));
        let err = scenario_from_value(v).unwrap_err().to_string();
        assert!(err.contains("operator.signal.values[3]") && err.contains("finite"), "{err}");
    }

    #[test]
    fn per_step_arrays_without_dt_take_the_scenario_step_and_must_fit() {
        let mut v = fig4_value();
        let per_step = |n: usize| {
            let mut p = toml::Table::new();
            p.insert("kind".into(), Value::String("per-step".into()));
            p.insert("values".into(), Value::Array(vec![Value::Float(0.5); n]));
            Value::Table(p)
        };
        v["delays"].as_table_mut().unwrap().insert("tau2".into(), per_step(20_000));
        let s = scenario_from_value(v.clone()).unwrap();
        assert!(matches!(&s.delays.tau2, DelayProfile::PerStep { dt, values }
            if *dt == 0.001 && values.len() == 20_000));
        v["delays"].as_table_mut().unwrap().insert("tau2".into(), per_step(19_999));
        let err = scenario_from_value(v).unwrap_err().to_string();
        assert!(err.starts_with("delays.tau2.values: has 19999 values"), "{err}");
    }

    #[test]
    fn type_errors_name_the_field() {
        let mut v = fig4_value();
        v["device"].as_table_mut().unwrap().insert("mass".into(), Value::String("x".into()));
        let err = scenario_from_value(v).unwrap_err().to_string();
        assert!(err.starts_with("device.mass"), "{err}");
        let mut v = fig4_value();
        v["device"].as_table_mut().unwrap().insert("masss".into(), Value::Float(1.0));
        let err = scenario_from_value(v).unwrap_err().to_string();
        assert!(err.starts_with("device.masss: unknown field `masss`"), "{err}");
        assert!(!err.contains('\n'), "{err}");
    }

    #[test]
    fn paths_parse_in_both_styles_and_set_values() {
        let dotted = parse_path("environment.walls.0.stiffness").unwrap();
        assert_eq!(dotted, parse_path("environment.walls[0].stiffness").unwrap());
        assert_eq!(display_path(&dotted), "environment.walls[0].stiffness");
        let mut v = fig4_value();
        set_path(&mut v, &dotted, Value::Float(123.0)).unwrap();
        set_path(&mut v, &parse_path("delays.tau1.delay").unwrap(), Value::Float(0.25)).unwrap();
        let s = scenario_from_value(v.clone()).unwrap();
        assert_eq!(s.environment.walls[0].stiffness, 123.0);
        assert_eq!(s.delays.tau1, DelayProfile::Constant { delay: 0.25 });
        let out_of_range = set_path(
            &mut v,
            &parse_path("environment.walls.3.stiffness").unwrap(),
            Value::Float(1.0),
        );
        assert!(out_of_range.unwrap_err().to_string().contains("out of range"));
        // A missing table is added (an optional table at its defaults); a misspelt one is
        // then named by the scenario's own check.
        let mut optional = fig4_value();
        let estimate = parse_path("baselines.smith.delay_estimate").unwrap();
        set_path(&mut optional, &estimate, Value::Float(0.5)).unwrap();
        let s = scenario_from_value(optional).unwrap();
        assert_eq!(s.baselines.smith.delay_estimate, Some(0.5));
        let mut misspelt = fig4_value();
        set_path(&mut misspelt, &parse_path("devise.mass").unwrap(), Value::Float(1.0)).unwrap();
        let e = scenario_from_value(misspelt).unwrap_err().to_string();
        assert!(e.starts_with("devise: unknown field `devise`"), "{e}");
        assert!(parse_path("a..b").is_err() && parse_path("a[x]").is_err());
    }

    #[test]
    fn sampled_signal_with_dt_keeps_it() {
        let mut s = Scenario::preset("fig4").unwrap();
        s.operator = steadyhand_core::OperatorConfig::Force {
            signal: Signal::Sampled { dt: 0.01, values: vec![1.0; 5] },
            direction: None,
        };
        let back = scenario_from_value(scenario_to_value(&s).unwrap()).unwrap();
        assert_eq!(back, s, "an explicit dt is kept and any length is allowed");
    }

    #[test]
    fn step_count_matches_the_core() {
        let s = Scenario::preset("fig4").unwrap();
        assert_eq!(step_count(s.duration, s.dt), Some(s.steps()));
        assert_eq!(step_count(-1.0, 0.001), None);
        assert_eq!(step_count(1e300, 1e-300), None);
    }
}
