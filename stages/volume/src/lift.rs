//! Lifting 2D axisymmetric frames `S_t(r, z)` into lazy 3D volumes `V_t(x, y, z)`.

use ndarray::{Array2, Array3, ArrayView2, ArrayView3, Axis, s};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{ParamError, VolumeError, check_positive};
use crate::grid::VolumeGrid;
use crate::interp::{Interpolation, resample};
use crate::validate::validate_frames;

/// Parameters of the `lift` stage.
///
/// ```
/// use sdt_volume::LiftParams;
/// let p: LiftParams = serde_json::from_str(r#"{"size": 32, "interpolation": "linear"}"#).unwrap();
/// assert_eq!(p.shape(), [32, 32, 32]);
/// p.validate().unwrap();
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct LiftParams {
    /// Voxels along each axis unless `nx`/`ny`/`nz` override it. Default 64, allowed 1..=4096.
    #[schemars(range(min = 1, max = 4096))]
    pub size: usize,
    /// Voxels along x (default `size`).
    #[schemars(range(min = 1, max = 4096))]
    pub nx: Option<usize>,
    /// Voxels along y (default `size`).
    #[schemars(range(min = 1, max = 4096))]
    pub ny: Option<usize>,
    /// Voxels along z (default `size`).
    #[schemars(range(min = 1, max = 4096))]
    pub nz: Option<usize>,
    /// Radial and axial interpolation of the frame: `"pchip"` (default) or `"linear"`.
    pub interpolation: Interpolation,
    /// Radial nodes of the lifted profile per frame cell (default 4, allowed 1..=64).
    #[schemars(range(min = 1, max = 64))]
    pub radial_oversample: usize,
    /// Sub-samples per voxel along x and y when materialising (default 3, allowed 1..=16);
    /// averages out the staircase of the cylinder wall.
    #[schemars(range(min = 1, max = 16))]
    pub supersample: usize,
}

impl Default for LiftParams {
    fn default() -> Self {
        Self {
            size: 64,
            nx: None,
            ny: None,
            nz: None,
            interpolation: Interpolation::Pchip,
            radial_oversample: 4,
            supersample: 3,
        }
    }
}

impl LiftParams {
    /// Grid shape `[nz, ny, nx]`.
    #[must_use]
    pub fn shape(&self) -> [usize; 3] {
        [
            self.nz.unwrap_or(self.size),
            self.ny.unwrap_or(self.size),
            self.nx.unwrap_or(self.size),
        ]
    }

    /// Checks every field's range.
    ///
    /// # Errors
    /// A [`ParamError`] naming the first bad field.
    pub fn validate(&self) -> Result<(), ParamError> {
        let sizes = [
            ("size", Some(self.size)),
            ("nx", self.nx),
            ("ny", self.ny),
            ("nz", self.nz),
        ];
        for (name, v) in sizes {
            if let Some(v) = v
                && !(1..=4096).contains(&v)
            {
                return Err(ParamError::new(name, v, "1..=4096"));
            }
        }
        if !(1..=64).contains(&self.radial_oversample) {
            return Err(ParamError::new(
                "radial_oversample",
                self.radial_oversample,
                "1..=64",
            ));
        }
        if !(1..=16).contains(&self.supersample) {
            return Err(ParamError::new("supersample", self.supersample, "1..=16"));
        }
        Ok(())
    }
}

/// One frame's axisymmetric profile: rows at the grid's z centres, radial nodes `r_j = j·dr`,
/// piecewise linear in `r` up to `radius = (nr − 1)·dr` and zero beyond.
///
/// Between rows the profile is linear in z; within the grid's outer half-slices it is constant, and
/// zero outside `[z0, z0 + nz·dz]`. This is the exact field that the Abel path integrates.
#[derive(Debug, Clone, Copy)]
pub struct ProfileView<'a> {
    /// Values `[z, r]`.
    pub values: ArrayView2<'a, f32>,
    /// Radial node spacing.
    pub dr: f64,
    /// The grid the rows belong to.
    pub grid: VolumeGrid,
}

impl ProfileView<'_> {
    /// Outer radius of the material.
    #[must_use]
    pub fn radius(&self) -> f64 {
        (self.values.ncols() - 1) as f64 * self.dr
    }

    /// Value of row `k` at radius `r`.
    #[inline]
    #[must_use]
    pub fn eval_row(&self, k: usize, r: f64) -> f64 {
        self.row_at(k, self.radial(r))
    }

    /// Where radius `r` falls among the radial nodes (computed once for every row it is used on).
    #[inline]
    pub(crate) fn radial(&self, r: f64) -> Radial {
        let nr = self.values.ncols();
        let f = r / self.dr;
        if f >= (nr - 1) as f64 {
            return if r <= self.radius() {
                Radial::Wall
            } else {
                Radial::Outside
            };
        }
        // Through i64, whose conversions are single instructions (usize's are not on x86-64);
        // the same values as `f as usize` for every f (negative and NaN: 0).
        let j = f.max(0.0) as i64;
        Radial::Between(j as usize, f - j as f64)
    }

    /// Value of row `k` at the radial position `at`.
    #[inline]
    pub(crate) fn row_at(&self, k: usize, at: Radial) -> f64 {
        match at {
            Radial::Between(j, w) => {
                f64::from(self.values[[k, j]]) * (1.0 - w) + f64::from(self.values[[k, j + 1]]) * w
            }
            Radial::Wall => f64::from(self.values[[k, self.values.ncols() - 1]]),
            Radial::Outside => 0.0,
        }
    }

    /// Fractional row position and weight for height `z`: `Some((k0, k1, w1))`, or `None` outside.
    #[inline]
    #[must_use]
    pub fn z_weights(&self, z: f64) -> Option<(usize, usize, f64)> {
        z_weights(&self.grid, z)
    }

    /// Density at `(r, z)`.
    #[inline]
    #[must_use]
    pub fn eval_rz(&self, r: f64, z: f64) -> f64 {
        self.eval_at(self.z_weights(z), self.radial(r))
    }

    /// Density at the radial position `at` on the height whose [`ProfileView::z_weights`] are
    /// `zw` (so that samples sharing a radius or a height compute them once).
    #[inline(always)]
    pub(crate) fn eval_at(&self, zw: Option<(usize, usize, f64)>, at: Radial) -> f64 {
        match zw {
            None => 0.0,
            Some((k0, k1, w)) => {
                let a = self.row_at(k0, at);
                if w == 0.0 {
                    a
                } else {
                    a * (1.0 - w) + self.row_at(k1, at) * w
                }
            }
        }
    }

    /// Density at the lab point `p = (x, y, z)`.
    #[inline]
    #[must_use]
    pub fn eval(&self, p: [f64; 3]) -> f64 {
        self.eval_rz(p[0].hypot(p[1]), p[2])
    }
}

/// A radius located among a profile's radial nodes ([`ProfileView::radial`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Radial {
    /// Between nodes `j` and `j + 1`, with weight `w` on `j + 1`.
    Between(usize, f64),
    /// On or just inside the outer radius: the last node's value.
    Wall,
    /// Beyond the outer radius: zero.
    Outside,
}

/// Linear interpolation weights along z on `grid` with the edge rule of [`ProfileView`].
#[inline]
#[must_use]
pub fn z_weights(grid: &VolumeGrid, z: f64) -> Option<(usize, usize, f64)> {
    let nz = grid.nz;
    let f = (z - grid.z0) / grid.dz;
    if !(0.0..=nz as f64).contains(&f) {
        return None;
    }
    let f = (f - 0.5).clamp(0.0, (nz - 1) as f64);
    // f ≥ 0 here: `as i64` is `as usize` in fewer instructions.
    let k0 = f as i64;
    let k1 = (k0 as usize + 1).min(nz - 1);
    Some((k0 as usize, k1, f - k0 as f64))
}

/// A lifted sequence: per-frame radial profiles plus the grid (a lazy volume).
///
/// Nothing 3D is stored; [`LiftedSequence::materialize`] builds the voxels for consumers that
/// need them.
#[derive(Debug, Clone, PartialEq)]
pub struct LiftedSequence {
    /// The voxel grid of the volumes.
    pub grid: VolumeGrid,
    /// Profiles `[t, z, r]`: z on the grid's z centres, radial nodes `j·dr`.
    pub profiles: Array3<f32>,
    /// Radial node spacing.
    pub dr: f64,
    /// Outer radius of the material (`(nr − 1)·dr`).
    pub radius: f64,
    /// Sub-samples per voxel along x and y in [`LiftedSequence::materialize`].
    pub supersample: usize,
}

impl LiftedSequence {
    /// Builds a sequence from profiles already on the grid's z rows.
    ///
    /// # Errors
    /// If the profile rows do not match `grid.nz`, fewer than 2 radial nodes, or a bad spacing.
    pub fn from_profiles(
        grid: VolumeGrid,
        profiles: Array3<f32>,
        radius: f64,
        supersample: usize,
    ) -> Result<Self, VolumeError> {
        grid.validate()?;
        check_positive("radius", radius)?;
        let (_, nz, nr) = profiles.dim();
        if nz != grid.nz {
            return Err(VolumeError::input(
                "profiles",
                format!("has {nz} rows but the grid has nz = {}", grid.nz),
            ));
        }
        if nr < 2 {
            return Err(VolumeError::input(
                "profiles",
                format!("needs at least 2 radial nodes, has {nr}"),
            ));
        }
        Ok(Self {
            grid,
            profiles,
            dr: radius / (nr - 1) as f64,
            radius,
            supersample: supersample.max(1),
        })
    }

    /// Number of frames.
    #[must_use]
    pub fn num_frames(&self) -> usize {
        self.profiles.dim().0
    }

    /// Number of radial nodes.
    #[must_use]
    pub fn num_radial(&self) -> usize {
        self.profiles.dim().2
    }

    /// Frame `t`'s profile.
    ///
    /// # Panics
    /// If `t` is out of range.
    #[must_use]
    pub fn profile(&self, t: usize) -> ProfileView<'_> {
        ProfileView {
            values: self.profiles.index_axis(Axis(0), t),
            dr: self.dr,
            grid: self.grid,
        }
    }

    /// Checks a frame index.
    ///
    /// # Errors
    /// [`VolumeError::FrameOutOfRange`].
    pub fn check_frame(&self, t: usize) -> Result<(), VolumeError> {
        if t < self.num_frames() {
            Ok(())
        } else {
            Err(VolumeError::FrameOutOfRange {
                t,
                frames: self.num_frames(),
            })
        }
    }

    /// Voxelises frame `t` into `[z, y, x]`: each voxel is the mean of `supersample²` point samples
    /// in x–y at its z centre. Zero outside `x² + y² ≤ radius²`.
    ///
    /// # Panics
    /// If `t` is out of range.
    #[must_use]
    pub fn materialize(&self, t: usize) -> Array3<f32> {
        let prof = self.profile(t);
        let g = self.grid;
        let s = self.supersample;
        let offs_x: Vec<f64> = (0..s)
            .map(|a| ((a as f64 + 0.5) / s as f64 - 0.5) * g.dx)
            .collect();
        let offs_y: Vec<f64> = (0..s)
            .map(|a| ((a as f64 + 0.5) / s as f64 - 0.5) * g.dy)
            .collect();
        let norm = 1.0 / (s * s) as f64;
        let mut out = Array3::<f32>::zeros(g.shape());
        // By y rows: a column's sample radii are located once for all z.
        out.axis_iter_mut(Axis(1))
            .into_par_iter()
            .enumerate()
            .for_each(|(j, mut rows)| {
                let yc = g.y_centre(j);
                // `[i][oy][ox]`, the order in which a voxel sums its samples.
                let mut at = Vec::with_capacity(g.nx * s * s);
                for i in 0..g.nx {
                    let xc = g.x_centre(i);
                    for oy in &offs_y {
                        for ox in &offs_x {
                            at.push(prof.radial((xc + ox).hypot(yc + oy)));
                        }
                    }
                }
                for (k, mut row) in rows.outer_iter_mut().enumerate() {
                    for (v, samples) in row.iter_mut().zip(at.chunks_exact(s * s)) {
                        let mut acc = 0.0;
                        for &a in samples {
                            acc += prof.row_at(k, a);
                        }
                        *v = (acc * norm) as f32;
                    }
                }
            });
        out
    }
}

/// Revolves frames `S_t(r, z)` (`[t, z, r]`, cell centres `r_centres`, `z_centres`) about the axis.
///
/// Each frame is resampled radially onto `radial_oversample·nr + 1` nodes on `[0, radius]` and
/// axially onto the grid's z centres (method `params.interpolation`, constant beyond the first and
/// last cell centre), giving a [`LiftedSequence`] on the grid covering `x, y ∈ [−radius, radius]`,
/// `z ∈ [0, height]`.
///
/// # Errors
/// Bad parameters, or malformed frames/coordinates (see [`validate_frames`]).
pub fn lift(
    frames: ArrayView3<f32>,
    r_centres: &[f64],
    z_centres: &[f64],
    radius: f64,
    height: f64,
    params: &LiftParams,
) -> Result<LiftedSequence, VolumeError> {
    params.validate()?;
    check_positive("radius", radius)?;
    check_positive("height", height)?;
    validate_frames(frames, r_centres, z_centres, radius, height)?;
    let [nz, ny, nx] = params.shape();
    let grid = VolumeGrid::covering(radius, height, nx, ny, nz);
    let (nt, _, nr_in) = frames.dim();
    let nr = params.radial_oversample * nr_in + 1;
    let dr = radius / (nr - 1) as f64;
    let r_nodes: Vec<f64> = (0..nr).map(|j| j as f64 * dr).collect();
    let z_rows = grid.z_centres();
    let method = params.interpolation;
    let mut profiles = Array3::<f32>::zeros((nt, nz, nr));
    profiles
        .axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(t, mut out)| {
            let frame = frames.slice(s![t, .., ..]);
            // Radial first, per frame row.
            let mut radial = Array2::<f64>::zeros((frame.nrows(), nr));
            for (zi, row) in frame.rows().into_iter().enumerate() {
                let ys: Vec<f64> = row.iter().map(|&v| f64::from(v)).collect();
                let res = resample(r_centres, &ys, method, &r_nodes);
                radial.row_mut(zi).assign(&ndarray::Array1::from(res));
            }
            // Then axially, per radial node; clamp tiny negative round-off of the cubic.
            for j in 0..nr {
                let col: Vec<f64> = radial.column(j).to_vec();
                let res = resample(z_centres, &col, method, &z_rows);
                for (k, v) in res.into_iter().enumerate() {
                    out[[k, j]] = v.max(0.0) as f32;
                }
            }
        });
    LiftedSequence::from_profiles(grid, profiles, radius, params.supersample)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_reject_out_of_range() {
        let p = LiftParams {
            nz: Some(0),
            ..LiftParams::default()
        };
        assert_eq!(p.validate().unwrap_err().parameter, "nz");
        let p = LiftParams {
            supersample: 0,
            ..LiftParams::default()
        };
        assert_eq!(p.validate().unwrap_err().parameter, "supersample");
        assert!(serde_json::from_str::<LiftParams>(r#"{"sise": 3}"#).is_err());
    }

    #[test]
    fn z_weights_edges() {
        let g = VolumeGrid::covering(1.0, 4.0, 2, 2, 4);
        assert_eq!(z_weights(&g, -0.1), None);
        assert_eq!(z_weights(&g, 4.1), None);
        assert_eq!(z_weights(&g, 0.1), Some((0, 1, 0.0)));
        let (k0, k1, w) = z_weights(&g, 1.0).unwrap();
        assert_eq!((k0, k1), (0, 1));
        assert!((w - 0.5).abs() < 1e-12);
        assert_eq!(z_weights(&g, 3.9), Some((3, 3, 0.0)));
    }
}
