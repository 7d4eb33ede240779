//! A set of stage kinds by name. The engine's own `sweep` kind is always there; an application
//! registers its kinds explicitly, in one place.

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::stage::{DynStage, Stage};

/// A set of stage kinds by name.
#[derive(Clone)]
pub struct Registry {
    kinds: BTreeMap<&'static str, Arc<dyn DynStage>>,
}

impl std::fmt::Debug for Registry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.kinds.keys()).finish()
    }
}

impl Default for Registry {
    fn default() -> Self {
        Self::new()
    }
}

impl Registry {
    /// The built-in kinds only ([`crate::builtin`]: `sweep`).
    pub fn new() -> Self {
        let mut r = Self {
            kinds: BTreeMap::new(),
        };
        r.register(crate::builtin::Sweep);
        r
    }

    /// Adds a kind (replacing one of the same name).
    pub fn register<S: Stage>(&mut self, stage: S) -> &mut Self {
        self.kinds.insert(S::KIND, Arc::new(stage));
        self
    }

    /// Adds a kind, builder style.
    #[must_use]
    pub fn with<S: Stage>(mut self, stage: S) -> Self {
        self.register(stage);
        self
    }

    /// The kind called `name`.
    pub fn get(&self, name: &str) -> Option<&Arc<dyn DynStage>> {
        self.kinds.get(name)
    }

    /// All kind names, sorted.
    pub fn names(&self) -> Vec<&'static str> {
        self.kinds.keys().copied().collect()
    }

    /// All kinds.
    pub fn iter(&self) -> impl Iterator<Item = &Arc<dyn DynStage>> {
        self.kinds.values()
    }
}
