//! `train`, `finetune`, `evaluate`: the 4D field of `sdt-field`, trained from the sparse views
//! of a split, fitted to held-out sequences from their fine-tuning views, and judged against the
//! ground-truth volumes.
//!
//! ```toml
//! [stages.train]
//! kind = "train"
//! inputs = { projections = "project[*]", split = "split" }
//! params = { model = "default", iterations = 300 }
//!
//! [stages.finetune]
//! kind = "finetune"
//! inputs = { model = "train", projections = "project[*]", split = "split" }
//! params = { iterations = 300, num_views = 1 }
//!
//! [stages.evaluate]
//! kind = "evaluate"
//! inputs = { model = "train", finetune = "finetune", split = "split", projections = "project[*]", truth = "truth[*]", baselines = "baseline[*]" }
//! params = { angles_deg = [0, 90, 180, 270, 360], max_views = 16 }
//! ```
//! `truth` and `baseline` (`src/stages/truth.rs`, `src/stages/baseline.rs`) make the ground
//! truth and the classical reconstructions once per sequence; `evaluate` reads them.
//!
//! The parameters are exactly those of [`sdt_field::TrainConfig`], [`sdt_field::FinetuneConfig`]
//! and [`sdt_field::EvaluateConfig`] (every key has a default; an unknown key is an error naming
//! it; out-of-range values are errors naming the parameter). They deserialise from the pipeline's
//! `params` tables:
//! ```
//! let t: toml::Table = toml::from_str(r#"
//! [stages.train]
//! kind = "train"
//! params = { model = "paper", iterations = 50, paper = { width = 32 } }
//! [stages.finetune]
//! kind = "finetune"
//! params = { iterations = 100, num_views = 1, latent_penalty = 1e-4, residual = "freeze", sequences = "validation" }
//! [stages.evaluate]
//! kind = "evaluate"
//! params = { max_views = 16, training_sequences = false }
//! "#).unwrap();
//! let params = |s: &str| t["stages"][s]["params"].clone();
//! let train: sdt_field::TrainConfig = params("train").try_into().unwrap();
//! assert_eq!((train.iterations, train.paper.width, train.paper.depth), (50, 32, 4));
//! let ft: sdt_field::FinetuneConfig = params("finetune").try_into().unwrap();
//! assert_eq!(ft.record_every, 10);
//! assert_eq!(ft.residual, sdt_field::ResidualMode::Freeze);
//! assert_eq!(ft.sequences, sdt_field::FitSequences::Validation);
//! let ev: sdt_field::EvaluateConfig = params("evaluate").try_into().unwrap();
//! assert!(!ev.training_sequences && ev.figures);
//! ```
//!
//! ## What each kind reads
//! All three match `project` artifacts to the split's `sequences` by the `sequence.id`
//! attribute; a sequence of the split with no bound `project` artifact is an error naming it.
//! Projections recorded as intensities (`output = "intensity"`) are turned back into line
//! integrals, `−ln(max(I, 10⁻⁶))` (with Poisson noise `−ln(max(N, 1)/I0)` of the photon counts
//! `N`), because the field models attenuation.
//! - `train` fits the network and one latent code per training sequence (group `training` of
//!   the split: neither held out nor validation) to its `train` samples (role 1), and reads
//!   nothing else of any sequence.
//! - `finetune` fits, network frozen, one latent code per test sequence (group `held_out`), or
//!   with `sequences = "validation"` per validation sequence, to `num_views` of its
//!   fine-tuning views (role 4, or 6; spread evenly through them, `sdt_field::spread_views`) in every frame that has some, and reads nothing else.
//!   With `sequences = "training"` it refines each training sequence's code, starting from the
//!   code training learned for it (not the mean), on `num_views` of its training views (role 1,
//!   at most the split's `train_views`): training visits each frame a few dozen times, a fit
//!   hundreds.
//! - `evaluate` scores each sequence `finetune` fitted (its fine-tuned code) on its
//!   `test_sequence` samples (role 5) or `validation_test` samples (role 7), reported as group
//!   `held_out` or `validation`, and, with `training_sequences = true`, each training sequence
//!   (the code training learned, or its refined code from a `finetune` with
//!   `sequences = "training"` bound as `refined`) on its `test_view` and `test_time` samples
//!   (roles 2 and 3).
//!   Volumes are compared with the `truth` artifacts (attenuation `μ`, like the fields), the
//!   classical baselines are those of the `baseline` artifacts (checked to be reconstructed from
//!   the views the fit saw, with this split). Scores on views are against the recorded
//!   projections (noisy if `project` added noise). Perturbation regions are the truth's
//!   embedded spheres, of radius `region_scale ×` the sphere's.
//!
//! Tuning constants on validation sequences only: fine-tune with `sequences = "validation"` and
//! read the evaluation's `validation` group; fine-tune and evaluate the test sequences once.
//!
//! ## Seeds
//! `train` and `finetune` are seeded: their random choices (initialisation, batches, ray jitter)
//! are drawn from `node seed ^ seed`, the node seed mixed with the `seed` parameter (default 0),
//! as `project` and `split` do. The seed used is recorded in the `seed` attribute.
//!
//! ## Artifacts
//! **model** (`train`)
//!
//! | entry | type | meaning |
//! |---|---|---|
//! | `files/model.bin` | bytes | [`sdt_field::TrainedModel::to_bytes`]: a JSON header (configuration, layout, sequence ids), the network's and the latent codes' burn records |
//! | `iteration` | `uint32 [report]` | iterations done at each progress report (every `report_every`, and the last) |
//! | `loss`, `psnr` | `float64 [report]` | loss and PSNR (dB, peak = the training projection peak) of that iteration's batch |
//!
//! Attributes: `model` (`"default"` or `"paper"`), `layout` ([`sdt_field::TrainedModel::layout_json`]),
//! `sequence_ids` (latent-row order), `sequences` (`[{ id, node, digest }]`: the `project`
//! artifacts trained on), `peak`, `iterations`, `seed`, `train_config` (with the seed used),
//! `metrics` (`{ loss, train_psnr }` of the last batch).
//!
//! **latents** (`finetune`)
//!
//! | entry | type | meaning |
//! |---|---|---|
//! | `files/latents_K.bin` | bytes | the burn record of held-out sequence K's fitted latent code |
//! | `iteration` | `uint32 [record]` | iterations done at each point of the progression (0 = the mean training code) |
//! | `psnr`, `ssim` | `float64 [sequence, record]` | PSNR (dB) and SSIM of the fitted views; peak = their ground truth's max − min |
//!
//! Attributes: `sequences` (`[{ id, node, digest, latents, views, peak }]`: `views` per frame the
//! views fitted), `model` (`{ node, digest }` of the `train` artifact), `seed`,
//! `finetune_config`, `metrics` (`{ sequences: { ID: { initial_psnr, psnr, ssim, gain } }, mean:
//! { psnr, ssim, gain } }`).
//!
//! **evaluation** (`evaluate`)
//!
//! | entry | type | meaning |
//! |---|---|---|
//! | `reconstruction` | `float32 [sequence, t, z, y, x]` | the field's attenuation volumes, cases in `cases` order |
//! | `files/evaluation.json` | JSON | every number of [`sdt_field::EvaluationMetrics`] (wall times left out) |
//! | `files/caseK_*.svg` | SVG | case K: central slices (truth, field, error), every method, radiographs, fine-tuning progression, angular bars, volume scores |
//!
//! Attributes: `cases` (`[{ id, role, node, digest, truth, baseline, figures }]`, `role` the
//! group `"held_out"`, `"validation"` or `"training"`, `truth`/`baseline` the `{ node, digest }`
//! of the artifacts read), `model`, `evaluate_config`,
//! `metrics`: per group (`held_out`, `validation`, `training`) a `mean` and
//! per sequence `projection_psnr`/`projection_ssim` (held-out samples), `fitted_psnr`,
//! `volume_psnr`/`volume_ssim` (mean over frames, inside the support: the cylinder of radius R,
//! full height; peak = max − min of the ground truth), `volume_psnr_box`/`volume_ssim_box` (the
//! same over the whole box), `volume_psnr_fitted`/`volume_ssim_fitted` (the support scores over
//! the frames with fitted views only: the frames the baselines reconstruct, so these are the
//! numbers to set beside theirs), `region_psnr` (and `region_psnr_fitted`, over the fitted frames), the `angular` table and the `baselines`
//! (`volume_psnr`, `volume_ssim`, `volume_psnr_box`, `volume_ssim_box`, `projection_psnr` of
//! held-out views reprojected; `*_support` methods are constrained to the support), and for
//! training sequences `test_view_psnr` and `test_time_psnr`.
//!
//! ## Design
//! Artifacts hold no wall times (they would break bit-identical reruns): the timings of the
//! domain crate's reports are dropped; the provenance records the node's wall time. `train`
//! checkpoints into the node's scratch directory, with its loss history, so an interrupted or
//! cancelled training resumes where it stopped and publishes the same bytes as an uninterrupted
//! one; `finetune` keeps each finished sequence there.

mod evaluate;
mod finetune;
mod forecast;
mod train;

use std::collections::BTreeMap;
use std::path::Path;

use ndarray::Array2;
use sdt_field::{FieldError, Sequence};
use serde_json::Value as Json;

pub use evaluate::Evaluate;
pub(crate) use evaluate::read_truth;
pub use finetune::Finetune;
pub use train::Train;

use crate::Registry;
use crate::schema::model::SourceRecord;
use crate::schema::projections::Projections;
use crate::schema::split::{Split, SplitSequence};
use crate::stage::{BoundInput, ParamError, StageError};

/// Registers `train`, `finetune` and `evaluate` (`truth` and `baseline` are registered beside
/// them in [`crate::registry`]).
pub fn register(r: &mut Registry) {
    r.register(Train);
    r.register(Finetune);
    r.register(Evaluate);
}

/// Role codes of a split's `roles` array (`docs/artifacts.md`, "split").
pub use crate::schema::split::role;

/// A domain crate's parameter error, named as the pipeline file names it.
pub(crate) fn param_error(e: &sdt_field::ParamError) -> ParamError {
    ParamError::new(e.parameter.clone(), e.to_string())
}

/// A domain error as a stage error (cancellation stays cancellation; a parameter the domain crate
/// rejects is a bad parameter, named by its TOML key).
pub(crate) fn field_error(context: &str, e: FieldError) -> StageError {
    match e {
        FieldError::Cancelled { .. } => StageError::Cancelled,
        FieldError::Param(p) => StageError::bad_parameter(p.parameter.clone(), p.to_string()),
        e => StageError::failed(format!("{context}: {e}")),
    }
}

/// Writes `bytes` to `dir/name` atomically (a crash leaves the old or the new).
fn write_atomic(dir: &Path, name: &str, bytes: &[u8]) -> Result<(), StageError> {
    crate::cache::write_atomic(&dir.join(name), bytes).map_err(StageError::failed)
}

/// A value as JSON for an attribute.
pub(crate) fn to_json<T: serde::Serialize>(what: &str, v: &T) -> Result<Json, StageError> {
    serde_json::to_value(v).map_err(|e| StageError::failed(format!("{what}: {e}")))
}

/// Removes the wall times (`seconds`, `elapsed_s`) the domain crate reports from a JSON value:
/// an artifact's content must not depend on how fast it was computed.
fn strip_timings(v: &mut Json) {
    match v {
        Json::Object(m) => {
            m.remove("seconds");
            m.remove("elapsed_s");
            m.values_mut().for_each(strip_timings);
        }
        Json::Array(a) => a.iter_mut().for_each(strip_timings),
        _ => {}
    }
}

/// The artifacts of a `Many` slot by their `sequence.id` attribute (two with one id: an error).
pub(crate) fn by_sequence_id<'a>(
    slot: &str,
    inputs: &'a [BoundInput],
) -> Result<BTreeMap<String, &'a BoundInput>, StageError> {
    let mut out = BTreeMap::new();
    for b in inputs {
        let id = crate::schema::common::sequence_of(&b.artifact)?.id;
        if let Some(other) = out.insert(id.clone(), b) {
            return Err(StageError::failed(format!(
                "inputs {} and {} of `{slot}` are both sequence `{id}`; bind one artifact per sequence",
                other.node, b.node
            )));
        }
    }
    Ok(out)
}

/// The artifact of `slot` for split entry `e`.
pub(crate) fn lookup<'a>(
    slot: &str,
    map: &BTreeMap<String, &'a BoundInput>,
    e: &SplitSequence,
    split: &Split,
) -> Result<&'a BoundInput, StageError> {
    map.get(&e.id).copied().ok_or_else(|| {
        StageError::failed(format!(
            "input `{slot}`: split {} lists sequence `{}` (from {}), but no `{slot}` input is that sequence; bound: [{}]",
            split.node,
            e.id,
            e.node,
            map.keys().cloned().collect::<Vec<_>>().join(", ")
        ))
    })
}

/// A [`Sequence`] from a `project` artifact, with `usable` samples.
pub(crate) fn read_sequence(
    b: &BoundInput,
    id: &str,
    usable: Array2<bool>,
) -> Result<Sequence, StageError> {
    read_views(b, id, usable, None)
}

/// [`read_sequence`] restricted to the views `usable` marks in some frame, as
/// [`Sequence::with_usable_views_only`] would leave it, but reading only those views' images
/// (one frame at a time), never the others'.
pub(crate) fn read_usable_views(
    b: &BoundInput,
    id: &str,
    usable: Array2<bool>,
) -> Result<Sequence, StageError> {
    let keep = Sequence::views_in_use(&usable);
    let some = !keep.is_empty() && keep.len() < usable.ncols();
    read_views(b, id, usable, some.then_some(keep.as_slice()))
}

/// A sequence of `views` (all of them when `None`), its mask `usable` given over all views.
fn read_views(
    b: &BoundInput,
    id: &str,
    usable: Array2<bool>,
    views: Option<&[usize]>,
) -> Result<Sequence, StageError> {
    let p = Projections::open(&b.artifact)?;
    let [nt, nviews, _, _] = p.shape()?;
    let times = p.time()?;
    if usable.dim() != (nt, nviews) {
        return Err(StageError::failed(format!(
            "input `projections`: {} has {nt} frames × {nviews} views, but the split's roles for `{id}` are {} × {}: bind the projections the split was made from",
            b.node,
            usable.dim().0,
            usable.dim().1
        )));
    }
    let (projections, usable, geometry) = match views {
        None => (p.line_integrals()?, usable, p.attrs.geometry.clone()),
        Some(keep) => (
            p.line_integrals_of(keep)?,
            usable.select(ndarray::Axis(1), keep),
            sdt_field::restrict_views(&p.attrs.geometry, keep),
        ),
    };
    let a = p.attrs;
    let params = a.physical.ok_or_else(|| {
        StageError::failed(format!(
            "input {}: projections without physical parameters (attribute `physical`)",
            b.node
        ))
    })?;
    let seq = Sequence {
        id: id.to_string(),
        params,
        times,
        geometry,
        grid: a.grid,
        radius: a.radius,
        attenuation: a.attenuation,
        interface_height: a.interface_height,
        projections,
        usable,
        regions: a.regions,
        noise: sdt_field::Noise {
            model: a.project_params.noise,
            output: a.project_params.output,
        },
    };
    seq.validate()
        .map_err(|e| field_error(&format!("input {}", b.node), e))?;
    Ok(seq)
}

/// The `{ id, node, digest }` record of an input.
pub(crate) fn source(id: &str, b: &BoundInput) -> SourceRecord {
    SourceRecord::of(id, &b.node, &b.artifact)
}
