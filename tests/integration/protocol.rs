//! The evaluation protocol through the engine: validation and test sequences are disjoint whole
//! (g, A, a0) points; a fit reads nothing but the samples its role allows (its result is
//! bit-identical when everything else is noise); the ground truth and the baselines are nodes
//! that a change of the model never recomputes (from the execution log); evaluate reports the
//! `validation` group from a validation fine-tuning.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use ndarray::{Array2, Array4, Axis, Ix4, Ix5, s};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sdt::artifact::{ArtifactReader, ArtifactWriter, Provenance};
use sdt::cache::Cache;
use sdt::schedule::RunReport;
use sdt::schema::projections::Projections;
use sdt::schema::split::{Group, Split, role};
use sdt::stage::{BoundInput, Stage, StageContext};
use serde_json::Value as Json;

use crate::fixture::{run, run_opts, sdt, write};

/// Five (g, A, a0) points × two variants, projected, split with one test point and two
/// validation points.
const SPLIT_ONLY: &str = r#"
[pipeline]
name = "roles"
seed = 11
[stages.params]
kind = "sweep"
sweep.grid.atwood = [0.3, 0.4, 0.5, 0.6, 0.7]
[stages.simulate]
kind = "simulate"
foreach = "params"
params = { g = 1.0, ka0 = 0.1, nr = 8, nz = 16, height = 2.0, t_end = 4.0, time_unit = "growth", frames = 3 }
[stages.lift]
kind = "lift"
inputs = { frames = "simulate" }
params = { size = 8 }
[stages.perturb]
kind = "perturb"
inputs = { volume = "lift" }
sweep.points = [{ variant = "identity" }, { variant = "sphere" }]
[stages.project]
kind = "project"
inputs = { volume = "perturb" }
params = { num_views = 6 }
[stages.split]
kind = "split"
inputs = { projections = "project[*]" }
params = { hold_out_sequences = 1, validation_sequences = 2, hold_out_time_fraction = 0.34, train_views = 2, finetune_views = 1 }
"#;

/// Four points, one variant: one test point, one validation point, two training points; the
/// ground truth, baselines, a model, a validation, a test and a training-sequence fine-tuning,
/// an evaluation of the validation fit and one of the test fit with the training sequences
/// scored from their refined codes.
const PIPELINE: &str = r#"
[pipeline]
name = "protocol"
seed = 3
[stages.params]
kind = "sweep"
sweep.grid.atwood = [0.4, 0.5, 0.6, 0.7]
[stages.simulate]
kind = "simulate"
foreach = "params"
params = { g = 1.0, ka0 = 0.1, nr = 12, nz = 24, height = 2.0, t_end = 5.0, time_unit = "growth", frames = 3 }
[stages.lift]
kind = "lift"
inputs = { frames = "simulate" }
params = { size = 12 }
[stages.perturb]
kind = "perturb"
inputs = { volume = "lift" }
params = { variant = "sphere", sphere = { radius = 0.25 } }
[stages.project]
kind = "project"
inputs = { volume = "perturb" }
params = { num_views = 8, noise = { model = "poisson", i0 = 1e4 } }
[stages.split]
kind = "split"
inputs = { projections = "project[*]" }
params = { hold_out_sequences = 1, validation_sequences = 1, hold_out_time_fraction = 0.33, train_views = 2, finetune_views = 2 }
[stages.truth]
kind = "truth"
inputs = { volume = "perturb", projections = "project" }
[stages.baseline]
kind = "baseline"
inputs = { projections = "project", split = "split" }
params = { methods = ["fbp_support", "sirt", "abel"], iterations = 5, num_views = 1 }
[stages.train]
kind = "train"
inputs = { projections = "project[*]", split = "split" }
params = { iterations = 20, report_every = 10 }
[stages.finetune]
kind = "finetune"
inputs = { model = "train", projections = "project[*]", split = "split" }
params = { iterations = 20, record_every = 10, sequences = "validation" }
[stages.finetune_test]
kind = "finetune"
inputs = { model = "train", projections = "project[*]", split = "split" }
params = { iterations = 20, record_every = 10 }
[stages.finetune_training]
kind = "finetune"
inputs = { model = "train", projections = "project[*]", split = "split" }
params = { iterations = 20, record_every = 10, num_views = 2, sequences = "training" }
[stages.evaluate]
kind = "evaluate"
inputs = { model = "train", finetune = "finetune", split = "split", projections = "project[*]", truth = "truth[*]", baselines = "baseline[*]" }
params = { max_views = 4, training_sequences = false, figures = false }
[stages.evaluate_trained]
kind = "evaluate"
inputs = { model = "train", finetune = "finetune_test", split = "split", projections = "project[*]", truth = "truth[*]" }
params = { max_views = 4, figures = false }
[stages.evaluate_refined]
kind = "evaluate"
inputs = { model = "train", finetune = "finetune_test", refined = "finetune_training", split = "split", projections = "project[*]", truth = "truth[*]" }
params = { max_views = 4, figures = false }
"#;

fn artifact(cache: &Path, r: &RunReport, id: &str) -> ArtifactReader {
    let n = r
        .nodes
        .iter()
        .find(|n| n.id == id)
        .unwrap_or_else(|| panic!("no node {id}"));
    ArtifactReader::open(&Cache::open(cache).unwrap().artifact_dir(&n.key.unwrap())).unwrap()
}

fn node_ids(r: &RunReport, stage: &str) -> Vec<String> {
    r.nodes
        .iter()
        .filter(|n| n.id == stage || n.id.starts_with(&format!("{stage}[")))
        .map(|n| n.id.clone())
        .collect()
}

#[test]
fn validation_and_test_sequences_are_disjoint_whole_points() {
    let dir = tempfile::tempdir().unwrap();
    let r = run_opts(SPLIT_ONLY, dir.path(), 2, false, &["split"]);
    assert!(r.success(), "{:?}", r.nodes);
    let split = Split::read(&artifact(dir.path(), &r, "split")).unwrap();
    assert_eq!(split.attrs.role_names.len(), 8);
    // Group of every (g, A, a0) point: its variants agree.
    let mut point_group: BTreeMap<String, Group> = BTreeMap::new();
    for e in split.sequences() {
        let point = e.id.split(',').next().unwrap().to_string();
        let g = e.group();
        assert_eq!(*point_group.entry(point.clone()).or_insert(g), g, "{point}");
    }
    let count = |g: Group| point_group.values().filter(|&&x| x == g).count();
    assert_eq!(
        (
            count(Group::HeldOut),
            count(Group::Validation),
            count(Group::Training)
        ),
        (1, 2, 2),
        "{point_group:?}"
    );
    // Each group's sequences carry only its own roles; a validation sequence's role 6 is its
    // fine-tuning view in the training frames, like a test sequence's role 4.
    for (s, e) in split.sequences().iter().enumerate() {
        let allowed: &[u8] = match e.group() {
            Group::Training => &[role::UNUSED, role::TRAIN, role::TEST_VIEW, role::TEST_TIME],
            Group::HeldOut => &[role::FINETUNE, role::TEST_SEQUENCE],
            Group::Validation => &[role::VALIDATION_FINETUNE, role::VALIDATION_TEST],
        };
        let roles = split.roles.index_axis(Axis(0), s);
        assert!(
            roles.iter().all(|r| allowed.contains(r)),
            "{}: {roles}",
            e.id
        );
        if e.group() != Group::Training {
            let fit = split.fit_views(s, None);
            let want: Vec<Vec<usize>> = (0..3)
                .map(|t| {
                    if t < split.attrs.train_frames {
                        split.attrs.finetune_views.clone()
                    } else {
                        vec![]
                    }
                })
                .collect();
            assert_eq!(fit, want, "{}", e.id);
        }
    }
    // Validation sequences are drawn after the test ones: asking for them moves no test point.
    let without = SPLIT_ONLY.replace("validation_sequences = 2, ", "");
    let dir0 = tempfile::tempdir().unwrap();
    let r0 = run_opts(&without, dir0.path(), 2, false, &["split"]);
    let split0 = Split::read(&artifact(dir0.path(), &r0, "split")).unwrap();
    let held = |sp: &Split| -> BTreeSet<String> {
        sp.indices(Group::HeldOut)
            .into_iter()
            .map(|s| sp.sequences()[s].id.clone())
            .collect()
    };
    assert_eq!(held(&split), held(&split0));
    // Without validation sequences, the split is written as before they existed.
    assert_eq!(split0.attrs.role_names.len(), 6);
    assert!(split0.indices(Group::Validation).is_empty());
    let a = artifact(dir0.path(), &r0, "split");
    let entries: Vec<Json> = a.attr("sequences").unwrap();
    assert!(entries.iter().all(|e| e.get("validation").is_none()));
    let params: Json = a.attr("split_params").unwrap();
    assert!(params.get("validation_sequences").is_none());
    // Naming a test point as validation, or holding out every point, is refused.
    let test_point = held(&split0).into_iter().next().unwrap();
    let test_point = test_point.split(',').next().unwrap();
    let clash = without.replace(
        "hold_out_sequences = 1,",
        &format!("hold_out_sequences = 1, validation = [\"{test_point}\"],"),
    );
    let r = run_opts(
        &clash,
        tempfile::tempdir().unwrap().path(),
        1,
        false,
        &["split"],
    );
    let e = r.nodes.iter().find_map(|n| n.error.clone()).unwrap();
    assert!(format!("{e:?}").contains("disjoint"), "{e:?}");
    let all = SPLIT_ONLY.replace("validation_sequences = 2", "validation_sequences = 4");
    let r = run_opts(
        &all,
        tempfile::tempdir().unwrap().path(),
        1,
        false,
        &["split"],
    );
    let e = r.nodes.iter().find_map(|n| n.error.clone()).unwrap();
    assert!(format!("{e:?}").contains("nothing to train on"), "{e:?}");
}

/// Runs `stage` directly on `inputs` into `dir/node` and returns the published artifact.
fn run_stage<S: Stage>(
    stage: &S,
    params: Json,
    template: &Provenance,
    inputs: &[(String, Vec<BoundInput>)],
    dir: &Path,
) -> ArtifactReader {
    let cfg: S::Config = serde_json::from_value(params).unwrap();
    let out = dir.join(format!("{}-{}", S::KIND, template.node));
    let mut w = ArtifactWriter::create(&out).unwrap();
    {
        let (progress, cancelled) = (|_: f64, _: &str| {}, || false);
        let mut ctx = StageContext::new(
            &template.node,
            &[],
            template.recipe.seed.unwrap_or(0),
            inputs,
            &mut w,
            dir.join("scratch").join(&template.node),
            &progress,
            &cancelled,
        );
        stage.run(&cfg, &mut ctx).unwrap();
    }
    w.finish(|arrays, files, digest| Provenance {
        digest,
        arrays: arrays.clone(),
        files: files.clone(),
        ..template.clone()
    })
    .unwrap();
    ArtifactReader::open(&out).unwrap()
}

/// A copy of a `project` artifact whose samples outside `keep[t, view]` are noise (recorded and
/// clean projections alike), large enough that reading any of them would change a fit.
fn with_noise(orig: &ArtifactReader, keep: &Array2<bool>, dir: &Path, seed: u64) -> ArtifactReader {
    let p = Projections::open(orig).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut spoil = |a: &mut Array4<f32>| {
        for ((t, v, _, _), x) in a.indexed_iter_mut() {
            if !keep[[t, v]] {
                *x = rng.random_range(0.0..50.0);
            }
        }
    };
    let mut proj = p.projections().unwrap();
    spoil(&mut proj);
    let clean = orig.has_array("projections_clean").then(|| {
        let mut c = p.clean().unwrap();
        spoil(&mut c);
        c
    });
    let out = dir.join(format!("noisy-{}-{seed}", orig.provenance().node));
    let mut w = ArtifactWriter::create(&out).unwrap();
    sdt::schema::projections::write(
        &mut w,
        &proj,
        clean.as_ref(),
        &p.angles().unwrap(),
        &p.time().unwrap(),
        &p.attrs,
    )
    .unwrap();
    w.finish(|arrays, files, digest| Provenance {
        digest,
        arrays: arrays.clone(),
        files: files.clone(),
        ..orig.provenance().clone()
    })
    .unwrap();
    ArtifactReader::open(&out).unwrap()
}

fn bound(node: &str, artifact: ArtifactReader) -> BoundInput {
    BoundInput {
        node: node.to_string(),
        coords: Vec::new(),
        artifact,
    }
}

/// Every file and array of an artifact, by name (its attributes left out: they name inputs).
fn content(a: &ArtifactReader) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    for name in a.provenance().files.keys() {
        out.insert(format!("files/{name}"), a.file(name).unwrap());
    }
    for name in a.provenance().arrays.keys() {
        let bytes = sdt::artifact::AnyArray::read(a, name)
            .unwrap()
            .to_le_bytes();
        out.insert(name.clone(), bytes);
    }
    out
}

#[test]
fn fits_read_only_the_samples_their_role_allows() {
    let cache = tempfile::tempdir().unwrap();
    let r = run(PIPELINE, cache.path(), 2);
    assert!(
        r.success(),
        "{:?}",
        r.nodes
            .iter()
            .filter_map(|n| n.error.clone())
            .collect::<Vec<_>>()
    );
    let split_artifact = artifact(cache.path(), &r, "split");
    let split = Split::read(&split_artifact).unwrap();
    let project_nodes = node_ids(&r, "project");
    let dir = tempfile::tempdir().unwrap();
    // Every project artifact with noise everywhere but the samples of roles `keep`.
    let spoilt = |keep: &[u8], seed: u64| -> Vec<BoundInput> {
        project_nodes
            .iter()
            .map(|id| {
                let orig = artifact(cache.path(), &r, id);
                let sid = Projections::open(&orig).unwrap().attrs.sequence.id;
                let mask = split.mask(split.index_of(&sid).unwrap(), keep);
                bound(id, with_noise(&orig, &mask, dir.path(), seed))
            })
            .collect()
    };
    // What training reads, a few views one frame at a time, is those views of the whole.
    for id in &project_nodes {
        let orig = artifact(cache.path(), &r, id);
        let p = Projections::open(&orig).unwrap();
        let views = [5, 0, 2];
        assert_eq!(
            p.line_integrals_of(&views).unwrap(),
            p.line_integrals().unwrap().select(Axis(1), &views),
            "{id}"
        );
        assert!(p.line_integrals_of(&[p.shape().unwrap()[1]]).is_err());
    }
    let split_input = || bound("split", artifact(cache.path(), &r, "split"));
    // Training: the test and validation sequences, and the training sequences' held-out views
    // and later frames, are noise; the model and its loss history are the same bytes.
    let engine_model = artifact(cache.path(), &r, "train");
    let inputs = vec![
        ("projections".to_string(), spoilt(&[role::TRAIN], 1)),
        ("split".to_string(), vec![split_input()]),
    ];
    let params = engine_model.provenance().recipe.params.clone();
    let model = run_stage(
        &sdt::stages::field::Train,
        params,
        engine_model.provenance(),
        &inputs,
        dir.path(),
    );
    assert_eq!(content(&model), content(&engine_model));
    // Fine-tuning the validation sequences: everything but their fine-tuning views is noise.
    for (node, keep) in [
        ("finetune", role::VALIDATION_FINETUNE),
        ("finetune_test", role::FINETUNE),
        ("finetune_training", role::TRAIN),
    ] {
        let engine_fit = artifact(cache.path(), &r, node);
        let inputs = vec![
            (
                "model".to_string(),
                vec![bound("train", artifact(cache.path(), &r, "train"))],
            ),
            ("projections".to_string(), spoilt(&[keep], 2)),
            ("split".to_string(), vec![split_input()]),
        ];
        let fit = run_stage(
            &sdt::stages::field::Finetune,
            engine_fit.provenance().recipe.params.clone(),
            engine_fit.provenance(),
            &inputs,
            dir.path(),
        );
        let (a, b) = (content(&fit), content(&engine_fit));
        assert!(a.keys().any(|k| k.starts_with("files/latents_")));
        assert_eq!(a, b, "{node}");
    }
    // The two fine-tunings fitted disjoint sequences: the validation point and the test point.
    let fitted = |node: &str| -> Vec<String> {
        let seqs: Vec<Json> = artifact(cache.path(), &r, node).attr("sequences").unwrap();
        seqs.iter()
            .map(|s| s["id"].as_str().unwrap().to_string())
            .collect()
    };
    let ids = |g: Group| -> Vec<String> {
        split
            .indices(g)
            .iter()
            .map(|&s| split.sequences()[s].id.clone())
            .collect()
    };
    assert_eq!(fitted("finetune"), ids(Group::Validation));
    assert_eq!(fitted("finetune_test"), ids(Group::HeldOut));
    assert_eq!(fitted("finetune_training"), ids(Group::Training));
    // The training sequences scored from their refined codes: a fit's progression, and volumes
    // other than the trained codes'; the test sequence's scores are the same either way.
    let scores = |node: &str| -> Json { artifact(cache.path(), &r, node).attr("metrics").unwrap() };
    let (trained, refined) = (scores("evaluate_trained"), scores("evaluate_refined"));
    for id in ids(Group::Training) {
        let (a, b) = (
            &trained["training"]["sequences"][id.as_str()],
            &refined["training"]["sequences"][id.as_str()],
        );
        assert!(a.get("finetune_psnr").is_none(), "{a}");
        assert!(b["finetune_psnr"].as_f64().unwrap().is_finite(), "{b}");
        assert_ne!(a["volume_psnr"], b["volume_psnr"], "{id}");
    }
    assert_eq!(trained["held_out"], refined["held_out"]);
    // A baseline of a held-out sequence reads only its fine-tuning views.
    let held = &split.sequences()[split.indices(Group::HeldOut)[0]];
    let node = format!("baseline[{}]", held.id);
    let engine_bl = artifact(cache.path(), &r, &node);
    let project = spoilt(&[role::FINETUNE], 3)
        .into_iter()
        .find(|b| b.node == format!("project[{}]", held.id))
        .unwrap();
    let bl = run_stage(
        &sdt::stages::baseline::Baselines,
        engine_bl.provenance().recipe.params.clone(),
        engine_bl.provenance(),
        &[
            ("projections".to_string(), vec![project]),
            ("split".to_string(), vec![split_input()]),
        ],
        dir.path(),
    );
    assert_eq!(content(&bl), content(&engine_bl));

    // The evaluation of the validation fit reports the `validation` group only, and its
    // baseline scores are those of the baseline artifact's volumes against the truth artifact.
    let ev = artifact(cache.path(), &r, "evaluate");
    let metrics: Json = ev.attr("metrics").unwrap();
    let groups: Vec<&String> = metrics.as_object().unwrap().keys().collect();
    assert_eq!(groups, ["validation"]);
    let vid = &ids(Group::Validation)[0];
    let reported = &metrics["validation"]["sequences"][vid.as_str()];
    assert!(reported["finetune_psnr"].as_f64().unwrap().is_finite());
    let truth = artifact(cache.path(), &r, &format!("truth[{vid}]"));
    let gt = truth
        .read::<f32>("volume")
        .unwrap()
        .into_dimensionality::<Ix4>()
        .unwrap();
    let bl = artifact(cache.path(), &r, &format!("baseline[{vid}]"));
    let recon = bl
        .read::<f32>("reconstruction")
        .unwrap()
        .into_dimensionality::<Ix5>()
        .unwrap();
    let methods: Vec<String> = bl.attr("methods").unwrap();
    assert_eq!(methods, ["fbp_support", "sirt", "abel"]);
    let views: Vec<Vec<usize>> = bl.attr("views").unwrap();
    let frames: Vec<usize> = (0..views.len()).filter(|&t| !views[t].is_empty()).collect();
    assert_eq!(frames, [0, 1], "the training frames");
    let lo = gt.iter().copied().fold(f32::INFINITY, f32::min);
    let hi = gt.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let peak = f64::from(hi) - f64::from(lo);
    for (k, m) in methods.iter().enumerate() {
        let mean = frames
            .iter()
            .map(|&t| {
                sdt_metrics::psnr(
                    gt.index_axis(Axis(0), t).into_dyn(),
                    recon.slice(s![k, t, .., .., ..]).into_dyn(),
                    peak,
                )
                .unwrap()
            })
            .sum::<f64>()
            / frames.len() as f64;
        let got = reported["baselines"][m.as_str()]["volume_psnr_box"]
            .as_f64()
            .unwrap();
        assert!((mean - got).abs() < 1e-9, "{m}: {mean} vs reported {got}");
    }
    // A frame without views is NaN, not a reconstruction.
    assert!(recon.slice(s![0, 2, .., .., ..]).iter().all(|x| x.is_nan()));
}

#[test]
fn truth_and_baselines_are_not_recomputed_when_the_model_changes() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let log = tmp.path().join("exec.log");
    let run_file = |text: &str| -> Vec<String> {
        let before = std::fs::read_to_string(&log)
            .unwrap_or_default()
            .lines()
            .count();
        let file = write(tmp.path(), "protocol.toml", text);
        let out = sdt()
            .env("SDT_EXEC_LOG", &log)
            .args(["run", "-q", "--jobs", "2", "--cache"])
            .arg(&cache)
            .arg(&file)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let text = std::fs::read_to_string(&log).unwrap();
        let mut ran: Vec<String> = text
            .lines()
            .skip(before)
            .map(|l| l.split(' ').next().unwrap().to_string())
            .collect();
        ran.sort();
        ran
    };
    let first = run_file(PIPELINE);
    let count = |stage: &str, ran: &[String]| {
        ran.iter()
            .filter(|n| n.starts_with(&format!("{stage}[")))
            .count()
    };
    assert_eq!(
        count("truth", &first),
        4,
        "one truth per sequence: {first:?}"
    );
    assert_eq!(count("baseline", &first), 4, "{first:?}");
    // Another model: only the model and what reads it.
    let retrained = PIPELINE.replace(
        "iterations = 20, report_every",
        "iterations = 30, report_every",
    );
    assert_eq!(
        run_file(&retrained),
        [
            "evaluate",
            "evaluate_refined",
            "evaluate_trained",
            "finetune",
            "finetune_test",
            "finetune_training",
            "train"
        ]
    );
    // Another evaluation setting: only the evaluation.
    let rescored = retrained.replace("max_views = 4", "max_views = 3");
    assert_eq!(
        run_file(&rescored),
        ["evaluate", "evaluate_refined", "evaluate_trained"]
    );
    // The same file again: nothing.
    let again = run_file(&rescored);
    assert!(again.is_empty(), "{again:?}");
}

#[test]
fn baselines_scored_in_their_node_give_the_evaluation_that_scoring_their_volumes_gives() {
    // The protocol pipeline, plus baselines that score themselves against the truth and keep
    // no volumes, and an evaluation of the same fit that reads those scores (`max_views` its
    // own).
    let text = |max_views: usize| {
        format!(
            r#"{PIPELINE}
[stages.baseline_scored]
kind = "baseline"
inputs = {{ projections = "project", split = "split", truth = "truth" }}
params = {{ methods = ["fbp_support", "sirt", "abel"], iterations = 5, num_views = 1, volumes = false, scoring = {{ max_views = 4 }} }}
[stages.evaluate_scored]
kind = "evaluate"
inputs = {{ model = "train", finetune = "finetune", split = "split", projections = "project[*]", truth = "truth[*]", baselines = "baseline_scored[*]" }}
params = {{ max_views = {max_views}, training_sequences = false, figures = false }}
"#
        )
    };
    let cache = tempfile::tempdir().unwrap();
    let r = run_opts(
        &text(4),
        cache.path(),
        2,
        false,
        &["evaluate", "evaluate_scored"],
    );
    assert!(
        r.success(),
        "{:?}",
        r.nodes
            .iter()
            .filter_map(|n| n.error.as_ref())
            .collect::<Vec<_>>()
    );
    let from_volumes = artifact(cache.path(), &r, "evaluate");
    let from_scores = artifact(cache.path(), &r, "evaluate_scored");
    let file = sdt::schema::evaluation::METRICS_FILE;
    let a = from_volumes.file(file).unwrap();
    assert_eq!(
        a,
        from_scores.file(file).unwrap(),
        "the same numbers, bit for bit"
    );
    assert_eq!(
        from_volumes.attr::<Json>("metrics").unwrap(),
        from_scores.attr::<Json>("metrics").unwrap()
    );
    // The numbers are there: the baselines were scored, not left out.
    let m: Json = serde_json::from_slice(&a).unwrap();
    let b = &m["cases"][0]["baselines"];
    assert_eq!(b.as_array().unwrap().len(), 3, "{b}");
    assert!(b[0]["volume"]["mean"]["psnr"].as_f64().unwrap().is_finite());
    // The scored baselines kept no volumes.
    let node = r
        .nodes
        .iter()
        .find(|n| n.id.starts_with("baseline_scored["))
        .unwrap();
    let bl = artifact(cache.path(), &r, &node.id);
    assert_eq!(bl.read::<f32>("reconstruction").unwrap().shape()[0], 0);

    // An evaluation that scores otherwise cannot use them, and says which parameters differ.
    let r = run_opts(&text(3), cache.path(), 2, true, &["evaluate_scored"]);
    let failed = r.nodes.iter().find(|n| n.id == "evaluate_scored").unwrap();
    let msg = failed.error.clone().unwrap_or_default();
    assert!(
        msg.contains("volumes = false") && msg.contains("max_views = 3") && msg.contains("scoring"),
        "{msg}"
    );
}
