//! The support of a sequence's material: the cylinder of radius `R` about the z axis, over the
//! full height of the box. Everything outside it is air, which a support-aware reconstruction
//! gets right for free, so volume metrics are scored inside it (whole-box numbers are kept
//! beside them), and the classical baselines can be constrained to it.
//!
//! ```
//! use sdt_field::Support;
//! use sdt_xray::VolumeGrid;
//!
//! let grid = VolumeGrid::covering(1.0, 2.0, 32, 32, 32);
//! let support = Support::new(&grid, 1.0);
//! // πR²H / voxel volume = 2π / (1/16)³ ≈ 25 736 voxels, up to the staircase of the circle.
//! let analytic = std::f64::consts::PI * 2.0 / (grid.dx * grid.dy * grid.dz);
//! assert!((support.voxels() as f64 / analytic - 1.0).abs() < 0.02);
//! ```

use ndarray::{Array3, ArrayView3};
use sdt_metrics::{SsimConfig, masked_psnr, ssim_map};
use sdt_xray::{LinearOperator, VolumeGrid};

use crate::FieldError;

/// The voxels whose centres lie inside the material cylinder `x² + y² ≤ R²` (all heights).
#[derive(Debug, Clone, PartialEq)]
pub struct Support {
    grid: VolumeGrid,
    radius: f64,
    mask: Array3<bool>,
    voxels: usize,
}

impl Support {
    /// The support of radius `radius` on `grid` (axis at `x = y = 0`).
    pub fn new(grid: &VolumeGrid, radius: f64) -> Self {
        let mask = Array3::from_shape_fn(grid.shape(), |(_, j, i)| {
            grid.x_centre(i).hypot(grid.y_centre(j)) <= radius
        });
        let voxels = mask.iter().filter(|&&m| m).count();
        Self {
            grid: *grid,
            radius,
            mask,
            voxels,
        }
    }

    /// The grid.
    pub fn grid(&self) -> &VolumeGrid {
        &self.grid
    }

    /// The radius `R`.
    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// The mask `[z, y, x]`.
    pub fn mask(&self) -> ArrayView3<'_, bool> {
        self.mask.view()
    }

    /// Number of voxels inside.
    pub fn voxels(&self) -> usize {
        self.voxels
    }

    /// PSNR (dB) over the support voxels with peak `peak` (∞ when they are all equal).
    ///
    /// # Errors
    /// Shapes that differ from the mask's, an empty support, or an invalid peak.
    pub fn psnr(
        &self,
        truth: ArrayView3<f32>,
        recon: ArrayView3<f32>,
        peak: f64,
    ) -> Result<f64, FieldError> {
        Ok(masked_psnr(
            truth.into_dyn(),
            recon.into_dyn(),
            self.mask.view().into_dyn(),
            peak,
        )?)
    }

    /// 3D SSIM (Wang et al. 2004: Gaussian window 11³, σ 1.5, K1 0.01, K2 0.03, data range
    /// `peak`) inside the support and over the whole box: the local SSIM map over the valid
    /// region (where the window fits in the box), averaged over the positions whose window
    /// centre is a support voxel, and over all positions. NaN for a grid under 11 voxels a side
    /// (and inside, when no window centre is a support voxel).
    ///
    /// # Errors
    /// Shapes that differ from each other or from the mask's, or an invalid peak.
    pub fn ssim(
        &self,
        truth: ArrayView3<f32>,
        recon: ArrayView3<f32>,
        peak: f64,
    ) -> Result<(f64, f64), FieldError> {
        if truth.shape() != self.mask.shape() {
            return Err(FieldError::Data(format!(
                "volume of shape {:?} on a support of shape {:?}",
                truth.shape(),
                self.mask.shape()
            )));
        }
        let cfg = SsimConfig::new(peak);
        if truth.shape().iter().any(|&n| n < cfg.window) {
            return Ok((f64::NAN, f64::NAN));
        }
        let map = ssim_map(truth.into_dyn(), recon.into_dyn(), &cfg)?;
        let whole = map.iter().sum::<f64>() / map.len() as f64;
        // Map position p is the window centred on voxel p + window / 2 along every axis.
        let h = cfg.window / 2;
        let centres = self.mask.slice_each_axis(|ax| {
            let n = map.shape()[ax.axis.index()] as isize;
            ndarray::Slice::from(h as isize..h as isize + n)
        });
        let (mut sum, mut n) = (0.0, 0usize);
        for (s, &m) in map.iter().zip(centres.iter()) {
            if m {
                sum += s;
                n += 1;
            }
        }
        let inside = if n == 0 { f64::NAN } else { sum / n as f64 };
        Ok((inside, whole))
    }

    /// Zero `volume` (`[z, y, x]`, row-major) outside the support.
    pub fn apply(&self, volume: &mut [f32]) {
        for (v, &m) in volume.iter_mut().zip(self.mask.iter()) {
            if !m {
                *v = 0.0;
            }
        }
    }

    /// `a` (whose domain is this grid's voxels) restricted to the support: `x ↦ A(M x)`, with
    /// adjoint `y ↦ M Aᵀ y` (`M` the 0/1 mask), so that an iterative solver run on it never
    /// puts anything outside the support.
    ///
    /// # Errors
    /// An operator whose domain is not this grid's voxels.
    pub fn restrict<'a>(
        &'a self,
        a: &'a dyn LinearOperator,
    ) -> Result<impl LinearOperator + 'a, FieldError> {
        let keep = self.mask.as_slice().unwrap_or(&[]);
        if a.domain_len() != keep.len() {
            return Err(FieldError::Data(format!(
                "an operator on {} values restricted to a support of {} voxels",
                a.domain_len(),
                keep.len()
            )));
        }
        Ok(Restricted { a, keep })
    }
}

struct Restricted<'a> {
    a: &'a dyn LinearOperator,
    keep: &'a [bool],
}

impl LinearOperator for Restricted<'_> {
    fn domain_len(&self) -> usize {
        self.a.domain_len()
    }
    fn range_len(&self) -> usize {
        self.a.range_len()
    }
    fn forward(&self, x: &[f32], y: &mut [f32]) {
        let masked: Vec<f32> = x
            .iter()
            .zip(self.keep)
            .map(|(&v, &k)| if k { v } else { 0.0 })
            .collect();
        self.a.forward(&masked, y);
    }
    fn adjoint(&self, y: &[f32], x: &mut [f32]) {
        self.a.adjoint(y, x);
        for (v, &k) in x.iter_mut().zip(self.keep) {
            if !k {
                *v = 0.0;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sdt_xray::{
        Detector, Geometry, IterOptions, ParallelBeam, VolumeProjector, adjoint_mismatch, cgls,
        even_angles, sirt,
    };

    #[test]
    fn the_support_holds_the_cylinder_volume_within_its_staircase() {
        for n in [12, 16, 33, 64] {
            let grid = VolumeGrid::covering(1.0, 2.0, n, n, n);
            let s = Support::new(&grid, 1.0);
            let analytic = std::f64::consts::PI * 1.0 * 2.0 / (grid.dx * grid.dy * grid.dz);
            // The circle's staircase is at most about one voxel row along the perimeter:
            // |count − πR²/dx²| ≲ 2πR/dx per slice.
            let slack = 2.0 * std::f64::consts::PI / grid.dx * grid.nz as f64;
            let err = (s.voxels() as f64 - analytic).abs();
            assert!(
                err < slack,
                "n = {n}: {} voxels vs {analytic:.0}",
                s.voxels()
            );
            assert!(s.voxels() < grid.len(), "the corners are outside");
            // Full height: every slice holds the same disc.
            let per_slice = s.voxels() / grid.nz;
            assert_eq!(per_slice * grid.nz, s.voxels());
        }
        // Converges: relative error falls with resolution.
        let rel = |n: usize| {
            let grid = VolumeGrid::covering(1.0, 2.0, n, n, n);
            let a = std::f64::consts::PI * 2.0 / (grid.dx * grid.dy * grid.dz);
            (Support::new(&grid, 1.0).voxels() as f64 / a - 1.0).abs()
        };
        assert!(
            rel(64) < 0.01 && rel(64) < rel(12),
            "{} {}",
            rel(12),
            rel(64)
        );
    }

    #[test]
    fn a_volume_right_inside_and_wrong_outside_scores_perfect_inside_only() {
        // 40³: the SSIM windows that fit in the box reach past the cylinder's edge.
        let grid = VolumeGrid::covering(1.0, 2.0, 40, 40, 40);
        let s = Support::new(&grid, 1.0);
        let truth = Array3::from_shape_fn(grid.shape(), |(k, j, i)| {
            if s.mask()[[k, j, i]] {
                1.0 + 0.5 * (k as f32 / 40.0)
            } else {
                0.0
            }
        });
        let mut recon = truth.clone();
        recon.zip_mut_with(&s.mask, |v, &m| {
            if !m {
                *v = 0.7;
            }
        });
        let p = s.psnr(truth.view(), recon.view(), 1.5).unwrap();
        assert_eq!(p, f64::INFINITY);
        let (inside, whole) = s.ssim(truth.view(), recon.view(), 1.5).unwrap();
        assert!(
            inside.is_finite() && whole.is_finite() && whole < inside,
            "{inside} {whole}"
        );
        // The whole-box value is sdt-metrics' 3D SSIM.
        let reference = sdt_metrics::ssim_3d(truth.view(), recon.view(), 1.5).unwrap();
        assert_eq!(whole, reference);
        // A grid whose every window centre is in the support scores the same both ways.
        let small = VolumeGrid::covering(1.0, 2.0, 16, 16, 16);
        let s16 = Support::new(&small, 1.0);
        let a = Array3::from_shape_fn(small.shape(), |(k, j, i)| (k + 2 * j + 3 * i) as f32);
        let b = a.mapv(|v| v + ((v * 7.0) % 3.0));
        let (i16, w16) = s16.ssim(a.view(), b.view(), 40.0).unwrap();
        assert_eq!(i16, w16);
        let mut fixed = recon.as_slice().unwrap().to_vec();
        s.apply(&mut fixed);
        assert_eq!(fixed, truth.as_slice().unwrap());
    }

    #[test]
    fn restricted_solvers_stay_in_the_support_and_the_operator_is_adjoint() {
        let grid = VolumeGrid::covering(1.0, 2.0, 12, 12, 12);
        let s = Support::new(&grid, 1.0);
        let geometry = Geometry::Parallel(ParallelBeam {
            angles: even_angles(3),
            detector: Detector::matching(&grid),
        });
        let a = VolumeProjector::new(grid, &geometry).unwrap();
        let r = s.restrict(&a).unwrap();
        let small = VolumeGrid::covering(1.0, 2.0, 8, 8, 8);
        assert!(Support::new(&small, 1.0).restrict(&a).is_err());
        let x: Vec<f32> = (0..grid.len())
            .map(|i| ((i * 37 % 11) as f32) - 5.0)
            .collect();
        let y: Vec<f32> = (0..a.range_len())
            .map(|i| ((i * 13 % 7) as f32) - 3.0)
            .collect();
        assert!(adjoint_mismatch(&r, &x, &y) < 1e-5);
        // Data of a block that spills out of the cylinder.
        let truth: Vec<f32> = (0..grid.len()).map(|v| (v % 5) as f32).collect();
        let mut b = vec![0.0; a.range_len()];
        a.forward(&truth, &mut b);
        let opt = IterOptions {
            iterations: 10,
            ..IterOptions::default()
        };
        for x in [sirt(&r, &b, None, opt).0, cgls(&r, &b, 10).0] {
            let outside = x
                .iter()
                .zip(s.mask.iter())
                .filter(|(_, m)| !**m)
                .map(|(v, _)| v.abs())
                .fold(0.0f32, f32::max);
            assert_eq!(outside, 0.0);
            assert!(x.iter().any(|&v| v != 0.0));
        }
        // Unconstrained, the same solvers put mass outside.
        let plain = cgls(&a, &b, 10).0;
        assert!(
            plain
                .iter()
                .zip(s.mask.iter())
                .any(|(v, m)| !*m && *v != 0.0)
        );
    }
}
