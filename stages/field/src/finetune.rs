//! `finetune`: a new sequence's latent codes fitted to its view(s) with the network frozen.

use std::time::Instant;

use burn::module::{Module, Param};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::fit::{
    Bound, LossWeights, Problem, detect_inclusions, iteration_loss, optimisers, render_views, step,
    truth_views,
};
use crate::model::{Layout, Weights, device, load_module, record_bytes};
use crate::paper::PaperLatents;
use crate::physics::PhysicsLatents;
use crate::{FieldError, FinetuneConfig, ResidualMode, Sequence, TrainedModel};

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

/// The mean of the training latent rows, as a one-row latent module (the fit's start).
fn mean_latents(weights: &Weights) -> Weights {
    fn mean_row<const D: usize>(p: &Param<Tensor<D>>) -> Param<Tensor<D>> {
        crate::model::param(p.val().mean_dim(0).detach(), p.id.val())
    }
    match weights {
        Weights::Paper(n, l) => Weights::Paper(
            n.clone().no_grad(),
            PaperLatents {
                shape: mean_row(&l.shape),
                appearance: mean_row(&l.appearance),
            },
        ),
        Weights::Default(n, l) => Weights::Default(
            n.clone().no_grad(),
            PhysicsLatents {
                shape: mean_row(&l.shape),
                appearance: mean_row(&l.appearance),
                residual: mean_row(&l.residual),
                // A new sequence's inclusions start off: detection places them.
                inclusion: crate::model::param(
                    l.inclusion.val().narrow(0, 0, 1).zeros_like().detach(),
                    l.inclusion.id.val(),
                ),
            },
        ),
    }
}

/// Whether fine-tuning `sequence` on `views` (per frame) fits the residual latent under `mode`.
pub fn fits_residual(mode: ResidualMode, sequence: &Sequence, views: &[Vec<usize>]) -> bool {
    match mode {
        ResidualMode::Fit => true,
        ResidualMode::Freeze => false,
        ResidualMode::Auto => views
            .iter()
            .filter(|v| !v.is_empty())
            .all(|v| crate::unique_directions(&sequence.geometry, v) >= 2),
    }
}

/// The layout and starting weights of a fit whose residual is held at zero: the residual
/// disabled in the layout (so its projections are never computed) and one zero cell per time
/// node in the latents.
fn without_residual(layout: &Layout, weights: Weights) -> (Layout, Weights) {
    match (layout, weights) {
        (Layout::Default(l), Weights::Default(n, lat)) => {
            let [rows, nodes, _] = lat.residual.val().dims();
            let zero = Tensor::<3>::zeros([rows, nodes, 1], &lat.residual.val().device());
            let off = lat.inclusion.val().zeros_like();
            let lat = PhysicsLatents {
                residual: crate::model::param(zero, lat.residual.id.val()),
                inclusion: crate::model::param(off, lat.inclusion.id.val()),
                ..lat
            };
            let l = crate::physics::PhysicsLayout {
                residual_cells: None,
                inclusions: 0,
                ..*l
            };
            (Layout::Default(l), Weights::Default(n, lat))
        }
        (layout, w) => (layout.clone(), w),
    }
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
    let index = model
        .sequence_ids
        .iter()
        .position(|id| id == &sequence.id)
        .ok_or_else(|| {
            FieldError::Data(format!(
                "`{}` is not a training sequence of this model",
                sequence.id
            ))
        })?;
    fn row<const D: usize>(p: &Param<Tensor<D>>, i: usize) -> Param<Tensor<D>> {
        crate::model::param(p.val().narrow(0, i, 1).detach(), p.id.val())
    }
    let latents = match &model.weights {
        Weights::Paper(_, l) => record_bytes(PaperLatents {
            shape: row(&l.shape, index),
            appearance: row(&l.appearance, index),
        })?,
        Weights::Default(_, l) => record_bytes(PhysicsLatents {
            shape: row(&l.shape, index),
            appearance: row(&l.appearance, index),
            residual: row(&l.residual, index),
            inclusion: row(&l.inclusion, index),
        })?,
    };
    Ok(FinetuneResult {
        sequence_id: sequence.id.clone(),
        views: (0..sequence.num_frames())
            .map(|t| sequence.usable_views(t))
            .collect(),
        progression: vec![],
        peak: f64::NAN,
        latents,
        elapsed_s: 0.0,
    })
}

/// The weights of `model` with the fitted latents of `fit` in place of the training latents.
///
/// # Errors
/// [`FieldError::Checkpoint`] if the latents do not belong to this model.
pub fn fitted_weights(model: &TrainedModel, fit: &FinetuneResult) -> Result<Weights, FieldError> {
    Ok(match (mean_latents(&model.weights), &model.layout) {
        (Weights::Paper(n, l), Layout::Paper(_)) => {
            Weights::Paper(n, load_module(l, &fit.latents)?)
        }
        (Weights::Default(n, l), Layout::Default(_)) => {
            Weights::Default(n, load_module(l, &fit.latents)?)
        }
        _ => {
            return Err(FieldError::Checkpoint(
                "latents of another model kind".into(),
            ));
        }
    })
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

/// The inclusions switched on in a fit of the default model (none for the paper model).
///
/// # Errors
/// [`FieldError::Checkpoint`] if the latents do not belong to this model.
pub fn fitted_inclusions(
    model: &TrainedModel,
    fit: &FinetuneResult,
) -> Result<Vec<Inclusion>, FieldError> {
    let (Layout::Default(layout), Weights::Default(_, lat)) =
        (&model.layout, fitted_weights(model, fit)?)
    else {
        return Ok(vec![]);
    };
    let (values, [_, k_max, cols]) = crate::physics::inclusion_values(&lat);
    Ok((0..k_max)
        .map(|k| &values[k * cols..(k + 1) * cols])
        .filter(|p| layout.inclusions > 0 && p[5] != 0.0)
        .map(|p| {
            let (centre, radius, density) = layout.inclusion_ball(p);
            Inclusion {
                centre,
                radius,
                density,
            }
        })
        .collect())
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

/// Fit the latent codes of `sequence` (network frozen) to the first `num_views` usable views of
/// each of its frames (see [`finetune_with`]; this one cannot be cancelled).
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
    let device = device();
    let views: Vec<Vec<usize>> = (0..sequence.num_frames())
        .map(|t| {
            sequence
                .usable_views(t)
                .into_iter()
                .take(cfg.num_views)
                .collect()
        })
        .collect();
    let problem = Problem {
        sequences: vec![sequence],
        views: vec![views.clone()],
        peak: model.peak,
    };
    let mut weights = mean_latents(&model.weights);
    let fit_residual =
        matches!(model.layout, Layout::Paper(_)) || fits_residual(cfg.residual, sequence, &views);
    let (layout, w) = if fit_residual {
        (model.layout.clone(), weights)
    } else {
        without_residual(&model.layout, weights)
    };
    weights = w;
    let bound = Bound::new(&layout);
    let tc = &model.config;
    let (batch, lr) = match &model.layout {
        Layout::Paper(_) => (tc.paper.images_per_batch, tc.paper.lr_latent),
        Layout::Default(_) => (tc.physics.frames_per_batch, tc.physics.lr_latent),
    };
    let lr = if cfg.lr > 0.0 { cfg.lr } else { lr };
    let lw = LossWeights {
        mse: tc.mse_weight,
        ssim: tc.ssim_weight,
        residual: tc.physics.residual_weight,
        latent: cfg.latent_penalty,
    };
    let (mut on, mut ol) = optimisers();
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
    let score = |w: &Weights| -> Result<(f64, f64), FieldError> {
        let (mut p, mut s, mut n) = (0.0, 0.0, 0.0);
        for t in 0..sequence.num_frames() {
            if views[t].is_empty() {
                continue;
            }
            let pred = render_views(&bound, w, sequence, 0, t, &views[t], &device)?;
            let (a, b) = view_scores(&truth[t], &pred, peak)?;
            p += a;
            s += b;
            n += 1.0;
        }
        Ok((p / n, s / n))
    };
    let mut progression = vec![];
    let (p0, s0) = score(&weights)?;
    progression.push(FinetuneRecord {
        iteration: 0,
        psnr: p0,
        ssim: s0,
        elapsed_s: 0.0,
    });
    progress(&progression[0]);
    // Inclusions are placed once the smooth latents have had a quarter of the iterations.
    let detect_at = match &layout {
        Layout::Default(l) if l.inclusions > 0 => Some(cfg.iterations / 4),
        _ => None,
    };
    for it in 0..cfg.iterations {
        if cancelled() {
            return Err(FieldError::Cancelled { iteration: it });
        }
        if detect_at == Some(it) {
            weights = detect_inclusions(&bound, weights, &problem, &device)?;
        }
        let (loss, _) =
            iteration_loss(&bound, &weights, &problem, batch, lw, cfg.seed, it, &device)?;
        let lv = f64::from(loss.clone().into_scalar::<f32>());
        if !lv.is_finite() {
            return Err(FieldError::NonFiniteLoss {
                iteration: it,
                loss: lv,
                last_good: 0,
            });
        }
        weights = step(weights, loss, &mut on, &mut ol, 0.0, lr, true);
        let done = it + 1;
        if done.is_multiple_of(cfg.record_every) || done == cfg.iterations {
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
    let latents = match weights {
        Weights::Paper(_, l) => record_bytes(l)?,
        Weights::Default(_, l) if !fit_residual => {
            // Back to the model's residual size, all zeros.
            let full = match &model.weights {
                Weights::Default(_, t) => t.residual.val().dims()[2],
                Weights::Paper(..) => 1,
            };
            let [rows, nodes, _] = l.residual.val().dims();
            let zero = Tensor::<3>::zeros([rows, nodes, full], &device);
            record_bytes(PhysicsLatents {
                residual: crate::model::param(zero, l.residual.id.val()),
                ..l
            })?
        }
        Weights::Default(_, l) => record_bytes(l)?,
    };
    Ok(FinetuneResult {
        sequence_id: sequence.id.clone(),
        views,
        progression,
        peak,
        latents,
        elapsed_s: clock.elapsed().as_secs_f64(),
    })
}
