//! Bad input for every domain stage kind, end to end through `sdt run`.
//!
//! Each file under `tests/bad_stages/KIND/` is a tiny pipeline (16 × 8 cells, 8³ volumes, 4
//! views, a few iterations) whose stage named `KIND` gets one bad parameter, file or input. Its
//! first comment lines say what it checks, and the `# expect:` line what must happen:
//! - `plan`: rejected while planning: exit code 2, a diagnostic at `FILE:LINE:COLUMN` inside the
//!   stage's table, and nothing in the cache;
//! - `parameter NAME`: the stage rejects parameter `NAME` (dotted) while running: exit code 1,
//!   that one node failed with a bad-parameter error, and `sdt run` prints a diagnostic at the
//!   line of the stage's table that sets `NAME`;
//! - `input SLOT`: the stage rejects what is bound to `SLOT` while running: exit code 1, that one
//!   node failed, its message names the input, and `sdt run` prints a diagnostic at the line of
//!   the stage's table that binds `SLOT`.
//!
//! In every case the failing node left nothing behind: no artifact under its key, no node-index
//! entry, no temporary directory; every artifact in the cache is one of a node that ran. Each
//! pipeline runs in a fresh directory holding `data/` (the `.npy` files `import` cases read,
//! written by [`write_data`]); stderr is snapshotted under `snapshots/bad_stages/KIND/`.

use std::path::{Path, PathBuf};

use ndarray::{Array3, Array4};
use ndarray_npy::WriteNpyExt;
use sdt::cache::Cache;
use sdt::exec::Status;
use sdt::runs::RunRecord;

use crate::fixture::sdt;

/// What a case expects (its `# expect:` line).
#[derive(Debug)]
enum Expect {
    Plan,
    Parameter(String),
    Input(String),
}

fn expectation(name: &str, text: &str) -> Expect {
    let line = text
        .lines()
        .find_map(|l| l.strip_prefix("# expect:"))
        .unwrap_or_else(|| panic!("{name}: no `# expect:` line"));
    let words: Vec<&str> = line.split_whitespace().collect();
    match words.as_slice() {
        ["plan"] => Expect::Plan,
        ["parameter", p] => Expect::Parameter((*p).to_string()),
        ["input", s] => Expect::Input((*s).to_string()),
        _ => panic!("{name}: bad `# expect:` line `{line}`"),
    }
}

/// Frames `[t, z, r]` = `[2, 16, 8]` of positive densities.
fn frames() -> Array3<f32> {
    Array3::from_shape_fn((2, 16, 8), |(t, z, r)| {
        1.0 + (z as f32) / 16.0 + 0.1 * t as f32 - 0.01 * r as f32
    })
}

/// The data files the `import` cases (and the stages bound to an `import`) read.
fn write_data(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let npy = |name: &str, write: &dyn Fn(std::fs::File)| {
        write(std::fs::File::create(dir.join(name)).unwrap());
    };
    npy("frames.npy", &|f| frames().write_npy(f).unwrap());
    npy("nan.npy", &|f| {
        let mut a = frames();
        a[[1, 5, 3]] = f32::NAN;
        a.write_npy(f).unwrap();
    });
    npy("negative.npy", &|f| {
        let mut a = frames();
        a[[0, 2, 6]] = -1.0;
        a.write_npy(f).unwrap();
    });
    npy("volumes.npy", &|f| {
        Array4::from_shape_fn((2, 8, 8, 8), |(t, z, y, x)| {
            1.0 + 0.1 * (t + z) as f32 + 0.01 * (x * y) as f32
        })
        .write_npy(f)
        .unwrap();
    });
    std::fs::write(dir.join("not_an_array.npy"), "density,1.0\n").unwrap();
}

/// Paths and long hexadecimal runs (keys, digests) replaced, so that snapshots are stable.
fn normalise(text: &str, tmp: &Path) -> String {
    let text = text.replace(&tmp.display().to_string(), "[tmp]");
    let mut out = String::with_capacity(text.len());
    let mut run = String::new();
    // A run after a `.` is the fraction of a number, not a key.
    let flush = |run: &mut String, out: &mut String| {
        if run.len() >= 12 && run.chars().any(|c| c.is_ascii_digit()) && !out.ends_with('.') {
            out.push_str("[hex]");
        } else {
            out.push_str(run);
        }
        run.clear();
    };
    for c in text.chars() {
        if c.is_ascii_digit() || ('a'..='f').contains(&c) {
            run.push(c);
        } else {
            flush(&mut run, &mut out);
            out.push(c);
        }
    }
    flush(&mut run, &mut out);
    out
}

/// The line (1-based) of the first diagnostic that points into `file`.
fn located_line(rendered: &str, file: &str) -> Option<usize> {
    let at = rendered.find(&format!("[{file}:"))? + file.len() + 2;
    rendered[at..]
        .split(':')
        .next()
        .and_then(|l| l.parse().ok())
}

/// The lines (1-based, end excluded) of table `[stages.NAME]` in `text`.
fn section(text: &str, name: &str) -> (usize, usize) {
    let header = format!("[stages.{name}]");
    let lines: Vec<&str> = text.lines().collect();
    let start = lines
        .iter()
        .position(|l| l.trim() == header)
        .unwrap_or_else(|| panic!("no {header}"));
    let end = lines[start + 1..]
        .iter()
        .position(|l| l.starts_with('['))
        .map_or(lines.len(), |i| start + 1 + i);
    (start + 1, end + 1)
}

/// Every artifact key in the cache, as hex.
fn artifact_keys(cache: &Path) -> Vec<String> {
    let mut keys: Vec<String> = Cache::open(cache)
        .unwrap()
        .artifacts()
        .unwrap()
        .into_iter()
        .map(|(k, _)| k.to_hex())
        .collect();
    keys.sort();
    keys
}

fn tmp_entries(cache: &Path) -> Vec<PathBuf> {
    match std::fs::read_dir(cache.join("tmp")) {
        Ok(d) => d.map(|e| e.unwrap().path()).collect(),
        Err(_) => Vec::new(),
    }
}

/// Runs one case and checks what it expects; returns the normalised stderr.
fn check_case(kind: &str, path: &Path) -> String {
    let file = path.file_name().unwrap().to_string_lossy().to_string();
    let rel = format!("tests/bad_stages/{kind}/{file}");
    let text = std::fs::read_to_string(path).unwrap();
    let expect = expectation(&rel, &text);
    let dir = tempfile::tempdir().unwrap();
    let tmp = dir.path().canonicalize().unwrap();
    write_data(&tmp.join("data"));
    std::fs::create_dir_all(tmp.join("tests/bad_stages").join(kind)).unwrap();
    std::fs::write(tmp.join(&rel), &text).unwrap();
    let out = sdt()
        .current_dir(&tmp)
        .args(["run", "-q", "--jobs", "1", "--cache", "cache"])
        .arg(&rel)
        .output()
        .unwrap();
    let rendered = normalise(&String::from_utf8_lossy(&out.stderr), &tmp);
    let code = out.status.code();
    let cache = tmp.join("cache");
    let (first, end) = section(&text, kind);
    let in_section = |what: &str| {
        let line = located_line(&rendered, &rel)
            .unwrap_or_else(|| panic!("{rel}: no location in\n{rendered}"));
        assert!(
            (first..end).contains(&line),
            "{rel}: {what} points at line {line}, outside [stages.{kind}] (lines {first}..{end}):\n{rendered}"
        );
        line
    };
    assert!(
        tmp_entries(&cache).is_empty(),
        "{rel}: temporary directories left: {:?}",
        tmp_entries(&cache)
    );
    if let Expect::Plan = expect {
        assert_eq!(code, Some(2), "{rel}: planning should fail:\n{rendered}");
        in_section("the diagnostic");
        assert!(
            artifact_keys(&cache).is_empty(),
            "{rel}: a pipeline that does not plan wrote artifacts"
        );
        return rendered;
    }
    assert_eq!(code, Some(1), "{rel}: a node should fail:\n{rendered}");
    let c = Cache::open(&cache).unwrap();
    let ids = sdt::runs::list_ids(&c).unwrap();
    assert_eq!(ids.len(), 1, "{rel}: run records {ids:?}");
    let record = RunRecord::load(&c, &ids[0]).unwrap();
    let failed: Vec<_> = record
        .nodes
        .iter()
        .filter(|n| n.status == Status::Failed)
        .collect();
    assert_eq!(failed.len(), 1, "{rel}: failed nodes {failed:?}");
    let node = failed[0];
    assert_eq!(
        node.kind, kind,
        "{rel}: {} failed, not the stage under test",
        node.id
    );
    let error = node.error.as_deref().unwrap_or_default();
    match &expect {
        Expect::Parameter(p) => {
            assert!(
                error.starts_with(&format!("parameter `{p}`:")),
                "{rel}: not a bad-parameter error for `{p}`: {error}"
            );
            let line = in_section("the bad-parameter diagnostic");
            let leaf = p.rsplit('.').next().unwrap();
            assert!(
                text.lines().nth(line - 1).unwrap().contains(leaf),
                "{rel}: line {line} does not set `{p}`:\n{rendered}"
            );
        }
        Expect::Input(slot) => {
            assert!(
                error.contains(&format!("input `{slot}`")),
                "{rel}: the failure does not name input `{slot}`: {error}"
            );
            let line = in_section("the input diagnostic");
            assert!(
                text.lines().nth(line - 1).unwrap().contains(slot.as_str()),
                "{rel}: line {line} does not bind `{slot}`:\n{rendered}"
            );
        }
        Expect::Plan => unreachable!(),
    }
    // Nothing of the failing node: no artifact, no index entry; only nodes that ran published.
    let key = node.key.expect("a node that ran has a key");
    assert!(!c.contains(&key), "{rel}: the failed node published");
    assert!(
        c.read_index(&record.pipeline, &node.id).is_none(),
        "{rel}: the failed node is in the node index"
    );
    let mut ran: Vec<String> = record
        .nodes
        .iter()
        .filter(|n| n.status == Status::Ran)
        .map(|n| n.key.expect("ran").to_hex())
        .collect();
    ran.sort();
    assert_eq!(
        artifact_keys(&cache),
        ran,
        "{rel}: artifacts of nodes that did not run"
    );
    rendered
}

/// Every case of `kind`, snapshotted.
fn check_kind(kind: &str) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/bad_stages")
        .join(kind);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(
        files.len() >= 5,
        "{kind}: only {} bad-input cases",
        files.len()
    );
    for path in files {
        let rendered = check_case(kind, &path);
        let text = std::fs::read_to_string(&path).unwrap();
        let snap = path.file_stem().unwrap().to_string_lossy().to_string();
        insta::with_settings!({
            snapshot_path => format!("snapshots/bad_stages/{kind}"),
            prepend_module_to_snapshot => false,
            description => text,
        }, {
            insta::assert_snapshot!(snap, rendered);
        });
    }
}

#[test]
fn bad_simulate() {
    check_kind("simulate");
}

#[test]
fn bad_lift() {
    check_kind("lift");
}

#[test]
fn bad_perturb() {
    check_kind("perturb");
}

#[test]
fn bad_project() {
    check_kind("project");
}

#[test]
fn bad_split() {
    check_kind("split");
}

#[test]
fn bad_import() {
    check_kind("import");
}

#[test]
fn bad_train() {
    check_kind("train");
}

#[test]
fn bad_finetune() {
    check_kind("finetune");
}

#[test]
fn bad_evaluate() {
    check_kind("evaluate");
}

#[test]
fn bad_infer() {
    check_kind("infer");
}
