//! Sizes and constants of the physics field, its network and its latent codes.

use burn::module::Param;
use burn::prelude::*;
use rand::{Rng, RngExt};
use sdt_xray::VolumeGrid;
use serde::{Deserialize, Serialize};

use crate::PhysicsConfig;
use crate::data::Sequence;
use crate::model::param;
use crate::time_axis::TimeAxis;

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
    /// Displacement latent `[sequence, 3, cells]` (components x, y, z in voxels; one unused
    /// cell when disabled).
    pub displacement: Param<Tensor<3>>,
    /// Inclusion latent `[sequence, max(inclusions, 1), 6]`: centre `(x, y, z)` in voxels from
    /// the box centre, radius in voxels, density in units of the scale `m`, and an on/off flag
    /// (set by detection, never by gradients).
    pub inclusion: Param<Tensor<3>>,
    /// Profile correction `[1, time node, z·r]` (attenuation in units of the scale `m`, added
    /// to the axisymmetric profile): a fit's own, present only in a fit that corrects the
    /// profile (`profile_weight > 0`; see [`crate::FinetuneConfig::profile_weight`]). Training
    /// has none, so a model's latents and their record are those of before it existed.
    pub profile: Option<Param<Tensor<3>>>,
}

/// A profile correction `[1, time node, z·r]` as the fit's parameter (id 1006).
pub(crate) fn profile_param(values: Tensor<3>) -> Param<Tensor<3>> {
    param(values, 1006)
}

/// Columns of an inclusion latent.
pub const INCLUSION_COLUMNS: usize = 6;
/// Edge width of an inclusion's soft indicator, in voxels along the ball's normal: its spread
/// (π/√3·0.15 = 0.27 voxel) matches the partial-volume ramp of a voxel (1/√12 = 0.29); on a grid
/// whose voxels are not cubes the width follows the voxel's extent along the normal
/// (`edge_width` in `render`). With 0.25 the fitted balls came
/// out 0.07 voxel small and the region PSNR 2–4 dB lower (BENCHMARKS.md, `## field`).
pub const INCLUSION_EDGE: f64 = 0.15;
/// How far past its surface an inclusion acts, in the grid's largest voxel side (33 edge widths
/// on a cubic grid: the soft indicator is below 1e-14 there, and a ball moves a fraction of a
/// voxel per step).
pub const INCLUSION_REACH: f64 = 5.0;

/// A fine-tuning that fits the residual (two or more view directions) runs its latents at this
/// multiple of the training rate `lr_latent` (when its `lr` is left at 0). Chosen on
/// `recon64.toml`'s validation sequences, 4 views, 300 iterations: 0.2 against 0.1 gained 0.5
/// to 0.6 dB (symmetric, sphere), 0.2 (deformation) and lost 0.05 (density noise), about what
/// 600 iterations at 0.1 gained; one view fitted at 0.2 lost 0.3 to 1.8 dB, so a fit without
/// the residual keeps the training rate (BENCHMARKS.md, "field").
pub const FINETUNE_RESIDUAL_LR: f64 = 2.0;

/// The most a fine-tuning step moves the argument `β·logit` of the heavy fraction's sigmoid
/// (see `FieldModel::finetune_rate_factors`). 1.25: `recon64.toml`'s fits at the rate its
/// validation chose (0.2, with the sharpness its training reaches now, `β` = 6.03: a step of
/// 1.21) are unchanged by it; at 128³ (`β` = 27) it slows the shape logits of a fit at 0.2 to
/// 0.046 (BENCHMARKS.md, "128³: the fine-tuning rate").
pub const FINETUNE_SHAPE_STEP: f64 = 1.25;

/// The factor of a fit's rate `lr` at which the shape logits step under sharpness `beta`: at
/// most 1, and such that `beta · lr · factor` ≤ `step` (by default [`FINETUNE_SHAPE_STEP`]).
pub fn shape_rate_factor(step: f64, beta: f64, lr: f64) -> f64 {
    (step / (beta * lr)).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shape_rate_is_capped_at_128_cubed_and_left_alone_at_64_cubed() {
        // The sharpness the default training reaches: 6.03 at 64³, 27.2 at 128³.
        for lr in [0.1, 0.2] {
            assert_eq!(
                shape_rate_factor(FINETUNE_SHAPE_STEP, 6.03, lr),
                1.0,
                "64³ at {lr}"
            );
        }
        for lr in [0.1, 0.2, 0.06] {
            let f = shape_rate_factor(FINETUNE_SHAPE_STEP, 27.2, lr);
            assert!(f < 1.0, "128³ at {lr}: {f}");
            assert!((27.2 * lr * f - FINETUNE_SHAPE_STEP).abs() < 1e-12);
        }
        assert_eq!(shape_rate_factor(FINETUNE_SHAPE_STEP, 27.2, 0.01), 1.0);
        assert!((shape_rate_factor(0.5, 27.2, 0.2) - 0.5 / 5.44).abs() < 1e-12);
    }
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
    /// Inclusions per sequence (0: none).
    #[serde(default)]
    pub inclusions: usize,
    /// One residual per sequence for all times (models trained before this existed: `false`).
    #[serde(default)]
    pub residual_static: bool,
    /// The residual multiplies the axisymmetric attenuation (models trained before this
    /// existed: `false`, additive).
    #[serde(default)]
    pub residual_relative: bool,
    /// Displacement grid cells `[z, y, x]`, or `None`.
    #[serde(default)]
    pub displacement_cells: Option<[usize; 3]>,
    /// Weight of the profile correction's L2 penalty in a fit (0: no correction; a trained
    /// model's layout is always 0, a fit's is its `profile_weight`).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub profile_weight: f64,
    /// Project the residual from its own grid and the inclusions from the box around them
    /// (parallel beam), instead of both from the full voxel grid (a fit's layout under
    /// `projection = "coarse"`, see [`crate::FitProjection`]; a trained model's is always
    /// false, so that training and evaluation project every voxel term on the full grid).
    #[serde(default, skip_serializing_if = "is_false")]
    pub coarse_voxels: bool,
}

fn is_false(v: &bool) -> bool {
    !*v
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl PhysicsLayout {
    /// Values per profile.
    pub fn profile_len(&self) -> usize {
        self.grid.nz * self.nr
    }
    /// Residual grids per sequence: 1 when static, else one per time node.
    pub fn residual_nodes(&self) -> usize {
        if self.residual_static {
            1
        } else {
            self.time.nodes
        }
    }
    /// Cells per displacement component (1 when disabled).
    pub fn displacement_len(&self) -> usize {
        self.displacement_cells.map_or(1, |c| c.iter().product())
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
        let coarse = |stride: usize| {
            (stride > 0).then(|| {
                let c = |n: usize| n.div_ceil(stride).max(2);
                [c(grid.nz), c(grid.ny), c(grid.nx)]
            })
        };
        let residual_cells = coarse(cfg.residual_stride);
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
            inclusions: cfg.inclusions,
            residual_static: cfg.residual_static,
            residual_relative: cfg.residual_relative,
            displacement_cells: coarse(cfg.displacement_stride),
            profile_weight: 0.0,
            coarse_voxels: false,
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
                Tensor::zeros([n, self.residual_nodes(), self.residual_len()], device),
                1003,
            ),
            inclusion: param(self.inclusions_off(n, device), 1004),
            displacement: param(Tensor::zeros([n, 3, self.displacement_len()], device), 1005),
            profile: None,
        }
    }

    /// A zero profile correction for one sequence.
    pub(crate) fn profile_zero(&self, device: &Device) -> Param<Tensor<3>> {
        profile_param(Tensor::zeros(
            [1, self.time.nodes, self.profile_len()],
            device,
        ))
    }

    /// Inclusion latents for `n` rows, all off.
    pub(crate) fn inclusions_off(&self, n: usize, device: &Device) -> Tensor<3> {
        Tensor::zeros([n, self.inclusions.max(1), INCLUSION_COLUMNS], device)
    }

    /// Physical centre, radius and density of inclusion latent values `p` (one row of 6).
    pub(crate) fn inclusion_ball(&self, p: &[f32]) -> ([f64; 3], f64, f64) {
        let g = &self.grid;
        (
            [
                f64::from(p[0]) * g.dx,
                f64::from(p[1]) * g.dy,
                g.z_mid() + f64::from(p[2]) * g.dz,
            ],
            f64::from(p[3]).abs() * g.dx,
            f64::from(p[4]) * self.mu_scale,
        )
    }

    /// Inclusion latent values of a ball (centre, radius, density), switched on.
    pub(crate) fn inclusion_params(&self, centre: [f64; 3], radius: f64, density: f64) -> [f32; 6] {
        let g = &self.grid;
        [
            (centre[0] / g.dx) as f32,
            (centre[1] / g.dy) as f32,
            ((centre[2] - g.z_mid()) / g.dz) as f32,
            (radius / g.dx) as f32,
            (density / self.mu_scale) as f32,
            1.0,
        ]
    }
}
