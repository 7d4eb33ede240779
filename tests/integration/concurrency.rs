//! Two `sdt run`s on one cache at the same time: both succeed, no node is computed twice, the
//! cache verifies.

use std::collections::BTreeMap;

use crate::fixture::{sdt, write};

#[test]
fn two_runs_share_a_cache_without_duplicate_work() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write(
        tmp.path(),
        "both.toml",
        r#"
[stages.params]
kind = "sweep"
sweep.grid.value = [1, 2, 3, 4]
[stages.src]
kind = "test.source"
foreach = "params"
params = { len = 10, delay_ms = 150 }
[stages.total]
kind = "test.sum"
inputs = { xs = "src[*]" }
"#,
    );
    let cache = tmp.path().join("cache");
    let log = tmp.path().join("exec.log");
    let spawn = || {
        sdt()
            .env("SDT_EXEC_LOG", &log)
            .args(["run", "-q", "--jobs", "2", "--cache"])
            .arg(&cache)
            .arg(&file)
            .spawn()
            .unwrap()
    };
    let mut a = spawn();
    let mut b = spawn();
    assert!(a.wait().unwrap().success());
    assert!(b.wait().unwrap().success());
    let text = std::fs::read_to_string(&log).unwrap();
    let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
    for line in text.lines() {
        *counts.entry(line.split(' ').next().unwrap()).or_default() += 1;
    }
    assert_eq!(counts.len(), 6, "every node computed once: {counts:?}");
    assert!(
        counts.values().all(|&c| c == 1),
        "no node computed twice: {counts:?}"
    );
    assert!(
        sdt()
            .args(["cache", "verify", "--cache"])
            .arg(&cache)
            .status()
            .unwrap()
            .success()
    );
}
