//! Helpers shared by the engine's integration tests.

use std::path::Path;

use sdt_engine::Registry;
use sdt_engine::schedule::RunReport;

pub use sdt_engine::testing::{array_bytes, digests, with_status};

/// The built-in kinds plus the engine's test kinds.
pub fn registry() -> Registry {
    let mut r = Registry::new();
    sdt_engine::testing::register(&mut r);
    r
}

/// Runs pipeline text in-process on `cache` with `jobs` threads.
pub fn run(text: &str, cache: &Path, jobs: usize) -> RunReport {
    run_opts(text, cache, jobs, false, &[])
}

/// Runs with options.
pub fn run_opts(
    text: &str,
    cache: &Path,
    jobs: usize,
    keep_going: bool,
    targets: &[&str],
) -> RunReport {
    sdt_engine::testing::run_text(text, &registry(), cache, jobs, keep_going, targets)
}
