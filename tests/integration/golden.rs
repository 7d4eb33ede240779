//! No behaviour change: every array of every data node (`sweep`, `simulate`, `lift`, `perturb`,
//! `project`, `split`) of the quick pipeline and of a small paper-like pipeline is bit-identical to
//! what was recorded in `tests/integration/golden/*.json` before the engine was restructured
//! (issue 11). Each array is recorded as the blake3 of its dtype, shape and little-endian bytes,
//! a recipe independent of the artifact format, so a change in how artifacts are keyed or stored
//! does not hide a change in the numbers.
//!
//! `SDT_WRITE_GOLDEN=1` rewrites the files; only do that for a documented change of the numbers.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::fixture::{array_bytes, run_opts};

/// A paper-like pipeline: the paper's grid structure and families at test size.
const PAPER_LIKE: &str = r#"
[pipeline]
name = "paper-like"
seed = 2026
[stages.params]
kind = "sweep"
sweep.grid.atwood = [0.1, 0.9]
sweep.grid.g = [0.5, 2.0]
sweep.grid.ka0 = [0.05]
[stages.simulate]
kind = "simulate"
foreach = "params"
params = { nr = 16, nz = 64, height = 4.0, t_end = 6.0, time_unit = "growth", frames = 6 }
[stages.lift]
kind = "lift"
inputs = { frames = "simulate" }
params = { size = 24 }
[stages.perturb]
kind = "perturb"
inputs = { volume = "lift" }
sweep.points = [{ variant = "identity" }, { variant = "sphere" }]
params = { sphere = { radius = 0.08, density = 3.0 } }
[stages.project]
kind = "project"
inputs = { volume = "perturb" }
params = { num_views = 12, noise = { model = "poisson", i0 = 1e5 } }
[stages.split]
kind = "split"
inputs = { projections = "project[*]" }
params = { hold_out_sequences = 1, hold_out_time_fraction = 0.2, train_views = 3, finetune_views = 1 }
"#;

fn golden_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/integration/golden")
        .join(format!("{name}.json"))
}

/// `node/array` → blake3(dtype, shape, bytes) of every array in the cache.
fn array_digests(cache: &Path) -> BTreeMap<String, String> {
    let shapes = crate::fixture::array_shapes(cache);
    array_bytes(cache)
        .into_iter()
        .map(|((node, array), bytes)| {
            let (dtype, shape) = &shapes[&(node.clone(), array.clone())];
            let mut h = blake3::Hasher::new();
            h.update(dtype.as_bytes());
            for d in shape {
                h.update(&d.to_le_bytes());
            }
            h.update(&bytes);
            (format!("{node}/{array}"), h.finalize().to_hex().to_string())
        })
        .collect()
}

fn check(name: &str, text: &str) {
    let dir = tempfile::tempdir().unwrap();
    let report = run_opts(text, dir.path(), 2, false, &["split"]);
    assert!(report.success(), "{:?}", report.nodes);
    let got = array_digests(dir.path());
    let path = golden_path(name);
    if std::env::var("SDT_WRITE_GOLDEN").is_ok_and(|v| v == "1") {
        std::fs::write(&path, serde_json::to_string_pretty(&got).unwrap() + "\n").unwrap();
        return;
    }
    let want: BTreeMap<String, String> =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let changed: Vec<&String> = want
        .keys()
        .chain(got.keys())
        .filter(|k| want.get(*k) != got.get(*k))
        .collect();
    assert!(
        changed.is_empty(),
        "{name}: {} of {} arrays differ from {}: {changed:?}",
        changed.len(),
        want.len(),
        path.display()
    );
}

#[test]
fn quick_pipeline_data_arrays_are_bit_identical_to_the_record() {
    check("quick", sdt::pipelines::QUICK_PIPELINE);
}

#[test]
fn paper_like_pipeline_data_arrays_are_bit_identical_to_the_record() {
    check("paper_like", PAPER_LIKE);
}
