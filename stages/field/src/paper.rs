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
use rand::{Rng, RngExt};
use sdt_xray::{Geometry, VolumeGrid};
use serde::{Deserialize, Serialize};

use crate::PaperConfig;
use crate::model::param;
use crate::time_axis::TimeAxis;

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
