//! Rendering of the physics field: the operator cache of a layout, the profile and residual
//! fields of requested frames, the inclusions, and projections and volumes.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use burn::prelude::*;
use burn::tensor::activation::{sigmoid, softplus};
use ndarray::Array3;
use sdt_xray::{AbelOperator, Geometry, ParallelBeam, VolumeProjector};

use super::layout::{INCLUSION_EDGE, INCLUSION_REACH, PhysicsLatents, PhysicsLayout, PhysicsNet};
use crate::FieldError;
use crate::data::distance;
use crate::operator::{
    AxisymmetricSampler, Composed, GridSampler, Sampler, SharedOperator, SparseOperator,
    ray_operator, voxel_operator,
};
use crate::project_op::{OperatorBatch, project};

/// One frame to render: latent row `latent`, time `t`, with the operators of its views.
#[derive(Debug, Clone)]
pub(crate) struct FrameRequest {
    pub latent: usize,
    pub time: f64,
    pub views: Vec<ViewOps>,
}

/// The operators of one view.
#[derive(Clone)]
pub(crate) struct ViewOps {
    pub profile: SharedOperator,
    pub residual: Option<SharedOperator>,
    /// The voxel projector (for inclusions), when the layout has inclusions.
    pub volume: Option<SharedOperator>,
}

impl std::fmt::Debug for ViewOps {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ViewOps")
    }
}

/// Operator cache of a physics layout (built lazily, shared across threads).
pub(crate) struct PhysicsOps {
    pub(super) layout: PhysicsLayout,
    upsample: Option<SharedOperator>,
    views: Mutex<HashMap<(String, u64), ViewOps>>,
}

fn angle_key(theta: f64) -> u64 {
    theta.to_bits()
}

fn geometry_key(g: &Geometry) -> String {
    // Everything but the angles identifies the operator family.
    let d = g.detector();
    match g {
        Geometry::Parallel(_) => format!("p{:?}", d),
        Geometry::Cone(c) => format!("c{:?}{}{}", d, c.source_distance, c.detector_distance),
    }
}

impl PhysicsOps {
    pub(crate) fn new(layout: PhysicsLayout) -> Self {
        let upsample = layout.residual_cells.map(|cells| {
            Arc::new(voxel_operator(
                &layout.grid,
                &GridSampler {
                    grid: layout.grid,
                    cells,
                },
            )) as SharedOperator
        });
        Self {
            layout,
            upsample,
            views: Mutex::new(HashMap::new()),
        }
    }

    /// The operators of view `view` of `geometry`.
    pub(crate) fn view(&self, geometry: &Geometry, view: usize) -> Result<ViewOps, FieldError> {
        let theta = geometry.angles()[view];
        let key = (geometry_key(geometry), angle_key(theta));
        if let Some(v) = self.views.lock().expect("operator cache").get(&key) {
            return Ok(v.clone());
        }
        let l = &self.layout;
        let single = match geometry {
            Geometry::Parallel(p) => Geometry::Parallel(ParallelBeam {
                angles: vec![theta],
                detector: p.detector.clone(),
            }),
            Geometry::Cone(c) => Geometry::Cone(sdt_xray::ConeBeam {
                angles: vec![theta],
                ..c.clone()
            }),
        };
        let dr = l.radius / (l.nr - 1) as f64;
        let profile: SharedOperator = match &single {
            Geometry::Parallel(p) => Arc::new(
                AbelOperator::new(&l.grid, l.nr, dr, &p.detector)
                    .map_err(|e| FieldError::Data(e.to_string()))?,
            ),
            Geometry::Cone(_) => {
                let sampler = AxisymmetricSampler::new(&l.grid, l.nr, l.radius);
                Arc::new(ray_operator(&single, &l.grid, 0, &sampler, l.step_fraction))
            }
        };
        let volume: Option<SharedOperator> = if self.upsample.is_some() || l.inclusions > 0 {
            Some(Arc::new(
                VolumeProjector::new(l.grid, &single)
                    .map_err(|e| FieldError::Data(e.to_string()))?,
            ))
        } else {
            None
        };
        let residual = match (&self.upsample, &volume) {
            (Some(up), Some(proj)) => Some(Arc::new(Composed {
                outer: proj.clone(),
                inner: up.clone(),
            }) as SharedOperator),
            _ => None,
        };
        let ops = ViewOps {
            profile,
            residual,
            volume: (l.inclusions > 0).then_some(volume).flatten(),
        };
        self.views
            .lock()
            .expect("operator cache")
            .insert(key, ops.clone());
        Ok(ops)
    }

    /// The shared upsampling of the residual grid to voxels.
    pub(crate) fn upsample(&self) -> Option<&SharedOperator> {
        self.upsample.as_ref()
    }
}

fn int_tensor(v: Vec<i64>, device: &Device) -> Tensor<1, Int> {
    let n = v.len();
    Tensor::from_data(TensorData::new(v, [n]), device)
}

fn col(v: Vec<f32>, device: &Device) -> Tensor<2> {
    let n = v.len();
    Tensor::from_data(TensorData::new(v, [n, 1]), device)
}

/// Profiles `[frames, z·r]` and residuals `[frames, cells]` (in attenuation units).
pub(crate) fn fields(
    layout: &PhysicsLayout,
    net: &PhysicsNet,
    lat: &PhysicsLatents,
    requests: &[(usize, f64)],
    device: &Device,
) -> (Tensor<2>, Tensor<2>) {
    let nodes = layout.time.nodes;
    let (mut i0, mut i1, mut w1, mut w0, mut s_idx, mut s0, mut s1) =
        (vec![], vec![], vec![], vec![], vec![], vec![], vec![]);
    for &(s, t) in requests {
        let (a, b, w) = layout.time.weights(t);
        i0.push(a as i64);
        i1.push(b as i64);
        w0.push((1.0 - w) as f32);
        w1.push(w as f32);
        s_idx.push(s as i64);
        s0.push((s * nodes + a) as i64);
        s1.push((s * nodes + b) as i64);
    }
    let (w0, w1) = (col(w0, device), col(w1, device));
    let base = net.base.val();
    let [n_lat, _, p] = lat.shape.val().dims();
    let shape = lat.shape.val().reshape([n_lat * nodes, p]);
    let logit0 = base.clone().select(0, int_tensor(i0, device))
        + shape.clone().select(0, int_tensor(s0.clone(), device));
    let logit1 =
        base.select(0, int_tensor(i1, device)) + shape.select(0, int_tensor(s1.clone(), device));
    let logit = logit0 * w0.clone() + logit1 * w1.clone();
    let beta = net.log_sharpness.val().exp().unsqueeze_dim::<2>(0);
    let h = sigmoid(logit * beta);
    let app = lat.appearance.val().select(0, int_tensor(s_idx, device));
    let a = softplus(
        app.matmul(net.app_w.val()) + net.app_b.val().unsqueeze_dim::<2>(0),
        1.0,
    );
    let light = a.clone().slice([0..requests.len(), 0..1]);
    let jump = a.slice([0..requests.len(), 1..2]);
    let m = layout.mu_scale as f32;
    let profile = (light + jump * h) * m;
    if layout.residual_cells.is_none() {
        // No residual: nothing is built from its latent (an unused branch of the autodiff graph
        // would never be freed by a backward pass and slows every later iteration).
        return (profile, Tensor::zeros([requests.len(), 1], device));
    }
    let rl = layout.residual_len();
    let res = lat.residual.val().reshape([n_lat * nodes, rl]);
    let residual = (res.clone().select(0, int_tensor(s0, device)) * w0
        + res.select(0, int_tensor(s1, device)) * w1)
        * m;
    (profile, residual)
}

/// The inclusion latents on the host, row-major, with their dims `[rows, K, 6]`.
pub(crate) fn inclusion_values(lat: &PhysicsLatents) -> (Vec<f32>, [usize; 3]) {
    let t = lat.inclusion.val();
    let dims = t.dims();
    let v = t
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap_or_default();
    (v, dims)
}

/// The voxels (sorted indices) within reach of the switched-on inclusions of rows `latents`: a
/// cube around each ball with room for its soft edge and a voxel's move.
fn inclusion_support(
    layout: &PhysicsLayout,
    values: &[f32],
    k_max: usize,
    cols: usize,
    latents: &[usize],
) -> Vec<usize> {
    let g = layout.grid;
    let mut keep = vec![false; g.len()];
    // Voxels i0..=i1 whose centres x0 + i·h lie within d of c.
    let reach = |c: f64, d: f64, x0: f64, h: f64, n: usize| {
        let i0 = ((c - d - x0) / h).floor().max(0.0) as usize;
        let i1 = ((c + d - x0) / h).ceil().clamp(0.0, (n - 1) as f64) as usize;
        (i0, i1)
    };
    for &row in latents {
        for k in 0..k_max {
            let p = &values[(row * k_max + k) * cols..(row * k_max + k + 1) * cols];
            if p[5] == 0.0 {
                continue;
            }
            let (c, r, _) = layout.inclusion_ball(p);
            let d = r + INCLUSION_REACH * g.dx;
            let (i0, i1) = reach(c[0], d, g.x_centre(0), g.dx, g.nx);
            let (j0, j1) = reach(c[1], d, g.y_centre(0), g.dy, g.ny);
            let (k0, k1) = reach(c[2], d, g.z_centre(0), g.dz, g.nz);
            for kz in k0..=k1 {
                for j in j0..=j1 {
                    for i in i0..=i1 {
                        keep[g.index(kz, j, i)] = true;
                    }
                }
            }
        }
    }
    (0..g.len()).filter(|&v| keep[v]).collect()
}

/// The inclusions' contribution `Σ_k m_k·(ρ_k − μ_axi)` on the voxels of each frame
/// (`[frames, voxels]`) from the frames' profiles `[frames, z·r]`, or `None` when every
/// inclusion of the frames' latent rows is off. Only the voxels near a ball are computed (the
/// soft indicator is below 1e-14 elsewhere) and scattered into the full grid.
fn inclusion_volumes(
    ops: &PhysicsOps,
    lat: &PhysicsLatents,
    profile: Tensor<2>,
    latents: &[usize],
    device: &Device,
) -> Option<Tensor<2>> {
    let layout = &ops.layout;
    if layout.inclusions == 0 {
        return None;
    }
    let (values, [_, k_max, cols]) = inclusion_values(lat);
    let on = |row: usize, k: usize| values[(row * k_max + k) * cols + 5] != 0.0;
    let active: Vec<usize> = (0..k_max)
        .filter(|&k| latents.iter().any(|&row| on(row, k)))
        .collect();
    if active.is_empty() {
        return None;
    }
    let support = inclusion_support(layout, &values, k_max, cols, latents);
    let g = layout.grid;
    let n = support.len();
    let f = latents.len();
    let sampler = AxisymmetricSampler::new(&g, layout.nr, layout.radius);
    let mut rows = Vec::with_capacity(n);
    let mut coords = vec![0.0f32; 3 * n];
    for (q, &v) in support.iter().enumerate() {
        let p = g.voxel_centre(v);
        let mut row = Vec::new();
        sampler.weights(p, 1.0, &mut row);
        rows.push(row);
        for a in 0..3 {
            coords[a * n + q] = p[a] as f32;
        }
    }
    let lift: SharedOperator = Arc::new(SparseOperator::from_rows(sampler.domain_len(), rows));
    let axi = project(profile, &OperatorBatch::new(vec![lift; f]));
    let row = |a: usize| {
        Tensor::<2>::from_data(
            TensorData::new(coords[a * n..(a + 1) * n].to_vec(), [1, n]),
            device,
        )
    };
    let (x, y, z) = (row(0), row(1), row(2));
    let inc = lat.inclusion.val().select(
        0,
        int_tensor(latents.iter().map(|&r| r as i64).collect(), device),
    );
    let zmid = g.z_mid();
    let w = (INCLUSION_EDGE * g.dx) as f32;
    let mut acc: Option<Tensor<2>> = None;
    for k in active {
        let p = inc
            .clone()
            .slice([0..f, k..k + 1, 0..cols])
            .reshape([f, cols]);
        let c = |i: usize| p.clone().slice([0..f, i..i + 1]);
        let dx = x.clone() - c(0) * (g.dx as f32);
        let dy = y.clone() - c(1) * (g.dy as f32);
        let dz = z.clone() - (c(2) * (g.dz as f32) + zmid as f32);
        let d = (dx.square() + dy.square() + dz.square() + 1e-12).sqrt();
        let r = c(3).abs() * (g.dx as f32);
        let m = sigmoid((r - d) / w) * c(5).detach();
        let rho = c(4) * (layout.mu_scale as f32);
        let term = m * (rho - axi.clone());
        acc = Some(match acc {
            None => term,
            Some(a) => a + term,
        });
    }
    let idx = int_tensor(support.iter().map(|&v| v as i64).collect(), device);
    Some(Tensor::<2>::zeros([f, g.len()], device).select_assign(
        1,
        idx,
        acc?,
        burn::tensor::IndexingUpdateOp::Add,
    ))
}

/// Render the views of `frames`: `[Σ views, nv·nu]` projections in attenuation-path units.
pub(crate) fn render(
    ops: &PhysicsOps,
    net: &PhysicsNet,
    lat: &PhysicsLatents,
    frames: &[FrameRequest],
    device: &Device,
) -> Tensor<2> {
    let layout = &ops.layout;
    let req: Vec<(usize, f64)> = frames.iter().map(|f| (f.latent, f.time)).collect();
    let (profile, residual) = fields(layout, net, lat, &req, device);
    let mut rows = vec![];
    let (mut pops, mut rops, mut vops) = (vec![], vec![], vec![]);
    for (i, f) in frames.iter().enumerate() {
        for v in &f.views {
            rows.push(i as i64);
            pops.push(v.profile.clone());
            if let Some(r) = &v.residual {
                rops.push(r.clone());
            }
            if let Some(p) = &v.volume {
                vops.push(p.clone());
            }
        }
    }
    let latents: Vec<usize> = frames.iter().map(|f| f.latent).collect();
    let inclusions = if vops.len() == rows.len() {
        inclusion_volumes(ops, lat, profile.clone(), &latents, device)
    } else {
        None
    };
    let rows = int_tensor(rows, device);
    let mut out = project(profile.select(0, rows.clone()), &OperatorBatch::new(pops));
    if !rops.is_empty() {
        out = out + project(residual.select(0, rows.clone()), &OperatorBatch::new(rops));
    }
    if let Some(inc) = inclusions {
        out = out + project(inc.select(0, rows), &OperatorBatch::new(vops));
    }
    out
}

/// The reconstructed volume `[z, y, x]` of latent row `latent` at time `t`.
pub(crate) fn volume(
    ops: &PhysicsOps,
    net: &PhysicsNet,
    lat: &PhysicsLatents,
    latent: usize,
    t: f64,
    device: &Device,
) -> Result<Array3<f32>, FieldError> {
    let layout = &ops.layout;
    let (profile, residual) = fields(layout, net, lat, &[(latent, t)], device);
    let prof: Vec<f32> = profile
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .map_err(|e| FieldError::Data(format!("{e:?}")))?;
    let profiles = ndarray::Array3::from_shape_vec((1, layout.grid.nz, layout.nr), prof)
        .map_err(|e| FieldError::Data(e.to_string()))?;
    let lifted = sdt_volume::LiftedSequence::from_profiles(layout.grid, profiles, layout.radius, 3)
        .map_err(|e| FieldError::Data(e.to_string()))?;
    let mut vol = lifted.materialize(0);
    if let Some(up) = ops.upsample() {
        let res: Vec<f32> = residual
            .into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .map_err(|e| FieldError::Data(format!("{e:?}")))?;
        let mut v = vec![0.0f32; layout.grid.len()];
        up.forward(&res, &mut v);
        for (a, b) in vol.iter_mut().zip(v) {
            *a += b;
        }
    }
    // Inclusions replace what is inside them: μ ← (1 − m)·μ + m·ρ.
    let (values, [_, k_max, cols]) = inclusion_values(lat);
    let g = layout.grid;
    let w = INCLUSION_EDGE * g.dx;
    for k in 0..k_max {
        let p = &values[(latent * k_max + k) * cols..(latent * k_max + k + 1) * cols];
        if layout.inclusions == 0 || p[5] == 0.0 {
            continue;
        }
        let (c, r, rho) = layout.inclusion_ball(p);
        for (v, a) in vol.iter_mut().enumerate() {
            let d = distance(g.voxel_centre(v), c);
            if d > r + INCLUSION_REACH * g.dx {
                continue;
            }
            let arg = (r - d) / w;
            let m = 1.0 / (1.0 + (-arg).exp());
            *a = ((1.0 - m) * f64::from(*a) + m * rho) as f32;
        }
    }
    Ok(vol)
}

/// L2 penalty of the residual latents (mean square, in scale units).
pub(crate) fn residual_penalty(lat: &PhysicsLatents) -> Tensor<1> {
    lat.residual.val().square().mean()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::param;
    use crate::time_axis::TimeAxis;
    use rand::SeedableRng;
    use sdt_xray::{Detector, VolumeGrid, even_angles};

    fn setup() -> (PhysicsOps, Geometry) {
        let grid = VolumeGrid::covering(1.0, 2.0, 12, 12, 12);
        let layout = PhysicsLayout {
            grid,
            nr: 7,
            radius: 1.0,
            time: TimeAxis {
                t_min: 0.0,
                t_max: 1.0,
                nodes: 1,
            },
            residual_cells: None,
            mu_scale: 1.3,
            appearance_latent: 2,
            step_fraction: 0.5,
            inclusions: 1,
        };
        let geometry = Geometry::Parallel(ParallelBeam {
            angles: even_angles(8),
            detector: Detector::matching(&grid),
        });
        (PhysicsOps::new(layout), geometry)
    }

    fn weights(ops: &PhysicsOps, inc: [f32; 6], device: &Device) -> (PhysicsNet, PhysicsLatents) {
        let l = &ops.layout;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let net = l.init_net(&mut rng, device);
        let mut lat = l.init_latents(1, &mut rng, device);
        // A non-uniform background, so that the replaced fluid matters.
        let p = l.profile_len();
        let shape: Vec<f32> = (0..p).map(|i| ((i * 7 % 13) as f32 - 6.0) * 0.3).collect();
        lat.shape = param(
            Tensor::from_data(TensorData::new(shape, [1, 1, p]), device),
            1001,
        );
        lat.inclusion = param(
            Tensor::from_data(TensorData::new(inc.to_vec(), [1, 1, 6]), device),
            1004,
        );
        (net, lat)
    }

    fn loss_of(
        ops: &PhysicsOps,
        geometry: &Geometry,
        net: &PhysicsNet,
        lat: &PhysicsLatents,
        device: &Device,
    ) -> Tensor<1> {
        let views = [0, 3, 5]
            .iter()
            .map(|&v| ops.view(geometry, v).unwrap())
            .collect();
        let req = [FrameRequest {
            latent: 0,
            time: 0.0,
            views,
        }];
        let y = render(ops, net, lat, &req, device);
        let [r, c] = y.dims();
        let w: Vec<f32> = (0..r * c).map(|i| ((i * 31 % 17) as f32) / 17.0).collect();
        (y.square() * Tensor::<2>::from_data(TensorData::new(w, [r, c]), device)).sum()
    }

    #[test]
    fn inclusion_gradients_match_finite_differences() {
        let device = Device::flex().autodiff();
        let (ops, geometry) = setup();
        let inc = [0.7f32, -1.2, 0.9, 2.3, 2.1, 1.0];
        let (net, lat) = weights(&ops, inc, &device);
        let grads = loss_of(&ops, &geometry, &net, &lat, &device).backward();
        let g: Vec<f32> = lat
            .inclusion
            .val()
            .grad(&grads)
            .expect("gradient")
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let value = |p: [f32; 6]| {
            let (n, l) = weights(&ops, p, &device);
            f64::from(loss_of(&ops, &geometry, &n, &l, &device).into_scalar::<f32>())
        };
        for (col, h) in [(0, 0.02f32), (1, 0.02), (2, 0.02), (3, 0.02), (4, 0.01)] {
            let (mut a, mut b) = (inc, inc);
            a[col] += h;
            b[col] -= h;
            let fd = (value(a) - value(b)) / (2.0 * f64::from(h));
            let ad = f64::from(g[col]);
            assert!(fd.abs() > 1e-3, "column {col}: no sensitivity ({fd})");
            assert!(
                (ad - fd).abs() < 0.02 * fd.abs() + 1e-3,
                "column {col}: autodiff {ad} vs finite differences {fd}"
            );
        }
        // The on/off flag is never moved by gradients.
        assert_eq!(g[5], 0.0);
    }

    #[test]
    fn an_inclusion_replaces_the_fluid_inside_it_and_nothing_outside() {
        let device = Device::flex().autodiff();
        let (ops, geometry) = setup();
        let l = ops.layout;
        let inc = [0.4f32, -0.6, 0.3, 2.5, 2.4, 1.0];
        let (net, lat) = weights(&ops, inc, &device);
        let (off_net, off_lat) = weights(&ops, [0.4, -0.6, 0.3, 2.5, 2.4, 0.0], &device);
        let with = volume(&ops, &net, &lat, 0, 0.0, &device).unwrap();
        let without = volume(&ops, &off_net, &off_lat, 0, 0.0, &device).unwrap();
        let (c, r, rho) = l.inclusion_ball(&inc);
        let g = l.grid;
        let (mut inside, mut outside) = (0, 0);
        for ((k, j, i), &v) in with.indexed_iter() {
            let d = ((g.x_centre(i) - c[0]).powi(2)
                + (g.y_centre(j) - c[1]).powi(2)
                + (g.z_centre(k) - c[2]).powi(2))
            .sqrt();
            if d < r - 2.0 * g.dx {
                assert!(
                    (f64::from(v) - rho).abs() < 1e-3 * rho,
                    "inside: {v} vs {rho}"
                );
                inside += 1;
            } else if d > r + INCLUSION_REACH * g.dx {
                assert_eq!(v, without[[k, j, i]]);
                outside += 1;
            }
        }
        assert!(inside > 0 && outside > 0);
        // The rendered projection is that of the voxel volume, up to the point-sampled
        // (rendering) vs supersampled (volume) background under the soft edge.
        let views = vec![ops.view(&geometry, 2).unwrap()];
        let req = [FrameRequest {
            latent: 0,
            time: 0.0,
            views,
        }];
        let y: Vec<f32> = render(&ops, &net, &lat, &req, &device)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let single = Geometry::Parallel(ParallelBeam {
            angles: vec![geometry.angles()[2]],
            detector: Detector::matching(&g),
        });
        let proj = VolumeProjector::new(g, &single).unwrap();
        let mut expect = vec![0.0f32; y.len()];
        sdt_xray::LinearOperator::forward(&proj, with.as_slice().unwrap(), &mut expect);
        let peak = expect.iter().fold(0.0f32, |a, &b| a.max(b));
        let worst = y
            .iter()
            .zip(&expect)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 0.03 * peak, "render vs volume: {worst} of {peak}");
    }
}
