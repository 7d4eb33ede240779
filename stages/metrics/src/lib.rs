//! Image and volume metrics for sdt: PSNR with an explicit peak, SSIM exactly as Wang et al.
//! (2004) in 2D and 3D, region metrics around perturbations, and Rayleigh–Taylor descriptors.
//!
//! Pure Rust on `ndarray`; inputs are `f32` arrays, accumulation is in `f64`.
//!
//! # Getting started
//! ```
//! use ndarray::Array2;
//! use sdt_metrics::{psnr, ssim_2d, data_range};
//!
//! let reference = Array2::from_shape_fn((32, 32), |(v, u)| ((v * u) as f32 * 0.01).sin());
//! let test = reference.mapv(|p| p + 0.001);
//! let peak = data_range(reference.view().into_dyn());
//! let db = psnr(reference.view().into_dyn(), test.view().into_dyn(), peak).unwrap();
//! assert!((db - 10.0 * (peak * peak / 1e-6).log10()).abs() < 1e-3);
//! let s = ssim_2d(reference.view(), reference.view(), peak).unwrap();
//! assert!((s - 1.0).abs() < 1e-12);
//! ```
//!
//! Every reported PSNR must state its peak: pass it explicitly, usually [`data_range`] of the
//! ground truth.

mod descriptors;
mod error;
mod psnr;
mod region;
mod ssim;

pub use descriptors::{MixingDescriptors, azimuthal_average, layer_mean, mixing_descriptors};
pub use error::MetricsError;
pub use psnr::{data_range, mse, psnr, psnr_from_mse};
pub use region::{ball_mask, masked_mse, masked_psnr};
pub use ssim::{SsimConfig, ssim, ssim_2d, ssim_3d, ssim_map};
