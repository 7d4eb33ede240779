//! # sdt — synthetic dynamic X-ray tomography
//!
//! sdt generates Rayleigh–Taylor tomography datasets and reconstructs them, through a
//! content-addressed pipeline engine: a TOML pipeline declares stages; sdt expands sweeps into
//! nodes, keys each node by the blake3 hash of what it computes and from what, caches every
//! artifact as a Zarr v3 store, and on a rerun recomputes only what changed — saying why.
//!
//! ## Getting started
//! ```no_run
//! use sdt::{Plan, PipelineSpec};
//!
//! let spec = sdt::pipelines::quick();
//! let plan = Plan::build(spec, &sdt::registry::standard())?;
//! println!("{} nodes", plan.nodes.len());
//! # Ok::<(), sdt::spec::SpecError>(())
//! ```
//!
//! ## Design
//! The engine is its own crate, [`sdt_engine`], which knows nothing of the domain; this crate
//! re-exports its modules and adds what is sdt's own: the stage adapters ([`stages`]) that turn
//! a stage kind into a call of a domain crate (`sdt-hydro`, `sdt-volume`, `sdt-xray`,
//! `sdt-field`), the standard registry ([`registry`]), dataset releases ([`release`]), the report
//! page ([`report`]) and the command line ([`cli`]).

// Pipeline errors (`SpecError`) carry the source text and labels that miette renders; they
// are rare and cold, so their size is not worth an allocation on every `Result`.
#![allow(clippy::result_large_err)]

pub use sdt_engine::{
    Error, PipelineSpec, Plan, Registry, artifact, builtin, cache, exec, executor, explain, gc,
    graph, key, kinds, plan, runs, schedule, session, show, spec, stage, testing,
};

pub mod cli;
pub mod pipelines;
pub mod registry;
pub mod release;
pub mod report;
pub mod schema;
pub mod stages;
