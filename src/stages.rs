//! Adapters from stage kinds to the domain crates, and their registration.
//!
//! Each adapter reads its inputs' arrays and attributes, calls one domain crate, and writes the
//! artifact described in `docs/artifacts.md`.

pub mod baseline;
pub mod common;
pub mod field;
pub mod import;
pub mod infer;
pub mod lift;
pub mod perturb;
pub mod project;
pub mod simulate;
pub mod split;
pub mod truth;
