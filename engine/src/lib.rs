//! # sdt-engine — a content-addressed pipeline engine
//!
//! A TOML pipeline declares stages; the engine expands sweeps into nodes, keys each node by the
//! blake3 hash of what it computes and from what, caches every artifact as a Zarr v3 store, and on
//! a rerun recomputes only what changed — saying why. It knows nothing of the domain: stage kinds
//! come from the caller through one trait, [`stage::Stage`], registered in a [`Registry`].
//!
//! ## Getting started
//! ```
//! use sdt_engine::{Plan, PipelineSpec, Registry};
//! use sdt_engine::spec::Source;
//!
//! let text = r#"
//! [pipeline]
//! name = "demo"
//! [stages.points]
//! kind = "sweep"
//! sweep.grid.a = [1, 2, 3]
//! "#;
//! let spec = PipelineSpec::parse(Source::new("demo.toml", text), "demo").unwrap();
//! let plan = Plan::build(spec, &Registry::new()).unwrap();
//! assert_eq!(plan.nodes.len(), 1);
//! ```
//!
//! ## Design
//! The engine moves through type states: a [`PipelineSpec`] (parsed TOML with spans) becomes a
//! [`Plan`] (kinds resolved, inputs bound, sweeps expanded, parameters canonicalised, cycles
//! rejected) which is the only thing [`schedule::run`] accepts, producing a
//! [`schedule::RunReport`]. Stage kinds implement one small trait, [`stage::Stage`]; the `sweep`
//! kind is built in ([`builtin`]), every other kind is registered by the application. Keys
//! ([`key::Key`]) and content digests ([`key::Digest`]) are distinct types; a node's key is made
//! from its inputs' *digests*, so an unchanged output stops recomputation downstream.
//!
//! What an application's commands do is here too, each returning a typed report that the
//! command line only formats: a recorded run ([`session`]), a dry run
//! ([`explain::dry_run`]), garbage collection ([`gc`]), listing and verifying the cache
//! ([`cache::Cache::list`], [`cache::Cache::verify`]), finding an artifact and the pipeline
//! that made it ([`show`]), the graph ([`graph`]), run records and their differences
//! ([`runs`]), and kind descriptions ([`kinds`]).

// Pipeline errors (`SpecError`) carry the source text and labels that miette renders; they
// are rare and cold, so their size is not worth an allocation on every `Result`.
#![allow(clippy::result_large_err)]

pub mod artifact;
pub mod builtin;
pub mod cache;
pub mod exec;
pub mod executor;
pub mod explain;
pub mod gc;
pub mod graph;
pub mod key;
pub mod kinds;
pub mod plan;
pub mod registry;
pub mod runs;
pub mod schedule;
pub mod session;
pub mod show;
pub mod spec;
pub mod stage;
pub mod testing;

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

impl From<stage::StageError> for Error {
    fn from(e: stage::StageError) -> Self {
        match e {
            stage::StageError::Artifact(a) => Error::Artifact(a),
            other => Error::Failed(other.to_string()),
        }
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
