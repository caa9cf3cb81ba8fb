//! Construction errors.

use std::fmt;

/// A setting that the controller or estimator cannot run with.
///
/// Only construction can fail; `step`/`update`/`reset` never do (faults at run time are flags
/// in their outputs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SettingsError {
    /// The offending field, as named in this crate (`dt_s`, `mixer.max_v`, `k`, ...).
    pub field: &'static str,
    /// What is wrong with it.
    pub reason: &'static str,
}

impl SettingsError {
    pub(crate) const fn new(field: &'static str, reason: &'static str) -> Self {
        Self { field, reason }
    }
}

impl fmt::Display for SettingsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.field, self.reason)
    }
}

impl std::error::Error for SettingsError {}

/// `Ok` if `v` is finite and strictly positive.
pub(crate) fn positive(field: &'static str, v: f64) -> Result<(), SettingsError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(SettingsError::new(field, "must be a finite number > 0"))
    }
}

/// `Ok` if `v` is finite and `>= 0`.
pub(crate) fn non_negative(field: &'static str, v: f64) -> Result<(), SettingsError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(SettingsError::new(field, "must be a finite number >= 0"))
    }
}

/// `Ok` if `v` is finite.
pub(crate) fn finite(field: &'static str, v: f64) -> Result<(), SettingsError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(SettingsError::new(field, "must be finite"))
    }
}

/// `Ok` if every entry of the slice is finite.
pub(crate) fn all_finite(field: &'static str, v: &[f64]) -> Result<(), SettingsError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(SettingsError::new(field, "every entry must be finite"))
    }
}
