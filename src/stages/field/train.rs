//! `train`: the field and one latent code per training sequence, from the split's training views.

use std::collections::BTreeMap;

use sdt_field::{TrainConfig, TrainProgress, TrainingSet};

use super::{
    by_sequence_id, field_error, lookup, param_error, read_usable_views, role, source, to_json,
};
use crate::schema;
use crate::schema::model::ModelAttrs;
use crate::schema::split::{Group, Split};
use crate::stage::{Arity, ArtifactType, InputSlot, ParamError, Stage, StageContext, StageError};

/// The `train` kind.
pub struct Train;

/// The loss history kept in the scratch directory beside the checkpoint, so that a resumed
/// training publishes the history of the whole run.
const HISTORY: &str = "history.json";

/// Iteration → (loss, PSNR) of each progress report.
type History = BTreeMap<usize, (f64, f64)>;

impl Stage for Train {
    type Config = TrainConfig;
    const KIND: &'static str = "train";
    const OUTPUTS: &'static [ArtifactType] = &[schema::model::TYPE];
    /// 2: the displacement, the static and smoothed residual, time nodes only where views are, an
    /// inclusion edge that follows non-cubic voxels.
    /// 3: `lr_decay` defaults to 0.1 (was 1).
    /// 4: the default model's residual is upsampled to voxels once per frame instead of once per
    /// view (the same field, gradients summed in another order: not the same bytes); the paper
    /// model's outputs are unchanged, and it keeps version 3 ([`Stage::version_of`]).
    /// 5: the default model's residual and inclusion voxels are summed before one projection per
    /// view (the same field; not the same bytes when an inclusion is on).
    /// 6: the default model projects a frame's voxels once for all its views (one multi-view
    /// projector, the views' adjoints summed inside it: not the same bytes).
    /// 7: the default model's time nodes over relative time (`physics.time_axis`) and its
    /// latents stepped row by row (`physics.latent_updates`), both new defaults.
    const VERSION: u32 = 7;
    const SEEDED: bool = true;
    const METRICS: bool = true;
    const SUMMARY: &'static str = "trains a 4D field (network + one latent code per sequence) from the split's training views";

    fn inputs(&self) -> &'static [InputSlot] {
        &[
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
                doc: "the split: training sequences and their training views (role 1)",
            },
        ]
    }

    fn outputs(&self) -> &'static [&'static str] {
        &["iteration", "loss", "psnr"]
    }

    fn version_of(&self, c: &TrainConfig) -> u32 {
        match c.model {
            sdt_field::ModelKind::Default => Self::VERSION,
            sdt_field::ModelKind::Paper => 3,
        }
    }

    fn validate(&self, c: &TrainConfig) -> Result<(), ParamError> {
        c.validate().map_err(|e| param_error(&e))
    }

    fn run(&self, c: &TrainConfig, ctx: &mut StageContext<'_>) -> Result<(), StageError> {
        let split = Split::read(ctx.input("split")?)?;
        let projections = by_sequence_id("projections", ctx.inputs("projections"))?;
        let mut sequences = Vec::new();
        let mut sources = Vec::new();
        for s in split.indices(Group::Training) {
            let e = &split.sequences()[s];
            let b = lookup("projections", &projections, e, &split)?;
            // Training reads only its views: the others' images are not read or held.
            sequences.push(read_usable_views(b, &e.id, split.mask(s, &[role::TRAIN]))?);
            sources.push(source(&e.id, b));
        }
        if sequences.is_empty() {
            return Err(StageError::failed(format!(
                "input `split`: split `{}` holds out every sequence, which leaves nothing to train \
                 on: bind a split that keeps at least one sequence for training",
                split.node
            )));
        }
        let set = TrainingSet { sequences };
        let cfg = TrainConfig {
            seed: ctx.seed ^ c.seed,
            ..c.clone()
        };
        let scratch = ctx.scratch_dir()?.to_path_buf();
        let mut history: History = std::fs::read(scratch.join(HISTORY))
            .ok()
            .and_then(|b| serde_json::from_slice(&b).ok())
            .unwrap_or_default();
        let mut write_error = None;
        let model = {
            let ctx = &*ctx;
            let mut report = |p: &TrainProgress| {
                history.insert(p.iteration, (p.loss, p.psnr));
                let bytes = serde_json::to_vec(&history).unwrap_or_default();
                if let Err(e) = super::write_atomic(&scratch, HISTORY, &bytes) {
                    write_error.get_or_insert(e);
                }
                ctx.progress(
                    p.iteration as f64 / p.iterations as f64,
                    &format!(
                        "iter {}/{} loss {:.4e} psnr {:.2} dB eta {:.0} s",
                        p.iteration, p.iterations, p.loss, p.psnr, p.eta_s
                    ),
                );
            };
            sdt_field::train_with(&cfg, &set, Some(&scratch), &mut report, &|| {
                ctx.is_cancelled()
            })
            .map_err(|e| field_error("training failed", e))?
        };
        // The training views are not needed to write the model: give their memory back first.
        drop(set);
        if let Some(e) = write_error {
            return Err(e);
        }
        let bytes = model
            .to_bytes()
            .map_err(|e| field_error("serialising the model", e))?;
        let last = history
            .values()
            .next_back()
            .copied()
            .unwrap_or((f64::NAN, f64::NAN));
        let recorded = schema::model::History {
            iteration: history.keys().map(|&i| i as u32).collect(),
            loss: history.values().map(|v| v.0).collect(),
            psnr: history.values().map(|v| v.1).collect(),
        };
        let attrs = ModelAttrs {
            model: to_json("model", &cfg.model)?
                .as_str()
                .unwrap_or_default()
                .to_string(),
            layout: model.layout_json(),
            sequence_ids: model.sequence_ids.clone(),
            sequences: sources,
            peak: model.peak,
            iterations: model.iteration,
            seed: cfg.seed,
            train_config: to_json("train_config", &cfg)?,
            metrics: serde_json::json!({ "loss": last.0, "train_psnr": last.1 }),
        };
        schema::model::write(ctx.output, &bytes, &recorded, &attrs)?;
        Ok(())
    }
}
