//! `finetune`: the latent code of every held-out (test) sequence, of every validation sequence
//! (`sequences = "validation"`), or of every training sequence refined from its trained codes
//! (`sequences = "training"`), fitted to its fine-tuning (training) views with the network
//! frozen.

use ndarray::Array2;
use sdt_field::{FinetuneConfig, FinetuneRecord, FinetuneResult, FitSequences, TrainedModel};
use serde_json::json;

use super::{by_sequence_id, field_error, lookup, param_error, read_sequence, source, to_json};
use crate::artifact::ArtifactReader;
use crate::schema;
use crate::schema::latents::{FittedSequence, LatentsAttrs, ModelRef, Progression, latents_file};
use crate::schema::model::Model;
use crate::schema::split::{Group, Split};
use crate::stage::{Arity, ArtifactType, InputSlot, ParamError, Stage, StageContext, StageError};

/// The `finetune` kind.
pub struct Finetune;

/// Reads the model of a `train` artifact.
pub(super) fn read_model(a: &ArtifactReader) -> Result<TrainedModel, StageError> {
    TrainedModel::from_bytes(&Model::open(a)?.bytes()?).map_err(|e| {
        field_error(
            &format!("input {}: files/model.bin", a.provenance().node),
            e,
        )
    })
}

/// The split group `sequences` names.
pub(super) fn fit_group(sequences: FitSequences) -> Group {
    match sequences {
        FitSequences::Test => Group::HeldOut,
        FitSequences::Validation => Group::Validation,
        FitSequences::Training => Group::Training,
    }
}

impl Stage for Finetune {
    type Config = FinetuneConfig;
    const KIND: &'static str = "finetune";
    const OUTPUTS: &'static [ArtifactType] = &[schema::latents::TYPE];
    /// 2: the physics field of `train` version 2; `num_views` of the split's views spread
    /// through them (`sdt_field::spread_views`) instead of the first.
    /// 3: the default model's fits with a residual run at twice its training rate (`lr = 0`).
    /// 4: the default model's shape logits step so that the sharpened sigmoid's argument moves
    /// by at most `FINETUNE_SHAPE_STEP` an iteration.
    /// 5: the default model's fits correct its profile (`profile_weight`, `profile_rate`).
    /// 6: the default model's fits project their residual from its own grid and their
    /// inclusions from the box around them (`projection = "coarse"`).
    /// 7: the default model's fits at `iterations = 0` run `300·(n/64)²` iterations above 64³
    /// (1200 at 128³, where they ran `300·n/64`).
    /// 8: the default model's fits end with a closed-form solve of their profile correction
    /// (`profile_solve = 10`).
    /// 9: and then with a closed-form ridge solve of their residual latent (`residual_solve =
    /// 100`).
    /// 10: that solve weighs the pixels by their Poisson statistics (`residual_solve_poisson`),
    /// at `residual_solve = 30`.
    /// 11: and chooses its ridge per frame by the discrepancy principle where the detector
    /// noise is known (`residual_solve_discrepancy = 0.9`, from `residual_solve = 3` up).
    /// 12: under a prior correlated over 0.05 R (`residual_solve_smoothing`).
    /// 13: that solve stops once the discrepancy principle has its ridge (the misfits taken
    /// from the strongest ridge down as each system converges), and each converged system
    /// stops there (it ran on until the floor's had).
    /// 14: under a prior shaped by the fitted volume (`residual_solve_prior`: a relative term,
    /// a density fluctuation in proportion to the material, beside the uniform one).
    /// 15: with terms shared by a sequence's fitted frames, solved over all of them at once (a
    /// density fluctuation and a displacement fixed in space, `shared_relative = 2`,
    /// `shared_displacement = 10`; no per-frame relative term).
    /// 16: the closing profile solve chooses its ridge per frame by the discrepancy principle
    /// on the mean residual view where the noise is known (`profile_solve_discrepancy = 0.9`),
    /// with the mean view's odd part counted as 3D content (`profile_solve_mirror`).
    const VERSION: u32 = 16;
    const SEEDED: bool = true;
    const METRICS: bool = true;
    const SUMMARY: &'static str = "fits the latent codes of held-out (validation, or training) sequences to their fine-tuning (training) views, network frozen";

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
                name: "projections",
                arity: Arity::Many,
                required: true,
                accepts: &[schema::projections::TYPE],
                doc: "every sequence's projections (`project[*]`), matched to the split by sequence id",
            },
            InputSlot {
                name: "split",
                arity: Arity::One,
                required: true,
                accepts: &[schema::split::TYPE],
                doc: "the split: held-out (validation, training) sequences and their fine-tuning (training) views (role 4, 6, or 1)",
            },
        ]
    }

    fn outputs(&self) -> &'static [&'static str] {
        &["iteration", "psnr", "ssim"]
    }

    fn validate(&self, c: &FinetuneConfig) -> Result<(), ParamError> {
        c.validate().map_err(|e| param_error(&e))
    }

    fn run(&self, c: &FinetuneConfig, ctx: &mut StageContext<'_>) -> Result<(), StageError> {
        let model_input = ctx.inputs("model").first();
        let model_artifact = ctx.input("model")?;
        let model = read_model(model_artifact)?;
        let split = Split::read(ctx.input("split")?)?;
        let projections = by_sequence_id("projections", ctx.inputs("projections"))?;
        let group = fit_group(c.sequences);
        let (allowed, limit) = match group {
            Group::Training => (split.attrs.train_views.len(), "train_views"),
            _ => (split.attrs.finetune_views.len(), "finetune_views"),
        };
        if c.num_views > allowed {
            return Err(StageError::bad_parameter(
                "num_views",
                format!(
                    "num_views = {} asks for more views than the split (node `{}`) allows (`{limit}` = {allowed}): \
                     set `{limit} = {}` in the split, or `num_views <= {allowed}` here",
                    c.num_views, split.node, c.num_views
                ),
            ));
        }
        let held = split.indices(group);
        if held.is_empty() {
            return Err(StageError::failed(match group {
                Group::Training => format!(
                    "input `split`: split `{}` has no training sequence, which leaves nothing to refine",
                    split.node
                ),
                Group::Validation => format!(
                    "input `split`: split `{}` has no validation sequence, which leaves nothing to fine-tune: \
                     set `validation_sequences` or `validation` in the split",
                    split.node
                ),
                _ => format!(
                    "input `split`: split `{}` holds out no sequence, which leaves nothing to fine-tune: \
                     set `hold_out_sequences` or `hold_out` in the split",
                    split.node
                ),
            }));
        }
        let cfg = FinetuneConfig {
            seed: ctx.seed ^ c.seed,
            ..c.clone()
        };
        let iterations = sdt_field::fit_iterations(&cfg, &model)
            .map_err(|err| field_error("input `model`", err))?;
        let scratch = ctx.scratch_dir()?.to_path_buf();
        let n = held.len();
        let mut results: Vec<FinetuneResult> = Vec::with_capacity(n);
        let mut sources = Vec::with_capacity(n);
        for (k, &s) in held.iter().enumerate() {
            let e = &split.sequences()[s];
            let b = lookup("projections", &projections, e, &split)?;
            sources.push(source(&e.id, b));
            // A sequence finished before an interruption is not fitted again.
            let done = scratch.join(format!("done_{k}.json"));
            if let Some(r) = std::fs::read(&done)
                .ok()
                .and_then(|b| FinetuneResult::from_bytes(&b).ok())
                .filter(|r| r.sequence_id == e.id)
            {
                results.push(r);
                continue;
            }
            let usable = split.mask(s, &[group.fit_role()]);
            if !usable.iter().any(|&u| u) {
                return Err(StageError::failed(format!(
                    "split {}: {} sequence `{}` has no fine-tuning view (role {})",
                    split.node,
                    group.name(),
                    e.id,
                    group.fit_role()
                )));
            }
            let seq = read_sequence(b, &e.id, usable)?;
            let ctx_ref = &*ctx;
            let mut report = |r: &FinetuneRecord| {
                ctx_ref.progress(
                    (k as f64 + r.iteration as f64 / iterations as f64) / n as f64,
                    &format!(
                        "{} ({}/{n}): iter {}/{} psnr {:.2} dB ssim {:.3}",
                        e.id,
                        k + 1,
                        r.iteration,
                        iterations,
                        r.psnr,
                        r.ssim
                    ),
                );
            };
            let r = sdt_field::finetune_with(&cfg, &model, &seq, &mut report, &|| {
                ctx_ref.is_cancelled()
            })
            .map_err(|err| field_error(&format!("fine-tuning `{}`", e.id), err))?;
            let bytes = r
                .to_bytes()
                .map_err(|err| field_error("fine-tuning result", err))?;
            super::write_atomic(&scratch, &format!("done_{k}.json"), &bytes)?;
            results.push(r);
        }
        let records = results[0].progression.len();
        if results.iter().any(|r| r.progression.len() != records) {
            return Err(StageError::failed(
                "fine-tuning progressions of different lengths (a stale scratch directory?)",
            ));
        }
        let iteration: Vec<u32> = results[0]
            .progression
            .iter()
            .map(|r| r.iteration as u32)
            .collect();
        let progression = Progression {
            iteration,
            psnr: Array2::from_shape_fn((n, records), |(k, j)| results[k].progression[j].psnr),
            ssim: Array2::from_shape_fn((n, records), |(k, j)| results[k].progression[j].ssim),
        };
        let mut entries = Vec::with_capacity(n);
        let mut per_sequence = serde_json::Map::new();
        let (mut mp, mut ms, mut mg) = (0.0, 0.0, 0.0);
        for (k, r) in results.iter().enumerate() {
            let src = &sources[k];
            entries.push(FittedSequence {
                id: src.id.clone(),
                node: src.node.clone(),
                digest: src.digest,
                latents: latents_file(k),
                views: r.views.clone(),
                peak: Some(r.peak),
                residual_solve: r.residual_solve.clone(),
                profile_solve: r.profile_solve.clone(),
            });
            let first = r.progression[0];
            let last = *r
                .progression
                .last()
                .expect("iteration 0 is always recorded");
            per_sequence.insert(
                r.sequence_id.clone(),
                json!({
                    "initial_psnr": first.psnr,
                    "psnr": last.psnr,
                    "ssim": last.ssim,
                    "gain": last.psnr - first.psnr,
                }),
            );
            mp += last.psnr / n as f64;
            ms += last.ssim / n as f64;
            mg += (last.psnr - first.psnr) / n as f64;
        }
        let attrs = LatentsAttrs {
            sequences: entries,
            model: ModelRef {
                node: model_input.map(|b| b.node.clone()).unwrap_or_default(),
                digest: model_artifact.digest(),
            },
            seed: cfg.seed,
            finetune_config: to_json("finetune_config", &cfg)?,
            metrics: json!({
                "sequences": per_sequence,
                "mean": { "psnr": mp, "ssim": ms, "gain": mg },
            }),
        };
        let codes: Vec<Vec<u8>> = results.iter().map(|r| r.latents.clone()).collect();
        schema::latents::write(ctx.output, &codes, &progression, &attrs)?;
        Ok(())
    }
}
