//! Validation of user-supplied (imported) frames and volumes, with errors naming what is wrong.

use ndarray::{ArrayView3, ArrayView4};

use crate::error::{ParamError, VolumeError};

/// Checks that every value is finite and ≥ 0; names the first bad element by its index.
fn check_values<'a>(
    what: &str,
    values: impl Iterator<Item = (Vec<usize>, &'a f32)>,
    axes: &str,
) -> Result<(), VolumeError> {
    for (idx, &v) in values {
        if !v.is_finite() {
            return Err(VolumeError::input(
                what,
                format!("value {v} at {axes} = {idx:?} is not finite"),
            ));
        }
        if v < 0.0 {
            return Err(VolumeError::input(
                what,
                format!("value {v} at {axes} = {idx:?} is negative (densities must be ≥ 0)"),
            ));
        }
    }
    Ok(())
}

/// Checks a coordinate list: the expected length, finite, strictly increasing, within `[lo, hi]`.
fn check_coords(what: &str, c: &[f64], len: usize, lo: f64, hi: f64) -> Result<(), VolumeError> {
    if c.len() != len {
        return Err(VolumeError::input(
            what,
            format!(
                "has {} entries but the frames have {len} along this axis",
                c.len()
            ),
        ));
    }
    for (i, &v) in c.iter().enumerate() {
        if !v.is_finite() || v < lo || v > hi {
            return Err(VolumeError::input(
                what,
                format!("entry {i} = {v} is outside [{lo}, {hi}]"),
            ));
        }
        if i > 0 && v <= c[i - 1] {
            return Err(VolumeError::input(
                what,
                format!(
                    "entry {i} = {v} is not greater than entry {} = {}",
                    i - 1,
                    c[i - 1]
                ),
            ));
        }
    }
    Ok(())
}

/// Validates 2D frames `[t, z, r]` with cell centres `r_centres` in `[0, radius]` and `z_centres`
/// in `[0, height]`: non-empty shape, matching coordinate lengths, increasing coordinates, finite
/// non-negative values.
///
/// # Errors
/// [`VolumeError::InvalidInput`] naming the input and the offending index or value.
pub fn validate_frames(
    frames: ArrayView3<f32>,
    r_centres: &[f64],
    z_centres: &[f64],
    radius: f64,
    height: f64,
) -> Result<(), VolumeError> {
    let (nt, nz, nr) = frames.dim();
    if nt == 0 || nz == 0 || nr == 0 {
        return Err(VolumeError::input(
            "frames",
            format!("shape [t, z, r] = [{nt}, {nz}, {nr}] has an empty axis"),
        ));
    }
    check_coords("r_centres", r_centres, nr, 0.0, radius)?;
    check_coords("z_centres", z_centres, nz, 0.0, height)?;
    check_values(
        "frames",
        frames
            .indexed_iter()
            .map(|((a, b, c), v)| (vec![a, b, c], v)),
        "[t, z, r]",
    )
}

/// Validates 3D volumes `[t, z, y, x]` with declared voxel spacing `[dz, dy, dx]`: non-empty shape,
/// spacing finite and > 0, finite non-negative values.
///
/// # Errors
/// [`VolumeError::Param`] for a bad spacing (named `dz`, `dy`, `dx`), or
/// [`VolumeError::InvalidInput`] naming the offending element.
pub fn validate_volumes(volumes: ArrayView4<f32>, spacing: [f64; 3]) -> Result<(), VolumeError> {
    let (nt, nz, ny, nx) = volumes.dim();
    if nt == 0 || nz == 0 || ny == 0 || nx == 0 {
        return Err(VolumeError::input(
            "volume",
            format!("shape [t, z, y, x] = [{nt}, {nz}, {ny}, {nx}] has an empty axis"),
        ));
    }
    for (name, d) in ["dz", "dy", "dx"].into_iter().zip(spacing) {
        if !(d.is_finite() && d > 0.0) {
            return Err(ParamError::new(name, d, "finite and > 0").into());
        }
    }
    check_values(
        "volume",
        volumes
            .indexed_iter()
            .map(|((a, b, c, d), v)| (vec![a, b, c, d], v)),
        "[t, z, y, x]",
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{Array3, Array4};

    #[test]
    fn frames_errors_name_the_problem() {
        let mut f = Array3::<f32>::ones((2, 3, 4));
        let r = [0.125, 0.375, 0.625, 0.875];
        let z = [0.5, 1.5, 2.5];
        assert!(validate_frames(f.view(), &r, &z, 1.0, 3.0).is_ok());
        let e = validate_frames(f.view(), &r[..3], &z, 1.0, 3.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("r_centres") && e.contains("3 entries"), "{e}");
        let e = validate_frames(f.view(), &[0.1, 0.1, 0.2, 0.3], &z, 1.0, 3.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("not greater"), "{e}");
        let e = validate_frames(f.view(), &r, &z, 0.5, 3.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("outside [0, 0.5]"), "{e}");
        f[[1, 2, 3]] = f32::NAN;
        let e = validate_frames(f.view(), &r, &z, 1.0, 3.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("[1, 2, 3]") && e.contains("not finite"), "{e}");
        f[[1, 2, 3]] = -1.0;
        let e = validate_frames(f.view(), &r, &z, 1.0, 3.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("negative"), "{e}");
    }

    #[test]
    fn volume_errors_name_the_problem() {
        let mut v = Array4::<f32>::zeros((1, 2, 2, 2));
        assert!(validate_volumes(v.view(), [1.0, 1.0, 1.0]).is_ok());
        match validate_volumes(v.view(), [1.0, 0.0, 1.0]).unwrap_err() {
            VolumeError::Param(p) => assert_eq!(p.parameter, "dy"),
            e => panic!("{e}"),
        }
        v[[0, 1, 0, 1]] = f32::INFINITY;
        let e = validate_volumes(v.view(), [1.0, 1.0, 1.0])
            .unwrap_err()
            .to_string();
        assert!(e.contains("[0, 1, 0, 1]"), "{e}");
        let empty = Array4::<f32>::zeros((1, 0, 2, 2));
        assert!(
            validate_volumes(empty.view(), [1.0; 3])
                .unwrap_err()
                .to_string()
                .contains("empty axis")
        );
    }
}
