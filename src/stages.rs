//! Adapters from stage kinds to the domain crates, and their registration.

pub mod sweep;
pub mod testing;

use crate::registry::Registry;

/// Registers every standard stage kind.
pub fn register_all(r: &mut Registry) {
    r.register(sweep::Sweep);
}
