//! Mean squared error and peak signal-to-noise ratio with an explicit peak.

use ndarray::{ArrayViewD, Zip};

use crate::MetricsError;

pub(crate) fn check_shapes(a: &ArrayViewD<f32>, b: &ArrayViewD<f32>) -> Result<(), MetricsError> {
    if a.shape() != b.shape() {
        return Err(MetricsError::ShapeMismatch {
            reference: a.shape().to_vec(),
            test: b.shape().to_vec(),
        });
    }
    if a.is_empty() {
        return Err(MetricsError::Empty("arrays have no elements"));
    }
    Ok(())
}

pub(crate) fn check_range(data_range: f64) -> Result<(), MetricsError> {
    if !(data_range.is_finite() && data_range > 0.0) {
        return Err(MetricsError::InvalidParameter {
            parameter: "data_range",
            value: data_range.to_string(),
            allowed: "a finite number > 0 (the peak of the signal: max − min of the reference)",
        });
    }
    Ok(())
}

/// Mean squared error between two arrays of the same shape, accumulated in `f64`.
///
/// # Errors
/// [`MetricsError::ShapeMismatch`] or [`MetricsError::Empty`].
pub fn mse(reference: ArrayViewD<f32>, test: ArrayViewD<f32>) -> Result<f64, MetricsError> {
    check_shapes(&reference, &test)?;
    let mut sum = 0.0f64;
    Zip::from(&reference).and(&test).for_each(|&a, &b| {
        let d = f64::from(a) - f64::from(b);
        sum += d * d;
    });
    Ok(sum / reference.len() as f64)
}

/// PSNR in dB: `10 log10(data_range² / MSE)`.
///
/// `data_range` is the peak used for the ratio and must be stated with every reported number
/// (for sdt usually the max − min of the ground truth). Identical inputs give `f64::INFINITY`.
///
/// # Errors
/// Shape mismatch, empty input, or a `data_range` that is not finite and positive.
pub fn psnr(
    reference: ArrayViewD<f32>,
    test: ArrayViewD<f32>,
    data_range: f64,
) -> Result<f64, MetricsError> {
    check_range(data_range)?;
    let m = mse(reference, test)?;
    Ok(psnr_from_mse(m, data_range))
}

/// PSNR in dB from a mean squared error and a peak.
pub fn psnr_from_mse(mse: f64, data_range: f64) -> f64 {
    if mse == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (data_range * data_range / mse).log10()
    }
}

/// The data range `max − min` of an array (`0` for an empty array).
pub fn data_range(a: ArrayViewD<f32>) -> f64 {
    let (lo, hi) = a
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        0.0
    } else {
        f64::from(hi) - f64::from(lo)
    }
}
