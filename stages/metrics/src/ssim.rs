//! Structural similarity (SSIM) exactly as Wang, Bovik, Sheikh and Simoncelli (2004).
//!
//! Local statistics are weighted by a normalised Gaussian window (width 11, σ 1.5 by default),
//! variances and covariance use the population normalisation (`1/N`), and the mean SSIM is taken over
//! the positions where the whole window fits inside the array (the "valid" region). This is the
//! definition of the authors' reference MATLAB code and equals scikit-image's
//! `structural_similarity(gaussian_weights=True, sigma=1.5, use_sample_covariance=False,
//! data_range=L)`, whose padded border is cropped before averaging. The same window applies per
//! axis in 3D.

use ndarray::{ArrayD, ArrayViewD, IxDyn, Zip};
use rayon::prelude::*;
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
///
/// Whole contiguous slabs are accumulated (`out[.., j, ..] += w_t · a[.., j + t, ..]`; along
/// the last axis, whole lanes shifted by `t`) rather than strided lanes one output at a time,
/// in parallel over output slabs. Every
/// element is still summed from zero over `t` in increasing order, so the result is the same, bit
/// for bit, as the lane-by-lane correlation, whatever the thread count.
fn filter_valid(a: &ArrayD<f64>, axis: usize, k: &[f64]) -> ArrayD<f64> {
    let a = a.as_standard_layout();
    let shape_in = a.shape().to_vec();
    let n = shape_in[axis];
    let m = n + 1 - k.len();
    let inner: usize = shape_in[axis + 1..].iter().product();
    let mut shape = shape_in.clone();
    shape[axis] = m;
    let src = a.as_slice().expect("standard layout");
    let mut out = vec![0.0f64; shape.iter().product()];
    if inner == 1 {
        // The last axis: one contiguous lane of `n` inputs per lane of `m` outputs.
        out.par_chunks_mut(m)
            .zip(src.par_chunks(n))
            .with_min_len(64)
            .for_each(|(o, i)| {
                // Term by term over the whole lane (vectorised across outputs), each output
                // still summed from zero in increasing `t`.
                for (t, &w) in k.iter().enumerate() {
                    for (oj, &x) in o.iter_mut().zip(&i[t..t + m]) {
                        *oj += w * x;
                    }
                }
            });
    } else {
        out.par_chunks_mut(inner)
            .with_min_len((4096 / inner).max(1))
            .enumerate()
            .for_each(|(idx, o)| {
                let (outer, j) = (idx / m, idx % m);
                for (t, &w) in k.iter().enumerate() {
                    let row = &src[(outer * n + j + t) * inner..][..inner];
                    for (oe, &ie) in o.iter_mut().zip(row) {
                        *oe += w * ie;
                    }
                }
            });
    }
    ArrayD::from_shape_vec(IxDyn(&shape), out).expect("shape and length agree")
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

#[cfg(test)]
mod tests {
    use ndarray::{ArrayD, Axis, IxDyn, Zip};

    /// The lane-by-lane correlation `filter_valid` replaced.
    fn lanes(a: &ArrayD<f64>, axis: usize, k: &[f64]) -> ArrayD<f64> {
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

    #[test]
    fn slab_filtering_is_the_lane_by_lane_correlation_bit_for_bit() {
        let k = super::SsimConfig::new(1.0).kernel();
        for shape in [vec![13usize, 17, 12], vec![11, 40], vec![12, 11, 11, 14]] {
            let len: usize = shape.iter().product();
            let data: Vec<f64> = (0..len)
                .map(|i| ((i as u64).wrapping_mul(2_654_435_761) % 1000) as f64 / 997.0 - 0.4)
                .collect();
            let a = ArrayD::from_shape_vec(IxDyn(&shape), data).unwrap();
            for axis in 0..shape.len() {
                let (fast, slow) = (super::filter_valid(&a, axis, &k), lanes(&a, axis, &k));
                assert_eq!(fast.shape(), slow.shape());
                assert!(
                    fast.iter()
                        .zip(&slow)
                        .all(|(x, y)| x.to_bits() == y.to_bits()),
                    "{shape:?}, axis {axis}"
                );
            }
            // An input whose memory is not in row-major order.
            let t = a.t().to_owned();
            for axis in 0..shape.len() {
                assert_eq!(super::filter_valid(&t, axis, &k), lanes(&t, axis, &k));
            }
        }
    }
}
