//! The physics field as a [`FieldModel`].

use burn::module::Param;
use burn::prelude::*;
use ndarray::Array3;
use rand_chacha::ChaCha8Rng;

use super::detect;
use super::layout::{
    FINETUNE_RESIDUAL_LR, PhysicsLatents, PhysicsLayout, PhysicsNet, profile_param,
    shape_rate_factor,
};
use super::render::{self, PhysicsOps, inclusion_values};
use crate::data::Sequence;
use crate::directions::fits_residual;
use crate::loss::{SsimFilter, image_loss};
use crate::model::{
    FINETUNE_ITERATIONS, FieldModel, Inclusion, Loss, Objective, Schedule, Weights, param, to_vec,
};
use crate::operator::SharedOperator;
use crate::problem::{Problem, pick};
use crate::time_axis::TimeAxis;
use crate::{FieldError, FinetuneConfig, ModelKind, ProfileStart, TrainConfig, TrainingSet};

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

    /// With `profile_weight > 0`, a profile correction under that penalty, starting at zero or
    /// at the Abel inversion of the fitted views (see [`crate::ProfileStart`]). Unless the
    /// residual is fitted (see [`crate::ResidualMode`]): the residual disabled in the layout (so
    /// its projections are never computed) with one zero cell per time node in the latents, and
    /// the inclusions off.
    fn finetune_layout(
        &self,
        cfg: &FinetuneConfig,
        net: &PhysicsNet,
        seq: &Sequence,
        views: &[Vec<usize>],
        start: PhysicsLatents,
    ) -> Result<(Self, PhysicsLatents), FieldError> {
        let corrected = PhysicsLayout {
            profile_weight: cfg.profile_weight,
            coarse_voxels: cfg.projection == crate::FitProjection::Coarse,
            ..*self
        };
        let device = start.shape.val().device();
        let profile = match (cfg.profile_weight > 0.0, cfg.profile_start) {
            (false, _) => None,
            (true, ProfileStart::Zero) => Some(self.profile_zero(&device)),
            (true, ProfileStart::Abel) => Some(profile_param(
                self.abel_start(net, &start, seq, views, &device)?,
            )),
        };
        let start = PhysicsLatents { profile, ..start };
        if fits_residual(cfg.residual, seq, views) {
            return Ok((corrected, start));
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
        Ok((layout, latents))
    }

    /// [`FINETUNE_ITERATIONS`] at 64 voxels on the grid's largest side `n` and fewer, growing
    /// as `(n/64)²` above (to the nearest 10): 1200 at 128³. On the validation sequences,
    /// 600 iterations lost 0.17–0.58 dB at 64³ (1 view); at 128³, 600 gained 0.06–0.93 dB over
    /// 300 and 1200 gained again over 600, at 1, 4 and 8 views (symmetric +0.38 / +1.10 /
    /// +1.47 dB; BENCHMARKS.md, "A fit started at the Abel inversion, frames per iteration, and
    /// 8 views on validation"): a fit of 4 frames an iteration is step-limited there.
    fn fit_iterations(&self) -> usize {
        let n = self.grid.nx.max(self.grid.ny).max(self.grid.nz);
        let side = n as f64 / 64.0;
        let scaled = (FINETUNE_ITERATIONS as f64 * side * side / 10.0).round() as usize * 10;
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

    /// Under `profile_solve > 0`, with a profile correction and a parallel beam: the
    /// correction plus [`PhysicsLayout::profile_solve`]'s. Then, under `residual_solve > 0`,
    /// in a fit that projects its residual from its own grid: the residual latent plus
    /// [`PhysicsLayout::residual_solve`]'s (of what the profile solve left).
    fn finish_fit(
        &self,
        cfg: &FinetuneConfig,
        ops: &PhysicsOps,
        mut weights: Weights<Self>,
        seq: &Sequence,
        views: &[Vec<usize>],
        device: &Device,
    ) -> Result<(Weights<Self>, crate::FitSolves), FieldError> {
        let parallel = matches!(seq.geometry, sdt_xray::Geometry::Parallel(_));
        let mut solves = crate::FitSolves::default();
        if let Some(current) = weights.latents.profile.clone()
            && cfg.profile_solve > 0.0
            && parallel
        {
            let (delta, log) = self.profile_solve(ops, &weights, seq, views, cfg, device)?;
            weights.latents.profile = Some(profile_param((current.val() + delta).detach()));
            solves.profile = log;
        }
        if cfg.residual_solve > 0.0
            && let Some((delta, log)) =
                self.residual_solve(ops, &weights, seq, views, cfg, device)?
        {
            let current = &weights.latents.residual;
            let id = current.id.val();
            weights.latents.residual = param((current.val() + delta).detach(), id);
            solves.residual = log;
        }
        Ok((weights, solves))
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

impl PhysicsLayout {
    /// The profile correction `[1, time node, z·r]` (units of the scale `m`) at which a fit
    /// of `seq` on `views` (per frame) starts under `profile_start = "abel"`: at each time
    /// node, the least-squares fit (over the fitted frames, as the nodes interpolate them) of
    /// the difference between the frame's Abel inversion ([`crate::baseline::abel_profile`],
    /// λ = [`ABEL_START_LAMBDA`]) and the profile the network and the `start` latents make.
    /// Nodes that no fitted frame reaches start at zero.
    ///
    /// # Errors
    /// A cone beam (the Abel inversion needs a parallel one), or views it cannot invert.
    pub(crate) fn abel_start(
        &self,
        net: &PhysicsNet,
        start: &PhysicsLatents,
        seq: &Sequence,
        views: &[Vec<usize>],
        device: &Device,
    ) -> Result<Tensor<3>, FieldError> {
        let bare = PhysicsLatents {
            profile: None,
            ..start.clone()
        };
        self.profile_over_nodes(
            seq,
            views,
            "profile_start = \"abel\"",
            device,
            |t, v, beam| {
                let b: Vec<f32> = crate::problem::truth_views(seq, t, v)
                    .iter()
                    .copied()
                    .collect();
                let abel = crate::baseline::abel_profile(
                    beam,
                    &self.grid,
                    &b,
                    v.len(),
                    self.nr,
                    self.radius,
                    ABEL_START_LAMBDA,
                    0.0,
                )?;
                let key = self.time.key(&seq.times, t);
                let (model, _) = render::fields(self, net, &bare, &[(0, key)], device);
                let model = to_vec(model)?;
                Ok(abel.iter().zip(&model).map(|(&a, &m)| a - m).collect())
            },
        )
    }

    /// The closed-form profile solve that ends a fit under `profile_solve > 0` (see
    /// [`crate::FinetuneConfig::profile_solve`]): the correction `[1, time node, z·r]` (units
    /// of the scale `m`) to add to the fitted one. Per fitted frame, the Abel inversion of the
    /// mean of its residual views (data minus the fit's projections, through the fit's own
    /// operators `ops`) with the `baseline` stage's smoothing and a ridge of `ridge / views`;
    /// least squares over the time nodes as [`PhysicsLayout::abel_start`]'s; `ridge` is
    /// `cfg.profile_solve`. Under `cfg.profile_solve_discrepancy > 0`, where the sequence's
    /// noise is known, each frame's ridge is the one
    /// [`crate::baseline::abel_profile_discrepancy`] picks from `ridge / views` down (its goal
    /// counting the mean view's odd part under `cfg.profile_solve_mirror`), and the frames'
    /// choices are returned (empty otherwise).
    ///
    /// # Errors
    /// A cone beam, or views it cannot render or invert.
    pub(crate) fn profile_solve(
        &self,
        ops: &PhysicsOps,
        weights: &Weights<Self>,
        seq: &Sequence,
        views: &[Vec<usize>],
        cfg: &FinetuneConfig,
        device: &Device,
    ) -> Result<(Tensor<3>, Vec<crate::ProfileSolve>), FieldError> {
        let (ridge, tau) = (cfg.profile_solve, cfg.profile_solve_discrepancy);
        let mut log = vec![];
        let delta =
            self.profile_over_nodes(seq, views, "profile_solve", device, |t, v, beam| {
                let pred = self.render_views(ops, weights, seq, 0, t, v, device)?;
                let data = crate::problem::truth_views(seq, t, v);
                let residual: Vec<f32> = data.iter().zip(&pred).map(|(&d, &p)| d - p).collect();
                let variance = (tau > 0.0).then(|| pixel_variances(seq, &data)).flatten();
                let per_view = v.len() as f64;
                if let Some(var) = variance {
                    let choice = crate::baseline::abel_profile_discrepancy(
                        beam,
                        &self.grid,
                        &residual,
                        &var,
                        v.len(),
                        self.nr,
                        self.radius,
                        ABEL_START_LAMBDA,
                        ridge / per_view,
                        crate::baseline::ProfileGoal {
                            tau,
                            mirror: cfg.profile_solve_mirror,
                        },
                    )?;
                    log.push(crate::ProfileSolve {
                        frame: t,
                        ridge: choice.ridge * per_view,
                        misfit_before: choice.before,
                        misfit_after: choice.after,
                        misfit_odd: choice.odd,
                    });
                    return Ok(choice.profile);
                }
                crate::baseline::abel_profile(
                    beam,
                    &self.grid,
                    &residual,
                    v.len(),
                    self.nr,
                    self.radius,
                    ABEL_START_LAMBDA,
                    ridge / per_view,
                )
            })?;
        Ok((delta, log))
    }

    /// A profile correction `[1, time node, z·r]` (units of the scale `m`) fitted by least
    /// squares, as the nodes interpolate the frames, to per-frame targets `[z·r]` in
    /// attenuation units: `target(frame, its views, its beam)` for every frame with views.
    /// Nodes that no fitted frame reaches come out zero. `what` names the option in the error
    /// a cone beam gets.
    fn profile_over_nodes(
        &self,
        seq: &Sequence,
        views: &[Vec<usize>],
        what: &str,
        device: &Device,
        mut target: impl FnMut(usize, &[usize], &sdt_xray::ParallelBeam) -> Result<Vec<f32>, FieldError>,
    ) -> Result<Tensor<3>, FieldError> {
        let grid = self.grid;
        self.over_nodes(
            seq,
            views,
            self.time.nodes,
            self.profile_len(),
            device,
            |t, v| {
                let geo = crate::baseline::restrict(&seq.geometry, v).resolved(&grid);
                let sdt_xray::Geometry::Parallel(beam) = &geo else {
                    return Err(FieldError::Data(format!(
                        "sequence `{}`: {what} needs a parallel beam (an Abel inversion)",
                        seq.id
                    )));
                };
                target(t, v, beam)
            },
        )
    }

    /// A latent `[1, nodes, len]` (units of the scale `m`) fitted by least squares, as the time
    /// nodes interpolate the frames (one node: the same value at every frame), to per-frame
    /// targets `[len]` in attenuation units: `target(frame, its views)` for every frame with
    /// views. Nodes that no fitted frame reaches come out zero.
    fn over_nodes(
        &self,
        seq: &Sequence,
        views: &[Vec<usize>],
        nodes: usize,
        len: usize,
        device: &Device,
        mut target: impl FnMut(usize, &[usize]) -> Result<Vec<f32>, FieldError>,
    ) -> Result<Tensor<3>, FieldError> {
        let m = self.mu_scale;
        // Normal equations of the per-frame targets under the nodes' linear interpolation.
        let mut gram = vec![0.0f64; nodes * nodes];
        let mut rhs = vec![0.0f64; nodes * len];
        for (t, v) in views.iter().enumerate() {
            if v.is_empty() {
                continue;
            }
            let goal = target(t, v)?;
            let pairs = if nodes == 1 {
                [(0, 1.0), (0, 0.0)]
            } else {
                let key = self.time.key(&seq.times, t);
                let (a, b, w) = self.time.weights(key);
                [(a, 1.0 - w), (b, w)]
            };
            for &(i, wi) in &pairs {
                for &(j, wj) in &pairs {
                    gram[i * nodes + j] += wi * wj;
                }
                let row = &mut rhs[i * len..(i + 1) * len];
                for (r, &g) in row.iter_mut().zip(&goal) {
                    *r += wi * f64::from(g) / m;
                }
            }
        }
        // Nodes no frame reaches (and only those, up to rounding) are held at zero.
        let peak = (0..nodes).map(|i| gram[i * nodes + i]).fold(0.0, f64::max);
        for i in 0..nodes {
            gram[i * nodes + i] += 1e-9 * peak.max(1.0);
        }
        let solved = solve_spd(&mut gram, nodes, rhs, len)?;
        let data: Vec<f32> = solved.iter().map(|&v| v as f32).collect();
        Ok(Tensor::<3>::from_data(
            TensorData::new(data, [1, nodes, len]),
            device,
        ))
    }

    /// The closed-form residual solve that ends a fit under `residual_solve > 0` (see
    /// [`crate::FinetuneConfig::residual_solve`]): the change `[1, residual node, cells]`
    /// (units of the scale `m`) to add to the fitted residual latent, and what it did per
    /// frame. Per fitted frame, the ridge-regularised least-squares solution on the residual's
    /// own grid of the frame's residual views (data minus the fit's projections of them,
    /// through the fit's own projector of that grid, all its views at once; pixels weighted
    /// under `residual_solve_poisson`; under `residual_solve_smoothing` through a Gaussian blur
    /// of the cells, [`GaussianBlur`]). The ridge is `residual_solve / views` (the frame's
    /// normal matrix grows with its views, so the prior weighs the same against one view's
    /// data whatever their number, as `profile_solve`'s does), or, where the sequence's noise
    /// is known and `residual_solve_discrepancy > 0`, the one [`discrepancy_solve`] picks from
    /// it up. Under a prior with terms shared by the frames
    /// ([`crate::ResidualPrior::has_shared`]) the solve is one for every fitted frame at once
    /// ([`shared_solve`]). Least squares over the residual's time nodes. `None` when the fit projects no
    /// additive residual from its own grid (one view direction, `residual = "freeze"`,
    /// `projection = "fine"`).
    ///
    /// # Errors
    /// Views it cannot render.
    pub(crate) fn residual_solve(
        &self,
        ops: &PhysicsOps,
        weights: &Weights<Self>,
        seq: &Sequence,
        views: &[Vec<usize>],
        cfg: &FinetuneConfig,
        device: &Device,
    ) -> Result<Option<(Tensor<3>, Vec<crate::FrameSolve>)>, FieldError> {
        let (ridge, poisson) = (cfg.residual_solve, cfg.residual_solve_poisson);
        if self.residual_cells.is_none() {
            return Ok(None);
        }
        let [_, rnodes, len] = weights.latents.residual.val().dims();
        let mut operators = Vec::with_capacity(views.len());
        for (t, v) in views.iter().enumerate() {
            if v.is_empty() {
                operators.push(None);
                continue;
            }
            let time = self.time.key(&seq.times, t);
            match ops.frame(&seq.geometry, 0, time, v)?.residual {
                Some(op) if op.domain_len() == len => operators.push(Some(op)),
                _ => return Ok(None),
            }
        }
        // The prior's correlation length in cells of the residual grid, per axis [z, y, x].
        let cells = self.residual_cells.expect("checked above");
        let g = &self.grid;
        let size = [
            g.dz * g.nz as f64 / cells[0] as f64,
            g.dy * g.ny as f64 / cells[1] as f64,
            g.dx * g.nx as f64 / cells[2] as f64,
        ];
        let width = size.map(|h| cfg.residual_solve_smoothing * self.radius / h);
        let blur = (cfg.residual_solve_smoothing > 0.0).then(|| GaussianBlur::new(cells, width));
        let prior = cfg.residual_solve_prior;
        let wide_width = size.map(|h| prior.displacement_smoothing * self.radius / h);
        let wide = (prior.displacement.max(prior.shared_displacement) > 0.0
            && prior.displacement_smoothing > 0.0)
            .then(|| GaussianBlur::new(cells, wide_width));
        // What a frame's solve starts from: the prior's own terms, from the fit's own volume
        // of this frame (the plain smooth prior needs no volume) and, for a shared solve, the
        // shared terms' maps in it; the residual views; their Poisson weights; the pixels'
        // variances, where the rule is on and the noise known.
        let prepare = |t: usize, v: &[usize]| {
            let (terms, shared) = if prior.is_plain() {
                let plain = Term {
                    blur: blur.as_ref(),
                    map: None,
                };
                (vec![plain], vec![])
            } else {
                let vol = self.volume(ops, weights, 0, &seq.times, t, device)?;
                let mu = CellField {
                    cells,
                    values: cell_means(&vol, cells),
                };
                (
                    prior_terms(prior.own(), &mu, blur.as_ref(), wide.as_ref()),
                    prior_terms(prior.shared(), &mu, blur.as_ref(), wide.as_ref()),
                )
            };
            let pred = self.render_views(ops, weights, seq, 0, t, v, device)?;
            let data = crate::problem::truth_views(seq, t, v);
            let residual: Vec<f32> = data.iter().zip(&pred).map(|(&d, &p)| d - p).collect();
            let w = poisson.then(|| poisson_weights(data.iter().copied()));
            let variance = (cfg.residual_solve_discrepancy > 0.0)
                .then(|| pixel_variances(seq, &data))
                .flatten();
            Ok::<_, FieldError>(FrameData {
                terms,
                shared,
                residual,
                w,
                variance,
            })
        };
        if prior.has_shared() {
            let mut frames = vec![];
            for (t, v) in views.iter().enumerate() {
                if !v.is_empty() {
                    let op = operators[t]
                        .clone()
                        .expect("a frame with views has its operator");
                    frames.push((t, v.len(), op, prepare(t, v)?));
                }
            }
            let (cells_of, log) = shared_solve(frames, len, ridge, cfg.residual_solve_discrepancy);
            let solved = self.over_nodes(seq, views, rnodes, len, device, |t, _| {
                Ok(cells_of
                    .iter()
                    .find(|(f, _)| *f == t)
                    .map(|(_, c)| c.clone())
                    .expect("every fitted frame solved"))
            })?;
            return Ok(Some((solved, log)));
        }
        let mut log = vec![];
        let solved = self.over_nodes(seq, views, rnodes, len, device, |t, v| {
            let op = operators[t]
                .as_ref()
                .expect("a frame with views has its operator");
            let FrameData {
                terms,
                residual,
                w,
                variance,
                ..
            } = prepare(t, v)?;
            let structured = Structured {
                op: op.as_ref(),
                terms: &terms,
                cells: len,
            };
            let plain = terms.len() == 1 && terms[0].blur.is_none() && terms[0].map.is_none();
            let op: &(dyn sdt_xray::LinearOperator + Send + Sync) =
                if plain { op.as_ref() } else { &structured };
            let base = ridge / v.len() as f64;
            let (y, solve) = ridge_solve(
                op,
                &residual,
                w.as_deref(),
                variance.as_deref(),
                base,
                cfg.residual_solve_discrepancy,
            );
            log.push(crate::FrameSolve {
                frame: t,
                // In `residual_solve`'s units (over the views), as the option is given.
                ridge: solve.ridge.map(|r| r * v.len() as f64),
                misfit_before: solve.before,
                misfit_after: solve.after,
                products: Some(solve.products),
            });
            // Under a prior the solve is for the y_k, and the cells are Σ_k D_k S y_k.
            Ok(if plain { y } else { structured.cells_of(&y) })
        })?;
        Ok(Some((solved, log)))
    }
}

/// The noise variance of each of `data`'s pixels under `seq`'s noise model (`None` where it
/// is not known, e.g. noise-free data), for the closing solves' discrepancy rules.
fn pixel_variances(seq: &Sequence, data: &ndarray::Array3<f32>) -> Option<Vec<f64>> {
    data.iter()
        .map(|&p| seq.noise.variance(f64::from(p)))
        .collect()
}

/// What a fitted frame's residual solve starts from (see [`PhysicsLayout::residual_solve`]).
struct FrameData<'a> {
    /// The prior's own terms in this frame.
    terms: Vec<Term<'a>>,
    /// The shared terms' blurs and maps in this frame (empty without a shared term).
    shared: Vec<Term<'a>>,
    /// Data minus the fit's projections, the frame's views one after another.
    residual: Vec<f32>,
    /// The pixels' Poisson weights (mean 1 over the frame), under `residual_solve_poisson`.
    w: Option<Vec<f32>>,
    /// The pixels' noise variances, where the discrepancy rule is on and the noise known.
    variance: Option<Vec<f64>>,
}

/// The residual solve of a prior with shared terms ([`crate::ResidualPrior::has_shared`]): one
/// ridge-regularised least-squares problem over every fitted frame `(frame, views, operator,
/// data)` at once, for each frame's own white fields and the shared ones (the frame `t`'s
/// cells `Σ_k D_{t,k} S_k y_{t,k} + Σ_j D_{t,j} S_j y_j`), its ridge `ridge / views` (the mean
/// over the frames) or the one [`discrepancy_solve`] picks from it up over all the frames'
/// pixels together, where every frame's noise is known and `tau > 0`. So a perturbation fixed
/// in space is seen by every frame's views, and their photon noise averages out over the
/// frames. Returns each frame's cells and what the solve did there: the ridge, the frame's
/// own misfits, and the joint products (each one projection of every frame).
fn shared_solve(
    frames: Vec<(usize, usize, SharedOperator, FrameData<'_>)>,
    cells: usize,
    ridge: f64,
    tau: f64,
) -> (Vec<(usize, Vec<f32>)>, Vec<crate::FrameSolve>) {
    let mut parts = Vec::with_capacity(frames.len());
    let mut terms = Vec::with_capacity(frames.len());
    let (mut b, mut w, mut var) = (vec![], Some(vec![]), Some(vec![]));
    let mut views = 0usize;
    let (mut blurs, mut maps) = (vec![], Vec::with_capacity(frames.len()));
    for (t, v, op, data) in frames {
        let range = op.range_len();
        blurs = data.shared.iter().map(|term| term.blur).collect();
        maps.push(data.shared.into_iter().map(|term| term.map).collect());
        terms.push(data.terms);
        parts.push((t, v, op, range));
        views += v;
        b.extend_from_slice(&data.residual);
        match (&mut w, data.w) {
            (Some(acc), Some(fw)) => acc.extend(fw),
            _ => w = None,
        }
        match (&mut var, data.variance) {
            (Some(acc), Some(fv)) => acc.extend(fv),
            _ => var = None,
        }
    }
    let joint = Joint {
        frames: parts
            .iter()
            .zip(&terms)
            .zip(maps)
            .map(|(((_, _, op, range), terms), maps)| JointFrame {
                op: Structured {
                    op: op.as_ref(),
                    terms,
                    cells,
                },
                maps,
                range: *range,
            })
            .collect(),
        blurs,
        cells,
    };
    let base = ridge / (views as f64 / parts.len().max(1) as f64).max(1.0);
    let (x, solve) = ridge_solve(&joint, &b, w.as_deref(), var.as_deref(), base, tau);
    // Each frame's misfits, before and after, where its noise is known.
    let blurred = joint.blurred(&x);
    let mut ax = vec![0.0f32; b.len()];
    sdt_xray::LinearOperator::forward(&joint, &x, &mut ax);
    let mut out = Vec::with_capacity(parts.len());
    let mut log = Vec::with_capacity(parts.len());
    let mut at = 0;
    for (f, (t, v, _, range)) in parts.iter().enumerate() {
        let pixels = at..at + range;
        let misfit = |r: &mut dyn Iterator<Item = f64>| {
            var.as_ref().map(|var| {
                r.zip(&var[pixels.clone()])
                    .map(|(m, &s)| m * m / s)
                    .sum::<f64>()
                    / (*range).max(1) as f64
            })
        };
        let before = misfit(&mut b[pixels.clone()].iter().map(|&v| f64::from(v)));
        let after = misfit(
            &mut ax[pixels.clone()]
                .iter()
                .zip(&b[pixels.clone()])
                .map(|(&a, &y)| f64::from(a) - f64::from(y)),
        );
        log.push(crate::FrameSolve {
            frame: *t,
            ridge: solve.ridge.map(|r| r * *v as f64),
            misfit_before: before,
            misfit_after: if solve.ridge.is_some() { after } else { before },
            products: Some(solve.products),
        });
        out.push((*t, joint.frame_cells(f, &x, &blurred)));
        at += range;
    }
    (out, log)
}

/// One frame of a [`Joint`] operator.
struct JointFrame<'a> {
    /// Its projector seen through its own terms.
    op: Structured<'a>,
    /// The shared terms' maps in this frame (`None`: the identity), in [`Joint::blurs`]' order.
    maps: Vec<Option<Vec<f32>>>,
    /// Its pixels.
    range: usize,
}

/// Every fitted frame's operator at once, each frame's cells its own terms' plus the shared
/// terms' `Σ_j D_{t,j} S_j y_j`: the domain is each frame's own blocks, frame after frame, then
/// the shared blocks; the range is the frames' pixels, frame after frame. A shared block is
/// blurred once a product, not once a frame. Frames are applied one after another (each
/// operator is parallel inside), and the shared blocks' adjoint is summed over the frames in
/// their order, so deterministic whatever the thread count.
struct Joint<'a> {
    frames: Vec<JointFrame<'a>>,
    /// The shared terms' blurs (`None`: the identity).
    blurs: Vec<Option<&'a GaussianBlur>>,
    /// One block's length.
    cells: usize,
}

impl Joint<'_> {
    /// Where frame `f`'s own blocks begin in the domain (at `f` = the frames' count: where
    /// the shared ones do).
    fn own_start(&self, f: usize) -> usize {
        self.frames[..f]
            .iter()
            .map(|fr| fr.op.terms.len())
            .sum::<usize>()
            * self.cells
    }

    /// Frame `f`'s cells of a joint `x`, its own terms' and the shared ones' (blurred already:
    /// `blurred[j] = S_j y_j`).
    fn frame_cells(&self, f: usize, x: &[f32], blurred: &[Vec<f32>]) -> Vec<f32> {
        let frame = &self.frames[f];
        let start = self.own_start(f);
        let own = &x[start..start + frame.op.terms.len() * self.cells];
        let mut cells = frame.op.cells_of(own);
        for (s, map) in blurred.iter().zip(&frame.maps) {
            match map {
                Some(d) => cells
                    .iter_mut()
                    .zip(s.iter().zip(d))
                    .for_each(|(c, (&v, &w))| *c += w * v),
                None => cells.iter_mut().zip(s).for_each(|(c, &v)| *c += v),
            }
        }
        cells
    }

    /// `S_j y_j` of every shared block of a joint `x`.
    fn blurred(&self, x: &[f32]) -> Vec<Vec<f32>> {
        let at = self.own_start(self.frames.len());
        self.blurs
            .iter()
            .enumerate()
            .map(|(j, blur)| {
                let block = &x[at + j * self.cells..at + (j + 1) * self.cells];
                blur.map_or_else(|| block.to_vec(), |b| b.apply(block))
            })
            .collect()
    }
}

impl sdt_xray::LinearOperator for Joint<'_> {
    fn domain_len(&self) -> usize {
        self.own_start(self.frames.len()) + self.blurs.len() * self.cells
    }
    fn range_len(&self) -> usize {
        self.frames.iter().map(|f| f.range).sum()
    }
    fn forward(&self, x: &[f32], y: &mut [f32]) {
        let blurred = self.blurred(x);
        let mut at = 0;
        for (f, frame) in self.frames.iter().enumerate() {
            let cells = self.frame_cells(f, x, &blurred);
            frame.op.op.forward(&cells, &mut y[at..at + frame.range]);
            at += frame.range;
        }
    }
    fn adjoint(&self, y: &[f32], x: &mut [f32]) {
        let n = self.cells;
        let mut shared = vec![vec![0.0f64; n]; self.blurs.len()];
        let mut back = vec![0.0f32; n];
        let mut at = 0;
        for (f, frame) in self.frames.iter().enumerate() {
            frame.op.op.adjoint(&y[at..at + frame.range], &mut back);
            let start = self.own_start(f);
            let own = frame.op.terms.len() * n;
            frame.op.cells_adjoint(&back, &mut x[start..start + own]);
            for (acc, map) in shared.iter_mut().zip(&frame.maps) {
                match map {
                    Some(d) => acc
                        .iter_mut()
                        .zip(back.iter().zip(d))
                        .for_each(|(a, (&v, &w))| *a += f64::from(w * v)),
                    None => acc
                        .iter_mut()
                        .zip(&back)
                        .for_each(|(a, &v)| *a += f64::from(v)),
                }
            }
            at += frame.range;
        }
        let start = self.own_start(self.frames.len());
        for (j, (acc, blur)) in shared.iter().zip(&self.blurs).enumerate() {
            let acc: Vec<f32> = acc.iter().map(|&v| v as f32).collect();
            let out = &mut x[start + j * n..start + (j + 1) * n];
            match blur {
                Some(b) => out.copy_from_slice(&b.apply(&acc)),
                None => out.copy_from_slice(&acc),
            }
        }
    }
}

/// A separable Gaussian blur of a `[z, y, x]` box of cells, zero outside it: a symmetric
/// operator (the kernel is, and it is not renormalised at the faces), so `S Sᵀ = S²` is a
/// prior covariance.
pub(crate) struct GaussianBlur {
    cells: [usize; 3],
    /// Per axis `[z, y, x]`: the kernel's weights from offset 0 out.
    kernels: [Vec<f64>; 3],
}

impl GaussianBlur {
    /// Standard deviations `width` in cells per axis `[z, y, x]`, truncated at 3σ (an axis
    /// under 0.05 cells is left alone).
    pub(crate) fn new(cells: [usize; 3], width: [f64; 3]) -> Self {
        let kernels = width.map(|w| {
            if !(w > 0.05) {
                return vec![1.0];
            }
            let reach = (3.0 * w).ceil() as usize;
            let raw: Vec<f64> = (0..=reach)
                .map(|d| (-(d as f64).powi(2) / (2.0 * w * w)).exp())
                .collect();
            let total = raw[0] + 2.0 * raw[1..].iter().sum::<f64>();
            raw.iter().map(|v| v / total).collect()
        });
        Self { cells, kernels }
    }

    /// `S x`: axis by axis, row by row (each output a sum in f64 in the same order as the
    /// direct per-cell sum: the centre, then each offset below and above it), blocks of rows in
    /// parallel, so deterministic whatever the thread count.
    pub(crate) fn apply(&self, x: &[f32]) -> Vec<f32> {
        use rayon::prelude::*;
        let [nz, ny, nx] = self.cells;
        let mut cur: Vec<f64> = x.iter().map(|&v| f64::from(v)).collect();
        let mut next = vec![0.0f64; cur.len()];
        // Per axis [z, y, x]: the length along it and the cells of one step (a row).
        for (axis, (n, inner)) in [(nz, ny * nx), (ny, nx), (nx, 1)].into_iter().enumerate() {
            let k = &self.kernels[axis];
            if k.len() == 1 {
                continue;
            }
            next.par_chunks_mut(n * inner)
                .zip(cur.par_chunks(n * inner))
                .for_each(|(out, src)| {
                    for p in 0..n {
                        let row = &mut out[p * inner..(p + 1) * inner];
                        let centre = &src[p * inner..(p + 1) * inner];
                        row.iter_mut().zip(centre).for_each(|(o, &c)| *o = k[0] * c);
                        for (d, &w) in k.iter().enumerate().skip(1) {
                            if p >= d {
                                let below = &src[(p - d) * inner..(p - d + 1) * inner];
                                row.iter_mut().zip(below).for_each(|(o, &b)| *o += w * b);
                            }
                            if p + d < n {
                                let above = &src[(p + d) * inner..(p + d + 1) * inner];
                                row.iter_mut().zip(above).for_each(|(o, &a)| *o += w * a);
                            }
                        }
                    }
                });
            std::mem::swap(&mut cur, &mut next);
        }
        cur.iter().map(|&v| v as f32).collect()
    }
}

/// The mean of a `[z, y, x]` volume over each of the residual's `cells` (each voxel in the
/// cell [`Upsampling`](super::render) centres nearest it: index `i·cells / n`), negative values
/// taken as zero.
pub(crate) fn cell_means(vol: &Array3<f32>, cells: [usize; 3]) -> Vec<f64> {
    let (nz, ny, nx) = vol.dim();
    let [cz, cy, cx] = cells;
    let mut sum = vec![0.0f64; cz * cy * cx];
    let mut count = vec![0u32; sum.len()];
    for ((z, y, x), &v) in vol.indexed_iter() {
        let c = (z * cz / nz) * cy * cx + (y * cy / ny) * cx + x * cx / nx;
        sum[c] += f64::from(v.max(0.0));
        count[c] += 1;
    }
    sum.iter()
        .zip(&count)
        .map(|(&s, &n)| if n > 0 { s / f64::from(n) } else { 0.0 })
        .collect()
}

/// The terms `(blur, w_k D_k)` of a [`crate::ResidualPrior`]'s weights (uniform, relative,
/// gradient, displacement: [`crate::ResidualPrior::own`] or `shared`) on cells of attenuation `mu`
/// (`[z, y, x]` of the residual's cells), one per non-zero weight (three for the
/// displacement, one per axis), in the order uniform, relative, gradient, displacement; a map
/// of `None` is the identity. `smooth` is the blur of the first three, `wide` the
/// displacement's.
fn prior_terms<'a>(
    [uniform, relative, gradient, displacement]: [f64; 4],
    mu: &CellField,
    smooth: Option<&'a GaussianBlur>,
    wide: Option<&'a GaussianBlur>,
) -> Vec<Term<'a>> {
    let positive: Vec<f64> = mu.values.iter().copied().filter(|&v| v > 0.0).collect();
    let mean = if positive.is_empty() {
        1.0
    } else {
        positive.iter().sum::<f64>() / positive.len() as f64
    };
    let scaled = |w: f64, v: &[f64]| Some(v.iter().map(|&x| (w / mean * x) as f32).collect());
    let mut terms = vec![];
    if uniform > 0.0 {
        let map = (uniform != 1.0).then(|| vec![uniform as f32; mu.values.len()]);
        terms.push(Term { blur: smooth, map });
    }
    if relative > 0.0 {
        terms.push(Term {
            blur: smooth,
            map: scaled(relative, &mu.values),
        });
    }
    // Computed once for the gradient and displacement terms.
    let g = (gradient > 0.0 || displacement > 0.0).then(|| mu.gradient());
    if let (true, Some(g)) = (gradient > 0.0, &g) {
        let norm: Vec<f64> = (0..mu.values.len())
            .map(|i| (g[0][i].powi(2) + g[1][i].powi(2) + g[2][i].powi(2)).sqrt())
            .collect();
        terms.push(Term {
            blur: smooth,
            map: scaled(gradient, &norm),
        });
    }
    if let (true, Some(g)) = (displacement > 0.0, &g) {
        for axis in g {
            terms.push(Term {
                blur: wide,
                map: scaled(displacement, axis),
            });
        }
    }
    terms
}

/// Values on a `[z, y, x]` box of cells.
pub(crate) struct CellField {
    pub(crate) cells: [usize; 3],
    pub(crate) values: Vec<f64>,
}

impl CellField {
    /// `∂v/∂z, ∂v/∂y, ∂v/∂x` per cell in units of the cell (central differences inside,
    /// one-sided at the faces; zero along an axis of one cell).
    pub(crate) fn gradient(&self) -> [Vec<f64>; 3] {
        let [nz, ny, nx] = self.cells;
        let strides = [ny * nx, nx, 1];
        let lens = [nz, ny, nx];
        let n = self.values.len();
        let mut out = [vec![0.0f64; n], vec![0.0f64; n], vec![0.0f64; n]];
        for (i, pos) in (0..n).map(|i| (i, [i / (ny * nx), (i / nx) % ny, i % nx])) {
            for a in 0..3 {
                let (len, p, s) = (lens[a], pos[a], strides[a]);
                if len < 2 {
                    continue;
                }
                let lo = if p > 0 { i - s } else { i };
                let hi = if p + 1 < len { i + s } else { i };
                out[a][i] = (self.values[hi] - self.values[lo]) * s as f64 / (hi - lo) as f64;
            }
        }
        out
    }
}

/// One term of a residual prior: a blur `S_k` (`None`: the identity) of its own white field
/// `y_k`, times a diagonal map `D_k` (`None`: the identity).
struct Term<'a> {
    blur: Option<&'a GaussianBlur>,
    map: Option<Vec<f32>>,
}

/// `A Σ_k D_k S_k y_k`: an operator seen through a prior of [`Term`]s. Its domain is the
/// blocks `y_k` one after another, each as long as the operator's domain.
struct Structured<'a> {
    op: &'a (dyn sdt_xray::LinearOperator + Send + Sync),
    terms: &'a [Term<'a>],
    /// The operator's domain length (one block).
    cells: usize,
}

impl Structured<'_> {
    /// The cells `Σ_k D_k S_k y_k` of a solution `y`.
    fn cells_of(&self, y: &[f32]) -> Vec<f32> {
        let mut out = vec![0.0f32; self.cells];
        for (k, term) in self.terms.iter().enumerate() {
            let block = &y[k * self.cells..(k + 1) * self.cells];
            let s = match term.blur {
                Some(b) => b.apply(block),
                None => block.to_vec(),
            };
            match &term.map {
                Some(d) => out
                    .iter_mut()
                    .zip(s.iter().zip(d))
                    .for_each(|(o, (&v, &w))| *o += w * v),
                None => out.iter_mut().zip(&s).for_each(|(o, &v)| *o += v),
            }
        }
        out
    }
}

impl sdt_xray::LinearOperator for Structured<'_> {
    fn domain_len(&self) -> usize {
        self.cells * self.terms.len()
    }
    fn range_len(&self) -> usize {
        self.op.range_len()
    }
    fn forward(&self, x: &[f32], y: &mut [f32]) {
        self.op.forward(&self.cells_of(x), y);
    }
    fn adjoint(&self, y: &[f32], x: &mut [f32]) {
        let mut back = vec![0.0f32; self.cells];
        self.op.adjoint(y, &mut back);
        self.cells_adjoint(&back, x);
    }
}

impl Structured<'_> {
    /// The adjoint of [`Structured::cells_of`]: `x_k = S_k D_k c` for cells `c`.
    fn cells_adjoint(&self, back: &[f32], x: &mut [f32]) {
        for (k, term) in self.terms.iter().enumerate() {
            let weighted: Vec<f32> = match &term.map {
                Some(d) => back.iter().zip(d).map(|(&b, &w)| b * w).collect(),
                None => back.to_vec(),
            };
            let out = &mut x[k * self.cells..(k + 1) * self.cells];
            match term.blur {
                Some(b) => out.copy_from_slice(&b.apply(&weighted)),
                None => out.copy_from_slice(&weighted),
            }
        }
    }
}

/// How many ridges, each twice the one before from the floor, [`discrepancy_solve`] tries.
pub(crate) const DISCREPANCY_RIDGES: usize = 13;

/// What [`discrepancy_solve`] chose for a frame.
pub(crate) struct Discrepancy {
    /// The ridge taken, in [`ridge_least_squares`]'s units (`None`: no solve).
    pub ridge: Option<f64>,
    /// `χ² / N` of the data before the solve.
    pub before: Option<f64>,
    /// `χ² / N` after it.
    pub after: Option<f64>,
    /// The normal matrix's products the solve took.
    pub products: usize,
}

/// The residual solve under the discrepancy principle: of the ridges `floor · 2^k`
/// (`k < DISCREPANCY_RIDGES`, in [`ridge_least_squares`]'s units), the solution at the weakest
/// whose misfit `χ² = Σ (A x − b)² / var` is at least `tau` times the number of pixels, the
/// misfit that noise of variance `var` alone would leave (the strongest ridge's when each leaves
/// less); zero when `b`'s own misfit is already under it (the views hold nothing the noise
/// does not explain). All ridges are solved at once ([`shifted_solve`]), and the misfits are
/// taken from the strongest ridge down, each as soon as its system has converged: the first
/// under the goal ends the iterations (the misfit grows with the ridge, so no weaker ridge
/// could be the one), the systems of the weaker ridges left where they are. A frame whose
/// goal falls at a strong ridge therefore costs the few products that ridge's well-conditioned
/// system needs, not the floor's.
pub(crate) fn discrepancy_solve(
    op: &(dyn sdt_xray::LinearOperator + Send + Sync),
    b: &[f32],
    weights: Option<&[f32]>,
    var: &[f64],
    floor: f64,
    tau: f64,
) -> (Vec<f32>, Discrepancy) {
    let pixels = b.len().max(1) as f64;
    let per_pixel = |misfit: &mut dyn Iterator<Item = f64>| -> f64 {
        misfit.zip(var).map(|(m, &v)| m * m / v).sum::<f64>() / pixels
    };
    let before = per_pixel(&mut b.iter().map(|&v| f64::from(v)));
    if before < tau {
        let none = Discrepancy {
            ridge: None,
            before: Some(before),
            after: Some(before),
            products: 0,
        };
        return (vec![0.0; op.domain_len()], none);
    }
    let ridges: Vec<f64> = (0..DISCREPANCY_RIDGES)
        .map(|k| floor * f64::from(1u32 << k))
        .collect();
    let top = ridges.len() - 1;
    let mut ax = vec![0.0f32; op.range_len()];
    // The ridge taken and its misfit: the last one met at or over the goal, from the top down.
    let (mut pick, mut after) = (top, f64::NAN);
    let (mut solutions, products) = shifted_solve(op, b, weights, &ridges, &mut |s, x| {
        op.forward(x, &mut ax);
        let m = per_pixel(&mut ax.iter().zip(b).map(|(&a, &y)| f64::from(a) - f64::from(y)));
        if m >= tau || s == top {
            (pick, after) = (s, m);
        }
        m < tau
    });
    let chosen = Discrepancy {
        ridge: Some(ridges[pick]),
        before: Some(before),
        after: Some(after),
        products,
    };
    (solutions.swap_remove(pick), chosen)
}

/// The residual solve at `floor`: under the discrepancy principle ([`discrepancy_solve`]) where
/// the pixels' variances are known and `tau > 0`, at that fixed ridge otherwise.
fn ridge_solve(
    op: &(dyn sdt_xray::LinearOperator + Send + Sync),
    b: &[f32],
    weights: Option<&[f32]>,
    var: Option<&[f64]>,
    floor: f64,
    tau: f64,
) -> (Vec<f32>, Discrepancy) {
    match var {
        Some(var) if tau > 0.0 => discrepancy_solve(op, b, weights, var, floor, tau),
        _ => {
            let (x, products) = ridge_least_squares(op, b, weights, floor);
            let fixed = Discrepancy {
                ridge: Some(floor),
                before: None,
                after: None,
                products,
            };
            (x, fixed)
        }
    }
}

/// Inverse-variance weights of line integrals `p` under Poisson counting statistics
/// (`var p ≈ e^p / I0`): `e^−p`, normalised to mean 1 (so a ridge in units of the weighted
/// normal matrix's diagonal keeps its size).
pub(crate) fn poisson_weights(p: impl Iterator<Item = f32>) -> Vec<f32> {
    let w: Vec<f64> = p.map(|v| (-f64::from(v.max(0.0))).exp()).collect();
    let mean = w.iter().sum::<f64>() / w.len().max(1) as f64;
    w.iter().map(|&v| (v / mean.max(1e-300)) as f32).collect()
}

/// `tr(AᵀA) / n`, the mean diagonal of the normal matrix, estimated as `‖A z‖² / n` for a fixed
/// ±1 probe `z` (the top bit of a hash of the index): unbiased, and within about
/// `√(2 / rays)` of it for a projector whose rays cross few of each other's cells.
pub(crate) fn normal_scale(
    op: &(dyn sdt_xray::LinearOperator + Send + Sync),
    weights: Option<&[f32]>,
) -> f64 {
    let n = op.domain_len();
    let probe: Vec<f32> = (0..n as u64)
        .map(|i| {
            // SplitMix64's finaliser: neighbouring indices get independent-looking signs (a
            // plain multiplicative hash alternates them, which biases a banded matrix's trace).
            let mut h = i.wrapping_add(0x9E37_79B9_7F4A_7C15);
            h = (h ^ (h >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            h = (h ^ (h >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            h ^= h >> 31;
            if h >> 63 == 0 { 1.0 } else { -1.0 }
        })
        .collect();
    let mut ax = vec![0.0f32; op.range_len()];
    op.forward(&probe, &mut ax);
    let total: f64 = match weights {
        None => sdt_xray::dot_f64(&ax, &ax),
        Some(w) => ax
            .iter()
            .zip(w)
            .map(|(&a, &wi)| f64::from(wi) * f64::from(a) * f64::from(a))
            .sum(),
    };
    total / n.max(1) as f64
}

/// `x = argmin ‖A x − b‖² + μ‖x‖²` with `μ = ridge · tr(AᵀA) / n` (`n` = the domain's length,
/// so that `ridge` does not depend on the grid or the number of views; the trace from a
/// deterministic ±1 probe, `E‖A z‖² = tr(AᵀA)`), by conjugate gradients on the normal
/// equations from zero: at most 200 iterations, or until the normal residual is 1e-6 of `‖Aᵀb‖`.
/// Deterministic whatever the thread count, as the operator is. Also returns how many products
/// of the normal matrix it took.
pub(crate) fn ridge_least_squares(
    op: &(dyn sdt_xray::LinearOperator + Send + Sync),
    b: &[f32],
    weights: Option<&[f32]>,
    ridge: f64,
) -> (Vec<f32>, usize) {
    let (mut x, products) = shifted_solve(op, b, weights, &[ridge], &mut |_, _| false);
    (x.pop().expect("one ridge, one solution"), products)
}

/// [`ridge_least_squares`] at every ridge of `ridges` (ascending) at once, by multi-shift
/// conjugate gradients: the Krylov space of the normal matrix is the same for every ridge, so
/// one sequence of products serves all of them (the residuals of the shifted systems stay
/// collinear with the base one's, scaled by `ζ`). Each system stops where its own residual is
/// 1e-6 of where it began, as [`ridge_least_squares`]'s does; a single ridge takes exactly its
/// steps. Each system's solution goes to `settle` (its index and the solution) from the
/// strongest ridge down, each as soon as it and every stronger one have
/// converged (or the iterations have ended); `settle` returning `true` ends the iterations, the
/// weaker ridges' solutions left where they are. Also returns how many products of the normal
/// matrix it took. A stronger ridge's system is better conditioned and converges first.
pub(crate) fn shifted_solve(
    op: &(dyn sdt_xray::LinearOperator + Send + Sync),
    b: &[f32],
    weights: Option<&[f32]>,
    ridges: &[f64],
    settle: &mut dyn FnMut(usize, &[f32]) -> bool,
) -> (Vec<Vec<f32>>, usize) {
    debug_assert!(ridges.windows(2).all(|w| w[0] <= w[1]), "ridges ascend");
    let n = op.domain_len();
    let k = ridges.len();
    let mut ax = vec![0.0f32; op.range_len()];
    let scale = normal_scale(op, weights);
    let mu = ridges.first().copied().unwrap_or(0.0) * scale;
    // Shifts of every system from the base (weakest) one.
    let shift: Vec<f64> = ridges.iter().map(|&r| r * scale - mu).collect();
    let weigh = |y: &mut [f32]| {
        if let Some(w) = weights {
            y.iter_mut().zip(w).for_each(|(v, &wi)| *v *= wi);
        }
    };
    let normal = |x: &[f32], ax: &mut [f32], out: &mut [f32]| {
        op.forward(x, ax);
        weigh(ax);
        op.adjoint(ax, out);
        for (o, &xi) in out.iter_mut().zip(x) {
            *o = (f64::from(*o) + mu * f64::from(xi)) as f32;
        }
    };
    let mut xs = vec![vec![0.0f32; n]; k];
    let mut r = vec![0.0f32; n];
    let mut wb = b.to_vec();
    weigh(&mut wb);
    op.adjoint(&wb, &mut r);
    let r0 = sdt_xray::dot_f64(&r, &r);
    // Systems `settled..k` have been handed to `settle`.
    let mut settled = k;
    // Hands on every system from `settled - 1` down that is no longer live (all, once `all` is
    // set); `true` once `settle` has ended it.
    let mut settle_down = |settled: &mut usize, live: &[bool], xs: &[Vec<f32>], all: bool| {
        while *settled > 0 && (all || !live[*settled - 1]) {
            *settled -= 1;
            if settle(*settled, &xs[*settled]) {
                return true;
            }
        }
        false
    };
    let mut products = 0;
    if r0 == 0.0 || k == 0 {
        settle_down(&mut settled, &[], &xs, true);
        return (xs, products);
    }
    let mut ended = false;
    let mut ps = vec![r.clone(); k];
    let mut q = vec![0.0f32; n];
    let mut rr = r0;
    // ζ of every system now and one step before; the base system's α and β one step before.
    let (mut zeta, mut zeta_prev) = (vec![1.0f64; k], vec![1.0f64; k]);
    let (mut alpha_prev, mut beta_prev) = (1.0f64, 0.0f64);
    // A system is live while its iterations go on (not converged, no breakdown).
    let mut live = vec![true; k];
    let mut zeta_next = vec![0.0f64; k];
    for _ in 0..200 {
        normal(&ps[0], &mut ax, &mut q);
        products += 1;
        let pq = sdt_xray::dot_f64(&ps[0], &q);
        if !(pq > 0.0) {
            break;
        }
        let alpha = rr / pq;
        for s in 0..k {
            if !live[s] {
                continue;
            }
            let den = alpha * beta_prev * (zeta_prev[s] - zeta[s])
                + zeta_prev[s] * alpha_prev * (1.0 + shift[s] * alpha);
            zeta_next[s] = zeta[s] * zeta_prev[s] * alpha_prev / den;
            let a = alpha * zeta_next[s] / zeta[s];
            if !a.is_finite() {
                live[s] = false;
                continue;
            }
            for (xi, &pi) in xs[s].iter_mut().zip(&ps[s]) {
                *xi = (f64::from(*xi) + a * f64::from(pi)) as f32;
            }
        }
        for i in 0..n {
            r[i] = (f64::from(r[i]) - alpha * f64::from(q[i])) as f32;
        }
        let next = sdt_xray::dot_f64(&r, &r);
        // System s's residual is ζ_s r: it has converged where that is 1e-6 of the start's.
        for s in 0..k {
            if live[s] && zeta_next[s] * zeta_next[s] * next <= 1e-12 * r0 {
                live[s] = false;
            }
        }
        ended = settle_down(&mut settled, &live, &xs, false);
        if ended || next <= 1e-12 * r0 {
            break;
        }
        let beta = next / rr;
        rr = next;
        for s in 0..k {
            if !live[s] {
                continue;
            }
            let ratio = zeta_next[s] / zeta[s];
            let (z, bs) = (zeta_next[s], beta * ratio * ratio);
            // A shifted system whose residual has vanished (ζ → 0) has converged.
            if !(z.abs() > 1e-150) || !bs.is_finite() {
                live[s] = false;
                continue;
            }
            for (pi, &ri) in ps[s].iter_mut().zip(&r) {
                *pi = (z * f64::from(ri) + bs * f64::from(*pi)) as f32;
            }
            zeta_prev[s] = zeta[s];
            zeta[s] = z;
        }
        alpha_prev = alpha;
        beta_prev = beta;
    }
    // Whatever has not been handed on yet, where the iterations ended before it converged.
    if !ended {
        settle_down(&mut settled, &[], &xs, true);
    }
    (xs, products)
}

/// The Abel inversion's λ at which `profile_start = "abel"` starts a fit: the `baseline`
/// stage's default (`BaselineConfig::abel_lambda`), so that a fit starts where the Abel
/// baseline it is scored beside ends.
pub const ABEL_START_LAMBDA: f64 = 1e-3;

/// Solves `A X = B` for a symmetric positive-definite `n × n` matrix `a` (row-major, overwritten
/// by its Cholesky factor) and `cols` right-hand sides `b` (row-major `n × cols`).
fn solve_spd(
    a: &mut [f64],
    n: usize,
    mut b: Vec<f64>,
    cols: usize,
) -> Result<Vec<f64>, FieldError> {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if !(d > 0.0) {
            return Err(FieldError::Data(format!(
                "the Abel start's normal matrix is not positive definite at node {j}"
            )));
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut v = a[i * n + j];
            for k in 0..j {
                v -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = v / d;
        }
    }
    // Forward (L y = b), then back (Lᵀ x = y), every column at once.
    for i in 0..n {
        for k in 0..i {
            let l = a[i * n + k];
            let (head, tail) = b.split_at_mut(i * cols);
            for (x, &y) in tail[..cols].iter_mut().zip(&head[k * cols..(k + 1) * cols]) {
                *x -= l * y;
            }
        }
        let d = a[i * n + i];
        b[i * cols..(i + 1) * cols].iter_mut().for_each(|x| *x /= d);
    }
    for i in (0..n).rev() {
        for k in i + 1..n {
            let l = a[k * n + i];
            let (head, tail) = b.split_at_mut(k * cols);
            for (x, &y) in head[i * cols..(i + 1) * cols].iter_mut().zip(&tail[..cols]) {
                *x -= l * y;
            }
        }
        let d = a[i * n + i];
        b[i * cols..(i + 1) * cols].iter_mut().for_each(|x| *x /= d);
    }
    Ok(b)
}

#[cfg(test)]
mod tests {
    use super::{
        CellField, DISCREPANCY_RIDGES, FrameData, GaussianBlur, Joint, JointFrame, Structured,
        Term, cell_means, discrepancy_solve, normal_scale, prior_terms, ridge_least_squares,
        shared_solve, shifted_solve, solve_spd,
    };
    use crate::operator::{SharedOperator, SparseOperator};
    use sdt_xray::LinearOperator;
    use std::sync::Arc;

    /// A sparse `rows × n` operator of non-negative weights, as a projector's (each row a few
    /// neighbouring columns), deterministic.
    fn banded(rows: usize, n: usize) -> SparseOperator {
        seeing(rows, n, 0, n - 1, 12345)
    }

    #[test]
    fn the_ridge_solve_meets_its_normal_equations_and_its_scale_is_the_mean_diagonal() {
        let (rows, n) = (4000, 300);
        let op = banded(rows, n);
        // The exact mean diagonal of AᵀA: the squared columns, from A applied to unit vectors.
        let mut exact = 0.0;
        let (mut e, mut col) = (vec![0.0f32; n], vec![0.0f32; rows]);
        for j in 0..n {
            e[j] = 1.0;
            op.forward(&e, &mut col);
            exact += sdt_xray::dot_f64(&col, &col);
            e[j] = 0.0;
        }
        exact /= n as f64;
        let scale = normal_scale(&op, None);
        assert!((scale / exact - 1.0).abs() < 0.1, "{scale} against {exact}");
        let b: Vec<f32> = (0..rows).map(|i| ((i * 37) % 11) as f32 - 5.0).collect();
        let mut atb = vec![0.0f32; n];
        op.adjoint(&b, &mut atb);
        for ridge in [1e-3, 0.1, 10.0] {
            let x = ridge_least_squares(&op, &b, None, ridge).0;
            let mu = ridge * scale;
            let (mut ax, mut atax) = (vec![0.0f32; rows], vec![0.0f32; n]);
            op.forward(&x, &mut ax);
            op.adjoint(&ax, &mut atax);
            let err: f64 = (0..n)
                .map(|i| (f64::from(atax[i]) + mu * f64::from(x[i]) - f64::from(atb[i])).powi(2))
                .sum::<f64>()
                .sqrt();
            let norm = sdt_xray::dot_f64(&atb, &atb).sqrt();
            assert!(err < 1e-4 * norm, "ridge {ridge}: {err} of {norm}");
        }
        // A huge ridge leaves almost nothing: x ≈ Aᵀb / μ.
        let x = ridge_least_squares(&op, &b, None, 1e6).0;
        let mu = 1e6 * scale;
        let off: f64 = x
            .iter()
            .zip(&atb)
            .map(|(&xi, &g)| (f64::from(xi) - f64::from(g) / mu).powi(2))
            .sum::<f64>()
            .sqrt();
        let size = sdt_xray::dot_f64(&atb, &atb).sqrt() / mu;
        assert!(off < 1e-3 * size, "{off} of {size}");
        // Weighted: the normal equations of ‖W^½(A x − b)‖² + μ‖x‖², μ from the weighted scale.
        let w = super::poisson_weights(b.iter().map(|&v| 0.1 * v.abs()));
        let mean: f64 = w.iter().map(|&v| f64::from(v)).sum::<f64>() / rows as f64;
        assert!((mean - 1.0).abs() < 1e-5, "{mean}");
        let x = ridge_least_squares(&op, &b, Some(&w), 0.1).0;
        let mu = 0.1 * normal_scale(&op, Some(&w));
        let (mut ax, mut atwax, mut atwb) = (vec![0.0f32; rows], vec![0.0f32; n], vec![0.0f32; n]);
        op.forward(&x, &mut ax);
        ax.iter_mut().zip(&w).for_each(|(a, &wi)| *a *= wi);
        op.adjoint(&ax, &mut atwax);
        let wb: Vec<f32> = b.iter().zip(&w).map(|(&bi, &wi)| bi * wi).collect();
        op.adjoint(&wb, &mut atwb);
        let err: f64 = (0..n)
            .map(|i| (f64::from(atwax[i]) + mu * f64::from(x[i]) - f64::from(atwb[i])).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(
            err < 1e-4 * sdt_xray::dot_f64(&atwb, &atwb).sqrt(),
            "weighted: {err}"
        );
        assert!(
            ridge_least_squares(&op, &vec![0.0; rows], None, 1.0)
                .0
                .iter()
                .all(|&v| v == 0.0)
        );
    }

    #[test]
    fn every_shift_of_the_multi_shift_solve_is_its_own_ridge_solve_and_the_discrepancy_picks_the_noise_level()
     {
        use rand::{RngExt, SeedableRng};
        // Under-determined, as a few views of a 3D residual are: 600 rays, 900 cells.
        let (rows, n) = (600, 900);
        let op = banded(rows, n);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let truth: Vec<f32> = (0..n).map(|i| ((i as f32) * 0.05).sin()).collect();
        let mut clean = vec![0.0f32; rows];
        op.forward(&truth, &mut clean);
        let sigma = 0.05f64;
        // Box–Muller.
        let mut gauss = move || {
            let (u, v) = (1.0 - rng.random::<f64>(), rng.random::<f64>());
            sigma * (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        };
        let b: Vec<f32> = clean.iter().map(|&c| c + gauss() as f32).collect();
        let w = super::poisson_weights(b.iter().map(|&v| 0.1 * v.abs()));
        // Each shifted solution meets its own weighted normal equations (as a solve at that
        // ridge alone does), and the weakest is the single-ridge solve to the bit.
        let ridges = [0.01, 0.04, 0.5, 3.0, 40.0];
        let xs = shifted_solve(&op, &b, Some(&w), &ridges, &mut |_, _| false).0;
        assert_eq!(xs[0], ridge_least_squares(&op, &b, Some(&w), ridges[0]).0);
        let scale = normal_scale(&op, Some(&w));
        let wb: Vec<f32> = b.iter().zip(&w).map(|(&bi, &wi)| bi * wi).collect();
        let mut atwb = vec![0.0f32; n];
        op.adjoint(&wb, &mut atwb);
        let norm = sdt_xray::dot_f64(&atwb, &atwb).sqrt();
        for (x, &ridge) in xs.iter().zip(&ridges) {
            let (mut ax, mut atwax) = (vec![0.0f32; rows], vec![0.0f32; n]);
            op.forward(x, &mut ax);
            ax.iter_mut().zip(&w).for_each(|(a, &wi)| *a *= wi);
            op.adjoint(&ax, &mut atwax);
            let err: f64 = (0..n)
                .map(|i| {
                    (f64::from(atwax[i]) + ridge * scale * f64::from(x[i]) - f64::from(atwb[i]))
                        .powi(2)
                })
                .sum::<f64>()
                .sqrt();
            assert!(err < 1e-3 * norm, "ridge {ridge}: {err} of {norm}");
        }
        // The discrepancy principle: the solution it picks leaves a misfit of at least the
        // noise's (χ² ≥ rows), the one at half its ridge less.
        let var = vec![sigma * sigma; rows];
        let chi2 = |x: &[f32]| -> f64 {
            let mut ax = vec![0.0f32; rows];
            op.forward(x, &mut ax);
            ax.iter()
                .zip(&b)
                .map(|(&a, &y)| (f64::from(a) - f64::from(y)).powi(2) / (sigma * sigma))
                .sum()
        };
        let floor = 1e-3;
        let (x, chosen) = discrepancy_solve(&op, &b, None, &var, floor, 1.0);
        let all: Vec<f64> = (0..DISCREPANCY_RIDGES)
            .map(|k| floor * f64::from(1u32 << k))
            .collect();
        let (every, full) = shifted_solve(&op, &b, None, &all, &mut |_, _| false);
        let k = all
            .iter()
            .position(|&r| Some(r) == chosen.ridge)
            .expect("one of the ridges");
        // It stopped once the ridge under the chosen one had converged, short of the floor's
        // products, with the chosen system converged: the full solve's at that ridge.
        assert!(
            chosen.products < full,
            "{} products against {full}",
            chosen.products
        );
        let gap: f64 = x
            .iter()
            .zip(&every[k])
            .map(|(&a, &e)| f64::from(a - e).powi(2))
            .sum();
        let size: f64 = every[k].iter().map(|&e| f64::from(e).powi(2)).sum();
        assert!(
            gap.sqrt() < 1e-4 * size.sqrt(),
            "{} of {}",
            gap.sqrt(),
            size.sqrt()
        );
        assert!(chi2(&x) >= rows as f64, "χ² {} of {rows}", chi2(&x));
        let after = chosen.after.unwrap();
        assert!((after - chi2(&x) / rows as f64).abs() < 1e-9 * after);
        assert!(k > 0, "the floor already leaves the noise's misfit");
        assert!(chi2(&every[k - 1]) < rows as f64);
        // It is closer to the truth than the weakest ridge's, which fits the noise.
        let dist = |x: &[f32]| -> f64 {
            x.iter()
                .zip(&truth)
                .map(|(&a, &t)| f64::from(a - t).powi(2))
                .sum()
        };
        assert!(
            dist(&x) < dist(&every[0]),
            "{} against {}",
            dist(&x),
            dist(&every[0])
        );
        // Data the noise alone explains get no solve.
        let noise: Vec<f32> = (0..rows).map(|_| (0.9 * gauss()) as f32).collect();
        assert!(
            discrepancy_solve(&op, &noise, None, &var, floor, 1.0)
                .0
                .iter()
                .all(|&v| v == 0.0)
        );
    }

    #[test]
    fn the_smoothing_prior_is_a_symmetric_blur_that_keeps_the_interior_mean() {
        let cells = [8, 11, 11];
        let n: usize = cells.iter().product();
        let blur = GaussianBlur::new(cells, [0.8, 1.5, 0.01]);
        let x: Vec<f32> = (0..n).map(|i| ((i * 31) % 17) as f32 - 8.0).collect();
        let y: Vec<f32> = (0..n).map(|i| ((i * 7) % 13) as f32 - 6.0).collect();
        let (sx, sy) = (blur.apply(&x), blur.apply(&y));
        // The row-wise blur is the direct per-cell sum, to the bit, on every axis.
        let all = GaussianBlur::new([5, 6, 7], [0.7, 1.2, 0.9]);
        let z: Vec<f32> = (0..210).map(|i| ((i * 13) % 23) as f32 - 11.0).collect();
        let mut cur: Vec<f64> = z.iter().map(|&v| f64::from(v)).collect();
        for (axis, (stride, len)) in [(42, 5), (7, 6), (1, 7)].into_iter().enumerate() {
            let k = &all.kernels[axis];
            cur = (0..cur.len())
                .map(|i| {
                    let pos = (i / stride) % len;
                    let mut acc = k[0] * cur[i];
                    for (d, &w) in k.iter().enumerate().skip(1) {
                        if pos >= d {
                            acc += w * cur[i - d * stride];
                        }
                        if pos + d < len {
                            acc += w * cur[i + d * stride];
                        }
                    }
                    acc
                })
                .collect();
        }
        let direct: Vec<f32> = cur.iter().map(|&v| v as f32).collect();
        assert_eq!(all.apply(&z), direct);
        let (a, b) = (sdt_xray::dot_f64(&sx, &y), sdt_xray::dot_f64(&x, &sy));
        assert!((a - b).abs() < 1e-5 * a.abs().max(1.0), "{a} against {b}");
        // A constant is kept where the kernel stays inside the box (it sums to 1), and an axis under 0.05
        // cells is untouched: a delta stays a delta along x.
        let ones = blur.apply(&vec![1.0; n]);
        let centre = (4 * 11 + 5) * 11 + 5;
        assert!((ones[centre] - 1.0).abs() < 1e-6, "{}", ones[centre]);
        let mut delta = vec![0.0f32; n];
        delta[centre] = 1.0;
        let spread = blur.apply(&delta);
        assert_eq!(spread[centre - 1], 0.0);
        assert!(spread[centre - 11] > 0.0 && spread[centre - 121] > 0.0);
        let total: f64 = spread.iter().map(|&v| f64::from(v)).sum();
        assert!((total - 1.0).abs() < 1e-6, "{total}");
    }

    #[test]
    fn the_shaped_prior_is_an_adjoint_pair_zero_off_the_material_and_displaces_an_interface() {
        let cells = [6, 7, 8];
        let n: usize = cells.iter().product();
        // Attenuation 2 for x ≥ 4 (a planar interface across x), 0 below: a volume of twice the
        // cells on each axis averages back to it, negative voxels taken as zero.
        let vol = ndarray::Array3::from_shape_fn(
            (12, 14, 16),
            |(_, _, x)| {
                if x >= 8 { 2.0f32 } else { -0.5 }
            },
        );
        let mu = CellField {
            cells,
            values: cell_means(&vol, cells),
        };
        let at = |z: usize, y: usize, x: usize| (z * 7 + y) * 8 + x;
        assert_eq!((mu.values[at(2, 3, 3)], mu.values[at(2, 3, 4)]), (0.0, 2.0));
        // The gradient in units of the cell: a jump of 2 over the central difference's two
        // cells, one-sided (its full jump) nowhere else than at the faces, none across y and z.
        let g = mu.gradient();
        assert_eq!(
            (g[2][at(2, 3, 3)], g[2][at(2, 3, 4)], g[2][at(2, 3, 6)]),
            (1.0, 1.0, 0.0)
        );
        assert!(g[0].iter().chain(&g[1]).all(|&v| v == 0.0));
        let smooth = GaussianBlur::new(cells, [0.7, 0.7, 0.7]);
        let wide = GaussianBlur::new(cells, [1.5, 1.5, 1.5]);
        let prior = crate::ResidualPrior {
            uniform: 0.0,
            relative: 1.0,
            gradient: 0.5,
            displacement: 3.0,
            ..crate::ResidualPrior::default()
        };
        let terms = prior_terms(prior.own(), &mu, Some(&smooth), Some(&wide));
        // Relative, gradient, and a displacement per axis; the maps are w / μ̄ (μ̄ = 2) times
        // theirs.
        assert_eq!(terms.len(), 5);
        let map = |k: usize| terms[k].map.as_ref().expect("a map");
        assert_eq!(
            (
                map(0)[at(0, 0, 5)],
                map(1)[at(0, 0, 4)],
                map(4)[at(0, 0, 4)]
            ),
            (1.0, 0.25, 1.5)
        );
        let op = banded(400, n);
        let b = Structured {
            op: &op,
            terms: &terms,
            cells: n,
        };
        assert_eq!(sdt_xray::LinearOperator::domain_len(&b), 5 * n);
        let y: Vec<f32> = (0..5 * n).map(|i| ((i * 37) % 19) as f32 - 9.0).collect();
        let r: Vec<f32> = (0..400).map(|i| ((i * 11) % 7) as f32 - 3.0).collect();
        let (mut fy, mut br) = (vec![0.0f32; 400], vec![0.0f32; 5 * n]);
        b.forward(&y, &mut fy);
        b.adjoint(&r, &mut br);
        let (lhs, rhs) = (sdt_xray::dot_f64(&fy, &r), sdt_xray::dot_f64(&y, &br));
        assert!(
            (lhs - rhs).abs() < 1e-5 * lhs.abs().max(1.0),
            "{lhs} against {rhs}"
        );
        // The forward map is the projection of the cells it hands back.
        let mut direct = vec![0.0f32; 400];
        op.forward(&b.cells_of(&y), &mut direct);
        assert_eq!(direct, fy);
        // Without a uniform term nothing lands where there is neither material nor interface.
        let cells_y = b.cells_of(&y);
        for x in 0..2 {
            assert!(cells_y[at(3, 3, x)] == 0.0, "{}", cells_y[at(3, 3, x)]);
        }
        // The x displacement's term alone, at a uniform field: only the interface's cells
        // change, in proportion to ∂μ/∂x (the prior is symmetric, so u's sign is its own).
        let only = Structured {
            op: &op,
            terms: &terms[4..5],
            cells: n,
        };
        let push = only.cells_of(&vec![1.0; n]);
        assert!(push[at(3, 3, 3)] > 0.0 && push[at(3, 3, 4)] > 0.0);
        assert_eq!(push[at(3, 3, 0)], 0.0);
        // The plain prior is the uniform term alone.
        assert!(!crate::ResidualPrior::default().is_plain());
        let plain = crate::ResidualPrior {
            relative: 0.0,
            displacement: 0.0,
            shared_relative: 0.0,
            shared_displacement: 0.0,
            ..crate::ResidualPrior::default()
        };
        assert!(plain.is_plain());
        assert!(
            !crate::ResidualPrior {
                relative: 1.0,
                ..plain
            }
            .is_plain()
        );
        assert!(
            !crate::ResidualPrior {
                shared_uniform: 1.0,
                ..plain
            }
            .is_plain()
        );
        assert_eq!(prior_terms(plain.own(), &mu, Some(&smooth), None).len(), 1);
    }

    /// A projector whose rows see only the cells `lo..hi` (four neighbours a row).
    fn seeing(rows: usize, n: usize, lo: usize, hi: usize, seed: u64) -> SparseOperator {
        let mut state = seed;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as f32 / (1u64 << 31) as f32
        };
        let rows = (0..rows)
            .map(|r| {
                let start = lo + (r * 7) % (hi - lo - 3);
                (0..4).map(|k| ((start + k) as u32, 0.2 + next())).collect()
            })
            .collect();
        SparseOperator::from_rows(n, rows)
    }

    #[test]
    fn a_shared_term_is_an_adjoint_pair_and_recovers_what_no_single_frame_sees() {
        let n = 120;
        let half = n / 2;
        // Frame 0 sees the first half of the cells, frame 1 the second: a field fixed in space
        // is seen whole only by both together. The material doubles from frame 0 to frame 1.
        let ops: [SharedOperator; 2] = [
            Arc::new(seeing(300, n, 0, half, 7)),
            Arc::new(seeing(300, n, half, n, 11)),
        ];
        let maps = [vec![1.0f32; n], vec![2.0f32; n]];
        let field: Vec<f32> = (0..n).map(|i| ((i as f32) * 0.37).sin()).collect();
        let frame = |f: usize, own: bool| {
            let cells: Vec<f32> = field.iter().map(|&v| v * maps[f][0]).collect();
            let mut data = vec![0.0f32; 300];
            ops[f].forward(&cells, &mut data);
            FrameData {
                terms: if own {
                    vec![Term {
                        blur: None,
                        map: None,
                    }]
                } else {
                    vec![]
                },
                shared: vec![Term {
                    blur: None,
                    map: Some(maps[f].clone()),
                }],
                residual: data,
                w: None,
                variance: None,
            }
        };
        // The joint operator with own terms beside the shared one: an adjoint pair, whose
        // forward map is each frame's projection of its own cells.
        let own: Vec<Vec<Term>> = (0..2).map(|f| frame(f, true).terms).collect();
        let joint = Joint {
            frames: (0..2)
                .map(|f| JointFrame {
                    op: Structured {
                        op: ops[f].as_ref(),
                        terms: &own[f],
                        cells: n,
                    },
                    maps: vec![Some(maps[f].clone())],
                    range: 300,
                })
                .collect(),
            blurs: vec![None],
            cells: n,
        };
        assert_eq!((joint.domain_len(), joint.range_len()), (3 * n, 600));
        let x: Vec<f32> = (0..3 * n).map(|i| ((i * 37) % 19) as f32 - 9.0).collect();
        let y: Vec<f32> = (0..600).map(|i| ((i * 11) % 7) as f32 - 3.0).collect();
        let (mut fx, mut ay) = (vec![0.0f32; 600], vec![0.0f32; 3 * n]);
        joint.forward(&x, &mut fx);
        joint.adjoint(&y, &mut ay);
        let (lhs, rhs) = (sdt_xray::dot_f64(&fx, &y), sdt_xray::dot_f64(&x, &ay));
        assert!((lhs - rhs).abs() < 1e-5 * lhs.abs(), "{lhs} against {rhs}");
        let blurred = joint.blurred(&x);
        for f in 0..2 {
            let cells = joint.frame_cells(f, &x, &blurred);
            let expect: Vec<f32> = (0..n)
                .map(|i| x[f * n + i] + maps[f][i] * x[2 * n + i])
                .collect();
            assert_eq!(cells, expect);
            let mut direct = vec![0.0f32; 300];
            ops[f].forward(&cells, &mut direct);
            assert_eq!(direct, fx[f * 300..(f + 1) * 300]);
        }
        // Under a blur too (the shared block blurred once for both frames).
        let blur = GaussianBlur::new([4, 5, 6], [0.8, 0.8, 0.8]);
        let blurred_joint = Joint {
            blurs: vec![Some(&blur)],
            ..joint
        };
        blurred_joint.forward(&x, &mut fx);
        blurred_joint.adjoint(&y, &mut ay);
        let (lhs, rhs) = (sdt_xray::dot_f64(&fx, &y), sdt_xray::dot_f64(&x, &ay));
        assert!((lhs - rhs).abs() < 1e-5 * lhs.abs(), "{lhs} against {rhs}");
        // The shared field alone, from both frames' noise-free data: each frame's cells are the
        // field times its map everywhere, the half its own views never see included.
        let frames = (0..2)
            .map(|f| (f, 1, ops[f].clone(), frame(f, false)))
            .collect();
        let (cells, log) = shared_solve(frames, n, 1e-6, 0.0);
        assert_eq!(log.len(), 2);
        assert_eq!(log[0].products, log[1].products);
        for (f, c) in &cells {
            let err = c
                .iter()
                .zip(&field)
                .map(|(&g, &v)| (g - v * maps[*f][0]).abs())
                .fold(0.0f32, f32::max);
            assert!(err < 0.02, "frame {f}: {err}");
        }
        // One frame alone cannot: its solve leaves the unseen half at zero.
        let alone = vec![(0, 1, ops[0].clone(), frame(0, false))];
        let (cells, _) = shared_solve(alone, n, 1e-6, 0.0);
        assert!(cells[0].1[half..].iter().all(|&v| v == 0.0));
    }

    #[test]
    fn the_abel_starts_normal_equations_are_solved_for_every_column() {
        // A tridiagonal SPD matrix as linear interpolation between nodes makes, two columns.
        let a0 = [2.0, 0.5, 0.0, 0.5, 1.5, 0.25, 0.0, 0.25, 1.0];
        let x = [1.0, -2.0, 0.5, 3.0, -1.0, 4.0];
        let mut b = vec![0.0; 6];
        for i in 0..3 {
            for c in 0..2 {
                b[i * 2 + c] = (0..3).map(|k| a0[i * 3 + k] * x[k * 2 + c]).sum();
            }
        }
        let mut a = a0;
        let got = solve_spd(&mut a, 3, b, 2).unwrap();
        for (g, w) in got.iter().zip(x) {
            assert!((g - w).abs() < 1e-12, "{got:?}");
        }
        let mut singular = [1.0, 1.0, 1.0, 1.0];
        assert!(solve_spd(&mut singular, 2, vec![1.0, 1.0], 1).is_err());
    }
}
