//! The physics field as a [`FieldModel`].

use burn::module::Param;
use burn::prelude::*;
use ndarray::Array3;
use rand_chacha::ChaCha8Rng;

use super::detect;
use super::layout::{
    FINETUNE_RESIDUAL_LR, PhysicsLatents, PhysicsLayout, PhysicsNet, shape_rate_factor,
};
use super::render::{self, PhysicsOps, inclusion_values};
use crate::data::Sequence;
use crate::directions::fits_residual;
use crate::loss::{SsimFilter, image_loss};
use crate::model::{
    FINETUNE_ITERATIONS, FieldModel, Inclusion, Loss, Objective, Schedule, Weights, param, to_vec,
};
use crate::problem::{Problem, pick};
use crate::time_axis::TimeAxis;
use crate::{FieldError, FinetuneConfig, ModelKind, TrainConfig, TrainingSet};

/// The mean of the rows of a latent parameter, as a one-row parameter with the same id.
fn mean_row<const D: usize>(p: &Param<Tensor<D>>) -> Param<Tensor<D>> {
    param(p.val().mean_dim(0).detach(), p.id.val())
}

/// A one-row parameter of zeros shaped like a row of `p`, with the same id.
fn zero_row<const D: usize>(p: &Param<Tensor<D>>) -> Param<Tensor<D>> {
    param(p.val().narrow(0, 0, 1).zeros_like().detach(), p.id.val())
}

/// Row `i` of a latent parameter, as a one-row parameter with the same id.
fn row<const D: usize>(p: &Param<Tensor<D>>, i: usize) -> Param<Tensor<D>> {
    param(p.val().narrow(0, i, 1).detach(), p.id.val())
}

impl FieldModel for PhysicsLayout {
    const KIND: ModelKind = ModelKind::Default;
    type Net = PhysicsNet;
    type Latents = PhysicsLatents;
    type Ops = PhysicsOps;

    fn new(cfg: &TrainConfig, set: &TrainingSet, peak: f64) -> Self {
        let relative = cfg.physics.time_axis == crate::TimeAxisKind::Relative;
        let time = TimeAxis::covering(set, cfg.physics.time_nodes, relative);
        PhysicsLayout::new(&cfg.physics, &set.sequences, peak, time)
    }

    fn schedule(cfg: &TrainConfig) -> Schedule {
        Schedule {
            batch: cfg.physics.frames_per_batch,
            lr_network: cfg.physics.lr_network,
            lr_latent: cfg.physics.lr_latent,
        }
    }

    fn init(&self, rows: usize, mut rng: &mut ChaCha8Rng, device: &Device) -> Weights<Self> {
        Weights {
            net: self.init_net(&mut rng, device),
            latents: self.init_latents(rows, &mut rng, device),
        }
    }

    fn row_sparse(cfg: &TrainConfig) -> bool {
        cfg.physics.latent_updates == crate::LatentUpdates::Batch
    }

    fn bind(&self) -> PhysicsOps {
        PhysicsOps::new(*self)
    }

    /// A batch of `objective.batch` frames, each with all its views.
    fn loss(
        &self,
        ops: &PhysicsOps,
        weights: &Weights<Self>,
        problem: &Problem,
        objective: &Objective,
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Result<Loss, FieldError> {
        let frames = pick(&problem.frames(), objective.batch, rng);
        let mut requests = vec![];
        let mut target = vec![];
        for &(i, t) in &frames {
            let seq = problem.sequences[i];
            let views = &problem.views[i][t];
            for &v in views {
                target.extend(
                    seq.image(t, v)
                        .iter()
                        .map(|&p| (f64::from(p) / problem.peak) as f32),
                );
            }
            requests.push(ops.frame(&seq.geometry, i, self.time.key(&seq.times, t), views)?);
        }
        let (net, lat) = (&weights.net, &weights.latents);
        let det = problem.sequences[0].geometry.detector();
        let (nv, nu) = (det.nv, det.nu);
        let rows = target.len() / (nv * nu);
        let pred = render::render(ops, net, lat, &requests, device) / (problem.peak as f32);
        let pred = pred.reshape([rows, nv, nu]);
        let target = Tensor::<3>::from_data(TensorData::new(target, [rows, nv, nu]), device);
        let mse = (pred.clone() - target.clone()).square().mean();
        let cfg = objective.config;
        let ssim_w = if nv >= 11 && nu >= 11 {
            cfg.ssim_weight
        } else {
            0.0
        };
        let mut total = image_loss(
            pred,
            target,
            &SsimFilter::new(nv, nu, device),
            cfg.mse_weight,
            ssim_w,
        );
        let residual_weight = cfg.physics.residual_weight;
        // Means over every latent row: scaled by the share of the rows held here.
        let share = objective.row_share;
        if residual_weight > 0.0 && self.residual_cells.is_some() {
            total = total + render::residual_penalty(lat) * (residual_weight * share);
        }
        if cfg.physics.displacement_weight > 0.0 && self.displacement_cells.is_some() {
            total = total
                + lat.displacement.val().square().mean()
                    * (cfg.physics.displacement_weight * share);
        }
        let smoothness = cfg.physics.residual_smoothness;
        if let (true, Some(cells)) = (smoothness > 0.0, self.residual_cells) {
            total = total + render::residual_roughness(lat, cells) * (smoothness * share);
        }
        if let (true, Some(c)) = (self.profile_weight > 0.0, &lat.profile) {
            total = total + c.val().square().mean() * self.profile_weight;
        }
        if objective.latent_penalty > 0.0 {
            let pen = lat.shape.val().square().mean() + lat.appearance.val().square().mean();
            total = total + pen * (0.5 * objective.latent_penalty);
        }
        Ok(Loss { total, mse })
    }

    fn render_views(
        &self,
        ops: &PhysicsOps,
        weights: &Weights<Self>,
        seq: &Sequence,
        latent: usize,
        frame: usize,
        views: &[usize],
        device: &Device,
    ) -> Result<Array3<f32>, FieldError> {
        let det = seq.geometry.detector();
        let time = self.time.key(&seq.times, frame);
        let req = [ops.frame(&seq.geometry, latent, time, views)?];
        let data = to_vec(render::render(
            ops,
            &weights.net,
            &weights.latents,
            &req,
            device,
        ))?;
        Array3::from_shape_vec((views.len(), det.nv, det.nu), data)
            .map_err(|e| FieldError::Data(e.to_string()))
    }

    fn volume(
        &self,
        ops: &PhysicsOps,
        weights: &Weights<Self>,
        latent: usize,
        times: &[f64],
        frame: usize,
        device: &Device,
    ) -> Result<Array3<f32>, FieldError> {
        let time = self.time.key(times, frame);
        render::volume(ops, &weights.net, &weights.latents, latent, time, device)
    }

    fn latent_row(&self, latents: &PhysicsLatents, i: usize) -> PhysicsLatents {
        PhysicsLatents {
            shape: row(&latents.shape, i),
            appearance: row(&latents.appearance, i),
            residual: row(&latents.residual, i),
            inclusion: row(&latents.inclusion, i),
            displacement: row(&latents.displacement, i),
            profile: latents.profile.as_ref().map(|p| row(p, i)),
        }
    }

    /// The mean of the training codes, with the inclusions off (detection places a new
    /// sequence's).
    fn fit_start(&self, training: &PhysicsLatents) -> PhysicsLatents {
        PhysicsLatents {
            shape: mean_row(&training.shape),
            appearance: mean_row(&training.appearance),
            residual: mean_row(&training.residual),
            // A new sequence's deformation is its own: start undeformed.
            displacement: zero_row(&training.displacement),
            inclusion: zero_row(&training.inclusion),
            // A fit's own (see `finetune_layout`).
            profile: None,
        }
    }

    /// With `profile_weight > 0`, a zero profile correction under that penalty. Unless the
    /// residual is fitted (see [`crate::ResidualMode`]): the residual disabled in the layout (so
    /// its projections are never computed) with one zero cell per time node in the latents, and
    /// the inclusions off.
    fn finetune_layout(
        &self,
        cfg: &FinetuneConfig,
        seq: &Sequence,
        views: &[Vec<usize>],
        start: PhysicsLatents,
    ) -> (Self, PhysicsLatents) {
        let corrected = PhysicsLayout {
            profile_weight: cfg.profile_weight,
            coarse_voxels: cfg.projection == crate::FitProjection::Coarse,
            ..*self
        };
        let start = PhysicsLatents {
            profile: (cfg.profile_weight > 0.0)
                .then(|| self.profile_zero(&start.shape.val().device())),
            ..start
        };
        if fits_residual(cfg.residual, seq, views) {
            return (corrected, start);
        }
        let [rows, nodes, _] = start.residual.val().dims();
        let zero = Tensor::<3>::zeros([rows, nodes, 1], &start.residual.val().device());
        let off = start.inclusion.val().zeros_like();
        let still = Tensor::<3>::zeros([rows, 3, 1], &start.displacement.val().device());
        let latents = PhysicsLatents {
            residual: param(zero, start.residual.id.val()),
            inclusion: param(off, start.inclusion.id.val()),
            displacement: param(still, start.displacement.id.val()),
            ..start
        };
        let layout = PhysicsLayout {
            residual_cells: None,
            inclusions: 0,
            displacement_cells: None,
            ..corrected
        };
        (layout, latents)
    }

    /// [`FINETUNE_ITERATIONS`] at 64 voxels on the grid's largest side and fewer, growing in
    /// proportion to it above (to the nearest 10): 600 at 128³. On the validation sequences,
    /// 600 iterations lost 0.17–0.58 dB at 64³ (1 view) and gained 0.06–0.93 dB at 128³, where
    /// 300 leave some frames unconverged (BENCHMARKS.md, "Where in time the 128³ fits lose").
    fn fit_iterations(&self) -> usize {
        let n = self.grid.nx.max(self.grid.ny).max(self.grid.nz);
        let scaled = (FINETUNE_ITERATIONS as f64 * n as f64 / 64.0 / 10.0).round() as usize * 10;
        scaled.max(FINETUNE_ITERATIONS)
    }

    /// A fit with the residual (two or more view directions under `residual = "auto"`) runs at
    /// [`FINETUNE_RESIDUAL_LR`] times the training rate, one without it at the training rate.
    fn finetune_lr(&self, fitted: &Self, schedule: &Schedule) -> f64 {
        if fitted.residual_cells.is_some() {
            FINETUNE_RESIDUAL_LR * schedule.lr_latent
        } else {
            schedule.lr_latent
        }
    }

    /// The heavy fraction is `σ(β·logit)` with a learned sharpness `β`, so a step of the
    /// shape logits at rate `lr` moves the sigmoid's argument by up to `β·lr`; `β` grows with
    /// the resolution (6.0 after training at 64³, 27 at 128³). The shape latent steps at `lr`
    /// times [`shape_rate_factor`], so that its argument moves by at most the configuration's
    /// `shape_step` (default `FINETUNE_SHAPE_STEP`, 1.25) an iteration; a profile correction at
    /// the configuration's `profile_rate`; the other latents at `lr`.
    fn finetune_rate_factors(
        &self,
        cfg: &FinetuneConfig,
        _fitted: &Self,
        net: &PhysicsNet,
        latents: &PhysicsLatents,
        lr: f64,
    ) -> Result<Vec<(burn::module::ParamId, f64)>, FieldError> {
        let beta = f64::from(to_vec(net.log_sharpness.val())?[0]).exp();
        let factor = shape_rate_factor(cfg.shape_step, beta, lr);
        let mut factors = vec![];
        if factor < 1.0 {
            factors.push((latents.shape.id, factor));
        }
        if let Some(c) = &latents.profile {
            factors.push((c.id, cfg.profile_rate / lr));
        }
        Ok(factors)
    }

    /// A fit without a residual stores a zero residual of this layout's size.
    fn stored_latents(&self, fitted: &Self, latents: PhysicsLatents) -> PhysicsLatents {
        if fitted.residual_cells.is_some() || fitted.displacement_cells.is_some() {
            return latents;
        }
        let [rows, nodes, _] = latents.residual.val().dims();
        let device = latents.residual.val().device();
        let zero = Tensor::<3>::zeros([rows, nodes, self.residual_len()], &device);
        let still = Tensor::<3>::zeros([rows, 3, self.displacement_len()], &device);
        PhysicsLatents {
            residual: param(zero, latents.residual.id.val()),
            displacement: param(still, latents.displacement.id.val()),
            ..latents
        }
    }

    /// A record of six tensors holds a profile correction (see [`PhysicsLatents::profile`]).
    fn fitted_skeleton(&self, start: PhysicsLatents, record_tensors: usize) -> PhysicsLatents {
        let profile = (record_tensors == 6).then(|| self.profile_zero(&start.shape.val().device()));
        PhysicsLatents { profile, ..start }
    }

    /// A quarter of the way through, once the smooth fields have settled.
    fn detect_at(&self, iterations: usize) -> Option<usize> {
        (self.inclusions > 0).then_some(iterations / 4)
    }

    fn detect(
        &self,
        ops: &PhysicsOps,
        weights: Weights<Self>,
        problem: &Problem,
        device: &Device,
    ) -> Result<Weights<Self>, FieldError> {
        detect::detect_inclusions(self, ops, weights, problem, device)
    }

    fn inclusions(&self, latents: &PhysicsLatents) -> Vec<Inclusion> {
        let (values, [_, k_max, cols]) = inclusion_values(latents);
        (0..k_max)
            .map(|k| &values[k * cols..(k + 1) * cols])
            .filter(|p| self.inclusions > 0 && p[5] != 0.0)
            .map(|p| {
                let (centre, radius, density) = self.inclusion_ball(p);
                Inclusion {
                    centre,
                    radius,
                    density,
                }
            })
            .collect()
    }
}
