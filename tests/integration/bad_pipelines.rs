//! Every file under `tests/bad/` is rejected with a clear diagnostic (file, line, column, what
//! is allowed), snapshotted; none panics. A property test feeds mangled pipelines to the parser
//! and planner and checks they never panic.

use proptest::prelude::*;
use sdt::spec::Source;
use sdt::{PipelineSpec, Plan};

use crate::fixture::registry;

fn diagnose(name: &str, text: &str) -> String {
    let spec = match PipelineSpec::parse(Source::new(name, text), "bad") {
        Ok(s) => s,
        Err(e) => return e.render(),
    };
    match Plan::build(spec, &registry()) {
        Ok(_) => panic!("{name} was accepted"),
        Err(e) => e.render(),
    }
}

#[test]
fn bad_pipelines_are_rejected_with_their_expected_message() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/bad");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 30, "only {} bad pipelines", files.len());
    for path in files {
        let name = format!("tests/bad/{}", path.file_name().unwrap().to_string_lossy());
        let text = std::fs::read_to_string(&path).unwrap();
        let rendered = diagnose(&name, &text);
        // Every diagnostic points into the file: `[tests/bad/NAME.toml:LINE:COL]`.
        assert!(
            rendered.contains(&format!("[{name}:")),
            "{name}: no location in\n{rendered}"
        );
        let snap = path.file_stem().unwrap().to_string_lossy().to_string();
        insta::with_settings!({ snapshot_path => "snapshots/bad", prepend_module_to_snapshot => false, description => text.clone() }, {
            insta::assert_snapshot!(snap, rendered);
        });
    }
}

const GOOD: &str = r#"[pipeline]
name = "fuzz"
seed = 3
[stages.points]
kind = "sweep"
sweep.grid.value = [1, 2]
sweep.zip = { step = [0.5, 1.5], len = [2, 3] }
[stages.src]
kind = "test.source"
foreach = "points"
[stages.m]
kind = "test.map"
inputs = { x = "src" }
params = { scale = 2.0, quantum = 0.5 }
[stages.total]
kind = "test.sum"
inputs = { xs = "m[*]" }
"#;

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]
    /// Deleting, duplicating or replacing bytes of a valid pipeline never panics the parser or
    /// the planner: it either plans or reports a located error.
    #[test]
    fn mangled_pipelines_never_panic(edits in prop::collection::vec((0..GOOD.len(), 0..4u8, any::<char>()), 1..6)) {
        let mut text: Vec<char> = GOOD.chars().collect();
        for (pos, op, c) in edits {
            let pos = pos.min(text.len().saturating_sub(1));
            match op {
                0 => { text.remove(pos); }
                1 => text.insert(pos, c),
                2 => text[pos] = c,
                _ => { let ch = text[pos]; text.insert(pos, ch); }
            }
        }
        let text: String = text.into_iter().collect();
        match PipelineSpec::parse(Source::new("fuzz.toml", text.clone()), "fuzz") {
            Err(e) => prop_assert!(e.location().is_some() || e.message().contains("no stages")),
            Ok(spec) => {
                if let Err(e) = Plan::build(spec, &registry()) {
                    prop_assert!(!e.render().is_empty());
                }
            }
        }
    }
}
