//! The paper-parity model: a MedNeRF-style positional-encoding MLP `F(x, y, z, t; z_shape, z_app)`
//! rendered by sampling along exactly the rays of the acquisition geometry.
//!
//! The shape code enters with the encoded input (GRAF's conditioning), the appearance code is added
//! before the last hidden layer, a skip connection re-enters the encoding at the middle layer, and
//! the output is a non-negative attenuation `m·softplus(·)`. A ray's value is `Σ μ(pᵢ)·Δ` over
//! `samples_per_ray` stratified samples (jittered per iteration) of its chord through the box;
//! images and fine-tuning scores are rendered at the midpoints of `render_samples` segments.

use burn::module::Param;
use burn::prelude::*;
use burn::tensor::activation::{relu, softplus};
use ndarray::Array3;
use rand::{Rng, RngExt};
use rand_chacha::ChaCha8Rng;
use sdt_xray::{Geometry, VolumeGrid};
use serde::{Deserialize, Serialize};

use crate::loss::{SsimFilter, image_loss};
use crate::model::{FieldModel, Loss, Objective, Schedule, Weights, param, to_vec};
use crate::problem::{Problem, pick};
use crate::time_axis::TimeAxis;
use crate::{FieldError, ModelKind, PaperConfig, Sequence, TrainConfig, TrainingSet};

/// A dense layer `y = x W + b`.
#[derive(Module, Debug)]
pub struct Dense {
    /// `[in, out]`.
    pub weight: Param<Tensor<2>>,
    /// `[out]`.
    pub bias: Param<Tensor<1>>,
}

impl Dense {
    fn new(rng: &mut impl Rng, fan_in: usize, fan_out: usize, id: u64, device: &Device) -> Self {
        // He-uniform initialisation from the crate's own seeded generator (deterministic).
        let a = (6.0 / fan_in as f64).sqrt() as f32;
        let w: Vec<f32> = (0..fan_in * fan_out)
            .map(|_| (rng.random::<f32>() * 2.0 - 1.0) * a)
            .collect();
        Self {
            weight: param(
                Tensor::from_data(TensorData::new(w, [fan_in, fan_out]), device),
                id,
            ),
            bias: param(Tensor::zeros([fan_out], device), id + 1),
        }
    }
    fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        x.matmul(self.weight.val()) + self.bias.val().unsqueeze_dim::<2>(0)
    }
}

/// The shared network.
#[derive(Module, Debug)]
pub struct PaperNet {
    /// Encoded input → hidden.
    pub input: Dense,
    /// Shape code → hidden (added to the first layer).
    pub shape_in: Dense,
    /// Hidden layers.
    pub hidden: Vec<Dense>,
    /// Skip connection of the encoded input into the middle layer.
    pub skip: Dense,
    /// Appearance code → last hidden layer.
    pub app_in: Dense,
    /// Hidden → attenuation.
    pub output: Dense,
}

/// Per-sequence latent codes.
#[derive(Module, Debug)]
pub struct PaperLatents {
    /// `[sequence, shape_latent]`.
    pub shape: Param<Tensor<2>>,
    /// `[sequence, appearance_latent]`.
    pub appearance: Param<Tensor<2>>,
}

/// Sizes and constants of a paper model (serialised with it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PaperLayout {
    /// The settings.
    pub config: PaperConfig,
    /// The volume grid (its box normalises the coordinates).
    pub grid: VolumeGrid,
    /// Time normalisation.
    pub time: TimeAxis,
    /// Attenuation scale `m`.
    pub mu_scale: f64,
}

impl PaperLayout {
    /// Length of the encoded input.
    pub fn encoding_len(&self) -> usize {
        4 * (1 + 2 * self.config.frequencies)
    }

    /// A fresh network.
    pub fn init_net(&self, rng: &mut impl Rng, device: &Device) -> PaperNet {
        let c = &self.config;
        let e = self.encoding_len();
        let mut output = Dense::new(rng, c.width, 1, 1, device);
        // Start near a uniform attenuation of about half the scale: softplus(b) = 0.5.
        let b0 = (0.5f64.exp() - 1.0).ln() as f32;
        output.bias = param(Tensor::from_data(TensorData::new(vec![b0], [1]), device), 2);
        PaperNet {
            input: Dense::new(rng, e, c.width, 3, device),
            shape_in: Dense::new(rng, c.shape_latent, c.width, 5, device),
            hidden: (0..c.depth - 1)
                .map(|k| Dense::new(rng, c.width, c.width, 100 + 2 * k as u64, device))
                .collect(),
            skip: Dense::new(rng, e, c.width, 7, device),
            app_in: Dense::new(rng, c.appearance_latent, c.width, 9, device),
            output,
        }
    }

    /// Latents for `n` sequences, small random values (as GRAF/MedNeRF initialise codes).
    pub fn init_latents(&self, n: usize, rng: &mut impl Rng, device: &Device) -> PaperLatents {
        let mk = |rng: &mut dyn FnMut() -> f32, d: usize, id: u64| {
            let v: Vec<f32> = (0..n * d).map(|_| rng()).collect();
            param(Tensor::from_data(TensorData::new(v, [n, d]), device), id)
        };
        let mut g = || (rng.random::<f32>() * 2.0 - 1.0) * 0.1;
        let shape = mk(&mut g, self.config.shape_latent, 1001);
        PaperLatents {
            shape,
            appearance: mk(&mut g, self.config.appearance_latent, 1002),
        }
    }

    pub(crate) fn encode_point(&self, p: [f64; 3], t: f64, out: &mut Vec<f32>) {
        let (lo, hi) = (self.grid.lower(), self.grid.upper());
        let q = [
            2.0 * (p[0] - lo[0]) / (hi[0] - lo[0]) - 1.0,
            2.0 * (p[1] - lo[1]) / (hi[1] - lo[1]) - 1.0,
            2.0 * (p[2] - lo[2]) / (hi[2] - lo[2]) - 1.0,
            self.time.normalised(t),
        ];
        out.extend(q.iter().map(|&v| v as f32));
        for l in 0..self.config.frequencies {
            let f = std::f64::consts::PI * (1u64 << l) as f64;
            for &v in &q {
                let (s, c) = (f * v).sin_cos();
                out.push(s as f32);
                out.push(c as f32);
            }
        }
    }
}

/// The rays of one batch: encoded samples, their owners and their step lengths.
#[derive(Debug, Clone)]
pub(crate) struct RayBatch {
    /// Encoded samples `[rays·samples, encoding]`, row-major.
    pub encoded: Vec<f32>,
    /// Step length of each ray `[rays]` (0 for a ray that misses the box).
    pub steps: Vec<f32>,
    /// Latent row of each ray.
    pub ray_latent: Vec<i64>,
    /// Number of rays.
    pub rays: usize,
    /// Samples per ray.
    pub samples: usize,
}

/// One pixel ray to render.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PixelRay {
    pub latent: usize,
    pub time: f64,
    pub view: usize,
    pub iv: usize,
    pub iu: usize,
}

impl PaperLayout {
    /// Sample the rays of `pixels` (geometry per ray via `geometry_of`), jittered by `rng` (or
    /// at segment midpoints when `rng` is `None`).
    pub(crate) fn sample_rays<'g>(
        &self,
        pixels: &[PixelRay],
        geometry_of: impl Fn(usize) -> &'g Geometry,
        rng: Option<&mut dyn FnMut() -> f64>,
    ) -> RayBatch {
        let k = match (&rng, self.config.render_samples) {
            (None, n) if n > 0 => n,
            _ => self.config.samples_per_ray,
        };
        let e = self.encoding_len();
        let mut encoded = Vec::with_capacity(pixels.len() * k * e);
        let mut steps = Vec::with_capacity(pixels.len());
        let mut ray_latent = Vec::with_capacity(pixels.len());
        let mut jitter = rng;
        for (i, px) in pixels.iter().enumerate() {
            let g = geometry_of(i).resolved(&self.grid);
            let ray = g.ray(px.view, px.iv, px.iu);
            let clip = ray.clip_grid(&self.grid);
            let (t0, t1) = clip.unwrap_or((0.0, 0.0));
            let step = (t1 - t0) / k as f64;
            for s in 0..k {
                let off = match jitter.as_mut() {
                    Some(f) => f(),
                    None => 0.5,
                };
                self.encode_point(ray.at(t0 + (s as f64 + off) * step), px.time, &mut encoded);
            }
            steps.push(step as f32);
            ray_latent.push(px.latent as i64);
        }
        RayBatch {
            encoded,
            steps,
            ray_latent,
            rays: pixels.len(),
            samples: k,
        }
    }

    /// Attenuation at encoded points `[n, e]` with latent rows `latent` `[n]`.
    pub(crate) fn density(
        &self,
        net: &PaperNet,
        lat: &PaperLatents,
        encoded: Tensor<2>,
        latent: Tensor<1, Int>,
    ) -> Tensor<2> {
        // The codes' layers are linear: apply them once per latent row, then pick rows per point.
        let zs = net
            .shape_in
            .forward(lat.shape.val())
            .select(0, latent.clone());
        let za = net.app_in.forward(lat.appearance.val()).select(0, latent);
        let mut h = relu(net.input.forward(encoded.clone()) + zs);
        let mid = net.hidden.len() / 2;
        let last = net.hidden.len() - 1;
        for (i, layer) in net.hidden.iter().enumerate() {
            let mut z = layer.forward(h);
            if i == mid {
                z = z + net.skip.forward(encoded.clone());
            }
            if i == last {
                z = z + za.clone();
            }
            h = relu(z);
        }
        softplus(net.output.forward(h), 1.0) * (self.mu_scale as f32)
    }

    /// Projections of the rays of `batch`, `[rays]`.
    pub(crate) fn render(
        &self,
        net: &PaperNet,
        lat: &PaperLatents,
        batch: &RayBatch,
        device: &Device,
    ) -> Tensor<1> {
        let k = batch.samples;
        let e = self.encoding_len();
        let n = batch.rays * k;
        let enc = Tensor::<2>::from_data(TensorData::new(batch.encoded.clone(), [n, e]), device);
        let owners: Vec<i64> = batch
            .ray_latent
            .iter()
            .flat_map(|&l| std::iter::repeat_n(l, k))
            .collect();
        let owners = Tensor::<1, Int>::from_data(TensorData::new(owners, [n]), device);
        let mu = self.density(net, lat, enc, owners).reshape([batch.rays, k]);
        let steps = Tensor::<2>::from_data(
            TensorData::new(batch.steps.clone(), [batch.rays, 1]),
            device,
        );
        (mu * steps).sum_dim(1).reshape([batch.rays])
    }
}

/// The mean of the rows of a latent parameter, as a one-row parameter with the same id.
fn mean_row<const D: usize>(p: &Param<Tensor<D>>) -> Param<Tensor<D>> {
    param(p.val().mean_dim(0).detach(), p.id.val())
}

/// Row `i` of a latent parameter, as a one-row parameter with the same id.
fn row<const D: usize>(p: &Param<Tensor<D>>, i: usize) -> Param<Tensor<D>> {
    param(p.val().narrow(0, i, 1).detach(), p.id.val())
}

impl FieldModel for PaperLayout {
    const KIND: ModelKind = ModelKind::Paper;
    type Net = PaperNet;
    type Latents = PaperLatents;
    type Ops = ();

    fn new(cfg: &TrainConfig, set: &TrainingSet, peak: f64) -> Self {
        let s0 = &set.sequences[0];
        PaperLayout {
            config: cfg.paper.clone(),
            grid: s0.grid,
            time: TimeAxis::covering(set, 0, false),
            mu_scale: peak / (2.0 * s0.radius),
        }
    }

    fn schedule(cfg: &TrainConfig) -> Schedule {
        Schedule {
            batch: cfg.paper.images_per_batch,
            lr_network: cfg.paper.lr_network,
            lr_latent: cfg.paper.lr_latent,
        }
    }

    fn init(&self, rows: usize, mut rng: &mut ChaCha8Rng, device: &Device) -> Weights<Self> {
        Weights {
            net: self.init_net(&mut rng, device),
            latents: self.init_latents(rows, &mut rng, device),
        }
    }

    fn bind(&self) {}

    /// A batch of `objective.batch` images, one random square patch of each.
    fn loss(
        &self,
        _ops: &(),
        weights: &Weights<Self>,
        problem: &Problem,
        objective: &Objective,
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Result<Loss, FieldError> {
        let images = pick(&problem.images(), objective.batch, rng);
        let det = problem.sequences[0].geometry.detector();
        let (pv, pu) = (self.config.patch.min(det.nv), self.config.patch.min(det.nu));
        let mut pixels = vec![];
        let mut owners = vec![];
        let mut target = vec![];
        for &(i, t, view) in &images {
            let seq = problem.sequences[i];
            let v0 = rng.random_range(0..=det.nv - pv);
            let u0 = rng.random_range(0..=det.nu - pu);
            for iv in v0..v0 + pv {
                for iu in u0..u0 + pu {
                    pixels.push(PixelRay {
                        latent: i,
                        time: seq.times[t],
                        view,
                        iv,
                        iu,
                    });
                    owners.push(i);
                    target.push(
                        (f64::from(seq.projections[[t, view, iv, iu]]) / problem.peak) as f32,
                    );
                }
            }
        }
        let mut jitter = || rng.random::<f64>();
        let batch = self.sample_rays(
            &pixels,
            |k| &problem.sequences[owners[k]].geometry,
            Some(&mut jitter),
        );
        let (net, lat) = (&weights.net, &weights.latents);
        let pred = self.render(net, lat, &batch, device) / (problem.peak as f32);
        let b = images.len();
        let pred = pred.reshape([b, pv, pu]);
        let target = Tensor::<3>::from_data(TensorData::new(target, [b, pv, pu]), device);
        let mse = (pred.clone() - target.clone()).square().mean();
        let cfg = objective.config;
        let ssim_w = if pv >= 11 && pu >= 11 {
            cfg.ssim_weight
        } else {
            0.0
        };
        let mut total = image_loss(
            pred,
            target,
            &SsimFilter::new(pv, pu, device),
            cfg.mse_weight,
            ssim_w,
        );
        if objective.latent_penalty > 0.0 {
            let pen = lat.shape.val().square().sum() + lat.appearance.val().square().sum();
            total = total + pen * (0.5 * objective.latent_penalty);
        }
        Ok(Loss { total, mse })
    }

    fn render_views(
        &self,
        _ops: &(),
        weights: &Weights<Self>,
        seq: &Sequence,
        latent: usize,
        frame: usize,
        views: &[usize],
        device: &Device,
    ) -> Result<Array3<f32>, FieldError> {
        let det = seq.geometry.detector();
        let (nv, nu) = (det.nv, det.nu);
        let mut out = Vec::with_capacity(views.len() * nv * nu);
        let pixels: Vec<PixelRay> = views
            .iter()
            .flat_map(|&view| {
                (0..nv * nu).map(move |p| PixelRay {
                    latent,
                    time: seq.times[frame],
                    view,
                    iv: p / nu,
                    iu: p % nu,
                })
            })
            .collect();
        for chunk in pixels.chunks(2048) {
            let batch = self.sample_rays(chunk, |_| &seq.geometry, None);
            out.extend(to_vec(self.render(
                &weights.net,
                &weights.latents,
                &batch,
                device,
            ))?);
        }
        Array3::from_shape_vec((views.len(), nv, nu), out)
            .map_err(|e| FieldError::Data(e.to_string()))
    }

    fn volume(
        &self,
        _ops: &(),
        weights: &Weights<Self>,
        latent: usize,
        times: &[f64],
        frame: usize,
        device: &Device,
    ) -> Result<Array3<f32>, FieldError> {
        let time = times[frame];
        let g = self.grid;
        let e = self.encoding_len();
        let mut out = Vec::with_capacity(g.len());
        let n = g.len();
        let chunk = 16384;
        let mut start = 0;
        while start < n {
            let end = (start + chunk).min(n);
            let mut enc = Vec::with_capacity((end - start) * e);
            for v in start..end {
                self.encode_point(g.voxel_centre(v), time, &mut enc);
            }
            let m = end - start;
            let enc = Tensor::<2>::from_data(TensorData::new(enc, [m, e]), device);
            let owners =
                Tensor::<1, Int>::from_data(TensorData::new(vec![latent as i64; m], [m]), device);
            let mu = self.density(&weights.net, &weights.latents, enc, owners);
            out.extend(to_vec(mu.reshape([m]))?);
            start = end;
        }
        Array3::from_shape_vec((g.nz, g.ny, g.nx), out).map_err(|e| FieldError::Data(e.to_string()))
    }

    fn latent_row(&self, latents: &PaperLatents, i: usize) -> PaperLatents {
        PaperLatents {
            shape: row(&latents.shape, i),
            appearance: row(&latents.appearance, i),
        }
    }

    /// The mean of the training codes.
    fn fit_start(&self, training: &PaperLatents) -> PaperLatents {
        PaperLatents {
            shape: mean_row(&training.shape),
            appearance: mean_row(&training.appearance),
        }
    }
}
