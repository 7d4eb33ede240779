//! What a field model is: the [`FieldModel`] trait that training, fine-tuning and evaluation are
//! written against, and the helpers its implementations share.
//!
//! A model is its *layout* (sizes and constants, serialised in the model's header), a shared
//! network and per-sequence latent codes (both burn modules, serialised as burn records), and
//! the operators it renders with (built from the layout for each fit, never serialised). The
//! implementations are [`crate::paper::PaperLayout`] (`model = "paper"`) and
//! [`crate::physics::PhysicsLayout`] (`model = "default"`); [`crate::registry`] maps the name
//! to the type. See the crate's `## Design` section for why the loops are generic.

use burn::module::Module;
use burn::prelude::*;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use ndarray::Array3;
use rand_chacha::ChaCha8Rng;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::problem::Problem;
use crate::{FieldError, FinetuneConfig, ModelKind, Sequence, TrainConfig, TrainingSet};

/// The device the crate computes on: burn's Flex CPU backend with autodiff (or CUDA device 0
/// with the `cuda` feature and `SDT_FIELD_DEVICE=cuda`).
pub fn device() -> Device {
    #[cfg(feature = "cuda")]
    if std::env::var("SDT_FIELD_DEVICE").is_ok_and(|v| v == "cuda") {
        return Device::cuda(0).autodiff();
    }
    Device::flex().autodiff()
}

/// An inclusion of the default model: a ball whose density replaces the fluid's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Inclusion {
    /// Centre `[x, y, z]` (domain units).
    pub centre: [f64; 3],
    /// Radius (domain units).
    pub radius: f64,
    /// Attenuation inside.
    pub density: f64,
}

/// Batch size and learning rates of a model's optimisation (from its section of the training
/// configuration; fine-tuning uses the same batch and, by default, the latent rate).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Schedule {
    pub batch: usize,
    pub lr_network: f64,
    pub lr_latent: f64,
}

/// What a loss is computed with: the model's training configuration (its loss weights and its
/// own section), the `|z|²/2` penalty of fine-tuning (0 in training) and the batch size.
///
/// `row_share` is the share of all latent rows that the latents handed to the loss hold: 1,
/// except in row-sparse training, where they are the batch's rows only and a penalty that is a
/// mean over every row is scaled by it (so each row's gradient is what it would be in the
/// mean over all of them).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Objective<'a> {
    pub config: &'a TrainConfig,
    pub latent_penalty: f64,
    pub batch: usize,
    pub row_share: f64,
}

/// The loss of one batch and its data term (mean squared error of the normalised projections,
/// reported as PSNR).
pub(crate) struct Loss {
    pub total: Tensor<1>,
    pub mse: Tensor<1>,
}

/// Network and latent codes of a model.
#[derive(Debug, Clone)]
pub(crate) struct Weights<M: FieldModel> {
    pub net: M::Net,
    pub latents: M::Latents,
}

/// Iterations of a fine-tuning that leaves them to the model (`iterations = 0`), unless the
/// model says otherwise ([`crate::fit_iterations`]).
pub const FINETUNE_ITERATIONS: usize = 300;

/// A field model: everything training, fine-tuning and evaluation need to know of one.
///
/// Implemented by a model's layout. Every method is deterministic given its inputs (random
/// choices come from the `rng` it is handed), so that the same configuration and seed give the
/// same bytes. Hooks with a default (`finetune_layout`, `stored_latents`, `detect_at`,
/// `detect`, `inclusions`) are for models with parts that only some fits may use.
#[allow(clippy::too_many_arguments)]
pub(crate) trait FieldModel:
    Clone + PartialEq + std::fmt::Debug + Serialize + DeserializeOwned + Send + Sync + 'static
{
    /// The configuration name (`model = "…"`), also the tag of the serialised layout.
    const KIND: ModelKind;
    /// The shared network (frozen at fine-tuning).
    type Net: Module + Sync;
    /// The latent codes, one row per sequence.
    type Latents: Module + Sync;
    /// Operators and caches built from the layout for a fit or an evaluation.
    type Ops: Send + Sync;

    /// The layout for training on `set` under `cfg`; `peak` is the largest usable projection.
    fn new(cfg: &TrainConfig, set: &TrainingSet, peak: f64) -> Self;

    /// Batch size and learning rates under the training configuration `cfg`.
    fn schedule(cfg: &TrainConfig) -> Schedule;

    /// Whether training under `cfg` steps only the latent rows of each batch's sequences
    /// (row-sparse Adam, [`crate::rows`]). A model that says so draws its batches as frames:
    /// `pick(problem.frames(), batch)` first thing from the iteration's `rng`, and its losses
    /// honour [`Objective::row_share`].
    fn row_sparse(_cfg: &TrainConfig) -> bool {
        false
    }

    /// Fresh weights for `rows` latent rows (network first, then latents, from one `rng`).
    fn init(&self, rows: usize, rng: &mut ChaCha8Rng, device: &Device) -> Weights<Self>;

    /// The operators of this layout.
    fn bind(&self) -> Self::Ops;

    /// The loss of one batch of `problem` (at most `objective.batch` items, drawn from `rng`,
    /// which is seeded by the fit's seed and the iteration).
    ///
    /// # Errors
    /// Data the operators cannot be built for.
    fn loss(
        &self,
        ops: &Self::Ops,
        weights: &Weights<Self>,
        problem: &Problem,
        objective: &Objective,
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Result<Loss, FieldError>;

    /// Views `views` of frame `frame` of `seq` rendered with latent row `latent`,
    /// `[views, nv, nu]` in projection units.
    ///
    /// # Errors
    /// Data the operators cannot be built for.
    fn render_views(
        &self,
        ops: &Self::Ops,
        weights: &Weights<Self>,
        seq: &Sequence,
        latent: usize,
        frame: usize,
        views: &[usize],
        device: &Device,
    ) -> Result<Array3<f32>, FieldError>;

    /// The volume `[z, y, x]` (attenuation) of latent row `latent` at frame `frame` of a
    /// sequence with frame times `times`.
    ///
    /// # Errors
    /// A tensor that cannot be read back.
    fn volume(
        &self,
        ops: &Self::Ops,
        weights: &Weights<Self>,
        latent: usize,
        times: &[f64],
        frame: usize,
        device: &Device,
    ) -> Result<Array3<f32>, FieldError>;

    /// Row `row` of `latents`, as a one-row latent module.
    fn latent_row(&self, latents: &Self::Latents, row: usize) -> Self::Latents;

    /// The one-row latents a new sequence's fit starts from (e.g. the mean of the training
    /// rows); also the module fitted latents are loaded into.
    fn fit_start(&self, training: &Self::Latents) -> Self::Latents;

    /// The layout and starting latents a fine-tuning of `seq` on `views` (per frame) runs with:
    /// a model may leave out parts that these views cannot determine.
    ///
    /// # Errors
    /// A start the model cannot compute for these data.
    fn finetune_layout(
        &self,
        _cfg: &FinetuneConfig,
        _net: &Self::Net,
        _seq: &Sequence,
        _views: &[Vec<usize>],
        start: Self::Latents,
    ) -> Result<(Self, Self::Latents), FieldError> {
        Ok((self.clone(), start))
    }

    /// Iterations of a fine-tuning whose configuration leaves them to the model
    /// (`iterations = 0`): [`FINETUNE_ITERATIONS`] unless a model says otherwise.
    fn fit_iterations(&self) -> usize {
        FINETUNE_ITERATIONS
    }

    /// The latents' learning rate of a fine-tuning under `fitted` (from
    /// [`FieldModel::finetune_layout`]) when its configuration leaves the rate to the model
    /// (`lr = 0`): the training rate `schedule.lr_latent` unless a model says otherwise.
    fn finetune_lr(&self, _fitted: &Self, schedule: &Schedule) -> f64 {
        schedule.lr_latent
    }

    /// Latent parameters of a fine-tuning under `cfg` and `fitted` at rate `lr` that step at a
    /// multiple of it, with their factors (none unless a model says otherwise).
    fn finetune_rate_factors(
        &self,
        _cfg: &FinetuneConfig,
        _fitted: &Self,
        _net: &Self::Net,
        _latents: &Self::Latents,
        _lr: f64,
    ) -> Result<Vec<(burn::module::ParamId, f64)>, FieldError> {
        Ok(vec![])
    }

    /// Latents fitted under `fitted` (from [`FieldModel::finetune_layout`]) in this layout's
    /// shapes, as stored in a fine-tuning result.
    fn stored_latents(&self, _fitted: &Self, latents: Self::Latents) -> Self::Latents {
        latents
    }

    /// The module a fit's stored latents (a record of `record_tensors` tensors, from
    /// [`FieldModel::stored_latents`]) are loaded into, from the [`FieldModel::fit_start`]
    /// latents `start`: those unless a fit may store parts that the start has not.
    fn fitted_skeleton(&self, start: Self::Latents, _record_tensors: usize) -> Self::Latents {
        start
    }

    /// The iteration (of `iterations`) at which [`FieldModel::detect`] runs, if ever.
    fn detect_at(&self, _iterations: usize) -> Option<usize> {
        None
    }

    /// Place parts of the latents from the misfit of the current weights (once per fit).
    ///
    /// # Errors
    /// As [`FieldModel::render_views`].
    fn detect(
        &self,
        _ops: &Self::Ops,
        weights: Weights<Self>,
        _problem: &Problem,
        _device: &Device,
    ) -> Result<Weights<Self>, FieldError> {
        Ok(weights)
    }

    /// The last step of a fine-tuning under `cfg`, after its iterations, with this layout's
    /// `ops`: a model may solve for part of its latents in closed form, the rest held (nothing
    /// unless a model says otherwise). `seq` is fitted on `views` (per frame). Returns the
    /// weights and what its closing solves did per frame (nothing without them).
    ///
    /// # Errors
    /// As [`FieldModel::render_views`].
    fn finish_fit(
        &self,
        _cfg: &FinetuneConfig,
        _ops: &Self::Ops,
        weights: Weights<Self>,
        _seq: &Sequence,
        _views: &[Vec<usize>],
        _device: &Device,
    ) -> Result<(Weights<Self>, crate::FitSolves), FieldError> {
        Ok((weights, crate::FitSolves::default()))
    }

    /// The inclusions switched on in one-row latents.
    fn inclusions(&self, _latents: &Self::Latents) -> Vec<Inclusion> {
        vec![]
    }
}

/// A trainable parameter with a fixed id, so that records (and thus artifacts) are bit-identical
/// across runs (burn's default ids are random).
pub(crate) fn param<const D: usize>(t: Tensor<D>, id: u64) -> burn::module::Param<Tensor<D>> {
    let mut p = burn::module::Param::from_tensor(t);
    p.id = burn::module::ParamId::from(id);
    p
}

/// The burn record of a module, as bytes.
pub(crate) fn record_bytes<M: Module>(m: M) -> Result<Vec<u8>, FieldError> {
    Ok(record_buffer(m)?.to_vec())
}

/// The burn record of a module, in burn's own buffer (no copy into a `Vec`).
pub(crate) fn record_buffer<M: Module>(m: M) -> Result<Bytes, FieldError> {
    m.into_record()
        .into_bytes()
        .map_err(|e| FieldError::Checkpoint(e.to_string()))
}

/// The burn record `bytes`, decoded.
pub(crate) fn module_record(bytes: &[u8]) -> Result<ModuleRecord, FieldError> {
    ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes.to_vec()))
        .map_err(|e| FieldError::Checkpoint(e.to_string()))
}

/// `m` with the record `rec` loaded.
pub(crate) fn load_record<M: Module>(m: M, rec: ModuleRecord) -> Result<M, FieldError> {
    m.try_load_record(rec)
        .map_err(|e| FieldError::Checkpoint(e.to_string()))
}

/// `m` with the record `bytes` loaded.
pub(crate) fn load_module<M: Module>(m: M, bytes: &[u8]) -> Result<M, FieldError> {
    load_record(m, module_record(bytes)?)
}

/// A tensor's values on the host.
pub(crate) fn to_vec<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, FieldError> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .map_err(|e| FieldError::Data(format!("{e:?}")))
}
