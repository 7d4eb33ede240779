//! What training and fine-tuning share: the fitting problem, the per-iteration losses of both
//! models, rendering of whole images and volumes, and the optimisation loop.

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use ndarray::{Array3, s};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::FieldError;
use crate::data::Sequence;
use crate::loss::{SsimFilter, image_loss};
use crate::model::{Layout, Weights};
use crate::paper::{PaperLatents, PaperLayout, PaperNet, PixelRay};
use crate::physics::{self, FrameRequest, PhysicsLatents, PhysicsLayout, PhysicsNet, PhysicsOps};

/// The data a fit sees: latent row `i` belongs to `sequences[i]`, which contributes the views
/// `views[i][frame]` of each frame.
pub(crate) struct Problem<'a> {
    pub sequences: Vec<&'a Sequence>,
    pub views: Vec<Vec<Vec<usize>>>,
    pub peak: f64,
}

impl Problem<'_> {
    fn frames(&self) -> Vec<(usize, usize)> {
        let mut out = vec![];
        for (i, v) in self.views.iter().enumerate() {
            for (t, views) in v.iter().enumerate() {
                if !views.is_empty() {
                    out.push((i, t));
                }
            }
        }
        out
    }
    fn images(&self) -> Vec<(usize, usize, usize)> {
        let mut out = vec![];
        for (i, v) in self.views.iter().enumerate() {
            for (t, views) in v.iter().enumerate() {
                out.extend(views.iter().map(|&view| (i, t, view)));
            }
        }
        out
    }
}

/// Loss weights of a fit.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LossWeights {
    pub mse: f64,
    pub ssim: f64,
    pub residual: f64,
    pub latent: f64,
}

/// A model bound to its operators, ready to compute losses (one per fit: the size difference of
/// the variants does not matter).
#[allow(clippy::large_enum_variant)]
pub(crate) enum Bound {
    Paper(PaperLayout),
    Default(PhysicsLayout, PhysicsOps),
}

impl Bound {
    pub(crate) fn new(layout: &Layout) -> Self {
        match layout {
            Layout::Paper(l) => Bound::Paper(l.clone()),
            Layout::Default(l) => Bound::Default(*l, PhysicsOps::new(*l)),
        }
    }
}

fn pick<T: Copy>(items: &[T], n: usize, rng: &mut ChaCha8Rng) -> Vec<T> {
    if n >= items.len() {
        return items.to_vec();
    }
    // Partial Fisher–Yates: n distinct items.
    let mut idx: Vec<usize> = (0..items.len()).collect();
    for i in 0..n {
        let j = rng.random_range(i..items.len());
        idx.swap(i, j);
    }
    idx[..n].iter().map(|&i| items[i]).collect()
}

fn tensor3(data: Vec<f32>, shape: [usize; 3], device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(data, shape), device)
}

/// The physics model's loss for one batch of frames.
#[allow(clippy::too_many_arguments)]
fn physics_loss(
    layout: &PhysicsLayout,
    ops: &PhysicsOps,
    net: &PhysicsNet,
    lat: &PhysicsLatents,
    problem: &Problem,
    frames: &[(usize, usize)],
    w: LossWeights,
    device: &Device,
) -> Result<(Tensor<1>, Tensor<1>), FieldError> {
    let mut requests = vec![];
    let mut target = vec![];
    for &(i, t) in frames {
        let seq = problem.sequences[i];
        let views = &problem.views[i][t];
        let mut vo = vec![];
        for &v in views {
            vo.push(ops.view(&seq.geometry, v)?);
            target.extend(
                seq.image(t, v)
                    .iter()
                    .map(|&p| (f64::from(p) / problem.peak) as f32),
            );
        }
        requests.push(FrameRequest {
            latent: i,
            time: seq.times[t],
            views: vo,
        });
    }
    let det = problem.sequences[0].geometry.detector();
    let (nv, nu) = (det.nv, det.nu);
    let rows = target.len() / (nv * nu);
    let pred = physics::render(ops, net, lat, &requests, device) / (problem.peak as f32);
    let pred = pred.reshape([rows, nv, nu]);
    let target = tensor3(target, [rows, nv, nu], device);
    let mse = (pred.clone() - target.clone()).square().mean();
    let ssim_w = if nv >= 11 && nu >= 11 { w.ssim } else { 0.0 };
    let mut loss = image_loss(
        pred,
        target,
        &SsimFilter::new(nv, nu, device),
        w.mse,
        ssim_w,
    );
    if w.residual > 0.0 && layout.residual_cells.is_some() {
        loss = loss + physics::residual_penalty(lat) * w.residual;
    }
    if w.latent > 0.0 {
        let pen = lat.shape.val().square().mean() + lat.appearance.val().square().mean();
        loss = loss + pen * (0.5 * w.latent);
    }
    Ok((loss, mse))
}

/// The paper model's loss for one batch of image patches.
#[allow(clippy::too_many_arguments)]
fn paper_loss(
    layout: &PaperLayout,
    net: &PaperNet,
    lat: &PaperLatents,
    problem: &Problem,
    images: &[(usize, usize, usize)],
    w: LossWeights,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> (Tensor<1>, Tensor<1>) {
    let det = problem.sequences[0].geometry.detector();
    let (pv, pu) = (
        layout.config.patch.min(det.nv),
        layout.config.patch.min(det.nu),
    );
    let mut pixels = vec![];
    let mut owners = vec![];
    let mut target = vec![];
    for &(i, t, view) in images {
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
                target.push((f64::from(seq.projections[[t, view, iv, iu]]) / problem.peak) as f32);
            }
        }
    }
    let mut jitter = || rng.random::<f64>();
    let batch = layout.sample_rays(
        &pixels,
        |k| &problem.sequences[owners[k]].geometry,
        Some(&mut jitter),
    );
    let pred = layout.render(net, lat, &batch, device) / (problem.peak as f32);
    let b = images.len();
    let pred = pred.reshape([b, pv, pu]);
    let target = tensor3(target, [b, pv, pu], device);
    let mse = (pred.clone() - target.clone()).square().mean();
    let ssim_w = if pv >= 11 && pu >= 11 { w.ssim } else { 0.0 };
    let mut loss = image_loss(
        pred,
        target,
        &SsimFilter::new(pv, pu, device),
        w.mse,
        ssim_w,
    );
    if w.latent > 0.0 {
        let pen = lat.shape.val().square().sum() + lat.appearance.val().square().sum();
        loss = loss + pen * (0.5 * w.latent);
    }
    (loss, mse)
}

/// The loss of iteration `iteration` (its batch drawn from `seed` and `iteration` only, so a
/// resumed run draws the same batches).
#[allow(clippy::too_many_arguments)]
pub(crate) fn iteration_loss(
    bound: &Bound,
    weights: &Weights,
    problem: &Problem,
    batch: usize,
    w: LossWeights,
    seed: u64,
    iteration: usize,
    device: &Device,
) -> Result<(Tensor<1>, Tensor<1>), FieldError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(iteration as u64);
    match (bound, weights) {
        (Bound::Default(layout, ops), Weights::Default(net, lat)) => {
            let frames = pick(&problem.frames(), batch, &mut rng);
            physics_loss(layout, ops, net, lat, problem, &frames, w, device)
        }
        (Bound::Paper(layout), Weights::Paper(net, lat)) => {
            let images = pick(&problem.images(), batch, &mut rng);
            Ok(paper_loss(
                layout, net, lat, problem, &images, w, &mut rng, device,
            ))
        }
        _ => Err(FieldError::Data("model layout and weights disagree".into())),
    }
}

/// Render views `views` of frame `t` of `seq` with latent row `latent`: `[views, nv, nu]` in
/// projection units.
pub(crate) fn render_views(
    bound: &Bound,
    weights: &Weights,
    seq: &Sequence,
    latent: usize,
    t: usize,
    views: &[usize],
    device: &Device,
) -> Result<Array3<f32>, FieldError> {
    let det = seq.geometry.detector();
    let (nv, nu) = (det.nv, det.nu);
    let data: Vec<f32> = match (bound, weights) {
        (Bound::Default(_, ops), Weights::Default(net, lat)) => {
            let vo = views
                .iter()
                .map(|&v| ops.view(&seq.geometry, v))
                .collect::<Result<Vec<_>, _>>()?;
            let req = [FrameRequest {
                latent,
                time: seq.times[t],
                views: vo,
            }];
            to_vec(physics::render(ops, net, lat, &req, device))?
        }
        (Bound::Paper(layout), Weights::Paper(net, lat)) => {
            let mut out = Vec::with_capacity(views.len() * nv * nu);
            let pixels: Vec<PixelRay> = views
                .iter()
                .flat_map(|&view| {
                    (0..nv * nu).map(move |p| PixelRay {
                        latent,
                        time: seq.times[t],
                        view,
                        iv: p / nu,
                        iu: p % nu,
                    })
                })
                .collect();
            for chunk in pixels.chunks(2048) {
                let batch = layout.sample_rays(chunk, |_| &seq.geometry, None);
                out.extend(to_vec(layout.render(net, lat, &batch, device))?);
            }
            out
        }
        _ => return Err(FieldError::Data("model layout and weights disagree".into())),
    };
    Array3::from_shape_vec((views.len(), nv, nu), data).map_err(|e| FieldError::Data(e.to_string()))
}

/// The reconstructed volume `[z, y, x]` at time `time` of latent row `latent`.
pub(crate) fn render_volume(
    bound: &Bound,
    weights: &Weights,
    latent: usize,
    time: f64,
    device: &Device,
) -> Result<Array3<f32>, FieldError> {
    match (bound, weights) {
        (Bound::Default(_, ops), Weights::Default(net, lat)) => {
            physics::volume(ops, net, lat, latent, time, device)
        }
        (Bound::Paper(layout), Weights::Paper(net, lat)) => {
            let g = layout.grid;
            let e = layout.encoding_len();
            let mut out = Vec::with_capacity(g.len());
            let n = g.len();
            let chunk = 16384;
            let mut start = 0;
            while start < n {
                let end = (start + chunk).min(n);
                let mut enc = Vec::with_capacity((end - start) * e);
                for v in start..end {
                    layout.encode_point(g.voxel_centre(v), time, &mut enc);
                }
                let m = end - start;
                let enc = Tensor::<2>::from_data(TensorData::new(enc, [m, e]), device);
                let owners = Tensor::<1, Int>::from_data(
                    TensorData::new(vec![latent as i64; m], [m]),
                    device,
                );
                out.extend(to_vec(layout.density(net, lat, enc, owners).reshape([m]))?);
                start = end;
            }
            Array3::from_shape_vec((g.nz, g.ny, g.nx), out)
                .map_err(|e| FieldError::Data(e.to_string()))
        }
        _ => Err(FieldError::Data("model layout and weights disagree".into())),
    }
}

pub(crate) fn to_vec<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, FieldError> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .map_err(|e| FieldError::Data(format!("{e:?}")))
}

/// Threshold of inclusion detection: the mean residual along the rays through a candidate
/// centre, as a fraction of the projection peak.
const DETECTION_THRESHOLD: f64 = 0.02;

/// Place the inclusions of every latent row of `problem` (default model with inclusions; other
/// weights are returned unchanged).
///
/// The residual `data − model` of every fitted view is back-projected through the voxel
/// projector and summed over the row's views and frames (inclusions are fixed in time, so every
/// view adds evidence at the same place), and its azimuthal mean is subtracted (what an
/// axisymmetric misfit leaves is a ring, which the profile must fix, not an inclusion). The
/// maximum inside the material, divided by the number of images and the voxel size, is the
/// excess mean residual along the rays through that voxel;
/// if it exceeds [`DETECTION_THRESHOLD`] of the peak an inclusion is switched on there with a
/// radius of 2 voxels and the density that explains that residual, and the neighbourhood is
/// cleared before the next one is sought. Rows with no evidence keep their inclusions off.
pub(crate) fn detect_inclusions(
    bound: &Bound,
    weights: Weights,
    problem: &Problem,
    device: &Device,
) -> Result<Weights, FieldError> {
    let (Bound::Default(layout, ops), Weights::Default(_, lat)) = (bound, &weights) else {
        return Ok(weights);
    };
    if layout.inclusions == 0 {
        return Ok(weights);
    }
    let g = layout.grid;
    let (mut values, dims) = physics::inclusion_values(lat);
    let [rows, k_max, cols] = dims;
    for (row, seq) in problem.sequences.iter().enumerate().take(rows) {
        let mut bp = vec![0.0f32; g.len()];
        let mut images = 0usize;
        let mut first = None;
        for (t, views) in problem.views[row].iter().enumerate() {
            if views.is_empty() {
                continue;
            }
            first.get_or_insert(t);
            let pred = render_views(bound, &weights, seq, row, t, views, device)?;
            let truth = truth_views(seq, t, views);
            for (k, &v) in views.iter().enumerate() {
                let vo = ops.view(&seq.geometry, v)?;
                let Some(proj) = vo.volume else { continue };
                let res: Vec<f32> = truth
                    .index_axis(ndarray::Axis(0), k)
                    .iter()
                    .zip(pred.index_axis(ndarray::Axis(0), k).iter())
                    .map(|(a, b)| a - b)
                    .collect();
                let mut back = vec![0.0f32; g.len()];
                proj.adjoint(&res, &mut back);
                for (a, b) in bp.iter_mut().zip(back) {
                    *a += b;
                }
                images += 1;
            }
        }
        let Some(t0) = first else { continue };
        if images == 0 {
            continue;
        }
        // Only what symmetry cannot explain: subtract the back-projection's azimuthal mean
        // (rings one voxel wide per z slice), so that an axisymmetric misfit of the profile
        // (a ring) is never taken for an inclusion. A ball on the axis is axisymmetric itself
        // and left to the profile.
        let nb = (g.nx / 2 + 2).max(2);
        let ring = |v: usize| {
            let p = g.voxel_centre(v);
            let b = (p[0].hypot(p[1]) / g.dx) as usize;
            (v / (g.ny * g.nx)) * nb + b.min(nb - 1)
        };
        let mut sum = vec![0.0f64; g.nz * nb];
        let mut count = vec![0usize; g.nz * nb];
        for (v, &b) in bp.iter().enumerate() {
            sum[ring(v)] += f64::from(b);
            count[ring(v)] += 1;
        }
        for (v, b) in bp.iter_mut().enumerate() {
            let k = ring(v);
            *b -= (sum[k] / count[k] as f64) as f32;
        }
        let vol = render_volume(bound, &weights, row, seq.times[t0], device)?;
        let vol = vol.as_slice().unwrap_or(&[]);
        let margin = 2.0 * g.dx;
        let inside = |v: usize| {
            let p = g.voxel_centre(v);
            let k = v / (g.ny * g.nx);
            p[0].hypot(p[1]) < layout.radius - margin && k >= 2 && k + 2 < g.nz
        };
        for k in 0..k_max {
            let best = (0..g.len())
                .filter(|&v| inside(v))
                .max_by(|&a, &b| bp[a].total_cmp(&bp[b]).then(b.cmp(&a)));
            let Some(v) = best else { break };
            let mean_residual = f64::from(bp[v]) / images as f64 / g.dx;
            if !(mean_residual > DETECTION_THRESHOLD * problem.peak) {
                break;
            }
            let c = g.voxel_centre(v);
            let radius = 2.0 * g.dx;
            let density =
                f64::from(vol.get(v).copied().unwrap_or(0.0)) + mean_residual / (2.0 * radius);
            let p = layout.inclusion_params(c, radius, density);
            let at = (row * k_max + k) * cols;
            values[at..at + cols].copy_from_slice(&p);
            // Clear the neighbourhood before looking for the next one.
            let clear = 3.0 * radius;
            for (u, b) in bp.iter_mut().enumerate() {
                if physics::distance(g.voxel_centre(u), c) < clear {
                    *b = f32::NEG_INFINITY;
                }
            }
        }
    }
    let Weights::Default(net, lat) = weights else {
        unreachable!()
    };
    let id = lat.inclusion.id.val();
    let t = Tensor::<3>::from_data(TensorData::new(values, dims), device);
    let lat = PhysicsLatents {
        inclusion: crate::model::param(t, id),
        ..lat
    };
    Ok(Weights::Default(net, lat))
}

/// Fresh Adam optimisers for network and latents.
pub(crate) fn optimisers() -> (ModuleOptimizer, ModuleOptimizer) {
    (AdamConfig::new().init(), AdamConfig::new().init())
}

/// One Adam step on the latents (and on the network unless `frozen`).
pub(crate) fn step(
    weights: Weights,
    loss: Tensor<1>,
    opt_net: &mut ModuleOptimizer,
    opt_lat: &mut ModuleOptimizer,
    lr_net: f64,
    lr_lat: f64,
    frozen: bool,
) -> Weights {
    let mut grads = loss.backward();
    #[allow(clippy::too_many_arguments)]
    fn upd<N: Module, L: Module>(
        net: N,
        lat: L,
        grads: &mut burn::tensor::Gradients,
        on: &mut ModuleOptimizer,
        ol: &mut ModuleOptimizer,
        lr_net: f64,
        lr_lat: f64,
        frozen: bool,
    ) -> (N, L) {
        let gl = GradientsParams::from_module(grads, &lat);
        let net = if frozen {
            net
        } else {
            let gn = GradientsParams::from_module(grads, &net);
            on.step(lr_net, net, gn)
        };
        (net, ol.step(lr_lat, lat, gl))
    }
    match weights {
        Weights::Paper(n, l) => {
            let (n, l) = upd(n, l, &mut grads, opt_net, opt_lat, lr_net, lr_lat, frozen);
            Weights::Paper(n, l)
        }
        Weights::Default(n, l) => {
            let (n, l) = upd(n, l, &mut grads, opt_net, opt_lat, lr_net, lr_lat, frozen);
            Weights::Default(n, l)
        }
    }
}

/// The frames' images of `seq` for `views`, `[views, nv, nu]`.
pub(crate) fn truth_views(seq: &Sequence, t: usize, views: &[usize]) -> Array3<f32> {
    let det = seq.geometry.detector();
    let mut out = Array3::zeros((views.len(), det.nv, det.nu));
    for (k, &v) in views.iter().enumerate() {
        out.slice_mut(s![k, .., ..]).assign(&seq.image(t, v));
    }
    out
}
