//! The data stages end to end through the engine: simulate → lift → perturb → project → split,
//! and import. Tiny sizes; the physics itself is tested in the domain crates.

use std::collections::BTreeMap;
use std::path::Path;

use ndarray::{Array3, Array4, Ix3, Ix4};
use sdt::artifact::ArtifactReader;
use sdt::cache::Cache;
use sdt::exec::Status;
use sdt::schedule::RunReport;

use crate::fixture::{array_bytes, digests, run, with_status};

fn pipeline(atwoods: &str) -> String {
    format!(
        r#"
[pipeline]
name = "data"
seed = 3
[stages.params]
kind = "sweep"
sweep.grid.atwood = {atwoods}
[stages.simulate]
kind = "simulate"
foreach = "params"
params = {{ g = 1.0, ka0 = 0.1, nr = 16, nz = 32, height = 2.0, t_end = 5.0, time_unit = "growth", frames = 3 }}
[stages.lift]
kind = "lift"
inputs = {{ frames = "simulate" }}
params = {{ size = 16 }}
[stages.perturb]
kind = "perturb"
inputs = {{ volume = "lift" }}
sweep.points = [{{ variant = "identity" }}, {{ variant = "sphere" }}]
params = {{ sphere = {{ radius = 0.15 }} }}
[stages.project]
kind = "project"
inputs = {{ volume = "perturb" }}
params = {{ num_views = 12, noise = {{ model = "poisson", i0 = 1e6 }} }}
[stages.split]
kind = "split"
inputs = {{ projections = "project[*]" }}
params = {{ hold_out_sequences = 1, hold_out_time_fraction = 0.33, train_views = 2 }}
"#
    )
}

/// The artifact of node `id` after run `r`.
fn artifact(cache: &Path, r: &RunReport, id: &str) -> ArtifactReader {
    let n = r
        .nodes
        .iter()
        .find(|n| n.id == id)
        .unwrap_or_else(|| panic!("no node {id}"));
    let dir = Cache::open(cache).unwrap().artifact_dir(&n.key.unwrap());
    ArtifactReader::open(&dir).unwrap()
}

fn proj(a: &ArtifactReader, name: &str) -> Array4<f32> {
    a.read::<f32>(name)
        .unwrap()
        .into_dimensionality::<Ix4>()
        .unwrap()
}

#[test]
fn data_stages_are_deterministic_and_rerun_only_what_changed() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let text = pipeline("[0.5, 0.8]");
    let ra = run(&text, a.path(), 1);
    let rb = run(&text, b.path(), 2);
    assert!(ra.success() && rb.success(), "{:?}", ra.nodes);
    assert_eq!(ra.nodes.len(), 1 + 2 + 2 + 4 + 4 + 1);
    assert_eq!(digests(&ra), digests(&rb));
    assert_eq!(array_bytes(a.path()), array_bytes(b.path()));

    let again = run(&text, a.path(), 2);
    assert!(with_status(&again, Status::Ran).is_empty());

    // One sweep value changes: its sequence's nodes, the sweep table and the split re-run.
    let edited = run(&pipeline("[0.5, 0.7]"), a.path(), 2);
    let ran = with_status(&edited, Status::Ran);
    assert_eq!(
        ran,
        [
            "lift[params=1]",
            "params",
            "perturb[params=1,perturb=0]",
            "perturb[params=1,perturb=1]",
            "project[params=1,perturb=0]",
            "project[params=1,perturb=1]",
            "simulate[params=1]",
            "split",
        ]
    );
}

#[test]
fn projections_are_symmetric_where_the_scene_is_and_noise_is_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let r = run(&pipeline("[0.6, 0.7]"), dir.path(), 2);
    assert!(
        r.success(),
        "{:?}",
        r.nodes
            .iter()
            .filter_map(|n| n.error.clone())
            .collect::<Vec<_>>()
    );
    let sym = artifact(dir.path(), &r, "project[params=0,perturb=0]");
    let sph = artifact(dir.path(), &r, "project[params=0,perturb=1]");
    let (cs, cp) = (
        proj(&sym, "projections_clean"),
        proj(&sph, "projections_clean"),
    );
    let (nt, nviews, _, _) = cs.dim();
    // The symmetric scene: one projection serves every angle, exactly.
    for t in 0..nt {
        for v in 1..nviews {
            assert_eq!(
                cs.slice(ndarray::s![t, v, .., ..]),
                cs.slice(ndarray::s![t, 0, .., ..])
            );
        }
    }
    // The dense sphere adds attenuation (density 3 replaces at most 1 + A), and only where
    // its rays pass: some pixels unchanged, some larger, none smaller.
    let diff = &cp - &cs;
    assert!(
        diff.iter().all(|&d| d > -1e-5),
        "a sphere of density 3 never lowers a line integral"
    );
    let changed = diff.iter().filter(|&&d| d > 1e-4).count();
    assert!(
        changed > 0 && changed < diff.len() / 2,
        "changed {changed} of {}",
        diff.len()
    );
    let regions: Vec<serde_json::Value> = sph.attr("regions").unwrap();
    assert_eq!(regions.len(), 1);
    assert_eq!(
        sym.attr::<Vec<serde_json::Value>>("regions").unwrap().len(),
        0
    );
    // Poisson noise at I0 = 1e6 perturbs every view a little, unbiased to within its spread.
    let noisy = proj(&sym, "projections");
    let e = &noisy - &cs;
    let n = e.len() as f64;
    let mean = e.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
    let rms = (e.iter().map(|&x| f64::from(x).powi(2)).sum::<f64>() / n).sqrt();
    assert!(rms > 1e-5 && rms < 1e-2, "rms {rms}");
    assert!(mean.abs() < 0.2 * rms, "mean {mean} vs rms {rms}");
    let record: serde_json::Value = sym.attr("record").unwrap();
    assert_eq!(record["frames"][0]["path"], "abel");
    assert_eq!(record["frames"][0]["noise"]["model"]["model"], "poisson");
    // Every artifact names the 2D frames it came from by key.
    let seq: serde_json::Value = sph.attr("sequence").unwrap();
    let sim = r
        .nodes
        .iter()
        .find(|n| n.id == "simulate[params=0]")
        .unwrap();
    assert_eq!(seq["frames_key"], sim.key.unwrap().to_string());
}

#[test]
fn abel_and_ray_marching_agree_through_the_stage() {
    let dir = tempfile::tempdir().unwrap();
    let text = pipeline("[0.6, 0.7]").replace(
        "params = { num_views = 12, noise = { model = \"poisson\", i0 = 1e6 } }",
        "params = { num_views = 4, step = 0.002 }\nsweep.points = [{ method = \"auto\" }, { method = \"ray_march\" }]",
    );
    let r = run(&text, dir.path(), 2);
    assert!(
        r.success(),
        "{:?}",
        r.nodes
            .iter()
            .filter_map(|n| n.error.clone())
            .collect::<Vec<_>>()
    );
    let exact = proj(
        &artifact(dir.path(), &r, "project[params=0,perturb=0,project=0]"),
        "projections",
    );
    let marched = proj(
        &artifact(dir.path(), &r, "project[params=0,perturb=0,project=1]"),
        "projections",
    );
    let peak = exact.iter().fold(0.0f32, |m, &v| m.max(v));
    let err = (&exact - &marched)
        .iter()
        .fold(0.0f32, |m, &v| m.max(v.abs()));
    assert!(
        err < 1e-3 * peak,
        "max |Abel - ray march| = {err}, peak {peak}"
    );
}

#[test]
fn split_holds_out_whole_parameter_points_times_and_views() {
    let dir = tempfile::tempdir().unwrap();
    let r = run(&pipeline("[0.3, 0.5, 0.8]"), dir.path(), 2);
    assert!(r.success());
    let s = artifact(dir.path(), &r, "split");
    let roles: Array3<u8> = s
        .read::<u8>("roles")
        .unwrap()
        .into_dimensionality::<Ix3>()
        .unwrap();
    let seqs: Vec<serde_json::Value> = s.attr("sequences").unwrap();
    let train_frames: usize = s.attr("train_frames").unwrap();
    assert_eq!(roles.dim(), (6, 3, 12));
    assert_eq!(train_frames, 2, "ceil(0.33 * 3) = 1 frame held out of 3");
    // Both variants of one (g, A, a0) point are held out together, and nothing else.
    let mut by_point: BTreeMap<String, Vec<bool>> = BTreeMap::new();
    for q in &seqs {
        let point = q["id"]
            .as_str()
            .unwrap()
            .split(',')
            .next()
            .unwrap()
            .to_string();
        by_point
            .entry(point)
            .or_default()
            .push(q["held_out"].as_bool().unwrap());
    }
    let held: Vec<_> = by_point.values().filter(|v| v.iter().all(|&h| h)).collect();
    assert_eq!(held.len(), 1);
    assert!(
        by_point
            .values()
            .all(|v| v.iter().all(|&h| h) || v.iter().all(|&h| !h))
    );
    for (i, q) in seqs.iter().enumerate() {
        let held = q["held_out"].as_bool().unwrap();
        for t in 0..3 {
            let row: Vec<u8> = roles.slice(ndarray::s![i, t, ..]).to_vec();
            let count = |c: u8| row.iter().filter(|&&x| x == c).count();
            match (held, t < train_frames) {
                (false, true) => {
                    assert_eq!(count(1), 2, "two training views");
                    assert_eq!(count(2), 10, "the rest are test views");
                }
                (false, false) => assert_eq!(count(3), 12, "later frames are test times"),
                (true, true) => {
                    assert_eq!(count(4), 1, "one fine-tuning view");
                    assert_eq!(count(5), 11);
                }
                (true, false) => assert_eq!(count(5), 12),
            }
        }
    }
    // Parallel beam: the two training views are 90° apart, not 180° (mirror images).
    let train_views: Vec<usize> = s.attr("train_views").unwrap();
    assert_eq!(train_views, vec![0, 3]);
}

#[test]
fn import_reads_npy_frames_and_a_changed_file_reruns_it() {
    use ndarray_npy::WriteNpyExt;
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("frames.npy");
    let write = |split: usize| {
        let f = Array3::<f32>::from_shape_fn(
            (2, 16, 8),
            |(t, k, _)| {
                if k < split + t { 0.5 } else { 1.5 }
            },
        );
        f.write_npy(std::fs::File::create(&data).unwrap()).unwrap();
    };
    write(8);
    let text = format!(
        r#"
[pipeline]
name = "import"
[stages.mine]
kind = "import"
params = {{ path = {:?}, layout = "frames", radius = 1.0, height = 2.0, dt = 0.5 }}
[stages.lift]
kind = "lift"
inputs = {{ frames = "mine" }}
params = {{ size = 8 }}
[stages.project]
kind = "project"
inputs = {{ volume = "lift" }}
params = {{ num_views = 2 }}
"#,
        data.display().to_string()
    );
    let cache = dir.path().join("cache");
    let r = run(&text, &cache, 2);
    assert!(
        r.success(),
        "{:?}",
        r.nodes
            .iter()
            .filter_map(|n| n.error.clone())
            .collect::<Vec<_>>()
    );
    let frames = artifact(&cache, &r, "mine");
    assert_eq!(
        frames.read::<f64>("time").unwrap().as_slice().unwrap(),
        &[0.0, 0.5]
    );
    let p = proj(&artifact(&cache, &r, "project"), "projections");
    // A ray through the axis crosses the full diameter 2 of material of density 0.5 or 1.5.
    let (v_low, v_high) = (p[[0, 0, 1, 4]], p[[0, 0, 6, 4]]);
    assert!(
        (v_low - 1.0).abs() < 0.1 && (v_high - 3.0).abs() < 0.3,
        "{v_low} {v_high}"
    );
    assert!(with_status(&run(&text, &cache, 2), Status::Ran).is_empty());
    write(6);
    let again = run(&text, &cache, 2);
    assert_eq!(
        with_status(&again, Status::Ran),
        ["lift", "mine", "project"]
    );
}

#[test]
fn the_pipeline_format_doc_shows_the_quick_pipeline_verbatim() {
    let doc = include_str!("../../docs/pipeline-format.md");
    let quick = include_str!("../../pipelines/quick.toml");
    assert!(
        doc.contains(&format!("```toml\n{quick}```")),
        "docs/pipeline-format.md's complete example must be pipelines/quick.toml"
    );
}
