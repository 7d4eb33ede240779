//! The cone-beam volume projector: Joseph's method in 3D with an exact, slab-parallel adjoint.

use rayon::prelude::*;

use crate::VolumeGrid;
use crate::error::XrayError;
use crate::geometry::{ConeBeam, Geometry, Ray};
use crate::operator::LinearOperator;

/// A ray in fractional voxel-index coordinates (`index = a + t·b`), stepping along axis `m`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct IndexRay {
    a: [f64; 3],
    b: [f64; 3],
    m: usize,
    len: f64,
    /// `1 / b[m]`, so each plane's parameter is one multiplication (the same in both directions).
    inv: f64,
}

/// The two linear-interpolation taps `(index, weight)` at fractional index `c` on an axis of `n`
/// voxels (a zero weight marks an absent tap), or `None` when nothing is touched. Along x and y the
/// field falls linearly to zero beyond the outer voxel centres (as in ASTRA's Joseph projector);
/// along z (`clamp`) it is constant in the outer half voxels and zero outside the grid, like the
/// detector-row rule of the parallel projector and the lazy volume.
#[inline]
fn taps(c: f64, n: usize, clamp: bool) -> Option<[(usize, f64); 2]> {
    if clamp {
        if !(-0.5..=n as f64 - 0.5).contains(&c) {
            return None;
        }
        let c = c.clamp(0.0, (n - 1) as f64);
        let i = c as usize;
        let w = c - i as f64;
        Some([(i, 1.0 - w), ((i + 1).min(n - 1), w)])
    } else {
        if !(c > -1.0 && c < n as f64) {
            return None;
        }
        let fl = c.floor();
        let w = c - fl;
        if fl < 0.0 {
            Some([(0, 0.0), (0, w)])
        } else {
            let i = fl as usize;
            Some([
                (i, 1.0 - w),
                ((i + 1).min(n - 1), if i + 1 < n { w } else { 0.0 }),
            ])
        }
    }
}

/// Joseph's method on a 3D grid: the ray is sampled on every voxel-centre plane of the axis it
/// crosses most steeply and interpolated bilinearly in the other two (edge rules in [`taps`]), each
/// sample weighted by the ray length between planes.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Joseph3 {
    n: [usize; 3],
    stride: [usize; 3],
    lo: [f64; 3],
    sp: [f64; 3],
}

impl Joseph3 {
    pub(crate) fn new(g: &VolumeGrid) -> Self {
        Self {
            n: [g.nx, g.ny, g.nz],
            stride: [1, g.nx, g.nx * g.ny],
            lo: g.lower(),
            sp: [g.dx, g.dy, g.dz],
        }
    }

    pub(crate) fn index_ray(&self, r: &Ray) -> IndexRay {
        let mut a = [0.0; 3];
        let mut b = [0.0; 3];
        for i in 0..3 {
            a[i] = (r.origin[i] - self.lo[i]) / self.sp[i] - 0.5;
            b[i] = r.direction[i] / self.sp[i];
        }
        let m = (0..3).fold(0, |m, i| if b[i].abs() > b[m].abs() { i } else { m });
        IndexRay {
            a,
            b,
            m,
            len: 1.0 / b[m].abs(),
            inv: 1.0 / b[m],
        }
    }

    /// Planes `q0..q1` along `r.m` whose samples can touch index range `[lo, hi]` along axis `axis`.
    fn plane_range(&self, r: &IndexRay, axis: usize, lo: f64, hi: f64) -> (usize, usize) {
        let nm = self.n[r.m];
        if axis == r.m {
            let q0 = lo.ceil().max(0.0) as usize;
            let q1 = ((hi.floor() + 1.0).max(0.0) as usize).min(nm);
            return (q0.min(q1), q1);
        }
        let bz = r.b[axis];
        if bz == 0.0 {
            let c = r.a[axis];
            return if c >= lo - 1.0 && c <= hi + 1.0 {
                (0, nm)
            } else {
                (0, 0)
            };
        }
        let qa = r.a[r.m] + (lo - 1.0 - r.a[axis]) * r.b[r.m] / bz;
        let qb = r.a[r.m] + (hi + 1.0 - r.a[axis]) * r.b[r.m] / bz;
        let q0 = qa.min(qb).floor().max(0.0);
        let q1 = (qa.max(qb).ceil() + 1.0).max(0.0);
        let q1 = (q1 as usize).min(nm);
        ((q0 as usize).min(q1), q1)
    }

    /// Calls `f(index, weight)` for every voxel weight of the ray on planes `q0..q1`.
    #[inline]
    pub(crate) fn trace(&self, r: &IndexRay, q0: usize, q1: usize, mut f: impl FnMut(usize, f32)) {
        let m = r.m;
        let (p1, p2) = match m {
            0 => (1, 2),
            1 => (0, 2),
            _ => (0, 1),
        };
        let (n1, n2) = (self.n[p1], self.n[p2]);
        let (s1, s2) = (self.stride[p1], self.stride[p2]);
        for q in q0..q1 {
            let t = (q as f64 - r.a[m]) * r.inv;
            let (Some(a), Some(b)) = (
                taps(r.a[p1] + t * r.b[p1], n1, p1 == 2),
                taps(r.a[p2] + t * r.b[p2], n2, p2 == 2),
            ) else {
                continue;
            };
            let base = q * self.stride[m];
            for (ia, wa) in a {
                if wa == 0.0 {
                    continue;
                }
                for (ib, wb) in b {
                    if wb != 0.0 {
                        f(base + ia * s1 + ib * s2, (r.len * wa * wb) as f32);
                    }
                }
            }
        }
    }

    /// The planes of the ray that lie in the grid (conservatively: one extra plane each side).
    pub(crate) fn full_range(&self, r: &IndexRay) -> (usize, usize) {
        let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
        for i in 0..3 {
            let (lo, hi) = (-1.0, self.n[i] as f64);
            if r.b[i] == 0.0 {
                if r.a[i] < lo || r.a[i] > hi {
                    return (0, 0);
                }
            } else {
                let (ta, tb) = ((lo - r.a[i]) / r.b[i], (hi - r.a[i]) / r.b[i]);
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
        }
        if t0 > t1 {
            return (0, 0);
        }
        let m = r.m;
        let (qa, qb) = (r.a[m] + t0 * r.b[m], r.a[m] + t1 * r.b[m]);
        let q0 = (qa.min(qb).floor() - 1.0).max(0.0) as usize;
        let q1 = ((qa.max(qb).ceil() + 2.0).max(0.0) as usize).min(self.n[m]);
        (q0.min(q1), q1)
    }
}

/// Cone-beam projector `[z, y, x] → [view, v, u]` (Joseph's method along each source–pixel ray).
///
/// The adjoint is the transpose of the same weights. It runs in z slabs: every slab walks the
/// rays (one view at a time) only over the planes that can reach it and keeps the weights that
/// land in it, so each voxel's sum runs in (view, pixel, plane) order whatever the slabs or threads.
#[derive(Debug, Clone)]
pub struct ConeProjector {
    grid: VolumeGrid,
    geometry: Geometry,
    joseph: Joseph3,
}

impl ConeProjector {
    /// Builds the projector; `detector.v_centre = None` means the grid's z centre.
    ///
    /// # Errors
    /// An invalid grid or geometry.
    pub fn new(grid: VolumeGrid, beam: &ConeBeam) -> Result<Self, XrayError> {
        grid.validate()?;
        let geometry = Geometry::Cone(beam.clone()).resolved(&grid);
        geometry.validate()?;
        Ok(Self {
            grid,
            geometry,
            joseph: Joseph3::new(&grid),
        })
    }

    /// The (resolved) geometry; [`Geometry::ray`] on it gives the projector's rays.
    #[must_use]
    pub fn geometry(&self) -> &Geometry {
        &self.geometry
    }

    fn view_rays(&self, view: usize) -> Vec<IndexRay> {
        let d = self.geometry.detector();
        (0..d.nv * d.nu)
            .into_par_iter()
            .map(|p| {
                self.joseph
                    .index_ray(&self.geometry.ray(view, p / d.nu, p % d.nu))
            })
            .collect()
    }
}

impl LinearOperator for ConeProjector {
    fn domain_len(&self) -> usize {
        self.grid.len()
    }

    fn range_len(&self) -> usize {
        self.geometry.num_views() * self.geometry.detector().len()
    }

    fn forward(&self, x: &[f32], y: &mut [f32]) {
        assert_eq!(x.len(), self.domain_len());
        assert_eq!(y.len(), self.range_len());
        let d = self.geometry.detector();
        let npix = d.len();
        y.par_chunks_mut(d.nu).enumerate().for_each(|(row, yr)| {
            let (view, iv) = (row / d.nv, row % d.nv);
            debug_assert!(row / d.nv * d.nv + iv == row && npix > 0);
            for (iu, out) in yr.iter_mut().enumerate() {
                let r = self.joseph.index_ray(&self.geometry.ray(view, iv, iu));
                let (q0, q1) = self.joseph.full_range(&r);
                let mut acc = 0.0f32;
                self.joseph.trace(&r, q0, q1, |i, w| acc += w * x[i]);
                *out = acc;
            }
        });
    }

    fn adjoint(&self, y: &[f32], x: &mut [f32]) {
        assert_eq!(x.len(), self.domain_len());
        assert_eq!(y.len(), self.range_len());
        let g = &self.grid;
        let nxy = g.nx * g.ny;
        let npix = self.geometry.detector().len();
        x.fill(0.0);
        let slab = g.nz.div_ceil(4 * rayon::current_num_threads()).max(1);
        // Rays of a few views at a time, so each parallel pass over the slabs has enough work.
        const GROUP: usize = 8;
        let nviews = self.geometry.num_views();
        for v0 in (0..nviews).step_by(GROUP) {
            let v1 = (v0 + GROUP).min(nviews);
            let rays: Vec<IndexRay> = (v0..v1).flat_map(|view| self.view_rays(view)).collect();
            let yv = &y[v0 * npix..v1 * npix];
            x.par_chunks_mut(slab * nxy)
                .enumerate()
                .for_each(|(s, xs)| {
                    let k0 = s * slab;
                    let k1 = k0 + xs.len() / nxy;
                    let (lo, hi) = (k0 * nxy, k1 * nxy);
                    for (r, &val) in rays.iter().zip(yv) {
                        if val == 0.0 {
                            continue;
                        }
                        let (q0, q1) = self.joseph.plane_range(r, 2, k0 as f64, (k1 - 1) as f64);
                        self.joseph.trace(r, q0, q1, |i, w| {
                            if (lo..hi).contains(&i) {
                                xs[i - lo] += w * val;
                            }
                        });
                    }
                });
        }
    }
}
