//! Metrics restricted to a region, e.g. the neighbourhood of an embedded sphere.
//!
//! Whole-volume PSNR is blind to small features (leaving a small dense sphere out of a 64³ volume
//! still scores about 45 dB); the same error measured inside the feature's neighbourhood is what a
//! reader needs to see.

use ndarray::{Array3, ArrayViewD, Zip};

use crate::MetricsError;
use crate::psnr::{check_range, check_shapes, psnr_from_mse};

/// A boolean mask `[z, y, x]` selecting the voxels within an ellipsoid.
///
/// `centre` is in voxel-index coordinates (`[k, j, i]`, fractional; the centre of voxel `i` is at
/// `i`), `radius` is the semi-axis along each axis in voxels (use the physical radius divided by
/// the voxel size per axis for anisotropic grids).
///
/// # Errors
/// A radius that is not finite and positive.
pub fn ball_mask(
    shape: [usize; 3],
    centre: [f64; 3],
    radius: [f64; 3],
) -> Result<Array3<bool>, MetricsError> {
    if radius.iter().any(|r| !(r.is_finite() && *r > 0.0)) {
        return Err(MetricsError::InvalidParameter {
            parameter: "radius",
            value: format!("{radius:?}"),
            allowed: "finite numbers > 0 (voxels)",
        });
    }
    Ok(Array3::from_shape_fn(shape, |(k, j, i)| {
        let d = [
            (k as f64 - centre[0]) / radius[0],
            (j as f64 - centre[1]) / radius[1],
            (i as f64 - centre[2]) / radius[2],
        ];
        d.iter().map(|v| v * v).sum::<f64>() <= 1.0
    }))
}

/// Mean squared error over the elements where `mask` is true.
///
/// # Errors
/// Shape mismatch between the three arrays, or a mask that selects nothing.
pub fn masked_mse(
    reference: ArrayViewD<f32>,
    test: ArrayViewD<f32>,
    mask: ArrayViewD<bool>,
) -> Result<f64, MetricsError> {
    check_shapes(&reference, &test)?;
    if mask.shape() != reference.shape() {
        return Err(MetricsError::ShapeMismatch {
            reference: reference.shape().to_vec(),
            test: mask.shape().to_vec(),
        });
    }
    let mut sum = 0.0f64;
    let mut n = 0usize;
    Zip::from(&reference)
        .and(&test)
        .and(&mask)
        .for_each(|&a, &b, &m| {
            if m {
                let d = f64::from(a) - f64::from(b);
                sum += d * d;
                n += 1;
            }
        });
    if n == 0 {
        return Err(MetricsError::Empty("the region mask selects no element"));
    }
    Ok(sum / n as f64)
}

/// PSNR in dB over the elements where `mask` is true, with an explicit peak.
///
/// # Errors
/// As [`masked_mse`], or an invalid `data_range`.
pub fn masked_psnr(
    reference: ArrayViewD<f32>,
    test: ArrayViewD<f32>,
    mask: ArrayViewD<bool>,
    data_range: f64,
) -> Result<f64, MetricsError> {
    check_range(data_range)?;
    Ok(psnr_from_mse(
        masked_mse(reference, test, mask)?,
        data_range,
    ))
}
