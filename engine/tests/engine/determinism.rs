//! Artifacts are bit-identical whatever the number of worker threads.

use crate::fixture::{array_bytes, digests, run};

const PIPELINE: &str = r#"
[pipeline]
name = "det"
seed = 11
[stages.params]
kind = "sweep"
sweep.lhs = { n = 6, value = [0.0, 10.0] }
[stages.src]
kind = "test.source"
foreach = "params"
params = { len = 1000, step = 0.25, noise = 1.0 }
[stages.map]
kind = "test.map"
inputs = { x = "src" }
params = { scale = 3.0 }
[stages.total]
kind = "test.sum"
inputs = { xs = "map[*]" }
"#;

#[test]
fn jobs_1_and_jobs_2_give_identical_artifacts() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let ra = run(PIPELINE, a.path(), 1);
    let rb = run(PIPELINE, b.path(), 2);
    assert!(ra.success() && rb.success());
    assert_eq!(digests(&ra), digests(&rb));
    assert_eq!(array_bytes(a.path()), array_bytes(b.path()));
    // And the stored chunk files are byte-identical too, not only the decoded arrays.
    assert_eq!(chunk_files(a.path()), chunk_files(b.path()));
}

fn chunk_files(cache: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let root = cache.join("artifacts");
    let mut stack = vec![root.clone()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.file_name().unwrap() != "zarr.json"
                || p.parent().unwrap().parent().unwrap().parent() != Some(root.as_path())
            {
                // Every file but the root zarr.json (which holds provenance: times, host).
                out.push((
                    p.strip_prefix(&root).unwrap().display().to_string(),
                    std::fs::read(&p).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}
