//! Rendering of the physics field: the operator cache of a layout, the profile and residual
//! fields of requested frames, the inclusions, and projections and volumes.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use burn::prelude::*;
use burn::tensor::activation::{sigmoid, softplus};
use ndarray::Array3;
use sdt_xray::{
    AbelOperator, Geometry, LinearOperator, ParallelBeam, ParallelProjector, VolumeGrid,
    VolumeProjector,
};

use super::layout::{INCLUSION_EDGE, INCLUSION_REACH, PhysicsLatents, PhysicsLayout, PhysicsNet};
use crate::FieldError;
use crate::baseline::restrict;
use crate::data::distance;
use crate::operator::{
    AxisymmetricSampler, DifferenceSampler, Sampler, SharedOperator, SparseOperator, Upsampling,
    ray_operator, voxel_operator,
};
use crate::project_op::{OperatorBatch, project};

/// One frame to render: latent row `latent`, time `t`, with the operators of its views.
#[derive(Clone)]
pub(crate) struct FrameRequest {
    pub latent: usize,
    pub time: f64,
    pub views: Vec<ViewOps>,
    /// One voxel projector for all the frame's views at once, when the layout has a term on
    /// voxels: it reorders the frame's volume once for every view, not once per view.
    pub volume: Option<SharedOperator>,
    /// The residual grid's projector for all the frame's views, in a layout that projects its
    /// voxel terms coarsely ([`PhysicsLayout::coarse_voxels`]) and has an additive residual.
    pub residual: Option<SharedOperator>,
    /// The parallel beam of the frame's views, in a layout that projects its voxel terms
    /// coarsely: the inclusions are projected from the box around them through it.
    pub beam: Option<ParallelBeam>,
}

impl std::fmt::Debug for FrameRequest {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "FrameRequest({}, t = {}, {} views)",
            self.latent,
            self.time,
            self.views.len()
        )
    }
}

/// The operators of one view.
#[derive(Clone)]
pub(crate) struct ViewOps {
    pub profile: SharedOperator,
    /// The voxel projector of this view alone, when the layout has a term on voxels: a residual
    /// (upsampled once per frame in [`render`]), inclusions or a displacement. Rendering uses
    /// the frame's multi-view projector ([`FrameRequest::volume`]) when it can; detection
    /// back-projects each view's residual image through this one.
    pub volume: Option<SharedOperator>,
}

impl std::fmt::Debug for ViewOps {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ViewOps")
    }
}

/// The operators of the displacement: the profile's gradient at the voxel centres (x, y, z,
/// per voxel) and the displacement grid's trilinear upsampling to voxels.
pub(crate) struct DisplacementOps {
    gradient: [SharedOperator; 3],
    upsample: SharedOperator,
}

/// The operators of a relative residual: the profile at the voxel centres.
pub(crate) struct RelativeOps {
    lift: SharedOperator,
}

/// Operator cache of a physics layout (built lazily, shared across threads).
pub(crate) struct PhysicsOps {
    pub(super) layout: PhysicsLayout,
    upsample: Option<SharedOperator>,
    displacement: Option<DisplacementOps>,
    relative: Option<RelativeOps>,
    /// The residual's own grid, when the layout projects its voxel terms coarsely and the
    /// residual is additive.
    coarse: Option<VolumeGrid>,
    views: Mutex<HashMap<(String, u64), ViewOps>>,
    /// Multi-view voxel projectors, by geometry and list of angles.
    frames: Mutex<HashMap<(String, Vec<u64>), SharedOperator>>,
    /// Multi-view projectors of the residual grid, by geometry and list of angles.
    coarse_frames: Mutex<HashMap<(String, Vec<u64>), SharedOperator>>,
}

/// The grid of residual `cells = [z, y, x]` covering `grid`'s box (cell centres where
/// [`Upsampling`] puts them).
fn cell_grid(grid: &VolumeGrid, cells: [usize; 3]) -> VolumeGrid {
    VolumeGrid {
        nx: cells[2],
        ny: cells[1],
        nz: cells[0],
        dx: grid.nx as f64 * grid.dx / cells[2] as f64,
        dy: grid.ny as f64 * grid.dy / cells[1] as f64,
        dz: grid.nz as f64 * grid.dz / cells[0] as f64,
        z0: grid.z0,
    }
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
        let upsample = layout
            .residual_cells
            .map(|cells| Arc::new(Upsampling::new(&layout.grid, cells)) as SharedOperator);
        let displacement = layout.displacement_cells.map(|cells| {
            let g = layout.grid;
            let profile = AxisymmetricSampler::new(&g, layout.nr, layout.radius);
            let h = [g.dx, g.dy, g.dz];
            // Per voxel of displacement: the derivative per domain unit times the voxel side.
            let gradient = [0, 1, 2].map(|axis| {
                let d = DifferenceSampler {
                    inner: ScaledSampler(profile, h[axis]),
                    axis,
                    h: 0.5 * h[axis],
                };
                Arc::new(voxel_operator(&g, &d)) as SharedOperator
            });
            DisplacementOps {
                gradient,
                upsample: Arc::new(Upsampling::new(&g, cells)),
            }
        });
        let relative = (layout.residual_relative && layout.residual_cells.is_some()).then(|| {
            let profile = AxisymmetricSampler::new(&layout.grid, layout.nr, layout.radius);
            RelativeOps {
                lift: Arc::new(voxel_operator(&layout.grid, &profile)) as SharedOperator,
            }
        });
        let coarse = match (layout.coarse_voxels, layout.residual_cells, &relative) {
            (true, Some(cells), None) => Some(cell_grid(&layout.grid, cells)),
            _ => None,
        };
        Self {
            layout,
            upsample,
            displacement,
            relative,
            coarse,
            views: Mutex::new(HashMap::new()),
            frames: Mutex::new(HashMap::new()),
            coarse_frames: Mutex::new(HashMap::new()),
        }
    }

    /// The request for frame `time` of latent row `latent`, seen from views `views` of
    /// `geometry`.
    pub(crate) fn frame(
        &self,
        geometry: &Geometry,
        latent: usize,
        time: f64,
        views: &[usize],
    ) -> Result<FrameRequest, FieldError> {
        let vo = views
            .iter()
            .map(|&v| self.view(geometry, v))
            .collect::<Result<Vec<_>, _>>()?;
        let key = || {
            (
                geometry_key(geometry),
                views
                    .iter()
                    .map(|&v| angle_key(geometry.angles()[v]))
                    .collect::<Vec<_>>(),
            )
        };
        let cached = |cache: &Mutex<HashMap<(String, Vec<u64>), SharedOperator>>,
                      grid: VolumeGrid|
         -> Result<SharedOperator, FieldError> {
            let mut cache = cache.lock().expect("operator cache");
            let key = key();
            if let Some(p) = cache.get(&key) {
                return Ok(p.clone());
            }
            let p: SharedOperator = Arc::new(
                VolumeProjector::new(grid, &restrict(geometry, views))
                    .map_err(|e| FieldError::Data(e.to_string()))?,
            );
            cache.insert(key, p.clone());
            Ok(p)
        };
        let volume = if vo.iter().any(|v| v.volume.is_some()) {
            Some(cached(&self.frames, self.layout.grid)?)
        } else {
            None
        };
        let residual = match self.coarse {
            Some(cg) if !views.is_empty() => Some(cached(&self.coarse_frames, cg)?),
            _ => None,
        };
        // Only a coarse layout needs the frame's beam (training requests frames every step).
        let beam = self
            .layout
            .coarse_voxels
            .then(|| restrict(geometry, views))
            .and_then(|g| match g {
                Geometry::Parallel(p) => Some(p),
                Geometry::Cone(_) => None,
            });
        Ok(FrameRequest {
            latent,
            time,
            views: vo,
            volume,
            residual,
            beam,
        })
    }

    /// The operators of view `view` of `geometry`.
    pub(crate) fn view(&self, geometry: &Geometry, view: usize) -> Result<ViewOps, FieldError> {
        let theta = geometry.angles()[view];
        let key = (geometry_key(geometry), angle_key(theta));
        if let Some(v) = self.views.lock().expect("operator cache").get(&key) {
            return Ok(v.clone());
        }
        let l = &self.layout;
        let single = restrict(geometry, &[view]);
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
        let voxels = self.upsample.is_some() || l.inclusions > 0 || self.displacement.is_some();
        let volume: Option<SharedOperator> = if voxels {
            Some(Arc::new(
                VolumeProjector::new(l.grid, &single)
                    .map_err(|e| FieldError::Data(e.to_string()))?,
            ))
        } else {
            None
        };
        let ops = ViewOps { profile, volume };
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

    /// The upsampling of an additive residual (a relative one goes through
    /// `relative_volumes`).
    fn additive_residual(&self) -> Option<&SharedOperator> {
        self.upsample.as_ref().filter(|_| self.relative.is_none())
    }
}

/// A sampler whose weights are multiplied by a constant.
#[derive(Debug, Clone, Copy)]
struct ScaledSampler<S>(S, f64);

impl<S: Sampler> Sampler for ScaledSampler<S> {
    fn domain_len(&self) -> usize {
        self.0.domain_len()
    }
    fn weights(&self, p: [f64; 3], scale: f64, out: &mut Vec<(u32, f32)>) {
        self.0.weights(p, scale * self.1, out);
    }
}

/// The first-order change of the frames' profiles `[frames, z·r]` (attenuation units) under
/// the displacements of their latent rows: `−u·∇μ_axi` on the voxels, `[frames, voxels]`, or
/// `None` without a displacement.
fn displacement_volumes(
    ops: &PhysicsOps,
    lat: &PhysicsLatents,
    profile: Tensor<2>,
    latents: &[usize],
    device: &Device,
) -> Option<Tensor<2>> {
    let d = ops.displacement.as_ref()?;
    let f = latents.len();
    let n = ops.layout.displacement_len();
    let rows = int_tensor(latents.iter().map(|&r| r as i64).collect(), device);
    let u = lat.displacement.val().select(0, rows);
    let mut acc: Option<Tensor<2>> = None;
    for (axis, grad) in d.gradient.iter().enumerate() {
        let ua = u
            .clone()
            .slice([0..f, axis..axis + 1, 0..n])
            .reshape([f, n]);
        let ua = project(ua, &OperatorBatch::new(vec![d.upsample.clone(); f]));
        let ga = project(profile.clone(), &OperatorBatch::new(vec![grad.clone(); f]));
        let term = ua * ga;
        acc = Some(match acc {
            None => term,
            Some(a) => a + term,
        });
    }
    acc.map(|a| -a)
}

/// A relative residual's change of the frames' attenuation, `μ_axi·Up(R)` on the voxels
/// (`[frames, voxels]`), from the frames' profiles and residuals `[frames, cells]` (scale
/// units, so divided by the scale here), or `None` unless the residual is relative.
fn relative_volumes(
    ops: &PhysicsOps,
    profile: Tensor<2>,
    residual: Tensor<2>,
) -> Option<Tensor<2>> {
    let rel = ops.relative.as_ref()?;
    let up = ops.upsample.as_ref()?;
    let f = profile.dims()[0];
    let mu = project(profile, &OperatorBatch::new(vec![rel.lift.clone(); f]));
    let r = project(residual, &OperatorBatch::new(vec![up.clone(); f]));
    Some(mu * r / (ops.layout.mu_scale as f32))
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
    let mut profile = (light + jump * h) * m;
    if let Some(c) = &lat.profile {
        // A fit's profile correction, interpolated in time as the shape latent is.
        let [rows, cnodes, len] = c.val().dims();
        let c = c.val().reshape([rows * cnodes, len]);
        let at = |idx: &[i64]| c.clone().select(0, int_tensor(idx.to_vec(), device));
        profile = profile + (at(&s0) * w0.clone() + at(&s1) * w1.clone()) * m;
    }
    if layout.residual_cells.is_none() {
        // No residual: nothing is built from its latent (an unused branch of the autodiff graph
        // would never be freed by a backward pass and slows every later iteration).
        return (profile, Tensor::zeros([requests.len(), 1], device));
    }
    let rl = layout.residual_len();
    let [_, rnodes, _] = lat.residual.val().dims();
    let res = lat.residual.val().reshape([n_lat * rnodes, rl]);
    let residual = if rnodes == 1 {
        // Static: one grid per sequence for every time.
        let rows: Vec<i64> = requests.iter().map(|&(s, _)| s as i64).collect();
        res.select(0, int_tensor(rows, device)) * m
    } else {
        (res.clone().select(0, int_tensor(s0, device)) * w0
            + res.select(0, int_tensor(s1, device)) * w1)
            * m
    };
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
            let d = r + INCLUSION_REACH * g.dx.max(g.dy).max(g.dz);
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
/// inclusion of the frames' latent rows is off: [`inclusion_terms`] scattered into the full
/// grid.
fn inclusion_volumes(
    ops: &PhysicsOps,
    lat: &PhysicsLatents,
    profile: Tensor<2>,
    latents: &[usize],
    device: &Device,
) -> Option<Tensor<2>> {
    let (terms, support) = inclusion_terms(ops, lat, profile, latents, device)?;
    let idx = int_tensor(support.iter().map(|&v| v as i64).collect(), device);
    Some(
        Tensor::<2>::zeros([latents.len(), ops.layout.grid.len()], device).select_assign(
            1,
            idx,
            terms,
            burn::tensor::IndexingUpdateOp::Add,
        ),
    )
}

/// The inclusions' contribution projected into the views of `frames` (`[Σ views, pixels]`),
/// from the box of voxels around the balls (every frame has its parallel beam): the terms of
/// [`inclusion_terms`] scattered into that box, whose projection into the full detector is
/// the full grid's projection of them (the voxels outside the box hold none). `None` when
/// every inclusion is off.
fn inclusion_projections(
    ops: &PhysicsOps,
    lat: &PhysicsLatents,
    profile: Tensor<2>,
    frames: &[FrameRequest],
    pixels: usize,
    device: &Device,
) -> Option<Tensor<2>> {
    let latents: Vec<usize> = frames.iter().map(|f| f.latent).collect();
    let (terms, support) = inclusion_terms(ops, lat, profile, &latents, device)?;
    let g = ops.layout.grid;
    let kji = |v: usize| [v / (g.ny * g.nx), (v / g.nx) % g.ny, v % g.nx];
    let (mut lo, mut hi) = ([usize::MAX; 3], [0usize; 3]);
    for &v in &support {
        for (a, c) in kji(v).into_iter().enumerate() {
            lo[a] = lo[a].min(c);
            hi[a] = hi[a].max(c);
        }
    }
    let bx = VolumeGrid {
        nx: hi[2] - lo[2] + 1,
        ny: hi[1] - lo[1] + 1,
        nz: hi[0] - lo[0] + 1,
        z0: g.z0 + lo[0] as f64 * g.dz,
        ..g
    };
    let shift = [
        g.x_centre(lo[2]) - bx.x_centre(0),
        g.y_centre(lo[1]) - bx.y_centre(0),
    ];
    let local: Vec<i64> = support
        .iter()
        .map(|&v| {
            let [k, j, i] = kji(v);
            bx.index(k - lo[0], j - lo[1], i - lo[2]) as i64
        })
        .collect();
    let boxed = Tensor::<2>::zeros([frames.len(), bx.len()], device).select_assign(
        1,
        int_tensor(local, device),
        terms,
        burn::tensor::IndexingUpdateOp::Add,
    );
    let fops: Vec<Option<SharedOperator>> = frames
        .iter()
        .map(|f| {
            let beam = f.beam.as_ref().filter(|_| !f.views.is_empty())?;
            let op = BoxViews::new(bx, beam, shift, g.z_mid())
                .expect("a box of a valid grid in a valid beam is valid");
            Some(Arc::new(op) as SharedOperator)
        })
        .collect();
    let ks: Vec<usize> = frames.iter().map(|f| f.views.len()).collect();
    Some(project_frames(boxed, &fops, &ks, pixels))
}

/// The parallel-beam projection of a box of voxels, lying `shift = (x, y)` off the centre of
/// the grid it was cut from, into that grid's detector: one projector per view, the detector
/// of each moved along u by the shift's component `x·cos θ + y·sin θ`.
struct BoxViews {
    parts: Vec<ParallelProjector>,
    domain: usize,
    part: usize,
}

impl BoxViews {
    fn new(
        bx: VolumeGrid,
        beam: &ParallelBeam,
        shift: [f64; 2],
        z_mid: f64,
    ) -> Result<Self, sdt_xray::XrayError> {
        let parts = beam
            .angles
            .iter()
            .map(|&a| {
                let mut detector = beam.detector.clone();
                detector.offset_u -= shift[0] * a.cos() + shift[1] * a.sin();
                // The full grid's rows: its centre, not the box's.
                detector.v_centre = Some(detector.v_centre.unwrap_or(z_mid));
                ParallelProjector::new(
                    bx,
                    &ParallelBeam {
                        angles: vec![a],
                        detector,
                    },
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            parts,
            domain: bx.len(),
            part: beam.detector.nu * beam.detector.nv,
        })
    }
}

impl LinearOperator for BoxViews {
    fn domain_len(&self) -> usize {
        self.domain
    }
    fn range_len(&self) -> usize {
        self.parts.len() * self.part
    }
    fn forward(&self, x: &[f32], y: &mut [f32]) {
        for (p, y) in self.parts.iter().zip(y.chunks_mut(self.part)) {
            p.forward(x, y);
        }
    }
    fn adjoint(&self, y: &[f32], x: &mut [f32]) {
        x.fill(0.0);
        let mut one = vec![0.0f32; self.domain];
        for (p, y) in self.parts.iter().zip(y.chunks(self.part)) {
            p.adjoint(y, &mut one);
            for (a, b) in x.iter_mut().zip(&one) {
                *a += *b;
            }
        }
    }
}

/// `[Σ views, pixels]`: row `i` of `x` projected by `ops[i]`, the operator of frame `i`'s
/// `ks[i]` views (`None` for a frame with none), in frame order.
fn project_frames(
    x: Tensor<2>,
    ops: &[Option<SharedOperator>],
    ks: &[usize],
    pixels: usize,
) -> Tensor<2> {
    let n: usize = ks.iter().sum();
    if let Some(all) = ops
        .iter()
        .cloned()
        .collect::<Option<Vec<_>>>()
        .filter(|_| ks.iter().all(|&k| k == ks[0]))
    {
        return project(x, &OperatorBatch::new(all)).reshape([n, pixels]);
    }
    let d = x.dims()[1];
    let parts: Vec<Tensor<2>> = ops
        .iter()
        .enumerate()
        .filter_map(|(i, op)| {
            let op = op.clone().filter(|_| ks[i] > 0)?;
            let xi = x.clone().slice([i..i + 1, 0..d]);
            Some(project(xi, &OperatorBatch::new(vec![op])).reshape([ks[i], pixels]))
        })
        .collect();
    Tensor::cat(parts, 0)
}

/// The inclusions' terms `Σ_k m_k·(ρ_k − μ_axi)` of each frame (`[frames, support]`) on the
/// voxels near a ball (the soft indicator is below 1e-14 elsewhere), with those voxels' sorted
/// indices, or `None` when every inclusion of the frames' latent rows is off.
fn inclusion_terms(
    ops: &PhysicsOps,
    lat: &PhysicsLatents,
    profile: Tensor<2>,
    latents: &[usize],
    device: &Device,
) -> Option<(Tensor<2>, Vec<usize>)> {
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
    let (hx, hy, hz) = (g.dx as f32, g.dy as f32, g.dz as f32);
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
        // The edge's width along the ball's normal, `INCLUSION_EDGE·|(Δ·h)| / d` (a box voxel's
        // partial-volume ramp across a plane of that normal).
        let spread = ((dx.clone() * hx).square()
            + (dy.clone() * hy).square()
            + (dz.clone() * hz).square()
            + 1e-24)
            .sqrt();
        let d = (dx.square() + dy.square() + dz.square() + 1e-12).sqrt();
        let w = spread / d.clone() * (INCLUSION_EDGE as f32);
        let r = c(3).abs() * (g.dx as f32);
        let m = sigmoid((r - d) / w) * c(5).detach();
        let rho = c(4) * (layout.mu_scale as f32);
        let term = m * (rho - axi.clone());
        acc = Some(match acc {
            None => term,
            Some(a) => a + term,
        });
    }
    Some((acc?, support))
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
    let (mut pops, mut vops) = (vec![], vec![]);
    for (i, f) in frames.iter().enumerate() {
        for v in &f.views {
            rows.push(i as i64);
            pops.push(v.profile.clone());
            vops.extend(v.volume.clone());
        }
    }
    // Each of these is `None` unless the layout has its part (and then every view has its voxel
    // projector).
    let latents: Vec<usize> = frames.iter().map(|f| f.latent).collect();
    // A fit's layout projects the inclusions from the box around them and the residual from
    // its own grid (`coarse_voxels`); training and evaluation from the full grid.
    let boxed = layout.coarse_voxels && frames.iter().all(|f| f.beam.is_some());
    let coarse = ops.coarse.is_some()
        && frames
            .iter()
            .all(|f| f.residual.is_some() || f.views.is_empty());
    let inclusions = if boxed {
        None
    } else {
        inclusion_volumes(ops, lat, profile.clone(), &latents, device)
    };
    let moved = displacement_volumes(ops, lat, profile.clone(), &latents, device);
    let relative = relative_volumes(ops, profile.clone(), residual.clone());
    let others = [inclusions, moved, relative]
        .into_iter()
        .flatten()
        .reduce(|a, b| a + b);
    // The residual is upsampled to voxels once per frame, not once per view: with 8 views a
    // frame, the upsampling and its adjoint were most of a fit's time.
    let (residual, coarse_residual) = if coarse {
        (None, Some(residual))
    } else {
        let fine = ops.additive_residual().map(|up| {
            project(
                residual,
                &OperatorBatch::new(vec![up.clone(); frames.len()]),
            )
        });
        (fine, None)
    };
    let n_rows = rows.len();
    let rows = int_tensor(rows, device);
    let mut out = project(
        profile.clone().select(0, rows.clone()),
        &OperatorBatch::new(pops),
    );
    let pixels = out.dims()[1];
    if let Some(r) = coarse_residual {
        let rops: Vec<Option<SharedOperator>> = frames.iter().map(|f| f.residual.clone()).collect();
        let ks: Vec<usize> = frames.iter().map(|f| f.views.len()).collect();
        out = out + project_frames(r, &rops, &ks, pixels);
    }
    if boxed && let Some(p) = inclusion_projections(ops, lat, profile, frames, pixels, device) {
        out = out + p;
    }
    // Every voxel term goes through one projection (projection is linear): one multi-view
    // projector per frame when every frame has as many views (its output rows are the frame's
    // views in order, so `[frames, k·pixels]` is `[Σ views, pixels]`), else one per view.
    let voxels = [residual, others]
        .into_iter()
        .flatten()
        .reduce(|a, b| a + b);
    let Some(v) = voxels else { return out };
    let k = frames.first().map_or(0, |f| f.views.len());
    let per_frame: Option<Vec<SharedOperator>> = frames
        .iter()
        .map(|f| f.volume.clone().filter(|_| f.views.len() == k))
        .collect();
    match per_frame {
        Some(fops) if k > 0 => {
            out + project(v, &OperatorBatch::new(fops)).reshape([n_rows, pixels])
        }
        _ => out + project(v.select(0, rows), &OperatorBatch::new(vops)),
    }
}

/// A tensor's values on the host.
fn host<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, FieldError> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .map_err(|e| FieldError::Data(format!("{e:?}")))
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
    let prof = host(profile.clone())?;
    let profiles = ndarray::Array3::from_shape_vec((1, layout.grid.nz, layout.nr), prof)
        .map_err(|e| FieldError::Data(e.to_string()))?;
    let lifted = sdt_volume::LiftedSequence::from_profiles(
        layout.grid,
        profiles,
        layout.radius,
        VOXEL_SUBSAMPLES,
    )
    .map_err(|e| FieldError::Data(e.to_string()))?;
    let mut vol = lifted.materialize(0);
    let moved = displacement_volumes(ops, lat, profile.clone(), &[latent], device);
    let add = |vol: &mut Array3<f32>, v: Vec<f32>| {
        for (a, b) in vol.iter_mut().zip(v) {
            *a += b;
        }
    };
    if let Some(moved) = moved {
        add(&mut vol, host(moved)?);
    }
    if let Some(rel) = relative_volumes(ops, profile.clone(), residual.clone()) {
        add(&mut vol, host(rel)?);
    } else if let Some(up) = ops.upsample() {
        let res = host(residual)?;
        let mut v = vec![0.0f32; layout.grid.len()];
        up.forward(&res, &mut v);
        add(&mut vol, v);
    }
    // Inclusions replace what is inside them: μ ← (1 − m)·μ + m·ρ.
    let (values, [_, k_max, cols]) = inclusion_values(lat);
    let g = layout.grid;
    for k in 0..k_max {
        let p = &values[(latent * k_max + k) * cols..(latent * k_max + k + 1) * cols];
        if layout.inclusions == 0 || p[5] == 0.0 {
            continue;
        }
        let (c, r, rho) = layout.inclusion_ball(p);
        for (v, a) in vol.iter_mut().enumerate() {
            let p = g.voxel_centre(v);
            let d = distance(p, c);
            if d > r + INCLUSION_REACH * g.dx.max(g.dy).max(g.dz) {
                continue;
            }
            let m = ball_occupancy(&g, p, c, r);
            *a = ((1.0 - m) * f64::from(*a) + m * rho) as f32;
        }
    }
    Ok(vol)
}

/// Sub-samples per axis of a voxel in [`volume`]: the lift's voxelisation of the profile (and
/// of the `perturb` stage's spheres) averages the same `3³` points.
const VOXEL_SUBSAMPLES: usize = 3;

/// The fraction of the voxel centred at `p` inside the ball `(c, r)`: the mean of the ball's
/// indicator over `VOXEL_SUBSAMPLES³` points, as the volume's voxels are averages. (Rendering
/// for the fit uses the soft edge of [`inclusion_volumes`] instead, which has gradients.)
fn ball_occupancy(g: &sdt_xray::VolumeGrid, p: [f64; 3], c: [f64; 3], r: f64) -> f64 {
    let s = VOXEL_SUBSAMPLES;
    let off = |a: usize, h: f64| ((a as f64 + 0.5) / s as f64 - 0.5) * h;
    let mut inside = 0usize;
    for a in 0..s {
        for b in 0..s {
            for e in 0..s {
                let q = [
                    p[0] + off(e, g.dx),
                    p[1] + off(b, g.dy),
                    p[2] + off(a, g.dz),
                ];
                inside += usize::from(distance(q, c) <= r);
            }
        }
    }
    inside as f64 / (s * s * s) as f64
}

/// The logistic scale of an inclusion's soft edge at offset `delta` from its centre (the
/// scalar form of what [`inclusion_volumes`] computes on tensors):
/// `INCLUSION_EDGE · |(n_x·dx, n_y·dy, n_z·dz)|` for the unit normal `n = delta/|delta|`. A box
/// voxel cut by a plane of normal `n` has a partial-volume ramp of spread `|(n·h)|/√12`, which
/// the logistic matches (its spread is `π/√3` times its scale); on a cubic grid this is
/// `INCLUSION_EDGE · dx` in every direction, and on a grid with `dz = 2·dx` the edge is twice
/// as wide across the poles as across the equator, as the voxel average of the truth is.
#[cfg(test)]
fn edge_width(g: &sdt_xray::VolumeGrid, delta: [f64; 3]) -> f64 {
    let d = (delta[0].powi(2) + delta[1].powi(2) + delta[2].powi(2)).sqrt();
    if d < 1e-12 {
        return INCLUSION_EDGE * g.dx;
    }
    let s =
        ((delta[0] * g.dx).powi(2) + (delta[1] * g.dy).powi(2) + (delta[2] * g.dz).powi(2)).sqrt();
    INCLUSION_EDGE * s / d
}

/// L2 penalty of the residual latents (mean square, in scale units).
pub(crate) fn residual_penalty(lat: &PhysicsLatents) -> Tensor<1> {
    lat.residual.val().square().mean()
}

/// Smoothness penalty of the residual latents on a grid of `cells` `[z, y, x]`: the mean over
/// the three axes of the mean square difference of neighbouring cells (scale units).
pub(crate) fn residual_roughness(lat: &PhysicsLatents, cells: [usize; 3]) -> Tensor<1> {
    let [rows, nodes, _] = lat.residual.val().dims();
    let [cz, cy, cx] = cells;
    let r = lat.residual.val().reshape([rows * nodes, cz, cy, cx]);
    let n = rows * nodes;
    let dz = r.clone().slice([0..n, 1..cz, 0..cy, 0..cx])
        - r.clone().slice([0..n, 0..cz - 1, 0..cy, 0..cx]);
    let dy = r.clone().slice([0..n, 0..cz, 1..cy, 0..cx])
        - r.clone().slice([0..n, 0..cz, 0..cy - 1, 0..cx]);
    let dx =
        r.clone().slice([0..n, 0..cz, 0..cy, 1..cx]) - r.slice([0..n, 0..cz, 0..cy, 0..cx - 1]);
    (dz.square().mean() + dy.square().mean() + dx.square().mean()) / 3.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::param;
    use crate::time_axis::TimeAxis;
    use rand::SeedableRng;
    use sdt_xray::{Detector, ParallelBeam, VolumeGrid, even_angles};

    /// A static layout of unit radius on `grid`, no residual, no displacement.
    fn static_layout(
        grid: VolumeGrid,
        nr: usize,
        mu_scale: f64,
        inclusions: usize,
    ) -> PhysicsLayout {
        PhysicsLayout {
            grid,
            nr,
            radius: 1.0,
            time: TimeAxis {
                t_min: 0.0,
                t_max: 1.0,
                nodes: 1,
                relative: false,
            },
            residual_cells: None,
            mu_scale,
            appearance_latent: 2,
            step_fraction: 0.5,
            inclusions,
            residual_static: false,
            residual_relative: false,
            displacement_cells: None,
            profile_weight: 0.0,
            coarse_voxels: false,
        }
    }

    #[test]
    fn a_fit_of_the_default_model_takes_more_iterations_on_a_finer_grid() {
        use crate::model::{FINETUNE_ITERATIONS, FieldModel};
        let count = |n: usize, nz: usize| {
            static_layout(VolumeGrid::covering(1.0, 2.0, n, n, nz), 8, 1.0, 0).fit_iterations()
        };
        assert_eq!(count(32, 32), FINETUNE_ITERATIONS);
        assert_eq!(count(64, 64), 300);
        assert_eq!(
            count(64, 96),
            680,
            "the largest side counts, whichever axis"
        );
        assert_eq!(count(128, 128), 1200);
        assert_eq!(count(100, 100), 730, "to the nearest 10");
    }

    fn setup() -> (PhysicsOps, Geometry) {
        let grid = VolumeGrid::covering(1.0, 2.0, 12, 12, 12);
        let layout = static_layout(grid, 7, 1.3, 1);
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
        let req = [ops.frame(geometry, 0, 0.0, &[0, 3, 5]).unwrap()];
        let y = render(ops, net, lat, &req, device);
        let [r, c] = y.dims();
        let w: Vec<f32> = (0..r * c).map(|i| ((i * 31 % 17) as f32) / 17.0).collect();
        (y.square() * Tensor::<2>::from_data(TensorData::new(w, [r, c]), device)).sum()
    }

    /// The fraction of voxel `(k, j, i)` inside the ball `(c, r)`, from 12³ point samples.
    fn occupancy(g: &VolumeGrid, k: usize, j: usize, i: usize, c: [f64; 3], r: f64) -> f64 {
        let n = 12;
        let mut inside = 0;
        for a in 0..n {
            for b in 0..n {
                for e in 0..n {
                    let off = |q: usize| (q as f64 + 0.5) / n as f64 - 0.5;
                    let p = [
                        g.x_centre(i) + off(e) * g.dx,
                        g.y_centre(j) + off(b) * g.dy,
                        g.z_centre(k) + off(a) * g.dz,
                    ];
                    inside += usize::from(distance(p, c) <= r);
                }
            }
        }
        inside as f64 / (n * n * n) as f64
    }

    #[test]
    fn the_soft_edge_follows_the_voxel_average_on_a_grid_of_non_cubic_voxels() {
        // dz = 2·dx, as in a 64³ box of height 2·width: the ball's poles cross voxels twice as
        // tall as its equator crosses voxels wide.
        let g = VolumeGrid::covering(1.0, 4.0, 16, 16, 16);
        assert!((g.dz - 2.0 * g.dx).abs() < 1e-12);
        assert!(
            (edge_width(&g, [0.0, 0.0, 1.0]) - 2.0 * edge_width(&g, [1.0, 0.0, 0.0])).abs() < 1e-12
        );
        let cubic = VolumeGrid::covering(1.0, 2.0, 16, 16, 16);
        for n in [[1.0, 0.0, 0.0], [0.3, -0.5, 0.8], [0.0, 0.0, -1.0]] {
            assert!((edge_width(&cubic, n) - INCLUSION_EDGE * cubic.dx).abs() < 1e-12);
        }
        let (c, r) = ([0.013, -0.021, g.z_mid() + 0.037], 2.6 * g.dx);
        let (mut err_aniso, mut err_iso, mut n) = (0.0, 0.0, 0);
        for k in 0..g.nz {
            for j in 0..g.ny {
                for i in 0..g.nx {
                    let p = [g.x_centre(i), g.y_centre(j), g.z_centre(k)];
                    let d = distance(p, c);
                    if (d - r).abs() > 2.0 * g.dz {
                        continue;
                    }
                    let truth = occupancy(&g, k, j, i, c, r);
                    let delta = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
                    let soft = |w: f64| 1.0 / (1.0 + (-(r - d) / w).exp());
                    err_aniso += (soft(edge_width(&g, delta)) - truth).powi(2);
                    err_iso += (soft(INCLUSION_EDGE * g.dx) - truth).powi(2);
                    n += 1;
                }
            }
        }
        let (aniso, iso) = ((err_aniso / n as f64).sqrt(), (err_iso / n as f64).sqrt());
        assert!(n > 100, "{n} voxels near the surface");
        assert!(aniso < 0.06, "rms occupancy error {aniso}");
        assert!(aniso < 0.7 * iso, "anisotropic {aniso} vs isotropic {iso}");
    }

    #[test]
    fn a_displacement_moves_the_profile_to_first_order() {
        let device = Device::flex();
        let grid = VolumeGrid::covering(1.0, 2.0, 24, 24, 24);
        let layout = PhysicsLayout {
            displacement_cells: Some([3, 3, 3]),
            ..static_layout(grid, 13, 1.0, 0)
        };
        let ops = PhysicsOps::new(layout);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let net = layout.init_net(&mut rng, &device);
        let mut lat = layout.init_latents(1, &mut rng, &device);
        // A smooth heavy blob: logit 4·(0.5 − (r² + (z − 1)²)) over many voxels.
        let p = layout.profile_len();
        let dr = layout.radius / (layout.nr - 1) as f64;
        let shape: Vec<f32> = (0..p)
            .map(|q| {
                let (k, j) = (q / layout.nr, q % layout.nr);
                let (r, z) = (j as f64 * dr, grid.z_centre(k));
                (4.0 * (0.5 - r * r - (z - 1.0).powi(2))) as f32
            })
            .collect();
        lat.shape = param(
            Tensor::from_data(TensorData::new(shape, [1, 1, p]), &device),
            1001,
        );
        let still = volume(&ops, &net, &lat, 0, 0.0, &device).unwrap();
        // One voxel along +x everywhere: the exact result is the volume moved by one voxel.
        let n = layout.displacement_len();
        let mut u = vec![0.0f32; 3 * n];
        u[..n].fill(1.0);
        lat.displacement = param(
            Tensor::from_data(TensorData::new(u, [1, 3, n]), &device),
            1005,
        );
        let moved = volume(&ops, &net, &lat, 0, 0.0, &device).unwrap();
        let (mut e_moved, mut e_still, mut change) = (0.0, 0.0, 0.0);
        for k in 2..grid.nz - 2 {
            for j in 2..grid.ny - 2 {
                for i in 3..grid.nx - 2 {
                    // Inside the material: the cylinder's wall is a jump, not first-order.
                    if grid.x_centre(i).hypot(grid.y_centre(j)) > layout.radius - 3.0 * grid.dx {
                        continue;
                    }
                    let exact = f64::from(still[[k, j, i - 1]]);
                    e_moved += (f64::from(moved[[k, j, i]]) - exact).powi(2);
                    e_still += (f64::from(still[[k, j, i]]) - exact).powi(2);
                    change += (f64::from(moved[[k, j, i]]) - f64::from(still[[k, j, i]])).abs();
                }
            }
        }
        assert!(change > 0.0);
        assert!(
            e_moved < 0.1 * e_still,
            "first order: {e_moved} against {e_still} unmoved"
        );
    }

    #[test]
    fn a_profile_correction_adds_its_attenuation_inside_the_cylinder_and_its_chords_to_the_views() {
        let device = Default::default();
        let (ops, geometry) = setup();
        let (net, mut lat) = weights(&ops, [0.0; 6], &device);
        let l = ops.layout;
        let req = [ops.frame(&geometry, 0, 0.0, &[0, 3]).unwrap()];
        let before = host(render(&ops, &net, &lat, &req, &device)).unwrap();
        let v0 = volume(&ops, &net, &lat, 0, 0.0, &device).unwrap();
        let c = 0.25f32;
        lat.profile = Some(param(
            Tensor::from_data(
                TensorData::new(vec![c; l.profile_len()], [1, 1, l.profile_len()]),
                &device,
            ),
            1006,
        ));
        let after = host(render(&ops, &net, &lat, &req, &device)).unwrap();
        let v1 = volume(&ops, &net, &lat, 0, 0.0, &device).unwrap();
        let add = f64::from(c) * l.mu_scale;
        let g = l.grid;
        let mut inside = 0;
        for ((k, j, i), &a) in v1.indexed_iter() {
            let r = g.x_centre(i).hypot(g.y_centre(j));
            let d = f64::from(a) - f64::from(v0[[k, j, i]]);
            if r < l.radius - g.dx {
                inside += 1;
                assert!((d - add).abs() < 1e-5, "r {r:.2}: {d} for {add}");
            } else if r > l.radius + g.dx {
                assert!(d.abs() < 1e-6, "r {r:.2}: {d} outside");
            }
        }
        assert!(inside > 0);
        // Each view's change is the constant times the chord `2·√(R² − u²)` of its column.
        let det = geometry.detector();
        let pixels = det.nv * det.nu;
        for v in 0..2 {
            for iu in 0..det.nu {
                let u = det.u_centre(iu);
                let chord = 2.0 * (l.radius * l.radius - u * u).max(0.0).sqrt();
                for iv in 0..det.nv {
                    let q = v * pixels + iv * det.nu + iu;
                    let d = f64::from(after[q]) - f64::from(before[q]);
                    let tol = if (u.abs() - l.radius).abs() < 1.5 * g.dx {
                        0.3 * add
                    } else {
                        0.02 * add * chord.max(g.dx)
                    };
                    assert!(
                        (d - add * chord).abs() <= tol,
                        "u {u:.2}: {d} for {}",
                        add * chord
                    );
                }
            }
        }
    }

    #[test]
    fn a_frames_views_projected_together_match_each_view_projected_alone() {
        let device = Device::flex().autodiff();
        let (ops, geometry) = setup();
        let (net, lat) = weights(&ops, [0.7, -1.2, 0.9, 2.3, 2.1, 1.0], &device);
        let together = [
            ops.frame(&geometry, 0, 0.0, &[0, 3, 5]).unwrap(),
            ops.frame(&geometry, 0, 0.7, &[1, 2, 6]).unwrap(),
        ];
        assert!(together.iter().all(|f| f.volume.is_some()));
        // Without the frame's projector, render projects view by view.
        let alone: Vec<FrameRequest> = together
            .iter()
            .cloned()
            .map(|f| FrameRequest { volume: None, ..f })
            .collect();
        let run = |req: &[FrameRequest]| {
            let y = render(&ops, &net, &lat, req, &device);
            let [r, c] = y.dims();
            let w: Vec<f32> = (0..r * c).map(|i| ((i * 31 % 17) as f32) / 17.0).collect();
            let loss =
                (y.clone() * Tensor::<2>::from_data(TensorData::new(w, [r, c]), &device)).sum();
            let grads = loss.backward();
            let g = lat.inclusion.val().grad(&grads).expect("gradient");
            (
                y.into_data().try_to_vec::<f32>().unwrap(),
                g.into_data().try_to_vec::<f32>().unwrap(),
            )
        };
        let ((y1, g1), (y2, g2)) = (run(&together), run(&alone));
        assert_eq!(y1.len(), 6 * 144);
        let peak = y2.iter().fold(0.0f32, |a, &b| a.max(b.abs()));
        for (a, b) in y1.iter().zip(&y2) {
            assert!((a - b).abs() <= 1e-5 * peak, "projection {a} vs {b}");
        }
        for (a, b) in g1.iter().zip(&g2) {
            assert!(
                (a - b).abs() <= 1e-4 * b.abs().max(1e-3),
                "gradient {a} vs {b}"
            );
        }
    }

    /// The projections of `frames` and the gradients of the inclusion and residual latents of
    /// a weighted sum of them.
    fn projections_and_gradients(
        ops: &PhysicsOps,
        net: &PhysicsNet,
        lat: &PhysicsLatents,
        frames: &[FrameRequest],
        device: &Device,
    ) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let y = render(ops, net, lat, frames, device);
        let [r, c] = y.dims();
        let w: Vec<f32> = (0..r * c).map(|i| ((i * 31 % 17) as f32) / 17.0).collect();
        let loss = (y.clone() * Tensor::<2>::from_data(TensorData::new(w, [r, c]), device)).sum();
        let grads = loss.backward();
        let g = |t: Tensor<3>| {
            t.grad(&grads)
                .map(|g| g.into_data().try_to_vec::<f32>().unwrap())
                .unwrap_or_default()
        };
        (
            y.into_data().try_to_vec::<f32>().unwrap(),
            g(lat.inclusion.val()),
            g(lat.residual.val()),
        )
    }

    fn max_abs(v: &[f32]) -> f32 {
        v.iter().fold(0.0f32, |a, &b| a.max(b.abs()))
    }

    #[test]
    fn a_fits_inclusions_projected_from_their_box_match_the_full_grid() {
        let device = Device::flex().autodiff();
        let grid = VolumeGrid::covering(1.0, 2.0, 24, 24, 20);
        let geometry = Geometry::Parallel(ParallelBeam {
            angles: even_angles(9),
            detector: Detector::matching(&grid),
        });
        let fine = PhysicsOps::new(static_layout(grid, 13, 1.3, 1));
        let coarse = PhysicsOps::new(PhysicsLayout {
            coarse_voxels: true,
            ..fine.layout
        });
        // A ball off the axis and off the grid's centres, seen from views at odd angles, in
        // two frames with different numbers of views (the per-frame path of the projection).
        let (net, lat) = weights(&fine, [3.3, -4.6, 2.2, 2.7, 2.1, 1.0], &device);
        let frames = |ops: &PhysicsOps| {
            [
                ops.frame(&geometry, 0, 0.0, &[0, 2, 5]).unwrap(),
                ops.frame(&geometry, 0, 0.0, &[1, 7]).unwrap(),
            ]
        };
        let (rc, fc) = (frames(&coarse), frames(&fine));
        assert!(rc.iter().all(|f| f.beam.is_some()) && fc.iter().all(|f| f.beam.is_none()));
        let (y1, g1, _) = projections_and_gradients(&coarse, &net, &lat, &rc, &device);
        let (y2, g2, _) = projections_and_gradients(&fine, &net, &lat, &fc, &device);
        assert_eq!(y1.len(), 5 * 24 * 20);
        // The ball's own part of the views, so that the check is not of the profile alone.
        let (_, lat_off) = weights(&fine, [3.3, -4.6, 2.2, 2.7, 2.1, 0.0], &device);
        let (y0, _, _) = projections_and_gradients(&fine, &net, &lat_off, &fc, &device);
        let ball: Vec<f32> = y2.iter().zip(&y0).map(|(a, b)| a - b).collect();
        assert!(max_abs(&ball) > 0.05 * max_abs(&y2), "the ball is seen");
        let peak = max_abs(&y2);
        for (a, b) in y1.iter().zip(&y2) {
            assert!((a - b).abs() <= 2e-5 * peak, "projection {a} vs {b}");
        }
        let gpeak = max_abs(&g2);
        assert!(gpeak > 0.0);
        for (a, b) in g1.iter().zip(&g2) {
            assert!((a - b).abs() <= 1e-4 * gpeak, "gradient {a} vs {b}");
        }
    }

    #[test]
    fn a_fits_residual_projected_from_its_grid_matches_its_upsampled_voxels() {
        let device = Device::flex().autodiff();
        let grid = VolumeGrid::covering(1.0, 2.0, 24, 24, 24);
        let geometry = Geometry::Parallel(ParallelBeam {
            angles: even_angles(8),
            detector: Detector::matching(&grid),
        });
        let cells = [12, 12, 12];
        let fine = PhysicsOps::new(PhysicsLayout {
            residual_cells: Some(cells),
            ..static_layout(grid, 13, 1.3, 0)
        });
        let coarse = PhysicsOps::new(PhysicsLayout {
            coarse_voxels: true,
            ..fine.layout
        });
        let (net, mut lat) = weights(&fine, [0.0; 6], &device);
        // A smooth, non-axisymmetric bump inside the box, as a fit's residual is.
        let cg = cell_grid(&grid, cells);
        let r: Vec<f32> = (0..cg.len())
            .map(|v| {
                let [x, y, z] = cg.voxel_centre(v);
                let d2 = (x - 0.3).powi(2) + (y + 0.2).powi(2) + (z - 1.1).powi(2);
                (0.4 * (-d2 / 0.08).exp() * (1.0 + x)) as f32
            })
            .collect();
        lat.residual = param(
            Tensor::from_data(TensorData::new(r, [1, 1, cg.len()]), &device),
            1003,
        );
        let frames = |ops: &PhysicsOps| [ops.frame(&geometry, 0, 0.0, &[0, 3, 6]).unwrap()];
        let (rc, fc) = (frames(&coarse), frames(&fine));
        assert!(rc[0].residual.is_some() && fc[0].residual.is_none());
        let (y1, _, g1) = projections_and_gradients(&coarse, &net, &lat, &rc, &device);
        let (y2, _, g2) = projections_and_gradients(&fine, &net, &lat, &fc, &device);
        // The residual's part of the views, against which the difference is measured.
        let (_, zero) = weights(&fine, [0.0; 6], &device);
        let (y0, _, _) = projections_and_gradients(&fine, &net, &zero, &fc, &device);
        let part: Vec<f32> = y2.iter().zip(&y0).map(|(a, b)| a - b).collect();
        let rel = |a: &[f32], b: &[f32]| {
            let d: f64 = a.iter().zip(b).map(|(x, y)| f64::from(x - y).powi(2)).sum();
            let n: f64 = b.iter().map(|y| f64::from(*y).powi(2)).sum();
            (d / n).sqrt()
        };
        let diff: Vec<f32> = y1.iter().zip(&y0).map(|(a, b)| a - b).collect();
        // The two quadratures of one interpolant differ by 2% on this bump, about one cell wide
        // (the upsampled voxels are the interpolant sampled once more), and their adjoints by 4%
        // on the weights' pixel-scale pattern; a cell's shift of the grid, or its z offset, is
        // tens of percent.
        let e = rel(&diff, &part);
        assert!(
            e < 0.03,
            "the residual's projection differs by {e:.4} (relative L2)"
        );
        assert!(e > 0.0, "two quadratures of one interpolant");
        let eg = rel(&g1, &g2);
        assert!(eg < 0.06, "its gradient differs by {eg:.4} (relative L2)");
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
        // (rendering) vs supersampled (volume) background and the soft edge (rendering) vs the
        // 27-point voxel average of the hard ball (volume).
        let req = [ops.frame(&geometry, 0, 0.0, &[2]).unwrap()];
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
        assert!(worst < 0.04 * peak, "render vs volume: {worst} of {peak}");
    }
}
