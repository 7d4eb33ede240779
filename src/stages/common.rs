//! What the adapters share: the mapping of domain-crate errors to the engine's. Artifact contents
//! go through the typed families of [`crate::schema`].

use crate::stage::{ParamError, StageError};

/// A domain crate's parameter error as the engine's (the message names the parameter, the value
/// and what is allowed).
pub fn param_error(parameter: &str, message: impl std::fmt::Display) -> ParamError {
    ParamError::new(parameter, message.to_string())
}

/// A failure with context.
pub fn failed(context: &str, e: impl std::fmt::Display) -> StageError {
    StageError::failed(format!("{context}: {e}"))
}
