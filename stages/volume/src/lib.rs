//! sdt-volume: voxel grids, lifting 2D axisymmetric frames into 3D volumes, perturbations.
//!
//! Axis orders and the lab frame follow `docs/conventions.md`: frames `[t, z, r]`, volumes
//! `[t, z, y, x]`, voxel centres `x_i = (i + 0.5 − nx/2)·dx`.
//!
//! ## Getting started
//! ```
//! use ndarray::Array3;
//! use sdt_volume::{LiftParams, lift};
//! // One frame, 8 axial × 16 radial cells of a cylinder of radius 1 and height 2.
//! let (nz, nr) = (8, 16);
//! let r: Vec<f64> = (0..nr).map(|j| (j as f64 + 0.5) / nr as f64).collect();
//! let z: Vec<f64> = (0..nz).map(|k| 2.0 * (k as f64 + 0.5) / nz as f64).collect();
//! let frames = Array3::from_shape_fn((1, nz, nr), |(_, k, _)| if k < 4 { 0.5 } else { 1.5 });
//! let lifted = lift(frames.view(), &r, &z, 1.0, 2.0, &LiftParams { size: 16, ..Default::default() }).unwrap();
//! let v = lifted.materialize(0); // [z, y, x]
//! assert_eq!(v.dim(), (16, 16, 16));
//! assert_eq!(v[[0, 0, 0]], 0.0); // outside the cylinder
//! assert!((v[[15, 8, 8]] - 1.5).abs() < 1e-6);
//! ```
//!
//! ## Design
//! A lifted frame is kept as its radial profile on the grid's z rows (a lazy volume): the 3D field is
//! `μ(x, y, z) = S(√(x² + y²), z)`, piecewise linear in `r` between nodes `j·dr`, linear in `z`
//! between rows, zero for `r > R`. Consumers that only need projections of symmetric scenes (the
//! Abel path in `sdt-xray`) never build voxels; [`LiftedSequence::materialize`] builds them for the
//! rest. Perturbations ([`perturb`]) are descriptions ([`FramePerturbation`], serde), not volumes:
//! they are evaluated lazily at any point ([`FramePerturbation::density`]) or voxelised with
//! [`materialize_perturbed`], and each declares its support so that projectors ray-march only
//! where the density differs from the symmetric base.

mod error;
mod grid;
mod interp;
mod lift;
mod perturb;
mod validate;

pub use error::{ParamError, VolumeError};
pub use grid::VolumeGrid;
pub use interp::{Interpolation, resample};
pub use lift::{LiftParams, LiftedSequence, ProfileView, lift, z_weights};
pub use perturb::{
    Ball, Deformation, DeformationParams, DensityNoise, FramePerturbation, Mode, NoiseParams,
    PerturbParams, Sphere, SphereParams, Support, Variant, VariantSpec, materialize_perturbed,
    perturb, stream_seed,
};
pub use validate::{validate_frames, validate_volumes};
