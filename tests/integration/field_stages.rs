//! `train` → `finetune` → `evaluate` through the engine, on a tiny sweep → simulate → lift →
//! perturb → project → split: determinism across `--jobs`, full caching on a rerun, fine-tuning
//! that improves the fit, and evaluate's reported numbers recomputed from the saved artifacts.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use ndarray::{Array4, Axis, Ix2, Ix3, Ix5, s};
use sdt::artifact::ArtifactReader;
use sdt::cache::Cache;
use sdt::exec::{Engine, NoProgress, ProgressSink, Status};
use sdt::executor::LocalExecutor;
use sdt::schedule::{RunOptions, RunReport};
use sdt::spec::Source;
use sdt::{PipelineSpec, Plan, Registry};

use crate::fixture::{array_bytes, digests, with_status};

/// Three (g, A, a0) points; `params=2` is held out, the last of 3 frames is a test time.
const PIPELINE: &str = r#"
[pipeline]
name = "field"
seed = 5
[stages.params]
kind = "sweep"
sweep.grid.atwood = [0.5, 0.6, 0.7]
[stages.simulate]
kind = "simulate"
foreach = "params"
params = { g = 1.0, ka0 = 0.1, nr = 16, nz = 32, height = 2.0, t_end = 5.0, time_unit = "growth", frames = 3 }
[stages.lift]
kind = "lift"
inputs = { frames = "simulate" }
params = { size = 16 }
[stages.perturb]
kind = "perturb"
inputs = { volume = "lift" }
params = { variant = "sphere", sphere = { radius = 0.2 } }
[stages.project]
kind = "project"
inputs = { volume = "perturb" }
params = { num_views = 8 }
[stages.split]
kind = "split"
inputs = { projections = "project[*]" }
params = { hold_out = ["params=2"], hold_out_time_fraction = 0.33, train_views = 2 }
[stages.train]
kind = "train"
inputs = { projections = "project[*]", split = "split" }
params = { iterations = 40, report_every = 10, checkpoint_every = 20 }
[stages.finetune]
kind = "finetune"
inputs = { model = "train", projections = "project[*]", split = "split" }
params = { iterations = 40, record_every = 10 }
[stages.truth]
kind = "truth"
inputs = { volume = "perturb", projections = "project" }
[stages.baseline]
kind = "baseline"
inputs = { projections = "project", split = "split" }
params = { methods = ["fbp", "abel"] }
[stages.evaluate]
kind = "evaluate"
inputs = { model = "train", finetune = "finetune", split = "split", projections = "project[*]", truth = "truth[*]", baselines = "baseline[*]" }
params = { max_views = 8 }
"#;

/// The standard kinds with the field kinds (registered again: harmless once they are standard).
fn registry() -> Registry {
    let mut r = sdt::registry::standard();
    sdt::stages::field::register(&mut r);
    r
}

fn plan(text: &str) -> Result<Plan, String> {
    let spec =
        PipelineSpec::parse(Source::new("field.toml", text), "field").map_err(|e| e.render())?;
    Plan::build(spec, &registry()).map_err(|e| e.render())
}

/// Runs `text` on `cache` with a progress sink; the sink may cancel through `cancel`.
fn run_with(
    text: &str,
    cache: &Path,
    jobs: usize,
    sink: Arc<dyn ProgressSink>,
    cancel: Arc<AtomicBool>,
) -> RunReport {
    let engine = Arc::new(Engine {
        plan: Arc::new(plan(text).unwrap_or_else(|e| panic!("{e}"))),
        cache: Cache::open(cache).unwrap(),
        cancel,
    });
    let mut exec = LocalExecutor::new(jobs, sink).unwrap();
    let opts = RunOptions {
        keep_going: false,
        targets: Vec::new(),
    };
    sdt::schedule::run(&engine, &mut exec, &opts, &mut |_| {})
}

fn run(text: &str, cache: &Path, jobs: usize) -> RunReport {
    let r = run_with(text, cache, jobs, Arc::new(NoProgress), Arc::default());
    let errors: Vec<_> = r.nodes.iter().filter_map(|n| n.error.clone()).collect();
    assert!(r.success(), "{errors:?}");
    r
}

/// Records the `train` node's progress messages, and cancels the run at `cancel_at`.
struct TrainWatch {
    messages: Mutex<Vec<String>>,
    cancel_at: Option<&'static str>,
    cancel: Arc<AtomicBool>,
}

impl ProgressSink for TrainWatch {
    fn started(&self, _: &str) {}
    fn update(&self, node: &str, _: f64, message: &str) {
        if node == "train" {
            self.messages.lock().unwrap().push(message.to_string());
            if self.cancel_at.is_some_and(|m| message.starts_with(m)) {
                self.cancel.store(true, Ordering::SeqCst);
            }
        }
    }
    fn finished(&self, _: &str) {}
    fn println(&self, _: &str) {}
}

fn artifact(cache: &Path, r: &RunReport, id: &str) -> ArtifactReader {
    let n = r.nodes.iter().find(|n| n.id == id).unwrap();
    ArtifactReader::open(&Cache::open(cache).unwrap().artifact_dir(&n.key.unwrap())).unwrap()
}

fn seconds(r: &RunReport, kind: &str) -> f64 {
    r.nodes
        .iter()
        .filter(|n| n.kind == kind)
        .map(|n| n.seconds)
        .sum()
}

/// The ground truth of a `perturb` artifact, rebuilt independently, in attenuation units.
fn truth(volume: &ArtifactReader, kappa: f32) -> Array4<f32> {
    let profile = volume
        .read::<f32>("profile")
        .unwrap()
        .into_dimensionality::<Ix3>()
        .unwrap();
    let seq = sdt_volume::LiftedSequence::from_profiles(
        volume.attr("grid").unwrap(),
        profile,
        volume.attr("radius").unwrap(),
        volume.attr("supersample").unwrap(),
    )
    .unwrap();
    let perts: Vec<sdt_volume::FramePerturbation> = volume.attr("perturbations").unwrap();
    let g = seq.grid;
    let mut out = Array4::zeros((seq.num_frames(), g.nz, g.ny, g.nx));
    for t in 0..seq.num_frames() {
        let v = sdt_volume::materialize_perturbed(&seq, &perts, t).unwrap();
        out.slice_mut(s![t, .., .., ..])
            .assign(&v.mapv(|x| x * kappa));
    }
    out
}

#[test]
fn field_stages_are_deterministic_cached_and_report_what_the_artifacts_hold() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let clock = std::time::Instant::now();
    let ra = run(PIPELINE, a.path(), 1);
    let one_job = clock.elapsed().as_secs_f64();
    let rb = run(PIPELINE, b.path(), 2);
    eprintln!(
        "field pipeline: {one_job:.1} s with --jobs 1 (train {:.1} s, finetune {:.1} s, evaluate {:.1} s), {:.1} s with --jobs 2",
        seconds(&ra, "train"),
        seconds(&ra, "finetune"),
        seconds(&ra, "evaluate"),
        clock.elapsed().as_secs_f64() - one_job
    );
    // Bit-identical artifacts (arrays, files and attributes: the digests cover them all).
    assert_eq!(digests(&ra), digests(&rb));
    assert_eq!(array_bytes(a.path()), array_bytes(b.path()));
    // A rerun recomputes nothing.
    let again = run(PIPELINE, a.path(), 2);
    assert!(with_status(&again, Status::Ran).is_empty());

    // The model: trained on the two training sequences, with its loss history.
    let model = artifact(a.path(), &ra, "train");
    let m = sdt_field::TrainedModel::from_bytes(&model.file("model.bin").unwrap()).unwrap();
    assert_eq!(m.sequence_ids, ["params=0", "params=1"]);
    assert_eq!(m.iteration, 40);
    let its: Vec<u32> = model
        .read::<u32>("iteration")
        .unwrap()
        .iter()
        .copied()
        .collect();
    assert_eq!(its, [10, 20, 30, 40]);
    let metrics: serde_json::Value = model.attr("metrics").unwrap();
    let loss = model.read::<f64>("loss").unwrap();
    assert_eq!(metrics["loss"].as_f64(), loss.iter().last().copied());

    // Fine-tuning the held-out sequence from one view per training frame improves its fit.
    let ft = artifact(a.path(), &ra, "finetune");
    let psnr = ft
        .read::<f64>("psnr")
        .unwrap()
        .into_dimensionality::<Ix2>()
        .unwrap();
    assert_eq!(psnr.dim(), (1, 5));
    let (first, last) = (psnr[[0, 0]], psnr[[0, 4]]);
    assert!(last > first + 1.0, "fine-tuning PSNR {first} → {last}");
    let seqs: Vec<serde_json::Value> = ft.attr("sequences").unwrap();
    assert_eq!(seqs[0]["id"], "params=2");
    assert_eq!(seqs[0]["views"], serde_json::json!([[0], [0], []]));

    // Evaluate: the reported volume PSNR is that of the saved reconstruction against the ground
    // truth rebuilt here, independently, from the perturb artifact (the `truth` node's too).
    let ev = artifact(a.path(), &ra, "evaluate");
    let cases: Vec<serde_json::Value> = ev.attr("cases").unwrap();
    let ids: Vec<&str> = cases.iter().map(|c| c["id"].as_str().unwrap()).collect();
    assert_eq!(ids, ["params=2", "params=0", "params=1"]);
    let recon = ev
        .read::<f32>("reconstruction")
        .unwrap()
        .into_dimensionality::<Ix5>()
        .unwrap();
    assert_eq!(recon.shape(), [3, 3, 16, 16, 16]);
    let metrics: serde_json::Value = ev.attr("metrics").unwrap();
    let kappa: f64 = artifact(a.path(), &ra, "project[params=2]")
        .attr("attenuation")
        .unwrap();
    for (k, id) in ids.iter().enumerate() {
        let gt = truth(
            &artifact(a.path(), &ra, &format!("perturb[{id}]")),
            kappa as f32,
        );
        let node = artifact(a.path(), &ra, &format!("truth[{id}]"))
            .read::<f32>("volume")
            .unwrap();
        assert_eq!(node, gt.clone().into_dyn(), "truth[{id}]");
        let lo = gt.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = gt.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let peak = f64::from(hi) - f64::from(lo);
        let mut mean = 0.0;
        for t in 0..3 {
            let r = recon.slice(s![k, t, .., .., ..]);
            mean += sdt_metrics::psnr(gt.index_axis(Axis(0), t).into_dyn(), r.into_dyn(), peak)
                .unwrap()
                / 3.0;
        }
        let group = if k == 0 { "held_out" } else { "training" };
        let reported = metrics[group]["sequences"][id]["volume_psnr_box"]
            .as_f64()
            .unwrap();
        assert!(
            (mean - reported).abs() < 1e-9,
            "{id}: {mean} vs reported {reported}"
        );
        assert!(reported > 10.0, "{id}: volume PSNR {reported}");
    }
    let held = &metrics["held_out"]["sequences"]["params=2"];
    assert_eq!(
        held["region_psnr"].as_array().unwrap().len(),
        1,
        "one sphere, one region"
    );
    assert!(
        held["baselines"]["abel"]["volume_psnr"]
            .as_f64()
            .unwrap()
            .is_finite()
    );
    let train0 = &metrics["training"]["sequences"]["params=0"];
    assert!(train0["test_view_psnr"].as_f64().unwrap().is_finite());
    assert!(train0["test_time_psnr"].as_f64().unwrap().is_finite());
    // The full record and the figures are attached.
    let full: serde_json::Value =
        serde_json::from_slice(&ev.file("evaluation.json").unwrap()).unwrap();
    assert_eq!(full["cases"].as_array().unwrap().len(), 3);
    assert!(
        full["cases"][0].get("seconds").is_none(),
        "no wall times in artifacts"
    );
    for c in &cases {
        let names = c["figures"].as_array().unwrap();
        assert!(names.len() >= 5, "{names:?}");
        for f in names {
            let svg = String::from_utf8(ev.file(f.as_str().unwrap()).unwrap()).unwrap();
            assert!(svg.starts_with("<svg") && svg.contains("</svg>"), "{f}");
        }
    }
}

#[test]
fn bad_field_parameters_name_the_parameter() {
    let bad = PIPELINE.replace(
        "iterations = 40, report_every",
        "iterations = 0, report_every",
    );
    let e = plan(&bad).unwrap_err();
    assert!(
        e.contains("iterations") && e.contains("1..=10000000"),
        "{e}"
    );
    let bad = PIPELINE.replace("max_views = 8", "max_view = 8");
    let e = plan(&bad).unwrap_err();
    assert!(e.contains("max_view"), "{e}");
    let bad = PIPELINE.replace(
        "checkpoint_every = 20 }",
        "checkpoint_every = 20, physics = { residual_stride = 99 } }",
    );
    let e = plan(&bad).unwrap_err();
    assert!(
        e.contains("physics.residual_stride") && e.contains("0..=16"),
        "{e}"
    );
}

#[test]
fn a_cancelled_training_resumes_and_publishes_the_uninterrupted_bytes() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    // The pipeline up to `train`.
    let text = PIPELINE.split("[stages.finetune]").next().unwrap();
    let whole = run(text, a.path(), 2);
    // Cancel when the report of iteration 20 (just before its checkpoint) arrives.
    let cancel = Arc::new(AtomicBool::new(false));
    let watch = Arc::new(TrainWatch {
        messages: Mutex::default(),
        cancel_at: Some("iter 20/40"),
        cancel: cancel.clone(),
    });
    let stopped = run_with(text, b.path(), 2, watch.clone(), cancel);
    assert!(stopped.cancelled);
    assert!(!with_status(&stopped, Status::Ran).contains(&"train".to_string()));
    let again = Arc::new(TrainWatch {
        messages: Mutex::default(),
        cancel_at: None,
        cancel: Arc::default(),
    });
    let resumed = run_with(text, b.path(), 2, again.clone(), Arc::default());
    assert!(resumed.success());
    let seen = again.messages.lock().unwrap().clone();
    assert!(
        seen[0].starts_with("iter 30/40"),
        "resumed from the checkpoint: {seen:?}"
    );
    // Same model, same loss history (kept in the scratch directory), same digest.
    assert_eq!(digests(&whole)["train"], digests(&resumed)["train"]);
    let model = artifact(b.path(), &resumed, "train");
    let its: Vec<u32> = model
        .read::<u32>("iteration")
        .unwrap()
        .iter()
        .copied()
        .collect();
    assert_eq!(its, [10, 20, 30, 40]);
}
