//! Helpers shared by the integration tests.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use sdt::Registry;
use sdt::schedule::RunReport;

/// The standard kinds plus the engine's test kinds.
pub fn registry() -> Registry {
    let mut r = sdt::registry::standard();
    sdt::testing::register(&mut r);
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
    sdt::testing::run_text(text, &registry(), cache, jobs, keep_going, targets)
}

pub use sdt::testing::{array_bytes, digests, with_status};

/// The `sdt` binary.
pub fn sdt() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sdt"));
    c.env("SDT_TEST_KINDS", "1")
        .env_remove("SDT_CACHE")
        .env_remove("RUST_LOG");
    c
}

/// Writes `text` to `dir/name` and returns the path.
pub fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}
/// Every array's dtype and shape in every artifact of a cache, by (node id, array).
pub fn array_shapes(cache: &Path) -> BTreeMap<(String, String), (String, Vec<u64>)> {
    let cache = sdt::cache::Cache::open(cache).unwrap();
    let mut out = BTreeMap::new();
    for (_, dir) in cache.artifacts().unwrap() {
        let a = sdt::artifact::ArtifactReader::open(&dir).unwrap();
        for (name, rec) in &a.provenance().arrays {
            out.insert(
                (a.provenance().node.clone(), name.clone()),
                (rec.dtype.clone(), rec.shape.clone()),
            );
        }
    }
    out
}
