//! What every command shares: loading the pipeline it names, and printing JSON.

use std::path::Path;

use crate::{Error, PipelineSpec, Plan, Registry};

/// Loads the pipeline at `path`, or the embedded quick pipeline.
///
/// # Errors
/// The file cannot be read or is not a pipeline ([`Error::Spec`], with its line and column).
pub fn load_pipeline(path: Option<&Path>) -> Result<PipelineSpec, Error> {
    match path {
        Some(p) => PipelineSpec::from_file(p),
        None => Ok(crate::pipelines::quick()),
    }
}

/// The plan of the pipeline at `path` (or of the embedded quick pipeline).
pub(super) fn plan_of(path: Option<&Path>, registry: &Registry) -> Result<Plan, Error> {
    let spec = load_pipeline(path)?;
    Ok(Plan::build(spec, registry)?)
}

/// Prints a JSON value, pretty, on stdout.
pub(super) fn print_json(v: &impl serde::Serialize) {
    println!(
        "{}",
        serde_json::to_string_pretty(v).expect("CLI output serialises")
    );
}
