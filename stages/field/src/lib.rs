//! sdt-field: 4D fields `μ(x, y, z, t)` of Rayleigh–Taylor sequences, trained from sparse X-ray
//! projections only, fitted to a new sequence by optimising only its latent codes, and judged
//! against ground-truth volumes (burn, CPU by default).
//!
//! Three steps, one function each, all deterministic given their seeds (whatever the thread
//! count):
//! - [`train`] fits a shared network and one latent code per training sequence (an
//!   auto-decoder) to the usable views of a [`TrainingSet`], with checkpoints and resume;
//! - [`finetune`] fits, network frozen, the latent code of a new [`Sequence`] to its first
//!   `num_views` usable views per frame, recording PSNR/SSIM against iterations (the default
//!   model's 3D residual and inclusions only where every fitted frame has ≥ 2 view directions:
//!   one direction cannot place anything along its rays, see [`ResidualMode`]);
//! - [`reconstruct_baselines`] makes the classical `sdt-xray` reconstructions (FBP/FDK, SIRT,
//!   CGLS, Abel; plain and constrained to the support) of a sequence from the views its fit
//!   sees, once per sequence;
//! - [`evaluate`] renders each case's held-out views (never a fitted view's mirror) and volumes
//!   and reports projection, volume (inside the material's [`Support`], and over the whole
//!   box), region, angular and mixing-descriptor metrics against precomputed ground-truth
//!   volumes, beside the precomputed baselines scored the same way, plus SVG figures
//!   (`sdt-plot`).
//!
//! Two models ([`ModelKind`]): `"default"`, sdt's physics-informed field (an axisymmetric
//! two-material profile modulated by the latent codes, plus a coarse 3D residual and compact dense
//! inclusions for what symmetry cannot explain, projected through `sdt-xray`'s exact operators,
//! see [`physics`]), and `"paper"`, a MedNeRF-style MLP rendered by
//! sampling along the rays ([`paper`]). Units follow `docs/conventions.md`: projections are line
//! integrals of attenuation `μ = κ·ρ`, volumes are `[t, z, y, x]` attenuations.
//!
//! ## Getting started
//! ```
//! use ndarray::{Array2, Array4, s};
//! use sdt_field::*;
//! use sdt_xray::{Detector, Geometry, LinearOperator, ParallelBeam, VolumeGrid, VolumeProjector, even_angles};
//!
//! // A 12³ cylinder whose heavy top half (μ = 1.5, light 0.5) rises with time, seen from 4 angles.
//! let grid = VolumeGrid::covering(1.0, 2.0, 12, 12, 12);
//! let geometry = Geometry::Parallel(ParallelBeam { angles: even_angles(4), detector: Detector::matching(&grid) });
//! let times = [0.0, 1.0];
//! let truth = Array4::from_shape_fn((2, 12, 12, 12), |(t, k, j, i)| {
//!     let (x, y, z) = (grid.x_centre(i), grid.y_centre(j), grid.z_centre(k));
//!     if x * x + y * y > 1.0 { 0.0 } else if z > 1.2 - 0.2 * times[t] { 1.5 } else { 0.5f32 }
//! });
//! let a = VolumeProjector::new(grid, &geometry).unwrap();
//! let mut projections = Array4::<f32>::zeros((2, 4, 12, 12));
//! for t in 0..2 {
//!     let p = a.project(truth.slice(s![t, .., .., ..]).as_standard_layout().as_slice().unwrap());
//!     projections.slice_mut(s![t, .., .., ..]).assign(&ndarray::Array3::from_shape_vec((4, 12, 12), p).unwrap());
//! }
//! let sequence = |id: &str, views: usize| Sequence {
//!     id: id.into(),
//!     params: PhysicalParams { gravity: 1.0, atwood: 0.5, amplitude: 0.05 },
//!     times: times.to_vec(),
//!     geometry: geometry.clone(),
//!     grid,
//!     radius: 1.0,
//!     attenuation: 1.0,
//!     interface_height: 1.0,
//!     projections: projections.clone(),
//!     usable: Array2::from_shape_fn((2, 4), |(_, v)| v < views),
//!     regions: vec![],
//!     noise: Noise::default(),
//! };
//! // Train on two views per frame, then fit a "new" sequence from one view per frame.
//! let cfg = TrainConfig { iterations: 20, ..TrainConfig::default() };
//! let model = train(&cfg, &TrainingSet { sequences: vec![sequence("a", 2)] }, None, &mut |p| {
//!     assert!(p.loss.is_finite());
//! }).unwrap();
//! let bytes = model.to_bytes().unwrap(); // what the engine stores; `from_bytes` reads it back
//! let model = TrainedModel::from_bytes(&bytes).unwrap();
//! let held = sequence("b", 1);
//! let fit = finetune(&FinetuneConfig { iterations: 20, ..FinetuneConfig::default() }, &model, &held).unwrap();
//! assert_eq!(fit.views, vec![vec![0], vec![0]]);
//! // FBP from exactly the fitted views, then the evaluation against the ground truth.
//! let fbp = BaselineConfig { methods: vec![Baseline::Fbp], ..BaselineConfig::default() };
//! let baselines = reconstruct_baselines(&fbp, &held, &fit.views).unwrap();
//! let ev = evaluate(
//!     &EvaluateConfig { figures: false, ..EvaluateConfig::default() },
//!     &model,
//!     &[EvalCase { sequence: &held, truth: truth.view(), fit: &fit, heldout: None, baselines: &baselines, baseline_scores: &[] }],
//! ).unwrap();
//! let case = &ev.metrics.cases[0];
//! // View 2 (180°) mirrors the fitted 0° view, and 90°/270° are one direction.
//! assert_eq!(case.heldout_views[0], vec![1, 3]);
//! assert_eq!(case.heldout_directions[0], 1);
//! assert!(case.volume.mean.psnr.is_finite() && case.baselines[0].volume.mean.psnr.is_finite());
//! ```
//!
//! ## Design
//! - One model trait. Both models implement one crate-internal trait, `FieldModel`
//!   (`src/model.rs`): a layout (sizes and constants, serialised in the model header) with a
//!   network and latent codes (burn modules), which builds its operators, computes the loss of
//!   a batch, renders views and volumes, and has hooks for what only some models have (the
//!   default model's single-direction freeze of the residual and its inclusion detection).
//!   Training and fine-tuning are written once, generic over `M: FieldModel`: they hold the
//!   model's concrete burn modules, which autodiff, the optimisers and the record
//!   (de)serialisation need by type (burn's `Module` is not object-safe), and cost nothing at
//!   run time. [`TrainedModel`] keeps its model behind a small object-safe wrapper (the
//!   pattern of the engine's `Stage`/`DynStage`), and evaluation, which only renders, goes
//!   through object-safe `dyn` traits too, so it is compiled once. The config name
//!   (`model = "default" | "paper"`, [`ModelKind`]) is mapped to the type in one place,
//!   `registry::with_model`; a new model is one file implementing the trait, a `ModelKind`
//!   variant and one arm there. The modules form no cycle: the models depend on the trait,
//!   the registry on the models, the algorithms on the registry.
//! - Projection is a burn custom op ([`project_op`]) whose backward pass is the exact adjoint of
//!   the `sdt-xray` operator, so gradients are those of the physics, not of a soft renderer.
//! - Every parameter has a fixed id and every random choice comes from a seeded ChaCha stream
//!   keyed by the iteration ([`TrainConfig::seed`]), so model bytes are reproducible and a resumed
//!   training equals an uninterrupted one bit for bit.
//! - A model may step only the latent rows of each batch's sequences in training
//!   (`FieldModel::row_sparse`; the default model does, `physics.latent_updates`): the rows are
//!   gathered into a module of their own and stepped by a row-sparse Adam (`src/rows.rs`, each
//!   row with its own step count), so an iteration costs the same however many sequences are
//!   trained.
//! - Configurations are serde types with defaults that deny unknown keys; `validate` names the
//!   offending TOML key ([`ParamError`]), which is how the engine's `train`, `finetune` and
//!   `evaluate` stages report bad pipeline files.
mod baseline;
mod config;
mod data;
mod directions;
mod error;
mod evaluate;
mod figures;
mod finetune;
mod fit;
mod fitted;
pub mod loss;
mod model;
pub mod operator;
pub mod paper;
pub mod physics;
mod problem;
pub mod project_op;
mod registry;
mod rows;
mod support;
pub mod time_axis;
mod train;
mod trained;
pub use baseline::{
    BaselineConfig, BaselineVolumes, reconstruct_baselines, restrict as restrict_views,
};
pub use config::*;
pub use data::*;
pub use directions::{fits_residual, spread_views, unique_directions};
pub use error::{FieldError, ParamError};
pub use evaluate::*;
pub use finetune::{
    FinetuneRecord, FinetuneResult, FitSolves, FrameSolve, ProfileSolve, finetune, finetune_with,
    fit_iterations, fitted_inclusions, training_latents,
};
pub use model::{FINETUNE_ITERATIONS, Inclusion, device};
pub use support::Support;
pub use train::{TrainProgress, train, train_with};
pub use trained::TrainedModel;
