//! `infer` through the engine, on the quick pipeline (`pipelines/quick.toml`, run up to its
//! `infer` node): the held-out sequences' (A, g, k·a0) are recovered from their fine-tuning
//! views, the later frames are predicted better than by both baselines, and the estimates do not
//! move by one bit when every sample the split does not let the fit see is replaced by noise.

use std::collections::BTreeMap;
use std::path::Path;

use ndarray::{Array4, s};
use sdt::artifact::{ArtifactReader, ArtifactWriter};
use sdt::cache::Cache;
use sdt::schedule::RunReport;
use sdt::schema::inference::Inference;
use sdt::schema::projections::{self, Projections};
use sdt::schema::split::{Group, Split, role};
use sdt::stage::{BoundInput, Stage, StageContext};
use sdt::stages::infer::{Infer, InferStageConfig};
use serde_json::Value as Json;

use crate::fixture::run_opts;

fn run_to_infer(cache: &Path) -> RunReport {
    let report = run_opts(sdt::pipelines::QUICK_PIPELINE, cache, 2, false, &["infer"]);
    assert!(report.success(), "{:?}", report.nodes);
    report
}

fn open(cache: &Path, report: &RunReport, id: &str) -> ArtifactReader {
    let n = report.nodes.iter().find(|n| n.id == id).unwrap();
    ArtifactReader::open(&Cache::open(cache).unwrap().artifact_dir(&n.key.unwrap())).unwrap()
}

fn truth(t: &Json, key: &str) -> f64 {
    t[key]
        .as_f64()
        .unwrap_or_else(|| panic!("truth {t} has no {key}"))
}

#[test]
fn infer_recovers_the_held_out_parameters_and_forecasts_the_unseen_frames() {
    let dir = tempfile::tempdir().unwrap();
    let report = run_to_infer(dir.path());
    let artifact = open(dir.path(), &report, "infer");
    let inf = Inference::open(&artifact).unwrap();
    let split = Split::read(&open(dir.path(), &report, "split")).unwrap();
    let held = split.indices(Group::HeldOut);
    assert_eq!(inf.attrs.sequences.len(), held.len());
    assert!(!held.is_empty());

    for &s in &held {
        let id = &split.sequences()[s].id;
        let e = &inf.attrs.estimates[id];
        let t = &inf.attrs.truth[id];
        for (name, est, want) in [
            ("atwood", &e.atwood, truth(t, "atwood")),
            ("g", &e.g, truth(t, "g")),
            ("ka0", &e.ka0, truth(t, "ka0")),
        ] {
            assert!(
                est.low <= est.value && est.value <= est.high,
                "{id} {name}: {est:?}"
            );
            assert!(
                est.low <= want && want <= est.high,
                "{id} {name}: the interval {est:?} misses the truth {want}"
            );
        }
        assert!(
            (e.atwood.value - truth(t, "atwood")).abs() <= 0.02,
            "{id}: {e:?}"
        );
        assert!(
            (e.g.value / truth(t, "g") - 1.0).abs() <= 0.1,
            "{id}: {e:?}"
        );
        assert!(
            (e.ka0.value / truth(t, "ka0") - 1.0).abs() <= 0.1,
            "{id}: {e:?}"
        );
        assert!(e.simulations > 0 && e.misfit.is_finite(), "{id}: {e:?}");

        // The frames fitted are exactly those with fine-tuning views; the rest are forecast.
        let mask = split.mask(s, &[role::FINETUNE]);
        let observed: Vec<usize> = (0..mask.dim().0)
            .filter(|&f| mask.row(f).iter().any(|&m| m))
            .collect();
        assert_eq!(inf.attrs.observed_frames[id], observed, "{id}");
        assert!(
            observed.len() < mask.dim().0,
            "{id}: no frame is held out in time"
        );

        // Unseen later frames: ≥ 30 dB in projections and in the support volume, and better
        // than both baselines simulated forward the same way.
        let psnr = e.forecast_psnr.unwrap();
        let vpsnr = e.forecast_volume_psnr.unwrap();
        assert!(
            psnr >= 30.0 && vpsnr >= 30.0,
            "{id}: {psnr} dB, volume {vpsnr} dB"
        );
        for b in ["nearest", "linear"] {
            let base = &inf.attrs.baselines[id][b];
            let bp = base["forecast_psnr"].as_f64().unwrap();
            assert!(psnr > bp, "{id}: forecast {psnr} dB, {b} baseline {bp} dB");
        }
    }

    // One forecast per held-out sequence, at every frame time of the data.
    let first = open(dir.path(), &report, &inf.attrs.sequences[0].node);
    let p = Projections::open(&first).unwrap();
    let [frames, _, v, u] = p.shape().unwrap();
    assert_eq!(inf.time().unwrap(), p.time().unwrap());
    let f = inf.projections(0).unwrap();
    assert_eq!(f.dim(), (frames, v, u));
    assert!(f.iter().all(|x| x.is_finite()));
    let m = &inf.attrs.metrics["mean"];
    assert_eq!(m["coverage"].as_f64(), Some(1.0), "{m}");
}

/// Deterministic noise in `[0, scale)`.
fn noise(state: &mut u64, scale: f32) -> f32 {
    *state ^= *state << 13;
    *state ^= *state >> 7;
    *state ^= *state << 17;
    (*state >> 40) as f32 / (1u64 << 24) as f32 * scale
}

/// A copy of a projections artifact, in `dir`, whose samples outside `mask` are noise.
fn noised(original: &ArtifactReader, mask: &ndarray::Array2<bool>, dir: &Path) -> ArtifactReader {
    let p = Projections::open(original).unwrap();
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut replace = |a: &mut Array4<f32>| {
        let scale = a.iter().fold(0f32, |m, &x| m.max(x.abs())).max(1.0);
        for ((t, view), &seen) in mask.indexed_iter() {
            if !seen {
                a.slice_mut(s![t, view, .., ..])
                    .mapv_inplace(|_| noise(&mut state, scale));
            }
        }
    };
    let mut recorded = p.projections().unwrap();
    replace(&mut recorded);
    let clean = original.has_array("projections_clean").then(|| {
        let mut c = p.clean().unwrap();
        replace(&mut c);
        c
    });
    let mut w = ArtifactWriter::create(dir).unwrap();
    projections::write(
        &mut w,
        &recorded,
        clean.as_ref(),
        &p.angles().unwrap(),
        &p.time().unwrap(),
        &p.attrs,
    )
    .unwrap();
    let mut prov = original.provenance().clone();
    w.finish(|arrays, files, digest| {
        prov.arrays = arrays.clone();
        prov.files = files.clone();
        prov.digest = digest;
        prov
    })
    .unwrap();
    ArtifactReader::open(dir).unwrap()
}

#[test]
fn estimates_are_bit_identical_when_the_unseen_data_are_noise() {
    let dir = tempfile::tempdir().unwrap();
    let report = run_to_infer(dir.path());
    let original = open(dir.path(), &report, "infer");
    let split = Split::read(&open(dir.path(), &report, "split")).unwrap();
    let masks: BTreeMap<String, _> = split
        .indices(Group::HeldOut)
        .into_iter()
        .map(|s| {
            (
                split.sequences()[s].id.clone(),
                split.mask(s, &[role::FINETUNE]),
            )
        })
        .collect();

    // The node's inputs again, the held-out sequences' projections noised outside their
    // fine-tuning views (the later frames and every view the split keeps from the fit).
    let copies = tempfile::tempdir().unwrap();
    let mut bound: Vec<(String, Vec<BoundInput>)> = Vec::new();
    let mut replaced = 0;
    for (slot, records) in &original.provenance().recipe.inputs {
        let mut v = Vec::new();
        for r in records {
            let mut artifact = open(dir.path(), &report, &r.node);
            if slot == "projections" {
                let id = Projections::open(&artifact).unwrap().attrs.sequence.id;
                if let Some(mask) = masks.get(&id) {
                    artifact = noised(&artifact, mask, &copies.path().join(replaced.to_string()));
                    replaced += 1;
                }
            }
            v.push(BoundInput {
                node: r.node.clone(),
                coords: Vec::new(),
                artifact,
            });
        }
        bound.push((slot.clone(), v));
    }
    assert_eq!(replaced, masks.len());

    let config: InferStageConfig =
        serde_json::from_value(original.provenance().recipe.params.clone()).unwrap();
    let out = copies.path().join("infer");
    let mut writer = ArtifactWriter::create(&out).unwrap();
    let progress = |_: f64, _: &str| {};
    let cancelled = || false;
    let mut ctx = StageContext::new(
        "infer",
        &[],
        original.provenance().recipe.seed.unwrap_or(0),
        &bound,
        &mut writer,
        copies.path().join("scratch"),
        &progress,
        &cancelled,
    );
    Infer.run(&config, &mut ctx).unwrap();
    let mut prov = original.provenance().clone();
    writer
        .finish(|arrays, files, digest| {
            prov.arrays = arrays.clone();
            prov.files = files.clone();
            prov.digest = digest;
            prov
        })
        .unwrap();
    let again = ArtifactReader::open(&out).unwrap();

    let (a, b) = (
        Inference::open(&original).unwrap(),
        Inference::open(&again).unwrap(),
    );
    for (id, e) in &a.attrs.estimates {
        let f = &b.attrs.estimates[id];
        for (x, y) in [
            (e.atwood.value, f.atwood.value),
            (e.atwood.low, f.atwood.low),
            (e.atwood.high, f.atwood.high),
            (e.g.value, f.g.value),
            (e.g.low, f.g.low),
            (e.g.high, f.g.high),
            (e.ka0.value, f.ka0.value),
            (e.ka0.low, f.ka0.low),
            (e.ka0.high, f.ka0.high),
            (e.misfit, f.misfit),
        ] {
            assert_eq!(x.to_bits(), y.to_bits(), "{id}: {e:?} != {f:?}");
        }
        assert_eq!(e.simulations, f.simulations, "{id}");
        // The scores read the noise, so they must change: the noise reached the stage.
        assert_ne!(
            e.forecast_psnr, f.forecast_psnr,
            "{id}: the noise was not read"
        );
    }
    assert_eq!(a.attrs.correlation, b.attrs.correlation);
    assert_eq!(a.attrs.history, b.attrs.history);
    assert_eq!(a.attrs.baselines.len(), b.attrs.baselines.len());
    for name in [
        "forecast_density",
        "forecast_profile",
        "forecast_projections",
    ] {
        assert_eq!(
            original.array_record(name).unwrap().digest,
            again.array_record(name).unwrap().digest,
            "{name}: the forecast moved"
        );
    }
}
