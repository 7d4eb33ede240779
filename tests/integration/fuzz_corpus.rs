//! The `pipeline` fuzz target's check (`fuzz/src/pipeline.rs`), replayed on stable Rust over its
//! seeds, so that CI exercises it without nightly or cargo-fuzz: the bad pipelines of
//! `tests/bad/`, the pipelines of `pipelines/`, the committed seeds and minimised finds of
//! `fuzz/seeds/pipeline/`, and, where a fuzzing session left one, the git-ignored working corpus
//! `fuzz/corpus/pipeline/`.

#[path = "../../fuzz/src/pipeline.rs"]
mod pipeline;

use std::path::{Path, PathBuf};

use pipeline::Verdict;

fn files(dir: &Path, ext: Option<&str>) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<PathBuf> = rd
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file() && ext.is_none_or(|x| p.extension().is_some_and(|e| e == x)))
        .collect();
    v.sort();
    v
}

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn bad_pipelines_are_rejected_and_good_ones_planned_by_the_fuzz_check() {
    let bad = files(&root().join("tests/bad"), Some("toml"));
    assert!(bad.len() >= 30, "only {} bad pipelines", bad.len());
    for f in &bad {
        let [_, with_tests] = pipeline::check(&std::fs::read(f).unwrap());
        assert!(
            matches!(with_tests, Verdict::Rejected(Some(_))),
            "{}: {with_tests:?}",
            f.display()
        );
    }
    let good = files(&root().join("pipelines"), Some("toml"));
    assert!(!good.is_empty());
    for f in &good {
        let [standard, _] = pipeline::check(&std::fs::read(f).unwrap());
        assert!(
            matches!(standard, Verdict::Planned(n) if n > 0),
            "{}: {standard:?}",
            f.display()
        );
    }
}

#[test]
fn the_fuzz_seeds_and_corpus_replay_without_a_panic() {
    let seeds = files(&root().join("fuzz/seeds/pipeline"), None);
    assert!(seeds.len() >= 10, "only {} seeds", seeds.len());
    let corpus = files(&root().join("fuzz/corpus/pipeline"), None);
    let (mut planned, mut rejected) = (0, 0);
    for f in seeds.iter().chain(&corpus) {
        let data = std::fs::read(f).unwrap();
        for v in pipeline::check(&data) {
            match v {
                Verdict::Planned(_) => planned += 1,
                Verdict::Rejected(_) => rejected += 1,
                Verdict::NotUtf8 => {}
            }
        }
    }
    // The seeds reach both sides of the planner.
    assert!(
        planned > 0 && rejected > 0,
        "planned {planned}, rejected {rejected}"
    );
}
