//! `sdt kinds`: the stage kinds of a registry, and what one of them takes.

use std::sync::Arc;

use serde_json::Value as Json;

use crate::Error;
use crate::registry::Registry;
use crate::stage::DynStage;

/// A stage kind described: the kind itself (name, versions, inputs, outputs) and its default
/// parameters.
#[derive(Clone)]
pub struct KindDescription {
    /// The kind.
    pub stage: Arc<dyn DynStage>,
    /// Its parameters with every default filled in, or — for a kind that has required
    /// parameters — why an empty table is not a configuration.
    pub defaults: Result<Json, String>,
}

impl std::fmt::Debug for KindDescription {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KindDescription")
            .field("kind", &self.stage.kind())
            .field("defaults", &self.defaults)
            .finish()
    }
}

/// The kind called `name`, described.
///
/// # Errors
/// [`Error::User`] for a name the registry does not have, with the closest names.
pub fn describe(registry: &Registry, name: &str) -> Result<KindDescription, Error> {
    let stage = registry.get(name).ok_or_else(|| {
        Error::User(format!(
            "unknown stage kind `{name}`; {}",
            crate::spec::error::allowed_help(name, &registry.names())
        ))
    })?;
    let defaults = stage
        .canonicalize(Json::Object(Default::default()))
        .map_err(|e| e.message);
    Ok(KindDescription {
        stage: stage.clone(),
        defaults,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn describes_defaults_and_rejects_unknown_kinds() {
        let mut r = Registry::new();
        crate::testing::register(&mut r);
        let d = describe(&r, "test.source").unwrap();
        assert_eq!(d.stage.kind(), "test.source");
        let defaults = d.defaults.unwrap();
        assert_eq!(defaults["len"], 4, "{defaults}");
        let e = describe(&r, "test.sourse").unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains("did you mean `test.source`"), "{e}");
    }
}
