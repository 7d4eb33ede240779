//! Helpers shared by the integration tests.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use sdt::cache::Cache;
use sdt::exec::{Engine, NoProgress, Status};
use sdt::executor::LocalExecutor;
use sdt::schedule::{RunOptions, RunReport};
use sdt::spec::Source;
use sdt::{PipelineSpec, Plan, Registry};

/// The standard kinds plus the engine's test kinds.
pub fn registry() -> Registry {
    let mut r = Registry::standard();
    sdt::stages::testing::register(&mut r);
    r
}

/// Parses and plans pipeline text.
pub fn plan(text: &str) -> Plan {
    let spec = PipelineSpec::parse(Source::new("test.toml", text), "test")
        .unwrap_or_else(|e| panic!("{}", e.render()));
    Plan::build(spec, &registry()).unwrap_or_else(|e| panic!("{}", e.render()))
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
    let plan = Arc::new(plan(text));
    let targets = targets
        .iter()
        .flat_map(|t| {
            plan.target_nodes(t)
                .unwrap_or_else(|| panic!("no target {t}"))
        })
        .collect();
    let cache = Cache::open(cache).unwrap();
    let engine = Arc::new(Engine {
        plan,
        cache,
        cancel: Arc::new(AtomicBool::new(false)),
    });
    let mut exec = LocalExecutor::new(jobs, Arc::new(NoProgress)).unwrap();
    sdt::schedule::run(
        &engine,
        &mut exec,
        &RunOptions {
            keep_going,
            targets,
        },
        &mut |_| {},
    )
}

/// Node ids with the given status.
pub fn with_status(r: &RunReport, s: Status) -> Vec<String> {
    let mut v: Vec<String> = r
        .nodes
        .iter()
        .filter(|n| n.status == s)
        .map(|n| n.id.clone())
        .collect();
    v.sort();
    v
}

/// Node id → artifact digest (hex).
pub fn digests(r: &RunReport) -> BTreeMap<String, String> {
    r.nodes
        .iter()
        .filter_map(|n| n.digest.map(|d| (n.id.clone(), d.to_hex())))
        .collect()
}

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

/// Every array's raw bytes in every artifact of a cache, by (node id, array): to compare two
/// caches bit for bit.
pub fn array_bytes(cache: &Path) -> BTreeMap<(String, String), Vec<u8>> {
    let cache = Cache::open(cache).unwrap();
    let mut out = BTreeMap::new();
    for (_, dir) in cache.artifacts().unwrap() {
        let a = sdt::artifact::ArtifactReader::open(&dir).unwrap();
        for (name, rec) in &a.provenance().arrays {
            let bytes = match rec.dtype.as_str() {
                "float64" => bytemuck_f64(a.read::<f64>(name).unwrap().as_slice().unwrap()),
                "float32" => a
                    .read::<f32>(name)
                    .unwrap()
                    .iter()
                    .flat_map(|x| x.to_le_bytes())
                    .collect(),
                "int64" => a
                    .read::<i64>(name)
                    .unwrap()
                    .iter()
                    .flat_map(|x| x.to_le_bytes())
                    .collect(),
                "uint32" => a
                    .read::<u32>(name)
                    .unwrap()
                    .iter()
                    .flat_map(|x| x.to_le_bytes())
                    .collect(),
                "uint8" => a.read::<u8>(name).unwrap().as_slice().unwrap().to_vec(),
                other => panic!("unknown dtype {other}"),
            };
            out.insert((a.provenance().node.clone(), name.clone()), bytes);
        }
    }
    out
}

fn bytemuck_f64(x: &[f64]) -> Vec<u8> {
    x.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// Every array's dtype and shape in every artifact of a cache, by (node id, array).
pub fn array_shapes(cache: &Path) -> BTreeMap<(String, String), (String, Vec<u64>)> {
    let cache = Cache::open(cache).unwrap();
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
