//! Beer–Lambert intensities, detector blur and photon/Gaussian noise — seeded and recorded.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Poisson};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::params::{NoiseModel, Output};

/// What the noise stage did to one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NoiseRecord {
    /// The model applied.
    pub model: NoiseModel,
    /// Blur standard deviation in pixels.
    pub blur: f64,
    /// Seed of the frame's stream (each view draws from `stream_seed(seed, view)`).
    pub seed: u64,
    /// Mean detected photons per pixel (Poisson), else 0.
    pub mean_counts: f64,
    /// Pixels with zero counts, clamped to one count before the logarithm (Poisson, line
    /// integrals).
    pub clamped_pixels: u64,
}

/// SplitMix64-style mixing of a seed and an index.
#[must_use]
pub fn stream_seed(seed: u64, index: u64) -> u64 {
    let mut z = seed ^ index.wrapping_mul(0xD6E8_FEB8_6659_FD93);
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Separable Gaussian blur of one `[v, u]` image (edge values replicated).
pub fn blur_image(img: &mut [f32], nv: usize, nu: usize, sigma: f64) {
    if sigma <= 0.0 {
        return;
    }
    let radius = (4.0 * sigma).ceil() as isize;
    let kernel: Vec<f64> = (-radius..=radius)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let norm: f64 = kernel.iter().sum();
    let kernel: Vec<f64> = kernel.iter().map(|k| k / norm).collect();
    let pass =
        |src: &[f32], n: usize, stride: usize, count: usize, step: usize, dst: &mut [f32]| {
            for c in 0..count {
                for i in 0..n {
                    let mut acc = 0.0;
                    for (o, k) in kernel.iter().enumerate() {
                        let j =
                            (i as isize + o as isize - radius).clamp(0, n as isize - 1) as usize;
                        acc += k * f64::from(src[c * step + j * stride]);
                    }
                    dst[c * step + i * stride] = acc as f32;
                }
            }
        };
    let mut tmp = vec![0.0f32; img.len()];
    pass(img, nu, 1, nv, nu, &mut tmp); // along u
    pass(&tmp, nv, nu, nu, 1, img); // along v
}

/// Turns one frame's line integrals `[view, v, u]` into the requested output with blur and noise.
///
/// Order: `I = I0·e^{−p}` → blur → Poisson counts → Gaussian noise on the output quantity →
/// output (`I`, or `−ln(I/I0)`). With no noise, no blur and line-integral output it is a no-op.
pub fn apply_detector(
    proj: &mut [f32],
    nv: usize,
    nu: usize,
    model: NoiseModel,
    blur: f64,
    output: Output,
    seed: u64,
) -> NoiseRecord {
    let npix = nv * nu;
    let i0 = match model {
        NoiseModel::Poisson { i0 } => i0,
        _ => 1.0,
    };
    let needs_intensity =
        blur > 0.0 || output == Output::Intensity || matches!(model, NoiseModel::Poisson { .. });
    let stats: Vec<(f64, u64)> = proj
        .par_chunks_mut(npix)
        .enumerate()
        .map(|(view, img)| {
            let mut rng = ChaCha8Rng::seed_from_u64(stream_seed(seed, view as u64));
            let (mut counts, mut clamped) = (0.0, 0u64);
            if needs_intensity {
                for p in img.iter_mut() {
                    *p = (i0 * (-f64::from(*p)).exp()) as f32;
                }
                blur_image(img, nv, nu, blur);
                if let NoiseModel::Poisson { .. } = model {
                    for p in img.iter_mut() {
                        let lambda = f64::from(*p).max(0.0);
                        let n = if lambda > 0.0 {
                            Poisson::new(lambda).map_or(lambda, |d| d.sample(&mut rng))
                        } else {
                            0.0
                        };
                        counts += n;
                        *p = n as f32;
                    }
                }
                if output == Output::LineIntegral {
                    for p in img.iter_mut() {
                        let n = f64::from(*p);
                        let n = if matches!(model, NoiseModel::Poisson { .. }) && n < 1.0 {
                            clamped += 1;
                            1.0
                        } else {
                            n.max(f64::MIN_POSITIVE)
                        };
                        *p = -(n / i0).ln() as f32;
                    }
                }
            }
            if let NoiseModel::Gaussian { sigma } = model
                && sigma > 0.0
            {
                let normal = Normal::new(0.0, sigma).expect("sigma validated finite and ≥ 0");
                for p in img.iter_mut() {
                    *p += normal.sample(&mut rng) as f32;
                }
            }
            (counts, clamped)
        })
        .collect();
    let total: f64 = stats.iter().map(|s| s.0).sum();
    NoiseRecord {
        model,
        blur,
        seed,
        mean_counts: if matches!(model, NoiseModel::Poisson { .. }) {
            total / proj.len().max(1) as f64
        } else {
            0.0
        },
        clamped_pixels: stats.iter().map(|s| s.1).sum(),
    }
}
