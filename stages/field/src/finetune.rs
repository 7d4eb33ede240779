//! `finetune`: a new sequence's latent codes fitted to its view(s) with the network frozen.

use std::time::Instant;

use burn::module::Module;
use serde::{Deserialize, Serialize};

use crate::fit::{OptimState, iteration_loss, step};
use crate::model::{
    FieldModel, Inclusion, Objective, Weights, device, load_record, module_record, record_bytes,
};
use crate::problem::{Problem, truth_views};
use crate::registry::{ModelFn, with_model};
use crate::{FieldError, FinetuneConfig, FitSequences, Sequence, TrainedModel};

/// One point of the fine-tuning progression.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FinetuneRecord {
    /// Iterations done.
    pub iteration: usize,
    /// Mean PSNR (dB) of the fitted views; peak = max − min of those views' ground truth.
    pub psnr: f64,
    /// Mean SSIM (Wang et al. 2004) of the fitted views, same peak.
    pub ssim: f64,
    /// Seconds since fine-tuning started.
    pub elapsed_s: f64,
}

/// The result of fine-tuning one sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FinetuneResult {
    /// The sequence.
    pub sequence_id: String,
    /// The views fitted, per frame.
    pub views: Vec<Vec<usize>>,
    /// PSNR/SSIM of the fitted views against iterations (iteration 0 = the initial codes).
    pub progression: Vec<FinetuneRecord>,
    /// Peak used for the progression's PSNR/SSIM.
    pub peak: f64,
    /// Burn record of the fitted latent codes (one latent row).
    pub latents: Vec<u8>,
    /// Total seconds.
    pub elapsed_s: f64,
    /// What the closing residual solve did, per fitted frame (empty without one).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub residual_solve: Vec<FrameSolve>,
    /// What the closing profile solve's discrepancy rule chose, per fitted frame (empty
    /// without it: `profile_solve_discrepancy = 0`, the fixed ridge).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub profile_solve: Vec<ProfileSolve>,
}

/// What a fit's closing profile solve chose in one frame under `profile_solve_discrepancy`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProfileSolve {
    /// The frame.
    pub frame: usize,
    /// The ridge taken, in `profile_solve`'s units (over the frame's views).
    pub ridge: f64,
    /// The mean residual view's noise-weighted misfit per pixel (`χ² / N`, against the noise
    /// a mean of the views keeps) before the solve.
    pub misfit_before: f64,
    /// The same after it, as the Abel inversion's own projection has it.
    pub misfit_after: f64,
    /// The misfit per pixel of the mean view's odd part about the axis (1/2 for noise
    /// alone), under `profile_solve_mirror` on a detector centred on the axis.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub misfit_odd: Option<f64>,
}

/// What a fit's closing solves did (the model's `finish_fit`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FitSolves {
    /// The residual solve's, per fitted frame.
    pub residual: Vec<FrameSolve>,
    /// The profile solve's discrepancy rule's, per fitted frame.
    pub profile: Vec<ProfileSolve>,
}

/// What a fit's closing residual solve (`residual_solve`) did in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrameSolve {
    /// The frame.
    pub frame: usize,
    /// The ridge taken (`residual_solve`'s units, over the frame's views), or `None` where the
    /// views' misfit was already under the discrepancy principle's goal (no solve).
    pub ridge: Option<f64>,
    /// The residual views' noise-weighted misfit per pixel (`χ² / N`) before the solve, where
    /// the detector noise is known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub misfit_before: Option<f64>,
    /// The same after it, as the solve's own projector of the residual grid has it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub misfit_after: Option<f64>,
    /// The products of the solve's normal matrix it took (its cost: each is a projection of
    /// the residual grid into the frame's views and back), where recorded. Under a prior with
    /// shared terms the solve is one for all the fitted frames, and every frame records its
    /// products (each a projection into every frame's views and back), its ridge, and its own
    /// misfits.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub products: Option<usize>,
}

impl FinetuneResult {
    /// JSON bytes (the engine's artifact).
    ///
    /// # Errors
    /// Never in practice; serde_json's error otherwise.
    pub fn to_bytes(&self) -> Result<Vec<u8>, FieldError> {
        serde_json::to_vec(self).map_err(|e| FieldError::Checkpoint(e.to_string()))
    }
    /// Parse [`FinetuneResult::to_bytes`].
    ///
    /// # Errors
    /// [`FieldError::Checkpoint`] on malformed bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, FieldError> {
        serde_json::from_slice(bytes).map_err(|e| FieldError::Checkpoint(e.to_string()))
    }
}

/// The network of `model` (frozen) with the fitted latents of `fit`.
pub(crate) fn fitted_weights<'a, M: FieldModel>(
    model: &'a TrainedModel,
    fit: &FinetuneResult,
) -> Result<(&'a M, Weights<M>), FieldError> {
    let t = model.trained::<M>()?;
    let record = module_record(&fit.latents)?;
    let start = t
        .model
        .fitted_skeleton(t.model.fit_start(&t.weights.latents), record.len());
    // Neither part tracks gradients: rendering and volumes for scores only, and a tracked leaf
    // would keep every forward pass's graph alive (the paper MLP's 4-view evaluation at 64³
    // ran out of 24 GB with the latents tracked).
    Ok((
        &t.model,
        Weights {
            net: t.weights.net.clone().no_grad(),
            latents: load_record(start, record)?.no_grad(),
        },
    ))
}

/// The latent row of training sequence `sequence` in `model`.
fn training_row(model: &TrainedModel, sequence: &Sequence) -> Result<usize, FieldError> {
    model
        .sequence_ids
        .iter()
        .position(|id| id == &sequence.id)
        .ok_or_else(|| {
            FieldError::Data(format!(
                "`{}` is not a training sequence of this model",
                sequence.id
            ))
        })
}

/// The latent codes that training learned for training sequence `index`, as a fine-tuning result
/// (empty progression), so that [`crate::evaluate`] can score training sequences at held-out
/// angles.
///
/// # Errors
/// An index out of range.
pub fn training_latents(
    model: &TrainedModel,
    sequence: &Sequence,
) -> Result<FinetuneResult, FieldError> {
    let index = training_row(model, sequence)?;
    struct Row<'a>(&'a TrainedModel, usize);
    impl ModelFn for Row<'_> {
        type Output = Result<Vec<u8>, FieldError>;
        fn call<M: FieldModel>(self) -> Self::Output {
            let t = self.0.trained::<M>()?;
            record_bytes(t.model.latent_row(&t.weights.latents, self.1))
        }
    }
    Ok(FinetuneResult {
        sequence_id: sequence.id.clone(),
        views: (0..sequence.num_frames())
            .map(|t| sequence.usable_views(t))
            .collect(),
        progression: vec![],
        peak: f64::NAN,
        latents: with_model(model.kind(), Row(model, index))?,
        elapsed_s: 0.0,
        residual_solve: vec![],
        profile_solve: vec![],
    })
}

/// The inclusions switched on in a fit of the default model (none for the paper model).
///
/// # Errors
/// [`FieldError::Checkpoint`] if the latents do not belong to this model.
pub fn fitted_inclusions(
    model: &TrainedModel,
    fit: &FinetuneResult,
) -> Result<Vec<Inclusion>, FieldError> {
    struct Inclusions<'a>(&'a TrainedModel, &'a FinetuneResult);
    impl ModelFn for Inclusions<'_> {
        type Output = Result<Vec<Inclusion>, FieldError>;
        fn call<M: FieldModel>(self) -> Self::Output {
            let (m, w) = fitted_weights::<M>(self.0, self.1)?;
            Ok(m.inclusions(&w.latents))
        }
    }
    with_model(model.kind(), Inclusions(model, fit))
}

/// Mean PSNR and SSIM of rendered against true views.
pub(crate) fn view_scores(
    truth: &ndarray::Array3<f32>,
    pred: &ndarray::Array3<f32>,
    peak: f64,
) -> Result<(f64, f64), FieldError> {
    let n = truth.dim().0;
    let (mut p, mut s) = (0.0, 0.0);
    for k in 0..n {
        let a = truth.index_axis(ndarray::Axis(0), k);
        let b = pred.index_axis(ndarray::Axis(0), k);
        p += sdt_metrics::psnr(a.into_dyn(), b.into_dyn(), peak)?;
        s += if a.dim().0 >= 11 && a.dim().1 >= 11 {
            sdt_metrics::ssim_2d(a, b, peak)?
        } else {
            f64::NAN
        };
    }
    Ok((p / n as f64, s / n as f64))
}

/// Fit the latent codes of `sequence` (network frozen) to `num_views` usable views of each of
/// its frames, spread through them ([`crate::spread_views`]) (see [`finetune_with`]; this one cannot be cancelled).
///
/// # Errors
/// Invalid configuration or data, or a non-finite loss.
pub fn finetune(
    cfg: &FinetuneConfig,
    model: &TrainedModel,
    sequence: &Sequence,
) -> Result<FinetuneResult, FieldError> {
    finetune_with(cfg, model, sequence, &mut |_| {}, &|| false)
}

/// [`finetune`], reporting every point of the progression to `progress` as it is recorded and
/// asking `cancelled` before every iteration.
///
/// # Errors
/// Invalid configuration or data, a non-finite loss, or [`FieldError::Cancelled`].
pub fn finetune_with(
    cfg: &FinetuneConfig,
    model: &TrainedModel,
    sequence: &Sequence,
    progress: &mut dyn FnMut(&FinetuneRecord),
    cancelled: &dyn Fn() -> bool,
) -> Result<FinetuneResult, FieldError> {
    cfg.validate()?;
    sequence.validate()?;
    with_model(
        model.kind(),
        Run {
            cfg,
            model,
            sequence,
            progress,
            cancelled,
        },
    )
}

/// The iterations of a fine-tuning under `cfg` of `model`: `cfg.iterations`, or the model's
/// own count when that is 0 (its default; see [`FinetuneConfig::iterations`]).
///
/// # Errors
/// A model that cannot be read.
pub fn fit_iterations(cfg: &FinetuneConfig, model: &TrainedModel) -> Result<usize, FieldError> {
    struct Count<'a>(&'a FinetuneConfig, &'a TrainedModel);
    impl ModelFn for Count<'_> {
        type Output = Result<usize, FieldError>;
        fn call<M: FieldModel>(self) -> Self::Output {
            Ok(resolved_iterations(self.0, &self.1.trained::<M>()?.model))
        }
    }
    with_model(model.kind(), Count(cfg, model))
}

fn resolved_iterations<M: FieldModel>(cfg: &FinetuneConfig, model: &M) -> usize {
    if cfg.iterations > 0 {
        cfg.iterations
    } else {
        model.fit_iterations()
    }
}

/// One fine-tuning, for a model type chosen by [`with_model`].
struct Run<'a> {
    cfg: &'a FinetuneConfig,
    model: &'a TrainedModel,
    sequence: &'a Sequence,
    progress: &'a mut dyn FnMut(&FinetuneRecord),
    cancelled: &'a dyn Fn() -> bool,
}

impl ModelFn for Run<'_> {
    type Output = Result<FinetuneResult, FieldError>;
    fn call<M: FieldModel>(self) -> Self::Output {
        run::<M>(self)
    }
}

fn run<M: FieldModel>(r: Run) -> Result<FinetuneResult, FieldError> {
    let Run {
        cfg,
        model,
        sequence,
        progress,
        cancelled,
    } = r;
    let trained = model.trained::<M>()?;
    let device = device();
    let views: Vec<Vec<usize>> = (0..sequence.num_frames())
        .map(|t| crate::spread_views(&sequence.usable_views(t), cfg.num_views))
        .collect();
    let problem = Problem {
        sequences: vec![sequence],
        views: vec![views.clone()],
        peak: model.peak,
    };
    let start = if cfg.sequences == FitSequences::Training {
        // A training sequence is refined from its own codes (inclusions placed in training
        // included), not from the mean a new sequence starts from.
        let row = training_row(model, sequence)?;
        trained.model.latent_row(&trained.weights.latents, row)
    } else {
        trained.model.fit_start(&trained.weights.latents)
    };
    let (layout, latents) =
        trained
            .model
            .finetune_layout(cfg, &trained.weights.net, sequence, &views, start)?;
    let mut weights = Weights::<M> {
        net: trained.weights.net.clone().no_grad(),
        latents,
    };
    let ops = layout.bind();
    let schedule = M::schedule(&model.config);
    let lr = if cfg.lr > 0.0 {
        cfg.lr
    } else {
        trained.model.finetune_lr(&layout, &schedule)
    };
    let factors =
        trained
            .model
            .finetune_rate_factors(cfg, &layout, &weights.net, &weights.latents, lr)?;
    let objective = Objective {
        config: &model.config,
        latent_penalty: cfg.latent_penalty,
        batch: if cfg.batch > 0 {
            cfg.batch
        } else {
            schedule.batch
        },
        row_share: 1.0,
    };
    let mut optim = OptimState::new();
    // The progression's peak: the data range of the fitted views' ground truth.
    let truth: Vec<ndarray::Array3<f32>> = (0..sequence.num_frames())
        .map(|t| truth_views(sequence, t, &views[t]))
        .collect();
    let (lo, hi) = truth
        .iter()
        .flat_map(|a| a.iter())
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    let peak = (f64::from(hi) - f64::from(lo)).max(f64::MIN_POSITIVE);
    let clock = Instant::now();
    let score = |w: &Weights<M>| -> Result<(f64, f64), FieldError> {
        let (mut p, mut s, mut n) = (0.0, 0.0, 0.0);
        for t in 0..sequence.num_frames() {
            if views[t].is_empty() {
                continue;
            }
            let pred = layout.render_views(&ops, w, sequence, 0, t, &views[t], &device)?;
            let (a, b) = view_scores(&truth[t], &pred, peak)?;
            p += a;
            s += b;
            n += 1.0;
        }
        Ok((p / n, s / n))
    };
    let mut progression = vec![];
    let mut solves = FitSolves::default();
    let (p0, s0) = score(&weights)?;
    progression.push(FinetuneRecord {
        iteration: 0,
        psnr: p0,
        ssim: s0,
        elapsed_s: 0.0,
    });
    progress(&progression[0]);
    let iterations = resolved_iterations(cfg, &trained.model);
    let detect_at = layout.detect_at(iterations);
    for it in 0..iterations {
        if cancelled() {
            return Err(FieldError::Cancelled { iteration: it });
        }
        if detect_at == Some(it) {
            weights = layout.detect(&ops, weights, &problem, &device)?;
        }
        let loss = iteration_loss(
            &layout, &ops, &weights, &problem, &objective, cfg.seed, it, &device,
        )?;
        let lv = f64::from(loss.total.clone().into_scalar::<f32>());
        if !lv.is_finite() {
            return Err(FieldError::NonFiniteLoss {
                iteration: it,
                loss: lv,
                last_good: 0,
            });
        }
        let decay = cfg.lr_decay.powf(it as f64 / iterations as f64);
        weights = step(
            weights,
            loss.total,
            &mut optim,
            0.0,
            lr * decay,
            true,
            &factors,
        );
        let done = it + 1;
        if done == iterations {
            let solved;
            (weights, solved) = layout.finish_fit(cfg, &ops, weights, sequence, &views, &device)?;
            solves = solved;
        }
        if done.is_multiple_of(cfg.record_every) || done == iterations {
            let (p, s) = score(&weights)?;
            let r = FinetuneRecord {
                iteration: done,
                psnr: p,
                ssim: s,
                elapsed_s: clock.elapsed().as_secs_f64(),
            };
            progress(&r);
            progression.push(r);
        }
    }
    let latents = record_bytes(trained.model.stored_latents(&layout, weights.latents))?;
    Ok(FinetuneResult {
        sequence_id: sequence.id.clone(),
        views,
        progression,
        peak,
        latents,
        elapsed_s: clock.elapsed().as_secs_f64(),
        residual_solve: solves.residual,
        profile_solve: solves.profile,
    })
}
