//! sdt's physics-informed field: an axisymmetric two-material profile modulated by latent codes,
//! plus a coarse 3D residual, projected through exact linear operators.
//!
//! For sequence `s` at time `t` (time nodes interpolated linearly):
//! - heavy fraction `h(r, z) = σ(β·(B(r, z, t) + S_s(r, z, t)))`, with `B` the shared base field
//!   (the network), `S_s` the shape latent (a `[z, r]` grid per time node) and `β` a learned
//!   sharpness;
//! - attenuation `μ = m·(softplus(a₀) + softplus(a₁)·h) + m·R_s(x, y, z, t)`, with
//!   `(a₀, a₁) = W z_app + b` decoded from the appearance latent (the two fluids), `m` a fixed
//!   scale from the data, and `R_s` the residual latent on a coarse 3D grid;
//! - the profile goes through `sdt-xray`'s exact Abel operator (parallel beam) or a ray-marched
//!   sampler (cone beam), the residual through trilinear upsampling and `sdt-xray`'s projector,
//!   both as the custom differentiable op of [`crate::project_op`].

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use burn::module::Param;
use burn::prelude::*;
use burn::tensor::activation::{sigmoid, softplus};
use ndarray::Array3;
use rand::{Rng, RngExt};
use sdt_xray::{AbelOperator, Geometry, ParallelBeam, VolumeGrid, VolumeProjector};
use serde::{Deserialize, Serialize};

use crate::data::Sequence;
use crate::model::param;
use crate::operator::{
    AxisymmetricSampler, Composed, GridSampler, SharedOperator, ray_operator, voxel_operator,
};
use crate::project_op::{OperatorBatch, project};
use crate::time_axis::TimeAxis;
use crate::{FieldError, PhysicsConfig};

/// The shared (frozen at fine-tuning) parameters.
#[derive(Module, Debug)]
pub struct PhysicsNet {
    /// Base logit field `[time node, z·r]`.
    pub base: Param<Tensor<2>>,
    /// Appearance decoder weights `[appearance_latent, 2]`.
    pub app_w: Param<Tensor<2>>,
    /// Appearance decoder bias `[2]`.
    pub app_b: Param<Tensor<1>>,
    /// `ln β`, `[1]`.
    pub log_sharpness: Param<Tensor<1>>,
}

/// Per-sequence latent codes.
#[derive(Module, Debug)]
pub struct PhysicsLatents {
    /// Shape latent `[sequence, time node, z·r]`.
    pub shape: Param<Tensor<3>>,
    /// Appearance latent `[sequence, appearance_latent]`.
    pub appearance: Param<Tensor<2>>,
    /// Residual latent `[sequence, time node, cells]` (one unused cell when disabled).
    pub residual: Param<Tensor<3>>,
}

/// Sizes and constants of a physics field (serialised with the model).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PhysicsLayout {
    /// The volume grid.
    pub grid: VolumeGrid,
    /// Radial nodes.
    pub nr: usize,
    /// Radius of the profile (outer node).
    pub radius: f64,
    /// Time nodes.
    pub time: TimeAxis,
    /// Residual grid cells `[z, y, x]`, or `None`.
    pub residual_cells: Option<[usize; 3]>,
    /// Attenuation scale `m`.
    pub mu_scale: f64,
    /// Appearance latent size.
    pub appearance_latent: usize,
    /// Cone-beam ray-marching step fraction.
    pub step_fraction: f64,
}

impl PhysicsLayout {
    /// Values per profile.
    pub fn profile_len(&self) -> usize {
        self.grid.nz * self.nr
    }
    /// Values per residual grid (1 when disabled).
    pub fn residual_len(&self) -> usize {
        self.residual_cells.map_or(1, |c| c.iter().product())
    }
}

fn uniform(rng: &mut impl Rng, n: usize, scale: f32) -> Vec<f32> {
    (0..n)
        .map(|_| (rng.random::<f32>() * 2.0 - 1.0) * scale)
        .collect()
}

/// Inverse of softplus.
fn softplus_inv(y: f64) -> f64 {
    (y.exp() - 1.0).ln()
}

impl PhysicsLayout {
    /// A layout for `sequences` (sharing one grid).
    pub fn new(cfg: &PhysicsConfig, sequences: &[Sequence], peak: f64, time: TimeAxis) -> Self {
        let s0 = &sequences[0];
        let grid = s0.grid;
        let nr = if cfg.radial_nodes == 0 {
            grid.nx / 2 + 1
        } else {
            cfg.radial_nodes
        };
        let residual_cells = (cfg.residual_stride > 0).then(|| {
            let c = |n: usize| n.div_ceil(cfg.residual_stride).max(2);
            [c(grid.nz), c(grid.ny), c(grid.nx)]
        });
        // A cylinder of attenuation m projects to at most 2·R·m: scale so the peak is reached.
        let mu_scale = (peak / (2.0 * s0.radius)).max(1e-12);
        Self {
            grid,
            nr,
            radius: s0.radius,
            time,
            residual_cells,
            mu_scale,
            appearance_latent: cfg.appearance_latent,
            step_fraction: cfg.step_fraction,
        }
    }

    /// A fresh network: zero base field (heavy fraction ½), fluids at ½ and ½ + ½ of the scale.
    pub fn init_net(&self, rng: &mut impl Rng, device: &Device) -> PhysicsNet {
        let da = self.appearance_latent;
        let base = Tensor::<2>::zeros([self.time.nodes, self.profile_len()], device);
        let app_w = Tensor::from_data(TensorData::new(uniform(rng, da * 2, 0.01), [da, 2]), device);
        let b = softplus_inv(0.5) as f32;
        let app_b = Tensor::from_data(TensorData::new(vec![b, b], [2]), device);
        PhysicsNet {
            base: param(base, 1),
            app_w: param(app_w, 2),
            app_b: param(app_b, 3),
            log_sharpness: param(
                Tensor::from_data(TensorData::new(vec![0.0f32], [1]), device),
                4,
            ),
        }
    }

    /// Fresh latents for `n` sequences: zero shape and residual, small random appearance.
    pub fn init_latents(&self, n: usize, rng: &mut impl Rng, device: &Device) -> PhysicsLatents {
        let da = self.appearance_latent;
        PhysicsLatents {
            shape: param(
                Tensor::zeros([n, self.time.nodes, self.profile_len()], device),
                1001,
            ),
            appearance: param(
                Tensor::from_data(TensorData::new(uniform(rng, n * da, 0.01), [n, da]), device),
                1002,
            ),
            residual: param(
                Tensor::zeros([n, self.time.nodes, self.residual_len()], device),
                1003,
            ),
        }
    }
}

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
}

impl std::fmt::Debug for ViewOps {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ViewOps")
    }
}

/// Operator cache of a physics layout (built lazily, shared across threads).
pub(crate) struct PhysicsOps {
    layout: PhysicsLayout,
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
        let residual = match &self.upsample {
            None => None,
            Some(up) => {
                let proj = VolumeProjector::new(l.grid, &single)
                    .map_err(|e| FieldError::Data(e.to_string()))?;
                Some(Arc::new(Composed {
                    outer: Arc::new(proj),
                    inner: up.clone(),
                }) as SharedOperator)
            }
        };
        let ops = ViewOps { profile, residual };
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

/// Render the views of `frames`: `[Σ views, nv·nu]` projections in attenuation-path units.
pub(crate) fn render(
    layout: &PhysicsLayout,
    net: &PhysicsNet,
    lat: &PhysicsLatents,
    frames: &[FrameRequest],
    device: &Device,
) -> Tensor<2> {
    let req: Vec<(usize, f64)> = frames.iter().map(|f| (f.latent, f.time)).collect();
    let (profile, residual) = fields(layout, net, lat, &req, device);
    let mut rows = vec![];
    let (mut pops, mut rops) = (vec![], vec![]);
    for (i, f) in frames.iter().enumerate() {
        for v in &f.views {
            rows.push(i as i64);
            pops.push(v.profile.clone());
            if let Some(r) = &v.residual {
                rops.push(r.clone());
            }
        }
    }
    let rows = int_tensor(rows, device);
    let mut out = project(profile.select(0, rows.clone()), &OperatorBatch::new(pops));
    if !rops.is_empty() {
        out = out + project(residual.select(0, rows), &OperatorBatch::new(rops));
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
    Ok(vol)
}

/// L2 penalty of the residual latents (mean square, in scale units).
pub(crate) fn residual_penalty(lat: &PhysicsLatents) -> Tensor<1> {
    lat.residual.val().square().mean()
}
