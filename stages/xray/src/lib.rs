//! sdt-xray: X-ray acquisition geometry, projectors with exact adjoints, noise and classical
//! reconstruction.
//!
//! Geometry follows `docs/conventions.md`: view angle θ, detector axis `e_u = (cos θ, sin θ, 0)`,
//! parallel rays along `d = (−sin θ, cos θ, 0)`, pixel centres `u_c = (iu + 0.5 − nu/2)·du + offset_u`;
//! projections are `[view, v, u]` per frame.
//!
//! ## Getting started
//! ```
//! use sdt_xray::{Detector, Geometry, LinearOperator, ParallelBeam, VolumeGrid, VolumeProjector, even_angles};
//! let grid = VolumeGrid::cube(16);
//! let geometry = Geometry::Parallel(ParallelBeam { angles: even_angles(8), detector: Detector::matching(&grid) });
//! let a = VolumeProjector::new(grid, &geometry).unwrap();
//! let x = vec![1.0f32; grid.len()]; // a unit cube of side 16
//! let y = a.project(&x);            // [view, v, u]
//! // At θ = 0 every ray crosses 16 voxels of length 1.
//! assert!((y[8 * 16 + 8] - 16.0).abs() < 1e-4);
//! // The adjoint is exact: ⟨A x, y⟩ = ⟨x, Aᵀ y⟩.
//! let aty = a.backproject(&y);
//! let l = sdt_xray::dot_f64(&y, &y);
//! let r = sdt_xray::dot_f64(&x, &aty);
//! assert!((l - r).abs() < 1e-6 * l);
//! ```
//!
//! ## Design
//! - **Projectors are linear operators with exact adjoints** ([`LinearOperator`]). Forward and
//!   adjoint enumerate the very same weights (one function computes them, from the same inputs, in
//!   the same floating-point operations), so the adjoint is the transpose of the discrete forward
//!   operator, not a separately discretised backprojector. That is what gradient-based fitting
//!   (SIRT, CGLS, neural fields) needs.
//! - **Parallel beam is separable.** Parallel rays are horizontal, so a ray at detector row `v`
//!   only sees the slices around height `v`: the operator is a 2D Joseph projector per slice
//!   followed by interpolation from slices to rows. The 2D weights of each ray are computed once and
//!   applied to all slices at once on a `[y, x, z]` copy of the volume, so the hot loop is a
//!   contiguous `acc[z] += w·vol[yx][z]` that the compiler vectorises. The adjoint scatters in
//!   z chunks that each own their slices: no atomics, and every element's sum has the same order
//!   whatever the thread count (determinism).
//! - **Cone beam** uses Joseph's method in 3D; its adjoint walks the rays per z slab, only over
//!   the planes that can reach the slab.
//! - **The Abel path is exact for symmetric scenes.** A lifted frame is the field
//!   `μ(x, y, z) = S(√(x² + y²), z)` with `S` piecewise linear in `r`. A parallel ray at distance
//!   `u` from the axis integrates `2∫ S(r) r/√(r² − u²) dr`, and for each linear piece that
//!   integral has a closed form ([`abel_row`]), so [`AbelOperator`] is the exact projection of the
//!   lazy volume, with no voxels and no ray marching; since the rotation axis is the symmetry axis
//!   the same projection serves every view ([`AbelAllViews`]).
//! - **The scene projector skips what a scene does not need** ([`SceneProjector`],
//!   [`project_scene`]). Per frame it takes the cheapest path that is exact or converged:
//!   symmetric frames use the Abel projection (parallel) or the profile integrated along one
//!   view's rays (cone), copied to every view; spheres are added by superposition, replacing the
//!   base along each analytic chord (`ρ_s·L − ∫_chord ρ_base`, the second term marched over the
//!   chord only); local deformations and noise add the difference `ρ − ρ_base` ray-marched over
//!   their support balls only; global ones add the voxelised difference projected with Joseph's
//!   method. [`ProjectionRecord`] says which path each frame took.
//!
//! ## Projecting a scene
//! ```
//! use ndarray::Array3;
//! use sdt_volume::{LiftParams, PerturbParams, Variant, VariantSpec, lift, perturb};
//! use sdt_xray::{ProjectParams, ProjectionPath, project_scene};
//! let r: Vec<f64> = (0..8).map(|j| (j as f64 + 0.5) / 8.0).collect();
//! let z: Vec<f64> = (0..8).map(|k| (k as f64 + 0.5) / 4.0).collect();
//! let frames = Array3::from_shape_fn((2, 8, 8), |(t, k, _)| if k < 4 + t { 0.5 } else { 1.5 });
//! let seq = lift(frames.view(), &r, &z, 1.0, 2.0, &LiftParams { size: 16, ..Default::default() }).unwrap();
//! let perts = perturb(&seq, &PerturbParams { variant: VariantSpec::One(Variant::Sphere), ..Default::default() }, 7, 0).unwrap();
//! let params = ProjectParams { num_views: 12, ..Default::default() };
//! let (proj, record) = project_scene(&seq, &perts, &params, 7).unwrap();
//! assert_eq!(proj.dim(), (2, 12, 16, 16)); // [t, view, v, u]
//! assert_eq!(record.frames[0].path, ProjectionPath::Superposition);
//! ```

mod abel;
mod cone;
mod error;
mod geometry;
mod noise;
mod operator;
mod parallel;
mod params;
mod projector;
mod recon;
mod scene;

pub use abel::{AbelAllViews, AbelOperator, abel_row};
pub use cone::ConeProjector;
pub use error::{ParamError, XrayError};
pub use geometry::{ConeBeam, Detector, Geometry, ParallelBeam, Ray, even_angles};
pub use noise::{NoiseRecord, apply_detector, blur_image, stream_seed};
pub use operator::{LinearOperator, adjoint_mismatch, dot_f64};
pub use parallel::ParallelProjector;
pub use params::{DetectorSpec, GeometryKind, Method, NoiseModel, Output, ProjectParams};
pub use projector::VolumeProjector;
pub use recon::{AbelInversion, Filter, IterOptions, cgls, fbp, fdk, rows_to_grid, sart, sirt};
pub use scene::{
    FrameRecord, ProjectionPath, ProjectionRecord, SceneProjector, march_profile, project_scene,
};
pub use sdt_volume::{VolumeGrid, z_weights};
