//! Adapters from stage kinds to the domain crates, and their registration.
//!
//! Each adapter reads its inputs' arrays and attributes, calls one domain crate, and writes the
//! artifact described in `docs/artifacts.md`.

pub mod common;
pub mod field;
pub mod import;
pub mod lift;
pub mod perturb;
pub mod project;
pub mod simulate;
pub mod split;
pub mod sweep;
pub mod testing;

use crate::registry::Registry;

/// Registers every standard stage kind.
pub fn register_all(r: &mut Registry) {
    r.register(sweep::Sweep);
    r.register(simulate::Simulate);
    r.register(lift::Lift);
    r.register(perturb::Perturb);
    r.register(project::Project);
    r.register(split::Split);
    r.register(import::Import);
    field::register(r);
}
