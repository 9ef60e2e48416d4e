//! The one error shape every configuration check in the rig returns.
//!
//! Scenario files are validated field by field before any loop starts; each
//! library validates its own section and reports the dotted path of the
//! offending field, the value it found and what would have been allowed, so
//! the user gets one line that says exactly what to fix.

use std::fmt;

/// A configuration value outside what the rig accepts.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid value for `{field}`: {value} (allowed: {allowed})")]
pub struct InvalidField {
    /// Dotted path of the field, e.g. `vehicle.mass_kg` or `disturbance.events[2].duration_s`.
    pub field: String,
    /// The value found, rendered for humans.
    pub value: String,
    /// What the field accepts, e.g. `> 0 and <= 100`.
    pub allowed: String,
}

impl InvalidField {
    /// The error for `field`; `value` is rendered with `{:?}`.
    pub fn new(
        field: impl Into<String>,
        value: impl fmt::Debug,
        allowed: impl Into<String>,
    ) -> Self {
        Self {
            field: field.into(),
            value: format!("{value:?}"),
            allowed: allowed.into(),
        }
    }
}

/// Checks that a float lies in `[min, max]` and is finite.
pub fn check_range(field: &str, value: f64, min: f64, max: f64) -> Result<(), InvalidField> {
    if value.is_finite() && value >= min && value <= max {
        Ok(())
    } else {
        Err(InvalidField::new(
            field,
            value,
            format!("a finite number in [{min}, {max}]"),
        ))
    }
}

/// Checks that a float is finite and strictly positive, and at most `max`.
pub fn check_positive(field: &str, value: f64, max: f64) -> Result<(), InvalidField> {
    if value.is_finite() && value > 0.0 && value <= max {
        Ok(())
    } else {
        Err(InvalidField::new(
            field,
            value,
            format!("a finite number > 0 and <= {max}"),
        ))
    }
}

/// Checks every component of a vector with [`check_range`], naming the index.
pub fn check_range_each(
    field: &str,
    values: &[f64],
    min: f64,
    max: f64,
) -> Result<(), InvalidField> {
    for (index, value) in values.iter().enumerate() {
        check_range(&format!("{field}[{index}]"), *value, min, max)?;
    }
    Ok(())
}
