//! # sdt — synthetic dynamic X-ray tomography
//!
//! sdt generates Rayleigh–Taylor tomography datasets and reconstructs them, through a
//! content-addressed pipeline engine: a TOML pipeline declares stages; sdt expands sweeps into
//! nodes, keys each node by the blake3 hash of what it computes and from what, caches every
//! artifact as a Zarr v3 store, and on a rerun recomputes only what changed — saying why.
//!
//! ## Getting started
//! ```no_run
//! use sdt::{Plan, PipelineSpec, Registry};
//!
//! let spec = PipelineSpec::quick();
//! let plan = Plan::build(spec, &Registry::standard())?;
//! println!("{} nodes", plan.nodes.len());
//! # Ok::<(), sdt::spec::SpecError>(())
//! ```
//!
//! ## Design
//! The engine moves through type states: a [`PipelineSpec`] (parsed TOML with spans) becomes a
//! [`Plan`] (kinds resolved, inputs bound, sweeps expanded, parameters canonicalised, cycles
//! rejected) which is the only thing [`schedule::run`] accepts, producing a
//! [`schedule::RunReport`]. Stage kinds implement one small trait, [`stage::Stage`], and are
//! registered explicitly in [`registry`]. Keys ([`key::Key`]) and content digests
//! ([`key::Digest`]) are distinct types; a node's key is made from its inputs' *digests*, so an
//! unchanged output stops recomputation downstream. See `docs/pipeline-format.md` and
//! `docs/engine.md` for what exactly goes into a key.

// Pipeline errors (`SpecError`) carry the source text and labels that miette renders; they
// are rare and cold, so their size is not worth an allocation on every `Result`.
#![allow(clippy::result_large_err)]

pub mod artifact;
pub mod cache;
pub mod cli;
pub mod exec;
pub mod executor;
pub mod explain;
pub mod key;
pub mod plan;
pub mod registry;
pub mod release;
pub mod runs;
pub mod schedule;
pub mod spec;
pub mod stage;
pub mod stages;

pub use plan::Plan;
pub use registry::Registry;
pub use spec::PipelineSpec;

/// Errors of the engine.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A pipeline file is wrong.
    #[error(transparent)]
    Spec(#[from] Box<spec::SpecError>),
    /// A filesystem error.
    #[error("{context}: {source}")]
    Io {
        /// What was being done.
        context: String,
        /// The cause.
        source: std::io::Error,
    },
    /// An artifact could not be read or written.
    #[error(transparent)]
    Artifact(#[from] artifact::ArtifactError),
    /// The user asked for something that does not exist or cannot be done.
    #[error("{0}")]
    User(String),
    /// Work failed.
    #[error("{0}")]
    Failed(String),
}

impl From<spec::SpecError> for Error {
    fn from(e: spec::SpecError) -> Self {
        Error::Spec(Box::new(e))
    }
}

impl Error {
    /// The process exit code: 2 for bad input (pipeline files, arguments), 1 for failures.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Spec(_) | Error::User(_) => 2,
            Error::Io { .. } | Error::Artifact(_) | Error::Failed(_) => 1,
        }
    }
}
