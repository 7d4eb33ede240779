//! Structural similarity (SSIM) exactly as Wang, Bovik, Sheikh and Simoncelli (2004).
//!
//! Local statistics are weighted by a normalised Gaussian window (width 11, σ 1.5 by default),
//! variances and covariance use the population normalisation (`1/N`), and the mean SSIM is taken over
//! the positions where the whole window fits inside the array (the "valid" region). This is the
//! definition of the authors' reference MATLAB code and equals scikit-image's
//! `structural_similarity(gaussian_weights=True, sigma=1.5, use_sample_covariance=False,
//! data_range=L)`, whose padded border is cropped before averaging. The same window applies per
//! axis in 3D.

use ndarray::{ArrayD, ArrayViewD, Axis, IxDyn, Zip};
use serde::{Deserialize, Serialize};

use crate::MetricsError;
use crate::psnr::{check_range, check_shapes};

/// Parameters of SSIM; [`SsimConfig::new`] gives Wang et al.'s constants for a data range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SsimConfig {
    /// Peak of the signal, `L` in `C1 = (K1 L)²`, `C2 = (K2 L)²`.
    pub data_range: f64,
    /// Width of the Gaussian window in samples (odd, ≥ 3). Default 11.
    pub window: usize,
    /// Standard deviation of the Gaussian window in samples. Default 1.5.
    pub sigma: f64,
    /// `K1`, default 0.01.
    pub k1: f64,
    /// `K2`, default 0.03.
    pub k2: f64,
}

impl SsimConfig {
    /// Wang et al.'s settings (window 11, σ 1.5, K1 0.01, K2 0.03) for the given data range.
    pub fn new(data_range: f64) -> Self {
        Self {
            data_range,
            window: 11,
            sigma: 1.5,
            k1: 0.01,
            k2: 0.03,
        }
    }

    fn validate(&self) -> Result<(), MetricsError> {
        check_range(self.data_range)?;
        if self.window < 3 || self.window.is_multiple_of(2) {
            return Err(MetricsError::InvalidParameter {
                parameter: "window",
                value: self.window.to_string(),
                allowed: "an odd integer >= 3",
            });
        }
        if !(self.sigma.is_finite() && self.sigma > 0.0) {
            return Err(MetricsError::InvalidParameter {
                parameter: "sigma",
                value: self.sigma.to_string(),
                allowed: "a finite number > 0",
            });
        }
        for (name, k) in [("k1", self.k1), ("k2", self.k2)] {
            if !(k.is_finite() && k > 0.0) {
                return Err(MetricsError::InvalidParameter {
                    parameter: name,
                    value: k.to_string(),
                    allowed: "a finite number > 0",
                });
            }
        }
        Ok(())
    }

    /// The normalised 1D Gaussian weights of the window.
    pub fn kernel(&self) -> Vec<f64> {
        let half = (self.window / 2) as f64;
        let w: Vec<f64> = (0..self.window)
            .map(|i| {
                let x = i as f64 - half;
                (-0.5 * x * x / (self.sigma * self.sigma)).exp()
            })
            .collect();
        let s: f64 = w.iter().sum();
        w.into_iter().map(|v| v / s).collect()
    }
}

/// Correlate `a` with `k` along `axis`, keeping only positions where the kernel fits.
fn filter_valid(a: &ArrayD<f64>, axis: usize, k: &[f64]) -> ArrayD<f64> {
    let n = a.shape()[axis];
    let m = n + 1 - k.len();
    let mut shape = a.shape().to_vec();
    shape[axis] = m;
    let mut out = ArrayD::<f64>::zeros(IxDyn(&shape));
    Zip::from(out.lanes_mut(Axis(axis)))
        .and(a.lanes(Axis(axis)))
        .for_each(|mut o, i| {
            for j in 0..m {
                let mut s = 0.0;
                for (t, &w) in k.iter().enumerate() {
                    s += w * i[j + t];
                }
                o[j] = s;
            }
        });
    out
}

fn gaussian_valid(a: &ArrayD<f64>, k: &[f64]) -> ArrayD<f64> {
    let mut cur = filter_valid(a, 0, k);
    for axis in 1..a.ndim() {
        cur = filter_valid(&cur, axis, k);
    }
    cur
}

/// The local SSIM map over the valid region (each axis `window − 1` shorter than the input).
///
/// # Errors
/// Shape mismatch, empty input, an axis shorter than the window, or invalid parameters.
pub fn ssim_map(
    reference: ArrayViewD<f32>,
    test: ArrayViewD<f32>,
    config: &SsimConfig,
) -> Result<ArrayD<f64>, MetricsError> {
    config.validate()?;
    check_shapes(&reference, &test)?;
    if reference.shape().iter().any(|&n| n < config.window) {
        return Err(MetricsError::TooSmall {
            shape: reference.shape().to_vec(),
            window: config.window,
        });
    }
    let k = config.kernel();
    let x = reference.mapv(f64::from);
    let y = test.mapv(f64::from);
    let ux = gaussian_valid(&x, &k);
    let uy = gaussian_valid(&y, &k);
    let uxx = gaussian_valid(&(&x * &x), &k);
    let uyy = gaussian_valid(&(&y * &y), &k);
    let uxy = gaussian_valid(&(&x * &y), &k);
    let c1 = (config.k1 * config.data_range).powi(2);
    let c2 = (config.k2 * config.data_range).powi(2);
    let mut map = ArrayD::<f64>::zeros(ux.raw_dim());
    Zip::from(&mut map)
        .and(&ux)
        .and(&uy)
        .and(&uxx)
        .and(&uyy)
        .and(&uxy)
        .for_each(|s, &mx, &my, &mxx, &myy, &mxy| {
            let vx = mxx - mx * mx;
            let vy = myy - my * my;
            let cxy = mxy - mx * my;
            *s = ((2.0 * mx * my + c1) * (2.0 * cxy + c2))
                / ((mx * mx + my * my + c1) * (vx + vy + c2));
        });
    Ok(map)
}

/// Mean SSIM of two arrays of any dimension (2D images, 3D volumes).
///
/// # Errors
/// As [`ssim_map`].
pub fn ssim(
    reference: ArrayViewD<f32>,
    test: ArrayViewD<f32>,
    config: &SsimConfig,
) -> Result<f64, MetricsError> {
    let map = ssim_map(reference, test, config)?;
    Ok(map.iter().sum::<f64>() / map.len() as f64)
}

/// Mean SSIM of two 2D images `[v, u]` with Wang et al.'s settings and the given data range.
///
/// # Errors
/// As [`ssim_map`].
pub fn ssim_2d(
    reference: ndarray::ArrayView2<f32>,
    test: ndarray::ArrayView2<f32>,
    data_range: f64,
) -> Result<f64, MetricsError> {
    ssim(
        reference.into_dyn(),
        test.into_dyn(),
        &SsimConfig::new(data_range),
    )
}

/// Mean 3D SSIM of two volumes `[z, y, x]` with an 11³ Gaussian window (σ 1.5 per axis).
///
/// # Errors
/// As [`ssim_map`].
pub fn ssim_3d(
    reference: ndarray::ArrayView3<f32>,
    test: ndarray::ArrayView3<f32>,
    data_range: f64,
) -> Result<f64, MetricsError> {
    ssim(
        reference.into_dyn(),
        test.into_dyn(),
        &SsimConfig::new(data_range),
    )
}
