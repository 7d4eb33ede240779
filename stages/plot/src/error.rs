//! The error type of this crate.

/// Why a figure could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The figure has nothing to draw.
    #[error("{figure}: nothing to draw: {what}")]
    Empty {
        /// The figure type.
        figure: &'static str,
        /// What is missing.
        what: String,
    },
    /// Two inputs that must agree in shape do not.
    #[error("{figure}: {what} has shape {got:?}, expected {expected:?}")]
    ShapeMismatch {
        /// The figure type.
        figure: &'static str,
        /// Which input.
        what: String,
        /// The shape it must have.
        expected: Vec<usize>,
        /// The shape it has.
        got: Vec<usize>,
    },
    /// A parameter is outside its allowed range.
    #[error("{figure}: `{parameter}` = {value} is invalid: {allowed}")]
    InvalidParameter {
        /// The figure type.
        figure: &'static str,
        /// Which parameter.
        parameter: String,
        /// Its value, as written by `Debug`.
        value: String,
        /// What is allowed.
        allowed: &'static str,
    },
    /// A categorical array holds a code with no category.
    #[error(
        "{figure}: map `{map}` holds code {code} at {index:?}, but only {categories} categories are defined (codes 0..{categories})"
    )]
    UnknownCategory {
        /// The figure type.
        figure: &'static str,
        /// The map's title.
        map: String,
        /// The code.
        code: u8,
        /// Where the first such code is.
        index: [usize; 2],
        /// How many categories there are.
        categories: usize,
    },
    /// plotters failed to draw (a bug in this crate's layout, never the data).
    #[error("{figure}: drawing failed: {source}")]
    Drawing {
        /// The figure type.
        figure: &'static str,
        /// What plotters reported.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// Encoding an embedded PNG failed.
    #[error("{figure}: encoding an embedded PNG failed: {source}")]
    Png {
        /// The figure type.
        figure: &'static str,
        /// What the encoder reported.
        #[source]
        source: png::EncodingError,
    },
}

impl PlotError {
    pub(crate) fn invalid(
        figure: &'static str,
        parameter: impl Into<String>,
        value: impl std::fmt::Debug,
        allowed: &'static str,
    ) -> Self {
        Self::InvalidParameter {
            figure,
            parameter: parameter.into(),
            value: format!("{value:?}"),
            allowed,
        }
    }

    pub(crate) fn empty(figure: &'static str, what: impl Into<String>) -> Self {
        Self::Empty {
            figure,
            what: what.into(),
        }
    }
}
