//! Error types shared by the volume and xray crates.

use std::fmt::Display;

/// A parameter that is out of its allowed range.
///
/// `parameter` is the name used in pipeline files (TOML), so a user can find it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("parameter `{parameter}` = {value} is out of range: allowed {allowed}")]
pub struct ParamError {
    /// The parameter's name as written in a pipeline file.
    pub parameter: String,
    /// The offending value, as text.
    pub value: String,
    /// The allowed values, as text (e.g. `1..=100000`, `> 0`).
    pub allowed: String,
}

impl ParamError {
    /// Builds an error for `parameter` holding `value`, naming what is `allowed`.
    pub fn new(
        parameter: impl Into<String>,
        value: impl Display,
        allowed: impl Into<String>,
    ) -> Self {
        Self {
            parameter: parameter.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }
}

/// Checks `lo <= value <= hi` (and finiteness) for a float parameter.
#[allow(dead_code)]
pub(crate) fn check_range(
    name: &str,
    value: f64,
    lo: f64,
    hi: f64,
    allowed: &str,
) -> Result<(), ParamError> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(())
    } else {
        Err(ParamError::new(name, value, allowed))
    }
}

/// Checks `value > 0` (and finiteness) for a float parameter.
pub(crate) fn check_positive(name: &str, value: f64) -> Result<(), ParamError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ParamError::new(name, value, "finite and > 0"))
    }
}

/// Errors from lifting, perturbing, materialising and input validation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VolumeError {
    /// A parameter is out of range.
    #[error(transparent)]
    Param(#[from] ParamError),
    /// User-supplied data (a frame, a volume, coordinates) is malformed.
    #[error("invalid {what}: {message}")]
    InvalidInput {
        /// Which input (e.g. `frames`, `r_centres`, `volume`).
        what: String,
        /// What is wrong with it, with the offending index or value.
        message: String,
    },
    /// A frame index beyond the sequence.
    #[error("frame {t} is out of range: the sequence has {frames} frames")]
    FrameOutOfRange {
        /// Requested frame.
        t: usize,
        /// Number of frames.
        frames: usize,
    },
}

impl VolumeError {
    pub(crate) fn input(what: &str, message: impl Into<String>) -> Self {
        Self::InvalidInput {
            what: what.to_string(),
            message: message.into(),
        }
    }
}
