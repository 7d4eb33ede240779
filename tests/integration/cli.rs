//! The command line: JSON outputs, explanations, show, graph, runs/diff, gc, exit codes.

use serde_json::Value;

use crate::fixture::{sdt, write};

fn pipeline(values: &str) -> String {
    sdt::testing::sum_pipeline("cli", values)
}

fn json(args: &[&str], cache: &std::path::Path, file: &std::path::Path) -> Value {
    let out = sdt()
        .args(args)
        .arg("--cache")
        .arg(cache)
        .arg(file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn run_and_plan_json_explain_what_changed() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let file = write(tmp.path(), "cli.toml", &pipeline("[1, 2]"));
    let plan = json(&["plan", "--json"], &cache, &file);
    let nodes = plan["nodes"].as_array().unwrap();
    assert_eq!(nodes.len(), 4);
    assert!(nodes.iter().all(|n| n["cached"] == false));
    assert_eq!(
        nodes.iter().find(|n| n["id"] == "src[params=0]").unwrap()["reason"],
        "never run"
    );
    assert!(
        nodes.iter().find(|n| n["id"] == "total").unwrap()["key"].is_null(),
        "its key depends on outputs not yet computed"
    );

    let run = json(&["run", "--json"], &cache, &file);
    assert_eq!(
        (
            run["ran"].as_u64(),
            run["cached"].as_u64(),
            run["failed"].as_u64()
        ),
        (Some(4), Some(0), Some(0))
    );
    for n in run["nodes"].as_array().unwrap() {
        for k in ["id", "kind", "key", "status", "seconds"] {
            assert!(n.get(k).is_some(), "node lacks {k}: {n}");
        }
    }

    let file = write(tmp.path(), "cli.toml", &pipeline("[1, 7]"));
    let plan = json(&["plan", "--json"], &cache, &file);
    let by_id = |id: &str| {
        plan["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|n| n["id"] == id)
            .unwrap()
            .clone()
    };
    assert_eq!(by_id("src[params=0]")["cached"], true);
    assert_eq!(
        by_id("src[params=1]")["reason"],
        "parameter `value` changed 2.0 → 7.0"
    );
    assert!(
        by_id("params")["reason"]
            .as_str()
            .unwrap()
            .contains("parameter `rows.1.0` changed 2 → 7"),
        "{}",
        by_id("params")
    );
    assert!(
        by_id("total")["reason"]
            .as_str()
            .unwrap()
            .contains("will be (re)computed first")
    );
    let run = json(&["run", "--json"], &cache, &file);
    assert_eq!(run["ran"], 3);
    let file = write(tmp.path(), "cli.toml", &pipeline("[1, 7]"));
    let plan = json(&["plan", "--json"], &cache, &file);
    assert!(
        plan["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .all(|n| n["cached"] == true)
    );
}

#[test]
fn runs_are_recorded_and_diffed_with_metrics() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let file = write(tmp.path(), "cli.toml", &pipeline("[1, 2]"));
    json(&["run", "--json"], &cache, &file);
    let file = write(tmp.path(), "cli.toml", &pipeline("[1, 5]"));
    json(&["run", "--json"], &cache, &file);
    let out = sdt()
        .args(["runs", "--json", "--cache"])
        .arg(&cache)
        .output()
        .unwrap();
    let runs: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(runs.as_array().unwrap().len(), 2);
    let out = sdt()
        .args(["diff", "previous", "latest", "--json", "--cache"])
        .arg(&cache)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let d: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(d["pipeline_changed"], true);
    let params = d["params"].as_array().unwrap();
    assert!(
        params
            .iter()
            .any(|p| p[0] == "src[params=1]" && p[1] == "value" && p[2] == "2.0" && p[3] == "5.0"),
        "{params:?}"
    );
    let metrics = d["metrics"].as_array().unwrap();
    // sum of x over both sources: value*len with len 3: (1+2)*3 = 9 → (1+5)*3 = 18.
    let sum = metrics
        .iter()
        .find(|m| m["node"] == "total" && m["metric"] == "sum")
        .unwrap();
    assert_eq!(
        (sum["a"].as_f64(), sum["b"].as_f64()),
        (Some(9.0), Some(18.0))
    );
    let artifacts = d["artifacts"].as_array().unwrap();
    assert!(artifacts.iter().any(|a| a[0] == "total"));
    assert!(!artifacts.iter().any(|a| a[0] == "src[params=0]"));
}

#[test]
fn show_finds_artifacts_by_node_and_key() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let file = write(tmp.path(), "cli.toml", &pipeline("[1, 2]"));
    let run = json(&["run", "--json"], &cache, &file);
    let key = run["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["id"] == "total")
        .unwrap()["key"]
        .as_str()
        .unwrap()
        .to_string();
    let out = sdt()
        .args(["show", "total", "--json", "--cache"])
        .arg(&cache)
        .arg("--pipeline")
        .arg(&file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let by_node: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(by_node["path"].as_str().unwrap().ends_with(&key));
    assert_eq!(by_node["provenance"]["node"], "total");
    assert_eq!(
        by_node["provenance"]["inputs"]["xs"]
            .as_array()
            .unwrap()
            .len(),
        2
    );
    for k in [
        "host",
        "threads",
        "wall_seconds",
        "started",
        "finished",
        "sdt_version",
        "params",
        "key",
        "digest",
    ] {
        assert!(
            by_node["provenance"].get(k).is_some(),
            "provenance lacks {k}"
        );
    }
    let out = sdt()
        .args(["show", &key[..10], "--json", "--cache"])
        .arg(&cache)
        .output()
        .unwrap();
    let by_key: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(by_key["provenance"], by_node["provenance"]);
    let out = sdt()
        .args(["show", "nope", "--cache"])
        .arg(&cache)
        .arg("--pipeline")
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn gc_keeps_what_the_pipeline_reaches() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let old = write(tmp.path(), "old.toml", &pipeline("[1, 2]"));
    json(&["run", "--json"], &cache, &old);
    let new = write(tmp.path(), "new.toml", &pipeline("[1, 3]"));
    json(&["run", "--json"], &cache, &new);
    let count = || {
        sdt::cache::Cache::open(&cache)
            .unwrap()
            .artifacts()
            .unwrap()
            .len()
    };
    assert_eq!(count(), 4 + 3);
    let out = sdt()
        .args(["cache", "gc", "--json", "--cache"])
        .arg(&cache)
        .arg(&new)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let g: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        g["deleted"].as_array().unwrap().len(),
        3,
        "the old sweep table, src[params=1]=2 and the old total"
    );
    assert_eq!(count(), 4);
    let plan = json(&["plan", "--json"], &cache, &new);
    assert!(
        plan["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .all(|n| n["cached"] == true)
    );
    let plan = json(&["plan", "--json"], &cache, &old);
    let p1 = plan["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["id"] == "src[params=1]")
        .unwrap()
        .clone();
    assert_eq!(p1["cached"], false);
    // --keep-days keeps young artifacts whatever reaches them.
    json(&["run", "--json"], &cache, &old);
    let out = sdt()
        .args(["cache", "gc", "--json", "--keep-days", "1", "--cache"])
        .arg(&cache)
        .arg(&new)
        .output()
        .unwrap();
    let g: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(g["deleted"].as_array().unwrap().len(), 0);
}

#[test]
fn verify_reports_a_tampered_artifact() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let file = write(tmp.path(), "cli.toml", &pipeline("[1]"));
    json(&["run", "--json"], &cache, &file);
    assert!(
        sdt()
            .args(["cache", "verify", "--cache"])
            .arg(&cache)
            .output()
            .unwrap()
            .status
            .success()
    );
    // Change the content of one array's chunk.
    let c = sdt::cache::Cache::open(&cache).unwrap();
    let (_, dir) = c
        .artifacts()
        .unwrap()
        .into_iter()
        .find(|(_, d)| d.join("x").exists())
        .unwrap();
    let chunk = dir.join("x").join("c").join("0");
    std::fs::write(&chunk, b"not zstd").unwrap();
    let out = sdt()
        .args(["cache", "verify", "--json", "--cache"])
        .arg(&cache)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["bad"].as_array().unwrap().len(), 1);
}

#[test]
fn graph_formats() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write(tmp.path(), "cli.toml", &pipeline("[1, 2]"));
    let out = sdt()
        .args(["graph", "--format", "dot"])
        .arg(&file)
        .output()
        .unwrap();
    let dot = String::from_utf8(out.stdout).unwrap();
    assert!(dot.starts_with("digraph \"cli\""));
    assert!(dot.contains("s0 -> s1 [label=\"foreach\"]"), "{dot}");
    assert!(dot.contains("[label=\"xs[*]\"]"));
    let out = sdt()
        .args(["graph", "--format", "mermaid", "--nodes"])
        .arg(&file)
        .output()
        .unwrap();
    let m = String::from_utf8(out.stdout).unwrap();
    assert!(m.starts_with("flowchart LR"));
    assert_eq!(m.matches("-->|xs|").count(), 2, "{m}");
}

#[test]
fn bad_input_exits_2_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let file = write(
        tmp.path(),
        "bad.toml",
        "[stages.a]\nkind = \"test.sourse\"\n",
    );
    let out = sdt()
        .args(["run", "--cache"])
        .arg(&cache)
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("unknown stage kind `test.sourse`")
            && err.contains("bad.toml:2:8")
            && err.contains("did you mean `test.source`"),
        "{err}"
    );
    assert!(!cache.exists(), "nothing written to the cache");
    let out = sdt()
        .args(["run", "--json", "--cache"])
        .arg(&cache)
        .arg(&file)
        .output()
        .unwrap();
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (v["line"].as_u64(), v["column"].as_u64()),
        (Some(2), Some(8))
    );
    let out = sdt()
        .args(["run", "--cache"])
        .arg(&cache)
        .arg(tmp.path().join("missing.toml"))
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(1),
        "a missing file is an I/O failure"
    );
}

#[test]
fn failures_exit_1_and_name_the_node() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write(
        tmp.path(),
        "f.toml",
        "[stages.a]\nkind = \"test.source\"\nparams = { fail = true }\n",
    );
    let out = sdt()
        .args(["run", "--cache"])
        .arg(tmp.path().join("c"))
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("failed: a (test.source): failing on purpose"),
        "{err}"
    );
}

#[test]
fn quiet_still_prints_every_failure_and_where_a_rejected_parameter_is() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write(
        tmp.path(),
        "f.toml",
        r#"[stages.src]
kind = "test.source"
params = { len = 3 }
[stages.cut]
kind = "test.map"
inputs = { x = "src" }
params = { take = 10 }
[stages.a]
kind = "test.source"
params = { fail = true }
"#,
    );
    let out = sdt()
        .args(["-q", "run", "--keep-going", "--cache"])
        .arg(tmp.path().join("c"))
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("failed: a (test.source): failing on purpose"),
        "{err}"
    );
    assert!(
        err.contains(
            "failed: cut (test.map): parameter `take`: take = 10 is more than the input's 3 values"
        ),
        "{err}"
    );
    assert!(err.contains("f.toml:7:"), "the parameter's place: {err}");
    assert!(!err.contains(" ran, "), "-q leaves out the summary: {err}");
    let out = sdt()
        .args(["run", "--keep-going", "--json", "--cache"])
        .arg(tmp.path().join("c"))
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let cut = v["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["id"] == "cut")
        .unwrap()
        .clone();
    assert_eq!(cut["failure"]["kind"], "bad_parameter", "{cut}");
    assert_eq!(cut["failure"]["parameter"], "take", "{cut}");
}

#[test]
fn show_finds_the_pipeline_that_made_a_node() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let named =
        |name: &str, values: &str| pipeline(values).replace("\"cli\"", &format!("\"{name}\""));
    let a = write(tmp.path(), "a.toml", &named("alpha", "[1, 2]"));
    let b_text = format!(
        "{}[stages.extra]\nkind = \"test.map\"\ninputs = {{ x = \"src\" }}\n",
        named("beta", "[1, 5]")
    );
    let b = write(tmp.path(), "b.toml", &b_text);
    json(&["run", "--json"], &cache, &a);
    let run = json(&["run", "--json"], &cache, &b);
    let key_of = |id: &str| {
        run["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|n| n["id"] == id)
            .unwrap()["key"]
            .as_str()
            .unwrap()
            .to_string()
    };
    let show = |args: &[&str]| {
        sdt()
            .arg("show")
            .args(args)
            .arg("--cache")
            .arg(&cache)
            .output()
            .unwrap()
    };
    // Only `beta` has `extra`: no --pipeline needed (the embedded quick pipeline has none).
    let out = show(&["extra[params=1]", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["provenance"]["pipeline"], "beta");
    assert!(
        v["path"]
            .as_str()
            .unwrap()
            .ends_with(&key_of("extra[params=1]"))
    );
    let out = show(&["extra"]);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.starts_with("extra[params=0]\n") && text.contains("\nextra[params=1]\n"),
        "{text}"
    );
    // Both made a `total`, differently: the error names both and the files they ran from.
    let out = show(&["total"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    for want in [
        "ambiguous",
        "`alpha`",
        "`beta`",
        "a.toml",
        "b.toml",
        "--pipeline",
    ] {
        assert!(err.contains(want), "{want}: {err}");
    }
    let out = show(&["total", "--json", "--pipeline", b.to_str().unwrap()]);
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["provenance"]["key"], key_of("total"));
    let out = show(&["never-made"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("no pipeline has made"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn graph_as_text_lists_each_stage_with_its_inputs() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write(tmp.path(), "cli.toml", &pipeline("[1, 2]"));
    let out = sdt()
        .args(["graph", "--format", "text"])
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(
        String::from_utf8(out.stdout).unwrap(),
        "pipeline cli (3 stages)\nparams  sweep\nsrc  test.source ×2\n  ← params (foreach)\n\
         total  test.sum\n  ← src (xs[*])\n"
    );
}

#[test]
fn help_is_stable() {
    let out = sdt().arg("--help").output().unwrap();
    insta::assert_snapshot!(String::from_utf8(out.stdout).unwrap());
    let out = sdt().args(["run", "--help"]).output().unwrap();
    insta::assert_snapshot!("run_help", String::from_utf8(out.stdout).unwrap());
}
