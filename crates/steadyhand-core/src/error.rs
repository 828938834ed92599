//! The typed error every constructor and loader of the core returns.

use std::fmt;

use thiserror::Error;

use crate::limits::PlausibleRange;

/// Why a parameter, profile or scenario was rejected.
///
/// Every variant names the offending field, so a message like
/// `device.mass must be positive and finite (got -0.2)` can be shown to a user as is.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ParamError {
    /// A value that must be strictly positive and finite was not.
    #[error("{field} must be positive and finite (got {value})")]
    NotPositive {
        /// Dotted path of the field, e.g. `device.mass`.
        field: String,
        /// The rejected value.
        value: f64,
    },
    /// A value that must be zero or positive, and finite, was not.
    #[error("{field} must be non-negative and finite (got {value})")]
    Negative {
        /// Dotted path of the field.
        field: String,
        /// The rejected value.
        value: f64,
    },
    /// A value that must be finite was NaN or infinite.
    #[error("{field} must be finite (got {value})")]
    NotFinite {
        /// Dotted path of the field.
        field: String,
        /// The rejected value.
        value: f64,
    },
    /// A vector had the wrong number of components for the scenario's degrees of freedom.
    #[error("{field} has {got} components but the scenario has {expected} degrees of freedom")]
    WrongLength {
        /// Dotted path of the field.
        field: String,
        /// Components expected (the DOF).
        expected: usize,
        /// Components found.
        got: usize,
    },
    /// Any other violated constraint, stated in words.
    #[error("{field}: {reason}")]
    Invalid {
        /// Dotted path of the field.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A value outside the plausible range of its kind ([`crate::limits`]).
    #[error(
        "{field} = {} is outside the plausible range {range}",
        .range.quantity(*.value)
    )]
    Implausible {
        /// Dotted path of the field.
        field: String,
        /// The rejected value.
        value: f64,
        /// The range it should lie in.
        range: PlausibleRange,
    },
    /// No preset of that name exists.
    #[error("unknown preset `{0}` (run `steadyhand presets` for the list)")]
    UnknownPreset(String),
    /// Scenario TOML could not be parsed, or did not fit the scenario's fields: one line naming
    /// the line and the key (the full report of the TOML parser is
    /// [`TomlError::detail`]).
    #[error("{0}")]
    Toml(TomlError),
}

impl ParamError {
    /// The same error with its field moved under `prefix` (`device.mass` becomes
    /// `users[1].device.mass`): for checks run on a part of a larger document.
    pub fn within(self, prefix: &str) -> Self {
        let put = |field: String| format!("{prefix}.{field}");
        match self {
            ParamError::NotPositive { field, value } => {
                ParamError::NotPositive { field: put(field), value }
            }
            ParamError::Negative { field, value } => {
                ParamError::Negative { field: put(field), value }
            }
            ParamError::NotFinite { field, value } => {
                ParamError::NotFinite { field: put(field), value }
            }
            ParamError::WrongLength { field, expected, got } => {
                ParamError::WrongLength { field: put(field), expected, got }
            }
            ParamError::Invalid { field, reason } => {
                ParamError::Invalid { field: put(field), reason }
            }
            ParamError::Implausible { field, value, range } => {
                ParamError::Implausible { field: put(field), value, range }
            }
            other @ (ParamError::UnknownPreset(_) | ParamError::Toml(_)) => other,
        }
    }
}

/// A TOML syntax or type error, as one line: ``line 12, key `device.mass`: invalid type: string
/// "a", expected f64``. The line or the key is left out where the parser does not know it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TomlError {
    line: Option<usize>,
    key: Option<String>,
    message: String,
    detail: String,
}

impl TomlError {
    /// An error at 1-based `line` (if known), in the field `key` (a dotted path, if known),
    /// with a one-line `message` and the parser's full, multi-line `detail`.
    pub fn new(
        line: Option<usize>,
        key: Option<String>,
        message: impl Into<String>,
        detail: impl Into<String>,
    ) -> Self {
        let message = message.into();
        let message = message.lines().next().unwrap_or_default().trim().to_owned();
        Self { line, key, message, detail: detail.into().trim_end().to_owned() }
    }

    /// The 1-based line of the document where the error is, if known.
    pub fn line(&self) -> Option<usize> {
        self.line
    }

    /// The dotted path of the offending key (`device.mass`), if known.
    pub fn key(&self) -> Option<&str> {
        self.key.as_deref()
    }

    /// What is wrong, in one line, without the position.
    pub fn message(&self) -> &str {
        &self.message
    }

    /// The TOML parser's full report: position, the offending line with a marker under the
    /// offending part, and the message (several lines).
    pub fn detail(&self) -> &str {
        &self.detail
    }
}

impl fmt::Display for TomlError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.line, &self.key) {
            (Some(line), Some(key)) => write!(f, "line {line}, key `{key}`: ")?,
            (Some(line), None) => write!(f, "line {line}: ")?,
            (None, Some(key)) => write!(f, "key `{key}`: ")?,
            (None, None) => {}
        }
        f.write_str(&self.message)
    }
}

impl std::error::Error for TomlError {}

/// Checks that `value` is strictly positive and finite.
pub(crate) fn positive(field: &str, value: f64) -> Result<f64, ParamError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(ParamError::NotPositive { field: field.to_owned(), value })
    }
}

/// Checks that `value` is zero or positive and finite.
pub(crate) fn non_negative(field: &str, value: f64) -> Result<f64, ParamError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(ParamError::Negative { field: field.to_owned(), value })
    }
}

/// Checks that `value` is finite.
pub(crate) fn finite(field: &str, value: f64) -> Result<f64, ParamError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(ParamError::NotFinite { field: field.to_owned(), value })
    }
}
