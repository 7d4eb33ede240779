//! The parallel-beam volume projector: Joseph's method per z slice, applied to all slices at once.

use rayon::prelude::*;

use crate::error::XrayError;
use crate::geometry::ParallelBeam;
use crate::operator::{LinearOperator, transpose};
use crate::{VolumeGrid, z_weights};

/// Detector-row interpolation: row `iv` reads `w0·slice[k0] + w1·slice[k1]`, or nothing.
pub(crate) type RowWeights = Option<(usize, usize, f32, f32)>;

/// Rows of a detector whose pixels sit at heights `v` interpolate the grid's slices linearly
/// (constant in the outer half slices, zero outside the grid).
pub(crate) fn row_weights(grid: &VolumeGrid, v: impl Iterator<Item = f64>) -> Vec<RowWeights> {
    v.map(|v| z_weights(grid, v).map(|(k0, k1, w)| (k0, k1, (1.0 - w) as f32, w as f32)))
        .collect()
}

/// Parallel-beam projector `[z, y, x] → [view, v, u]`.
///
/// Parallel rays are horizontal, so the 3D operator factors into a 2D Joseph (linear-interpolation)
/// projector of each z slice followed by a linear interpolation from slices to detector rows. The
/// 2D weights of a ray are computed once and applied to every slice at once on a `[y, x, z]` copy
/// of the volume, so the inner loop is a contiguous, vectorised `acc[z] += w·vol[yx, z]`. A view
/// 180° from another (with the detector centred in u) is that view mirrored in u, so it is copied,
/// not recomputed; the adjoint folds it back before the scatter, keeping the transpose exact.
#[derive(Debug, Clone)]
pub struct ParallelProjector {
    grid: VolumeGrid,
    beam: ParallelBeam,
    trig: Vec<(f64, f64)>,
    rows: Vec<RowWeights>,
    /// `mirror[b] = Some(a)`: view b is view a turned by 180°, i.e. view a mirrored in u.
    mirror: Vec<Option<usize>>,
}

impl ParallelProjector {
    /// Builds the projector; `detector.v_centre = None` means the grid's z centre.
    ///
    /// # Errors
    /// An invalid grid or geometry.
    pub fn new(grid: VolumeGrid, beam: &ParallelBeam) -> Result<Self, XrayError> {
        grid.validate()?;
        let mut beam = beam.clone();
        beam.detector.v_centre = Some(beam.detector.v_centre.unwrap_or(grid.z_mid()));
        crate::Geometry::Parallel(beam.clone()).validate()?;
        let trig = beam.angles.iter().map(|a| (a.cos(), a.sin())).collect();
        let d = &beam.detector;
        let rows = row_weights(&grid, (0..d.nv).map(|iv| d.v_pixel(iv)));
        let mirror = mirror_pairs(&beam);
        Ok(Self {
            grid,
            beam,
            trig,
            rows,
            mirror,
        })
    }

    /// The grid.
    #[must_use]
    pub fn grid(&self) -> &VolumeGrid {
        &self.grid
    }

    /// The (resolved) geometry.
    #[must_use]
    pub fn beam(&self) -> &ParallelBeam {
        &self.beam
    }

    /// The 2D weights `(y·nx + x, w)` of detector column `iu` in view `view` on one slice.
    ///
    /// Joseph's method: the ray is sampled on every row (or column, whichever it crosses more
    /// steeply), linearly interpolated between the two nearest voxel centres, each sample weighted by
    /// the ray length per row. Beyond the outer voxel centres the field falls linearly to zero over
    /// one voxel (as in ASTRA's `linear` projector).
    pub fn slice_weights(&self, view: usize, iu: usize, buf: &mut Vec<(usize, f32)>) {
        buf.clear();
        let g = &self.grid;
        let (c, s) = self.trig[view];
        let u = self.beam.detector.u_centre(iu);
        // Sample along the axis the ray crosses most steeply.
        let (n_step, n_interp, d_step, d_interp, stride_step, stride_interp, y_major) =
            if c.abs() >= s.abs() {
                (g.ny, g.nx, g.dy, g.dx, g.nx, 1, true)
            } else {
                (g.nx, g.ny, g.dx, g.dy, 1, g.nx, false)
            };
        let len = d_step / if y_major { c.abs() } else { s.abs() };
        let half = n_interp as f64 / 2.0;
        for q in 0..n_step {
            let interp = if y_major {
                let y = g.y_centre(q);
                let t = (y - u * s) / c;
                u * c - t * s
            } else {
                let x = g.x_centre(q);
                let t = (u * c - x) / s;
                u * s + t * c
            };
            // Fractional index between voxel centres; zero beyond the outer centres' neighbours.
            let f = interp / d_interp + half - 0.5;
            if !(f > -1.0 && f < n_interp as f64) {
                continue;
            }
            let fl = f.floor();
            let w1 = f - fl;
            let base = q * stride_step;
            if fl >= 0.0 {
                let i0 = fl as usize;
                buf.push((base + i0 * stride_interp, (len * (1.0 - w1)) as f32));
                if w1 > 0.0 && i0 + 1 < n_interp {
                    buf.push((base + (i0 + 1) * stride_interp, (len * w1) as f32));
                }
            } else if w1 > 0.0 {
                buf.push((base, (len * w1) as f32));
            }
        }
    }
}

/// Views that are an earlier view turned by 180° (the same lines, so the view mirrored in u).
/// Only when the detector is centred in u, so that pixel `iu` mirrors onto pixel `nu − 1 − iu`.
fn mirror_pairs(beam: &ParallelBeam) -> Vec<Option<usize>> {
    let n = beam.angles.len();
    let mut mirror = vec![None; n];
    if beam.detector.offset_u != 0.0 {
        return mirror;
    }
    let tau = 2.0 * std::f64::consts::PI;
    for b in 0..n {
        mirror[b] = (0..b).find(|&a| {
            mirror[a].is_none() && {
                let d = (beam.angles[b] - beam.angles[a] - std::f64::consts::PI).rem_euclid(tau);
                d.min(tau - d) < 1e-9
            }
        });
    }
    mirror
}

/// Register block along z: 32 f32 lanes stay in registers across a ray's weights.
const BLOCK: usize = 32;

/// `acc[z] = Σ_(idx, w) w·src[idx·nz + z]`, blocked along z. Each element sums the weights in
/// order, as the plain loop would, so blocking does not change a bit.
#[inline]
fn gather_rows(weights: &[(usize, f32)], src: &[f32], nz: usize, acc: &mut [f32]) {
    let mut z0 = 0;
    while z0 + BLOCK <= nz {
        let mut a = [0.0f32; BLOCK];
        for &(idx, w) in weights {
            let s: &[f32; BLOCK] = src[idx * nz + z0..idx * nz + z0 + BLOCK]
                .try_into()
                .expect("block");
            for (ak, &sk) in a.iter_mut().zip(s) {
                *ak += w * sk;
            }
        }
        acc[z0..z0 + BLOCK].copy_from_slice(&a);
        z0 += BLOCK;
    }
    if z0 < nz {
        let rest = &mut acc[z0..nz];
        rest.fill(0.0);
        for &(idx, w) in weights {
            for (a, &v) in rest.iter_mut().zip(&src[idx * nz + z0..(idx + 1) * nz]) {
                *a += w * v;
            }
        }
    }
}

/// `dst[idx·w + z] += wt·src[z]` for every weight, blocked along z (the source block stays in
/// registers); per element the order of additions is the weights' order.
#[inline]
fn scatter_rows(weights: &[(usize, f32)], src: &[f32], w: usize, dst: &mut [f32]) {
    let mut z0 = 0;
    while z0 + BLOCK <= w {
        let s: [f32; BLOCK] = src[z0..z0 + BLOCK].try_into().expect("block");
        for &(idx, wt) in weights {
            let d: &mut [f32; BLOCK] = (&mut dst[idx * w + z0..idx * w + z0 + BLOCK])
                .try_into()
                .expect("block");
            for (dk, &sk) in d.iter_mut().zip(&s) {
                *dk += wt * sk;
            }
        }
        z0 += BLOCK;
    }
    if z0 < w {
        for &(idx, wt) in weights {
            for (d, &v) in dst[idx * w + z0..(idx + 1) * w].iter_mut().zip(&src[z0..w]) {
                *d += wt * v;
            }
        }
    }
}

impl LinearOperator for ParallelProjector {
    fn domain_len(&self) -> usize {
        self.grid.len()
    }

    fn range_len(&self) -> usize {
        self.beam.angles.len() * self.beam.detector.len()
    }

    fn forward(&self, x: &[f32], y: &mut [f32]) {
        assert_eq!(x.len(), self.domain_len());
        assert_eq!(y.len(), self.range_len());
        let g = &self.grid;
        let (nz, nyx) = (g.nz, g.ny * g.nx);
        let (nv, nu) = (self.beam.detector.nv, self.beam.detector.nu);
        let mut xt = vec![0.0f32; x.len()];
        transpose(x, nz, nyx, &mut xt);
        y.par_chunks_mut(nv * nu)
            .enumerate()
            .for_each(|(view, yv)| {
                if self.mirror[view].is_some() {
                    return;
                }
                let mut buf = Vec::with_capacity(2 * (g.nx + g.ny));
                let mut acc = vec![0.0f32; nz];
                for iu in 0..nu {
                    self.slice_weights(view, iu, &mut buf);
                    gather_rows(&buf, &xt, nz, &mut acc);
                    for (iv, row) in self.rows.iter().enumerate() {
                        yv[iv * nu + iu] = match *row {
                            Some((k0, k1, w0, w1)) => w0 * acc[k0] + w1 * acc[k1],
                            None => 0.0,
                        };
                    }
                }
            });
        // Views half a turn from a computed one are its mirror image.
        let view_len = nv * nu;
        for (b, a) in self.mirror.iter().enumerate() {
            if let Some(a) = *a {
                let (head, tail) = y.split_at_mut(b * view_len);
                let src = &head[a * view_len..(a + 1) * view_len];
                tail[..view_len]
                    .par_chunks_mut(nu)
                    .zip(src.par_chunks(nu))
                    .for_each(|(d, s)| {
                        for (dv, sv) in d.iter_mut().zip(s.iter().rev()) {
                            *dv = *sv;
                        }
                    });
            }
        }
    }

    fn adjoint(&self, y: &[f32], x: &mut [f32]) {
        assert_eq!(x.len(), self.domain_len());
        assert_eq!(y.len(), self.range_len());
        let g = &self.grid;
        let (nz, nyx) = (g.nz, g.ny * g.nx);
        let (nv, nu) = (self.beam.detector.nv, self.beam.detector.nu);
        let nviews = self.beam.angles.len();
        // Rows → slices: pz[view][u][z].
        let mut pz = vec![0.0f32; nviews * nu * nz];
        pz.par_chunks_mut(nu * nz)
            .enumerate()
            .for_each(|(view, p)| {
                if self.mirror[view].is_some() {
                    return;
                }
                // This view and, mirrored in u, every view that copies it (the transpose of the copy).
                let sources = std::iter::once((view, false)).chain(
                    self.mirror
                        .iter()
                        .enumerate()
                        .filter(|&(_, &m)| m == Some(view))
                        .map(|(b, _)| (b, true)),
                );
                for (src, flip) in sources {
                    for (iv, row) in self.rows.iter().enumerate() {
                        if let Some((k0, k1, w0, w1)) = *row {
                            let yr = &y[(src * nv + iv) * nu..(src * nv + iv + 1) * nu];
                            for iu in 0..nu {
                                let val = if flip { yr[nu - 1 - iu] } else { yr[iu] };
                                p[iu * nz + k0] += w0 * val;
                                p[iu * nz + k1] += w1 * val;
                            }
                        }
                    }
                }
            });
        // Scatter into [y, x, z] in z chunks: each chunk owns its slices, and every element's sum
        // runs over (view, u, weight) in the same order whatever the chunking, so the result does not
        // depend on the thread count.
        let nchunk = rayon::current_num_threads().clamp(1, nz);
        let zc = nz.div_ceil(nchunk);
        let parts: Vec<(usize, usize, Vec<f32>)> = (0..nz.div_ceil(zc))
            .into_par_iter()
            .map(|c| {
                let (z0, z1) = (c * zc, ((c + 1) * zc).min(nz));
                let w = z1 - z0;
                let mut acc = vec![0.0f32; nyx * w];
                let mut buf = Vec::with_capacity(2 * (g.nx + g.ny));
                for view in (0..nviews).filter(|&v| self.mirror[v].is_none()) {
                    for iu in 0..nu {
                        self.slice_weights(view, iu, &mut buf);
                        let base = (view * nu + iu) * nz;
                        scatter_rows(&buf, &pz[base + z0..base + z1], w, &mut acc);
                    }
                }
                (z0, w, acc)
            })
            .collect();
        x.par_chunks_mut(nyx).enumerate().for_each(|(k, xs)| {
            let (z0, w, acc) = &parts[k / zc];
            let off = k - z0;
            for (yx, v) in xs.iter_mut().enumerate() {
                *v = acc[yx * w + off];
            }
        });
    }
}
