//! Engine benchmarks: planning a 100,000-node sweep, and a no-op rerun of a pipeline whose
//! artifacts are all cached. Run with `cargo bench --bench engine`.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use criterion::{Criterion, criterion_group, criterion_main};
use sdt::cache::Cache;
use sdt::exec::{Engine, NoProgress};
use sdt::executor::LocalExecutor;
use sdt::explain::explain;
use sdt::schedule::RunOptions;
use sdt::spec::Source;
use sdt::{PipelineSpec, Plan, Registry};

fn registry() -> Registry {
    let mut r = sdt::registry::standard();
    sdt::testing::register(&mut r);
    r
}

/// A sweep of `a × b` points and one stage fanned out over it.
fn sweep_pipeline(a: usize, b: usize) -> String {
    format!(
        "[pipeline]\nname = \"big\"\n[stages.points]\nkind = \"sweep\"\nsweep.grid.value = {{ range = [0, {a}] }}\nsweep.grid.step = {{ linspace = [0.0, 1.0, {b}] }}\n[stages.src]\nkind = \"test.source\"\nforeach = \"points\"\nparams = {{ len = 8 }}\n"
    )
}

fn plan_100k(c: &mut Criterion) {
    let text = sweep_pipeline(100, 1000);
    let reg = registry();
    let tmp = tempfile::tempdir().unwrap();
    let cache = Cache::open(tmp.path()).unwrap();
    let mut g = c.benchmark_group("plan");
    g.sample_size(10);
    g.bench_function("parse+plan 100k-node sweep", |b| {
        b.iter(|| {
            let spec = PipelineSpec::parse(Source::new("big.toml", text.clone()), "big").unwrap();
            let plan = Plan::build(spec, &reg).unwrap();
            assert_eq!(plan.nodes.len(), 100_001);
            plan
        })
    });
    g.bench_function("parse+plan+explain 100k-node sweep (empty cache)", |b| {
        b.iter(|| {
            let spec = PipelineSpec::parse(Source::new("big.toml", text.clone()), "big").unwrap();
            let plan = Plan::build(spec, &reg).unwrap();
            let e = explain(&plan, &cache, &vec![true; plan.nodes.len()]);
            assert_eq!(e.len(), 100_001);
        })
    });
    g.finish();
}

fn noop_rerun(c: &mut Criterion) {
    let text = sweep_pipeline(10, 10);
    let reg = registry();
    let tmp = tempfile::tempdir().unwrap();
    let run = || {
        let spec = PipelineSpec::parse(Source::new("small.toml", text.clone()), "small").unwrap();
        let plan = Arc::new(Plan::build(spec, &reg).unwrap());
        let cache = Cache::open(tmp.path()).unwrap();
        let engine = Arc::new(Engine {
            plan,
            cache,
            cancel: Arc::new(AtomicBool::new(false)),
        });
        let mut exec = LocalExecutor::new(2, Arc::new(NoProgress)).unwrap();
        sdt::schedule::run(&engine, &mut exec, &RunOptions::default(), &mut |_| {})
    };
    assert_eq!(run().ran, 101);
    c.bench_function("no-op rerun, 101 cached nodes", |b| {
        b.iter(|| {
            let r = run();
            assert_eq!(r.cached, 101);
        })
    });
}

criterion_group!(benches, plan_100k, noop_rerun);
criterion_main!(benches);
