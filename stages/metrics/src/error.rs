//! The error type of this crate.

/// What went wrong when computing a metric.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    /// The two inputs do not have the same shape.
    #[error("shape mismatch: reference has shape {reference:?}, test has shape {test:?}")]
    ShapeMismatch {
        /// Shape of the reference array.
        reference: Vec<usize>,
        /// Shape of the array compared with it.
        test: Vec<usize>,
    },
    /// An input has no elements (or the region selects none).
    #[error("empty input: {0}")]
    Empty(&'static str),
    /// An input is too small for the chosen window.
    #[error(
        "array of shape {shape:?} is smaller than the {window}-wide SSIM window along some axis"
    )]
    TooSmall {
        /// Shape of the offending array.
        shape: Vec<usize>,
        /// Window width.
        window: usize,
    },
    /// A parameter is outside its allowed range.
    #[error("parameter `{parameter}` = {value} is invalid: {allowed}")]
    InvalidParameter {
        /// Name of the parameter.
        parameter: &'static str,
        /// Its value as given.
        value: String,
        /// What is allowed.
        allowed: &'static str,
    },
}
