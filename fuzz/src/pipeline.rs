//! Pipeline text → plan. Any bytes that are UTF-8 are parsed as a pipeline file and planned,
//! with the standard stage kinds and again with the engine's test kinds added (they have inputs,
//! fan-in and seeds, so more of the planner is reached). sdt must answer with a plan or an
//! error, never a panic, and what it answers must hold together:
//!
//! - an error renders (miette, with the source snippet) and names the file; its line and column
//!   lie inside the text;
//! - a plan has unique node ids that `node_by_id` finds again, inputs that point at nodes of the
//!   plan, `dependents` that mirror the inputs, and no cycle;
//! - planning is deterministic: the same text plans to the same node ids and the same keys of
//!   the nodes without inputs.
//!
//! The fuzz target (`fuzz_targets/pipeline.rs`) and the stable replay test
//! (`tests/integration/fuzz_corpus.rs`, which includes this file by path) both call [`check`].

use sdt::spec::Source;
use sdt::{PipelineSpec, Plan, Registry};

/// The file name the inputs are given.
pub const FILE: &str = "fuzz.toml";

/// What became of one input under one registry.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    /// Not UTF-8: sdt reads pipeline files as text, so there is nothing to parse.
    NotUtf8,
    /// Rejected with an error at this line and column (if it has one).
    Rejected(Option<(usize, usize)>),
    /// Planned to this many nodes.
    Planned(usize),
}

/// The verdicts for `data` with the standard kinds and with the test kinds added. Panics when
/// sdt panics or when one of the properties in the module docs does not hold.
pub fn check(data: &[u8]) -> [Verdict; 2] {
    let Ok(text) = std::str::from_utf8(data) else {
        return [Verdict::NotUtf8, Verdict::NotUtf8];
    };
    let standard = sdt::registry::standard();
    let mut with_tests = sdt::registry::standard();
    sdt::testing::register(&mut with_tests);
    [check_with(text, &standard), check_with(text, &with_tests)]
}

/// Parses and plans `text` with `registry`, checking what comes back.
pub fn check_with(text: &str, registry: &Registry) -> Verdict {
    let first = plan(text, registry);
    let verdict = match &first {
        Err(e) => Verdict::Rejected(*e),
        Ok(p) => {
            check_plan(p);
            Verdict::Planned(p.nodes.len())
        }
    };
    // Deterministic: a second planning of the same text agrees.
    match (&first, plan(text, registry)) {
        (Err(a), Err(b)) => assert_eq!(*a, b, "the same text failed at two places"),
        (Ok(a), Ok(b)) => {
            assert_eq!(a.nodes.len(), b.nodes.len());
            for n in 0..a.nodes.len() {
                assert_eq!(a.nodes[n].id, b.nodes[n].id);
                if a.nodes[n].inputs.is_empty() {
                    assert_eq!(a.key(n, &[]), b.key(n, &[]), "{}", a.nodes[n].id);
                }
            }
        }
        (a, b) => panic!(
            "the same text planned once and failed once: {:?} / {:?}",
            a.as_ref().map(|p| p.nodes.len()),
            b.map(|p| p.nodes.len())
        ),
    }
    verdict
}

/// The plan, or the error's location after checking that the error renders.
fn plan(text: &str, registry: &Registry) -> Result<Plan, Option<(usize, usize)>> {
    // A `match`, not `and_then`: a closure returning `SpecError` trips `result_large_err`.
    let built = match PipelineSpec::parse(Source::new(FILE, text), "fuzz") {
        Ok(spec) => Plan::build(spec, registry),
        Err(e) => Err(e),
    };
    built.map_err(|e| {
        let rendered = e.render();
        assert!(
            rendered.contains(FILE),
            "the error names no file: {rendered}"
        );
        let short = e.short();
        assert!(short.starts_with(FILE), "{short}");
        let at = e.location();
        if let Some((line, col)) = at {
            let lines = text.split('\n').count();
            assert!(
                (1..=lines).contains(&line) && col >= 1,
                "error at {line}:{col} of a {lines}-line text: {short}"
            );
        }
        at
    })
}

/// The plan's structure holds together.
fn check_plan(p: &Plan) {
    let n = p.nodes.len();
    assert_eq!(p.dependents.len(), n);
    let mut indegree = vec![0usize; n];
    for (i, node) in p.nodes.iter().enumerate() {
        assert_eq!(
            p.node_by_id(&node.id),
            Some(i),
            "node id {} is not unique",
            node.id
        );
        assert!(node.stage < p.stages.len());
        let mut ups: Vec<usize> = node
            .inputs
            .iter()
            .flat_map(|(_, u)| u.iter().copied())
            .collect();
        ups.sort_unstable();
        ups.dedup();
        for &u in &ups {
            assert!(u < n, "{} has input {u} of {n} nodes", node.id);
            assert!(
                p.dependents[u].contains(&i),
                "{} is not among the dependents of its input {}",
                node.id,
                p.nodes[u].id
            );
        }
        indegree[i] = ups.len();
    }
    for (u, ds) in p.dependents.iter().enumerate() {
        for &d in ds {
            assert!(
                p.nodes[d].inputs.iter().any(|(_, us)| us.contains(&u)),
                "{} lists {} as a dependent that does not use it",
                p.nodes[u].id,
                p.nodes[d].id
            );
        }
    }
    // Kahn: every node is reached, so there is no cycle.
    let mut ready: Vec<usize> = (0..n).filter(|&i| indegree[i] == 0).collect();
    let mut seen = 0;
    while let Some(u) = ready.pop() {
        seen += 1;
        let mut ds = p.dependents[u].clone();
        ds.sort_unstable();
        ds.dedup();
        for d in ds {
            indegree[d] -= 1;
            if indegree[d] == 0 {
                ready.push(d);
            }
        }
    }
    assert_eq!(seen, n, "the plan has a cycle");
}
