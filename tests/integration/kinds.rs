//! The parameter reference (`sdt kinds KIND`, `docs/stages.md`): generated from the typed
//! configurations, complete (every canonical parameter of every shipped pipeline is in it), and
//! honest (every range it states is enforced).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde_json::{Value as Json, json};

use sdt::kinds::{Bound, ParamDoc, describe_stage};
use sdt::spec::value::PathSegment;

use crate::fixture::sdt;

const REGENERATE: &str = "cargo run --release -- kinds --markdown > docs/stages.md";

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn docs_stages_md_is_the_generated_reference() {
    let out = sdt()
        .env_remove("SDT_TEST_KINDS")
        .args(["kinds", "--markdown"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let generated = String::from_utf8(out.stdout).unwrap();
    let file = root().join("docs/stages.md");
    let written = std::fs::read_to_string(&file).unwrap_or_default();
    if written != generated {
        let line = written
            .lines()
            .zip(generated.lines())
            .position(|(a, b)| a != b)
            .unwrap_or_else(|| written.lines().count().min(generated.lines().count()));
        panic!(
            "docs/stages.md differs from `sdt kinds --markdown` (first at line {}: {:?} vs {:?}); \
             regenerate it with `{REGENERATE}`",
            line + 1,
            written.lines().nth(line).unwrap_or(""),
            generated.lines().nth(line).unwrap_or("")
        );
    }
    for kind in ["simulate", "project", "infer", "train"] {
        assert!(generated.contains(&format!("## `{kind}`")), "{kind}");
    }
    assert!(
        generated.contains("| `noise.i0` | number | *required* |"),
        "{generated}"
    );
}

#[test]
fn kinds_prints_every_parameter_of_a_kind_with_required_ones_marked() {
    let out = sdt().args(["kinds", "simulate"]).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let row = |name: &str| {
        text.lines()
            .find(|l| l.split_whitespace().next() == Some(name))
            .unwrap_or_else(|| panic!("no row {name} in\n{text}"))
            .split_whitespace()
            .collect::<Vec<_>>()
            .join(" ")
    };
    assert!(
        row("g").starts_with("g number required 0 < g ≤ 1e6 "),
        "{}",
        row("g")
    );
    assert!(
        row("nr").starts_with("nr integer 32 4 ≤ nr ≤ 4096 "),
        "{}",
        row("nr")
    );
    assert!(
        row("geometry").contains(r#""cylindrical", "planar""#),
        "{}",
        row("geometry")
    );
    assert!(
        row("a0").starts_with("a0 number unset a0 ≥ 0 "),
        "{}",
        row("a0")
    );
    let project = sdt().args(["kinds", "project"]).output().unwrap();
    let project = String::from_utf8(project.stdout).unwrap();
    assert!(
        project.contains(r#"(when noise.model = "poisson") Unattenuated photons"#),
        "{project}"
    );
}

/// Canonical parameters: every shipped pipeline's nodes, by kind, plus the defaults of every kind
/// whose empty table is valid, an `import` of a small file (no shipped pipeline imports) and the
/// variants no shipped pipeline uses.
fn canonical_params(tmp: &Path) -> BTreeMap<String, Vec<Json>> {
    let registry = crate::fixture::registry();
    let mut out: BTreeMap<String, Vec<Json>> = BTreeMap::new();
    let mut pipelines: Vec<PathBuf> = std::fs::read_dir(root().join("pipelines"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    pipelines.sort();
    assert!(pipelines.len() >= 3, "{pipelines:?}");
    for file in &pipelines {
        let spec = sdt::PipelineSpec::from_file(file).unwrap();
        let plan = sdt::Plan::build(spec, &registry)
            .unwrap_or_else(|e| panic!("{}: {}", file.display(), e.render()));
        for n in &plan.nodes {
            let kind = plan.stages[n.stage].kind.kind().to_string();
            let v = out.entry(kind).or_default();
            if !v.contains(&n.params) {
                v.push(n.params.clone());
            }
        }
    }
    for k in registry.iter() {
        if let Ok(d) = k.canonicalize(json!({})) {
            out.entry(k.kind().to_string()).or_default().push(d);
        }
    }
    let data = tmp.join("frames.npy");
    std::fs::write(&data, b"not parsed when planning: only hashed").unwrap();
    let import = registry.get("import").unwrap();
    let p = import
        .canonicalize(json!({ "path": data, "layout": "frames", "radius": 1.0, "height": 4.0 }))
        .unwrap_or_else(|e| panic!("{}", e.message));
    out.entry("import".into()).or_default().push(p);
    // Variants and optional tables no shipped pipeline uses.
    let extra = [
        (
            "simulate",
            json!({ "g": 1.0, "atwood": 0.5, "t_end": 1.0, "a0": 0.01 }),
        ),
        (
            "project",
            json!({ "noise": { "model": "gaussian", "sigma": 0.1 } }),
        ),
        (
            "infer",
            json!({
                "fit": { "loss": { "kind": "huber", "c": 4.0 }, "refine": { "method": "nelder_mead" } },
                "flow": { "data_nr": 64 },
            }),
        ),
    ];
    for (kind, params) in extra {
        let p = registry
            .get(kind)
            .unwrap()
            .canonicalize(params)
            .unwrap_or_else(|e| panic!("{kind}: {}", e.message));
        out.entry(kind.into()).or_default().push(p);
    }
    out
}

/// Every key path of canonical parameters: tables recurse (`noise.i0`), arrays of tables too
/// (`modes[].k`).
fn key_paths(v: &Json, prefix: &str, out: &mut BTreeSet<String>) {
    match v {
        Json::Object(m) => {
            for (k, v) in m {
                let p = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                out.insert(p.clone());
                key_paths(v, &p, out);
            }
        }
        Json::Array(a) if a.iter().any(Json::is_object) => {
            for e in a {
                key_paths(e, &format!("{prefix}[]"), out);
            }
        }
        _ => {}
    }
}

/// Whether a reference path (`*` for a map's key) names `path`.
fn documents(reference: &str, path: &str) -> bool {
    let r: Vec<&str> = reference.split('.').collect();
    let p: Vec<&str> = path.split('.').collect();
    r.len() == p.len()
        && r.iter().zip(&p).all(|(a, b)| {
            a == b || *a == "*" || a.strip_prefix("*").is_some_and(|rest| b.ends_with(rest))
        })
}

#[test]
fn kinds_lists_every_field_of_every_stage_configuration() {
    let tmp = tempfile::tempdir().unwrap();
    let params = canonical_params(tmp.path());
    let registry = crate::fixture::registry();
    for k in registry.iter() {
        let reference = describe_stage(k.clone()).parameters;
        let configs = params.get(k.kind()).map(Vec::as_slice).unwrap_or_default();
        assert!(
            !configs.is_empty(),
            "no configuration of `{}` to check: add one to a pipeline or to this test",
            k.kind()
        );
        for c in configs {
            let mut paths = BTreeSet::new();
            key_paths(c, "", &mut paths);
            for p in &paths {
                assert!(
                    reference.iter().any(|r| documents(&r.path, p)),
                    "`sdt kinds {}` lacks `{p}` (canonical parameters {c}); documented: {:?}",
                    k.kind(),
                    reference.iter().map(|r| &r.path).collect::<Vec<_>>()
                );
            }
        }
        for r in &reference {
            assert!(
                !r.doc.is_empty(),
                "`{}.{}` has no doc comment",
                k.kind(),
                r.path
            );
        }
    }
}

/// Sets the value at a reference path (`a.b`, `a[].b`: in the first element) in `v`; false when
/// its table is not there.
fn set_path(v: &mut Json, path: &str, value: Json) -> bool {
    let segs: Vec<&str> = path.split('.').collect();
    let mut cur = v;
    for (i, seg) in segs.iter().enumerate() {
        let (key, into_array) = match seg.strip_suffix("[]") {
            Some(k) => (k, true),
            None => (*seg, false),
        };
        let Json::Object(m) = cur else {
            return false;
        };
        if i + 1 == segs.len() {
            m.insert(key.to_string(), value);
            return true;
        }
        let Some(next) = m.get_mut(key) else {
            return false;
        };
        cur = if into_array {
            match next.as_array_mut().and_then(|a| a.first_mut()) {
                Some(e) => e,
                None => return false,
            }
        } else {
            next
        };
    }
    false
}

fn tag_matches(base: &Json, p: &ParamDoc) -> bool {
    let Some(w) = &p.when else {
        return true;
    };
    let mut cur = base;
    for seg in w.tag.split('.') {
        match cur.get(seg.trim_end_matches("[]")) {
            Some(Json::Array(a)) => match a.first() {
                Some(e) => cur = e,
                None => return false,
            },
            Some(next) => cur = next,
            None => return false,
        }
    }
    cur.as_str()
        .is_some_and(|t| w.values.iter().any(|v| v == t))
}

/// A value just outside `b`: the bound itself when it is excluded, else the next integer or
/// float beyond it.
fn outside(b: Bound, below: bool, integer: bool) -> Json {
    if b.exclusive {
        return if integer {
            json!(b.value as i64)
        } else {
            json!(b.value)
        };
    }
    match (integer, below) {
        (true, true) => json!(b.value as i64 - 1),
        (true, false) => json!(b.value as i64 + 1),
        (false, true) => json!(b.value.next_down()),
        (false, false) => json!(b.value.next_up()),
    }
}

/// A value at `b` (just inside it when it is excluded).
fn inside(b: Bound, below: bool, integer: bool) -> Json {
    match (b.exclusive, integer, below) {
        (false, true, _) => json!(b.value as i64),
        (false, false, _) => json!(b.value),
        (true, true, true) => json!(b.value as i64 + 1),
        (true, true, false) => json!(b.value as i64 - 1),
        (true, false, true) => json!(b.value.next_up()),
        (true, false, false) => json!(b.value.next_down()),
    }
}

/// Where the error of `e` points, array indices left out.
fn error_at(e: &sdt::stage::ConfigError) -> Vec<&str> {
    e.path
        .iter()
        .filter_map(|s| match s {
            PathSegment::Key(k) => Some(k.as_str()),
            PathSegment::Index(_) => None,
        })
        .collect()
}

/// Bounds the code holds tighter than the reference states in every shipped configuration,
/// because the real limit depends on other parameters (the reference gives the outer limit, and
/// the doc or the error message the combination).
const COMBINED: &[(&str, &str, &str)] = &[
    // A cell aspect ratio dz/dr between 0.2 and 5: nz within 0.2..=5 × height·nr/radius.
    ("simulate", "nz", "min"),
    ("simulate", "nz", "max"),
    // modes ≤ min(64, nr/8).
    ("simulate", "modes", "max"),
];

/// Bounds stated in the reference that canonicalising (deserialising + `validate`) cannot
/// confirm on their own, with why. They are checked elsewhere or only in combination.
const UNCONFIRMED: &[(&str, &str, &str)] = &[
    // `infer` validates its `lift` table when it runs (with the data's grid), not when planning.
    ("infer", "lift.size", "checked when the stage runs"),
    ("infer", "lift.nx", "checked when the stage runs"),
    ("infer", "lift.ny", "checked when the stage runs"),
    ("infer", "lift.nz", "checked when the stage runs"),
    (
        "infer",
        "lift.radial_oversample",
        "checked when the stage runs",
    ),
    ("infer", "lift.supersample", "checked when the stage runs"),
    // `num_views` is ignored (and unchecked) when `angles_deg` is given.
    ("project", "num_views", "only without angles_deg"),
];

#[test]
fn every_declared_range_is_enforced() {
    let tmp = tempfile::tempdir().unwrap();
    let params = canonical_params(tmp.path());
    let registry = crate::fixture::registry();
    let mut unconfirmed = Vec::new();
    let mut tighter = Vec::new();
    let mut checked = 0;
    for k in registry.iter() {
        let bases = params.get(k.kind()).map(Vec::as_slice).unwrap_or_default();
        for p in describe_stage(k.clone()).parameters {
            let integer = p.ty.ends_with("integer");
            let each = p.ty.starts_with("array");
            for (bound, below) in [(p.minimum, true), (p.maximum, false)] {
                let Some(bound) = bound else { continue };
                let bad = outside(bound, below, integer);
                let bad = if each { json!([bad]) } else { bad };
                let mut rejected = false;
                for base in bases.iter().filter(|b| tag_matches(b, &p)) {
                    let mut config = base.clone();
                    if !set_path(&mut config, &p.path, bad.clone()) {
                        continue;
                    }
                    match k.canonicalize(config.clone()) {
                        Ok(_) => {
                            let skip = UNCONFIRMED
                                .iter()
                                .any(|(kk, pp, _)| *kk == k.kind() && *pp == p.path);
                            assert!(
                                skip,
                                "`{}` accepts {} = {bad} although the reference says {} \
                                 (parameters {config})",
                                k.kind(),
                                p.path,
                                p.allowed().unwrap_or_default()
                            );
                        }
                        Err(e) => {
                            let at = error_at(&e);
                            let want: Vec<&str> = p
                                .path
                                .split('.')
                                .map(|s| s.trim_end_matches("[]"))
                                .collect();
                            rejected |= !at.is_empty() && want.starts_with(&at);
                        }
                    }
                }
                // The bound itself (or just inside it) must be allowed by at least one
                // configuration, or the code is tighter than the reference says.
                let ok = if each {
                    json!([inside(bound, below, integer)])
                } else {
                    inside(bound, below, integer)
                };
                let mut allowed = false;
                let mut tried = false;
                for base in bases.iter().filter(|b| tag_matches(b, &p)) {
                    let mut config = base.clone();
                    if !set_path(&mut config, &p.path, ok.clone()) {
                        continue;
                    }
                    tried = true;
                    match k.canonicalize(config) {
                        Ok(_) => allowed = true,
                        Err(e) => {
                            let at = error_at(&e);
                            let want: Vec<&str> = p
                                .path
                                .split('.')
                                .map(|s| s.trim_end_matches("[]"))
                                .collect();
                            allowed |= at.is_empty() || !want.starts_with(&at);
                        }
                    }
                }
                if tried && !allowed {
                    tighter.push(format!(
                        "{}: {} ({})",
                        k.kind(),
                        p.path,
                        if below { "min" } else { "max" }
                    ));
                }
                if rejected {
                    checked += 1;
                } else {
                    unconfirmed.push(format!(
                        "{}: {} ({})",
                        k.kind(),
                        p.path,
                        if below { "min" } else { "max" }
                    ));
                }
            }
        }
    }
    let skipped: BTreeSet<String> = UNCONFIRMED
        .iter()
        .flat_map(|(k, p, _)| [format!("{k}: {p} (min)"), format!("{k}: {p} (max)")])
        .collect();
    let left: Vec<&String> = unconfirmed
        .iter()
        .filter(|u| !skipped.contains(*u))
        .collect();
    assert!(
        left.is_empty(),
        "declared bounds no shipped configuration rejects at their parameter (add a \
         configuration or list them in UNCONFIRMED with why): {left:#?}"
    );
    let combined: BTreeSet<String> = COMBINED
        .iter()
        .map(|(k, p, side)| format!("{k}: {p} ({side})"))
        .collect();
    let tighter: Vec<&String> = tighter.iter().filter(|t| !combined.contains(*t)).collect();
    assert!(
        tighter.is_empty(),
        "the code rejects a value the reference allows at these bounds (in every configuration \
         tried; list a bound in COMBINED if it depends on other parameters): {tighter:#?}"
    );
    assert!(checked > 100, "only {checked} bounds checked");
}
