//! A per-configuration implementation version ([`Stage::version_of`]): bumping it for some
//! configurations re-runs only their nodes (and what reads them, when their bytes changed),
//! and the plan says why.

use std::sync::atomic::{AtomicU32, Ordering};

use sdt_engine::Registry;
use sdt_engine::cache::Cache;
use sdt_engine::exec::Status;
use sdt_engine::stage::{Arity, ArtifactType, InputSlot, Stage, StageContext, StageError};
use sdt_engine::testing::{NUMBERS, plan_text, run_text};
use serde::{Deserialize, Serialize};

use crate::fixture::with_status;

/// The version of `test.versioned` nodes with `model = "b"` (the others stay at 1).
static B_VERSION: AtomicU32 = AtomicU32::new(1);

/// `test.versioned`: copies its input; its version depends on `model`.
struct Versioned;

#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct VersionedConfig {
    model: String,
}

impl Stage for Versioned {
    type Config = VersionedConfig;
    const KIND: &'static str = "test.versioned";
    const OUTPUTS: &'static [ArtifactType] = &[NUMBERS];
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "test kind: a copy whose version depends on `model`";
    fn inputs(&self) -> &'static [InputSlot] {
        &[InputSlot {
            name: "x",
            arity: Arity::One,
            required: true,
            accepts: &[],
            doc: "an artifact with an array `x`",
        }]
    }
    fn outputs(&self) -> &'static [&'static str] {
        &["x"]
    }
    fn version_of(&self, c: &VersionedConfig) -> u32 {
        if c.model == "b" {
            B_VERSION.load(Ordering::SeqCst)
        } else {
            Self::VERSION
        }
    }
    fn run(&self, _: &VersionedConfig, ctx: &mut StageContext<'_>) -> Result<(), StageError> {
        let x = ctx.input("x")?.read::<f64>("x")?;
        ctx.output.array("x", &["i"], x.view())?;
        Ok(())
    }
}

const PIPELINE: &str = r#"
[pipeline]
name = "versions"
[stages.src]
kind = "test.source"
params = { len = 3, step = 1.0 }
[stages.a]
kind = "test.versioned"
inputs = { x = "src" }
params = { model = "a" }
[stages.b]
kind = "test.versioned"
inputs = { x = "src" }
params = { model = "b" }
[stages.after_b]
kind = "test.map"
inputs = { x = "b" }
"#;

#[test]
fn a_version_bumped_for_one_configuration_reruns_only_its_nodes() {
    let mut registry = Registry::new();
    sdt_engine::testing::register(&mut registry);
    registry.register(Versioned);
    let tmp = tempfile::tempdir().unwrap();
    let run = || run_text(PIPELINE, &registry, tmp.path(), 2, false, &[]);
    let first = run();
    assert!(first.success());
    assert_eq!(first.ran, 4);
    B_VERSION.store(2, Ordering::SeqCst);
    let plan = plan_text(PIPELINE, &registry);
    let cache = Cache::open(tmp.path()).unwrap();
    let explained = sdt_engine::explain::explain(&plan, &cache, &vec![true; plan.nodes.len()]);
    let b = explained.iter().find(|n| n.id == "b").unwrap();
    assert!(!b.cached);
    assert_eq!(
        b.reason.as_deref(),
        Some("`test.versioned` implementation version changed 1 → 2")
    );
    assert!(explained.iter().find(|n| n.id == "a").unwrap().cached);
    let second = run();
    // `b` re-ran; its copy has the same bytes, so what reads it is keyed as before (inputs are
    // keyed by content) and stays cached.
    assert_eq!(with_status(&second, Status::Ran), ["b"]);
    assert_eq!(
        with_status(&second, Status::Cached),
        ["a", "after_b", "src"]
    );
}
