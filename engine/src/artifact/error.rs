//! What can go wrong reading or writing an artifact.

/// Errors reading or writing an artifact.
#[derive(Debug, thiserror::Error)]
pub enum ArtifactError {
    /// A filesystem error.
    #[error("{context}: {source}")]
    Io {
        /// What was being done.
        context: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A Zarr error.
    #[error("{context}: {message}")]
    Zarr {
        /// What was being done.
        context: String,
        /// The cause, as text (zarrs errors are not `Sync` in every version).
        message: String,
    },
    /// An array that the artifact does not have.
    #[error("artifact {path} has no array `{name}` (it has: {have})")]
    MissingArray {
        /// Artifact path.
        path: String,
        /// Requested array.
        name: String,
        /// Arrays it has.
        have: String,
    },
    /// An array of another type or shape than expected.
    #[error("array `{name}` in {path}: {message}")]
    BadArray {
        /// Artifact path.
        path: String,
        /// Array name.
        name: String,
        /// What is wrong.
        message: String,
    },
    /// Metadata that cannot be read.
    #[error("artifact {path} has unreadable sdt metadata: {message}")]
    BadMetadata {
        /// Artifact path.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// A name that cannot be used for an array or file.
    #[error("invalid artifact entry name `{0}`: use letters, digits, `_`, `-` and `.`")]
    BadName(String),
}

pub(crate) fn zerr(
    context: impl Into<String>,
) -> impl FnOnce(&dyn std::fmt::Display) -> ArtifactError {
    let context = context.into();
    move |e| ArtifactError::Zarr {
        context,
        message: e.to_string(),
    }
}

pub(crate) fn ioerr(context: impl Into<String>) -> impl FnOnce(std::io::Error) -> ArtifactError {
    let context = context.into();
    move |source| ArtifactError::Io { context, source }
}
