//! The pipelines sdt ships inside its binary.

use sdt_engine::PipelineSpec;
use sdt_engine::spec::Source;

/// The quick pipeline, embedded so that `sdt run` works on a fresh machine with no arguments.
pub const QUICK_PIPELINE: &str = include_str!("../pipelines/quick.toml");
/// The name under which the embedded quick pipeline is reported.
pub const QUICK_PIPELINE_NAME: &str = "pipelines/quick.toml (embedded)";

/// The embedded quick pipeline.
pub fn quick() -> PipelineSpec {
    PipelineSpec::parse(Source::new(QUICK_PIPELINE_NAME, QUICK_PIPELINE), "quick")
        .expect("the embedded quick pipeline parses (tested)")
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_embedded_quick_pipeline_parses_and_plans() {
        let q = super::quick();
        assert_eq!(q.name, "quick");
        let plan = sdt_engine::Plan::build(q, &crate::registry::standard())
            .unwrap_or_else(|e| panic!("{}", e.render()));
        assert!(plan.nodes.len() > 10);
    }
}
