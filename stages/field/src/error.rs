//! Errors of this crate.

use std::fmt;

/// A configuration value outside its allowed range; `parameter` is the TOML key.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParamError {
    /// The TOML key, e.g. `iterations` or `physics.radial_cells`.
    pub parameter: String,
    /// The value given.
    pub value: String,
    /// What is allowed.
    pub allowed: String,
}

impl ParamError {
    /// A new error for `parameter`.
    pub fn new(
        parameter: impl Into<String>,
        value: impl fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        Self {
            parameter: parameter.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "parameter `{}` = {} is invalid; allowed: {}",
            self.parameter, self.value, self.allowed
        )
    }
}

impl std::error::Error for ParamError {}

/// What went wrong in training, fine-tuning or evaluation.
#[derive(Debug, thiserror::Error)]
pub enum FieldError {
    /// A configuration value is out of range.
    #[error(transparent)]
    Param(#[from] ParamError),
    /// The input data is inconsistent (shapes, masks, geometry).
    #[error("invalid input data: {0}")]
    Data(String),
    /// The loss became NaN or infinite; the last good checkpoint was kept.
    #[error(
        "loss is not finite ({loss}) at iteration {iteration}; stopped, the last good checkpoint (iteration {last_good}) is kept"
    )]
    NonFiniteLoss {
        /// The iteration at which it happened.
        iteration: usize,
        /// The loss value.
        loss: f64,
        /// The iteration of the last good checkpoint (0 if none was written).
        last_good: usize,
    },
    /// The caller asked to stop (a checkpoint of the iterations done is kept when training with a
    /// scratch directory).
    #[error("cancelled after {iteration} iterations")]
    Cancelled {
        /// Iterations done.
        iteration: usize,
    },
    /// A checkpoint or model could not be read or written.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// A file in the scratch directory could not be accessed.
    #[error("scratch directory {path}: {source}")]
    Io {
        /// The path.
        path: std::path::PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A metric could not be computed.
    #[error(transparent)]
    Metrics(#[from] sdt_metrics::MetricsError),
}
