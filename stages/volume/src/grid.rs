//! The voxel grid of a 3D volume `[z, y, x]` (see `docs/conventions.md`).

use serde::{Deserialize, Serialize};

use crate::error::{ParamError, check_positive};

/// A regular voxel grid centred on the symmetry axis.
///
/// Voxel centres are `x_i = (i + 0.5 − nx/2)·dx`, `y_j = (j + 0.5 − ny/2)·dy`,
/// `z_k = z0 + (k + 0.5)·dz`; arrays over it are `[z, y, x]` in C order.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VolumeGrid {
    /// Voxels along x.
    pub nx: usize,
    /// Voxels along y.
    pub ny: usize,
    /// Voxels along z.
    pub nz: usize,
    /// Voxel size along x.
    pub dx: f64,
    /// Voxel size along y.
    pub dy: f64,
    /// Voxel size along z.
    pub dz: f64,
    /// Bottom of the grid (lower face of the first z slice).
    pub z0: f64,
}

impl VolumeGrid {
    /// The grid covering `x, y ∈ [−radius, radius]`, `z ∈ [0, height]` with the given counts.
    #[must_use]
    pub fn covering(radius: f64, height: f64, nx: usize, ny: usize, nz: usize) -> Self {
        Self {
            nx,
            ny,
            nz,
            dx: 2.0 * radius / nx as f64,
            dy: 2.0 * radius / ny as f64,
            dz: height / nz as f64,
            z0: 0.0,
        }
    }

    /// A cube of `n³` unit voxels centred on the origin (z from `−n/2` to `n/2`).
    #[must_use]
    pub fn cube(n: usize) -> Self {
        Self {
            nx: n,
            ny: n,
            nz: n,
            dx: 1.0,
            dy: 1.0,
            dz: 1.0,
            z0: -(n as f64) / 2.0,
        }
    }

    /// Centre of column `i`.
    #[inline]
    #[must_use]
    pub fn x_centre(&self, i: usize) -> f64 {
        (i as f64 + 0.5 - self.nx as f64 / 2.0) * self.dx
    }

    /// Centre of row `j`.
    #[inline]
    #[must_use]
    pub fn y_centre(&self, j: usize) -> f64 {
        (j as f64 + 0.5 - self.ny as f64 / 2.0) * self.dy
    }

    /// Centre of slice `k`.
    #[inline]
    #[must_use]
    pub fn z_centre(&self, k: usize) -> f64 {
        self.z0 + (k as f64 + 0.5) * self.dz
    }

    /// All x centres.
    #[must_use]
    pub fn x_centres(&self) -> Vec<f64> {
        (0..self.nx).map(|i| self.x_centre(i)).collect()
    }

    /// All y centres.
    #[must_use]
    pub fn y_centres(&self) -> Vec<f64> {
        (0..self.ny).map(|j| self.y_centre(j)).collect()
    }

    /// All z centres.
    #[must_use]
    pub fn z_centres(&self) -> Vec<f64> {
        (0..self.nz).map(|k| self.z_centre(k)).collect()
    }

    /// Lower corner `(x, y, z)` of the grid's bounding box.
    #[must_use]
    pub fn lower(&self) -> [f64; 3] {
        [
            -(self.nx as f64) * self.dx / 2.0,
            -(self.ny as f64) * self.dy / 2.0,
            self.z0,
        ]
    }

    /// Upper corner `(x, y, z)` of the grid's bounding box.
    #[must_use]
    pub fn upper(&self) -> [f64; 3] {
        [
            self.nx as f64 * self.dx / 2.0,
            self.ny as f64 * self.dy / 2.0,
            self.z0 + self.nz as f64 * self.dz,
        ]
    }

    /// Height of the grid's centre, the default detector `v_centre`.
    #[must_use]
    pub fn z_mid(&self) -> f64 {
        self.z0 + self.nz as f64 * self.dz / 2.0
    }

    /// Array shape `[nz, ny, nx]`.
    #[must_use]
    pub fn shape(&self) -> [usize; 3] {
        [self.nz, self.ny, self.nx]
    }

    /// Number of voxels.
    #[must_use]
    pub fn len(&self) -> usize {
        self.nx * self.ny * self.nz
    }

    /// True when the grid has no voxel.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Volume of one voxel.
    #[must_use]
    pub fn voxel_volume(&self) -> f64 {
        self.dx * self.dy * self.dz
    }

    /// Flat index of voxel `(k, j, i)` in a `[z, y, x]` array.
    #[inline]
    #[must_use]
    pub fn index(&self, k: usize, j: usize, i: usize) -> usize {
        (k * self.ny + j) * self.nx + i
    }

    /// Centre `[x, y, z]` of the voxel with flat index `v` (the inverse of [`VolumeGrid::index`]).
    #[inline]
    #[must_use]
    pub fn voxel_centre(&self, v: usize) -> [f64; 3] {
        let (k, j, i) = (
            v / (self.ny * self.nx),
            (v / self.nx) % self.ny,
            v % self.nx,
        );
        [self.x_centre(i), self.y_centre(j), self.z_centre(k)]
    }

    /// Checks counts ≥ 1 and spacings finite and > 0.
    ///
    /// # Errors
    /// A [`ParamError`] naming the first bad field (`nx`, `dx`, …).
    pub fn validate(&self) -> Result<(), ParamError> {
        for (name, n) in [("nx", self.nx), ("ny", self.ny), ("nz", self.nz)] {
            if n == 0 || n > 1 << 16 {
                return Err(ParamError::new(name, n, "1..=65536"));
            }
        }
        check_positive("dx", self.dx)?;
        check_positive("dy", self.dy)?;
        check_positive("dz", self.dz)?;
        if !self.z0.is_finite() {
            return Err(ParamError::new("z0", self.z0, "finite"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centres_are_symmetric_and_inside_bounds() {
        let g = VolumeGrid::covering(2.0, 3.0, 4, 6, 3);
        assert!((g.x_centre(0) + g.x_centre(3)).abs() < 1e-15);
        assert!((g.x_centre(0) - (-1.5)).abs() < 1e-15);
        assert!((g.y_centre(0) + g.y_centre(5)).abs() < 1e-15);
        assert!((g.z_centre(0) - 0.5).abs() < 1e-15);
        assert_eq!(g.lower(), [-2.0, -2.0, 0.0]);
        assert_eq!(g.upper(), [2.0, 2.0, 3.0]);
        assert!((g.z_mid() - 1.5).abs() < 1e-15);
        assert_eq!(g.index(1, 2, 3), (6 + 2) * 4 + 3);
    }

    #[test]
    fn validate_names_the_field() {
        let mut g = VolumeGrid::cube(4);
        assert!(g.validate().is_ok());
        g.dy = 0.0;
        assert_eq!(g.validate().unwrap_err().parameter, "dy");
        g.dy = 1.0;
        g.nz = 0;
        let e = g.validate().unwrap_err();
        assert_eq!(
            e.to_string(),
            "parameter `nz` = 0 is out of range: allowed 1..=65536"
        );
    }
}
