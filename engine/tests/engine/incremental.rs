//! Incremental behaviour, asserted from what each run reports it executed.

use sdt_engine::exec::Status;

use crate::fixture::{digests, run, run_opts, with_status};

fn pipeline(values: &str, offset: f64, quantum: &str) -> String {
    format!(
        r#"
[pipeline]
name = "inc"
[stages.params]
kind = "sweep"
sweep.grid.value = {values}
[stages.src]
kind = "test.source"
foreach = "params"
params = {{ len = 5, step = 1.0 }}
[stages.map]
kind = "test.map"
inputs = {{ x = "src" }}
params = {{ scale = 2.0, offset = {offset}{quantum} }}
[stages.total]
kind = "test.sum"
inputs = {{ xs = "map[*]" }}
"#
    )
}

#[test]
fn a_no_op_rerun_computes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let text = pipeline("[1, 2, 3]", 0.0, "");
    let first = run(&text, tmp.path(), 2);
    assert!(first.success());
    assert_eq!(first.ran, 1 + 3 + 3 + 1);
    let second = run(&text, tmp.path(), 2);
    assert_eq!(
        second.ran,
        0,
        "ran: {:?}",
        with_status(&second, Status::Ran)
    );
    assert_eq!(second.cached, 8);
    assert_eq!(digests(&first), digests(&second));
}

#[test]
fn changing_one_sweep_value_recomputes_exactly_its_nodes_and_dependents() {
    let tmp = tempfile::tempdir().unwrap();
    run(&pipeline("[1, 2, 3]", 0.0, ""), tmp.path(), 2);
    let r = run(&pipeline("[1, 2, 5]", 0.0, ""), tmp.path(), 2);
    assert_eq!(
        with_status(&r, Status::Ran),
        ["map[params=2]", "params", "src[params=2]", "total"]
    );
    assert_eq!(
        with_status(&r, Status::Cached),
        [
            "map[params=0]",
            "map[params=1]",
            "src[params=0]",
            "src[params=1]"
        ]
    );
}

#[test]
fn a_parameter_change_with_identical_output_stops_at_that_node() {
    let tmp = tempfile::tempdir().unwrap();
    // Outputs are rounded to whole numbers: offsets 0.1 and 0.2 give the same bytes.
    let a = run(
        &pipeline("[1, 2, 3]", 0.1, ", quantum = 1.0"),
        tmp.path(),
        2,
    );
    let b = run(
        &pipeline("[1, 2, 3]", 0.2, ", quantum = 1.0"),
        tmp.path(),
        2,
    );
    assert_eq!(
        with_status(&b, Status::Ran),
        ["map[params=0]", "map[params=1]", "map[params=2]"]
    );
    assert_eq!(
        with_status(&b, Status::Cached),
        [
            "params",
            "src[params=0]",
            "src[params=1]",
            "src[params=2]",
            "total"
        ]
    );
    assert_eq!(digests(&a)["total"], digests(&b)["total"]);
    // A change that does alter the output reaches the sum.
    let c = run(
        &pipeline("[1, 2, 3]", 0.7, ", quantum = 1.0"),
        tmp.path(),
        2,
    );
    assert!(with_status(&c, Status::Ran).contains(&"total".to_string()));
}

#[test]
fn targets_compute_only_what_they_need() {
    let tmp = tempfile::tempdir().unwrap();
    let text = pipeline("[1, 2, 3]", 0.0, "");
    let r = run_opts(&text, tmp.path(), 2, false, &["map[params=1]"]);
    assert_eq!(
        with_status(&r, Status::Ran),
        ["map[params=1]", "src[params=1]"]
    );
    assert_eq!(
        r.nodes.len(),
        2,
        "nodes outside the target's closure are not in scope"
    );
    let r = run_opts(&text, tmp.path(), 2, false, &["src"]);
    assert_eq!(
        with_status(&r, Status::Ran),
        ["src[params=0]", "src[params=2]"]
    );
    assert_eq!(with_status(&r, Status::Cached), ["src[params=1]"]);
}

#[test]
fn the_first_failure_stops_the_run_and_keep_going_runs_the_rest() {
    let text = r#"
[stages.a]
kind = "test.source"
sweep.grid.value = [1, 2, 3]
params = { delay_ms = 20 }
[stages.bad]
kind = "test.source"
params = { fail = true }
[stages.m]
kind = "test.map"
inputs = { x = "a" }
[stages.after_bad]
kind = "test.map"
inputs = { x = "bad" }
"#;
    let tmp = tempfile::tempdir().unwrap();
    let r = run(text, tmp.path(), 1);
    assert!(!r.success());
    assert_eq!(with_status(&r, Status::Failed), ["bad"]);
    let failed = r.nodes.iter().find(|n| n.id == "bad").unwrap();
    assert!(
        failed
            .error
            .as_deref()
            .unwrap()
            .contains("failing on purpose")
    );
    let skipped = r.nodes.iter().find(|n| n.id == "after_bad").unwrap();
    assert_eq!(skipped.status, Status::Skipped);
    assert!(
        skipped
            .error
            .as_deref()
            .unwrap()
            .contains("input bad was not produced")
    );
    assert!(
        r.skipped >= 2,
        "with one thread, the failure stops nodes that have not started: {:?}",
        r.nodes
    );

    let tmp = tempfile::tempdir().unwrap();
    let r = run_opts(text, tmp.path(), 2, true, &[]);
    assert_eq!(with_status(&r, Status::Failed), ["bad"]);
    assert_eq!(with_status(&r, Status::Skipped), ["after_bad"]);
    assert_eq!(r.ran, 6);
}

#[test]
fn retries_rerun_a_failed_node() {
    let tmp = tempfile::tempdir().unwrap();
    let r = run(
        "[stages.flaky]\nkind = \"test.source\"\nparams = { fail_first = 1 }\nretries = 2\n",
        tmp.path(),
        1,
    );
    assert_eq!(r.nodes[0].status, Status::Ran);
    assert_eq!(r.nodes[0].attempts, 2);
    let tmp = tempfile::tempdir().unwrap();
    let r = run(
        "[stages.flaky]\nkind = \"test.source\"\nparams = { fail_first = 3 }\nretries = 2\n",
        tmp.path(),
        1,
    );
    assert_eq!(r.nodes[0].status, Status::Failed);
    assert_eq!(r.nodes[0].attempts, 3);
    assert_eq!(r.nodes[0].failure.as_ref().map(|f| f.kind()), Some("io"));
}

#[test]
fn deterministic_failures_are_not_retried() {
    for (params, kind) in [("fail = true", "stage"), ("panic = true", "panic")] {
        let tmp = tempfile::tempdir().unwrap();
        let r = run(
            &format!(
                "[stages.broken]\nkind = \"test.source\"\nparams = {{ {params} }}\nretries = 3\n"
            ),
            tmp.path(),
            1,
        );
        let n = &r.nodes[0];
        assert_eq!(n.status, Status::Failed, "{params}");
        assert_eq!(
            n.attempts, 1,
            "{params}: a deterministic failure is tried once"
        );
        let failure = n.failure.as_ref().expect("typed failure");
        assert_eq!(failure.kind(), kind, "{params}");
        assert!(!failure.is_transient());
        assert!(
            n.error.as_deref().unwrap().contains("on purpose"),
            "{:?}",
            n.error
        );
    }
}
