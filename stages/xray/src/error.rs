//! Errors of the xray crate.

pub use sdt_volume::ParamError;

/// Errors from building projectors, projecting scenes and reconstructing.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum XrayError {
    /// A parameter is out of range.
    #[error(transparent)]
    Param(#[from] ParamError),
    /// An error from the volume crate (bad frame index, bad perturbation, …).
    #[error(transparent)]
    Volume(#[from] sdt_volume::VolumeError),
    /// Arrays whose shapes do not fit the operator or geometry.
    #[error("shape mismatch for {what}: expected {expected}, got {got}")]
    Shape {
        /// Which array.
        what: String,
        /// Expected shape, as text.
        expected: String,
        /// Actual shape, as text.
        got: String,
    },
    /// A method that does not apply to this geometry (e.g. FBP on a cone beam).
    #[error("{method} needs {needs}")]
    Unsupported {
        /// The method.
        method: String,
        /// What it needs.
        needs: String,
    },
}
