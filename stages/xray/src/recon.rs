//! Classical reconstruction baselines: FBP (parallel), FDK (cone), SIRT, OS-SART, CGLS, and a
//! regularised Abel inversion of single views of axisymmetric objects.

use std::sync::Arc;

use rayon::prelude::*;
use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};
use serde::{Deserialize, Serialize};

use crate::abel::abel_row;
use crate::error::XrayError;
use crate::geometry::{ConeBeam, Detector, Geometry, ParallelBeam};
use crate::operator::LinearOperator;
use crate::projector::VolumeProjector;
use crate::{VolumeGrid, z_weights};

/// Apodisation of the ramp filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Filter {
    /// Band-limited ramp (Ram–Lak), default.
    #[default]
    RamLak,
    /// Ramp × sinc (Shepp–Logan).
    SheppLogan,
    /// Ramp × Hann window.
    Hann,
}

/// Ramp-filters rows of length `n` with pitch `d` (the spatial band-limited kernel of Kak & Slaney,
/// applied by FFT with zero padding, so there is no wrap-around).
struct RampFilter {
    n: usize,
    len: usize,
    fwd: Arc<dyn Fft<f64>>,
    inv: Arc<dyn Fft<f64>>,
    response: Vec<f64>,
}

impl RampFilter {
    fn new(n: usize, d: f64, filter: Filter) -> Self {
        let len = (2 * n).next_power_of_two().max(2);
        let mut planner = FftPlanner::new();
        let fwd = planner.plan_fft_forward(len);
        let inv = planner.plan_fft_inverse(len);
        // h(0) = 1/(4d²), h(k odd) = −1/(k²π²d²), else 0; times d for the convolution sum.
        let mut h = vec![Complex::new(0.0, 0.0); len];
        for (i, hi) in h.iter_mut().enumerate() {
            let k = if i <= len / 2 {
                i as i64
            } else {
                i as i64 - len as i64
            };
            let v = if k == 0 {
                1.0 / (4.0 * d * d)
            } else if k % 2 != 0 {
                -1.0 / ((k * k) as f64 * std::f64::consts::PI.powi(2) * d * d)
            } else {
                0.0
            };
            *hi = Complex::new(v * d, 0.0);
        }
        fwd.process(&mut h);
        let response = h
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let f = if i <= len / 2 {
                    i as f64
                } else {
                    len as f64 - i as f64
                } / len as f64; // cycles/sample, ≤ 0.5
                let w = match filter {
                    Filter::RamLak => 1.0,
                    Filter::SheppLogan => {
                        let x = std::f64::consts::PI * f;
                        if x == 0.0 { 1.0 } else { x.sin() / x }
                    }
                    Filter::Hann => 0.5 * (1.0 + (2.0 * std::f64::consts::PI * f).cos()),
                };
                c.re * w / len as f64
            })
            .collect();
        Self {
            n,
            len,
            fwd,
            inv,
            response,
        }
    }

    fn apply(&self, row: &mut [f32]) {
        let mut buf = vec![Complex::new(0.0, 0.0); self.len];
        for (b, &v) in buf.iter_mut().zip(row.iter()) {
            b.re = f64::from(v);
        }
        self.fwd.process(&mut buf);
        for (b, &r) in buf.iter_mut().zip(&self.response) {
            *b *= r;
        }
        self.inv.process(&mut buf);
        for (o, b) in row.iter_mut().zip(&buf[..self.n]) {
            *o = b.re as f32;
        }
    }
}

fn check_len(what: &str, got: usize, expected: usize) -> Result<(), XrayError> {
    if got == expected {
        Ok(())
    } else {
        Err(XrayError::Shape {
            what: what.into(),
            expected: expected.to_string(),
            got: got.to_string(),
        })
    }
}

/// Linear interpolation in a detector row at fractional index `f` (zero outside).
#[inline]
fn sample(row: &[f32], f: f64) -> f64 {
    if f < 0.0 || f > (row.len() - 1) as f64 {
        return 0.0;
    }
    let i = f as usize;
    let w = f - i as f64;
    let a = f64::from(row[i]);
    if w == 0.0 {
        a
    } else {
        a * (1.0 - w) + f64::from(row[i + 1]) * w
    }
}

/// Filtered back-projection for parallel beams: `sino` `[view, v, u]` → `[z, y, x]`.
///
/// Assumes the angles cover 180° or 360° evenly (weight π/N per view). Detector rows are
/// interpolated linearly to each slice height.
///
/// # Errors
/// A sinogram of the wrong length.
pub fn fbp(
    grid: &VolumeGrid,
    beam: &ParallelBeam,
    sino: &[f32],
    filter: Filter,
) -> Result<Vec<f32>, XrayError> {
    let d = beam.detector.clone();
    let (nv, nu, nviews) = (d.nv, d.nu, beam.angles.len());
    check_len("sinogram", sino.len(), nviews * nv * nu)?;
    let ramp = RampFilter::new(nu, d.du, filter);
    let mut q = sino.to_vec();
    q.par_chunks_mut(nu).for_each(|row| ramp.apply(row));
    let vc = d.v_centre.unwrap_or(grid.z_mid());
    let weight = std::f64::consts::PI / nviews as f64;
    let trig: Vec<(f64, f64)> = beam.angles.iter().map(|a| (a.cos(), a.sin())).collect();
    let mut out = vec![0.0f32; grid.len()];
    let nxy = grid.nx * grid.ny;
    out.par_chunks_mut(nxy).enumerate().for_each(|(k, slice)| {
        // Fractional detector row of this slice.
        let fv = (grid.z_centre(k) - vc - d.offset_v) / d.dv + nv as f64 / 2.0 - 0.5;
        if fv < -0.5 || fv > nv as f64 - 0.5 {
            return;
        }
        let fv = fv.clamp(0.0, (nv - 1) as f64);
        let (v0, wv) = (fv as usize, fv - fv.floor());
        let v1 = (v0 + 1).min(nv - 1);
        for j in 0..grid.ny {
            let y = grid.y_centre(j);
            for i in 0..grid.nx {
                let x = grid.x_centre(i);
                let mut acc = 0.0;
                for (view, &(c, s)) in trig.iter().enumerate() {
                    let fu = (x * c + y * s - d.offset_u) / d.du + nu as f64 / 2.0 - 0.5;
                    let base = view * nv * nu;
                    let a = sample(&q[base + v0 * nu..base + (v0 + 1) * nu], fu);
                    let b = if wv > 0.0 {
                        sample(&q[base + v1 * nu..base + (v1 + 1) * nu], fu)
                    } else {
                        0.0
                    };
                    acc += a * (1.0 - wv) + b * wv;
                }
                slice[j * grid.nx + i] = (acc * weight) as f32;
            }
        }
    });
    Ok(out)
}

/// Feldkamp–Davis–Kress reconstruction for circular cone beams: `sino` `[view, v, u]` → `[z, y, x]`.
///
/// Cosine weighting and ramp filtering along u on the detector scaled to the axis, then
/// voxel-driven back-projection with the `(D/U)²` distance weight; exact in the mid-plane,
/// approximate away from it (the usual FDK cone-angle artefacts). Assumes a full 360° scan.
///
/// # Errors
/// A sinogram of the wrong length.
pub fn fdk(
    grid: &VolumeGrid,
    beam: &ConeBeam,
    sino: &[f32],
    filter: Filter,
) -> Result<Vec<f32>, XrayError> {
    let d = beam.detector.clone();
    let (nv, nu, nviews) = (d.nv, d.nu, beam.angles.len());
    check_len("sinogram", sino.len(), nviews * nv * nu)?;
    let (ds, mag) = (beam.source_distance, beam.magnification());
    let (da, db) = (d.du / mag, d.dv / mag);
    let vc = d.v_centre.unwrap_or(grid.z_mid());
    let mut q = sino.to_vec();
    let ramp = RampFilter::new(nu, da, filter);
    q.par_chunks_mut(nu).enumerate().for_each(|(row, r)| {
        let iv = row % nv;
        let b = d.v_offset(iv) / mag;
        for (iu, v) in r.iter_mut().enumerate() {
            let a = d.u_centre(iu) / mag;
            *v *= (ds / (ds * ds + a * a + b * b).sqrt()) as f32;
        }
        ramp.apply(r);
    });
    let weight = std::f64::consts::PI / nviews as f64;
    let trig: Vec<(f64, f64)> = beam.angles.iter().map(|a| (a.cos(), a.sin())).collect();
    let mut out = vec![0.0f32; grid.len()];
    let nxy = grid.nx * grid.ny;
    out.par_chunks_mut(nxy).enumerate().for_each(|(k, slice)| {
        let z = grid.z_centre(k) - vc;
        for j in 0..grid.ny {
            let y = grid.y_centre(j);
            for i in 0..grid.nx {
                let x = grid.x_centre(i);
                let mut acc = 0.0;
                for (view, &(c, s)) in trig.iter().enumerate() {
                    let u_dist = ds + (-x * s + y * c); // distance from the source plane
                    if u_dist <= 0.0 {
                        continue;
                    }
                    let scale = ds / u_dist;
                    let fu =
                        ((x * c + y * s) * scale - d.offset_u / mag) / da + nu as f64 / 2.0 - 0.5;
                    let fv = (z * scale - d.offset_v / mag) / db + nv as f64 / 2.0 - 0.5;
                    if fv < 0.0 || fv > (nv - 1) as f64 {
                        continue;
                    }
                    let (v0, wv) = (fv as usize, fv - fv.floor());
                    let v1 = (v0 + 1).min(nv - 1);
                    let base = view * nv * nu;
                    let a = sample(&q[base + v0 * nu..base + (v0 + 1) * nu], fu);
                    let b = if wv > 0.0 {
                        sample(&q[base + v1 * nu..base + (v1 + 1) * nu], fu)
                    } else {
                        0.0
                    };
                    acc += scale * scale * (a * (1.0 - wv) + b * wv);
                }
                slice[j * grid.nx + i] = (acc * weight) as f32;
            }
        }
    });
    Ok(out)
}

/// Options of the iterative solvers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IterOptions {
    /// Iterations (default 50).
    pub iterations: usize,
    /// Clamp negative values to zero after each update (SIRT/SART; default true).
    pub nonnegative: bool,
    /// Relaxation factor (SIRT/SART; default 1).
    pub relaxation: f32,
}

impl Default for IterOptions {
    fn default() -> Self {
        Self {
            iterations: 50,
            nonnegative: true,
            relaxation: 1.0,
        }
    }
}

fn inverse_sums(v: &[f32]) -> Vec<f32> {
    v.iter()
        .map(|&s| if s > 1e-12 { 1.0 / s } else { 0.0 })
        .collect()
}

/// SIRT: `x ← x + λ·C·Aᵀ·R·(b − A x)` with `R`, `C` the inverse row and column sums of `A`.
/// Returns the solution and the residual norm `‖b − A x‖` before each iteration.
pub fn sirt(
    a: &dyn LinearOperator,
    b: &[f32],
    x0: Option<&[f32]>,
    opt: IterOptions,
) -> (Vec<f32>, Vec<f64>) {
    let (n, m) = (a.domain_len(), a.range_len());
    let mut row = vec![0.0; m];
    a.forward(&vec![1.0; n], &mut row);
    let mut col = vec![0.0; n];
    a.adjoint(&vec![1.0; m], &mut col);
    let (r_inv, c_inv) = (inverse_sums(&row), inverse_sums(&col));
    let mut x = x0.map_or_else(|| vec![0.0; n], <[f32]>::to_vec);
    let mut ax = vec![0.0; m];
    let mut g = vec![0.0; n];
    let mut history = Vec::with_capacity(opt.iterations);
    for _ in 0..opt.iterations {
        a.forward(&x, &mut ax);
        let mut res2 = 0.0;
        for ((r, &bi), &w) in ax.iter_mut().zip(b).zip(&r_inv) {
            let d = bi - *r;
            res2 += f64::from(d) * f64::from(d);
            *r = d * w;
        }
        history.push(res2.sqrt());
        a.adjoint(&ax, &mut g);
        x.par_iter_mut()
            .zip(&g)
            .zip(&c_inv)
            .for_each(|((xi, &gi), &ci)| {
                *xi += opt.relaxation * ci * gi;
                if opt.nonnegative && *xi < 0.0 {
                    *xi = 0.0;
                }
            });
    }
    (x, history)
}

/// OS-SART: SIRT updates over `subsets` interleaved subsets of views, one subset at a time.
///
/// # Errors
/// Invalid geometry, or a sinogram of the wrong length.
pub fn sart(
    grid: &VolumeGrid,
    geometry: &Geometry,
    sino: &[f32],
    subsets: usize,
    opt: IterOptions,
) -> Result<Vec<f32>, XrayError> {
    let nviews = geometry.num_views();
    let view_len = geometry.detector().len();
    check_len("sinogram", sino.len(), nviews * view_len)?;
    let subsets = subsets.clamp(1, nviews);
    let parts: Vec<(VolumeProjector, Vec<f32>)> = (0..subsets)
        .map(|s| {
            let views: Vec<usize> = (s..nviews).step_by(subsets).collect();
            let angles: Vec<f64> = views.iter().map(|&v| geometry.angles()[v]).collect();
            let g = match geometry {
                Geometry::Parallel(p) => Geometry::Parallel(ParallelBeam {
                    angles,
                    detector: p.detector.clone(),
                }),
                Geometry::Cone(c) => Geometry::Cone(ConeBeam {
                    angles,
                    ..c.clone()
                }),
            };
            let b: Vec<f32> = views
                .iter()
                .flat_map(|&v| sino[v * view_len..(v + 1) * view_len].iter().copied())
                .collect();
            Ok((VolumeProjector::new(*grid, &g)?, b))
        })
        .collect::<Result<_, XrayError>>()?;
    let mut x = vec![0.0; grid.len()];
    for _ in 0..opt.iterations {
        for (a, b) in &parts {
            x = sirt(
                a,
                b,
                Some(&x),
                IterOptions {
                    iterations: 1,
                    ..opt
                },
            )
            .0;
        }
    }
    Ok(x)
}

/// CGLS (conjugate gradients on the normal equations) for `min ‖A x − b‖`, from `x = 0`.
/// Returns the solution and the residual norms `‖b − A x_k‖`.
pub fn cgls(a: &dyn LinearOperator, b: &[f32], iterations: usize) -> (Vec<f32>, Vec<f64>) {
    let (n, m) = (a.domain_len(), a.range_len());
    // Fixed chunks, each summed in order, then the chunk sums in order: the same bits whatever
    // the thread count (a parallel `sum` adds in the order its work splitting happened to take).
    let dot = |u: &[f32], v: &[f32]| -> f64 {
        const CHUNK: usize = 1 << 14;
        let partial: Vec<f64> = u
            .par_chunks(CHUNK)
            .zip(v.par_chunks(CHUNK))
            .map(|(a, b)| crate::dot_f64(a, b))
            .collect();
        partial.iter().sum()
    };
    let mut x = vec![0.0f32; n];
    let mut r = b.to_vec();
    let mut s = vec![0.0f32; n];
    a.adjoint(&r, &mut s);
    let mut p = s.clone();
    let mut gamma = dot(&s, &s);
    let mut q = vec![0.0f32; m];
    let mut history = vec![dot(&r, &r).sqrt()];
    for _ in 0..iterations {
        if gamma <= 0.0 {
            break;
        }
        a.forward(&p, &mut q);
        let qq = dot(&q, &q);
        if qq <= 0.0 {
            break;
        }
        let alpha = (gamma / qq) as f32;
        x.par_iter_mut()
            .zip(&p)
            .for_each(|(xi, &pi)| *xi += alpha * pi);
        r.par_iter_mut()
            .zip(&q)
            .for_each(|(ri, &qi)| *ri -= alpha * qi);
        history.push(dot(&r, &r).sqrt());
        a.adjoint(&r, &mut s);
        let gamma_new = dot(&s, &s);
        let beta = (gamma_new / gamma) as f32;
        gamma = gamma_new;
        p.par_iter_mut()
            .zip(&s)
            .for_each(|(pi, &si)| *pi = si + beta * *pi);
    }
    (x, history)
}

/// Regularised Abel inversion of one parallel view of an axisymmetric object.
///
/// Solves, per detector row, `min ‖A f − p‖² + λ·s·‖D f‖²` for the radial profile `f` on nodes
/// `j·dr` (`A` the exact Abel matrix of [`abel_row`], `D` first differences, `s = tr(AᵀA)/nr` so
/// that `λ` is dimensionless), by one Cholesky factorisation shared by all rows.
#[derive(Debug, Clone)]
pub struct AbelInversion {
    nr: usize,
    nu: usize,
    a: Vec<f64>,
    /// Lower Cholesky factor of the regularised normal matrix, row-major `nr × nr`.
    l: Vec<f64>,
}

impl AbelInversion {
    /// Prepares the inversion for `detector` rows, `nr` radial nodes of spacing `dr`, weight `lambda`.
    ///
    /// # Errors
    /// Fewer than 2 nodes, a bad spacing or weight, or a singular system.
    pub fn new(detector: &Detector, nr: usize, dr: f64, lambda: f64) -> Result<Self, XrayError> {
        Self::with_ridge(detector, nr, dr, lambda, 0.0)
    }

    /// [`AbelInversion::new`] with a ridge as well: `min ‖A f − p‖² + s·(λ·‖D f‖² + ridge·‖f‖²)`,
    /// which pulls `f` towards zero where the view leaves it free. Inverting a residual
    /// `p − A f₀` with it gives the correction of a prior guess `f₀` under a Gaussian prior
    /// centred on that guess.
    ///
    /// # Errors
    /// As [`AbelInversion::new`], or a ridge that is negative or not finite.
    pub fn with_ridge(
        detector: &Detector,
        nr: usize,
        dr: f64,
        lambda: f64,
        ridge: f64,
    ) -> Result<Self, XrayError> {
        if !(ridge.is_finite() && ridge >= 0.0) {
            return Err(crate::ParamError::new("ridge", ridge, "finite and ≥ 0").into());
        }
        detector.validate()?;
        if nr < 2 {
            return Err(crate::ParamError::new("radial nodes", nr, "≥ 2").into());
        }
        if !(dr.is_finite() && dr > 0.0) {
            return Err(crate::ParamError::new("dr", dr, "finite and > 0").into());
        }
        if !(lambda.is_finite() && lambda >= 0.0) {
            return Err(crate::ParamError::new("lambda", lambda, "finite and ≥ 0").into());
        }
        let nu = detector.nu;
        let a: Vec<f64> = (0..nu)
            .flat_map(|iu| abel_row(detector.u_centre(iu), nr, dr))
            .collect();
        let mut m = vec![0.0; nr * nr];
        for iu in 0..nu {
            let row = &a[iu * nr..(iu + 1) * nr];
            for i in 0..nr {
                if row[i] != 0.0 {
                    for j in 0..nr {
                        m[i * nr + j] += row[i] * row[j];
                    }
                }
            }
        }
        let scale = (0..nr).map(|i| m[i * nr + i]).sum::<f64>() / nr as f64;
        let reg = lambda * scale;
        for i in 0..nr - 1 {
            // (f_{i+1} − f_i)² contributes to the 2×2 block of (i, i+1).
            m[i * nr + i] += reg;
            m[(i + 1) * nr + i + 1] += reg;
            m[i * nr + i + 1] -= reg;
            m[(i + 1) * nr + i] -= reg;
        }
        // A tiny ridge keeps nodes that no ray constrains (beyond the detector) well-posed.
        for i in 0..nr {
            m[i * nr + i] += ridge * scale + 1e-12 * scale.max(1e-300);
        }
        let l = cholesky(&m, nr).ok_or_else(|| XrayError::Unsupported {
            method: "Abel inversion".into(),
            needs: "a detector that sees the profile (the normal matrix is singular)".into(),
        })?;
        Ok(Self { nr, nu, a, l })
    }

    /// Inverts a view `[v, u]` into profiles `[v, r]` (one profile per detector row).
    ///
    /// # Errors
    /// A view of the wrong length.
    pub fn invert(&self, view: &[f32]) -> Result<Vec<f32>, XrayError> {
        if !view.len().is_multiple_of(self.nu) {
            return Err(XrayError::Shape {
                what: "view".into(),
                expected: format!("a multiple of nu = {}", self.nu),
                got: view.len().to_string(),
            });
        }
        let nr = self.nr;
        let mut out = vec![0.0f32; view.len() / self.nu * nr];
        out.par_chunks_mut(nr)
            .zip(view.par_chunks(self.nu))
            .for_each(|(f, p)| {
                let mut rhs = vec![0.0; nr];
                for (iu, &pv) in p.iter().enumerate() {
                    let row = &self.a[iu * nr..(iu + 1) * nr];
                    for (r, &a) in rhs.iter_mut().zip(row) {
                        *r += a * f64::from(pv);
                    }
                }
                let sol = cholesky_solve(&self.l, nr, &rhs);
                for (o, s) in f.iter_mut().zip(sol) {
                    *o = s as f32;
                }
            });
        Ok(out)
    }

    /// The model [`AbelInversion::invert`] inverts: profiles `[v, r]` (one per detector row)
    /// to their exact parallel projection `[v, u]`, `A f` row by row.
    ///
    /// # Errors
    /// Profiles of the wrong length.
    pub fn project(&self, profiles: &[f32]) -> Result<Vec<f32>, XrayError> {
        let nr = self.nr;
        if !profiles.len().is_multiple_of(nr) {
            return Err(XrayError::Shape {
                what: "profiles".into(),
                expected: format!("a multiple of nr = {nr}"),
                got: profiles.len().to_string(),
            });
        }
        let mut out = vec![0.0f32; profiles.len() / nr * self.nu];
        out.par_chunks_mut(self.nu)
            .zip(profiles.par_chunks(nr))
            .for_each(|(p, f)| {
                for (iu, pv) in p.iter_mut().enumerate() {
                    let row = &self.a[iu * nr..(iu + 1) * nr];
                    *pv = row
                        .iter()
                        .zip(f)
                        .map(|(&a, &fv)| a * f64::from(fv))
                        .sum::<f64>() as f32;
                }
            });
        Ok(out)
    }
}

fn cholesky(m: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let s: f64 = (0..j).map(|k| l[i * n + k] * l[j * n + k]).sum();
            if i == j {
                let d = m[i * n + i] - s;
                if d <= 0.0 || !d.is_finite() {
                    return None;
                }
                l[i * n + i] = d.sqrt();
            } else {
                l[i * n + j] = (m[i * n + j] - s) / l[j * n + j];
            }
        }
    }
    Some(l)
}

fn cholesky_solve(l: &[f64], n: usize, b: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0; n];
    for i in 0..n {
        let s: f64 = (0..i).map(|k| l[i * n + k] * y[k]).sum();
        y[i] = (b[i] - s) / l[i * n + i];
    }
    let mut x = vec![0.0; n];
    for i in (0..n).rev() {
        let s: f64 = (i + 1..n).map(|k| l[k * n + i] * x[k]).sum();
        x[i] = (y[i] - s) / l[i * n + i];
    }
    x
}

/// Maps profiles on detector rows `[v, r]` to the rows of `grid` `[z, r]` (linear in height).
#[must_use]
pub fn rows_to_grid(
    profiles: &[f32],
    detector: &Detector,
    grid: &VolumeGrid,
    nr: usize,
) -> Vec<f32> {
    let vc = detector.v_centre.unwrap_or(grid.z_mid());
    let mut out = vec![0.0f32; grid.nz * nr];
    // A detector "grid" in v to reuse the row interpolation rule.
    let vgrid = VolumeGrid {
        nx: 1,
        ny: 1,
        nz: detector.nv,
        dx: 1.0,
        dy: 1.0,
        dz: detector.dv,
        z0: vc + detector.offset_v - detector.nv as f64 * detector.dv / 2.0,
    };
    for k in 0..grid.nz {
        if let Some((v0, v1, w)) = z_weights(&vgrid, grid.z_centre(k)) {
            for j in 0..nr {
                out[k * nr + j] = (f64::from(profiles[v0 * nr + j]) * (1.0 - w)
                    + f64::from(profiles[v1 * nr + j]) * w)
                    as f32;
            }
        }
    }
    out
}
