//! Typed configurations of the `train`, `finetune` and `evaluate` stages.
//!
//! Every struct denies unknown keys and has defaults, so a pipeline file names only what it
//! changes:
//! ```
//! let cfg: sdt_field::TrainConfig = serde_json::from_str(r#"{"model": "paper", "iterations": 50,
//!     "paper": {"width": 32}}"#).unwrap();
//! cfg.validate().unwrap();
//! assert_eq!(cfg.paper.depth, 4);
//! let bad: sdt_field::TrainConfig = serde_json::from_str(r#"{"iterations": 0}"#).unwrap();
//! assert_eq!(bad.validate().unwrap_err().parameter, "iterations");
//! ```

use serde::{Deserialize, Serialize};

use crate::ParamError;

fn check_range<T: PartialOrd + std::fmt::Display + Copy>(
    name: &str,
    v: T,
    lo: T,
    hi: T,
) -> Result<(), ParamError> {
    if v >= lo && v <= hi {
        Ok(())
    } else {
        Err(ParamError::new(name, v, format!("{lo}..={hi}")))
    }
}

fn check_pos(name: &str, v: f64, hi: f64) -> Result<(), ParamError> {
    if v.is_finite() && v > 0.0 && v <= hi {
        Ok(())
    } else {
        Err(ParamError::new(name, v, format!("a number in (0, {hi}]")))
    }
}

fn check_nonneg(name: &str, v: f64, hi: f64) -> Result<(), ParamError> {
    if v.is_finite() && (0.0..=hi).contains(&v) {
        Ok(())
    } else {
        Err(ParamError::new(name, v, format!("a number in [0, {hi}]")))
    }
}

/// Which field model to train.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    /// MedNeRF-style positional-encoding MLP rendered by sampling along the rays (paper parity).
    Paper,
    /// sdt's physics-informed field: axisymmetric profile + 3D residual through the projector.
    #[default]
    Default,
}

/// Settings of the paper-parity MLP (`[paper]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PaperConfig {
    /// Hidden width (MedNeRF: 256). Default 64, range 8..=1024.
    #[schemars(range(min = 8, max = 1024))]
    pub width: usize,
    /// Hidden layers (MedNeRF: 8). Default 4, range 2..=16; a skip connection re-enters the input
    /// at the middle layer.
    #[schemars(range(min = 2, max = 16))]
    pub depth: usize,
    /// Positional-encoding frequencies per coordinate (MedNeRF: 10). Default 6, range 0..=16.
    #[schemars(range(min = 0, max = 16))]
    pub frequencies: usize,
    /// Samples per ray (MedNeRF: 64). Default 32, range 2..=1024.
    #[schemars(range(min = 2, max = 1024))]
    pub samples_per_ray: usize,
    /// Samples per ray when rendering images for scores and outputs (midpoints, no jitter);
    /// 0 = `samples_per_ray`. Default 0, range 0..=4096.
    #[schemars(range(min = 0, max = 4096))]
    pub render_samples: usize,
    /// Side of the square pixel patch rendered per image (the SSIM term needs ≥ 11). Default 16,
    /// range 11..=512; clipped to the detector.
    #[schemars(range(min = 11, max = 512))]
    pub patch: usize,
    /// Images (sequence, frame, view) per batch. Default 2, range 1..=256.
    #[schemars(range(min = 1, max = 256))]
    pub images_per_batch: usize,
    /// Shape latent size (MedNeRF: 128). Default 32, range 1..=1024.
    #[schemars(range(min = 1, max = 1024))]
    pub shape_latent: usize,
    /// Appearance latent size (MedNeRF: 128). Default 32, range 1..=1024.
    #[schemars(range(min = 1, max = 1024))]
    pub appearance_latent: usize,
    /// Adam learning rate of the network. Default 1e-3, range (0, 1].
    #[schemars(extend("exclusiveMinimum" = 0.0, "maximum" = 1.0))]
    pub lr_network: f64,
    /// Adam learning rate of the latent codes. Default 1e-2, range (0, 10].
    #[schemars(extend("exclusiveMinimum" = 0.0, "maximum" = 10.0))]
    pub lr_latent: f64,
}

impl Default for PaperConfig {
    fn default() -> Self {
        Self {
            width: 64,
            depth: 4,
            frequencies: 6,
            samples_per_ray: 32,
            render_samples: 0,
            patch: 16,
            images_per_batch: 2,
            shape_latent: 32,
            appearance_latent: 32,
            lr_network: 1e-3,
            lr_latent: 1e-2,
        }
    }
}

impl PaperConfig {
    /// MedNeRF's published sizes (8 × 256, 10 frequencies, 64 samples, 128 + 128 latents).
    pub fn mednerf() -> Self {
        Self {
            width: 256,
            depth: 8,
            frequencies: 10,
            samples_per_ray: 64,
            shape_latent: 128,
            appearance_latent: 128,
            ..Self::default()
        }
    }

    fn validate(&self) -> Result<(), ParamError> {
        check_range("paper.width", self.width, 8, 1024)?;
        check_range("paper.depth", self.depth, 2, 16)?;
        check_range("paper.frequencies", self.frequencies, 0, 16)?;
        check_range("paper.samples_per_ray", self.samples_per_ray, 2, 1024)?;
        check_range("paper.render_samples", self.render_samples, 0, 4096)?;
        check_range("paper.patch", self.patch, 11, 512)?;
        check_range("paper.images_per_batch", self.images_per_batch, 1, 256)?;
        check_range("paper.shape_latent", self.shape_latent, 1, 1024)?;
        check_range("paper.appearance_latent", self.appearance_latent, 1, 1024)?;
        check_pos("paper.lr_network", self.lr_network, 1.0)?;
        check_pos("paper.lr_latent", self.lr_latent, 10.0)
    }
}

fn is_default<T: Default + PartialEq>(t: &T) -> bool {
    *t == T::default()
}

/// What the default model's time nodes are spread over (`physics.time_axis`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum TimeAxisKind {
    /// Each sequence's relative time (first frame 0, last frame 1).
    #[default]
    Relative,
    /// The frames' times.
    Absolute,
}

/// Which latent rows a training iteration of the default model steps
/// (`physics.latent_updates`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum LatentUpdates {
    /// The rows of the batch's sequences (row-sparse Adam).
    #[default]
    Batch,
    /// Every row (dense Adam).
    All,
}

/// Settings of sdt's physics-informed field (`[physics]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicsConfig {
    /// Radial nodes of the axisymmetric profile; 0 = `nx/2 + 1` (one per voxel pitch). Range
    /// 0 or 2..=4096.
    #[schemars(range(min = 0, max = 4096))]
    pub radial_nodes: usize,
    /// Time nodes of the field; 0 = one per distinct training frame time (at most 256). Range
    /// 0..=256 (1 = static).
    #[schemars(range(min = 0, max = 256))]
    pub time_nodes: usize,
    /// What the time nodes are spread over: `"relative"`, each sequence's own time from its
    /// first frame (0) to its last (1), so that with `time_unit = "growth"` the frames of every
    /// growth rate at one stage of their evolution share a node; or `"absolute"`, the frames'
    /// times, which gives every growth rate nodes of its own (at most 256 over all training
    /// sequences, each with a residual grid for every sequence). Default `"relative"`.
    ///
    /// Left out of the canonical parameters at its default (as `latent_updates` is), so that
    /// the keys of configurations that do not use it (the paper model's) did not change when it
    /// was added.
    #[serde(skip_serializing_if = "is_default")]
    #[schemars(extend("default" = "relative"))]
    pub time_axis: TimeAxisKind,
    /// Which latent rows a training iteration steps: `"batch"`, only those of the sequences
    /// its frames belong to (row-sparse Adam, each row with its own step count), so that an
    /// iteration costs the same however many sequences are trained; or `"all"`, every row
    /// (burn's Adam over the whole latent tensors: the rows a batch did not see get a zero
    /// gradient and still move with their momentum). Default `"batch"`.
    #[serde(skip_serializing_if = "is_default")]
    #[schemars(extend("default" = "batch"))]
    pub latent_updates: LatentUpdates,
    /// Coarsening of the 3D residual grid relative to the volume grid; 0 disables the residual.
    /// Default 2, range 0..=16.
    #[schemars(range(min = 0, max = 16))]
    pub residual_stride: usize,
    /// Appearance latent size. Default 8, range 1..=1024.
    #[schemars(range(min = 1, max = 1024))]
    pub appearance_latent: usize,
    /// Weight of the residual's L2 penalty (keeps it to what symmetry cannot explain). Default
    /// 3 (chosen on `pipelines/recon64.toml`'s validation sequences; 1e-3 before), range
    /// [0, 1e6].
    #[schemars(range(min = 0.0, max = 1e6))]
    pub residual_weight: f64,
    /// Weight of the residual's smoothness prior: the mean square difference of neighbouring
    /// residual cells (scale units), so that the residual is a correlated field rather than
    /// photon noise. Default 0, range [0, 1e6].
    #[schemars(range(min = 0.0, max = 1e6))]
    pub residual_smoothness: f64,
    /// One residual per sequence for all its frames (`true`), or one per time node,
    /// interpolated in time (`false`). A symmetry breaking fixed in the material (the
    /// `perturb` stage's default, `per_frame = false`) is then seen by every frame's views at
    /// once. Default false.
    pub residual_static: bool,
    /// A relative residual (`true`): the residual multiplies the axisymmetric attenuation,
    /// `μ = μ_axi·(1 + R)`, as a density fluctuation of the material does, so that a static
    /// residual holds while the fluids move; or an additive one (`false`), `μ = μ_axi + m·R`.
    /// Default false.
    pub residual_relative: bool,
    /// Coarsening of the displacement grid relative to the volume grid; 0 disables it. The
    /// displacement `u` (in voxels, one vector per cell, one grid per sequence for all its
    /// frames) moves the axisymmetric profile: `μ(x) ≈ μ_axi(x) − u(x)·∇μ_axi(x)`, to first
    /// order, which is what a slight deformation of the material does to it. It is fitted and
    /// frozen with the residual (see [`ResidualMode`]). Default 0, range 0..=64.
    #[schemars(range(min = 0, max = 64))]
    pub displacement_stride: usize,
    /// Weight of the displacement's L2 penalty (mean square, in voxels). Default 1e-3, range
    /// [0, 1e6].
    #[schemars(range(min = 0.0, max = 1e6))]
    pub displacement_weight: f64,
    /// Frames (sequence, frame) per batch, each with all its usable views. Default 4, range
    /// 1..=4096.
    #[schemars(range(min = 1, max = 4096))]
    pub frames_per_batch: usize,
    /// Adam learning rate of the shared network (base field, appearance decoder, sharpness).
    /// Default 0.05, range (0, 10].
    #[schemars(extend("exclusiveMinimum" = 0.0, "maximum" = 10.0))]
    pub lr_network: f64,
    /// Adam learning rate of the latent codes. Default 0.1, range (0, 10].
    #[schemars(extend("exclusiveMinimum" = 0.0, "maximum" = 10.0))]
    pub lr_latent: f64,
    /// Ray-marching step for cone beams, as a fraction of the smallest voxel size. Default 0.5,
    /// range (0, 2].
    #[schemars(extend("exclusiveMinimum" = 0.0, "maximum" = 2.0))]
    pub step_fraction: f64,
    /// Compact dense inclusions per sequence (balls whose density replaces the fluid's, fixed in
    /// time: centre, radius and density are latent codes). A quarter of the way through training
    /// or fine-tuning, the residual of every fitted view is back-projected, its azimuthal mean
    /// is subtracted (an axisymmetric misfit is the profile's to fix), and an inclusion is
    /// switched on at each maximum whose excess mean residual along its rays exceeds 2% of the
    /// projection peak; from then on it is fitted with the other latents. Needs ≥ 2 view
    /// directions (see [`ResidualMode`]). Default 1, range 0..=8 (0 disables them).
    #[schemars(range(min = 0, max = 8))]
    pub inclusions: usize,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        Self {
            radial_nodes: 0,
            time_nodes: 0,
            time_axis: TimeAxisKind::Relative,
            latent_updates: LatentUpdates::Batch,
            residual_stride: 2,
            appearance_latent: 8,
            residual_weight: 3.0,
            residual_smoothness: 0.0,
            residual_static: false,
            residual_relative: false,
            displacement_stride: 0,
            displacement_weight: 1e-3,
            frames_per_batch: 4,
            lr_network: 0.05,
            lr_latent: 0.1,
            step_fraction: 0.5,
            inclusions: 1,
        }
    }
}

impl PhysicsConfig {
    fn validate(&self) -> Result<(), ParamError> {
        if self.radial_nodes == 1 || self.radial_nodes > 4096 {
            return Err(ParamError::new(
                "physics.radial_nodes",
                self.radial_nodes,
                "0 (auto) or 2..=4096",
            ));
        }
        check_range("physics.time_nodes", self.time_nodes, 0, 256)?;
        check_range("physics.residual_stride", self.residual_stride, 0, 16)?;
        check_range("physics.appearance_latent", self.appearance_latent, 1, 1024)?;
        check_nonneg("physics.residual_weight", self.residual_weight, 1e6)?;
        check_nonneg("physics.residual_smoothness", self.residual_smoothness, 1e6)?;
        check_range(
            "physics.displacement_stride",
            self.displacement_stride,
            0,
            64,
        )?;
        check_nonneg("physics.displacement_weight", self.displacement_weight, 1e6)?;
        check_range("physics.frames_per_batch", self.frames_per_batch, 1, 4096)?;
        check_pos("physics.lr_network", self.lr_network, 10.0)?;
        check_pos("physics.lr_latent", self.lr_latent, 10.0)?;
        check_pos("physics.step_fraction", self.step_fraction, 2.0)?;
        check_range("physics.inclusions", self.inclusions, 0, 8)
    }
}

/// The `train` stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// `"paper"` or `"default"` (physics-informed). Default `"default"`.
    pub model: ModelKind,
    /// Optimisation steps. Default 400, range 1..=10_000_000.
    #[schemars(range(min = 1, max = 10_000_000))]
    pub iterations: usize,
    /// Seed of every random choice (initialisation, batches, ray jitter). Default 0.
    pub seed: u64,
    /// Weight of the MSE term (on projections normalised by the training peak). Default 1,
    /// range [0, 1e6].
    #[schemars(range(min = 0.0, max = 1e6))]
    pub mse_weight: f64,
    /// Weight of the `1 − SSIM` term. Default 0.01, range [0, 1e6].
    #[schemars(range(min = 0.0, max = 1e6))]
    pub ssim_weight: f64,
    /// Write a checkpoint every this many iterations (with a scratch directory). Default 100,
    /// range 1..=10_000_000.
    #[schemars(range(min = 1, max = 10_000_000))]
    pub checkpoint_every: usize,
    /// Report progress every this many iterations. Default 10, range 1..=10_000_000.
    #[schemars(range(min = 1, max = 10_000_000))]
    pub report_every: usize,
    /// Learning-rate decay: both learning rates fall exponentially to this fraction of their
    /// value by the last iteration (NeRF's schedule; 1 = constant). Default 0.1 (chosen on
    /// `recon64.toml`'s validation sequences: the training sequences' own codes come out 1.6 to
    /// 12 dB closer to the truth than with a constant rate, held-out fits as good), range (0, 1].
    #[schemars(extend("exclusiveMinimum" = 0.0, "maximum" = 1.0))]
    pub lr_decay: f64,
    /// Paper-parity model settings.
    pub paper: PaperConfig,
    /// Physics-informed model settings.
    pub physics: PhysicsConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            model: ModelKind::Default,
            iterations: 400,
            seed: 0,
            mse_weight: 1.0,
            ssim_weight: 0.01,
            checkpoint_every: 100,
            report_every: 10,
            lr_decay: 0.1,
            paper: PaperConfig::default(),
            physics: PhysicsConfig::default(),
        }
    }
}

impl TrainConfig {
    /// The quick preset: a paper or default model small enough for the quick pipeline.
    pub fn quick(model: ModelKind) -> Self {
        match model {
            ModelKind::Paper => Self {
                model,
                iterations: 300,
                ..Self::default()
            },
            ModelKind::Default => Self {
                model,
                iterations: 150,
                ..Self::default()
            },
        }
    }

    /// Checks every value.
    ///
    /// # Errors
    /// A [`ParamError`] naming the TOML key.
    pub fn validate(&self) -> Result<(), ParamError> {
        check_range("iterations", self.iterations, 1, 10_000_000)?;
        check_nonneg("mse_weight", self.mse_weight, 1e6)?;
        check_nonneg("ssim_weight", self.ssim_weight, 1e6)?;
        if self.mse_weight == 0.0 && self.ssim_weight == 0.0 {
            return Err(ParamError::new(
                "mse_weight",
                0,
                "mse_weight and ssim_weight not both 0",
            ));
        }
        check_range("checkpoint_every", self.checkpoint_every, 1, 10_000_000)?;
        check_range("report_every", self.report_every, 1, 10_000_000)?;
        check_pos("lr_decay", self.lr_decay, 1.0)?;
        self.paper.validate()?;
        self.physics.validate()
    }
}

/// What fine-tuning does with the default model's symmetry-breaking latents, the 3D residual and
/// the inclusions (`residual`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum ResidualMode {
    /// `"freeze"` unless every fitted frame has at least 2 distinct view directions (θ mod π for
    /// parallel beams, mod 2π for cone beams): one direction cannot place anything along its
    /// rays, so a residual fitted to it only overfits that view and breaks the symmetry.
    #[default]
    Auto,
    /// Fit the residual with the other latents (from the training mean, under the model's
    /// `residual_weight`), and place and fit the inclusions a quarter of the way through.
    Fit,
    /// Hold the residual at zero and the inclusions off: the sequence is fitted as axisymmetric
    /// (shape and appearance latents only), and the residual's projections are not computed.
    Freeze,
}

/// Where a fit of the default model's profile correction starts (`profile_start`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum ProfileStart {
    /// At zero: the fit starts from the profile the trained network and the mean shape latent
    /// make.
    #[default]
    Zero,
    /// At the regularised Abel inversion of the fitted views (parallel beam only): the
    /// correction starts as the difference between that inversion (per frame, the mean over
    /// the frame's views, least squares over the time nodes) and the profile the fit starts
    /// from, so the fit starts at the classical reconstruction's axisymmetric profile and its
    /// penalty pulls it towards the trained model from there. On the validation sequences of
    /// `recon64.toml` (1 and 4 views, four families) and `recon128.toml` (1, 4 and 8 views,
    /// symmetric and sphere) it scored 0.03–1.02 dB under `"zero"` in every case
    /// (BENCHMARKS.md, "A fit started at the Abel inversion"), so it is not the default.
    Abel,
}

impl ProfileStart {
    fn is_zero(&self) -> bool {
        *self == Self::Zero
    }
}

/// How a fit of the default model projects its voxel terms (`projection`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum FitProjection {
    /// The residual from its own grid (the projection of its trilinear interpolant, not of
    /// that interpolant sampled on the voxels first), and, in parallel beam, the inclusions
    /// from the box of voxels around them: the same voxel values, a fraction of the work.
    #[default]
    Coarse,
    /// Both upsampled or scattered onto the full voxel grid and projected from it, as training
    /// and evaluation do.
    Fine,
}

impl FitProjection {
    fn is_coarse(&self) -> bool {
        *self == Self::Coarse
    }
}

/// The `finetune` stage: fit only the latent codes of a new sequence, network frozen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct FinetuneConfig {
    /// Optimisation steps; 0 (the default) = the model's (see `sdt_field::fit_iterations`):
    /// 300 for the paper model; for the default model 300 at 64³ and fewer voxels, growing
    /// with the grid's largest side `n` as `300·(n/64)²` (1200 at 128³), chosen on the
    /// validation sequences of `recon64.toml` (where 600 iterations lose up to 0.58 dB) and
    /// `recon128.toml` (where 1200 gain 0.38–1.47 dB over 600 on the symmetric family at 1, 4
    /// and 8 views). Range 0..=1_000_000.
    #[schemars(range(min = 0, max = 1_000_000))]
    pub iterations: usize,
    /// Views per frame used: this many of the usable ones, spread evenly through them in view
    /// order (`sdt_field::spread_views`: 1 is the first; 2 of 8 directions 22.5° apart are 0°
    /// and 90°). Default 1, range 1..=100_000.
    #[schemars(range(min = 1, max = 100_000))]
    pub num_views: usize,
    /// Adam learning rate of the latents; 0 = the model's: the paper model's training
    /// `lr_latent`; the default model's the same for a fit without the residual (one view
    /// direction) and `FINETUNE_RESIDUAL_LR` (2) times it for a fit with it. Whatever the rate,
    /// the default model's shape logits step at most so fast that its sharpened sigmoid's
    /// argument moves by `FINETUNE_SHAPE_STEP` (1.25) an iteration. Default 0, range [0, 10].
    #[schemars(range(min = 0.0, max = 10.0))]
    pub lr: f64,
    /// Learning-rate decay: the rate falls exponentially to this fraction of `lr` by the last
    /// iteration (1 = constant). Default 1: on `recon64.toml`'s validation sequences a decay to
    /// 0.1 or 0.01 left the 4- and 8-view fits up to 5.8 dB short of the constant rate's (0.05
    /// to 0.16 dB on density noise; 300 iterations do not converge them). Range (0, 1].
    #[schemars(extend("exclusiveMinimum" = 0.0, "maximum" = 1.0))]
    pub lr_decay: f64,
    /// Weight of the `|z|²/2` penalty on the latent codes (MedNeRF's fine-tuning prior).
    /// Default 1e-4, range [0, 1e6].
    #[schemars(range(min = 0.0, max = 1e6))]
    pub latent_penalty: f64,
    /// Record PSNR/SSIM of the fitted views every this many iterations. Default 10, range
    /// 1..=1_000_000.
    #[schemars(range(min = 1, max = 1_000_000))]
    pub record_every: usize,
    /// Seed (ray jitter, patches). Default 0.
    pub seed: u64,
    /// The default model's residual latent: `"auto"` (default), `"fit"` or `"freeze"` (see
    /// [`ResidualMode`]). The paper model has none and ignores it.
    pub residual: ResidualMode,
    /// Which of a split's sequences the `finetune` stage fits: `"test"` (default),
    /// `"validation"` or `"training"` (see [`FitSequences`]). [`crate::finetune`] fits the
    /// sequence it is given (a training sequence from its own trained codes when this is
    /// `"training"`); this tells the caller which to give it. Left out of the serialised form
    /// when `"test"`, so configurations written before it existed keep their keys.
    #[serde(skip_serializing_if = "FitSequences::is_test")]
    pub sequences: FitSequences,
    /// The default model: the most one step moves the argument `β·logit` of its heavy
    /// fraction's sigmoid (`β`, the trained sharpness): the shape logits step at the rate times
    /// `min(1, shape_step / (β·rate))`, the other latents at the rate. Default 1.25
    /// (`FINETUNE_SHAPE_STEP`), range (0, 100]. Left out of the serialised form at its default.
    #[serde(skip_serializing_if = "is_default_shape_step")]
    #[schemars(extend("default" = 1.25, "exclusiveMinimum" = 0.0, "maximum" = 100.0))]
    pub shape_step: f64,
    /// The default model: weight of the L2 penalty (mean square, in units of the attenuation
    /// scale) on a profile correction, an axisymmetric `[z, r]` grid per time node that a fit
    /// adds to the profile the network and the shape latent make (a latent of the fit's own,
    /// network still frozen), so that a fit can place partial-volume values and details the
    /// sharpened sigmoid cannot; 0 = none (the shape and appearance latents alone). Default 0.1
    /// (`FINETUNE_PROFILE_WEIGHT`, chosen on the validation sequences of `recon64.toml` and
    /// `recon128.toml`), range [0, 1e6]. Left out of the serialised form at its default.
    #[serde(skip_serializing_if = "is_default_profile_weight")]
    #[schemars(extend("default" = 0.1, "minimum" = 0.0, "maximum" = 1e6))]
    pub profile_weight: f64,
    /// The default model: Adam learning rate of the profile correction (in units of the
    /// attenuation scale per iteration), whatever the other latents' rate. Default 0.03
    /// (`FINETUNE_PROFILE_RATE`), range (0, 10]. Left out of the serialised form at its default.
    #[serde(skip_serializing_if = "is_default_profile_rate")]
    #[schemars(extend("default" = 0.03, "exclusiveMinimum" = 0.0, "maximum" = 10.0))]
    pub profile_rate: f64,
    /// What an iteration draws: this many of the fitted frames (the default model) or images
    /// (the paper model); 0 (the default) = the training batch. As many as there are fitted
    /// frames (images) or more = every one every iteration, the same gradient whatever the
    /// seed. Range 0..=4096. Left out of the serialised form at its default.
    #[serde(skip_serializing_if = "is_zero_usize")]
    #[schemars(range(min = 0, max = 4096))]
    pub batch: usize,
    /// The default model: where the profile correction starts, `"zero"` (default) or
    /// `"abel"` (see [`ProfileStart`]; needs `profile_weight > 0` and a parallel beam). Left
    /// out of the serialised form at its default.
    #[serde(skip_serializing_if = "ProfileStart::is_zero")]
    pub profile_start: ProfileStart,
    /// The default model: how the fit projects its residual and inclusions, `"coarse"`
    /// (default) or `"fine"` (see [`FitProjection`]). The fitted latents are evaluated on the
    /// full voxel grid either way. Left out of the serialised form at its default.
    #[serde(skip_serializing_if = "FitProjection::is_coarse")]
    pub projection: FitProjection,
    /// The default model, parallel beam: the ridge weight of a closed-form solve for the
    /// profile correction after the last iteration, the rest of the fit held (0 = none). Each fitted frame's residual views
    /// (its data minus the fit's projections of them) are Abel-inverted with the `baseline`
    /// stage's smoothing (λ = 1e-3) and a ridge of this weight divided by the frame's number of
    /// views (a Gaussian prior centred on the fit, against the views' mean), and the inversion
    /// is added to the correction (least squares over the time nodes). So what the views
    /// determine comes from the data, as in the Abel baseline, and what they leave free from the
    /// model. Default 10, chosen on `pipelines/recon64.toml`'s validation sequences against 0.1
    /// to 100 and 0 (BENCHMARKS.md, "A closed-form profile solve at the end of a fit"); 0 = no
    /// solve. A fit without a profile correction (`profile_weight = 0`) or in a cone beam has
    /// none. Range [0, 1e6]. Left out of the serialised form at its default.
    #[serde(skip_serializing_if = "is_default_profile_solve")]
    #[schemars(extend("default" = 10.0, "minimum" = 0.0, "maximum" = 1e6))]
    pub profile_solve: f64,
    /// The default model, parallel beam: the profile solve chooses its ridge per frame by the
    /// discrepancy principle on the mean of the frame's residual views when the sequence's
    /// detector noise is known (`τ` > 0; 0 = the fixed ridge `profile_solve` everywhere). Of
    /// the ridges `profile_solve · 2^−k` (k = 0 … 15), each frame takes the weakest whose
    /// inversion leaves the mean residual view a noise-weighted misfit (against the noise a
    /// mean of the views keeps: `var` from the `project` stage's noise model over the views'
    /// count) of at least `τ + max(0, S − 1)` times its pixels, `S` the views' spread about
    /// their mean in units of their noise (1 for noise alone; more where the views disagree,
    /// as a 3D perturbation's do; see `profile_solve_mirror` for the goal by default);
    /// `profile_solve` itself where its misfit is already under that, and for a frame with one
    /// view. So a frame whose views agree and whose axisymmetric part is off by more than the
    /// noise hands that part to the views, as the Abel baseline does, and one that already
    /// matches keeps the prior's ridge. Default 0.9 (finetune version 16), chosen on the
    /// validation sequences of `pipelines/recon64.toml`, `recon128.toml` and
    /// `paper-experiment.toml` against 0 (BENCHMARKS.md, "The profile solve's ridge by the
    /// discrepancy principle"). Noise-free data take the fixed ridge. Range [0, 100]. Left out
    /// of the serialised form at its default.
    #[serde(skip_serializing_if = "is_default_profile_discrepancy")]
    #[schemars(extend("default" = 0.9, "minimum" = 0.0, "maximum" = 100.0))]
    pub profile_solve_discrepancy: f64,
    /// Under `profile_solve_discrepancy > 0` (it has no effect at the fixed ridge): also judge
    /// how much of the mean residual view is 3D content by its odd part about the axis, which
    /// no profile projects to (a perturbation off the axis splits about evenly between the odd
    /// and the even part), and not only by the views' spread, which views from nearby
    /// directions keep small. The goal is then `τ − 1/2 + O + max(0, O − 1/2, (S − 1)/2)`, `O`
    /// the odd part's misfit per pixel (1/2 for noise alone): the even part keeps its noise
    /// share and the 3D content either estimate finds, which is `τ + max(0, S − 1)` where the
    /// two agree. A detector off the axis (`offset_u ≠ 0`) has no mirror column to compare,
    /// and there the spread alone sets the goal (the fit's `profile_solve` records have no
    /// `misfit_odd`). Default true: on `recon64.toml`'s validation point the spread alone
    /// handed the density-noise family's smooth perturbation (odd part 11 times the noise) to
    /// the profile and lost 0.26 dB. Left out of the serialised form at its default.
    #[serde(skip_serializing_if = "is_true")]
    #[schemars(extend("default" = true))]
    pub profile_solve_mirror: bool,
    /// The default model: the ridge weight of a closed-form solve for the residual latent after
    /// the last iteration (and after the profile solve), the rest of the fit held (0 = none).
    /// Each fitted frame's residual views (its data minus the fit's projections) are solved
    /// for on the residual's own grid by ridge-regularised least squares, the ridge this
    /// weight divided by the frame's number of views, in units of the mean diagonal of the
    /// frame's projector's normal matrix (so, as for `profile_solve`, the same prior against
    /// one view's data whatever their number). The solution is added to the residual latent
    /// (least squares over its time nodes): what the views determine of the 3D perturbation
    /// comes from the data, and what they leave free stays the fit's. Under
    /// `residual_solve_discrepancy` (the default where the detector noise is known) this is
    /// the weakest ridge the discrepancy principle may take, and noise-free data take it
    /// itself. Default 3, chosen with `residual_solve_discrepancy = 0.9` on
    /// `pipelines/recon64.toml`'s validation sequences against floors of 1, 10 and 30 (and, as a
    /// fixed ridge, against 3 to 300 and none; BENCHMARKS.md, "A closed-form residual solve at
    /// the end of a fit" and "The residual solve's ridge by the discrepancy principle"). A fit
    /// without the residual (one view direction, `residual = "freeze"`) or that projects it on
    /// the full grid (`projection = "fine"`) has none. Range [0, 1e6]. Left out of the
    /// serialised form at its default.
    #[serde(skip_serializing_if = "is_default_residual_solve")]
    #[schemars(extend("default" = 3.0, "minimum" = 0.0, "maximum" = 1e6))]
    pub residual_solve: f64,
    /// The residual solve weighs each detector pixel by the inverse of its Poisson variance,
    /// `e^−p` for the data's line integral `p` (normalised to mean 1): `true` (the default) or
    /// equally (`false`). Chosen on `pipelines/recon64.toml`'s validation sequences: weighted
    /// at ρ = 30 against equal weights at ρ = 100 (each the smallest ridge tried that loses on
    /// no row), +0.09 to +0.20 dB on the symmetric, sphere and deformation families at 4 and 8
    /// views, −0.08 and −0.32 on density noise. Left out of the serialised form at its default.
    #[serde(skip_serializing_if = "is_true")]
    #[schemars(extend("default" = true))]
    pub residual_solve_poisson: bool,
    /// The default model: the residual solve chooses its ridge per frame by the discrepancy
    /// principle when the sequence's detector noise is known (`τ` > 0; 0 = the fixed ridge
    /// `residual_solve` everywhere). Of the ridges `residual_solve · 2^k` (k = 0 … 12, solved
    /// at once by multi-shift conjugate gradients), each frame takes the weakest whose solution
    /// leaves a noise-weighted misfit `χ² = Σ (data − fit)² / var` (`var` from the `project`
    /// stage's noise model) of at least `τ` times its number of pixels, what noise alone
    /// would leave, the strongest when each leaves less; a frame whose misfit before the solve
    /// is already under that gets no solve. The misfits are taken from the strongest ridge
    /// down as each system converges, and the first under the goal ends the solve, so a frame
    /// costs what its chosen ridge needs (at 128³ most frames choose a strong one, which
    /// converges in tens of products where the floor's takes 200). So views that hold nothing
    /// but photon noise put none into the volume, whatever the grid and the number of views,
    /// where a fixed ridge fitted the noise of a low-contrast 128³ sequence. Default 0.9,
    /// chosen on `pipelines/recon64.toml`'s validation sequences against 0.8, 0.95 and 1
    /// (BENCHMARKS.md, "The residual solve's ridge by the discrepancy principle"). Noise-free
    /// data (`noise = none`) take the fixed ridge. Range [0, 100]. Left out of the serialised
    /// form at its default.
    #[serde(skip_serializing_if = "is_default_discrepancy")]
    #[schemars(extend("default" = 0.9, "minimum" = 0.0, "maximum" = 100.0))]
    pub residual_solve_discrepancy: f64,
    /// The default model: the residual solve's prior is Gaussian-correlated over this length,
    /// in units of the cylinder's radius R (0 = uncorrelated cells, a plain ridge). The solve
    /// is for `y` with the cells `S y`, `S` a Gaussian blur of this standard deviation (zero
    /// outside the residual's box, truncated at 3σ), so the prior covariance is `S²`: a
    /// solution smooth over this length, the same length whatever the grid. Default 0.05,
    /// chosen on `pipelines/recon64.toml`'s validation sequences against 0, 0.03, 0.07 and 0.15
    /// (BENCHMARKS.md, "The residual solve's ridge by the discrepancy principle"). Range [0, 1].
    /// Left out of the serialised form at its default.
    #[serde(skip_serializing_if = "is_default_smoothing")]
    #[schemars(extend("default" = 0.05, "minimum" = 0.0, "maximum" = 1.0))]
    pub residual_solve_smoothing: f64,
    /// The default model: the residual solve's prior as a sum of independent terms, each a
    /// smooth field times a map of the fit's own volume, with these weights (see
    /// [`ResidualPrior`]). Default `{ uniform = 1, relative = 0, shared_relative = 2,
    /// shared_displacement = 10 }` (version 15): a smooth perturbation of each frame's own,
    /// plus a density fluctuation and a displacement of the interfaces that are fixed in space,
    /// one for all the sequence's fitted frames, solved for jointly. Chosen on
    /// `pipelines/recon64.toml`'s validation sequences at 4 views against version 14's `{
    /// uniform = 1, relative = 1 }` and 20 other weightings with shared terms: the largest sum of
    /// the four families' changes (+0.40 dB: symmetric +0.07, sphere +0.10, deformation +0.15,
    /// density noise +0.08; at 8 and 2 views none down either), for about 1.25 times the fit's
    /// time at 64³ (BENCHMARKS.md, "Shared terms: a residual fixed in space, solved over all the
    /// frames").
    /// Version 14's default was chosen among weightings costing no more than version 13's;
    /// this one is not. Left out of the serialised form at its default.
    #[serde(skip_serializing_if = "ResidualPrior::is_default")]
    pub residual_solve_prior: ResidualPrior,
}

/// The residual solve's prior (`residual_solve_prior`): the solution is `Σ_k w_k D_k S_k y_k`,
/// a term per non-zero weight, each `y_k` white, `S_k` a Gaussian blur and `D_k` a map of the
/// fit's own attenuation `μ` (its volume before the solve, averaged onto the residual's cells,
/// negative values taken as zero) divided by the mean of `μ` over the cells where it is
/// positive. So the prior covariance is `Σ_k w_k² D_k S_k² D_k`: the weights set the terms'
/// sizes against each other, and the ridge (in units of the operator's mean normal diagonal,
/// which the maps scale) the whole prior's against the data.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ResidualPrior {
    /// Weight of the uniform term (`D = 1`, `S` over `residual_solve_smoothing`: a smooth
    /// perturbation anywhere in the residual's box). Default 1, range [0, 1e3].
    #[schemars(extend("default" = 1.0, "minimum" = 0.0, "maximum" = 1e3))]
    pub uniform: f64,
    /// Weight of the relative term (`D = μ / μ̄`, `S` over `residual_solve_smoothing`: a
    /// density fluctuation `δρ = ρ·n`, in proportion to the material there, a field of its own
    /// in each frame). Default 0 (1 in version 14), range [0, 1e3].
    #[schemars(extend("default" = 0.0, "minimum" = 0.0, "maximum" = 1e3))]
    pub relative: f64,
    /// Weight of the gradient term (`D = |∇μ| / μ̄`, the gradient in units of the residual's
    /// cell, `S` over `residual_solve_smoothing`: a perturbation at the interfaces, of either
    /// sign). Default 0, range [0, 1e3].
    #[schemars(extend("default" = 0.0, "minimum" = 0.0, "maximum" = 1e3))]
    pub gradient: f64,
    /// Weight of the displacement term: `−u·∇μ / μ̄` for a displacement `u` (in cells) whose
    /// three components are white fields blurred over `displacement_smoothing`, a smooth
    /// displacement of the fitted state's interfaces, its sign set by theirs. Default 0, range
    /// [0, 1e3].
    #[schemars(extend("default" = 0.0, "minimum" = 0.0, "maximum" = 1e3))]
    pub displacement: f64,
    /// The displacement's correlation length in units of R (default 0.15, range [0, 1]).
    #[schemars(extend("default" = 0.15, "minimum" = 0.0, "maximum" = 1.0))]
    pub displacement_smoothing: f64,
    /// Weight of a shared uniform term: the uniform term's form, but one field for all the
    /// sequence's fitted frames (a perturbation fixed in space), solved jointly with every
    /// frame's own terms. Default 0, range [0, 1e3].
    #[schemars(extend("default" = 0.0, "minimum" = 0.0, "maximum" = 1e3))]
    pub shared_uniform: f64,
    /// Weight of a shared relative term: `D_t = μ_t / μ̄_t` of each fitted frame `t` times one
    /// smooth field `n` for all of them, a density fluctuation fixed in space (`ρ_t·n`, the
    /// `perturb` stage's density noise), which every frame's views then see at once. Default
    /// 2, range [0, 1e3].
    #[schemars(extend("default" = 2.0, "minimum" = 0.0, "maximum" = 1e3))]
    pub shared_relative: f64,
    /// Weight of a shared displacement term: `−u·∇μ_t / μ̄_t` with one displacement `u` (blurred
    /// over `displacement_smoothing`) for all the fitted frames, a deformation fixed in space
    /// (the `perturb` stage's). Default 10, range [0, 1e3].
    #[schemars(extend("default" = 10.0, "minimum" = 0.0, "maximum" = 1e3))]
    pub shared_displacement: f64,
}

impl Default for ResidualPrior {
    fn default() -> Self {
        Self {
            uniform: 1.0,
            relative: 0.0,
            gradient: 0.0,
            displacement: 0.0,
            displacement_smoothing: 0.15,
            shared_uniform: 0.0,
            shared_relative: 2.0,
            shared_displacement: 10.0,
        }
    }
}

impl ResidualPrior {
    fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// The uniform term alone at weight 1: the plain smooth prior (version 13's), which needs
    /// no map of the fitted volume.
    #[must_use]
    pub fn is_plain(&self) -> bool {
        self.own() == [1.0, 0.0, 0.0, 0.0] && !self.has_shared()
    }

    /// The weights of each frame's own terms: uniform, relative, gradient, displacement.
    #[must_use]
    pub fn own(&self) -> [f64; 4] {
        [
            self.uniform,
            self.relative,
            self.gradient,
            self.displacement,
        ]
    }

    /// The weights of the terms shared by a sequence's fitted frames, in [`Self::own`]'s order
    /// (no shared gradient term).
    #[must_use]
    pub fn shared(&self) -> [f64; 4] {
        [
            self.shared_uniform,
            self.shared_relative,
            0.0,
            self.shared_displacement,
        ]
    }

    /// Whether a term is shared by the fitted frames (the solve is then one for all of them).
    #[must_use]
    pub fn has_shared(&self) -> bool {
        self.shared().iter().any(|&w| w > 0.0)
    }

    /// Checks every weight, and that one is positive.
    ///
    /// # Errors
    /// A [`ParamError`] naming the key under `residual_solve_prior`.
    pub fn validate(&self) -> Result<(), ParamError> {
        check_nonneg("residual_solve_prior.uniform", self.uniform, 1e3)?;
        check_nonneg("residual_solve_prior.relative", self.relative, 1e3)?;
        check_nonneg("residual_solve_prior.gradient", self.gradient, 1e3)?;
        check_nonneg("residual_solve_prior.displacement", self.displacement, 1e3)?;
        check_nonneg(
            "residual_solve_prior.displacement_smoothing",
            self.displacement_smoothing,
            1.0,
        )?;
        check_nonneg(
            "residual_solve_prior.shared_uniform",
            self.shared_uniform,
            1e3,
        )?;
        check_nonneg(
            "residual_solve_prior.shared_relative",
            self.shared_relative,
            1e3,
        )?;
        check_nonneg(
            "residual_solve_prior.shared_displacement",
            self.shared_displacement,
            1e3,
        )?;
        let total: f64 = self.own().iter().chain(&self.shared()).sum();
        if total == 0.0 {
            return Err(ParamError::new(
                "residual_solve_prior",
                "all weights 0",
                "at least one of uniform, relative, gradient, displacement, shared_uniform, shared_relative and shared_displacement > 0 (set residual_solve = 0 for no solve)",
            ));
        }
        Ok(())
    }
}

/// The residual solve's default prior correlation length (`residual_solve_smoothing`).
pub const FINETUNE_RESIDUAL_SMOOTHING: f64 = 0.05;

fn is_default_smoothing(v: &f64) -> bool {
    *v == FINETUNE_RESIDUAL_SMOOTHING
}

/// The residual solve's default discrepancy factor (`residual_solve_discrepancy`).
pub const FINETUNE_RESIDUAL_DISCREPANCY: f64 = 0.9;

fn is_default_discrepancy(v: &f64) -> bool {
    *v == FINETUNE_RESIDUAL_DISCREPANCY
}

/// The closed-form residual solve's default ridge (`residual_solve`).
pub const FINETUNE_RESIDUAL_SOLVE: f64 = 3.0;

fn is_default_residual_solve(v: &f64) -> bool {
    *v == FINETUNE_RESIDUAL_SOLVE
}

fn is_true(v: &bool) -> bool {
    *v
}

/// The closed-form profile solve's default ridge (`profile_solve`).
pub const FINETUNE_PROFILE_SOLVE: f64 = 10.0;

fn is_default_profile_solve(v: &f64) -> bool {
    *v == FINETUNE_PROFILE_SOLVE
}

/// The profile correction's default penalty weight (`profile_weight`).
pub const FINETUNE_PROFILE_WEIGHT: f64 = 0.1;

fn is_default_profile_weight(v: &f64) -> bool {
    *v == FINETUNE_PROFILE_WEIGHT
}

/// The profile correction's default rate (`profile_rate`).
pub const FINETUNE_PROFILE_RATE: f64 = 0.03;

fn is_default_profile_rate(v: &f64) -> bool {
    *v == FINETUNE_PROFILE_RATE
}

/// The profile solve's default discrepancy goal (`profile_solve_discrepancy`).
pub const FINETUNE_PROFILE_DISCREPANCY: f64 = 0.9;

fn is_default_profile_discrepancy(v: &f64) -> bool {
    *v == FINETUNE_PROFILE_DISCREPANCY
}

fn is_zero_usize(v: &usize) -> bool {
    *v == 0
}

fn is_default_shape_step(v: &f64) -> bool {
    *v == crate::physics::FINETUNE_SHAPE_STEP
}

/// Which held-out sequences of a split a fine-tuning fits (`sequences`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum FitSequences {
    /// The test sequences (the split's `held_out` group; roles 4 and 5): score them once.
    #[default]
    #[serde(alias = "held_out")]
    Test,
    /// The validation sequences (roles 6 and 7): for choosing constants.
    Validation,
    /// The training sequences (role 1, their training views), each refined from the codes
    /// training learned for it, network frozen: training visits each frame only a few dozen
    /// times, a fit hundreds. `evaluate` scores them in place of the trained codes when bound
    /// as its `refined` input. `num_views` still applies: set it to the split's `train_views`
    /// to refine from all of them (its default, 1, fits one direction, without the residual).
    Training,
}

impl FitSequences {
    fn is_test(&self) -> bool {
        *self == Self::Test
    }
}

impl Default for FinetuneConfig {
    fn default() -> Self {
        Self {
            iterations: 0,
            num_views: 1,
            lr: 0.0,
            lr_decay: 1.0,
            latent_penalty: 1e-4,
            record_every: 10,
            seed: 0,
            residual: ResidualMode::Auto,
            sequences: FitSequences::Test,
            shape_step: crate::physics::FINETUNE_SHAPE_STEP,
            profile_weight: FINETUNE_PROFILE_WEIGHT,
            profile_rate: FINETUNE_PROFILE_RATE,
            profile_start: ProfileStart::Zero,
            batch: 0,
            projection: FitProjection::Coarse,
            profile_solve: FINETUNE_PROFILE_SOLVE,
            profile_solve_discrepancy: FINETUNE_PROFILE_DISCREPANCY,
            profile_solve_mirror: true,
            residual_solve: FINETUNE_RESIDUAL_SOLVE,
            residual_solve_poisson: true,
            residual_solve_discrepancy: FINETUNE_RESIDUAL_DISCREPANCY,
            residual_solve_smoothing: FINETUNE_RESIDUAL_SMOOTHING,
            residual_solve_prior: ResidualPrior::default(),
        }
    }
}

impl FinetuneConfig {
    /// Checks every value.
    ///
    /// # Errors
    /// A [`ParamError`] naming the TOML key.
    pub fn validate(&self) -> Result<(), ParamError> {
        check_range("iterations", self.iterations, 0, 1_000_000)?;
        check_range("num_views", self.num_views, 1, 100_000)?;
        check_nonneg("lr", self.lr, 10.0)?;
        check_pos("lr_decay", self.lr_decay, 1.0)?;
        check_nonneg("latent_penalty", self.latent_penalty, 1e6)?;
        check_pos("shape_step", self.shape_step, 100.0)?;
        check_nonneg("profile_weight", self.profile_weight, 1e6)?;
        check_pos("profile_rate", self.profile_rate, 10.0)?;
        if self.profile_start == ProfileStart::Abel && self.profile_weight == 0.0 {
            return Err(ParamError::new(
                "profile_start",
                "abel",
                "\"zero\" when profile_weight = 0 (there is no profile correction to start)",
            ));
        }
        check_nonneg("profile_solve", self.profile_solve, 1e6)?;
        check_nonneg(
            "profile_solve_discrepancy",
            self.profile_solve_discrepancy,
            100.0,
        )?;
        check_nonneg("residual_solve", self.residual_solve, 1e6)?;
        check_nonneg(
            "residual_solve_discrepancy",
            self.residual_solve_discrepancy,
            100.0,
        )?;
        check_nonneg(
            "residual_solve_smoothing",
            self.residual_solve_smoothing,
            1.0,
        )?;
        self.residual_solve_prior.validate()?;
        check_range("batch", self.batch, 0, 4096)?;
        check_range("record_every", self.record_every, 1, 1_000_000)
    }
}

/// A classical reconstruction run beside the fields (all from `sdt-xray`, on the fitted views).
///
/// The `*_support` variants know the support (the material cylinder of radius `R`, full
/// height; everything outside is air), as the fields do: FBP/FDK is zeroed outside it after
/// reconstruction, SIRT and CGLS are constrained to it inside their iterations (they solve for
/// the voxels inside only, through the projector restricted to them). The Abel inversion is
/// axisymmetric up to `R` by construction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Baseline {
    /// Filtered back-projection (parallel beam) or FDK (cone beam), Ram–Lak filter.
    Fbp,
    /// [`Baseline::Fbp`], zero outside the support.
    FbpSupport,
    /// Conjugate gradients on the normal equations, 3D voxels through the projector.
    Cgls,
    /// [`Baseline::Cgls`] on the voxels of the support only.
    CglsSupport,
    /// Simultaneous iterative reconstruction, 3D voxels, non-negative.
    Sirt,
    /// [`Baseline::Sirt`] on the voxels of the support only.
    SirtSupport,
    /// Abel inversion (regularised least squares on the exact Abel matrix, averaged over the
    /// fitted views; parallel beam only, skipped for cone beams).
    Abel,
}

/// The `evaluate` stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct EvaluateConfig {
    /// Angles (degrees) of the angular table; each row uses the nearest view. Default
    /// `[0, 90, 180, 270, 360]`.
    pub angles_deg: Vec<f64>,
    /// Most held-out views rendered per frame (evenly subsampled; the angular table's views are
    /// always included). Default 72, range 1..=100_000.
    #[schemars(range(min = 1, max = 100_000))]
    pub max_views: usize,
    /// Region radius as a multiple of each perturbation's radius. Default 1.5, range (0, 100].
    #[schemars(extend("exclusiveMinimum" = 0.0, "maximum" = 100.0))]
    pub region_scale: f64,
    /// Threshold ε of the bubble and spike fronts. Default 0.05, range (0, 0.5).
    #[schemars(extend("exclusiveMinimum" = 0.0, "exclusiveMaximum" = 0.5))]
    pub descriptor_epsilon: f64,
    /// Produce SVG figures. Default true.
    pub figures: bool,
    /// Also score the training sequences, with the latent codes training learned for them, at
    /// their held-out views and later frames (a split's `test_view` and `test_time` samples).
    /// [`crate::evaluate`] scores the cases it is given; this tells the caller which to build.
    /// Default true.
    pub training_sequences: bool,
}

impl Default for EvaluateConfig {
    fn default() -> Self {
        Self {
            angles_deg: vec![0.0, 90.0, 180.0, 270.0, 360.0],
            max_views: 72,
            region_scale: 1.5,
            descriptor_epsilon: 0.05,
            figures: true,
            training_sequences: true,
        }
    }
}

impl EvaluateConfig {
    /// Checks every value.
    ///
    /// # Errors
    /// A [`ParamError`] naming the TOML key.
    pub fn validate(&self) -> Result<(), ParamError> {
        if let Some(a) = self.angles_deg.iter().find(|a| !a.is_finite()) {
            return Err(ParamError::new("angles_deg", a, "finite angles in degrees"));
        }
        check_range("max_views", self.max_views, 1, 100_000)?;
        check_pos("region_scale", self.region_scale, 100.0)?;
        if !(self.descriptor_epsilon > 0.0 && self.descriptor_epsilon < 0.5) {
            return Err(ParamError::new(
                "descriptor_epsilon",
                self.descriptor_epsilon,
                "(0, 0.5)",
            ));
        }
        Ok(())
    }
}
