//! Every stage kind sdt knows, registered explicitly in one place.

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::stage::{DynStage, Stage};

/// The environment variable that enables the engine's test-only stage kinds (`test.*`).
pub const TEST_KINDS_ENV: &str = "SDT_TEST_KINDS";

/// A set of stage kinds by name.
#[derive(Clone, Default)]
pub struct Registry {
    kinds: BTreeMap<&'static str, Arc<dyn DynStage>>,
}

impl std::fmt::Debug for Registry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.kinds.keys()).finish()
    }
}

impl Registry {
    /// No kinds.
    pub fn empty() -> Self {
        Self::default()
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

    /// The standard kinds, plus the test kinds when [`TEST_KINDS_ENV`] is set to `1`.
    pub fn standard() -> Self {
        let mut r = Self::empty();
        crate::stages::register_all(&mut r);
        if std::env::var(TEST_KINDS_ENV).is_ok_and(|v| v == "1") {
            crate::stages::testing::register(&mut r);
        }
        r
    }
}
