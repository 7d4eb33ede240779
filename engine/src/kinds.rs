//! `sdt kinds`: the stage kinds of a registry, and what one of them takes: its inputs, outputs
//! and every parameter ([`parameters`], flattened from the configuration's JSON schema).

use std::sync::Arc;

mod params;

pub use params::{Bound, ParamDoc, When, first_sentence, fmt_num, parameters};

use serde_json::Value as Json;

use crate::Error;
use crate::registry::Registry;
use crate::stage::DynStage;

/// A stage kind described: the kind itself (name, versions, inputs, outputs), its parameters and
/// their defaults.
#[derive(Clone)]
pub struct KindDescription {
    /// The kind.
    pub stage: Arc<dyn DynStage>,
    /// Every parameter, nested ones too ([`parameters`] of its configuration's schema).
    pub parameters: Vec<ParamDoc>,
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
    Ok(describe_stage(stage.clone()))
}

/// `stage` described.
pub fn describe_stage(stage: Arc<dyn DynStage>) -> KindDescription {
    let defaults = stage
        .canonicalize(Json::Object(Default::default()))
        .map_err(|e| e.message);
    KindDescription {
        parameters: parameters(&stage.config_schema()),
        stage,
        defaults,
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use schemars::JsonSchema;
    use serde::{Deserialize, Serialize};
    use serde_json::json;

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

    fn find<'a>(params: &'a [ParamDoc], path: &str) -> &'a ParamDoc {
        params.iter().find(|p| p.path == path).unwrap_or_else(|| {
            panic!(
                "no `{path}` in {:#?}",
                params.iter().map(|p| &p.path).collect::<Vec<_>>()
            )
        })
    }

    #[test]
    fn test_kinds_document_every_field_with_defaults_and_ranges() {
        let mut r = Registry::new();
        crate::testing::register(&mut r);
        let source = describe(&r, "test.source").unwrap();
        let paths: Vec<&str> = source.parameters.iter().map(|p| p.path.as_str()).collect();
        assert_eq!(
            paths,
            [
                "value",
                "step",
                "len",
                "noise",
                "delay_ms",
                "fail",
                "fail_first",
                "panic"
            ]
        );
        let len = find(&source.parameters, "len");
        assert_eq!(
            (len.ty.as_str(), len.default.clone()),
            ("integer", Some(json!(4)))
        );
        assert_eq!(len.allowed().as_deref(), Some("1 ≤ len ≤ 1e6"));
        assert_eq!(len.doc, "Length.");
        assert!(!len.required);
        // Every field's default is what canonicalising an empty table gives.
        let defaults = source.defaults.unwrap();
        for p in &source.parameters {
            assert_eq!(p.default.as_ref(), Some(&defaults[&p.path]), "{}", p.path);
        }

        let map = describe(&r, "test.map").unwrap();
        let quantum = find(&map.parameters, "quantum");
        assert_eq!(
            quantum.ty, "number",
            "an Option is its inner type, unset by default"
        );
        assert_eq!(quantum.default, Some(Json::Null));
        assert_eq!(quantum.allowed().as_deref(), Some("quantum > 0"));
        let take = find(&map.parameters, "take");
        assert_eq!((take.ty.as_str(), take.default.clone()), ("integer", None));
        assert_eq!(take.allowed().as_deref(), Some("take ≥ 0"), "unsigned");
        assert_eq!(
            take.doc,
            "Keep only the first this-many values (at most the input's length, checked while running)."
        );
    }

    /// A unit enum.
    #[derive(Serialize, Deserialize, JsonSchema, Default)]
    #[serde(rename_all = "lowercase")]
    enum Shape {
        /// Round.
        #[default]
        Round,
        /// Flat.
        Flat,
    }

    /// An internally tagged enum.
    #[derive(Serialize, Deserialize, JsonSchema, Default)]
    #[serde(tag = "model", rename_all = "lowercase", deny_unknown_fields)]
    enum Noise {
        /// None.
        #[default]
        None,
        /// Counts.
        Poisson {
            /// Photons a pixel.
            #[schemars(range(min = 1.0))]
            i0: f64,
        },
        /// Gaussian.
        Gaussian {
            /// Photons a pixel.
            i0: f64,
            /// Standard deviation, e.g. 0.1. Not more than 1.
            #[serde(default)]
            #[schemars(range(max = 1.0))]
            sigma: f64,
        },
    }

    /// A sub-table.
    #[derive(Serialize, Deserialize, JsonSchema)]
    #[serde(deny_unknown_fields, default)]
    struct Mode {
        /// Wavenumber.
        #[schemars(extend("exclusiveMinimum" = 0.0))]
        k: f64,
        /// Shape of it.
        shape: Shape,
    }

    impl Default for Mode {
        fn default() -> Self {
            Self {
                k: 2.0,
                shape: Shape::Flat,
            }
        }
    }

    /// A configuration with one of everything.
    #[derive(Serialize, Deserialize, JsonSchema)]
    #[serde(deny_unknown_fields)]
    struct Demo {
        /// Gravity; must be given.
        #[schemars(range(min = 0.0, max = 10.0))]
        g: f64,
        /// An optional amplitude.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        a0: Option<f64>,
        /// The first mode.
        ///
        /// More text that is not shown.
        #[serde(default)]
        mode: Mode,
        /// An optional second mode.
        #[serde(default)]
        second: Option<Mode>,
        /// Every mode.
        #[serde(default)]
        modes: Vec<Mode>,
        /// Weights by name.
        #[serde(default)]
        weights: BTreeMap<String, f64>,
        /// Noise.
        #[serde(default)]
        noise: Noise,
        /// A pair of numbers.
        #[serde(default)]
        pair: (f64, u32),
    }

    fn demo() -> Vec<ParamDoc> {
        let schema =
            schemars::SchemaGenerator::new(schemars::generate::SchemaSettings::draft2020_12())
                .into_root_schema_for::<Demo>()
                .to_value();
        parameters(&schema)
    }

    #[test]
    fn flattens_nested_tables_enums_options_arrays_and_maps() {
        let p = demo();
        let paths: Vec<&str> = p.iter().map(|p| p.path.as_str()).collect();
        assert_eq!(
            paths,
            [
                "g",
                "a0",
                "mode",
                "mode.k",
                "mode.shape",
                "second",
                "second.k",
                "second.shape",
                "modes",
                "modes[].k",
                "modes[].shape",
                "weights",
                "noise",
                "noise.model",
                "noise.i0",
                "noise.sigma",
                "pair",
            ]
        );

        let g = find(&p, "g");
        assert!(g.required, "no serde default: required");
        assert_eq!((g.default.clone(), g.ty.as_str()), (None, "number"));
        assert_eq!(g.allowed().as_deref(), Some("0 ≤ g ≤ 10"));
        assert_eq!(g.doc, "Gravity; must be given.");

        let a0 = find(&p, "a0");
        assert!(!a0.required);
        assert_eq!((a0.ty.as_str(), a0.default.clone()), ("number", None));

        let mode = find(&p, "mode");
        assert_eq!(
            (mode.ty.as_str(), mode.doc.as_str()),
            ("table", "The first mode.")
        );
        let k = find(&p, "mode.k");
        assert_eq!(
            k.default,
            Some(json!(2.0)),
            "the field's default inside the table's"
        );
        assert_eq!(k.allowed().as_deref(), Some("k > 0"));
        let shape = find(&p, "mode.shape");
        assert_eq!(shape.ty, "string");
        assert_eq!(shape.choices, [json!("round"), json!("flat")]);
        assert_eq!(shape.default, Some(json!("flat")));
        assert_eq!(shape.allowed().as_deref(), Some(r#""round", "flat""#));

        assert_eq!(find(&p, "modes").ty, "array of table");
        assert_eq!(find(&p, "modes[].k").allowed().as_deref(), Some("k > 0"));
        assert_eq!(find(&p, "second").ty, "table", "Option<table> is a table");
        assert_eq!(find(&p, "second").default, None);
        assert_eq!(find(&p, "weights").ty, "map of number");
        assert_eq!(find(&p, "pair").ty, "[number, integer]");

        let model = find(&p, "noise.model");
        assert_eq!(
            model.choices,
            [json!("none"), json!("poisson"), json!("gaussian")]
        );
        assert_eq!(model.default, Some(json!("none")));
        let i0 = find(&p, "noise.i0");
        assert!(i0.required, "required in its variants");
        assert_eq!(
            i0.when.as_ref().map(ToString::to_string).as_deref(),
            Some(r#"noise.model = "poisson" | "gaussian""#)
        );
        assert_eq!(
            i0.allowed().as_deref(),
            Some("i0 ≥ 1"),
            "the first variant's doc and range"
        );
        let sigma = find(&p, "noise.sigma");
        assert!(!sigma.required);
        assert_eq!(sigma.doc, "Standard deviation, e.g. 0.1.");
        assert_eq!(sigma.allowed().as_deref(), Some("sigma ≤ 1"));
        assert_eq!(sigma.when.as_ref().unwrap().values, ["gaussian"]);
    }

    #[test]
    fn first_sentences_and_numbers() {
        assert_eq!(first_sentence("One. Two."), "One.");
        assert_eq!(
            first_sentence("Cut e.g. here\nand there. No"),
            "Cut e.g. here and there."
        );
        assert_eq!(first_sentence("No period"), "No period");
        assert_eq!(first_sentence("More (e.g. this). Not"), "More (e.g. this).");
        assert_eq!(first_sentence("See [`crate::X`]. Not"), "See `crate::X`.");
        assert_eq!(first_sentence(""), "");
        assert_eq!(fmt_num(1e6), "1e6");
        assert_eq!(fmt_num(0.25), "0.25");
        assert_eq!(fmt_num(4096.0), "4096");
        assert_eq!(fmt_num(1e-4), "1e-4");
        assert_eq!(fmt_num(0.0), "0");
    }
}
