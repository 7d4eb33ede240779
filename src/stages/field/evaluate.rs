//! `evaluate`: held-out views, volumes against the ground truth, regions, the angular table and
//! the classical baselines, for every held-out (or validation) sequence that `finetune` fitted,
//! and optionally every training sequence. The ground truth (`truth`) and the baselines
//! (`baseline`) are precomputed nodes, one per sequence, bound here; nothing is rebuilt.

use ndarray::{Array4, Axis, s};
use sdt_field::{
    BaselineMetrics, BaselineVolumes, CaseMetrics, EvalCase, EvaluateConfig, EvaluationMetrics,
    FinetuneRecord, FinetuneResult, Region, Sequence, TrainedModel,
};
use serde_json::{Value as Json, json};

use super::finetune::read_model;
use super::{
    by_sequence_id, field_error, lookup, param_error, read_sequence, role, source, strip_timings,
    to_json,
};
use crate::artifact::{ArrayStream, ArtifactReader};
use crate::schema;
use crate::schema::ArtifactRef;
use crate::schema::baseline::Baselines;
use crate::schema::evaluation::{CaseEntry, EvaluationAttrs};
use crate::schema::latents::Latents;
use crate::schema::split::{Group, Split};
use crate::schema::truth::Truth;
use crate::stage::{
    Arity, ArtifactType, BoundInput, InputSlot, ParamError, Stage, StageContext, StageError,
};

/// The `evaluate` kind.
pub struct Evaluate;

/// What is scored for one sequence.
struct Case {
    split_index: usize,
    group: Group,
    /// The fitted code (held-out and validation sequences; training ones use training's unless
    /// `refined` is bound).
    fit: Option<FinetuneResult>,
}

/// The fine-tuning results of a `finetune` artifact, checked to belong to `model`.
fn read_fits(
    slot: &str,
    ft: &ArtifactReader,
    model: &ArtifactReader,
) -> Result<Vec<FinetuneResult>, StageError> {
    let latents = Latents::open(ft)?;
    let of = &latents.attrs.model;
    if of.digest != model.digest() {
        return Err(StageError::failed(format!(
            "input `{slot}`: node `{}` fine-tuned model `{}` ({}), but `model` is `{}` ({}): bind \
             the model it was fitted with",
            ft.provenance().node,
            of.node,
            of.digest.short(),
            model.provenance().node,
            model.digest().short()
        )));
    }
    let p = latents.progression()?;
    latents
        .attrs
        .sequences
        .iter()
        .enumerate()
        .map(|(k, e)| {
            Ok(FinetuneResult {
                sequence_id: e.id.clone(),
                views: e.views.clone(),
                progression: (0..p.iteration.len())
                    .map(|j| FinetuneRecord {
                        iteration: p.iteration[j] as usize,
                        psnr: p.psnr[[k, j]],
                        ssim: p.ssim[[k, j]],
                        elapsed_s: 0.0,
                    })
                    .collect(),
                peak: e.peak.unwrap_or(f64::NAN),
                latents: latents.code(e)?,
                elapsed_s: 0.0,
                residual_solve: e.residual_solve.clone(),
                profile_solve: e.profile_solve.clone(),
            })
        })
        .collect()
}

/// The ground-truth attenuation volumes `[t, z, y, x]` of `seq` from its `truth` artifact, and
/// the regions of its embedded spheres.
pub(crate) fn read_truth(
    b: &BoundInput,
    seq: &Sequence,
) -> Result<(Array4<f32>, Vec<Region>), StageError> {
    let truth = Truth::open(&b.artifact)?;
    let a = &truth.attrs;
    if a.grid != seq.grid {
        return Err(StageError::failed(format!(
            "input `truth`: node `{}` has grid {:?}, but the projections of `{}` were made on {:?}: \
             bind the truth of the volumes the projections were made from",
            b.node, a.grid, seq.id, seq.grid
        )));
    }
    let volume = truth.volume()?;
    if volume.dim().0 != seq.num_frames() {
        return Err(StageError::failed(format!(
            "truth {} has {} frames, the projections of `{}` {}",
            b.node,
            volume.dim().0,
            seq.id,
            seq.num_frames()
        )));
    }
    Ok((volume, a.spheres.clone()))
}

/// What `evaluate` takes from a `baseline` artifact.
struct BaselineInput {
    /// The reconstructions (empty when the scores are used and no figure needs them).
    volumes: Vec<BaselineVolumes>,
    /// The artifact's scores, when they were made as this evaluation would make them.
    scores: Vec<BaselineMetrics>,
    /// The views reconstructed from, per frame.
    views: Vec<Vec<usize>>,
}

/// The classical reconstructions of a `baseline` artifact, checked to come from `split` and to
/// be of a sequence of `group`: its scores when it scored them against `truth` with `c`'s
/// scoring parameters, else its volumes (to be scored here).
fn read_baselines(
    b: &BoundInput,
    split: &BoundInput,
    group: Group,
    c: &EvaluateConfig,
    truth: &BoundInput,
) -> Result<BaselineInput, StageError> {
    let bl = Baselines::open(&b.artifact)?;
    let a = &bl.attrs;
    if a.split.digest != split.artifact.digest() {
        return Err(StageError::failed(format!(
            "input `baselines`: baseline {} was made with split {} ({}), but this evaluation's split is {} ({}): bind the baselines of its split",
            b.node,
            a.split.node,
            a.split.digest.short(),
            split.node,
            split.artifact.digest().short()
        )));
    }
    if a.group != group {
        return Err(StageError::failed(format!(
            "input `baselines`: baseline {} reconstructed a {} sequence, but the split says {}",
            b.node,
            a.group.name(),
            group.name()
        )));
    }
    let usable = a.scoring.as_ref().is_some_and(|r| {
        r.angles_deg == c.angles_deg
            && r.max_views == c.max_views
            && r.region_scale == c.region_scale
            && r.truth.digest == truth.artifact.digest()
    });
    if !usable && !a.volumes {
        let how = a.scoring.as_ref().map_or_else(
            || "not scored".to_string(),
            |r| {
                format!(
                    "scored with angles_deg = {:?}, max_views = {}, region_scale = {} against truth {}",
                    r.angles_deg, r.max_views, r.region_scale, r.truth.node
                )
            },
        );
        return Err(StageError::bad_parameter(
            "max_views",
            format!(
                "input `baselines`: baseline {} kept its scores only (`volumes = false`), {how}; this evaluation scores with angles_deg = {:?}, max_views = {}, region_scale = {} against truth {}: set that baseline's `scoring` to these, or its `volumes = true`",
                b.node, c.angles_deg, c.max_views, c.region_scale, truth.node
            ),
        ));
    }
    let scores = if usable {
        bl.scores()?.unwrap_or_default()
    } else {
        Vec::new()
    };
    let volumes = if a.volumes && (!usable || c.figures) {
        let r = bl.reconstruction()?;
        a.methods
            .iter()
            .enumerate()
            .map(|(k, &method)| BaselineVolumes {
                method,
                views: a.views.clone(),
                volumes: r.slice(s![k, .., .., .., ..]).to_owned(),
            })
            .collect()
    } else {
        Vec::new()
    };
    Ok(BaselineInput {
        volumes,
        scores,
        views: a.views.clone(),
    })
}

/// `"case3_slices_t0.svg"` for the crate's `"<id>_slices_t0.svg"`.
fn figure_name(k: usize, id: &str, name: &str) -> String {
    format!("case{k}{}", name.strip_prefix(id).unwrap_or(name))
}

/// The mean over frames `frames` of `values` (NaN when there are none).
fn mean_over(values: impl Fn(usize) -> f64, frames: &[usize]) -> f64 {
    frames.iter().map(|&t| values(t)).sum::<f64>() / frames.len() as f64
}

/// The numbers `sdt diff` shows for one case.
fn case_summary(m: &CaseMetrics, frames_of: &dyn Fn(u8) -> Vec<usize>, training: bool) -> Json {
    let mut baselines = serde_json::Map::new();
    for b in &m.baselines {
        let name = serde_json::to_value(b.method)
            .ok()
            .and_then(|v| v.as_str().map(String::from))
            .unwrap_or_default();
        baselines.insert(
            name,
            json!({
                "volume_psnr": b.volume.mean.psnr,
                "volume_ssim": b.volume.mean.ssim,
                "volume_psnr_box": b.volume.mean_box.psnr,
                "volume_ssim_box": b.volume.mean_box.ssim,
                "projection_psnr": b.volume.heldout_psnr,
            }),
        );
    }
    let mut out = json!({
        "projection_psnr": m.heldout.psnr,
        "projection_ssim": m.heldout.ssim,
        "fitted_psnr": m.fitted.psnr,
        "volume_psnr": m.volume.mean.psnr,
        "volume_ssim": m.volume.mean.ssim,
        "volume_psnr_box": m.volume.mean_box.psnr,
        "volume_ssim_box": m.volume.mean_box.ssim,
        // The frames with fitted views: the frames the baselines reconstruct, so the numbers
        // to set beside theirs (`volume_psnr` also averages frames no view saw).
        "volume_psnr_fitted": m.volume.fitted_frames.psnr,
        "volume_ssim_fitted": m.volume.fitted_frames.ssim,
        "region_psnr": m.volume.region_psnr,
        "region_psnr_fitted": m.volume.region_psnr_fitted,
        "angular": m.angular.iter().map(|a| json!({
            "angle_deg": a.angle_deg, "psnr": a.scores.psnr, "ssim": a.scores.ssim,
        })).collect::<Vec<_>>(),
        "baselines": baselines,
    });
    if training {
        let (tv, tt) = (frames_of(role::TEST_VIEW), frames_of(role::TEST_TIME));
        let held = |t: usize| m.heldout_per_frame[t].psnr;
        out["test_view_psnr"] = json!(mean_over(held, &tv));
        out["test_time_psnr"] = json!(mean_over(held, &tt));
        out["test_time_volume_psnr"] = json!(mean_over(|t| m.volume.psnr_per_frame[t], &tt));
    }
    // A training sequence has a fit's progression only when its codes were refined.
    if let Some(last) = m.finetune.last() {
        out["finetune_psnr"] = json!(last.psnr);
    }
    out
}

/// The mean of every numeric leaf over `items` (objects only; lists are left out).
fn mean_json(items: &[&Json]) -> Json {
    let objects: Vec<&serde_json::Map<String, Json>> =
        items.iter().filter_map(|v| v.as_object()).collect();
    if objects.is_empty() {
        let nums: Vec<f64> = items.iter().filter_map(|v| v.as_f64()).collect();
        return if nums.is_empty() {
            Json::Null
        } else {
            json!(nums.iter().sum::<f64>() / nums.len() as f64)
        };
    }
    let mut keys: Vec<&String> = objects.iter().flat_map(|o| o.keys()).collect();
    keys.sort();
    keys.dedup();
    let mut out = serde_json::Map::new();
    for k in keys {
        let vals: Vec<&Json> = objects.iter().filter_map(|o| o.get(k)).collect();
        if vals.iter().any(|v| v.is_array()) {
            continue;
        }
        let m = mean_json(&vals);
        if !m.is_null() {
            out.insert(k.clone(), m);
        }
    }
    Json::Object(out)
}

impl Stage for Evaluate {
    type Config = EvaluateConfig;
    const KIND: &'static str = "evaluate";
    const OUTPUTS: &'static [ArtifactType] = &[schema::evaluation::TYPE];
    /// 4: the physics field of `train` version 2 (an inclusion's voxels are the 27-point average
    /// of its ball, as the lift's are); `volume_psnr_fitted` and `region_psnr_fitted` beside
    /// `volume_psnr` and `region_psnr`.
    const VERSION: u32 = 4;
    const METRICS: bool = true;
    const SUMMARY: &'static str =
        "scores the field on held-out views and ground-truth volumes, beside classical baselines";

    fn inputs(&self) -> &'static [InputSlot] {
        &[
            InputSlot {
                name: "model",
                arity: Arity::One,
                required: true,
                accepts: &[schema::model::TYPE],
                doc: "the trained field",
            },
            InputSlot {
                name: "finetune",
                arity: Arity::One,
                required: true,
                accepts: &[schema::latents::TYPE],
                doc: "the held-out (or validation) sequences' fitted latent codes (of this model)",
            },
            InputSlot {
                name: "refined",
                arity: Arity::One,
                required: false,
                accepts: &[schema::latents::TYPE],
                doc: "the training sequences' codes refined by a `finetune` with `sequences = \"training\"` (of this model): scored in place of the trained codes",
            },
            InputSlot {
                name: "split",
                arity: Arity::One,
                required: true,
                accepts: &[schema::split::TYPE],
                doc: "the split: which samples are scored (roles 5, 7, and 2 and 3)",
            },
            InputSlot {
                name: "projections",
                arity: Arity::Many,
                required: true,
                accepts: &[schema::projections::TYPE],
                doc: "every sequence's projections (`project[*]`), matched to the split by sequence id",
            },
            InputSlot {
                name: "truth",
                arity: Arity::Many,
                required: true,
                accepts: &[schema::truth::TYPE],
                doc: "every sequence's ground-truth volumes (`truth[*]`)",
            },
            InputSlot {
                name: "baselines",
                arity: Arity::Many,
                required: false,
                accepts: &[schema::baseline::TYPE],
                doc: "every sequence's classical reconstructions (`baseline[*]`), from the views its fit saw",
            },
            InputSlot {
                name: "inference",
                arity: Arity::One,
                required: false,
                accepts: &[schema::inference::TYPE],
                doc: "an `infer` node: its forecasts are scored beside the field on the held-out sequences (`physics_forecast`)",
            },
        ]
    }

    fn outputs(&self) -> &'static [&'static str] {
        &["reconstruction"]
    }

    fn validate(&self, c: &EvaluateConfig) -> Result<(), ParamError> {
        c.validate().map_err(|e| param_error(&e))
    }

    fn run(&self, c: &EvaluateConfig, ctx: &mut StageContext<'_>) -> Result<(), StageError> {
        let model_artifact = ctx.input("model")?;
        let model: TrainedModel = read_model(model_artifact)?;
        let finetune = &ctx.inputs("finetune")[0];
        let fits = read_fits("finetune", &finetune.artifact, model_artifact)?;
        let refined = ctx
            .inputs("refined")
            .first()
            .map(|b| read_fits("refined", &b.artifact, model_artifact).map(|f| (b.node.clone(), f)))
            .transpose()?;
        let split_input = &ctx.inputs("split")[0];
        let split = Split::read(&split_input.artifact)?;
        let projections = by_sequence_id("projections", ctx.inputs("projections"))?;
        let truths = by_sequence_id("truth", ctx.inputs("truth"))?;
        let baselines = by_sequence_id("baselines", ctx.inputs("baselines"))?;
        let with_baselines = !ctx.inputs("baselines").is_empty();
        let inference = ctx
            .inputs("inference")
            .first()
            .map(|b| schema::inference::Inference::open(&b.artifact))
            .transpose()?;

        let cases = cases(c, &split, &fits, &finetune.node, refined.as_ref())?;
        let n = cases.len();
        let mut metrics: Vec<CaseMetrics> = Vec::with_capacity(n);
        // The field's volumes, written case by case: [case, t, z, y, x].
        let mut recon: Option<(ArrayStream<f32>, [usize; 4])> = None;
        let mut figures: Vec<(String, Vec<u8>)> = Vec::new();
        let mut entries = Vec::with_capacity(n);
        let mut summaries: Vec<(Group, serde_json::Map<String, Json>)> = Group::ALL
            .iter()
            .map(|&g| (g, serde_json::Map::new()))
            .collect();
        for (k, case) in cases.iter().enumerate() {
            if ctx.is_cancelled() {
                return Err(StageError::Cancelled);
            }
            let e = &split.sequences()[case.split_index];
            ctx.progress(
                k as f64 / n as f64,
                &format!("evaluating {} ({}/{n})", e.id, k + 1),
            );
            let b = lookup("projections", &projections, e, &split)?;
            let mut seq = read_sequence(
                b,
                &e.id,
                split.mask(case.split_index, &[case.group.fit_role()]),
            )?;
            let tb = lookup("truth", &truths, e, &split)?;
            let (truth, regions) = read_truth(tb, &seq)?;
            seq.regions = regions;
            let (bl, bl_ref) = if with_baselines {
                let bb = lookup("baselines", &baselines, e, &split)?;
                (
                    Some(read_baselines(bb, split_input, case.group, c, tb)?),
                    Some(ArtifactRef::of(bb)),
                )
            } else {
                (None, None)
            };
            let fit = match &case.fit {
                Some(f) => f.clone(),
                None => sdt_field::training_latents(&model, &seq)
                    .map_err(|err| field_error(&format!("training latents of `{}`", e.id), err))?,
            };
            if let (Some(bl), Some(r)) = (&bl, &bl_ref)
                && !bl.scores.is_empty()
                && bl.views != fit.views
            {
                return Err(StageError::failed(format!(
                    "input `baselines`: baseline {} of `{}` was reconstructed from other views than the fit saw (frame 0: {:?} against {:?}): bind the baselines of the fit's views (`num_views`)",
                    r.node,
                    e.id,
                    bl.views.first(),
                    fit.views.first()
                )));
            }
            let heldout = split.views(case.split_index, case.group.scored_roles());
            let ev = sdt_field::evaluate(
                c,
                &model,
                &[EvalCase {
                    sequence: &seq,
                    truth: truth.view(),
                    fit: &fit,
                    heldout: Some(&heldout),
                    baselines: bl.as_ref().map_or(&[], |b| b.volumes.as_slice()),
                    baseline_scores: bl.as_ref().map_or(&[], |b| b.scores.as_slice()),
                }],
            )
            .map_err(|err| field_error(&format!("evaluating `{}`", e.id), err))?;
            let m = ev
                .metrics
                .cases
                .into_iter()
                .next()
                .expect("one case, one result");
            let vols = &ev.outputs[0].volumes;
            let (nt, nz, ny, nx) = vols.dim();
            if recon.is_none() {
                recon = Some((
                    schema::evaluation::reconstruction(ctx.output, [n, nt, nz, ny, nx])?,
                    [nt, nz, ny, nx],
                ));
            }
            let (stream, shape) = recon.as_mut().expect("started above");
            if *shape != [nt, nz, ny, nx] {
                return Err(StageError::failed(format!(
                    "sequence `{}` has volumes of shape {:?}, the first case {:?}: one evaluation needs one grid and frame count",
                    e.id,
                    vols.shape(),
                    shape
                )));
            }
            stream.push(vols.view().insert_axis(Axis(0)).into_dyn())?;
            let names: Vec<String> = ev
                .figures
                .iter()
                .map(|(name, _)| figure_name(k, &e.id, name))
                .collect();
            figures.extend(
                names
                    .iter()
                    .cloned()
                    .zip(ev.figures.into_iter().map(|f| f.1)),
            );
            let src = source(&e.id, b);
            entries.push(CaseEntry {
                id: src.id,
                node: src.node,
                digest: src.digest,
                role: case.group.name().to_string(),
                truth: ArtifactRef::of(tb),
                baseline: bl_ref,
                figures: names,
            });
            let frames_of = |r: u8| -> Vec<usize> {
                let mask = split.mask(case.split_index, &[r]);
                (0..mask.nrows())
                    .filter(|&t| mask.row(t).iter().any(|&x| x))
                    .collect()
            };
            let mut summary = case_summary(&m, &frames_of, case.group == Group::Training);
            if let Some(inf) = &inference
                && case.group == Group::HeldOut
                && let Some(f) = super::forecast::score(inf, &seq, &truth, &m)?
            {
                summary["physics_forecast"] = f;
            }
            if let Some((_, map)) = summaries.iter_mut().find(|(g, _)| *g == case.group) {
                map.insert(e.id.clone(), summary);
            }
            metrics.push(m);
        }
        ctx.progress(1.0, "writing the evaluation");
        let mut full = serde_json::to_value(EvaluationMetrics {
            model: model.config.model,
            cases: metrics,
        })
        .map_err(|e| StageError::failed(format!("evaluation metrics: {e}")))?;
        strip_timings(&mut full);
        let full = serde_json::to_vec_pretty(&full)
            .map_err(|e| StageError::failed(format!("evaluation metrics: {e}")))?;
        let (recon, _) = recon.expect("at least one case");
        recon.finish(ctx.output)?;
        let mut summary = serde_json::Map::new();
        for (g, m) in summaries {
            if m.is_empty() {
                continue;
            }
            let items: Vec<&Json> = m.values().collect();
            let mean = mean_json(&items);
            summary.insert(g.name().into(), json!({ "mean": mean, "sequences": m }));
        }
        let attrs = EvaluationAttrs {
            cases: entries,
            model: to_json("model", &model.config.model)?
                .as_str()
                .unwrap_or_default()
                .to_string(),
            evaluate_config: to_json("evaluate_config", c)?,
            metrics: Json::Object(summary),
        };
        schema::evaluation::write(ctx.output, &full, &figures, &attrs)?;
        Ok(())
    }
}

/// The cases: every held-out and every validation sequence that `finetune` fitted (a group
/// fitted in part is an error), then, with `training_sequences`, every training sequence (with
/// its codes from `refined`, the node and its fits, when bound).
fn cases(
    c: &EvaluateConfig,
    split: &Split,
    fits: &[FinetuneResult],
    finetune_node: &str,
    refined: Option<&(String, Vec<FinetuneResult>)>,
) -> Result<Vec<Case>, StageError> {
    let mut cases = Vec::new();
    for group in [Group::HeldOut, Group::Validation] {
        let members = split.indices(group);
        let fitted: Vec<(usize, &FinetuneResult)> = members
            .iter()
            .filter_map(|&s| {
                let id = &split.sequences()[s].id;
                fits.iter().find(|f| &f.sequence_id == id).map(|f| (s, f))
            })
            .collect();
        if fitted.is_empty() {
            continue;
        }
        if fitted.len() != members.len() {
            let missing: Vec<&str> = members
                .iter()
                .filter(|&&s| !fitted.iter().any(|(f, _)| *f == s))
                .map(|&s| split.sequences()[s].id.as_str())
                .collect();
            return Err(StageError::failed(format!(
                "input `finetune`: {finetune_node} fitted some {} sequences of split {} but not {missing:?}",
                group.name(),
                split.node
            )));
        }
        cases.extend(fitted.into_iter().map(|(s, f)| Case {
            split_index: s,
            group,
            fit: Some(f.clone()),
        }));
    }
    if cases.is_empty() {
        let ids: Vec<&str> = fits.iter().map(|f| f.sequence_id.as_str()).collect();
        return Err(StageError::failed(format!(
            "input `finetune`: {finetune_node} fitted {ids:?}, none of which split {} holds out (as test or validation sequences): bind the finetune of this split",
            split.node
        )));
    }
    if let Some((node, _)) = refined
        && !c.training_sequences
    {
        return Err(StageError::bad_parameter(
            "training_sequences",
            format!(
                "input `refined` ({node}) refines the training sequences, but `training_sequences = false` scores none: \
                 set `training_sequences = true` or unbind `refined`"
            ),
        ));
    }
    if c.training_sequences {
        for s in split.indices(Group::Training) {
            let id = &split.sequences()[s].id;
            let fit = match refined {
                None => None,
                Some((node, fits)) => Some(
                    fits.iter()
                        .find(|f| &f.sequence_id == id)
                        .cloned()
                        .ok_or_else(|| {
                            StageError::failed(format!(
                                "input `refined`: {node} did not refine training sequence `{id}` of split {}: \
                                 bind a `finetune` with `sequences = \"training\"` of this split",
                                split.node
                            ))
                        })?,
                ),
            };
            cases.push(Case {
                split_index: s,
                group: Group::Training,
                fit,
            });
        }
    }
    Ok(cases)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn means_skip_lists_and_missing_numbers() {
        let a = json!({ "p": 10.0, "b": { "fbp": { "v": 1.0 } }, "r": [1.0], "x": null });
        let b = json!({ "p": 20.0, "b": { "fbp": { "v": 3.0 }, "abel": { "v": 5.0 } }, "x": 2.0 });
        let m = mean_json(&[&a, &b]);
        assert_eq!(
            m,
            json!({ "p": 15.0, "b": { "fbp": { "v": 2.0 }, "abel": { "v": 5.0 } }, "x": 2.0 })
        );
    }

    #[test]
    fn figure_names_are_valid_file_names() {
        assert_eq!(
            figure_name(3, "params=1,variant=0", "params=1,variant=0_slices_t2.svg"),
            "case3_slices_t2.svg"
        );
    }
}
