//! Linear operators of the field models: sparse samplers with an exact transpose, and
//! composition with `sdt-xray`'s projectors.
//!
//! A [`SparseOperator`] maps a parametrisation (the axisymmetric `[z, r]` profile, a coarse
//! `[z, y, x]` residual grid) to detector pixels by marching every ray of a view through the
//! volume's box, or to voxel centres; the same weights, stored a second time by column, give the
//! adjoint as a gather. Both directions are deterministic whatever the thread count, and
//! `⟨A x, y⟩ = ⟨x, Aᵀ y⟩` holds to rounding.

use std::sync::Arc;

use rayon::prelude::*;
pub use sdt_xray::LinearOperator;
use sdt_xray::{Geometry, VolumeGrid};

/// A linear operator shared between threads and autodiff nodes.
pub type SharedOperator = Arc<dyn LinearOperator + Send + Sync>;

/// Compressed sparse rows, with the same matrix stored by column for the adjoint.
#[derive(Debug, Clone)]
pub struct SparseOperator {
    domain: usize,
    range: usize,
    row_ptr: Vec<u32>,
    col_idx: Vec<u32>,
    values: Vec<f32>,
    t_ptr: Vec<u32>,
    t_idx: Vec<u32>,
    t_values: Vec<f32>,
}

impl SparseOperator {
    /// Build from one list of `(column, weight)` per row; duplicate columns are summed.
    pub fn from_rows(domain: usize, rows: Vec<Vec<(u32, f32)>>) -> Self {
        let range = rows.len();
        let mut row_ptr = Vec::with_capacity(range + 1);
        let mut col_idx = Vec::new();
        let mut values = Vec::new();
        row_ptr.push(0u32);
        for mut row in rows {
            row.sort_by_key(|e| e.0);
            let mut last = u32::MAX;
            for (c, w) in row {
                if c == last {
                    *values.last_mut().expect("a previous entry") += w;
                } else {
                    col_idx.push(c);
                    values.push(w);
                    last = c;
                }
            }
            row_ptr.push(col_idx.len() as u32);
        }
        // Transpose by counting sort: rows stay in increasing order within each column.
        let mut count = vec![0u32; domain + 1];
        for &c in &col_idx {
            count[c as usize + 1] += 1;
        }
        for j in 0..domain {
            count[j + 1] += count[j];
        }
        let t_ptr = count.clone();
        let mut fill = count;
        let mut t_idx = vec![0u32; col_idx.len()];
        let mut t_values = vec![0f32; col_idx.len()];
        for i in 0..range {
            for e in row_ptr[i] as usize..row_ptr[i + 1] as usize {
                let c = col_idx[e] as usize;
                let dst = fill[c] as usize;
                t_idx[dst] = i as u32;
                t_values[dst] = values[e];
                fill[c] += 1;
            }
        }
        Self {
            domain,
            range,
            row_ptr,
            col_idx,
            values,
            t_ptr,
            t_idx,
            t_values,
        }
    }

    /// Number of stored weights.
    pub fn nnz(&self) -> usize {
        self.values.len()
    }
}

impl LinearOperator for SparseOperator {
    fn domain_len(&self) -> usize {
        self.domain
    }
    fn range_len(&self) -> usize {
        self.range
    }
    fn forward(&self, x: &[f32], y: &mut [f32]) {
        assert_eq!(x.len(), self.domain, "forward: input length");
        assert_eq!(y.len(), self.range, "forward: output length");
        y.par_iter_mut()
            .with_min_len(64)
            .enumerate()
            .for_each(|(i, yi)| {
                let (a, b) = (self.row_ptr[i] as usize, self.row_ptr[i + 1] as usize);
                let mut s = 0.0f32;
                for e in a..b {
                    s += self.values[e] * x[self.col_idx[e] as usize];
                }
                *yi = s;
            });
    }
    fn adjoint(&self, y: &[f32], x: &mut [f32]) {
        assert_eq!(y.len(), self.range, "adjoint: input length");
        assert_eq!(x.len(), self.domain, "adjoint: output length");
        x.par_iter_mut()
            .with_min_len(64)
            .enumerate()
            .for_each(|(j, xj)| {
                let (a, b) = (self.t_ptr[j] as usize, self.t_ptr[j + 1] as usize);
                let mut s = 0.0f32;
                for e in a..b {
                    s += self.t_values[e] * y[self.t_idx[e] as usize];
                }
                *xj = s;
            });
    }
}

/// Interpolation of a grid parametrisation at a point of the lab frame.
pub trait Sampler: Sync {
    /// Number of grid values.
    fn domain_len(&self) -> usize;
    /// Push `(index, weight·scale)` for the grid values that determine the field at `p = [x, y, z]`.
    fn weights(&self, p: [f64; 3], scale: f64, out: &mut Vec<(u32, f32)>);
}

/// The axisymmetric profile `[z, r]` of `sdt-volume`: radial nodes `r_j = j·dr`, piecewise linear
/// in `r` up to `radius = (nr − 1)·dr` and zero beyond; rows on the grid's z centres, linear in z
/// between them, constant in the outer half-slices and zero outside the grid's height.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisymmetricSampler {
    /// Number of rows (z).
    pub nz: usize,
    /// Number of radial nodes.
    pub nr: usize,
    /// Row height.
    pub dz: f64,
    /// Radial node spacing.
    pub dr: f64,
    /// Bottom of the profile.
    pub z0: f64,
    /// Radius of the material cylinder; zero outside.
    pub radius: f64,
}

impl AxisymmetricSampler {
    /// The profile on `grid`'s rows with `nr` radial nodes spanning `[0, radius]`.
    pub fn new(grid: &VolumeGrid, nr: usize, radius: f64) -> Self {
        Self {
            nz: grid.nz,
            nr,
            dz: grid.dz,
            dr: radius / (nr - 1) as f64,
            z0: grid.z0,
            radius,
        }
    }
}

fn lerp_index(f: f64, n: usize) -> (usize, usize, f64) {
    let f = f.clamp(0.0, (n - 1) as f64);
    let i0 = (f.floor() as usize).min(n - 1);
    let i1 = (i0 + 1).min(n - 1);
    (i0, i1, f - i0 as f64)
}

impl Sampler for AxisymmetricSampler {
    fn domain_len(&self) -> usize {
        self.nz * self.nr
    }
    fn weights(&self, p: [f64; 3], scale: f64, out: &mut Vec<(u32, f32)>) {
        let r = (p[0] * p[0] + p[1] * p[1]).sqrt();
        let zt = self.z0 + self.nz as f64 * self.dz;
        if r > self.radius || p[2] < self.z0 || p[2] > zt {
            return;
        }
        let (j0, j1, wr) = lerp_index(r / self.dr, self.nr);
        let (k0, k1, wz) = lerp_index((p[2] - self.z0) / self.dz - 0.5, self.nz);
        for (k, wk) in [(k0, 1.0 - wz), (k1, wz)] {
            for (j, wj) in [(j0, 1.0 - wr), (j1, wr)] {
                let w = wk * wj * scale;
                if w != 0.0 {
                    out.push(((k * self.nr + j) as u32, w as f32));
                }
            }
        }
    }
}

/// The central difference of another sampler along one axis: the field's derivative
/// `(f(p + h·e_axis) − f(p − h·e_axis)) / (2h)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DifferenceSampler<S> {
    /// The differentiated sampler.
    pub inner: S,
    /// 0, 1 or 2 for x, y, z.
    pub axis: usize,
    /// Half the difference's span.
    pub h: f64,
}

impl<S: Sampler> Sampler for DifferenceSampler<S> {
    fn domain_len(&self) -> usize {
        self.inner.domain_len()
    }
    fn weights(&self, p: [f64; 3], scale: f64, out: &mut Vec<(u32, f32)>) {
        let (mut hi, mut lo) = (p, p);
        hi[self.axis] += self.h;
        lo[self.axis] -= self.h;
        let s = scale / (2.0 * self.h);
        self.inner.weights(hi, s, out);
        self.inner.weights(lo, -s, out);
    }
}

/// Trilinear interpolation of a (possibly coarser) `[z, y, x]` grid covering the same box as
/// `grid`; constant up to the box faces, zero outside the box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridSampler {
    /// The volume whose box is covered.
    pub grid: VolumeGrid,
    /// Cells of the sampled grid along z, y, x.
    pub cells: [usize; 3],
}

impl Sampler for GridSampler {
    fn domain_len(&self) -> usize {
        self.cells.iter().product()
    }
    fn weights(&self, p: [f64; 3], scale: f64, out: &mut Vec<(u32, f32)>) {
        let g = &self.grid;
        let (hx, hy) = (0.5 * g.nx as f64 * g.dx, 0.5 * g.ny as f64 * g.dy);
        let (z0, hz) = (g.z0, g.nz as f64 * g.dz);
        if p[0].abs() > hx || p[1].abs() > hy || p[2] < z0 || p[2] > z0 + hz {
            return;
        }
        let [cz, cy, cx] = self.cells;
        let (i0, i1, wx) = lerp_index((p[0] + hx) / (2.0 * hx) * cx as f64 - 0.5, cx);
        let (j0, j1, wy) = lerp_index((p[1] + hy) / (2.0 * hy) * cy as f64 - 0.5, cy);
        let (k0, k1, wz) = lerp_index((p[2] - z0) / hz * cz as f64 - 0.5, cz);
        for (k, wk) in [(k0, 1.0 - wz), (k1, wz)] {
            for (j, wj) in [(j0, 1.0 - wy), (j1, wy)] {
                for (i, wi) in [(i0, 1.0 - wx), (i1, wx)] {
                    let w = wk * wj * wi * scale;
                    if w != 0.0 {
                        out.push((((k * cy + j) * cx + i) as u32, w as f32));
                    }
                }
            }
        }
    }
}

/// The operator of a [`GridSampler`] at a volume's voxel centres, `[z, y, x]` cells → voxels,
/// applied as three 1D linear interpolations (x, then y, then z) instead of one sparse product.
///
/// Trilinear interpolation is the tensor product of three linear ones, so this is the same
/// linear map as `voxel_operator(grid, &GridSampler { grid, cells })` up to rounding (the
/// weights are multiplied in `f32`, one axis at a time). It takes about a third of the
/// multiply-adds of the sparse product, reads memory contiguously, and its adjoint applies the
/// three transposed interpolations in reverse order. Every output element is summed by one
/// thread in a fixed order: the bytes do not depend on the thread count.
#[derive(Debug, Clone)]
pub struct Upsampling {
    cells: [usize; 3],
    voxels: [usize; 3],
    /// Per axis (z, y, x): for each voxel index, its `(cell, weight)` pairs.
    rows: [Vec<Vec<(u32, f32)>>; 3],
    /// Per axis: for each cell index, its `(voxel, weight)` pairs (the transpose).
    cols: [Vec<Vec<(u32, f32)>>; 3],
}

impl Upsampling {
    /// The upsampling of `cells = [cz, cy, cx]` covering `grid`'s box to `grid`'s voxels.
    pub fn new(grid: &VolumeGrid, cells: [usize; 3]) -> Self {
        let g = grid;
        let (hx, hy) = (0.5 * g.nx as f64 * g.dx, 0.5 * g.ny as f64 * g.dy);
        let (z0, hz) = (g.z0, g.nz as f64 * g.dz);
        let axis = |n_fine: usize, n: usize, f: &dyn Fn(usize) -> f64| {
            let rows: Vec<Vec<(u32, f32)>> = (0..n_fine)
                .map(|i| {
                    let (i0, i1, w) = lerp_index(f(i) * n as f64 - 0.5, n);
                    [(i0, 1.0 - w), (i1, w)]
                        .into_iter()
                        .filter(|&(_, w)| w != 0.0)
                        .map(|(c, w)| (c as u32, w as f32))
                        .collect()
                })
                .collect();
            let mut cols = vec![Vec::new(); n];
            for (i, row) in rows.iter().enumerate() {
                for &(c, w) in row {
                    cols[c as usize].push((i as u32, w));
                }
            }
            (rows, cols)
        };
        let (rz, cz) = axis(g.nz, cells[0], &|k| (g.z_centre(k) - z0) / hz);
        let (ry, cy) = axis(g.ny, cells[1], &|j| (g.y_centre(j) + hy) / (2.0 * hy));
        let (rx, cx) = axis(g.nx, cells[2], &|i| (g.x_centre(i) + hx) / (2.0 * hx));
        Self {
            cells,
            voxels: [g.nz, g.ny, g.nx],
            rows: [rz, ry, rx],
            cols: [cz, cy, cx],
        }
    }
}

/// `y[a, o, b] = Σ_(i, w) ∈ m[o] w·x[a, i, b]`: a 1D operator `m` (one list per output index)
/// along the middle axis of `[a, n_in, b]`.
fn along_axis(x: &[f32], n_in: usize, b: usize, m: &[Vec<(u32, f32)>], y: &mut [f32]) {
    let n_out = m.len();
    if b == 1 {
        // The last axis: one line of `n_in` inputs per line of `n_out` outputs.
        y.par_chunks_mut(n_out)
            .zip(x.par_chunks(n_in))
            .with_min_len(16)
            .for_each(|(yl, xl)| {
                for (yo, row) in yl.iter_mut().zip(m) {
                    *yo = row.iter().map(|&(i, w)| w * xl[i as usize]).sum();
                }
            });
        return;
    }
    y.par_chunks_mut(b)
        .with_min_len((4096 / b).max(1))
        .enumerate()
        .for_each(|(idx, yb)| {
            let (a, o) = (idx / n_out, idx % n_out);
            yb.fill(0.0);
            for &(i, w) in &m[o] {
                let src = &x[(a * n_in + i as usize) * b..][..b];
                for (d, &s) in yb.iter_mut().zip(src) {
                    *d += w * s;
                }
            }
        });
}

impl LinearOperator for Upsampling {
    fn domain_len(&self) -> usize {
        self.cells.iter().product()
    }
    fn range_len(&self) -> usize {
        self.voxels.iter().product()
    }
    fn forward(&self, x: &[f32], y: &mut [f32]) {
        assert_eq!(x.len(), self.domain_len(), "forward: input length");
        assert_eq!(y.len(), self.range_len(), "forward: output length");
        let ([cz, cy, cx], [_, ny, nx]) = (self.cells, self.voxels);
        let mut t1 = vec![0.0f32; cz * cy * nx];
        along_axis(x, cx, 1, &self.rows[2], &mut t1);
        let mut t2 = vec![0.0f32; cz * ny * nx];
        along_axis(&t1, cy, nx, &self.rows[1], &mut t2);
        along_axis(&t2, cz, ny * nx, &self.rows[0], y);
    }
    fn adjoint(&self, y: &[f32], x: &mut [f32]) {
        assert_eq!(y.len(), self.range_len(), "adjoint: input length");
        assert_eq!(x.len(), self.domain_len(), "adjoint: output length");
        let ([cz, cy, _], [nz, ny, nx]) = (self.cells, self.voxels);
        let mut t2 = vec![0.0f32; cz * ny * nx];
        along_axis(y, nz, ny * nx, &self.cols[0], &mut t2);
        let mut t1 = vec![0.0f32; cz * cy * nx];
        along_axis(&t2, ny, nx, &self.cols[1], &mut t1);
        along_axis(&t1, nx, 1, &self.cols[2], x);
    }
}

/// The projection of one view through a sampler: rows are detector pixels `[v, u]`.
///
/// Each ray is clipped to the volume's box and sampled at the midpoints of `n` equal segments,
/// `n = ⌈length / (step_fraction · min(dx, dy, dz))⌉`.
pub fn ray_operator(
    geometry: &Geometry,
    grid: &VolumeGrid,
    view: usize,
    sampler: &dyn Sampler,
    step_fraction: f64,
) -> SparseOperator {
    let geometry = geometry.resolved(grid);
    let det = geometry.detector();
    let h = step_fraction * grid.dx.min(grid.dy).min(grid.dz);
    let (lo, hi) = (grid.lower(), grid.upper());
    let rows: Vec<Vec<(u32, f32)>> = (0..det.nv * det.nu)
        .into_par_iter()
        .map(|pix| {
            let (iv, iu) = (pix / det.nu, pix % det.nu);
            let ray = geometry.ray(view, iv, iu);
            let mut row = Vec::new();
            if let Some((t0, t1)) = ray.clip_box(lo, hi) {
                let len = t1 - t0;
                let n = (len / h).ceil().max(1.0) as usize;
                let step = len / n as f64;
                for s in 0..n {
                    let t = t0 + (s as f64 + 0.5) * step;
                    sampler.weights(ray.at(t), step, &mut row);
                }
            }
            row
        })
        .collect();
    SparseOperator::from_rows(sampler.domain_len(), rows)
}

/// Evaluation of a sampler at the voxel centres of `grid` (rows are voxels `[z, y, x]`).
pub fn voxel_operator(grid: &VolumeGrid, sampler: &dyn Sampler) -> SparseOperator {
    let rows: Vec<Vec<(u32, f32)>> = (0..grid.len())
        .into_par_iter()
        .map(|v| {
            let (k, rest) = (v / (grid.ny * grid.nx), v % (grid.ny * grid.nx));
            let (j, i) = (rest / grid.nx, rest % grid.nx);
            let mut row = Vec::new();
            sampler.weights(
                [grid.x_centre(i), grid.y_centre(j), grid.z_centre(k)],
                1.0,
                &mut row,
            );
            row
        })
        .collect();
    SparseOperator::from_rows(sampler.domain_len(), rows)
}
