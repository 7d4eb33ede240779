//! Physics descriptors of a Rayleigh–Taylor mixing layer: bubble and spike heights, mixing width.
//!
//! The heavy fluid sits on top (`z` up, gravity along −z). From a heavy-fraction frame `f(z, r)` the
//! layer mean `f̄(z)` is the area-weighted average over the disc `r ∈ [0, R]` (weights `r`). With a
//! threshold ε:
//! - the bubble front `z_b` is the highest `z` where `f̄ < 1 − ε` (light fluid rising),
//! - the spike front `z_s` is the lowest `z` where `f̄ > ε` (heavy fluid falling),
//! - `bubble_height = z_b − z_interface`, `spike_height = z_interface − z_s`,
//! - `mixing_width = ∫ f̄ (1 − f̄) dz` (Andrews and Spalding's integral width, zero for a flat
//!   interface between pure fluids).
//!
//! Fronts are located to sub-cell precision by linear interpolation between cell centres.
//! Reconstructed volumes are converted to `[z, r]` frames by [`azimuthal_average`] so that the same
//! definitions apply to the ground truth and to any reconstruction.

use ndarray::{Array2, ArrayView2, ArrayView3};
use serde::{Deserialize, Serialize};

use crate::MetricsError;

/// Descriptors of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MixingDescriptors {
    /// Height of the bubble front above the initial interface (domain length units).
    pub bubble_height: f64,
    /// Depth of the spike front below the initial interface (domain length units).
    pub spike_height: f64,
    /// Integral mixing width `∫ f̄ (1 − f̄) dz` (domain length units).
    pub mixing_width: f64,
}

/// Area-weighted layer mean `f̄(z)` of a `[z, r]` frame whose cell `j` has centre radius `(j + ½)·dr`.
pub fn layer_mean(frame: ArrayView2<f32>) -> Vec<f64> {
    let nr = frame.shape()[1];
    let w: Vec<f64> = (0..nr).map(|j| j as f64 + 0.5).collect();
    let ws: f64 = w.iter().sum();
    frame
        .rows()
        .into_iter()
        .map(|row| {
            row.iter()
                .zip(&w)
                .map(|(&f, &wj)| f64::from(f) * wj)
                .sum::<f64>()
                / ws
        })
        .collect()
}

/// Descriptors of a `[z, r]` heavy-fraction frame with cell centres `z_k = z0 + (k + ½)·dz`.
///
/// # Errors
/// An empty frame, a non-positive `dz`, or ε outside (0, 0.5).
pub fn mixing_descriptors(
    frame: ArrayView2<f32>,
    z0: f64,
    dz: f64,
    z_interface: f64,
    epsilon: f64,
) -> Result<MixingDescriptors, MetricsError> {
    if frame.is_empty() {
        return Err(MetricsError::Empty("heavy-fraction frame has no cells"));
    }
    if !(dz.is_finite() && dz > 0.0) {
        return Err(MetricsError::InvalidParameter {
            parameter: "dz",
            value: dz.to_string(),
            allowed: "a finite number > 0",
        });
    }
    if !(epsilon > 0.0 && epsilon < 0.5) {
        return Err(MetricsError::InvalidParameter {
            parameter: "epsilon",
            value: epsilon.to_string(),
            allowed: "a number in (0, 0.5)",
        });
    }
    let f = layer_mean(frame);
    let zc = |k: f64| z0 + (k + 0.5) * dz;
    // Highest crossing of 1 − ε from below (scanning down from the top).
    let hi = 1.0 - epsilon;
    let mut z_b = zc(0.0);
    for k in (0..f.len()).rev() {
        if f[k] < hi {
            z_b = if k + 1 < f.len() {
                let t = (hi - f[k]) / (f[k + 1] - f[k]);
                zc(k as f64 + t.clamp(0.0, 1.0))
            } else {
                zc(k as f64)
            };
            break;
        }
    }
    let lo = epsilon;
    let mut z_s = zc((f.len() - 1) as f64);
    for k in 0..f.len() {
        if f[k] > lo {
            z_s = if k > 0 {
                let t = (f[k] - lo) / (f[k] - f[k - 1]);
                zc(k as f64 - t.clamp(0.0, 1.0))
            } else {
                zc(0.0)
            };
            break;
        }
    }
    let width = f
        .iter()
        .map(|&v| v.clamp(0.0, 1.0) * (1.0 - v.clamp(0.0, 1.0)))
        .sum::<f64>()
        * dz;
    Ok(MixingDescriptors {
        bubble_height: z_b - z_interface,
        spike_height: z_interface - z_s,
        mixing_width: width,
    })
}

/// Average a volume `[z, y, x]` over azimuth into a `[z, r]` frame of `nr` rings of width `dr`.
///
/// Voxel centres follow the conventions (`x_i = (i + ½ − nx/2)·dx`, likewise `y`); a voxel goes to
/// ring `⌊ρ/dr⌋` where `ρ = √(x² + y²)`, and voxels beyond `nr·dr` are ignored. A ring that
/// receives no voxel takes the value of the nearest inner ring that did (0 if none).
pub fn azimuthal_average(
    volume: ArrayView3<f32>,
    dx: f64,
    dy: f64,
    nr: usize,
    dr: f64,
) -> Array2<f32> {
    let (nz, ny, nx) = volume.dim();
    let mut bins = vec![usize::MAX; ny * nx];
    let mut count = vec![0usize; nr];
    for j in 0..ny {
        let y = (j as f64 + 0.5 - ny as f64 / 2.0) * dy;
        for i in 0..nx {
            let x = (i as f64 + 0.5 - nx as f64 / 2.0) * dx;
            let b = ((x * x + y * y).sqrt() / dr).floor() as usize;
            if b < nr {
                bins[j * nx + i] = b;
                count[b] += 1;
            }
        }
    }
    let mut out = Array2::<f32>::zeros((nz, nr));
    for k in 0..nz {
        let mut sum = vec![0.0f64; nr];
        for j in 0..ny {
            for i in 0..nx {
                let b = bins[j * nx + i];
                if b != usize::MAX {
                    sum[b] += f64::from(volume[[k, j, i]]);
                }
            }
        }
        let mut last = 0.0f32;
        for b in 0..nr {
            if count[b] > 0 {
                last = (sum[b] / count[b] as f64) as f32;
            }
            out[[k, b]] = last;
        }
    }
    out
}
