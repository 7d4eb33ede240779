//! sdt's physics-informed field: an axisymmetric two-material profile modulated by latent codes,
//! plus a coarse 3D residual, projected through exact linear operators.
//!
//! For sequence `s` at time `t` (time nodes interpolated linearly; by default `t` is the
//! sequence's relative time, 0 at its first frame and 1 at its last, see
//! [`crate::PhysicsConfig::time_axis`]):
//! - heavy fraction `h(r, z) = σ(β·(B(r, z, t) + S_s(r, z, t)))`, with `B` the shared base field
//!   (the network), `S_s` the shape latent (a `[z, r]` grid per time node) and `β` a learned
//!   sharpness;
//! - attenuation `μ = m·(softplus(a₀) + softplus(a₁)·h) + m·R_s(x, y, z, t)`, with
//!   `(a₀, a₁) = W z_app + b` decoded from the appearance latent (the two fluids), `m` a fixed
//!   scale from the data, and `R_s` the residual latent on a coarse 3D grid;
//! - `K` inclusions per sequence (balls, fixed in time, whose density `ρ_k` replaces the fluid's):
//!   `μ ← μ + Σ_k m_k(x)·(ρ_k − μ_axi(x))` with a soft indicator
//!   `m_k = σ((r_k − |x − c_k|) / w)`, `w` = 0.15 voxel (the logistic's spread, 0.27 voxel, is
//!   a voxel's partial-volume ramp, 1/√12); centre, radius and density are latent codes, placed
//!   where the back-projected residual of the views has its largest non-axisymmetric excess
//!   (see [`crate::PhysicsConfig::inclusions`]) and then fitted; they are fixed in time, as the
//!   `perturb` stage draws spheres by default (`per_frame = false`), and a sphere redrawn in every
//!   frame is left to the residual grid;
//! - the profile goes through `sdt-xray`'s exact Abel operator (parallel beam) or a ray-marched
//!   sampler (cone beam), the residual through trilinear upsampling and `sdt-xray`'s projector,
//!   both as the custom differentiable op of [`crate::project_op`].
//!
//! Training steps only the latent rows of each batch's sequences by default (row-sparse Adam,
//! see [`crate::PhysicsConfig::latent_updates`]), so that an iteration costs the same however
//! many sequences are trained.
//!
//! Fine-tuning from a single view direction holds the residual at zero and the inclusions off
//! (see [`crate::ResidualMode`]); inclusions are placed a quarter of the way through a fit.
//!
//! Files: `layout` (sizes, network and latents), `render` (operators, projections, volumes),
//! `detect` (placing the inclusions), `field` (the crate's model trait implemented).

mod detect;
mod field;
mod layout;
mod render;

pub use layout::{
    FINETUNE_RESIDUAL_LR, FINETUNE_SHAPE_STEP, INCLUSION_COLUMNS, INCLUSION_EDGE, INCLUSION_REACH,
    PhysicsLatents, PhysicsLayout, PhysicsNet,
};
